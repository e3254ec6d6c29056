#include "core/mcl/route_observation_model.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>
#include <utility>

#include "absl/strings/str_cat.h"

namespace flatvpr::mcl {
namespace {

// The point (dx, dy) from a segment's start projected onto the segment of
// direction (ex, ey), 1/length² inv_l2: its squared distance, and in *along
// its clamped parameter in [0, 1].
inline double ProjectOntoSegment(double dx, double dy, double ex, double ey, double inv_l2,
                                 double* along) {
  const double t = std::clamp((dx * ex + dy * ey) * inv_l2, 0.0, 1.0);
  const double rx = dx - t * ex;
  const double ry = dy - t * ey;
  *along = t;
  return rx * rx + ry * ry;
}

}  // namespace

absl::Status RouteObservationModelOptions::Validate() const {
  if (!std::isfinite(grid_cell_m) || grid_cell_m <= 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "route observation model: grid_cell_m must be finite and > 0, got ", grid_cell_m));
  }
  if (!std::isfinite(grid_padding_m) || grid_padding_m < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "route observation model: grid_padding_m must be finite and >= 0, got ", grid_padding_m));
  }
  if (max_grid_cells < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("route observation model: max_grid_cells must be >= 1, got ", max_grid_cells));
  }
  return absl::OkStatus();
}

absl::StatusOr<RouteObservationModel> RouteObservationModel::Create(
    map::SparseMap map, const RouteObservationModelOptions& options) {
  if (absl::Status status = options.Validate(); !status.ok()) return status;
  return RouteObservationModel(std::move(map), options);
}

RouteObservationModel::RouteObservationModel(map::SparseMap map,
                                             const RouteObservationModelOptions& options)
    : map_(std::move(map)) {
  const int num_anchors = map_.num_anchors();
  anchor_s_m_.reserve(num_anchors);
  for (const map::Anchor& anchor : map_.anchors()) anchor_s_m_.push_back(anchor.arc_length_m);
  anchors_ = map_.anchor_descriptors().cast<double>();
  anchor_deltas_ = anchors_.bottomRows(num_anchors - 1) - anchors_.topRows(num_anchors - 1);
  delta_sq_norm_.resize(num_anchors - 1);
  for (int j = 0; j + 1 < num_anchors; ++j) delta_sq_norm_[j] = anchor_deltas_.row(j).squaredNorm();

  const std::vector<Pose2>& vertices = map_.polyline().vertices();
  const std::vector<double>& vertex_s = map_.polyline().arc_lengths_m();
  extent_min_m_ = Eigen::Vector2d(vertices[0].x_m, vertices[0].y_m);
  extent_max_m_ = extent_min_m_;
  for (const Pose2& v : vertices) {
    extent_min_m_ = extent_min_m_.cwiseMin(Eigen::Vector2d(v.x_m, v.y_m));
    extent_max_m_ = extent_max_m_.cwiseMax(Eigen::Vector2d(v.x_m, v.y_m));
  }
  segments_.resize(vertices.size() - 1);
  for (size_t k = 0; k + 1 < vertices.size(); ++k) {
    PolylineSegment& segment = segments_[k];
    segment.x0 = vertices[k].x_m;
    segment.y0 = vertices[k].y_m;
    segment.ex = vertices[k + 1].x_m - vertices[k].x_m;
    segment.ey = vertices[k + 1].y_m - vertices[k].y_m;
    const double length_sq = segment.ex * segment.ex + segment.ey * segment.ey;
    segment.inv_length_sq = length_sq > 0.0 ? 1.0 / length_sq : 0.0;
    segment.s0_m = vertex_s[k];
    segment.ds_m = vertex_s[k + 1] - vertex_s[k];
    const auto upper = std::upper_bound(anchor_s_m_.begin(), anchor_s_m_.end(), segment.s0_m);
    segment.first_anchor_segment =
        std::clamp(static_cast<int>(upper - anchor_s_m_.begin()) - 1, 0, num_anchors - 2);
  }
  BuildGrid(options);
}

