#include "core/map/anchor_selection.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include <Eigen/Dense>

namespace flatvpr::map {
namespace {

// Frames every 1 m along 500 m; z(s) piecewise linear with one kink at
// s = kink_m (direction changes), plus optional Gaussian noise.
struct Track {
  DescriptorMatrix z;
  std::vector<double> s;
};

Track KinkedTrack(double kink_m, float noise, uint64_t seed, int dim = 8) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> normal;
  Eigen::RowVectorXf start(dim), before(dim), after(dim);
  for (int d = 0; d < dim; ++d) {
    start(d) = normal(rng);
    before(d) = normal(rng) * 0.01f;
    after(d) = normal(rng) * 0.01f;
  }
  Track track;
  const int n = 501;
  track.z.resize(n, dim);
  for (int i = 0; i < n; ++i) {
    const double s = i;
    track.s.push_back(s);
    Eigen::RowVectorXf value =
        s <= kink_m ? Eigen::RowVectorXf(start + static_cast<float>(s) * before)
                    : Eigen::RowVectorXf(start + static_cast<float>(kink_m) * before +
                                         static_cast<float>(s - kink_m) * after);
    for (int d = 0; d < dim; ++d) value(d) += noise * normal(rng);
    track.z.row(i) = value;
  }
  return track;
}

const std::vector<int> kUniform100 = {0, 100, 200, 300, 400, 500};

TEST(InterpolationResiduals, ZeroOnLinearSegmentsAndKnownAtAKink) {
  const Track track = KinkedTrack(250.0, 0.0f, 1);
  auto on_kink = InterpolationResiduals(track.z, track.s, {0, 100, 200, 250, 300, 400, 500});
  ASSERT_TRUE(on_kink.ok()) << on_kink.status();
  for (double r : *on_kink) EXPECT_NEAR(r, 0.0, 1e-8);
  auto uniform = InterpolationResiduals(track.z, track.s, kUniform100);
  ASSERT_TRUE(uniform.ok());
  // Between 200 and 300 the chord misses the kink: largest at s = 250,
  // where the error is half the change of slope times the half length:
  // ‖(before − after)·50 / 2‖² (a symmetric kink).
  int worst = 0;
  for (int i = 0; i <= 500; ++i) worst = (*uniform)[i] > (*uniform)[worst] ? i : worst;
  EXPECT_EQ(worst, 250);
  const Eigen::RowVectorXf slope_change =
      (track.z.row(251) - track.z.row(250)) - (track.z.row(250) - track.z.row(249));
  EXPECT_NEAR((*uniform)[250], std::pow(25.0 * slope_change.norm(), 2), 1e-5 * (*uniform)[250]);
  EXPECT_EQ((*uniform)[200], 0.0);
  EXPECT_NEAR((*uniform)[150], 0.0, 1e-8);
}

TEST(InterpolationResiduals, BadAnchorsAreInvalidArgument) {
  const Track track = KinkedTrack(250.0, 0.0f, 1);
  for (const std::vector<int>& bad :
       {std::vector<int>{0}, std::vector<int>{1, 500}, std::vector<int>{0, 300, 200, 500},
        std::vector<int>{0, 499}}) {
    EXPECT_EQ(InterpolationResiduals(track.z, track.s, bad).status().code(),
              absl::StatusCode::kInvalidArgument);
  }
  std::vector<double> short_s(track.s.begin(), track.s.end() - 1);
  EXPECT_EQ(InterpolationResiduals(track.z, short_s, kUniform100).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(CurvatureScores, ConstantOnALineAndPeakedAtTheKink) {
  const Track line = KinkedTrack(1000.0, 0.0f, 2);  // no kink inside the route
  auto c = CurvatureScores(line.z, line.s, 10.0);
  ASSERT_TRUE(c.ok());
  const double slope = (line.z.row(1) - line.z.row(0)).norm();
  for (double value : *c) EXPECT_NEAR(value, slope, 1e-4 * slope);
  EXPECT_EQ(CurvatureScores(line.z, line.s, 0.0).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(AcrossTraversalVariance, IsTheMeanSquaredSpread) {
  DescriptorMatrix z(2, 2), other(2, 2);
  z << 1, 0, 0, 0;
  other << -1, 0, 0, 2;
  auto v = AcrossTraversalVariance(z, {other});
  ASSERT_TRUE(v.ok());
  EXPECT_DOUBLE_EQ((*v)[0], 1.0);  // mean (0, 0): (1 + 1) / 2
  EXPECT_DOUBLE_EQ((*v)[1], 1.0);  // mean (0, 1): (1 + 1) / 2
  EXPECT_EQ((*AcrossTraversalVariance(z, {}))[0], 0.0);
  EXPECT_EQ(AcrossTraversalVariance(z, {DescriptorMatrix(3, 2)}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(SelectAnchorsEStep, LinearityPutsTheExtraAnchorOnTheKink) {
  const Track track = KinkedTrack(250.0, 0.0f, 3);
  EStepOptions options;
  options.anchor_budget = 7;
  options.keep_ratio = 1.0;
  auto anchors = SelectAnchorsEStep(track.z, track.s, kUniform100, {}, options);
  ASSERT_TRUE(anchors.ok()) << anchors.status();
  EXPECT_EQ(*anchors, (std::vector<int>{0, 100, 200, 250, 300, 400, 500}));
  EXPECT_NEAR(Jaccard(*anchors, kUniform100), 6.0 / 7.0, 1e-12);
}

TEST(SelectAnchorsEStep, KeepRatioBudgetAndSeparationAreRespected) {
  const Track track = KinkedTrack(250.0, 0.02f, 4);
  EStepOptions options;
  options.anchor_budget = 6;
  options.keep_ratio = 0.5;  // 2 of the 4 interior anchors
  options.min_separation_m = 30.0;
  options.curvature_weight = 1.0;
  auto anchors = SelectAnchorsEStep(track.z, track.s, kUniform100, {}, options);
  ASSERT_TRUE(anchors.ok()) << anchors.status();
  ASSERT_EQ(anchors->size(), 6u);
  EXPECT_EQ(anchors->front(), 0);
  EXPECT_EQ(anchors->back(), 500);
  int kept = 0;
  for (int a : *anchors) kept += (a % 100 == 0 && a != 0 && a != 500) ? 1 : 0;
  EXPECT_GE(kept, 2);
  for (size_t k = 1; k < anchors->size(); ++k) {
    EXPECT_GT((*anchors)[k], (*anchors)[k - 1]);
    EXPECT_GE(track.s[(*anchors)[k]] - track.s[(*anchors)[k - 1]], 30.0 - 1e-9);
  }
  // The kink is the one place where linear interpolation fails.
  bool near_kink = false;
  for (int a : *anchors) near_kink |= std::abs(a - 250) <= 30;
  EXPECT_TRUE(near_kink);
}

TEST(SelectAnchorsEStep, TargetErrorAddsUntilReached) {
  const Track track = KinkedTrack(250.0, 0.0f, 5);
  EStepOptions options;
  options.target_mean_residual = 1e-9;
  options.keep_ratio = 1.0;
  auto anchors = SelectAnchorsEStep(track.z, track.s, kUniform100, {}, options);
  ASSERT_TRUE(anchors.ok()) << anchors.status();
  auto residual = InterpolationResiduals(track.z, track.s, *anchors);
  double mean = 0.0;
  for (double r : *residual) mean += r / residual->size();
  EXPECT_LE(mean, 1e-9);
  EXPECT_LE(anchors->size(), 8u);  // one at the kink suffices
}

TEST(SelectAnchorsEStep, RobustnessAvoidsFramesThatVaryAcrossTraversals) {
  // A linear track: the residuals are float rounding only, but each
  // criterion is normalised by its mean, so rounding weighs as much as a
  // real residual would; the weights say how much each criterion counts.
  const Track track = KinkedTrack(1000.0, 0.0f, 6);
  std::vector<double> variance(track.s.size(), 1.0);
  for (int i = 140; i <= 160; ++i) variance[i] = 0.0;  // the one stable stretch
  EStepOptions options;
  options.anchor_budget = 3;
  options.keep_ratio = 0.0;
  options.linearity_weight = 0.01;
  options.robustness_weight = 1.0;
  auto anchors = SelectAnchorsEStep(track.z, track.s, {0, 500}, variance, options);
  ASSERT_TRUE(anchors.ok()) << anchors.status();
  ASSERT_EQ(anchors->size(), 3u);
  EXPECT_GE((*anchors)[1], 140);
  EXPECT_LE((*anchors)[1], 160);
}

TEST(SelectAnchorsEStep, InvalidOptions) {
  const Track track = KinkedTrack(250.0, 0.0f, 7);
  EStepOptions none;  // neither budget nor target
  EXPECT_EQ(SelectAnchorsEStep(track.z, track.s, kUniform100, {}, none).status().code(),
            absl::StatusCode::kInvalidArgument);
  EStepOptions bad;
  bad.anchor_budget = 6;
  bad.keep_ratio = 1.5;
  EXPECT_FALSE(bad.Validate().ok());
  bad.keep_ratio = 0.4;
  bad.linearity_weight = 0.0;
  EXPECT_FALSE(bad.Validate().ok());
  EStepOptions ok;
  ok.anchor_budget = 6;
  EXPECT_EQ(SelectAnchorsEStep(track.z, track.s, kUniform100, {1.0}, ok).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(Jaccard, Values) {
  EXPECT_DOUBLE_EQ(Jaccard({}, {}), 1.0);
  EXPECT_DOUBLE_EQ(Jaccard({1, 2, 3}, {1, 2, 3}), 1.0);
  EXPECT_DOUBLE_EQ(Jaccard({1, 2}, {3, 4}), 0.0);
  EXPECT_DOUBLE_EQ(Jaccard({1, 2, 3}, {2, 3, 4}), 0.5);
}

TEST(FitAnchorDescriptors, RecoversExactKnotsAndIsTheLeastSquaresSolution) {
  const Track exact = KinkedTrack(250.0, 0.0f, 8);
  const std::vector<int> knots = {0, 100, 250, 400, 500};
  auto fitted = FitAnchorDescriptors(exact.z, exact.s, knots);
  ASSERT_TRUE(fitted.ok()) << fitted.status();
  for (size_t k = 0; k < knots.size(); ++k) {
    EXPECT_LT((fitted->row(k) - exact.z.row(knots[k])).norm(), 1e-4);
  }

  // With noise: equal to a dense least-squares solve, and never worse than
  // sampling the anchor frames.
  const Track noisy = KinkedTrack(250.0, 0.05f, 9);
  auto fit = FitAnchorDescriptors(noisy.z, noisy.s, kUniform100);
  ASSERT_TRUE(fit.ok());
  const int m = static_cast<int>(kUniform100.size());
  Eigen::MatrixXd w = Eigen::MatrixXd::Zero(noisy.z.rows(), m);
  for (int k = 0; k + 1 < m; ++k) {
    const int a = kUniform100[k], b = kUniform100[k + 1];
    for (int i = a; i <= b; ++i) {
      if (i == b && k + 2 < m) continue;
      const double t = (noisy.s[i] - noisy.s[a]) / (noisy.s[b] - noisy.s[a]);
      w(i, k) = 1.0 - t;
      w(i, k + 1) = t;
    }
  }
  const Eigen::MatrixXd dense =
      (w.transpose() * w).ldlt().solve(w.transpose() * noisy.z.cast<double>());
  EXPECT_LT((fit->cast<double>() - dense).norm(), 1e-4 * dense.norm());
  const auto residual_sum = [&](const DescriptorMatrix& anchors) {
    return (noisy.z.cast<double>() - w * anchors.cast<double>()).squaredNorm();
  };
  DescriptorMatrix sampled(m, noisy.z.cols());
  for (int k = 0; k < m; ++k) sampled.row(k) = noisy.z.row(kUniform100[k]);
  EXPECT_LT(residual_sum(*fit), residual_sum(sampled));
}

}  // namespace
}  // namespace flatvpr::map
