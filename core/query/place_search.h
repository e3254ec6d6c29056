// Place queries against a sparse map (DESIGN.md §4).
//
// A query is a *rectified* descriptor (the caller has applied the map's
// adapter). Three ways to search the same map:
//
//  - kDense (the paper's): reconstruct pseudo-descriptors ẑ(s_i) at given arc
//    lengths (e.g. the DB frames') or every `step_m` metres, and return the
//    nearest ones — exact search, or HNSW once the map is large enough.
//  - kSegment (beyond the paper): for every anchor segment (A, B) the nearest
//    point has the closed form t* = clamp(((q − z_A)·d)/‖d‖², 0, 1), d = z_B − z_A;
//    segments are ranked by ‖q − ẑ(t*)‖², the position is continuous.
//  - kAnchors: the anchors alone (the nearest-anchor baseline; with every frame
//    as an anchor this is the dense reference map).
//
// Two metrics (map/metric.h): kL2 ranks by ‖q − z‖²; kCosine ranks by
// cos(q, z) — the pseudo-descriptors (or anchors) and the queries are
// renormalised, so that exact and HNSW search run on unit vectors, and in
// segment mode the t ∈ [0, 1] maximising
//
//   cos(q, z_A + t d) = (a + b t) / sqrt(c + 2 e t + g t²),
//   a = q·z_A, b = q·d, c = ‖z_A‖², e = z_A·d, g = ‖d‖²   (q of unit norm)
//
// is t0 = (a e − b c) / (b e − a g), where the derivative's numerator
// (b c − a e) + t (b e − a g) vanishes, or an end of the segment: the best
// of t ∈ {0, 1, t0 ∈ (0, 1)}.
//
// PlaceSearcher owns its map and indexes; it is immutable after Create and
// const methods are safe to call concurrently.
#ifndef FLATVPR_CORE_QUERY_PLACE_SEARCH_H_
#define FLATVPR_CORE_QUERY_PLACE_SEARCH_H_

#include <functional>
#include <memory>
#include <optional>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "core/common/types.h"
#include "core/map/metric.h"
#include "core/map/sparse_map.h"
#include "core/query/evaluation.h"
#include "core/query/exact_index.h"
#include "core/query/hnsw_index.h"
#include "core/query/sequence_search.h"
#include "core/query/spatial_index.h"

namespace flatvpr::query {

enum class SearchMode {
  kDense,    // pseudo-descriptors reconstructed along the route
  kSegment,  // closed-form nearest point on each anchor segment
  kAnchors,  // anchor descriptors only
};

// One ranked result: where the map thinks the query was taken.
struct Place {
  Pose2 pose;                // interpolated along the map's polyline
  double arc_length_m = 0.0;
  int segment = 0;           // anchor segment (A = segment, B = segment + 1)
  double t = 0.0;            // position within the segment, [0, 1]
  // Squared L2 distance in descriptor space; for a cosine map, between the
  // unit vectors: 2 − 2·cos(q, ẑ).
  float distance_sq = 0.0f;
  // SearchBatchNear with a Gaussian prior: the log-posterior the places are
  // ranked by, ℓ_d(distance_sq) − ½·m² (higher first); 0 otherwise.
  double score = 0.0;
};

// "I am roughly here" (GPS, odometry, a previous fix): a pose prior that
// restricts a place query to places near a position and, as a Gaussian,
// re-weights them. Exactly one of the two forms:
//
//  - a disc: radius_m > 0, no covariance. Only places within radius_m of
//    `center` are returned, ranked by descriptor distance alone (a uniform
//    prior over the disc);
//  - a Gaussian N(center, covariance): only places within gate_sigma
//    Mahalanobis distance m of `center`, ranked by the log-posterior
//    ℓ_d(e) − ½·m², where e is the place's distance_sq and ℓ_d the map's
//    observation log-likelihood of e (e.g. mcl::ObservationLikelihood::
//    Descriptor with the map's calibration, as Localize uses).
//
// A place's position is its pose on the map's polyline. A query whose
// region holds no place gets an empty list.
struct PlacePrior {
  Eigen::Vector2d center = Eigen::Vector2d::Zero();
  double radius_m = 0.0;
  std::optional<Eigen::Matrix2d> covariance;  // m², symmetric positive definite
  double gate_sigma = 3.0;
  std::function<double(double residual_sq)> descriptor_log_likelihood;  // with a covariance

  // InvalidArgument naming what is wrong: not exactly one form, a
  // non-finite value, a radius ≤ 0, a covariance that is not symmetric
  // positive definite, gate_sigma ≤ 0, or no ℓ_d for a Gaussian.
  absl::Status Validate() const;
};

struct PlaceSearchOptions {
  SearchMode mode = SearchMode::kDense;
  // How places are ranked (the map's metric).
  map::Metric metric = map::Metric::kL2;
  // kDense: spacing of the reconstructed pseudo-descriptors when no explicit
  // arc lengths are given, metres.
  double step_m = 1.0;
  // kDense: maps with at least this many pseudo-descriptors are searched with
  // HNSW instead of exactly. The default keeps exact search up to ~1,000 km
  // of route at 1 m: on route pseudo-descriptors HNSW reached recall@10 of
  // only 0.47-0.78 against exact at 200,000 entries, while exact search costs
  // ~7 ms there (docs/RESULTS.md, bench_query --data=pseudo).
  int ann_min_size = 1000000;
  // The HNSW configuration that met recall@10 ≥ 0.97 at ≥ 20× on raw frames
  // (docs/RESULTS.md: 0.989 at 33×).
  HnswIndexOptions hnsw = {.M = 32, .ef_construction = 800, .ef_search = 256};
  ExactIndexOptions exact;

