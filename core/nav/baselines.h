// The baselines that bound the navigation table (issue 16): fixed strides and
// an oracle that knows the poles, and the episode runner every policy uses.
//
// Oracle. The path from a start frame to the route's last frame that passes
// the fewest confident stretches ("runs": maximal consecutive frames whose
// confidence for one pole is ≥ the threshold) without landing in them, and
// of those the fewest steps, by dynamic programming over frames:
//   cost(j) = min over one-action jumps i → j of cost(i) + (missed(i, j), 1),
// lexicographic, missed(i, j) the runs lying strictly inside the jump (first
// frame > i, last frame < j). O(frames · actions · runs per jump). Every
// path ends on the last frame, so the distance is the same for all of them.
// A run may be out of every path's reach (frames closer together than the
// smallest action, where the robot crawled), so the oracle's recall can be
// below 1: the physical limit of the task. A pole seen in two runs (a street
// driven twice) counts as two runs, so when such poles exist (multi_run_poles)
// the oracle may take steps to land in a run whose pole it has detected
// already.
#ifndef FLATVPR_CORE_NAV_BASELINES_H_
#define FLATVPR_CORE_NAV_BASELINES_H_

#include <functional>
#include <vector>

#include "absl/status/statusor.h"
#include "core/nav/route_env.h"

namespace flatvpr::nav {

// One episode's result (the paper's columns).
struct [[nodiscard]] EpisodeResult {
  int detected = 0;
  int detectable = 0;  // DetectablePoles(start)
  int steps = 0;
  double distance_m = 0.0;
  double episode_return = 0.0;
  std::vector<int> frames;  // the landings, the start first
  double recall() const {
    return detectable > 0 ? static_cast<double>(detected) / detectable : 1.0;
  }
};

// A policy: the action to take in the environment's current state.
using Policy = std::function<absl::StatusOr<int>(const RouteEnvironment&)>;

// Resets `env` at `start_frame` and steps `policy` until the episode is done.
// The policy's errors and actions out of range are returned.
absl::StatusOr<EpisodeResult> RunEpisode(RouteEnvironment& env, int start_frame,
                                         const Policy& policy);

// A policy of the episode's landing frames so far (the start first, the
// current one last), as the learned policies take them: the history is
// kept by the returned Policy and restarts with each episode.
using LandingsPolicy = std::function<absl::StatusOr<int>(const std::vector<int>& landings)>;
Policy WithLandings(LandingsPolicy act);

// Always the action of `stride_m` (the action whose a_k is nearest to it).
Policy FixedStridePolicy(const RouteEnvOptions& options, double stride_m);

struct [[nodiscard]] OracleResult {
  EpisodeResult episode;  // the oracle's path, replayed in the environment
  int missed_runs = 0;    // runs no path lands in
  int multi_run_poles = 0;
};
// The oracle of the header comment from `start_frame`, replayed in `env`.
absl::StatusOr<OracleResult> RunOracle(RouteEnvironment& env, int start_frame);

}  // namespace flatvpr::nav

#endif  // FLATVPR_CORE_NAV_BASELINES_H_
