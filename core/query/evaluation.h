// Retrieval metrics of the evaluation protocol (paper §4, DESIGN.md §5).
//
// A retrieval is correct when its position lies within τ metres of the
// query's ground-truth position: ‖p − p_true‖ ≤ τ. With r_q the rank
// (1-based) of the first correct result of query q among its top K_max
// (r_q = ∞ when there is none):
//
//   MRR      = (1/Q) Σ_q 1/r_q          (1/∞ = 0)
//   Recall@k = (1/Q) |{q : r_q ≤ k}|     for k = 1, 5, 10, 20
//
// Ranks are counted within the top K_max only, so Recall@k for k > K_max
// equals Recall@K_max. Over several (DB, query) pairs:
//
//   win rate = |{pairs : MRR_adapted > MRR_baseline}| / #pairs
//   ΔMRR     = mean_pairs MRR_adapted − mean_pairs MRR_baseline
//
// All functions are pure.
#ifndef FLATVPR_CORE_QUERY_EVALUATION_H_
#define FLATVPR_CORE_QUERY_EVALUATION_H_

#include <Eigen/Core>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace flatvpr::query {

// First-correct rank of a query with no correct result in the top K_max.
inline constexpr int kNoCorrectResult = 0;

struct EvaluationOptions {
  // Correctness radius τ, metres (paper: 25 m).
  double tau_m = 25.0;
  // Only the top k_max results of each query count (MRR and recall).
  int k_max = 20;

  // InvalidArgument when tau_m is not finite and ≥ 0 or k_max < 1.
  absl::Status Validate() const;
};

// Metrics of one (DB, query) pair. Recalls are fractions in [0, 1].
struct [[nodiscard]] RetrievalMetrics {
  int num_queries = 0;
  double mrr = 0.0;
  double recall_at_1 = 0.0;
  double recall_at_5 = 0.0;
  double recall_at_10 = 0.0;
  double recall_at_20 = 0.0;
};

// Per query, the 1-based rank of the first result within tau_m of the
// query's truth among its first k_max results, or kNoCorrectResult.
// `ranked_positions[q]` lists query q's results, best first (any length).
// InvalidArgument when the sizes differ, a truth position is not finite, or
// the options are invalid. Non-finite result positions are never correct.
absl::StatusOr<std::vector<int>> FirstCorrectRanks(
    const std::vector<std::vector<Eigen::Vector2d>>& ranked_positions,
    const std::vector<Eigen::Vector2d>& query_truth, const EvaluationOptions& options);

// Metrics from per-query first-correct ranks (kNoCorrectResult for none;
// ranks above k_max count as none). InvalidArgument when there are no
// queries, a rank is negative, or k_max < 1.
absl::StatusOr<RetrievalMetrics> MetricsFromFirstCorrectRanks(
    const std::vector<int>& first_correct_rank, int k_max);

// FirstCorrectRanks followed by MetricsFromFirstCorrectRanks.
absl::StatusOr<RetrievalMetrics> EvaluateRankings(
    const std::vector<std::vector<Eigen::Vector2d>>& ranked_positions,
    const std::vector<Eigen::Vector2d>& query_truth, const EvaluationOptions& options);

// One (DB session, query session) pair evaluated with the identity adapter
// (baseline) and with the trained adapter.
struct PairResult {
  std::string db_session;
  std::string query_session;
  RetrievalMetrics baseline;
  RetrievalMetrics adapted;
};

// Pairs averaged with equal weight per pair (the paper's Table I).
struct [[nodiscard]] PairSummary {
  int num_pairs = 0;
  RetrievalMetrics baseline;  // means over pairs; num_queries is the total
  RetrievalMetrics adapted;   // likewise
  double win_rate = 0.0;      // fraction of pairs with adapted MRR > baseline MRR
  double delta_mrr = 0.0;     // adapted.mrr − baseline.mrr
};

// Summary over all `pairs`. InvalidArgument when `pairs` is empty.
absl::StatusOr<PairSummary> SummarizePairs(const std::vector<PairResult>& pairs);

// One summary per DB session (averaged over its query sessions), in order of
// first appearance. InvalidArgument when `pairs` is empty.
absl::StatusOr<std::vector<std::pair<std::string, PairSummary>>> SummarizeByDbSession(
    const std::vector<PairResult>& pairs);

}  // namespace flatvpr::query

#endif  // FLATVPR_CORE_QUERY_EVALUATION_H_