  absl::Status Validate() const;
};

class PlaceSearcher {
 public:
  // A searcher over `map`. For kDense, `dense_arc_lengths_m` (when given)
  // are the arc lengths to reconstruct at, e.g. the DB frames'; otherwise
  // every options.step_m along the map. InvalidArgument for invalid options
  // or arc lengths outside the map.
  static absl::StatusOr<PlaceSearcher> Create(
      map::SparseMap map, const PlaceSearchOptions& options,
      std::optional<std::vector<double>> dense_arc_lengths_m = std::nullopt);

  PlaceSearcher(PlaceSearcher&&) noexcept;
  PlaceSearcher& operator=(PlaceSearcher&&) noexcept;
  ~PlaceSearcher();

  const map::SparseMap& map() const { return map_; }
  const PlaceSearchOptions& options() const { return options_; }
  // Entries searched per query: pseudo-descriptors, segments or anchors.
  int num_entries() const;
  bool uses_ann() const { return hnsw_ != nullptr; }

  // The best min(k, num_entries()) places for one rectified query.
  // InvalidArgument for a wrong dimension, k ≤ 0 or a non-finite value.
  absl::StatusOr<std::vector<Place>> Search(absl::Span<const float> query, int k) const;
  // One result list per row of `queries`.
  absl::StatusOr<std::vector<std::vector<Place>>> SearchBatch(const DescriptorMatrix& queries,
                                                              int k) const;
  // The best places of each row of `queries` within `prior` (at most k;
  // fewer, or none, when the prior's region holds fewer). In kSegment a
  // segment counts at its best point t*. Costs the region's entries, not
  // the map's (a kd-tree over the entries' positions), except in kSegment.
  // InvalidArgument as SearchBatch, or for an invalid prior.
  absl::StatusOr<std::vector<std::vector<Place>>> SearchBatchNear(const DescriptorMatrix& queries,
                                                                  int k,
                                                                  const PlacePrior& prior) const;
  // kDense only: the best min(k, places that fit) end places of the
  // sequence `queries` (L rectified frames, oldest first) with the odometry
  // distances `step_m` between them (L − 1), matched along the route
  // (sequence_search.h) over this searcher's entries. Place.distance_sq is
  // the path's mean distance per frame. InvalidArgument for another mode, a
  // wrong dimension, non-finite values or mismatched sizes.
  absl::StatusOr<std::vector<Place>> SearchSequence(const DescriptorMatrix& queries,
                                                    const std::vector<double>& step_m, int k,
                                                    const SequenceOptions& sequence = {}) const;

 private:
  PlaceSearcher(map::SparseMap map, const PlaceSearchOptions& options);

  std::vector<std::vector<Place>> SearchSegments(const DescriptorMatrix& queries, int k) const;
  // `queries` as the indexes compare them: unit rows for a cosine map.
  DescriptorMatrix Prepared(const DescriptorMatrix& queries) const;
  Place PlaceAtArcLength(double s_m, float distance_sq) const;
  std::vector<Place> ToPlaces(const std::vector<Neighbor>& neighbors) const;
  // The rows the exact index compares against (kDense / kAnchors).
  const DescriptorMatrix& IndexedRows() const;

  map::SparseMap map_;
  PlaceSearchOptions options_;
  std::vector<double> entry_arc_length_m_;  // kDense / kAnchors: arc length of each entry
  std::unique_ptr<SpatialIndex> entry_positions_;  // kDense / kAnchors: each entry's (x, y)
  std::unique_ptr<ExactIndex> exact_;
  std::unique_ptr<HnswIndex> hnsw_;
  DescriptorMatrix pseudo_descriptors_;  // kDense: what exact_/hnsw_ index
  DescriptorMatrix unit_anchors_;        // kAnchors with kCosine: what exact_ indexes
};

// Searches every row of `rectified_queries` (top options.k_max) and scores the
// rankings against the queries' true positions (DESIGN.md §5). Queries are
// searched in blocks of kEvaluationBlockRows; `should_stop` (optional) is
// asked before each block, and Cancelled is returned once it says true (a
// server honouring a deadline or a cancelled call).
inline constexpr int kEvaluationBlockRows = 1024;
absl::StatusOr<RetrievalMetrics> EvaluateSearcher(const PlaceSearcher& searcher,
                                                  const DescriptorMatrix& rectified_queries,
                                                  const std::vector<Eigen::Vector2d>& query_truth,
                                                  const EvaluationOptions& options,
                                                  const std::function<bool()>& should_stop = {});

}  // namespace flatvpr::query

#endif  // FLATVPR_CORE_QUERY_PLACE_SEARCH_H_
