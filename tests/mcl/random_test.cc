#include "core/mcl/random.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace flatvpr::mcl {
namespace {

TEST(Rng, SameSeedGivesTheSameStreamAndAnotherSeedAnother) {
  Rng a(42);
  Rng b(42);
  Rng c(43);
  int differing = 0;
  for (int i = 0; i < 1000; ++i) {
    const double x = a.Normal();
    EXPECT_EQ(x, b.Normal());
    differing += x != c.Normal();
  }
  EXPECT_GT(differing, 990);
}

TEST(Rng, UniformStaysInItsInterval) {
  Rng rng(1);
  double sum = 0.0;
  for (int i = 0; i < 100000; ++i) {
    const double u = rng.Uniform(-2.0, 3.0);
    ASSERT_GE(u, -2.0);
    ASSERT_LT(u, 3.0);
    sum += u;
  }
  EXPECT_NEAR(sum / 100000, 0.5, 5 * 5.0 / std::sqrt(12.0 * 100000));
}

TEST(Rng, NormalHasTheMomentsAndTailsOfTheStandardNormal) {
  // 10⁶ samples: standard errors 0.001 (mean), 0.0014 (variance),
  // and for the probabilities p, sqrt(p(1 − p)/n). Bounds at 5 of them.
  constexpr int kSamples = 1000000;
  Rng rng(7);
  double sum = 0.0, sum_sq = 0.0, sum_4 = 0.0;
  int beyond_1 = 0, beyond_2 = 0, beyond_tail = 0;
  for (int i = 0; i < kSamples; ++i) {
    const double z = rng.Normal();
    sum += z;
    sum_sq += z * z;
    sum_4 += z * z * z * z;
    beyond_1 += std::abs(z) > 1.0;
    beyond_2 += std::abs(z) > 2.0;
    beyond_tail += std::abs(z) > 3.6541528853610088;  // the ziggurat's tail start r
  }
  const double n = kSamples;
  EXPECT_NEAR(sum / n, 0.0, 0.005);
  EXPECT_NEAR(sum_sq / n, 1.0, 0.007);
  EXPECT_NEAR(sum_4 / n, 3.0, 5 * std::sqrt(96.0 / n));  // Var(z⁴) = 105 − 9
  const auto check = [&](int count, double p) {
    EXPECT_NEAR(count / n, p, 5 * std::sqrt(p * (1 - p) / n)) << "p = " << p;
  };
  check(beyond_1, 0.31731050786291415);
  check(beyond_2, 0.04550026389635842);
  check(beyond_tail, 2.580324876539013e-4);  // 2·(1 − Φ(r))
}

}  // namespace
}  // namespace flatvpr::mcl
