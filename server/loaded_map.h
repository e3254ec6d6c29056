// A stored map made ready for queries: its adapter, one PlaceSearcher per
// search mode and the MCL observation model, built once and shared (through
// MapCache) by every concurrent query and localization stream on the map.
//
// Thread-safety: immutable after Create; every method is const and safe to
// call concurrently.
#ifndef FLATVPR_SERVER_LOADED_MAP_H_
#define FLATVPR_SERVER_LOADED_MAP_H_

#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/learn/adapter.h"
#include "core/map/sparse_map.h"
#include "core/mcl/observation_likelihood.h"
#include "core/mcl/route_observation_model.h"
#include "core/query/place_search.h"
#include "server/lru_cache.h"

namespace flatvpr::server {

class LoadedMap {
 public:
  // Builds the searchers and the observation model over `map`. Dense pseudo-descriptors are
  // reconstructed at `dense_arc_lengths_m` when given (the source session's
  // frames, as the paper does), otherwise every kDenseStepM metres (maps
  // whose source session is not in this database, e.g. imported ones).
  // InvalidArgument when the adapter's descriptor dimension differs from the
  // map's, or as PlaceSearcher::Create.
  static absl::StatusOr<std::shared_ptr<const LoadedMap>> Create(
      int64_t map_id, learn::Adapter adapter, map::SparseMap map,
      std::optional<std::vector<double>> dense_arc_lengths_m = std::nullopt,
      map::Metric metric = map::Metric::kL2,
      std::optional<mcl::ObservationCalibration> calibration = std::nullopt);

  static constexpr double kDenseStepM = 1.0;

  int64_t map_id() const { return map_id_; }
  int descriptor_dim() const { return adapter_.descriptor_dim(); }
  // How the map ranks places (its searchers use it; the MCL observation
  // model keeps its squared-L2 likelihood).
  map::Metric metric() const { return segment_.options().metric; }
  const learn::Adapter& adapter() const { return adapter_; }
  const map::SparseMap& sparse_map() const { return segment_.map(); }

  // Where the dense searcher reconstructs: the source frames' arc lengths,
  // or nullopt for every kDenseStepM metres.
  const std::optional<std::vector<double>>& dense_arc_lengths_m() const {
    return dense_arc_lengths_m_;
  }

  // The searcher of `mode` (kDense, kSegment or kAnchors).
  const query::PlaceSearcher& searcher(query::SearchMode mode) const;

  // The observation model of Localize's filters (shared by every stream on
  // the map; a filter keeps it alive after the map leaves the cache).
  const std::shared_ptr<const mcl::RouteObservationModel>& observation_model() const {
    return observation_model_;
  }

  // The observation calibration measured when the map was built (nullopt
  // for maps built before it): Localize's default likelihood.
  const std::optional<mcl::ObservationCalibration>& calibration() const { return calibration_; }

  // Applies the adapter to raw descriptors (N × D → N × D).
  DescriptorMatrix Rectify(const DescriptorMatrix& raw) const { return adapter_.Forward(raw); }

 private:
  LoadedMap(int64_t map_id, learn::Adapter adapter,
            std::optional<std::vector<double>> dense_arc_lengths_m, query::PlaceSearcher dense,
            query::PlaceSearcher segment, query::PlaceSearcher anchors,
            std::shared_ptr<const mcl::RouteObservationModel> observation_model,
            std::optional<mcl::ObservationCalibration> calibration)
      : map_id_(map_id),
        adapter_(std::move(adapter)),
        dense_arc_lengths_m_(std::move(dense_arc_lengths_m)),
        dense_(std::move(dense)),
        segment_(std::move(segment)),
        anchors_(std::move(anchors)),
        observation_model_(std::move(observation_model)),
        calibration_(std::move(calibration)) {}

  int64_t map_id_;
  learn::Adapter adapter_;
  std::optional<std::vector<double>> dense_arc_lengths_m_;
  query::PlaceSearcher dense_;
  query::PlaceSearcher segment_;
  query::PlaceSearcher anchors_;
  std::shared_ptr<const mcl::RouteObservationModel> observation_model_;
  std::optional<mcl::ObservationCalibration> calibration_;
};

// Loaded maps by map id, bounded (least recently used dropped).
using MapCache = LruCache<int64_t, LoadedMap>;

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_LOADED_MAP_H_
