#include "core/pgo/se2.h"

#include <cmath>
#include <functional>
#include <numbers>
#include <random>

#include "core/map/route.h"
#include "gtest/gtest.h"

namespace flatvpr::pgo {
namespace {

constexpr double kStep = 1e-6;

SE2 RandomPose(std::mt19937_64& rng) {
  std::uniform_real_distribution<double> position(-10.0, 10.0);
  std::uniform_real_distribution<double> angle(-std::numbers::pi, std::numbers::pi);
  return SE2(position(rng), position(rng), angle(rng));
}

// Difference of two poses' coordinates, angle wrapped.
Eigen::Vector3d Minus(const SE2& a, const SE2& b) {
  return Eigen::Vector3d(a.x_m() - b.x_m(), a.y_m() - b.y_m(),
                         map::NormalizeAngle(a.theta_rad() - b.theta_rad()));
}

// Central differences of f at x in the (x, y, θ) chart.
Eigen::Matrix3d NumericalJacobian(const std::function<SE2(const SE2&)>& f, const SE2& x) {
  Eigen::Matrix3d jacobian;
  for (int i = 0; i < 3; ++i) {
    const Eigen::Vector3d delta = Eigen::Vector3d::Unit(i) * kStep;
    jacobian.col(i) = Minus(f(x.Retract(delta)), f(x.Retract(-delta))) / (2.0 * kStep);
  }
  return jacobian;
}

void ExpectPoseNear(const SE2& a, const SE2& b, double tolerance) {
  EXPECT_LE(Minus(a, b).cwiseAbs().maxCoeff(), tolerance)
      << "(" << a.x_m() << ", " << a.y_m() << ", " << a.theta_rad() << ") vs (" << b.x_m() << ", "
      << b.y_m() << ", " << b.theta_rad() << ")";
}

TEST(SE2, ComposeMatchesAHandComputedCase) {
  // A quarter turn at (1, 0), then 1 m forward: (1, 1), still facing +y.
  const SE2 result = SE2(1.0, 0.0, std::numbers::pi / 2).Compose(SE2(1.0, 0.0, 0.0));
  ExpectPoseNear(result, SE2(1.0, 1.0, std::numbers::pi / 2), 1e-15);
}

TEST(SE2, AnglesAreWrappedIntoMinusPiPi) {
  EXPECT_NEAR(SE2(0.0, 0.0, 3.0 * std::numbers::pi / 2).theta_rad(), -std::numbers::pi / 2, 1e-15);
  EXPECT_NEAR(SE2(0.0, 0.0, 3.0).Compose(SE2(0.0, 0.0, 3.0)).theta_rad(),
              6.0 - 2.0 * std::numbers::pi, 1e-15);
  EXPECT_EQ(SE2(0.0, 0.0, -std::numbers::pi).theta_rad(), std::numbers::pi);
}

TEST(SE2, BetweenWithSelfIsIdentity) {
  std::mt19937_64 rng(7);
  for (int trial = 0; trial < 20; ++trial) {
    const SE2 pose = RandomPose(rng);
    ExpectPoseNear(pose.Between(pose), SE2(), 1e-12);
    ExpectPoseNear(pose.Compose(pose.Inverse()), SE2(), 1e-12);
    ExpectPoseNear(pose.Inverse().Compose(pose), SE2(), 1e-12);
  }
}

TEST(SE2, BetweenIsInverseThenCompose) {
  std::mt19937_64 rng(8);
  for (int trial = 0; trial < 20; ++trial) {
    const SE2 a = RandomPose(rng);
    const SE2 b = RandomPose(rng);
    ExpectPoseNear(a.Between(b), a.Inverse().Compose(b), 1e-12);
    ExpectPoseNear(a.Compose(a.Between(b)), b, 1e-12);
  }
}

TEST(SE2, RoundTripsThroughPose2AndVector) {
  const SE2 pose(1.5, -2.0, 0.25);
  const Pose2 plain = pose.ToPose2();
  EXPECT_EQ(plain.x_m, 1.5);
  EXPECT_EQ(plain.y_m, -2.0);
  EXPECT_EQ(plain.theta_rad, 0.25);
  ExpectPoseNear(SE2(plain), pose, 0.0);
  ExpectPoseNear(SE2::FromVector(pose.ToVector()), pose, 0.0);
  EXPECT_NEAR(
      (pose.rotation() * Eigen::Vector2d::UnitX() - Eigen::Vector2d(std::cos(0.25), std::sin(0.25)))
          .norm(),
      0.0, 1e-15);
}

TEST(SE2, ComposeJacobiansMatchCentralDifferences) {
  std::mt19937_64 rng(11);
  for (int trial = 0; trial < 50; ++trial) {
    const SE2 a = RandomPose(rng);
    const SE2 b = RandomPose(rng);
    Eigen::Matrix3d J_a;
    Eigen::Matrix3d J_b;
    a.Compose(b, &J_a, &J_b);
    const Eigen::Matrix3d numeric_a =
        NumericalJacobian([&](const SE2& x) { return x.Compose(b); }, a);
    const Eigen::Matrix3d numeric_b =
        NumericalJacobian([&](const SE2& x) { return a.Compose(x); }, b);
    EXPECT_LT((J_a - numeric_a).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial;
    EXPECT_LT((J_b - numeric_b).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial;
  }
}

TEST(SE2, InverseJacobianMatchesCentralDifferences) {
  std::mt19937_64 rng(12);
  for (int trial = 0; trial < 50; ++trial) {
    const SE2 a = RandomPose(rng);
    Eigen::Matrix3d J;
    a.Inverse(&J);
    const Eigen::Matrix3d numeric = NumericalJacobian([](const SE2& x) { return x.Inverse(); }, a);
    EXPECT_LT((J - numeric).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial;
  }
}

TEST(SE2, BetweenJacobiansMatchCentralDifferences) {
  std::mt19937_64 rng(13);
  for (int trial = 0; trial < 50; ++trial) {
    const SE2 a = RandomPose(rng);
    const SE2 b = RandomPose(rng);
    Eigen::Matrix3d J_a;
    Eigen::Matrix3d J_b;
    a.Between(b, &J_a, &J_b);
    const Eigen::Matrix3d numeric_a =
        NumericalJacobian([&](const SE2& x) { return x.Between(b); }, a);
    const Eigen::Matrix3d numeric_b =
        NumericalJacobian([&](const SE2& x) { return a.Between(x); }, b);
    EXPECT_LT((J_a - numeric_a).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial;
    EXPECT_LT((J_b - numeric_b).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial;
  }
}

}  // namespace
}  // namespace flatvpr::pgo
