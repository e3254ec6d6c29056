#include "core/learn/losses.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <random>
#include <vector>

namespace flatvpr::learn {
namespace {

using MatrixD = RowMatrix<double>;

MatrixD RandomMatrix(int rows, int cols, uint64_t seed, double scale = 1.0) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, scale);
  MatrixD m(rows, cols);
  for (int i = 0; i < rows; ++i) {
    for (int j = 0; j < cols; ++j) m(i, j) = normal(rng);
  }
  return m;
}

// `loss(z, grad)` returns the value and adds dL/dz into `grad` (may be null).
using LossFn = std::function<double(const MatrixD&, MatrixD*)>;

// Compares the analytic gradient with central finite differences at `z`,
// element by element, relative to the larger magnitude (floored at 1e-4 of
// the gradient's largest entry so that exact zeros compare absolutely).
void ExpectGradientMatchesFiniteDifferences(const LossFn& loss, const MatrixD& z) {
  MatrixD analytic = MatrixD::Zero(z.rows(), z.cols());
  loss(z, &analytic);
  MatrixD numeric(z.rows(), z.cols());
  constexpr double kStep = 1e-6;
  MatrixD probe = z;
  for (int i = 0; i < z.rows(); ++i) {
    for (int j = 0; j < z.cols(); ++j) {
      probe(i, j) = z(i, j) + kStep;
      const double plus = loss(probe, nullptr);
      probe(i, j) = z(i, j) - kStep;
      const double minus = loss(probe, nullptr);
      probe(i, j) = z(i, j);
      numeric(i, j) = (plus - minus) / (2.0 * kStep);
    }
  }
  const double floor = 1e-4 * std::max(analytic.cwiseAbs().maxCoeff(), 1e-12);
  ASSERT_GT(analytic.cwiseAbs().maxCoeff(), 1e-6) << "degenerate test point: zero gradient";
  for (int i = 0; i < z.rows(); ++i) {
    for (int j = 0; j < z.cols(); ++j) {
      const double scale = std::max({std::abs(analytic(i, j)), std::abs(numeric(i, j)), floor});
      EXPECT_LT(std::abs(analytic(i, j) - numeric(i, j)) / scale, 1e-3)
          << "at (" << i << ", " << j << "): analytic " << analytic(i, j) << " numeric "
          << numeric(i, j);
    }
  }
}

std::vector<FlatnessTarget> SegmentTargets(int a_row, int b_row) {
  std::vector<FlatnessTarget> targets;
  for (int t = a_row + 1; t < b_row; ++t) {
    // Uneven spacing, as arc length would give.
    const double u = static_cast<double>(t - a_row) / (b_row - a_row);
    targets.push_back({t, a_row, b_row, u * u});
  }
  return targets;
}

TEST(FlatnessLoss, GradientMatchesFiniteDifferences) {
  const MatrixD z = RandomMatrix(9, 5, 1);
  std::vector<FlatnessTarget> targets = SegmentTargets(0, 4);
  const std::vector<FlatnessTarget> second = SegmentTargets(4, 8);
  targets.insert(targets.end(), second.begin(), second.end());
  ExpectGradientMatchesFiniteDifferences(
      [&](const MatrixD& m, MatrixD* g) { return FlatnessLoss(m, targets, 1.0, g); }, z);
}

TEST(FlatnessLoss, GradientIsScaledByWeight) {
  const MatrixD z = RandomMatrix(5, 3, 2);
  const std::vector<FlatnessTarget> targets = SegmentTargets(0, 4);
  MatrixD unit = MatrixD::Zero(5, 3);
  MatrixD scaled = MatrixD::Zero(5, 3);
  const double v1 = FlatnessLoss(z, targets, 1.0, &unit);
  const double v2 = FlatnessLoss(z, targets, 2.5, &scaled);
  EXPECT_DOUBLE_EQ(v1, v2);  // the value is unweighted
  EXPECT_LT((scaled - 2.5 * unit).norm(), 1e-12 * unit.norm());
}

TEST(FlatnessLoss, IsZeroWhenInteriorLiesOnTheChord) {
  MatrixD z(4, 3);
  z.row(0) << 1.0, 2.0, 3.0;
  z.row(3) << -1.0, 0.5, 7.0;
  const std::vector<FlatnessTarget> targets = {{1, 0, 3, 0.2}, {2, 0, 3, 0.7}};
  z.row(1) = 0.8 * z.row(0) + 0.2 * z.row(3);
  z.row(2) = 0.3 * z.row(0) + 0.7 * z.row(3);
  MatrixD grad = MatrixD::Zero(4, 3);
  EXPECT_NEAR(FlatnessLoss(z, targets, 1.0, &grad), 0.0, 1e-24);
  EXPECT_LT(grad.norm(), 1e-12);
}

