// The MCL observation model on a sparse FlatVPR map (DESIGN.md §6, paper
// Supplementary B): the descriptor expected at a planar position x = (x, y),
//
//   ẑ(x) = (1 − t)·z_A + t·z_B,   t = (s(x) − s_A) / (s_B − s_A),
//
// where s(x) is the arc length of the point of the route polyline nearest to x
// and A, B are the two anchors bracketing s (K = 2 nearest anchors along the
// route; s clamped to the anchors' extent). On polyline segment k from vertex
// p_k (arc length s_k) to p_{k+1}, with e = p_{k+1} − p_k and Δs_k = s_{k+1} − s_k,
//
//   u(x) = clamp((x − p_k)·e / ‖e‖², 0, 1),   s(x) = s_k + u·Δs_k,
//   ds/dx = (Δs_k / ‖e‖²)·eᵀ   when 0 < u < 1 (the projection is interior),
//         = 0                  when it lands on a vertex,
//
// (Δs_k / ‖e‖ ≥ 1 on a simplified polyline, whose vertices keep the arc
// lengths of the original route), and dẑ/ds = (z_B − z_A)/(s_B − s_A), so
//
//   ∇_x ẑ(x) = (z_B − z_A)/(s_B − s_A) · ds/dx        (D × 2).
//
// The filter never materialises ẑ: for an observation q and anchor segment j,
// with r_j = q − z_A and Δ_j = z_B − z_A, the residual is a quadratic in t,
//
//   ‖q − ẑ‖² = a_j − 2t·b_j + t²·c_j,   a_j = ‖r_j‖², b_j = r_j·Δ_j, c_j = ‖Δ_j‖²,
//   ∇_x ‖q − ẑ‖² = 2(t·c_j − b_j)/(s_B − s_A) · ds/dx,
//
// so that one observation costs O(N_a·D) once (ObservationTerms) and each
// particle O(1) after its projection. The nearest polyline segment is found on
// a uniform grid whose cells list every segment that can be nearest to a point
// of the cell (exact; points outside the grid fall back to a scan).
//
// Immutable after Create; const methods are safe to call concurrently. Share
// one model between the filters of a map (std::shared_ptr<const …>).
#ifndef FLATVPR_CORE_MCL_ROUTE_OBSERVATION_MODEL_H_
#define FLATVPR_CORE_MCL_ROUTE_OBSERVATION_MODEL_H_

#include <Eigen/Core>
#include <limits>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/map/sparse_map.h"

namespace flatvpr::mcl {

struct RouteObservationModelOptions {
  // Edge of a cell of the nearest-segment grid, metres. Smaller cells list
  // fewer candidate segments but cost memory and build time.
  double grid_cell_m = 4.0;
  // The grid covers the polyline's bounding box grown by this much, metres;
  // positions outside it are projected by scanning every segment.
  double grid_padding_m = 100.0;
  // Upper bound on the number of grid cells; the cell edge grows to respect it.
  int max_grid_cells = 1 << 20;

  // InvalidArgument naming the first field out of range.
  absl::Status Validate() const;
};

// The point of the route polyline nearest to a position.
struct RouteProjection {
  int polyline_segment = 0;  // from vertex polyline_segment to polyline_segment + 1
  double u = 0.0;            // position along it, [0, 1]
  double arc_length_m = 0.0;
  double distance_m = 0.0;  // from the position to the route
  // ds/dx, zero when the projection lands on a vertex (u = 0 or 1).
  Eigen::Vector2d arc_length_gradient = Eigen::Vector2d::Zero();
};

// The two terms a particle's weight depends on (see monte_carlo_localizer.h):
// the descriptor residual and the squared lateral distance to the route.
struct PositionResidual {
  double residual_sq = 0.0;  // ‖z_obs − ẑ(x)‖²
  double lateral_sq_m2 = 0.0;  // d⊥², the squared distance to the polyline
  // ∇_x ‖z_obs − ẑ(x)‖² (zero on a vertex) and ∇_x d⊥² = 2(x − p(x)), p the
  // nearest point of the polyline; filled only when asked for.
  Eigen::Vector2d residual_gradient = Eigen::Vector2d::Zero();
  Eigen::Vector2d lateral_gradient = Eigen::Vector2d::Zero();
};

// Per-observation scalars of every anchor segment (see the header comment).
// Built by RouteObservationModel::PrepareObservation; tied to that model.
struct ObservationTerms {
  std::vector<double> a;  // ‖q − z_A‖²
  std::vector<double> b;  // (q − z_A)·(z_B − z_A)
  std::vector<double> c;  // ‖z_B − z_A‖²
  double mean_residual_sq = 0.0;  // MeanSquaredResidual: an uninformative e
};

class RouteObservationModel {
 public:
  // A model over `map` (copied). InvalidArgument from options.Validate().
  static absl::StatusOr<RouteObservationModel> Create(
      map::SparseMap map, const RouteObservationModelOptions& options = {});

  const map::SparseMap& map() const { return map_; }
  int descriptor_dim() const { return map_.descriptor_dim(); }
  // Bounding box of the polyline's vertices, metres (not padded).
  const Eigen::Vector2d& extent_min_m() const { return extent_min_m_; }
  const Eigen::Vector2d& extent_max_m() const { return extent_max_m_; }

  // Nearest point of the polyline to `position_m`; ties go to the lower
  // segment index. `position_m` must be finite (asserted in debug builds).
  RouteProjection Project(const Eigen::Vector2d& position_m) const;

  // ẑ(x) in double precision, and ∇_x ẑ(x) (D × 2) into *jacobian when not null.
  Eigen::VectorXd PredictDescriptor(const Eigen::Vector2d& position_m,
                                    Eigen::MatrixX2d* jacobian = nullptr) const;

