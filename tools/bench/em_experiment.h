// `flatvpr-bench em`: the measurements of the EM map construction (issue 4)
// on one training session and its evaluation seasons:
//
//   1. the uniform Table I (adapter trained on uniform 100 m anchors);
//   2. the EM loop on the training session: the per-iteration table;
//   3. Table I with the EM adapter and E-step anchors at the SAME budget as
//      uniform (per season), and with the EM adapter on uniform anchors;
//   4. fitted (least-squares) anchors next to sampled ones, uniform and EM;
//   5. float16 anchors and a float16 adapter next to float32;
//   6. the accuracy-storage curve: adapters trained and maps built at each
//      anchor interval, overall MRR of adapted and baseline maps and the
//      storage ratio against the dense map;
//   7. map bytes per km, without the adapter and with it amortized.
#ifndef FLATVPR_TOOLS_BENCH_EM_EXPERIMENT_H_
#define FLATVPR_TOOLS_BENCH_EM_EXPERIMENT_H_

#include <iosfwd>
#include <vector>

#include <nlohmann/json.hpp>

#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/em/em_builder.h"
#include "tools/bench/season_table.h"

namespace flatvpr::tools {

struct EmExperimentOptions {
  SeasonTableOptions table;  // adapter, trainer (iteration 0 and the uniform table), τ, spacing
  em::EmOptions em;          // iterations, epochs per iteration, E-step weights
  std::vector<double> curve_spacings_m = {25.0, 50.0, 100.0, 200.0, 400.0};
  double route_length_m = 0.0;  // for bytes per km (0: taken from the sessions)
};

// Runs all of the above, printing as it goes to `out` and progress to
// `progress`; returns everything as JSON.
absl::StatusOr<nlohmann::json> RunEmExperiment(const Session& training,
                                               const std::vector<Session>& seasons,
                                               const EmExperimentOptions& options,
                                               std::ostream& out, const ProgressLine& progress);

}  // namespace flatvpr::tools

#endif  // FLATVPR_TOOLS_BENCH_EM_EXPERIMENT_H_
