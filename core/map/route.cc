#include "core/map/route.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace flatvpr::map {
namespace {

bool IsFinite(const Pose2& pose) {
  return std::isfinite(pose.x_m) && std::isfinite(pose.y_m) && std::isfinite(pose.theta_rad);
}

// Index i of the vertex that starts the segment holding s: s_i ≤ s < s_{i+1},
// clamped to [0, n − 2]. With repeated arc lengths the last of the equal
// vertices starts the segment, so the segment has positive length if any does.
int SegmentIndex(const std::vector<double>& arc_length_m, double s_m) {
  const auto upper = std::upper_bound(arc_length_m.begin(), arc_length_m.end(), s_m);
  const int index = static_cast<int>(upper - arc_length_m.begin()) - 1;
  return std::clamp(index, 0, static_cast<int>(arc_length_m.size()) - 2);
}

// ‖p_i − p̂(s_i)‖² with p̂ the chord from vertex `first` to `last`,
// parameterised by arc length.
double SynchronisedSquaredDistance(const std::vector<Pose2>& poses,
                                   const std::vector<double>& arc_length_m, int first, int last,
                                   int i) {
  const double span_m = arc_length_m[last] - arc_length_m[first];
  const double t = span_m > 0.0 ? (arc_length_m[i] - arc_length_m[first]) / span_m : 0.0;
  const double x = (1.0 - t) * poses[first].x_m + t * poses[last].x_m;
  const double y = (1.0 - t) * poses[first].y_m + t * poses[last].y_m;
  const double dx = poses[i].x_m - x;
  const double dy = poses[i].y_m - y;
  return dx * dx + dy * dy;
}

}  // namespace

double NormalizeAngle(double angle_rad) {
  // Already in (−π, π]: itself (what the remainder below gives), without the
  // remainder's cost (MCL normalises every particle's heading per update).
  if (angle_rad > -std::numbers::pi && angle_rad <= std::numbers::pi) return angle_rad;
  constexpr double kTwoPi = 2.0 * std::numbers::pi;
  double wrapped = std::remainder(angle_rad, kTwoPi);  // [−π, π]
  if (wrapped <= -std::numbers::pi) wrapped += kTwoPi;
  return wrapped;
}

std::vector<double> ArcLengths(const std::vector<Pose2>& poses) {
  std::vector<double> arc_length_m(poses.size(), 0.0);
  for (size_t i = 1; i < poses.size(); ++i) {
    arc_length_m[i] = arc_length_m[i - 1] +
                      std::hypot(poses[i].x_m - poses[i - 1].x_m, poses[i].y_m - poses[i - 1].y_m);
  }
  return arc_length_m;
}

absl::StatusOr<Route> Route::Create(std::vector<Pose2> poses) {
  std::vector<double> arc_length_m = ArcLengths(poses);
  return Create(std::move(poses), std::move(arc_length_m));
}

absl::StatusOr<Route> Route::Create(std::vector<Pose2> poses, std::vector<double> arc_length_m) {
  if (poses.size() != arc_length_m.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat("route: ", poses.size(), " poses but ", arc_length_m.size(), " arc lengths"));
  }
  if (poses.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("route: needs at least 2 vertices, got ", poses.size()));
  }
  for (size_t i = 0; i < poses.size(); ++i) {
    if (!IsFinite(poses[i]) || !std::isfinite(arc_length_m[i])) {
      return absl::InvalidArgumentError(absl::StrCat("route: vertex ", i, " is not finite"));
    }
    if (i > 0 && arc_length_m[i] < arc_length_m[i - 1]) {
      return absl::InvalidArgumentError(absl::StrCat("route: arc length decreases at vertex ", i,
                                                     " (", arc_length_m[i - 1], " -> ",
                                                     arc_length_m[i], ")"));
    }
  }
  return Route(std::move(poses), std::move(arc_length_m));
}

Pose2 Route::PoseAtArcLength(double s_m) const {
  s_m = std::clamp(s_m, start_arc_length_m(), end_arc_length_m());
  const int a = SegmentIndex(arc_length_m_, s_m);
  const double span_m = arc_length_m_[a + 1] - arc_length_m_[a];
  const double t = span_m > 0.0 ? std::clamp((s_m - arc_length_m_[a]) / span_m, 0.0, 1.0) : 0.0;
  const Pose2& pa = poses_[a];
  const Pose2& pb = poses_[a + 1];
  Pose2 pose;
  pose.x_m = (1.0 - t) * pa.x_m + t * pb.x_m;
  pose.y_m = (1.0 - t) * pa.y_m + t * pb.y_m;
  pose.theta_rad = NormalizeAngle(pa.theta_rad + t * NormalizeAngle(pb.theta_rad - pa.theta_rad));
  return pose;
}

absl::StatusOr<Route> Route::SimplifiedPolyline(double tolerance_m) const {
  if (!std::isfinite(tolerance_m) || tolerance_m < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "route simplification: tolerance_m must be finite and >= 0, got ", tolerance_m));
  }
  const int n = num_vertices();
  const double tolerance_sq = tolerance_m * tolerance_m;
  std::vector<bool> keep(n, false);
  keep.front() = true;
  keep.back() = true;
  std::vector<std::pair<int, int>> stack = {{0, n - 1}};
  while (!stack.empty()) {
    const auto [first, last] = stack.back();
    stack.pop_back();
    double worst_sq = -1.0;
    int worst = -1;
    for (int i = first + 1; i < last; ++i) {
      const double d_sq = SynchronisedSquaredDistance(poses_, arc_length_m_, first, last, i);
      if (d_sq > worst_sq) {
        worst_sq = d_sq;
        worst = i;
      }
    }
    if (worst >= 0 && worst_sq > tolerance_sq) {
      keep[worst] = true;
      stack.emplace_back(first, worst);
      stack.emplace_back(worst, last);
    }
  }
  std::vector<Pose2> poses;
  std::vector<double> arc_length_m;
  for (int i = 0; i < n; ++i) {
    if (!keep[i]) continue;
    poses.push_back(poses_[i]);
    arc_length_m.push_back(arc_length_m_[i]);
  }
  return Route(std::move(poses), std::move(arc_length_m));
}

}  // namespace flatvpr::map