void RouteObservationModel::BuildGrid(const RouteObservationModelOptions& options) {
  grid_origin_m_ = extent_min_m_ - Eigen::Vector2d::Constant(options.grid_padding_m);
  const Eigen::Vector2d size_m =
      extent_max_m_ - extent_min_m_ + Eigen::Vector2d::Constant(2.0 * options.grid_padding_m);
  grid_cell_m_ = options.grid_cell_m;
  while (true) {
    grid_nx_ = std::max(1, static_cast<int>(std::ceil(size_m.x() / grid_cell_m_)));
    grid_ny_ = std::max(1, static_cast<int>(std::ceil(size_m.y() / grid_cell_m_)));
    if (static_cast<double>(grid_nx_) * grid_ny_ <= options.max_grid_cells) break;
    grid_cell_m_ *= 1.25;
  }
  inv_grid_cell_ = 1.0 / grid_cell_m_;

  // Two levels: blocks of kBlock × kBlock cells list the candidates of the
  // block (a superset of those of each of its cells, the criterion being
  // conservative), and each cell keeps those of its block's candidates that
  // pass for the cell. Cost ~ (blocks·segments + cells·block candidates).
  constexpr int kBlock = 16;
  const int num_segments = static_cast<int>(segments_.size());
  std::vector<int> all_segments(num_segments);
  for (int k = 0; k < num_segments; ++k) all_segments[k] = k;
  std::vector<double> distance;
  std::vector<int> block_candidates;
  std::vector<int> candidates;
  // For the grid-aligned square of `cells` cells starting at cell (ix, iy),
  // writes to *out those of `pool` that can be nearest to a point of it.
  const auto select = [&](int ix, int iy, int cells, const std::vector<int>& pool,
                          std::vector<int>* out) {
    const double edge = cells * grid_cell_m_;
    const double cx = grid_origin_m_.x() + ix * grid_cell_m_ + 0.5 * edge;
    const double cy = grid_origin_m_.y() + iy * grid_cell_m_ + 0.5 * edge;
    const double half_diagonal = 0.5 * std::sqrt(2.0) * edge;
    distance.resize(pool.size());
    double min_distance = std::numeric_limits<double>::infinity();
    for (size_t i = 0; i < pool.size(); ++i) {
      double u = 0.0;
      distance[i] = std::sqrt(SegmentDistanceSq(pool[i], cx, cy, &u));
      min_distance = std::min(min_distance, distance[i]);
    }
    // The margin absorbs rounding in the distances.
    const double bound = min_distance + 2.0 * half_diagonal + 1e-9 * (1.0 + min_distance);
    out->clear();
    for (size_t i = 0; i < pool.size(); ++i) {
      if (distance[i] <= bound) out->push_back(pool[i]);
    }
  };

  // A segment can be nearest to some point p of a square (centre c, half
  // diagonal h) only if d(c, seg) ≤ min_k d(c, k) + 2h: for any p in it,
  // d(p, nearest) ≤ min_k d(c, k) + h and d(p, seg) ≥ d(c, seg) − h.
  const size_t num_cells = static_cast<size_t>(grid_nx_) * grid_ny_;
  std::vector<std::vector<Candidate>> per_cell(num_cells);
  for (int by = 0; by < grid_ny_; by += kBlock) {
    for (int bx = 0; bx < grid_nx_; bx += kBlock) {
      select(bx, by, kBlock, all_segments, &block_candidates);
      for (int iy = by; iy < std::min(by + kBlock, grid_ny_); ++iy) {
        for (int ix = bx; ix < std::min(bx + kBlock, grid_nx_); ++ix) {
          select(ix, iy, 1, block_candidates, &candidates);
          std::vector<Candidate>& cell = per_cell[static_cast<size_t>(iy) * grid_nx_ + ix];
          for (const int k : candidates) {
            const PolylineSegment& s = segments_[k];
            cell.push_back({s.x0, s.y0, s.ex, s.ey, s.inv_length_sq, k});
          }
        }
      }
    }
  }
  cell_begin_.assign(num_cells + 1, 0);
  cell_candidates_.clear();
  for (size_t cell = 0; cell < num_cells; ++cell) {
    cell_candidates_.insert(cell_candidates_.end(), per_cell[cell].begin(), per_cell[cell].end());
    cell_begin_[cell + 1] = static_cast<int>(cell_candidates_.size());
  }
}

double RouteObservationModel::SegmentDistanceSq(int k, double x, double y, double* u) const {
  const PolylineSegment& segment = segments_[k];
  return ProjectOntoSegment(x - segment.x0, y - segment.y0, segment.ex, segment.ey,
                            segment.inv_length_sq, u);
}

