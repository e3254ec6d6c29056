#include "core/pgo/residuals.h"

#include <cmath>
#include <functional>
#include <numbers>
#include <random>

#include "core/map/route.h"
#include "gtest/gtest.h"

namespace flatvpr::pgo {
namespace {

constexpr double kStep = 1e-6;

SE2 RandomPose(std::mt19937_64& rng, double extent_m = 5.0) {
  std::uniform_real_distribution<double> position(-extent_m, extent_m);
  std::uniform_real_distribution<double> angle(-std::numbers::pi, std::numbers::pi);
  return SE2(position(rng), position(rng), angle(rng));
}

Eigen::Matrix3d RandomInformation(std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  Eigen::Matrix3d a;
  for (int i = 0; i < 9; ++i) a(i) = normal(rng);
  return a * a.transpose() + 0.1 * Eigen::Matrix3d::Identity();
}

// Central differences of a vector function of one pose, in the (x, y, θ)
// chart; `wrap_row` (−1 for none) is an angle output that is wrapped.
template <int kRows>
Eigen::Matrix<double, kRows, 3> NumericalJacobian(
    const std::function<Eigen::Matrix<double, kRows, 1>(const SE2&)>& f, const SE2& x,
    int wrap_row) {
  Eigen::Matrix<double, kRows, 3> jacobian;
  for (int i = 0; i < 3; ++i) {
    const Eigen::Vector3d delta = Eigen::Vector3d::Unit(i) * kStep;
    Eigen::Matrix<double, kRows, 1> difference = f(x.Retract(delta)) - f(x.Retract(-delta));
    if (wrap_row >= 0) difference(wrap_row) = map::NormalizeAngle(difference(wrap_row));
    jacobian.col(i) = difference / (2.0 * kStep);
  }
  return jacobian;
}

TEST(GeometricResidual, IsZeroWhenTheEstimateAgreesWithTheMeasurement) {
  std::mt19937_64 rng(1);
  for (const ResidualConvention convention :
       {ResidualConvention::kG2o, ResidualConvention::kPaper}) {
    const SE2 X_a = RandomPose(rng);
    const SE2 X_b = RandomPose(rng);
    EXPECT_LT(GeometricResidual(convention, X_a, X_b, X_a.Between(X_b)).norm(), 1e-12);
  }
}

TEST(GeometricResidual, G2oRotatesTheTranslationErrorByTheMeasuredAngle) {
  // X_a = identity, X_b = (1, 0, 0): t_ab = (1, 0). Z = (0, 0, π/2).
  // Paper: t_ab − t_z = (1, 0); g2o: R(π/2)ᵀ (1, 0) = (0, −1). Angle: −π/2.
  const SE2 X_a;
  const SE2 X_b(1.0, 0.0, 0.0);
  const SE2 Z(0.0, 0.0, std::numbers::pi / 2);
  const Eigen::Vector3d paper = GeometricResidual(ResidualConvention::kPaper, X_a, X_b, Z);
  const Eigen::Vector3d g2o = GeometricResidual(ResidualConvention::kG2o, X_a, X_b, Z);
  EXPECT_NEAR((paper - Eigen::Vector3d(1.0, 0.0, -std::numbers::pi / 2)).norm(), 0.0, 1e-15);
  EXPECT_NEAR((g2o - Eigen::Vector3d(0.0, -1.0, -std::numbers::pi / 2)).norm(), 0.0, 1e-15);
}

TEST(GeometricResidual, G2oIsTheCoordinatesOfZInverseTimesRelativePose) {
  std::mt19937_64 rng(2);
  for (int trial = 0; trial < 20; ++trial) {
    const SE2 X_a = RandomPose(rng);
    const SE2 X_b = RandomPose(rng);
    const SE2 Z = RandomPose(rng, 1.0);
    const Eigen::Vector3d expected = Z.Inverse().Compose(X_a.Inverse().Compose(X_b)).ToVector();
    const Eigen::Vector3d e = GeometricResidual(ResidualConvention::kG2o, X_a, X_b, Z);
    EXPECT_LT((e.head<2>() - expected.head<2>()).norm(), 1e-12);
    EXPECT_NEAR(map::NormalizeAngle(e.z() - expected.z()), 0.0, 1e-12);
  }
}

TEST(GeometricResidual, JacobiansMatchCentralDifferencesInBothConventions) {
  std::mt19937_64 rng(3);
  for (const ResidualConvention convention :
       {ResidualConvention::kG2o, ResidualConvention::kPaper}) {
    for (int trial = 0; trial < 50; ++trial) {
      const SE2 X_a = RandomPose(rng);
      const SE2 X_b = RandomPose(rng);
      const SE2 Z = RandomPose(rng, 2.0);
      Eigen::Matrix3d J_a;
      Eigen::Matrix3d J_b;
      GeometricResidual(convention, X_a, X_b, Z, &J_a, &J_b);
      const Eigen::Matrix3d numeric_a = NumericalJacobian<3>(
          [&](const SE2& x) { return GeometricResidual(convention, x, X_b, Z); }, X_a, 2);
      const Eigen::Matrix3d numeric_b = NumericalJacobian<3>(
          [&](const SE2& x) { return GeometricResidual(convention, X_a, x, Z); }, X_b, 2);
      EXPECT_LT((J_a - numeric_a).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial;
      EXPECT_LT((J_b - numeric_b).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial;
    }
  }
}

TEST(ConvertInformation, GivesTheSameChi2InTheOtherConvention) {
  std::mt19937_64 rng(4);
  for (int trial = 0; trial < 20; ++trial) {
    const SE2 X_a = RandomPose(rng);
    const SE2 X_b = RandomPose(rng);
    const SE2 Z = RandomPose(rng, 2.0);
    const Eigen::Matrix3d omega_g2o = RandomInformation(rng);
    const Eigen::Matrix3d omega_paper = ConvertInformation(
        omega_g2o, Z.theta_rad(), ResidualConvention::kG2o, ResidualConvention::kPaper);
    const Eigen::Vector3d e = GeometricResidual(ResidualConvention::kG2o, X_a, X_b, Z);
    const Eigen::Vector3d r = GeometricResidual(ResidualConvention::kPaper, X_a, X_b, Z);
    EXPECT_NEAR(e.dot(omega_g2o * e), r.dot(omega_paper * r), 1e-9 * (1.0 + e.dot(omega_g2o * e)));
    const Eigen::Matrix3d back = ConvertInformation(
        omega_paper, Z.theta_rad(), ResidualConvention::kPaper, ResidualConvention::kG2o);
    EXPECT_LT((back - omega_g2o).cwiseAbs().maxCoeff(), 1e-12);
  }
}

// The paper's L2 written out with the descriptors themselves.
double ExplicitFeatureLoss(const SE2& X_a, const SE2& X_b, const SE2& Z, const Eigen::Matrix2d& W,
                           const Eigen::VectorXd& f_a, const Eigen::VectorXd& f_b, double lambda,
                           double epsilon) {
  const Eigen::VectorXd u = f_a;
  const Eigen::VectorXd v = f_b - f_a;
  const Eigen::Vector2d delta = X_a.Between(X_b).translation();
  const double d2 = delta.dot(W * delta);
  const double t_raw = (lambda * u.dot(v) + d2) / (lambda * v.dot(v) + d2 + epsilon);
  const double t_star = 1.0 / (1.0 + std::exp(-3.0 * (t_raw - 0.5)));
  const double r_theta = map::NormalizeAngle(X_a.Between(X_b).theta_rad() - Z.theta_rad());
  return 0.5 * (f_b - (f_a + t_star * v)).squaredNorm() + 0.5 * r_theta * r_theta;
}

struct FeatureCase {
  SE2 X_a, X_b, Z;
  Eigen::Matrix2d W;
  Eigen::VectorXd f_a, f_b;
  FeatureResidualParams params;
};

FeatureCase RandomFeatureCase(std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> lambda(0.01, 5.0);
  FeatureCase c;
  c.X_a = RandomPose(rng, 3.0);
  c.X_b = RandomPose(rng, 3.0);
  c.Z = RandomPose(rng, 1.0);
  c.W = RandomInformation(rng).topLeftCorner<2, 2>();
  c.f_a = Eigen::VectorXd(16);
  c.f_b = Eigen::VectorXd(16);
  for (int i = 0; i < 16; ++i) {
    c.f_a(i) = normal(rng);
    c.f_b(i) = c.f_a(i) + 0.5 * normal(rng);
  }
  c.params.lambda = lambda(rng);
  c.params.epsilon = 1e-9;
  return c;
}

TEST(FeatureResidual, HalfSquaredNormIsThePapersL2) {
  std::mt19937_64 rng(5);
  for (int trial = 0; trial < 20; ++trial) {
    const FeatureCase c = RandomFeatureCase(rng);
    double t_star = 0.0;
    const Eigen::Vector2d r =
        FeatureResidual(c.X_a, c.X_b, c.Z, c.W, ComputeFeatureEdgeStats(c.f_a, c.f_b), c.params,
                        nullptr, nullptr, &t_star);
    EXPECT_GT(t_star, 0.0);
    EXPECT_LT(t_star, 1.0);
    EXPECT_NEAR(0.5 * r.squaredNorm(),
                ExplicitFeatureLoss(c.X_a, c.X_b, c.Z, c.W, c.f_a, c.f_b, c.params.lambda,
                                    c.params.epsilon),
                1e-12);
  }
}

TEST(FeatureResidual, JacobiansMatchCentralDifferences) {
  std::mt19937_64 rng(6);
  for (int trial = 0; trial < 50; ++trial) {
    const FeatureCase c = RandomFeatureCase(rng);
    const FeatureEdgeStats stats = ComputeFeatureEdgeStats(c.f_a, c.f_b);
    Eigen::Matrix<double, 2, 3> J_a;
    Eigen::Matrix<double, 2, 3> J_b;
    FeatureResidual(c.X_a, c.X_b, c.Z, c.W, stats, c.params, &J_a, &J_b);
    const Eigen::Matrix<double, 2, 3> numeric_a = NumericalJacobian<2>(
        [&](const SE2& x) { return FeatureResidual(x, c.X_b, c.Z, c.W, stats, c.params); }, c.X_a,
        1);
    const Eigen::Matrix<double, 2, 3> numeric_b = NumericalJacobian<2>(
        [&](const SE2& x) { return FeatureResidual(c.X_a, x, c.Z, c.W, stats, c.params); }, c.X_b,
        1);
    const double scale = 1.0 + J_a.cwiseAbs().maxCoeff() + J_b.cwiseAbs().maxCoeff();
    EXPECT_LT((J_a - numeric_a).cwiseAbs().maxCoeff(), 1e-7 * scale) << "trial " << trial;
    EXPECT_LT((J_b - numeric_b).cwiseAbs().maxCoeff(), 1e-7 * scale) << "trial " << trial;
  }
}

// The gradient the solver uses, J_fᵀ r_f, against central differences of the
// paper's L2 evaluated from the descriptors.
TEST(FeatureResidual, GradientOfL2MatchesCentralDifferences) {
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 50; ++trial) {
    const FeatureCase c = RandomFeatureCase(rng);
    Eigen::Matrix<double, 2, 3> J_a;
    Eigen::Matrix<double, 2, 3> J_b;
    const Eigen::Vector2d r = FeatureResidual(
        c.X_a, c.X_b, c.Z, c.W, ComputeFeatureEdgeStats(c.f_a, c.f_b), c.params, &J_a, &J_b);
    const Eigen::Vector3d gradient_a = J_a.transpose() * r;
    const Eigen::Vector3d gradient_b = J_b.transpose() * r;
    for (int i = 0; i < 3; ++i) {
      const Eigen::Vector3d delta = Eigen::Vector3d::Unit(i) * kStep;
      auto loss = [&](const SE2& X_a, const SE2& X_b) {
        return ExplicitFeatureLoss(X_a, X_b, c.Z, c.W, c.f_a, c.f_b, c.params.lambda,
                                   c.params.epsilon);
      };
      const double numeric_a =
          (loss(c.X_a.Retract(delta), c.X_b) - loss(c.X_a.Retract(-delta), c.X_b)) / (2.0 * kStep);
      const double numeric_b =
          (loss(c.X_a, c.X_b.Retract(delta)) - loss(c.X_a, c.X_b.Retract(-delta))) / (2.0 * kStep);
      EXPECT_NEAR(gradient_a(i), numeric_a, 1e-6 * (1.0 + std::abs(numeric_a)))
          << "trial " << trial;
      EXPECT_NEAR(gradient_b(i), numeric_b, 1e-6 * (1.0 + std::abs(numeric_b)))
          << "trial " << trial;
    }
  }
}

TEST(FeatureResidual, IdenticalDescriptorsLeaveOnlyTheAngle) {
  const Eigen::VectorXd f = Eigen::VectorXd::LinSpaced(8, -1.0, 1.0);
  const SE2 X_a;
  const SE2 X_b(2.0, 1.0, 0.3);
  const Eigen::Vector2d r =
      FeatureResidual(X_a, X_b, SE2(2.0, 1.0, 0.1), Eigen::Matrix2d::Identity(),
                      ComputeFeatureEdgeStats(f, f), FeatureResidualParams{});
  EXPECT_EQ(r(0), 0.0);
  EXPECT_NEAR(r(1), 0.2, 1e-15);
}

}  // namespace
}  // namespace flatvpr::pgo