  // The terms of observation `z_obs` (an adapted descriptor). InvalidArgument
  // when its dimension is not descriptor_dim() or a value is not finite.
  absl::StatusOr<ObservationTerms> PrepareObservation(const Eigen::VectorXf& z_obs) const;

  // ‖z_obs − ẑ(x)‖² from the terms, and its gradient with respect to x into
  // *gradient when not null. Equals (z_obs − PredictDescriptor(x)).squaredNorm()
  // up to rounding. O(candidate segments of x's grid cell).
  double SquaredResidual(const ObservationTerms& terms, const Eigen::Vector2d& position_m,
                         Eigen::Vector2d* gradient = nullptr) const;

  // Both terms at `position_m`, from one projection; the gradients only when
  // `gradients`.
  PositionResidual Evaluate(const ObservationTerms& terms, const Eigen::Vector2d& position_m,
                            bool gradients) const;
  // The same for a robot facing `heading` (a unit vector). The map's views
  // face its direction of travel, so the descriptor term comes from the
  // nearest segment that runs within 90° of the heading, when that lies
  // within `view_radius_m` beyond the nearest segment of all (another pass
  // of the same street, driven the robot's way); otherwise the map has no
  // view of what the robot faces and e is terms.mean_residual_sq, with zero
  // gradient. The lateral term is the nearest segment's, as above.
  PositionResidual Evaluate(const ObservationTerms& terms, const Eigen::Vector2d& position_m,
                            bool gradients, const Eigen::Vector2d& heading,
                            double view_radius_m) const;

  // The mean of ‖z_obs − ẑ(s)‖² over the anchors' extent (closed form per
  // anchor segment: a − b + c/3, weighted by the segment's length): how well
  // the route explains the observation on average. O(N_a).
  double MeanSquaredResidual(const ObservationTerms& terms) const;

  // ‖z_obs − ẑ(s)‖² at arc length `s_m` of the route (clamped to the anchors'
  // extent): the residual of a robot standing on the route. O(log N_a).
  double SquaredResidualAtArcLength(const ObservationTerms& terms, double s_m) const;

 private:
  // One polyline segment, laid out for the projection loop.
  struct PolylineSegment {
    double x0 = 0.0, y0 = 0.0;     // p_k
    double ex = 0.0, ey = 0.0;     // e = p_{k+1} − p_k
    double inv_length_sq = 0.0;    // 1 / ‖e‖², 0 for a zero-length segment
    double s0_m = 0.0;             // s_k
    double ds_m = 0.0;             // Δs_k
    int first_anchor_segment = 0;  // anchor segment that contains s_k
  };

  // A candidate of a grid cell: the segment's geometry, copied so that the
  // projection loop reads one contiguous array.
  struct Candidate {
    double x0 = 0.0, y0 = 0.0, ex = 0.0, ey = 0.0, inv_length_sq = 0.0;
    int segment = 0;
  };

  // Where an arc length lies among the anchors.
  struct AnchorCoordinate {
    int segment = 0;
    double t = 0.0;
    double dt_ds = 0.0;  // 1/(s_B − s_A), or 0 when s is clamped to the extent
  };

  RouteObservationModel(map::SparseMap map, const RouteObservationModelOptions& options);

  void BuildGrid(const RouteObservationModelOptions& options);
  // Squared distance from (x, y) to segment k and the clamped u.
  double SegmentDistanceSq(int k, double x, double y, double* u) const;
  void ProjectInto(double x, double y, int* segment, double* u, double* distance_sq) const;
  // A nearest point of the polyline: its segment (−1: none), u along it, the
  // squared distance.
  struct Nearest {
    int segment = -1;
    double u = 0.0;
    double distance_sq = std::numeric_limits<double>::infinity();
  };
  // The nearest segment to (x, y) into *nearest (one pass over the grid
  // cell's candidates); with kView, in the same pass, the nearest whose
  // direction has a non-negative dot product with (hx, hy) into *view.
  template <bool kView>
  void ProjectNearest(double x, double y, double hx, double hy, Nearest* nearest,
                      Nearest* view) const;
  // The descriptor terms of the point u along polyline segment k.
  void DescriptorTerms(const ObservationTerms& terms, int k, double u, bool gradients,
                       PositionResidual* out) const;
  // ∇_x d⊥² = 2(x − p), p the point u along polyline segment k.
  Eigen::Vector2d LateralGradient(int k, double u, const Eigen::Vector2d& position_m) const;
  AnchorCoordinate AnchorAt(const PolylineSegment& segment, double s_m) const;

  map::SparseMap map_;
  std::vector<PolylineSegment> segments_;
  std::vector<double> anchor_s_m_;     // anchor arc lengths
  DescriptorMatrixD anchors_;          // N_a × D, double
  DescriptorMatrixD anchor_deltas_;    // (N_a − 1) × D: z_B − z_A
  std::vector<double> delta_sq_norm_;  // c_j
  Eigen::Vector2d extent_min_m_;
  Eigen::Vector2d extent_max_m_;

  // Grid: cell (i, j) covers [origin + (i, j)·cell, origin + (i+1, j+1)·cell).
  Eigen::Vector2d grid_origin_m_;
  double grid_cell_m_ = 1.0;
  double inv_grid_cell_ = 1.0;
  int grid_nx_ = 0;
  int grid_ny_ = 0;
  std::vector<int> cell_begin_;             // CSR offsets, grid_nx_·grid_ny_ + 1
  std::vector<Candidate> cell_candidates_;  // candidates of every cell, by segment id
};

}  // namespace flatvpr::mcl

#endif  // FLATVPR_CORE_MCL_ROUTE_OBSERVATION_MODEL_H_
