#include "core/query/evaluation.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace flatvpr::query {
namespace {

using Positions = std::vector<Eigen::Vector2d>;

TEST(MetricsFromFirstCorrectRanks, MatchesHandComputedCase) {
  // First-correct ranks 1, 3 and none.
  absl::StatusOr<RetrievalMetrics> m = MetricsFromFirstCorrectRanks({1, 3, kNoCorrectResult}, 20);
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->num_queries, 3);
  EXPECT_DOUBLE_EQ(m->mrr, (1.0 + 1.0 / 3.0 + 0.0) / 3.0);
  EXPECT_DOUBLE_EQ(m->recall_at_1, 1.0 / 3.0);
  EXPECT_DOUBLE_EQ(m->recall_at_5, 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(m->recall_at_10, 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(m->recall_at_20, 2.0 / 3.0);
}

TEST(MetricsFromFirstCorrectRanks, RecallBoundariesAreInclusive) {
  absl::StatusOr<RetrievalMetrics> m = MetricsFromFirstCorrectRanks({5, 10, 20, 21}, 50);
  ASSERT_TRUE(m.ok());
  EXPECT_DOUBLE_EQ(m->recall_at_1, 0.0);
  EXPECT_DOUBLE_EQ(m->recall_at_5, 0.25);
  EXPECT_DOUBLE_EQ(m->recall_at_10, 0.5);
  EXPECT_DOUBLE_EQ(m->recall_at_20, 0.75);
  EXPECT_DOUBLE_EQ(m->mrr, (1.0 / 5 + 1.0 / 10 + 1.0 / 20 + 1.0 / 21) / 4.0);
}

TEST(MetricsFromFirstCorrectRanks, RanksBeyondKMaxCountAsMisses) {
  absl::StatusOr<RetrievalMetrics> m = MetricsFromFirstCorrectRanks({2, 7}, 5);
  ASSERT_TRUE(m.ok());
  EXPECT_DOUBLE_EQ(m->mrr, 0.25);  // (1/2 + 0) / 2
  EXPECT_DOUBLE_EQ(m->recall_at_5, 0.5);
  EXPECT_DOUBLE_EQ(m->recall_at_10, 0.5);
}

TEST(MetricsFromFirstCorrectRanks, RejectsInvalidInput) {
  EXPECT_EQ(MetricsFromFirstCorrectRanks({}, 20).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MetricsFromFirstCorrectRanks({1, -2}, 20).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MetricsFromFirstCorrectRanks({1}, 0).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(EvaluateRankings, CountsResultsWithinTauOfTheTruth) {
  EvaluationOptions options;  // τ = 25 m, K_max = 20
  const Positions truth = {{0, 0}, {100, 0}, {0, 500}};
  const std::vector<Positions> ranked = {
      {{10, 5}, {300, 0}},            // correct at rank 1
      {{0, 0}, {200, 0}, {120, 15}},  // ‖(20, 15)‖ = 25 ≤ τ: rank 3
      {{0, 0}, {0, 526}, {30, 520}},  // 26 m and ‖(30,20)‖ ≈ 36 m: none
  };
  absl::StatusOr<std::vector<int>> ranks = FirstCorrectRanks(ranked, truth, options);
  ASSERT_TRUE(ranks.ok()) << ranks.status();
  EXPECT_EQ(*ranks, (std::vector<int>{1, 3, kNoCorrectResult}));
  absl::StatusOr<RetrievalMetrics> m = EvaluateRankings(ranked, truth, options);
  ASSERT_TRUE(m.ok());
  EXPECT_DOUBLE_EQ(m->mrr, (1.0 + 1.0 / 3.0) / 3.0);
  EXPECT_DOUBLE_EQ(m->recall_at_1, 1.0 / 3.0);
  EXPECT_DOUBLE_EQ(m->recall_at_5, 2.0 / 3.0);
}

TEST(EvaluateRankings, OnlyTheTopKMaxResultsAreSearched) {
  EvaluationOptions options;
  options.k_max = 2;
  const Positions truth = {{0, 0}};
  const std::vector<Positions> ranked = {{{900, 0}, {800, 0}, {0, 0}}};
  absl::StatusOr<RetrievalMetrics> m = EvaluateRankings(ranked, truth, options);
  ASSERT_TRUE(m.ok());
  EXPECT_DOUBLE_EQ(m->mrr, 0.0);
  EXPECT_DOUBLE_EQ(m->recall_at_5, 0.0);
  options.k_max = 3;
  m = EvaluateRankings(ranked, truth, options);
  ASSERT_TRUE(m.ok());
  EXPECT_DOUBLE_EQ(m->mrr, 1.0 / 3.0);
}

TEST(EvaluateRankings, NonFiniteResultsAreNeverCorrect) {
  const Positions truth = {{0, 0}};
  const std::vector<Positions> ranked = {{{NAN, 0}, {0, 1}}};
  absl::StatusOr<std::vector<int>> ranks = FirstCorrectRanks(ranked, truth, EvaluationOptions{});
  ASSERT_TRUE(ranks.ok());
  EXPECT_EQ(*ranks, std::vector<int>{2});
}

TEST(EvaluateRankings, RejectsInvalidInput) {
  const EvaluationOptions options;
  EXPECT_EQ(EvaluateRankings({{}}, {{0, 0}, {1, 1}}, options).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(EvaluateRankings({{}}, {{NAN, 0}}, options).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(EvaluateRankings({}, {}, options).status().code(), absl::StatusCode::kInvalidArgument);
  EvaluationOptions bad;
  bad.tau_m = -1.0;
  EXPECT_EQ(bad.Validate().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(EvaluateRankings({{}}, {{0, 0}}, bad).status().code(),
            absl::StatusCode::kInvalidArgument);
  bad = EvaluationOptions{};
  bad.k_max = 0;
  EXPECT_EQ(bad.Validate().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(EvaluationOptions{}.Validate().ok());
}

RetrievalMetrics Metrics(double mrr, double r1) {
  RetrievalMetrics m;
  m.num_queries = 10;
  m.mrr = mrr;
  m.recall_at_1 = r1;
  m.recall_at_5 = m.recall_at_10 = m.recall_at_20 = 1.0;
  return m;
}

TEST(SummarizePairs, AveragesPerPairAndCountsWins) {
  const std::vector<PairResult> pairs = {
      {"winter", "spring", Metrics(0.5, 0.4), Metrics(0.8, 0.7)},  // win
      {"winter", "summer", Metrics(0.6, 0.5), Metrics(0.6, 0.5)},  // tie: not a win
      {"spring", "winter", Metrics(0.7, 0.6), Metrics(0.4, 0.3)},  // loss
      {"spring", "summer", Metrics(0.2, 0.1), Metrics(0.6, 0.5)},  // win
  };
  absl::StatusOr<PairSummary> summary = SummarizePairs(pairs);
  ASSERT_TRUE(summary.ok()) << summary.status();
  EXPECT_EQ(summary->num_pairs, 4);
  EXPECT_EQ(summary->baseline.num_queries, 40);
  EXPECT_DOUBLE_EQ(summary->baseline.mrr, 0.5);
  EXPECT_DOUBLE_EQ(summary->adapted.mrr, 0.6);
  EXPECT_DOUBLE_EQ(summary->adapted.recall_at_1, 0.5);
  EXPECT_DOUBLE_EQ(summary->adapted.recall_at_20, 1.0);
  EXPECT_DOUBLE_EQ(summary->win_rate, 0.5);
  EXPECT_NEAR(summary->delta_mrr, 0.1, 1e-15);

  absl::StatusOr<std::vector<std::pair<std::string, PairSummary>>> by_db =
      SummarizeByDbSession(pairs);
  ASSERT_TRUE(by_db.ok());
  ASSERT_EQ(by_db->size(), 2u);
  EXPECT_EQ((*by_db)[0].first, "winter");
  EXPECT_EQ((*by_db)[0].second.num_pairs, 2);
  EXPECT_DOUBLE_EQ((*by_db)[0].second.baseline.mrr, 0.55);
  EXPECT_DOUBLE_EQ((*by_db)[0].second.adapted.mrr, 0.7);
  EXPECT_DOUBLE_EQ((*by_db)[0].second.win_rate, 0.5);
  EXPECT_EQ((*by_db)[1].first, "spring");
  EXPECT_DOUBLE_EQ((*by_db)[1].second.baseline.mrr, 0.45);
  EXPECT_DOUBLE_EQ((*by_db)[1].second.adapted.mrr, 0.5);

  EXPECT_EQ(SummarizePairs({}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SummarizeByDbSession({}).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::query