template <bool kView>
void RouteObservationModel::ProjectNearest(double x, double y, double hx, double hy,
                                           Nearest* nearest, Nearest* view) const {
  const double fx = (x - grid_origin_m_.x()) * inv_grid_cell_;
  const double fy = (y - grid_origin_m_.y()) * inv_grid_cell_;
  Nearest best, best_view;
  best.segment = 0;  // as ever, when no candidate is nearer than infinity
  const auto consider = [&](int k, double x0, double y0, double ex, double ey, double inv_l2) {
    double along = 0.0;
    const double d2 = ProjectOntoSegment(x - x0, y - y0, ex, ey, inv_l2, &along);
    // Strictly smaller: ties keep the lower segment id (candidates are sorted).
    const bool closer = d2 < best.distance_sq;
    best.distance_sq = closer ? d2 : best.distance_sq;
    best.segment = closer ? k : best.segment;
    best.u = closer ? along : best.u;
    if constexpr (kView) {
      if (ex * hx + ey * hy >= 0.0 && d2 < best_view.distance_sq) best_view = {k, along, d2};
    }
  };
  if (fx >= 0.0 && fy >= 0.0 && fx < grid_nx_ && fy < grid_ny_) {
    const size_t cell = static_cast<size_t>(fy) * grid_nx_ + static_cast<size_t>(fx);
    const Candidate* candidate = cell_candidates_.data() + cell_begin_[cell];
    const Candidate* const end = cell_candidates_.data() + cell_begin_[cell + 1];
    for (; candidate != end; ++candidate) {
      consider(candidate->segment, candidate->x0, candidate->y0, candidate->ex, candidate->ey,
               candidate->inv_length_sq);
    }
  } else {
    for (int k = 0; k < static_cast<int>(segments_.size()); ++k) {
      const PolylineSegment& s = segments_[k];
      consider(k, s.x0, s.y0, s.ex, s.ey, s.inv_length_sq);
    }
  }
  *nearest = best;
  if constexpr (kView) *view = best_view;
}

void RouteObservationModel::ProjectInto(double x, double y, int* segment, double* u,
                                        double* distance_sq) const {
  Nearest nearest;
  ProjectNearest<false>(x, y, 0.0, 0.0, &nearest, nullptr);
  *segment = nearest.segment;
  *u = nearest.u;
  *distance_sq = nearest.distance_sq;
}

RouteObservationModel::AnchorCoordinate RouteObservationModel::AnchorAt(
    const PolylineSegment& segment, double s_m) const {
  const int last_segment = static_cast<int>(anchor_s_m_.size()) - 2;
  AnchorCoordinate coordinate;
  if (s_m <= anchor_s_m_.front()) {
    coordinate.segment = 0;
    coordinate.t = 0.0;
    return coordinate;  // clamped: dt/ds = 0
  }
  if (s_m >= anchor_s_m_.back()) {
    coordinate.segment = last_segment;
    coordinate.t = 1.0;
    return coordinate;
  }
  int j = segment.first_anchor_segment;
  while (j < last_segment && s_m >= anchor_s_m_[j + 1]) ++j;
  while (j > 0 && s_m < anchor_s_m_[j]) --j;  // only for s below the segment's start
  const double inv_ds = 1.0 / (anchor_s_m_[j + 1] - anchor_s_m_[j]);
  coordinate.segment = j;
  coordinate.t = std::clamp((s_m - anchor_s_m_[j]) * inv_ds, 0.0, 1.0);
  coordinate.dt_ds = inv_ds;
  return coordinate;
}

RouteProjection RouteObservationModel::Project(const Eigen::Vector2d& position_m) const {
  assert(position_m.allFinite());
  RouteProjection projection;
  double distance_sq = 0.0;
  ProjectInto(position_m.x(), position_m.y(), &projection.polyline_segment, &projection.u,
              &distance_sq);
  const PolylineSegment& segment = segments_[projection.polyline_segment];
  projection.arc_length_m = segment.s0_m + projection.u * segment.ds_m;
  projection.distance_m = std::sqrt(distance_sq);
  if (projection.u > 0.0 && projection.u < 1.0) {
    projection.arc_length_gradient =
        (segment.ds_m * segment.inv_length_sq) * Eigen::Vector2d(segment.ex, segment.ey);
  }
  return projection;
}

Eigen::VectorXd RouteObservationModel::PredictDescriptor(const Eigen::Vector2d& position_m,
                                                         Eigen::MatrixX2d* jacobian) const {
  const RouteProjection projection = Project(position_m);
  const AnchorCoordinate anchor =
      AnchorAt(segments_[projection.polyline_segment], projection.arc_length_m);
  const int j = anchor.segment;
  Eigen::VectorXd z =
      (1.0 - anchor.t) * anchors_.row(j).transpose() + anchor.t * anchors_.row(j + 1).transpose();
  if (jacobian != nullptr) {
    *jacobian = (anchor_deltas_.row(j).transpose() * anchor.dt_ds) *
                projection.arc_length_gradient.transpose();
  }
  return z;
}

