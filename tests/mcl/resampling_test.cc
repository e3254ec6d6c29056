#include "core/mcl/resampling.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include "core/mcl/random.h"

namespace flatvpr::mcl {
namespace {

std::vector<double> RandomWeights(int n, uint32_t seed) {
  std::mt19937 rng(seed);
  std::exponential_distribution<double> exponential(1.0);
  std::vector<double> w(n);
  double sum = 0.0;
  for (double& value : w) sum += (value = std::pow(exponential(rng), 3.0));  // skewed
  for (double& value : w) value /= sum;
  return w;
}

std::vector<int> Counts(const std::vector<int>& indices, int n) {
  std::vector<int> counts(n, 0);
  for (const int i : indices) ++counts[i];
  return counts;
}

TEST(EffectiveSampleSize, IsTheInverseSumOfSquaredWeights) {
  EXPECT_NEAR(EffectiveSampleSize(std::vector<double>{0.5, 0.25, 0.25}), 1.0 / 0.375, 1e-15);
  EXPECT_NEAR(EffectiveSampleSize(std::vector<double>(10, 0.1)), 10.0, 1e-12);
  EXPECT_EQ(EffectiveSampleSize(std::vector<double>{}), 0.0);
}

TEST(SystematicResample, GivesEachParticleTheFloorOrCeilingOfItsExpectedCopies) {
  const std::vector<double> w = RandomWeights(50, 1);
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<double> offset(0.0, 1.0);
  std::vector<int> indices;
  for (int trial = 0; trial < 200; ++trial) {
    SystematicResample(w, 1000, offset(rng), &indices);
    ASSERT_EQ(indices.size(), 1000u);
    ASSERT_TRUE(std::is_sorted(indices.begin(), indices.end()));
    const std::vector<int> counts = Counts(indices, 50);
    for (int i = 0; i < 50; ++i) {
      const double expected = 1000 * w[i];
      // 1e-9 absorbs rounding of the cumulative sum at integer boundaries.
      EXPECT_GE(counts[i], std::floor(expected - 1e-9)) << i;
      EXPECT_LE(counts[i], std::ceil(expected + 1e-9)) << i;
    }
  }
}

TEST(SystematicResample, KeepsTheWeightDistributionInExpectation) {
  // Over T seeded offsets, the mean copy count of particle i estimates N·w_i.
  // Each count takes two adjacent values, so its standard deviation is at
  // most 1/2 and the mean's at most 1/(2√T): 5 of them bound the error.
  constexpr int kParticles = 200;
  constexpr int kSamples = 500;
  constexpr int kTrials = 4000;
  const std::vector<double> w = RandomWeights(kParticles, 3);
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> offset(0.0, 1.0);
  std::vector<double> total(kParticles, 0.0);
  std::vector<int> indices;
  for (int trial = 0; trial < kTrials; ++trial) {
    SystematicResample(w, kSamples, offset(rng), &indices);
    const std::vector<int> counts = Counts(indices, kParticles);
    for (int i = 0; i < kParticles; ++i) total[i] += counts[i];
  }
  const double bound = 5.0 * 0.5 / std::sqrt(static_cast<double>(kTrials));
  double chi_square = 0.0;
  int cells = 0;
  for (int i = 0; i < kParticles; ++i) {
    const double expected = kSamples * w[i];
    EXPECT_NEAR(total[i] / kTrials, expected, bound) << "particle " << i;
    // Pooled counts against the multinomial's χ²; systematic resampling has
    // less variance than multinomial, so the statistic stays below the
    // 0.999 quantile of χ²(df) (≈ df + 3.1·sqrt(2 df) for large df).
    if (kTrials * expected >= 5.0) {
      const double pooled_expected = kTrials * expected;
      chi_square += (total[i] - pooled_expected) * (total[i] - pooled_expected) / pooled_expected;
      ++cells;
    }
  }
  ASSERT_GT(cells, 100);
  const double df = cells - 1;
  EXPECT_LT(chi_square, df + 3.1 * std::sqrt(2.0 * df));
}

TEST(SystematicResample, NeverPicksATrailingZeroWeight) {
  const std::vector<double> w = {0.3, 0.7, 0.0, 0.0};
  std::vector<int> indices;
  SystematicResample(w, 10, 0.999999999, &indices);
  for (const int i : indices) EXPECT_LE(i, 1);
  EXPECT_EQ(Counts(indices, 4)[0], 3);
  EXPECT_EQ(Counts(indices, 4)[1], 7);
}

TEST(KldSampleCount, MatchesFoxsFormulaByHand) {
  // k = 2, ε = 0.05, z = 2.326: 10·(1 − 2/9 + sqrt(2/9)·2.326)³ = 65.84.
  EXPECT_EQ(KldSampleCount(2, 0.05, 2.326), 66);
  // k = 100: 990·(1 − 2/891 + sqrt(2/891)·2.326)³ = 1346.49.
  EXPECT_EQ(KldSampleCount(100, 0.05, 2.326), 1347);
  EXPECT_EQ(KldSampleCount(1, 0.05, 2.326), 1);
  EXPECT_EQ(KldSampleCount(0, 0.05, 2.326), 1);
  // Halving ε doubles n.
  EXPECT_EQ(KldSampleCount(100, 0.025, 2.326), 2693);
}

struct Moments {
  double mx = 0.0, my = 0.0, cxx = 0.0, cxy = 0.0, cyy = 0.0;
};

Moments MomentsOf(const std::vector<double>& x, const std::vector<double>& y) {
  Moments m;
  const double n = static_cast<double>(x.size());
  for (size_t i = 0; i < x.size(); ++i) m.mx += x[i] / n, m.my += y[i] / n;
  for (size_t i = 0; i < x.size(); ++i) {
    m.cxx += (x[i] - m.mx) * (x[i] - m.mx) / n;
    m.cxy += (x[i] - m.mx) * (y[i] - m.my) / n;
    m.cyy += (y[i] - m.my) * (y[i] - m.my) / n;
  }
  return m;
}

// `distinct` positions from N((100, 50), diag(8², 2²)), each copied
// `copies` times (what a resampling leaves).
void StackedCloud(int distinct, int copies, uint32_t seed, std::vector<double>* x,
                  std::vector<double>* y) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> normal;
  x->clear(), y->clear();
  for (int i = 0; i < distinct; ++i) {
    const double px = 100.0 + 8.0 * normal(rng), py = 50.0 + 2.0 * normal(rng);
    for (int c = 0; c < copies; ++c) x->push_back(px), y->push_back(py);
  }
}

TEST(RegularizeLocally, SpreadsStackedCopiesAndKeepsTheCloudsMoments) {
  std::vector<double> x, y;
  StackedCloud(20, 100, 3, &x, &y);
  const Moments before = MomentsOf(x, y);
  Rng rng(7);
  RegularizeLocally(20.0, &rng, &x, &y);
  std::set<std::pair<double, double>> distinct;
  for (size_t i = 0; i < x.size(); ++i) distinct.insert({x[i], y[i]});
  EXPECT_EQ(distinct.size(), x.size());  // no two copies left stacked
  const Moments after = MomentsOf(x, y);
  // The cloud (std 8 × 2 m) lies within one neighbourhood of 20 m cells: its
  // mean is kept up to the sampling noise of 2,000 draws and its covariance
  // grows by the kernel's h² = 2000^(−1/3) = 0.079.
  EXPECT_NEAR(after.mx, before.mx, 0.5);
  EXPECT_NEAR(after.my, before.my, 0.15);
  const double inflation = 1.0 + std::pow(2000.0, -1.0 / 3.0);
  EXPECT_NEAR(after.cxx / before.cxx, inflation, 0.06);
  EXPECT_NEAR(after.cyy / before.cyy, inflation, 0.06);
  EXPECT_NEAR(after.cxy, inflation * before.cxy, 0.1 * std::sqrt(before.cxx * before.cyy));
}

TEST(RegularizeLocally, KeepsDistantModesApartAndCopiesOfOnePositionInPlace) {
  // Two clouds 500 m apart and a lone position copied 50 times, 300 m from both.
  std::vector<double> x, y, bx, by;
  StackedCloud(10, 50, 5, &x, &y);
  StackedCloud(10, 50, 6, &bx, &by);
  for (size_t i = 0; i < bx.size(); ++i) x.push_back(bx[i] + 500.0), y.push_back(by[i]);
  for (int c = 0; c < 50; ++c) x.push_back(350.0), y.push_back(350.0);
  const std::vector<double> x0 = x, y0 = y;
  Rng rng(11);
  RegularizeLocally(20.0, &rng, &x, &y);
  for (size_t i = 0; i < 1000; ++i) {
    // Each position stays within its own cloud (|x − centre| < 60 m: a few of its std).
    const double centre = i < 500 ? 100.0 : 600.0;
    EXPECT_LT(std::abs(x[i] - centre), 60.0) << i;
    EXPECT_LT(std::abs(y[i] - 50.0), 15.0) << i;
  }
  for (size_t i = 1000; i < x.size(); ++i) {
    EXPECT_EQ(x[i], x0[i]);
    EXPECT_EQ(y[i], y0[i]);
  }
}

}  // namespace
}  // namespace flatvpr::mcl
