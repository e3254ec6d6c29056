#include "core/mcl/resampling.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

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

}  // namespace
}  // namespace flatvpr::mcl
