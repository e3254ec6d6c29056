// Sequence matching along the route (issue 14, beyond the paper; in the
// spirit of SeqSLAM, Milford & Wyeth 2012, with odometry instead of a
// velocity search): a robot that has seen L frames q_1 … q_L, with odometry
// distances δ_j between q_j and q_{j+1}, is at the route place s_L where a
// path s_1, …, s_L along the map's entries (arc lengths e_n) minimises
//
//   C(s_L) = Σ_j d(q_j, ẑ(s_j)),   s_{j+1} − s_j ∈ [δ_j (1 − ρ) − σ, δ_j (1 + ρ) + σ]
//
// (or the mirrored window, for a robot driving the route backwards). Dynamic
// programming over the entries: C_1(n) = d_1(n), C_{j+1}(n) = d_{j+1}(n) +
// min over the window of C_j; the window's entries are a contiguous range
// that only moves forward with n, so each step is O(N) with a monotone deque.
// A place with no predecessor in range (a path that would leave the route)
// is not a candidate.
//
// Thread-safety: pure functions.
#ifndef FLATVPR_CORE_QUERY_SEQUENCE_SEARCH_H_
#define FLATVPR_CORE_QUERY_SEQUENCE_SEARCH_H_

#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"

namespace flatvpr::query {

struct SequenceOptions {
  double scale_slack = 0.2;  // ρ: relative odometry error allowed per step, [0, 1)
  double slack_m = 2.0;      // σ: absolute error allowed per step, metres (≥ 0)
  bool both_directions = true;  // also match the route driven backwards

  // InvalidArgument naming the field out of range.
  absl::Status Validate() const;
};

// The path cost C(n) ending at every entry (+∞ where no path fits).
// `distances` is L × N (row j: d(q_j, entry n)), `entry_arc_length_m` the N
// entries' arc lengths (non-decreasing), `step_m` the L − 1 odometry
// distances (finite, ≥ 0). InvalidArgument for mismatched sizes or values.
absl::StatusOr<std::vector<double>> SequenceCosts(const RowMatrix<float>& distances,
                                                  const std::vector<double>& entry_arc_length_m,
                                                  const std::vector<double>& step_m,
                                                  const SequenceOptions& options);

// The distances SequenceCosts takes: d(q_j, e_n) as the single-frame search
// ranks them, ‖q_j − e_n‖² (2 − 2 cos for unit rows) clamped at 0, for
// every row of `queries` (L × D) and `entries` (N × D), by one GEMM.
RowMatrix<float> SquaredDistances(const DescriptorMatrix& queries,
                                  const DescriptorMatrix& entries);

// The `k` entries of lowest finite cost, best first (fewer when fewer fit).
std::vector<int> LowestCosts(const std::vector<double>& costs, int k);

}  // namespace flatvpr::query

#endif  // FLATVPR_CORE_QUERY_SEQUENCE_SEARCH_H_
