#include "core/query/evaluation.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace flatvpr::query {
namespace {

absl::Status ValidateKMax(int k_max) {
  if (k_max < 1) return absl::InvalidArgumentError(absl::StrCat("k_max must be >= 1, got ", k_max));
  return absl::OkStatus();
}

// Adds `term` / count to every field of `sum` (but num_queries, which is summed).
void Accumulate(const RetrievalMetrics& term, double count, RetrievalMetrics* sum) {
  sum->num_queries += term.num_queries;
  sum->mrr += term.mrr / count;
  sum->recall_at_1 += term.recall_at_1 / count;
  sum->recall_at_5 += term.recall_at_5 / count;
  sum->recall_at_10 += term.recall_at_10 / count;
  sum->recall_at_20 += term.recall_at_20 / count;
}

}  // namespace

absl::Status EvaluationOptions::Validate() const {
  if (!std::isfinite(tau_m) || tau_m < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("evaluation: tau_m must be finite and >= 0, got ", tau_m));
  }
  return ValidateKMax(k_max);
}

absl::StatusOr<std::vector<int>> FirstCorrectRanks(
    const std::vector<std::vector<Eigen::Vector2d>>& ranked_positions,
    const std::vector<Eigen::Vector2d>& query_truth, const EvaluationOptions& options) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  if (ranked_positions.size() != query_truth.size()) {
    return absl::InvalidArgumentError(absl::StrCat("evaluation: ", ranked_positions.size(),
                                                   " ranked lists but ", query_truth.size(),
                                                   " ground-truth positions"));
  }
  const double tau_sq = options.tau_m * options.tau_m;
  std::vector<int> ranks(query_truth.size(), kNoCorrectResult);
  for (size_t q = 0; q < query_truth.size(); ++q) {
    if (!query_truth[q].allFinite()) {
      return absl::InvalidArgumentError(
          absl::StrCat("evaluation: ground truth of query ", q, " is not finite"));
    }
    const std::vector<Eigen::Vector2d>& results = ranked_positions[q];
    const int depth = std::min<int>(options.k_max, static_cast<int>(results.size()));
    for (int r = 0; r < depth; ++r) {
      // A NaN distance compares false: never correct.
      if ((results[r] - query_truth[q]).squaredNorm() <= tau_sq) {
        ranks[q] = r + 1;
        break;
      }
    }
  }
  return ranks;
}

absl::StatusOr<RetrievalMetrics> MetricsFromFirstCorrectRanks(
    const std::vector<int>& first_correct_rank, int k_max) {
  FLATVPR_RETURN_IF_ERROR(ValidateKMax(k_max));
  if (first_correct_rank.empty()) return absl::InvalidArgumentError("evaluation: no queries");
  RetrievalMetrics metrics;
  metrics.num_queries = static_cast<int>(first_correct_rank.size());
  int hits_1 = 0, hits_5 = 0, hits_10 = 0, hits_20 = 0;
  double reciprocal_sum = 0.0;
  for (size_t q = 0; q < first_correct_rank.size(); ++q) {
    const int rank = first_correct_rank[q];
    if (rank < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("evaluation: rank of query ", q, " is negative (", rank, ")"));
    }
    if (rank == kNoCorrectResult || rank > k_max) continue;
    reciprocal_sum += 1.0 / rank;
    hits_1 += rank <= 1;
    hits_5 += rank <= 5;
    hits_10 += rank <= 10;
    hits_20 += rank <= 20;
  }
  const double count = metrics.num_queries;
  metrics.mrr = reciprocal_sum / count;
  metrics.recall_at_1 = hits_1 / count;
  metrics.recall_at_5 = hits_5 / count;
  metrics.recall_at_10 = hits_10 / count;
  metrics.recall_at_20 = hits_20 / count;
  return metrics;
}

absl::StatusOr<RetrievalMetrics> EvaluateRankings(
    const std::vector<std::vector<Eigen::Vector2d>>& ranked_positions,
    const std::vector<Eigen::Vector2d>& query_truth, const EvaluationOptions& options) {
  FLATVPR_ASSIGN_OR_RETURN(std::vector<int> ranks,
                           FirstCorrectRanks(ranked_positions, query_truth, options));
  return MetricsFromFirstCorrectRanks(ranks, options.k_max);
}

absl::StatusOr<PairSummary> SummarizePairs(const std::vector<PairResult>& pairs) {
  if (pairs.empty()) return absl::InvalidArgumentError("evaluation: no pairs to summarize");
  PairSummary summary;
  summary.num_pairs = static_cast<int>(pairs.size());
  const double count = summary.num_pairs;
  int wins = 0;
  for (const PairResult& pair : pairs) {
    Accumulate(pair.baseline, count, &summary.baseline);
    Accumulate(pair.adapted, count, &summary.adapted);
    wins += pair.adapted.mrr > pair.baseline.mrr;
  }
  summary.win_rate = wins / count;
  summary.delta_mrr = summary.adapted.mrr - summary.baseline.mrr;
  return summary;
}

absl::StatusOr<std::vector<std::pair<std::string, PairSummary>>> SummarizeByDbSession(
    const std::vector<PairResult>& pairs) {
  if (pairs.empty()) return absl::InvalidArgumentError("evaluation: no pairs to summarize");
  std::vector<std::pair<std::string, std::vector<PairResult>>> groups;
  for (const PairResult& pair : pairs) {
    auto group = std::find_if(groups.begin(), groups.end(),
                              [&](const auto& g) { return g.first == pair.db_session; });
    if (group == groups.end()) {
      groups.emplace_back(pair.db_session, std::vector<PairResult>{});
      group = groups.end() - 1;
    }
    group->second.push_back(pair);
  }
  std::vector<std::pair<std::string, PairSummary>> summaries;
  summaries.reserve(groups.size());
  for (const auto& [db_session, group_pairs] : groups) {
    FLATVPR_ASSIGN_OR_RETURN(PairSummary summary, SummarizePairs(group_pairs));
    summaries.emplace_back(db_session, summary);
  }
  return summaries;
}

}  // namespace flatvpr::query
