// Exact nearest-neighbour and radius look-ups over 2-D points in metres.
//
// A single FLANN kd-tree (KDTreeSingleIndex, exact search) over (x_m, y_m)
// in double precision, for the planar queries of the map: nearest route
// points / anchors to a position (MCL), loop-closure gating, and the
// evaluation's "within tau metres" checks. Distances are squared Euclidean,
// (x - x_i)^2 + (y - y_i)^2, in m^2; ids are indices into the point list
// given to Build.
//
// Ownership: keeps its own copy of the points. Thread-safety: immutable
// after Build; Nearest and Radius may be called concurrently.
#ifndef FLATVPR_CORE_QUERY_SPATIAL_INDEX_H_
#define FLATVPR_CORE_QUERY_SPATIAL_INDEX_H_

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "core/common/types.h"

namespace flatvpr::query {

// One spatial result: a point id and its squared distance to the query.
struct PointNeighbor {
  int id = -1;
  double distance_sq_m2 = 0.0;

  friend bool operator<(const PointNeighbor& a, const PointNeighbor& b) {
    return a.distance_sq_m2 < b.distance_sq_m2 ||
           (a.distance_sq_m2 == b.distance_sq_m2 && a.id < b.id);
  }
  friend bool operator==(const PointNeighbor& a, const PointNeighbor& b) {
    return a.id == b.id && a.distance_sq_m2 == b.distance_sq_m2;
  }
};

struct SpatialIndexOptions {
  // Maximum points per kd-tree leaf.
  int leaf_max_size = 10;

  absl::Status Validate() const;
};

class SpatialIndex {
 public:
  // Builds the tree over `points_m` (at least one point, all finite).
  // InvalidArgument for an empty list, a non-finite coordinate (the message
  // names the point) or invalid options; Internal if FLANN fails.
  static absl::StatusOr<SpatialIndex> Build(absl::Span<const Eigen::Vector2d> points_m,
                                            const SpatialIndexOptions& options = {});
  // Convenience: the (x_m, y_m) of each pose, ids = pose indices.
  static absl::StatusOr<SpatialIndex> BuildFromPoses(absl::Span<const Pose2> poses,
                                                     const SpatialIndexOptions& options = {});

  SpatialIndex(SpatialIndex&&) noexcept;
  SpatialIndex& operator=(SpatialIndex&&) noexcept;
  ~SpatialIndex();

  int size() const;

  // The min(k, size()) points nearest to (x_m, y_m), ascending by
  // (distance_sq_m2, id). InvalidArgument when k <= 0 or x_m / y_m is not
  // finite.
  absl::StatusOr<std::vector<PointNeighbor>> Nearest(double x_m, double y_m, int k) const;

  // Every point with distance <= radius_m from (x_m, y_m), ascending by
  // (distance_sq_m2, id); empty when there is none. InvalidArgument when
  // radius_m is negative or any argument is not finite.
  absl::StatusOr<std::vector<PointNeighbor>> Radius(double x_m, double y_m, double radius_m) const;

 private:
  struct Impl;
  explicit SpatialIndex(std::unique_ptr<Impl> impl);

  std::unique_ptr<Impl> impl_;
};

}  // namespace flatvpr::query

#endif  // FLATVPR_CORE_QUERY_SPATIAL_INDEX_H_
