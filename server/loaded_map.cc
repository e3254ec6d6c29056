#include "server/loaded_map.h"

#include <utility>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace flatvpr::server {

absl::StatusOr<std::shared_ptr<const LoadedMap>> LoadedMap::Create(
    int64_t map_id, learn::Adapter adapter, map::SparseMap map,
    std::optional<std::vector<double>> dense_arc_lengths_m, map::Metric metric,
    std::optional<mcl::ObservationCalibration> calibration) {
  if (adapter.descriptor_dim() != map.descriptor_dim()) {
    return absl::InvalidArgumentError(
        absl::StrCat("map ", map_id, " has descriptor dimension ", map.descriptor_dim(),
                     " but its adapter ", adapter.descriptor_dim()));
  }
  query::PlaceSearchOptions dense_options;
  dense_options.mode = query::SearchMode::kDense;
  dense_options.step_m = kDenseStepM;
  dense_options.metric = metric;
  query::PlaceSearchOptions segment_options = dense_options;
  segment_options.mode = query::SearchMode::kSegment;
  query::PlaceSearchOptions anchor_options = dense_options;
  anchor_options.mode = query::SearchMode::kAnchors;
  FLATVPR_ASSIGN_OR_RETURN(query::PlaceSearcher dense,
                           query::PlaceSearcher::Create(map, dense_options, dense_arc_lengths_m));
  FLATVPR_ASSIGN_OR_RETURN(query::PlaceSearcher anchors,
                           query::PlaceSearcher::Create(map, anchor_options));
  FLATVPR_ASSIGN_OR_RETURN(query::PlaceSearcher segment,
                           query::PlaceSearcher::Create(map, segment_options));
  FLATVPR_ASSIGN_OR_RETURN(mcl::RouteObservationModel model,
                           mcl::RouteObservationModel::Create(std::move(map)));
  return std::shared_ptr<const LoadedMap>(
      new LoadedMap(map_id, std::move(adapter), std::move(dense_arc_lengths_m), std::move(dense),
                    std::move(segment), std::move(anchors),
                    std::make_shared<const mcl::RouteObservationModel>(std::move(model)),
                    std::move(calibration)));
}

const query::PlaceSearcher& LoadedMap::searcher(query::SearchMode mode) const {
  switch (mode) {
    case query::SearchMode::kSegment:
      return segment_;
    case query::SearchMode::kAnchors:
      return anchors_;
    case query::SearchMode::kDense:
      break;
  }
  return dense_;
}

}  // namespace flatvpr::server