TEST(FlatnessLoss, MatchesHandComputedValue) {
  // A = (0,0), B = (2,0): at α = 0.5 the chord point is (1,0) and t = (1,1)
  // is 1 away; at α = 0.25 it is (0.5,0), ‖(0.5,1)‖² = 1.25. Mean = 1.125.
  MatrixD z(4, 2);
  z << 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 2.0, 0.0;
  const std::vector<FlatnessTarget> targets = {{1, 0, 3, 0.5}, {2, 0, 3, 0.25}};
  MatrixD grad = MatrixD::Zero(4, 2);
  EXPECT_DOUBLE_EQ(FlatnessLoss(z, targets, 1.0, &grad), 1.125);
  // dL/dz_1 = 2·(0,1)/2.
  EXPECT_DOUBLE_EQ(grad(1, 0), 0.0);
  EXPECT_DOUBLE_EQ(grad(1, 1), 1.0);
}

TEST(VarianceLoss, GradientMatchesFiniteDifferences) {
  const MatrixD f = RandomMatrix(12, 6, 3);
  // Z spreads about half as much as F, so every hinge is active.
  const MatrixD z = 0.5 * f + RandomMatrix(12, 6, 4, 0.05);
  ExpectGradientMatchesFiniteDifferences(
      [&](const MatrixD& m, MatrixD* g) { return VarianceLoss(m, f, 1e-8, 1.0, g); }, z);
}

TEST(VarianceLoss, IsZeroForIdentityAndWiderSpread) {
  const MatrixD f = RandomMatrix(10, 4, 5);
  MatrixD grad = MatrixD::Zero(10, 4);
  EXPECT_EQ(VarianceLoss(f, f, 1e-8, 1.0, &grad), 0.0);
  EXPECT_EQ(VarianceLoss(MatrixD(2.0 * f), f, 1e-8, 1.0, &grad), 0.0);
  EXPECT_EQ(grad.norm(), 0.0);
}

TEST(VarianceLoss, HalvedSpreadGivesOneHalf) {
  // σ_z = σ_f / 2 in every dimension (up to ε) ⇒ L = 1 − 1/2.
  const MatrixD f = RandomMatrix(10, 4, 6);
  const MatrixD z = (0.5 * f).rowwise() + Eigen::RowVector4d(1.0, -2.0, 3.0, 0.0);
  EXPECT_NEAR(VarianceLoss(z, f, 1e-12, 1.0, nullptr), 0.5, 1e-9);
}

TEST(VarianceLoss, ConstantDimensionIsNotPenalised) {
  MatrixD f = RandomMatrix(6, 2, 7);
  f.col(1).setConstant(0.3);
  MatrixD z = f;
  z.col(1).setConstant(-4.0);
  EXPECT_EQ(VarianceLoss(z, f, 1e-8, 1.0, nullptr), 0.0);
}

TEST(CosineKeepLoss, GradientMatchesFiniteDifferences) {
  const MatrixD f = RandomMatrix(8, 5, 8);
  const MatrixD z = f + RandomMatrix(8, 5, 9, 0.5);
  const std::vector<KeepPair> pairs = {{0, 1}, {2, 7}, {3, 4}, {5, 1}, {6, 0}, {3, 3}};
  ExpectGradientMatchesFiniteDifferences(
      [&](const MatrixD& m, MatrixD* g) { return CosineKeepLoss(m, f, pairs, 1.0, g); }, z);
}

TEST(CosineKeepLoss, IsZeroForScaledInput) {
  const MatrixD f = RandomMatrix(6, 4, 10);
  const std::vector<KeepPair> pairs = {{0, 1}, {2, 5}, {4, 3}};
  MatrixD grad = MatrixD::Zero(6, 4);
  EXPECT_NEAR(CosineKeepLoss(MatrixD(3.0 * f), f, pairs, 1.0, &grad), 0.0, 1e-28);
  EXPECT_LT(grad.norm(), 1e-12);
}

TEST(CosineKeepLoss, MatchesHandComputedValue) {
  // cos_f = 1 for both pairs; cos_z = 0 (orthogonal) and cos_z = 1/√2.
  MatrixD f(3, 2);
  f << 1.0, 0.0, 2.0, 0.0, 5.0, 0.0;
  MatrixD z(3, 2);
  z << 1.0, 0.0, 0.0, 3.0, 1.0, 1.0;
  const std::vector<KeepPair> pairs = {{0, 1}, {0, 2}};
  const double expected = 0.5 * (1.0 + std::pow(1.0 - 1.0 / std::sqrt(2.0), 2));
  EXPECT_NEAR(CosineKeepLoss(z, f, pairs, 1.0, nullptr), expected, 1e-15);
}

