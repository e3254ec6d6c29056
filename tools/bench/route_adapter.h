// The adapter the offline experiments train on one traversal of a route
// (flatvpr-bench mcl and nav): Adapter::Initialize with the default config,
// then learn::TrainAdapter on the traversal with uniform anchors every
// anchor_spacing_m (the paper's training setup).
#ifndef FLATVPR_TOOLS_BENCH_ROUTE_ADAPTER_H_
#define FLATVPR_TOOLS_BENCH_ROUTE_ADAPTER_H_

#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/learn/adapter.h"
#include "core/learn/trainer.h"

namespace flatvpr::tools {

struct RouteAdapterOptions {
  int epochs = 500;
  double anchor_spacing_m = 100.0;
  uint64_t seed = 1;
  int threads = 0;  // training threads (0: all cores)
};

// The trained adapter; *summary (optional) the trainer's summary and
// *anchors (optional) the number of anchors. Errors of the config, the
// anchor selection and the trainer.
absl::StatusOr<learn::Adapter> TrainRouteAdapter(const std::vector<Pose2>& poses,
                                                 const DescriptorMatrix& descriptors,
                                                 const RouteAdapterOptions& options,
                                                 learn::TrainingSummary* summary = nullptr,
                                                 int* anchors = nullptr);

}  // namespace flatvpr::tools

#endif  // FLATVPR_TOOLS_BENCH_ROUTE_ADAPTER_H_
