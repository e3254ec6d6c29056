#include "core/query/sequence_search.h"

#include <algorithm>
#include <cmath>
#include <deque>
#include <limits>
#include <numeric>

#include "absl/strings/str_cat.h"

namespace flatvpr::query {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// next(n) = d(n) + min{ previous(m) : e_n − e_m ∈ [lo, hi] }, 0 ≤ lo ≤ hi
// (a forward step). The admissible m form a range [first(n), last(n)] that
// moves forward with n; a deque keeps the candidates of increasing cost.
void ForwardStep(const std::vector<double>& previous, const float* d,
                 const std::vector<double>& e, double lo, double hi, std::vector<double>* next) {
  const int n_entries = static_cast<int>(e.size());
  std::deque<int> window;  // indices, previous[] increasing
  int added = 0;           // entries pushed so far: those with e_m ≤ e_n − lo
  for (int n = 0; n < n_entries; ++n) {
    while (added < n_entries && e[added] <= e[n] - lo) {
      if (std::isfinite(previous[added])) {
        while (!window.empty() && previous[window.back()] >= previous[added]) window.pop_back();
        window.push_back(added);
      }
      ++added;
    }
    while (!window.empty() && e[window.front()] < e[n] - hi) window.pop_front();
    (*next)[n] = window.empty() ? kInf : d[n] + previous[window.front()];
  }
}

}  // namespace

absl::Status SequenceOptions::Validate() const {
  if (!(scale_slack >= 0.0 && scale_slack < 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("scale_slack must be in [0, 1), got ", scale_slack));
  }
  if (!(slack_m >= 0.0) || !std::isfinite(slack_m)) {
    return absl::InvalidArgumentError(
        absl::StrCat("slack_m must be finite and >= 0, got ", slack_m));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::vector<double>> SequenceCosts(const RowMatrix<float>& distances,
                                                  const std::vector<double>& entry_arc_length_m,
                                                  const std::vector<double>& step_m,
                                                  const SequenceOptions& options) {
  if (absl::Status valid = options.Validate(); !valid.ok()) return valid;
  const Eigen::Index length = distances.rows();
  const int n = static_cast<int>(entry_arc_length_m.size());
  if (length < 1) return absl::InvalidArgumentError("a sequence needs at least 1 frame");
  if (distances.cols() != n) {
    return absl::InvalidArgumentError(absl::StrCat("sequence: ", distances.cols(),
                                                   " distances per frame for ", n, " entries"));
  }
  if (static_cast<Eigen::Index>(step_m.size()) != length - 1) {
    return absl::InvalidArgumentError(absl::StrCat("sequence: ", step_m.size(),
                                                   " odometry distances for ", length,
                                                   " frames (need one between each two)"));
  }
  for (size_t j = 0; j < step_m.size(); ++j) {
    if (!std::isfinite(step_m[j]) || step_m[j] < 0.0) {
      return absl::InvalidArgumentError(
          absl::StrCat("sequence: odometry distance [", j, "] = ", step_m[j],
                       " must be finite and >= 0"));
    }
  }
  for (int i = 1; i < n; ++i) {
    if (!(entry_arc_length_m[i] >= entry_arc_length_m[i - 1])) {
      return absl::InvalidArgumentError("sequence: entry arc lengths must be non-decreasing");
    }
  }
  // Backwards along the route is forwards along the mirrored arc lengths
  // (−e reversed), with the entries' distances reversed with them.
  auto run = [&](bool backwards) {
    std::vector<double> e(entry_arc_length_m);
    RowMatrix<float> d = distances;
    if (backwards) {
      std::reverse(e.begin(), e.end());
      for (double& v : e) v = -v;
      d = distances.rowwise().reverse().eval();
    }
    std::vector<double> cost(d.row(0).data(), d.row(0).data() + n);
    std::vector<double> next(n);
    for (Eigen::Index j = 1; j < length; ++j) {
      const double delta = step_m[j - 1];
      const double lo = std::max(0.0, delta * (1.0 - options.scale_slack) - options.slack_m);
      const double hi = delta * (1.0 + options.scale_slack) + options.slack_m;
      ForwardStep(cost, d.row(j).data(), e, lo, hi, &next);
      cost.swap(next);
    }
    if (backwards) std::reverse(cost.begin(), cost.end());
    return cost;
  };
  std::vector<double> costs = run(false);
  if (options.both_directions && length > 1) {
    const std::vector<double> mirrored = run(true);
    for (int i = 0; i < n; ++i) costs[i] = std::min(costs[i], mirrored[i]);
  }
  return costs;
}

RowMatrix<float> SquaredDistances(const DescriptorMatrix& queries,
                                  const DescriptorMatrix& entries) {
  RowMatrix<float> distances = -2.0f * (queries * entries.transpose());
  distances.colwise() += queries.rowwise().squaredNorm();
  distances.rowwise() += entries.rowwise().squaredNorm().transpose();
  return distances.cwiseMax(0.0f);
}

std::vector<int> LowestCosts(const std::vector<double>& costs, int k) {
  std::vector<int> order;
  for (int i = 0; i < static_cast<int>(costs.size()); ++i) {
    if (std::isfinite(costs[i])) order.push_back(i);
  }
  const int keep = std::min<int>(std::max(k, 0), static_cast<int>(order.size()));
  std::partial_sort(order.begin(), order.begin() + keep, order.end(), [&](int a, int b) {
    return costs[a] < costs[b] || (costs[a] == costs[b] && a < b);
  });
  order.resize(keep);
  return order;
}

}  // namespace flatvpr::query
