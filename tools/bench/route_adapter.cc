#include "tools/bench/route_adapter.h"

#include "core/common/status_macros.h"
#include "core/map/anchors.h"
#include "core/map/route.h"

namespace flatvpr::tools {

absl::StatusOr<learn::Adapter> TrainRouteAdapter(const std::vector<Pose2>& poses,
                                                 const DescriptorMatrix& descriptors,
                                                 const RouteAdapterOptions& options,
                                                 learn::TrainingSummary* summary, int* anchors) {
  learn::AdapterConfig config;
  config.descriptor_dim = static_cast<int>(descriptors.cols());
  FLATVPR_RETURN_IF_ERROR(config.Validate());
  learn::Adapter adapter = learn::Adapter::Initialize(config, options.seed);
  learn::TrainingSession train;
  train.descriptors = descriptors;
  train.arc_length_m = map::ArcLengths(poses);
  train.poses = poses;
  FLATVPR_ASSIGN_OR_RETURN(train.anchor_indices,
                           map::SelectUniformAnchors(train.arc_length_m, options.anchor_spacing_m));
  if (anchors != nullptr) *anchors = static_cast<int>(train.anchor_indices.size());
  learn::TrainerOptions trainer;
  trainer.epochs = options.epochs;
  trainer.seed = options.seed;
  trainer.num_threads = options.threads;
  FLATVPR_ASSIGN_OR_RETURN(const learn::TrainingSummary trained,
                           learn::TrainAdapter({train}, trainer, &adapter));
  if (summary != nullptr) *summary = trained;
  return adapter;
}

}  // namespace flatvpr::tools
