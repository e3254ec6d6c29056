// SE(2): the one planar rigid-motion type of the pose-graph module.
//
// A pose X = (t, θ) with t = (x, y) in metres and θ in radians, acting on a
// point p of its own frame as X·p = R(θ) p + t, R(θ) = [c −s; s c]:
//
//   compose   A∘B      = (t_A + R_A t_B,      θ_A + θ_B)
//   inverse   A⁻¹      = (−R_Aᵀ t_A,          −θ_A)
//   between   A⁻¹∘B    = (R_Aᵀ (t_B − t_A),   θ_B − θ_A)     (B seen from A)
//
// Every angle goes through map::NormalizeAngle (wrapped to (−π, π]).
//
// Jacobians are with respect to the coordinates (x, y, θ) of the arguments,
// which is also the chart in which the solver updates poses (Retract: the
// additive update x ⊞ δ = (x + δx, y + δy, NormalizeAngle(θ + δθ)), as g2o's
// VertexSE2::oplus and Ceres's pose_graph_2d example). They are optional
// out-parameters (nullptr = not wanted). Value type; thread-compatible.
#ifndef FLATVPR_CORE_PGO_SE2_H_
#define FLATVPR_CORE_PGO_SE2_H_

#include <Eigen/Core>

#include "core/common/types.h"

namespace flatvpr::pgo {

class SE2 {
 public:
  SE2() = default;
  // The angle is wrapped to (−π, π].
  SE2(double x_m, double y_m, double theta_rad);
  explicit SE2(const Pose2& pose) : SE2(pose.x_m, pose.y_m, pose.theta_rad) {}
  // (x, y, θ) → pose; θ wrapped.
  static SE2 FromVector(const Eigen::Vector3d& xytheta) {
    return SE2(xytheta.x(), xytheta.y(), xytheta.z());
  }

  double x_m() const { return x_m_; }
  double y_m() const { return y_m_; }
  double theta_rad() const { return theta_rad_; }
  Eigen::Vector2d translation() const { return Eigen::Vector2d(x_m_, y_m_); }
  Eigen::Matrix2d rotation() const;
  Pose2 ToPose2() const { return Pose2{x_m_, y_m_, theta_rad_}; }
  // (x, y, θ): for g2o's EdgeSE2 this is the "log" of the error pose (g2o
  // uses the coordinates, not the exponential-map logarithm).
  Eigen::Vector3d ToVector() const { return Eigen::Vector3d(x_m_, y_m_, theta_rad_); }

  // this∘other; J_this = ∂/∂this, J_other = ∂/∂other (3×3).
  SE2 Compose(const SE2& other, Eigen::Matrix3d* J_this = nullptr,
              Eigen::Matrix3d* J_other = nullptr) const;
  // this⁻¹; J = ∂/∂this.
  SE2 Inverse(Eigen::Matrix3d* J = nullptr) const;
  // this⁻¹∘other: `other` expressed in this pose's frame.
  SE2 Between(const SE2& other, Eigen::Matrix3d* J_this = nullptr,
              Eigen::Matrix3d* J_other = nullptr) const;
  // this ⊞ δ (see the header comment).
  SE2 Retract(const Eigen::Vector3d& delta) const {
    return SE2(x_m_ + delta.x(), y_m_ + delta.y(), theta_rad_ + delta.z());
  }

 private:
  double x_m_ = 0.0;
  double y_m_ = 0.0;
  double theta_rad_ = 0.0;
};

}  // namespace flatvpr::pgo

#endif  // FLATVPR_CORE_PGO_SE2_H_