absl::StatusOr<ObservationTerms> RouteObservationModel::PrepareObservation(
    const Eigen::VectorXf& z_obs) const {
  if (z_obs.size() != descriptor_dim()) {
    return absl::InvalidArgumentError(
        absl::StrCat("observation has dimension ", z_obs.size(), ", the map ", descriptor_dim()));
  }
  for (Eigen::Index i = 0; i < z_obs.size(); ++i) {
    if (!std::isfinite(z_obs[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat("observation value ", i, " is not finite: ", z_obs[i]));
    }
  }
  const Eigen::RowVectorXd q = z_obs.cast<double>().transpose();
  const int num_segments = map_.num_segments();
  ObservationTerms terms;
  terms.a.resize(num_segments);
  terms.b.resize(num_segments);
  terms.c = delta_sq_norm_;
  for (int j = 0; j < num_segments; ++j) {
    const Eigen::RowVectorXd r = q - anchors_.row(j);
    terms.a[j] = r.squaredNorm();
    terms.b[j] = r.dot(anchor_deltas_.row(j));
  }
  terms.mean_residual_sq = MeanSquaredResidual(terms);
  return terms;
}

double RouteObservationModel::SquaredResidual(const ObservationTerms& terms,
                                              const Eigen::Vector2d& position_m,
                                              Eigen::Vector2d* gradient) const {
  const PositionResidual residual = Evaluate(terms, position_m, gradient != nullptr);
  if (gradient != nullptr) *gradient = residual.residual_gradient;
  return residual.residual_sq;
}

void RouteObservationModel::DescriptorTerms(const ObservationTerms& terms, int k, double u,
                                            bool gradients, PositionResidual* out) const {
  const PolylineSegment& segment = segments_[k];
  const AnchorCoordinate anchor = AnchorAt(segment, segment.s0_m + u * segment.ds_m);
  const int j = anchor.segment;
  const double t = anchor.t;
  out->residual_sq = std::max(0.0, terms.a[j] - 2.0 * t * terms.b[j] + t * t * terms.c[j]);
  if (gradients && u > 0.0 && u < 1.0) {
    const double scale =
        2.0 * (t * terms.c[j] - terms.b[j]) * anchor.dt_ds * segment.ds_m * segment.inv_length_sq;
    out->residual_gradient = scale * Eigen::Vector2d(segment.ex, segment.ey);
  }
}

Eigen::Vector2d RouteObservationModel::LateralGradient(int k, double u,
                                                       const Eigen::Vector2d& position_m) const {
  const PolylineSegment& segment = segments_[k];
  return 2.0 * Eigen::Vector2d(position_m.x() - (segment.x0 + u * segment.ex),
                               position_m.y() - (segment.y0 + u * segment.ey));
}

PositionResidual RouteObservationModel::Evaluate(const ObservationTerms& terms,
                                                 const Eigen::Vector2d& position_m,
                                                 bool gradients) const {
  int k = 0;
  double u = 0.0;
  PositionResidual out;
  ProjectInto(position_m.x(), position_m.y(), &k, &u, &out.lateral_sq_m2);
  DescriptorTerms(terms, k, u, gradients, &out);
  if (gradients) out.lateral_gradient = LateralGradient(k, u, position_m);
  return out;
}

PositionResidual RouteObservationModel::Evaluate(const ObservationTerms& terms,
                                                 const Eigen::Vector2d& position_m, bool gradients,
                                                 const Eigen::Vector2d& heading,
                                                 double view_radius_m) const {
  Nearest nearest, view;
  ProjectNearest<true>(position_m.x(), position_m.y(), heading.x(), heading.y(), &nearest, &view);
  PositionResidual out;
  out.lateral_sq_m2 = nearest.distance_sq;
  const double reach = std::sqrt(nearest.distance_sq) + view_radius_m;
  if (view.segment >= 0 && view.distance_sq <= reach * reach) {
    DescriptorTerms(terms, view.segment, view.u, gradients, &out);
  } else {
    out.residual_sq = terms.mean_residual_sq;
  }
  if (gradients) out.lateral_gradient = LateralGradient(nearest.segment, nearest.u, position_m);
  return out;
}

double RouteObservationModel::MeanSquaredResidual(const ObservationTerms& terms) const {
  double sum = 0.0;
  for (size_t j = 0; j + 1 < anchor_s_m_.size(); ++j) {
    sum += (anchor_s_m_[j + 1] - anchor_s_m_[j]) * (terms.a[j] - terms.b[j] + terms.c[j] / 3.0);
  }
  return std::max(0.0, sum / (anchor_s_m_.back() - anchor_s_m_.front()));
}

double RouteObservationModel::SquaredResidualAtArcLength(const ObservationTerms& terms,
                                                         double s_m) const {
  const int last_segment = static_cast<int>(anchor_s_m_.size()) - 2;
  const auto upper = std::upper_bound(anchor_s_m_.begin(), anchor_s_m_.end(), s_m);
  const int j = std::clamp(static_cast<int>(upper - anchor_s_m_.begin()) - 1, 0, last_segment);
  const double t =
      std::clamp((s_m - anchor_s_m_[j]) / (anchor_s_m_[j + 1] - anchor_s_m_[j]), 0.0, 1.0);
  return std::max(0.0, terms.a[j] - 2.0 * t * terms.b[j] + t * t * terms.c[j]);
}

}  // namespace flatvpr::mcl
