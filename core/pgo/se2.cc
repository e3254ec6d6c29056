#include "core/pgo/se2.h"

#include <cmath>

#include "core/map/route.h"

namespace flatvpr::pgo {

SE2::SE2(double x_m, double y_m, double theta_rad)
    : x_m_(x_m), y_m_(y_m), theta_rad_(map::NormalizeAngle(theta_rad)) {}

Eigen::Matrix2d SE2::rotation() const {
  const double c = std::cos(theta_rad_);
  const double s = std::sin(theta_rad_);
  Eigen::Matrix2d rotation;
  rotation << c, -s, s, c;
  return rotation;
}

SE2 SE2::Compose(const SE2& other, Eigen::Matrix3d* J_this, Eigen::Matrix3d* J_other) const {
  const double c = std::cos(theta_rad_);
  const double s = std::sin(theta_rad_);
  const double ox = other.x_m_;
  const double oy = other.y_m_;
  if (J_this != nullptr) {
    *J_this << 1.0, 0.0, -s * ox - c * oy,  //
        0.0, 1.0, c * ox - s * oy,          //
        0.0, 0.0, 1.0;
  }
  if (J_other != nullptr) {
    *J_other << c, -s, 0.0,  //
        s, c, 0.0,           //
        0.0, 0.0, 1.0;
  }
  return SE2(x_m_ + c * ox - s * oy, y_m_ + s * ox + c * oy, theta_rad_ + other.theta_rad_);
}

SE2 SE2::Inverse(Eigen::Matrix3d* J) const {
  const double c = std::cos(theta_rad_);
  const double s = std::sin(theta_rad_);
  if (J != nullptr) {
    *J << -c, -s, s * x_m_ - c * y_m_,  //
        s, -c, c * x_m_ + s * y_m_,     //
        0.0, 0.0, -1.0;
  }
  return SE2(-c * x_m_ - s * y_m_, s * x_m_ - c * y_m_, -theta_rad_);
}

SE2 SE2::Between(const SE2& other, Eigen::Matrix3d* J_this, Eigen::Matrix3d* J_other) const {
  const double c = std::cos(theta_rad_);
  const double s = std::sin(theta_rad_);
  const double dx = other.x_m_ - x_m_;
  const double dy = other.y_m_ - y_m_;
  // R_thisᵀ (t_other − t_this), and its derivative in θ_this.
  const double local_x = c * dx + s * dy;
  const double local_y = -s * dx + c * dy;
  if (J_this != nullptr) {
    *J_this << -c, -s, local_y,  //
        s, -c, -local_x,         //
        0.0, 0.0, -1.0;
  }
  if (J_other != nullptr) {
    *J_other << c, s, 0.0,  //
        -s, c, 0.0,         //
        0.0, 0.0, 1.0;
  }
  return SE2(local_x, local_y, other.theta_rad_ - theta_rad_);
}

}  // namespace flatvpr::pgo
