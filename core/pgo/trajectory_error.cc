#include "core/pgo/trajectory_error.h"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "core/pgo/se2.h"

namespace flatvpr::pgo {

absl::StatusOr<TrajectoryError> AbsoluteTrajectoryError(const std::vector<Pose2>& estimate,
                                                        const std::vector<Pose2>& truth,
                                                        TrajectoryAlignment alignment) {
  if (estimate.empty() || estimate.size() != truth.size()) {
    return absl::InvalidArgumentError(absl::StrCat("ATE: ", estimate.size(), " estimated and ",
                                                   truth.size(),
                                                   " true poses, expected equal and non-zero"));
  }
  const size_t n = estimate.size();
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(estimate[i].x_m) || !std::isfinite(estimate[i].y_m) ||
        !std::isfinite(truth[i].x_m) || !std::isfinite(truth[i].y_m)) {
      return absl::InvalidArgumentError(absl::StrCat("ATE: pose ", i, " is not finite"));
    }
  }
  SE2 transform;
  if (alignment == TrajectoryAlignment::kRigid) {
    Eigen::Vector2d estimate_mean = Eigen::Vector2d::Zero();
    Eigen::Vector2d truth_mean = Eigen::Vector2d::Zero();
    for (size_t i = 0; i < n; ++i) {
      estimate_mean += Eigen::Vector2d(estimate[i].x_m, estimate[i].y_m);
      truth_mean += Eigen::Vector2d(truth[i].x_m, truth[i].y_m);
    }
    estimate_mean /= static_cast<double>(n);
    truth_mean /= static_cast<double>(n);
    double cos_sum = 0.0;
    double sin_sum = 0.0;
    for (size_t i = 0; i < n; ++i) {
      const Eigen::Vector2d p = Eigen::Vector2d(estimate[i].x_m, estimate[i].y_m) - estimate_mean;
      const Eigen::Vector2d q = Eigen::Vector2d(truth[i].x_m, truth[i].y_m) - truth_mean;
      cos_sum += p.x() * q.x() + p.y() * q.y();
      sin_sum += p.x() * q.y() - p.y() * q.x();
    }
    const double angle_rad =
        (cos_sum == 0.0 && sin_sum == 0.0) ? 0.0 : std::atan2(sin_sum, cos_sum);
    const Eigen::Vector2d translation =
        truth_mean - SE2(0.0, 0.0, angle_rad).rotation() * estimate_mean;
    transform = SE2(translation.x(), translation.y(), angle_rad);
  }
  TrajectoryError result;
  result.alignment = transform.ToPose2();
  const Eigen::Matrix2d rotation = transform.rotation();
  double sum = 0.0;
  double sum_squared = 0.0;
  for (size_t i = 0; i < n; ++i) {
    const Eigen::Vector2d aligned =
        rotation * Eigen::Vector2d(estimate[i].x_m, estimate[i].y_m) + transform.translation();
    const double error = (aligned - Eigen::Vector2d(truth[i].x_m, truth[i].y_m)).norm();
    sum += error;
    sum_squared += error * error;
    result.max_m = std::max(result.max_m, error);
  }
  result.mean_m = sum / static_cast<double>(n);
  result.rmse_m = std::sqrt(sum_squared / static_cast<double>(n));
  return result;
}

}  // namespace flatvpr::pgo
