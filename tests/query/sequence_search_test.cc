#include "core/query/sequence_search.h"

#include <cmath>
#include <limits>
#include <random>

#include <gtest/gtest.h>

namespace flatvpr::query {
namespace {

// O(L·N²) reference: every predecessor checked.
std::vector<double> BruteForce(const RowMatrix<float>& d, const std::vector<double>& e,
                               const std::vector<double>& step, const SequenceOptions& o,
                               bool backwards) {
  const int n = static_cast<int>(e.size());
  std::vector<double> cost(n);
  for (int i = 0; i < n; ++i) cost[i] = d(0, i);
  for (Eigen::Index j = 1; j < d.rows(); ++j) {
    const double lo = std::max(0.0, step[j - 1] * (1 - o.scale_slack) - o.slack_m);
    const double hi = step[j - 1] * (1 + o.scale_slack) + o.slack_m;
    std::vector<double> next(n, std::numeric_limits<double>::infinity());
    for (int i = 0; i < n; ++i) {
      for (int m = 0; m < n; ++m) {
        const double moved = backwards ? e[m] - e[i] : e[i] - e[m];
        if (moved >= lo && moved <= hi) next[i] = std::min(next[i], d(j, i) + cost[m]);
      }
    }
    cost = next;
  }
  return cost;
}

TEST(SequenceSearch, DynamicProgrammingEqualsTheBruteForcePaths) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<float> uniform(0.0f, 1.0f);
  // Irregular arc lengths (random offsets, so that no difference falls on a
  // window's edge, where the two computations may round differently).
  std::vector<double> e;
  for (int i = 0; i < 120; ++i) e.push_back(i * 1.5 + 0.7 * uniform(rng));
  RowMatrix<float> d(6, 120);
  for (Eigen::Index i = 0; i < d.size(); ++i) d.data()[i] = uniform(rng);
  const std::vector<double> step = {3.0, 0.0, 7.5, 2.0, 4.0};
  for (bool both : {false, true}) {
    SequenceOptions options;
    options.both_directions = both;
    auto costs = SequenceCosts(d, e, step, options);
    ASSERT_TRUE(costs.ok()) << costs.status();
    const std::vector<double> forward = BruteForce(d, e, step, options, false);
    const std::vector<double> backward = BruteForce(d, e, step, options, true);
    for (int i = 0; i < 120; ++i) {
      const double expected = both ? std::min(forward[i], backward[i]) : forward[i];
      if (std::isinf(expected)) {
        EXPECT_TRUE(std::isinf((*costs)[i])) << i;
      } else {
        EXPECT_NEAR((*costs)[i], expected, 1e-5) << i << " both " << both;
      }
    }
  }
}

TEST(SequenceSearch, ASequenceFindsThePlaceSingleFramesMiss) {
  // Entries every metre; each query frame's distance is small at its true
  // place plus noise everywhere, so one frame is ambiguous but ten are not.
  std::mt19937_64 rng(6);
  std::normal_distribution<float> noise(0.0f, 0.3f);
  std::vector<double> e;
  for (int i = 0; i < 1000; ++i) e.push_back(i);
  const int length = 10;
  const double end_true = 640.0;
  std::vector<double> step(length - 1, 4.0);
  RowMatrix<float> d(length, 1000);
  int single_right = 0;
  for (int j = 0; j < length; ++j) {
    const double s_true = end_true - 4.0 * (length - 1 - j);
    for (int i = 0; i < 1000; ++i) {
      d(j, i) = 1.0f + noise(rng) - (std::abs(e[i] - s_true) < 2.0 ? 0.5f : 0.0f);
    }
    const int best = static_cast<int>(std::min_element(d.row(j).data(), d.row(j).data() + 1000) -
                                      d.row(j).data());
    single_right += std::abs(e[best] - s_true) < 5.0 ? 1 : 0;
  }
  auto costs = SequenceCosts(d, e, step, {});
  ASSERT_TRUE(costs.ok());
  const std::vector<int> top = LowestCosts(*costs, 3);
  ASSERT_EQ(top.size(), 3u);
  EXPECT_NEAR(e[top[0]], end_true, 3.0);
  EXPECT_LT(single_right, length);  // single frames alone do miss
}

TEST(SequenceSearch, PathsCannotLeaveTheRoute) {
  std::vector<double> e = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9};
  RowMatrix<float> d = RowMatrix<float>::Zero(3, 10);
  SequenceOptions options;
  options.slack_m = 0.0;
  options.scale_slack = 0.0;
  options.both_directions = false;
  auto costs = SequenceCosts(d, e, {3.0, 3.0}, options);
  ASSERT_TRUE(costs.ok());
  for (int i = 0; i < 6; ++i) EXPECT_TRUE(std::isinf((*costs)[i])) << i;  // would start before 0
  for (int i = 6; i < 10; ++i) EXPECT_EQ((*costs)[i], 0.0) << i;
  EXPECT_EQ(LowestCosts(*costs, 10).size(), 4u);
}

TEST(SequenceSearch, BadInputIsInvalidArgument) {
  const std::vector<double> e = {0, 1, 2};
  const RowMatrix<float> d = RowMatrix<float>::Zero(2, 3);
  EXPECT_EQ(SequenceCosts(d, e, {}, {}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SequenceCosts(d, e, {-1.0}, {}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SequenceCosts(d, e, {std::nan("")}, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SequenceCosts(d, {0, 2, 1}, {1.0}, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SequenceCosts(RowMatrix<float>::Zero(2, 4), e, {1.0}, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
  SequenceOptions bad;
  bad.scale_slack = 1.0;
  EXPECT_EQ(SequenceCosts(d, e, {1.0}, bad).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::query
