// Latency figures of the flatvpr tool's measurements (bench-query, localize).
#ifndef FLATVPR_CLIENT_PERCENTILE_H_
#define FLATVPR_CLIENT_PERCENTILE_H_

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

namespace flatvpr::client {

// The nearest-rank q-quantile (0 ≤ q ≤ 1) of `sorted` (ascending): the
// smallest value with at least q of the samples at or below it; 0 when empty.
inline double Percentile(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) return 0.0;
  const double rank = std::ceil(q * static_cast<double>(sorted.size()));
  const size_t index = rank < 1 ? 0 : static_cast<size_t>(rank) - 1;
  return sorted[std::min(index, sorted.size() - 1)];
}

}  // namespace flatvpr::client

#endif  // FLATVPR_CLIENT_PERCENTILE_H_