TEST(TripletLoss, GradientMatchesFiniteDifferences) {
  const MatrixD z = RandomMatrix(7, 4, 11);
  const std::vector<Triplet> triplets = {{0, 1, 2}, {3, 4, 5}, {6, 0, 1}, {2, 3, 6}};
  // A margin far above any distance gap keeps every hinge active.
  ExpectGradientMatchesFiniteDifferences(
      [&](const MatrixD& m, MatrixD* g) { return TripletLoss(m, triplets, 100.0, 1.0, g); }, z);
}

TEST(TripletLoss, HingeInactiveBeyondMargin) {
  // ‖a−p‖² = 1, ‖a−n‖² = 4: 1 − 4 + 0.3 < 0.
  MatrixD z(3, 2);
  z << 0.0, 0.0, 1.0, 0.0, 2.0, 0.0;
  MatrixD grad = MatrixD::Zero(3, 2);
  EXPECT_EQ(TripletLoss(z, {{0, 1, 2}}, 0.3, 1.0, &grad), 0.0);
  EXPECT_EQ(grad.norm(), 0.0);
}

TEST(TripletLoss, MatchesHandComputedValueWhenActive) {
  // ‖a−p‖² = 4, ‖a−n‖² = 1: 4 − 1 + 0.3 = 3.3; second triplet inactive; mean 1.65.
  MatrixD z(3, 2);
  z << 0.0, 0.0, 2.0, 0.0, 0.0, 1.0;
  MatrixD grad = MatrixD::Zero(3, 2);
  EXPECT_NEAR(TripletLoss(z, {{0, 1, 2}, {0, 2, 1}}, 0.3, 1.0, &grad), 1.65, 1e-15);
  // ∂/∂z_a = 2(z_n − z_p)/2 = (−2, 1).
  EXPECT_DOUBLE_EQ(grad(0, 0), -2.0);
  EXPECT_DOUBLE_EQ(grad(0, 1), 1.0);
}

TEST(ComputeLosses, TotalIsWeightedSumAndGradientMatchesFiniteDifferences) {
  const MatrixD f = RandomMatrix(10, 4, 12);
  const MatrixD z = 0.6 * f + RandomMatrix(10, 4, 13, 0.1);
  LossBatch batch;
  batch.flatness_targets = SegmentTargets(0, 5);
  const std::vector<FlatnessTarget> second = SegmentTargets(5, 9);
  batch.flatness_targets.insert(batch.flatness_targets.end(), second.begin(), second.end());
  batch.keep_pairs = {{0, 3}, {1, 8}, {2, 6}, {9, 4}};
  batch.triplets = {{0, 1, 7}, {5, 6, 2}};
  LossOptions options;
  options.triplet_margin = 50.0;  // keep the hinge away from its kink

  const LossTerms terms = ComputeLosses(z, f, batch, options, nullptr);
  EXPECT_GT(terms.flat, 0.0);
  EXPECT_GT(terms.var, 0.0);
  EXPECT_GT(terms.keep, 0.0);
  EXPECT_GT(terms.tri, 0.0);
  EXPECT_NEAR(terms.total, 1.0 * terms.flat + 0.1 * terms.var + 0.5 * terms.keep + 0.1 * terms.tri,
              1e-12);
  ExpectGradientMatchesFiniteDifferences(
      [&](const MatrixD& m, MatrixD* g) { return ComputeLosses(m, f, batch, options, g).total; },
      z);
}

TEST(ComputeLosses, ZeroWeightTermIsReportedButAddsNoGradient) {
  const MatrixD f = RandomMatrix(6, 3, 14);
  const MatrixD z = f + RandomMatrix(6, 3, 15, 0.3);
  LossBatch batch;
  batch.flatness_targets = SegmentTargets(0, 5);
  LossOptions options;
  options.flat_weight = 0.0;
  options.var_weight = 0.0;
  options.keep_weight = 0.0;
  options.triplet_weight = 0.0;
  MatrixD grad = MatrixD::Zero(6, 3);
  const LossTerms terms = ComputeLosses(z, f, batch, options, &grad);
  EXPECT_GT(terms.flat, 0.0);
  EXPECT_EQ(terms.total, 0.0);
  EXPECT_EQ(grad.norm(), 0.0);
}

TEST(LossOptions, DefaultsAreValid) { EXPECT_TRUE(LossOptions().Validate().ok()); }

TEST(LossOptions, RejectsNegativeWeightNamingTheField) {
  LossOptions options;
  options.var_weight = -0.1;
  const absl::Status status = options.Validate();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("var_weight"), absl::string_view::npos);
}

TEST(LossOptions, RejectsNegativeRadiusNotBeyondPositive) {
  LossOptions options;
  options.negative_radius_m = options.positive_radius_m;
  const absl::Status status = options.Validate();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("negative_radius_m"), absl::string_view::npos);
}

TEST(LossOptions, RejectsNonFiniteMarginAndNegativeSampleCounts) {
  LossOptions options;
  options.triplet_margin = std::nan("");
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
  options = LossOptions();
  options.triplets_per_batch = -1;
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::learn
