// The route as a polyline parameterised by arc length (DESIGN.md §1, §4).
//
// Arc length s is the cumulative 2-D path length of the poses, in metres:
//
//   s_0 = 0,   s_i = s_{i−1} + ‖(x_i, y_i) − (x_{i−1}, y_{i−1})‖
//
// Between two consecutive vertices i, i+1 the route is linear in s:
//
//   p(s) = (1 − t)·p_i + t·p_{i+1},   t = (s − s_i) / (s_{i+1} − s_i)
//   θ(s) = NormalizeAngle(θ_i + t·NormalizeAngle(θ_{i+1} − θ_i))   (shortest way round)
//
// A simplified route (Douglas–Peucker) keeps the arc lengths its vertices had
// on the original route, so that "the place at s metres" names the same place
// on both.
#ifndef FLATVPR_CORE_MAP_ROUTE_H_
#define FLATVPR_CORE_MAP_ROUTE_H_

#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "core/common/types.h"

namespace flatvpr::map {

// Wraps an angle to (−π, π]. Every heading in this module goes through it.
// TODO(lead): move to core/common once the SE(2) module owns one for all.
double NormalizeAngle(double angle_rad);

// Cumulative 2-D path length of `poses` (headings ignored): s[0] = 0, metres.
// Empty input gives an empty result.
std::vector<double> ArcLengths(const std::vector<Pose2>& poses);

// An immutable polyline of poses with non-decreasing arc lengths. Value type;
// const methods are safe to call concurrently.
class Route {
 public:
  // A route through `poses`, arc lengths from ArcLengths(). InvalidArgument
  // when there are fewer than 2 poses or a value is not finite.
  static absl::StatusOr<Route> Create(std::vector<Pose2> poses);
  // A route through `poses` with the given arc lengths (e.g. those the
  // vertices have on a longer, original route). InvalidArgument when the
  // sizes differ, there are fewer than 2 vertices, a value is not finite, or
  // the arc lengths decrease anywhere. Equal consecutive arc lengths (a
  // stationary robot) are allowed.
  static absl::StatusOr<Route> Create(std::vector<Pose2> poses, std::vector<double> arc_length_m);

  int num_vertices() const { return static_cast<int>(poses_.size()); }
  const std::vector<Pose2>& vertices() const { return poses_; }
  const std::vector<double>& arc_lengths_m() const { return arc_length_m_; }
  double start_arc_length_m() const { return arc_length_m_.front(); }
  double end_arc_length_m() const { return arc_length_m_.back(); }
  // end − start: 0 … L when built from poses.
  double total_length_m() const { return end_arc_length_m() - start_arc_length_m(); }

  // The pose at arc length `s_m` (clamped to [start, end]), interpolated as in
  // the header comment. O(log n).
  Pose2 PoseAtArcLength(double s_m) const;

  // Douglas–Peucker simplification with the synchronised distance: a vertex i
  // is dropped only when ‖p_i − p̂(s_i)‖ ≤ tolerance_m, where p̂ is the
  // simplified route's position at the vertex's arc length. Since both routes
  // are linear in s between original vertices, this bounds
  // ‖p(s) − p̂(s)‖ ≤ tolerance_m for every s. First and last vertices are kept;
  // kept vertices keep their poses and arc lengths. Iterative (an explicit
  // stack), so long routes cannot overflow the call stack. Headings of the
  // simplified route are those of the kept vertices, not bounded by the
  // tolerance. InvalidArgument when tolerance_m is negative or not finite.
  absl::StatusOr<Route> SimplifiedPolyline(double tolerance_m) const;

 private:
  Route(std::vector<Pose2> poses, std::vector<double> arc_length_m)
      : poses_(std::move(poses)), arc_length_m_(std::move(arc_length_m)) {}

  std::vector<Pose2> poses_;
  std::vector<double> arc_length_m_;
};

}  // namespace flatvpr::map

#endif  // FLATVPR_CORE_MAP_ROUTE_H_
