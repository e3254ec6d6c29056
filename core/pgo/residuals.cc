#include "core/pgo/residuals.h"

#include <cmath>

#include "core/map/route.h"

namespace flatvpr::pgo {
namespace {

// blockdiag(R(θ), 1).
Eigen::Matrix3d LiftedRotation(double theta_rad) {
  const double c = std::cos(theta_rad);
  const double s = std::sin(theta_rad);
  Eigen::Matrix3d lifted;
  lifted << c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0;
  return lifted;
}

}  // namespace

Eigen::Vector3d GeometricResidual(ResidualConvention convention, const SE2& X_a, const SE2& X_b,
                                  const SE2& Z_ab, Eigen::Matrix3d* J_a, Eigen::Matrix3d* J_b) {
  const SE2 relative = X_a.Between(X_b, J_a, J_b);
  Eigen::Vector3d residual;
  residual.head<2>() = relative.translation() - Z_ab.translation();
  residual.z() = map::NormalizeAngle(relative.theta_rad() - Z_ab.theta_rad());
  if (convention == ResidualConvention::kG2o) {
    // Rotate the translation error (and the Jacobians' rows) by R_zᵀ.
    const Eigen::Matrix2d rotation_t = Z_ab.rotation().transpose();
    residual.head<2>() = rotation_t * residual.head<2>();
    if (J_a != nullptr) J_a->topRows<2>() = rotation_t * J_a->topRows<2>();
    if (J_b != nullptr) J_b->topRows<2>() = rotation_t * J_b->topRows<2>();
  }
  return residual;
}

Eigen::Matrix3d ConvertInformation(const Eigen::Matrix3d& information, double measured_theta_rad,
                                   ResidualConvention from, ResidualConvention to) {
  if (from == to) return information;
  const Eigen::Matrix3d lifted = LiftedRotation(measured_theta_rad);
  // e_g2o = R̃ᵀ r_paper: Ω_paper = R̃ Ω_g2o R̃ᵀ, Ω_g2o = R̃ᵀ Ω_paper R̃.
  if (from == ResidualConvention::kG2o) return lifted * information * lifted.transpose();
  return lifted.transpose() * information * lifted;
}

FeatureEdgeStats ComputeFeatureEdgeStats(const Eigen::Ref<const Eigen::VectorXd>& f_a,
                                         const Eigen::Ref<const Eigen::VectorXd>& f_b) {
  const Eigen::VectorXd v = f_b - f_a;
  return FeatureEdgeStats{f_a.dot(v), v.squaredNorm()};
}

Eigen::Vector2d FeatureResidual(const SE2& X_a, const SE2& X_b, const SE2& Z_ab,
                                const Eigen::Matrix2d& position_information,
                                const FeatureEdgeStats& stats, const FeatureResidualParams& params,
                                Eigen::Matrix<double, 2, 3>* J_a, Eigen::Matrix<double, 2, 3>* J_b,
                                double* t_star) {
  const bool want_jacobians = J_a != nullptr || J_b != nullptr;
  Eigen::Matrix3d between_a;
  Eigen::Matrix3d between_b;
  const SE2 relative = X_a.Between(X_b, want_jacobians ? &between_a : nullptr,
                                   want_jacobians ? &between_b : nullptr);
  const Eigen::Vector2d t_ab = relative.translation();
  const Eigen::Vector2d weighted = position_information * t_ab;
  const double d2 = t_ab.dot(weighted);
  const double numerator = params.lambda * stats.u_dot_v + d2;
  const double denominator = params.lambda * stats.v_dot_v + d2 + params.epsilon;
  const double t_raw = numerator / denominator;
  const double t_sigmoid = 1.0 / (1.0 + std::exp(-3.0 * (t_raw - 0.5)));
  const double v_norm = std::sqrt(stats.v_dot_v);
  if (t_star != nullptr) *t_star = t_sigmoid;

  Eigen::Vector2d residual((1.0 - t_sigmoid) * v_norm,
                           map::NormalizeAngle(relative.theta_rad() - Z_ab.theta_rad()));
  if (want_jacobians) {
    // ∂ρ/∂d² = −‖v‖ · 3 t*(1 − t*) · (D − N)/D²;  ∂d²/∂t_ab = 2 W t_ab (W symmetric).
    const double drho_dd2 = -v_norm * 3.0 * t_sigmoid * (1.0 - t_sigmoid) *
                            (denominator - numerator) / (denominator * denominator);
    const Eigen::RowVector2d drho_dt = (2.0 * drho_dd2) * weighted.transpose();
    if (J_a != nullptr) {
      J_a->row(0) = drho_dt * between_a.topRows<2>();
      J_a->row(1) = between_a.row(2);
    }
    if (J_b != nullptr) {
      J_b->row(0) = drho_dt * between_b.topRows<2>();
      J_b->row(1) = between_b.row(2);
    }
  }
  return residual;
}

}  // namespace flatvpr::pgo
