#include "core/query/spatial_index.h"

#include <algorithm>
#include <cmath>
#include <exception>
#include <flann/flann.hpp>
#include <limits>
#include <utility>

#include "absl/strings/str_cat.h"

namespace flatvpr::query {
namespace {

absl::Status CheckPosition(double x_m, double y_m) {
  if (!std::isfinite(x_m) || !std::isfinite(y_m)) {
    return absl::InvalidArgumentError(
        absl::StrCat("query position (", x_m, ", ", y_m, ") is not finite"));
  }
  return absl::OkStatus();
}

}  // namespace

struct SpatialIndex::Impl {
  std::vector<double> xy_m;  // x0, y0, x1, y1, ...: FLANN's tree points into it
  std::unique_ptr<flann::KDTreeSingleIndex<flann::L2_Simple<double>>> tree;

  int size() const { return static_cast<int>(xy_m.size() / 2); }
  double DistanceSq(int id, double x_m, double y_m) const {
    const double dx = xy_m[2 * id] - x_m;
    const double dy = xy_m[2 * id + 1] - y_m;
    return dx * dx + dy * dy;
  }
};

absl::Status SpatialIndexOptions::Validate() const {
  if (leaf_max_size <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("leaf_max_size must be positive, got ", leaf_max_size));
  }
  return absl::OkStatus();
}

SpatialIndex::SpatialIndex(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
SpatialIndex::SpatialIndex(SpatialIndex&&) noexcept = default;
SpatialIndex& SpatialIndex::operator=(SpatialIndex&&) noexcept = default;
SpatialIndex::~SpatialIndex() = default;

int SpatialIndex::size() const { return impl_->size(); }

absl::StatusOr<SpatialIndex> SpatialIndex::Build(absl::Span<const Eigen::Vector2d> points_m,
                                                 const SpatialIndexOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (points_m.empty()) return absl::InvalidArgumentError("spatial index needs at least one point");
  auto impl = std::make_unique<Impl>();
  impl->xy_m.reserve(2 * points_m.size());
  for (size_t i = 0; i < points_m.size(); ++i) {
    if (!points_m[i].allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat("point ", i, " is not finite"));
    }
    impl->xy_m.push_back(points_m[i].x());
    impl->xy_m.push_back(points_m[i].y());
  }
  flann::Matrix<double> data(impl->xy_m.data(), points_m.size(), 2);
  // FLANN reports failures by exceptions; none may cross this boundary.
  try {
    impl->tree = std::make_unique<flann::KDTreeSingleIndex<flann::L2_Simple<double>>>(
        data, flann::KDTreeSingleIndexParams(options.leaf_max_size, /*reorder=*/true));
    impl->tree->buildIndex();
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("FLANN: ", e.what()));
  }
  return SpatialIndex(std::move(impl));
}

absl::StatusOr<SpatialIndex> SpatialIndex::BuildFromPoses(absl::Span<const Pose2> poses,
                                                          const SpatialIndexOptions& options) {
  std::vector<Eigen::Vector2d> points;
  points.reserve(poses.size());
  for (const Pose2& pose : poses) points.emplace_back(pose.x_m, pose.y_m);
  return Build(points, options);
}

absl::StatusOr<std::vector<PointNeighbor>> SpatialIndex::Nearest(double x_m, double y_m,
                                                                 int k) const {
  if (absl::Status s = CheckPosition(x_m, y_m); !s.ok()) return s;
  if (k <= 0) return absl::InvalidArgumentError(absl::StrCat("k must be positive, got ", k));
  k = std::min(k, size());
  double query[2] = {x_m, y_m};
  std::vector<size_t> ids(k);
  std::vector<double> dists(k);
  flann::Matrix<double> query_matrix(query, 1, 2);
  flann::Matrix<size_t> id_matrix(ids.data(), 1, k);
  flann::Matrix<double> dist_matrix(dists.data(), 1, k);
  try {
    impl_->tree->knnSearch(query_matrix, id_matrix, dist_matrix, k,
                           flann::SearchParams(flann::FLANN_CHECKS_UNLIMITED, /*eps=*/0.f));
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("FLANN: ", e.what()));
  }
  std::vector<PointNeighbor> result;
  result.reserve(k);
  for (size_t id : ids) {
    if (id >= static_cast<size_t>(size())) continue;
    // Recomputed from our copy so ties and values do not depend on FLANN's
    // accumulation order.
    const int i = static_cast<int>(id);
    result.push_back({i, impl_->DistanceSq(i, x_m, y_m)});
  }
  std::sort(result.begin(), result.end());
  return result;
}

absl::StatusOr<std::vector<PointNeighbor>> SpatialIndex::Radius(double x_m, double y_m,
                                                                double radius_m) const {
  if (absl::Status s = CheckPosition(x_m, y_m); !s.ok()) return s;
  if (!std::isfinite(radius_m) || radius_m < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("radius_m must be finite and >= 0, got ", radius_m));
  }
  const double radius_sq_m2 = radius_m * radius_m;
  double query[2] = {x_m, y_m};
  flann::Matrix<double> query_matrix(query, 1, 2);
  std::vector<std::vector<size_t>> ids;
  std::vector<std::vector<double>> dists;
  flann::SearchParams params(flann::FLANN_CHECKS_UNLIMITED, /*eps=*/0.f, /*sorted=*/false);
  // FLANN takes the squared radius as a float and keeps points strictly
  // inside it: pass the smallest float above radius^2 and apply the inclusive
  // bound ourselves on the double distances.
  float flann_radius = static_cast<float>(radius_sq_m2);
  while (static_cast<double>(flann_radius) <= radius_sq_m2) {
    flann_radius = std::nextafter(flann_radius, std::numeric_limits<float>::infinity());
  }
  try {
    impl_->tree->radiusSearch(query_matrix, ids, dists, flann_radius, params);
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("FLANN: ", e.what()));
  }
  std::vector<PointNeighbor> result;
  if (!ids.empty()) {
    for (size_t id : ids[0]) {
      const int i = static_cast<int>(id);
      const double d = impl_->DistanceSq(i, x_m, y_m);
      if (d <= radius_sq_m2) result.push_back({i, d});
    }
  }
  std::sort(result.begin(), result.end());
  return result;
}

}  // namespace flatvpr::query
