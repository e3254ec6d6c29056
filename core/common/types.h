// Shared vocabulary of the numerical core: Eigen aliases, poses, sessions.
//
// Descriptor matrices are row-major, one row per frame (N x D), so that a
// C-order NPY file maps onto them without a copy and a row is one descriptor.
#ifndef FLATVPR_CORE_COMMON_TYPES_H_
#define FLATVPR_CORE_COMMON_TYPES_H_

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace flatvpr {

// N x D, one descriptor per row (float32: what is stored and searched).
template <typename Scalar>
using RowMatrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using DescriptorMatrix = RowMatrix<float>;
using DescriptorMatrixD = RowMatrix<double>;
using Descriptor = Eigen::VectorXf;

// A planar pose in the map frame: metres and radians (yaw, counter-clockwise).
struct Pose2 {
  double x_m = 0.0;
  double y_m = 0.0;
  double theta_rad = 0.0;
};

// The motion from `from` to `to` in `from`'s frame (an odometry increment):
// R(−θ_from)·(p_to − p_from) and the heading change wrapped to (−π, π].
inline Pose2 RelativePose(const Pose2& from, const Pose2& to) {
  const double dx = to.x_m - from.x_m, dy = to.y_m - from.y_m;
  const double c = std::cos(from.theta_rad), s = std::sin(from.theta_rad);
  const double dtheta = to.theta_rad - from.theta_rad;
  return {c * dx + s * dy, -s * dx + c * dy, std::atan2(std::sin(dtheta), std::cos(dtheta))};
}

// One traversal of the route: a frame per pose, row i of `descriptors` belongs
// to poses[i]. Odometry, when present, has one entry per frame: the motion
// since the previous frame expressed in the previous frame's coordinates
// (entry 0 is the identity).
struct Session {
  std::string name;
  std::vector<double> timestamps_s;
  std::vector<Pose2> poses;
  DescriptorMatrix descriptors;
  std::vector<Pose2> odometry;  // empty when the session has none

  int num_frames() const { return static_cast<int>(poses.size()); }
  int descriptor_dim() const { return static_cast<int>(descriptors.cols()); }
};

}  // namespace flatvpr

#endif  // FLATVPR_CORE_COMMON_TYPES_H_
