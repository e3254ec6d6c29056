#include "core/mcl/localization_state.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numeric>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/map/route.h"
#include "core/mcl/plane_cells.h"

namespace flatvpr::mcl {
namespace {

int Find(std::vector<int>& parent, int i) {
  while (parent[i] != i) {
    parent[i] = parent[parent[i]];
    i = parent[i];
  }
  return i;
}

}  // namespace

double PoseMode::position_std_m() const {
  return std::sqrt(std::max(0.0, covariance(0, 0) + covariance(1, 1)));
}

const char* LocalizationStateName(LocalizationState state) {
  switch (state) {
    case LocalizationState::kLocalized:
      return "localized";
    case LocalizationState::kAmbiguous:
      return "ambiguous";
    case LocalizationState::kLost:
      return "lost";
  }
  return "lost";
}

absl::Status StateOptions::Validate() const {
  if (!(std::isfinite(converged_std_m) && converged_std_m > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("state options: converged_std_m must be finite and > 0, got ", converged_std_m));
  }
  if (!(min_mode_weight > 0.0 && min_mode_weight <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("state options: min_mode_weight must be in (0, 1], got ", min_mode_weight));
  }
  if (!(std::isfinite(mode_cell_m) && mode_cell_m > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("state options: mode_cell_m must be finite and > 0, got ", mode_cell_m));
  }
  if (max_modes < 1 || consistency_window < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "state options: max_modes and consistency_window must be >= 1, got ", max_modes, ", ",
        consistency_window));
  }
  return absl::OkStatus();
}

std::vector<PoseMode> FindModes(const std::vector<Particle>& points, double mode_cell_m,
                                bool has_heading, const HeadingVectors& headings) {
  const int n = static_cast<int>(points.size());
  if (n == 0) return {};
  const double inv_cell = 1.0 / mode_cell_m;
  std::vector<uint64_t> key(n);
  for (int i = 0; i < n; ++i) {
    key[i] = CellKeyOf(points[i].pose.x_m, points[i].pose.y_m, inv_cell);
  }
  // The distinct cells. Resampling leaves copies of one particle next to each
  // other, so runs of equal keys are dropped before the sort.
  std::vector<uint64_t> cells;
  cells.reserve(n);
  for (int i = 0; i < n; ++i) {
    if (i == 0 || key[i] != key[i - 1]) cells.push_back(key[i]);
  }
  std::sort(cells.begin(), cells.end());
  cells.erase(std::unique(cells.begin(), cells.end()), cells.end());
  const int num_cells = static_cast<int>(cells.size());
  std::vector<int> parent(num_cells);
  std::iota(parent.begin(), parent.end(), 0);
  for (int c = 0; c < num_cells; ++c) {
    const int64_t ix = CellX(cells[c]);
    const int64_t iy = CellY(cells[c]);
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        const uint64_t neighbour = CellKey(ix + dx, iy + dy);
        const auto it = std::lower_bound(cells.begin(), cells.end(), neighbour);
        if (it == cells.end() || *it != neighbour) continue;
        const int a = Find(parent, c);
        const int b = Find(parent, static_cast<int>(it - cells.begin()));
        if (a != b) parent[std::max(a, b)] = std::min(a, b);
      }
    }
  }
  // Component of each point, then the moments per component (two passes:
  // the means, then the covariances about them).
  std::vector<int> component(n);
  std::vector<int> index_of_root(num_cells, -1);
  int num_modes = 0;
  int cell = 0;
  for (int i = 0; i < n; ++i) {
    if (i == 0 || key[i] != key[i - 1]) {
      cell = static_cast<int>(std::lower_bound(cells.begin(), cells.end(), key[i]) - cells.begin());
    }
    const int root = Find(parent, cell);
    if (index_of_root[root] < 0) index_of_root[root] = num_modes++;
    component[i] = index_of_root[root];
  }
  std::vector<PoseMode> modes(num_modes);
  std::vector<double> sum_cos(num_modes, 0.0), sum_sin(num_modes, 0.0);
  for (int i = 0; i < n; ++i) {
    PoseMode& mode = modes[component[i]];
    const double w = points[i].weight;
    mode.weight += w;
    mode.pose.x_m += w * points[i].pose.x_m;
    mode.pose.y_m += w * points[i].pose.y_m;
    if (has_heading) {
      // θ in a local, so that the compiler may compute both in one sincos.
      const double theta = points[i].pose.theta_rad;
      const bool given = !headings.cos_theta.empty();
      const double c = given ? headings.cos_theta[i] : std::cos(theta);
      const double s = given ? headings.sin_theta[i] : std::sin(theta);
      sum_cos[component[i]] += w * c;
      sum_sin[component[i]] += w * s;
    }
  }
  for (int m = 0; m < num_modes; ++m) {
    PoseMode& mode = modes[m];
    if (mode.weight > 0.0) {
      mode.pose.x_m /= mode.weight;
      mode.pose.y_m /= mode.weight;
    }
    mode.pose.theta_rad =
        has_heading ? std::atan2(sum_sin[m], sum_cos[m]) : points.front().pose.theta_rad;
  }
  for (int i = 0; i < n; ++i) {
    PoseMode& mode = modes[component[i]];
    if (mode.weight <= 0.0) continue;
    const Eigen::Vector3d d(
        points[i].pose.x_m - mode.pose.x_m, points[i].pose.y_m - mode.pose.y_m,
        has_heading ? map::NormalizeAngle(points[i].pose.theta_rad - mode.pose.theta_rad) : 0.0);
    mode.covariance.noalias() += (points[i].weight / mode.weight) * d * d.transpose();
  }
  std::stable_sort(modes.begin(), modes.end(),
                   [](const PoseMode& a, const PoseMode& b) { return a.weight > b.weight; });
  return modes;
}

ConsistencyMonitor::ConsistencyMonitor(double residual_ratio_near, int window)
    : rate_(1.0 / std::max(1, window)) {
  if (residual_ratio_near > 0.0 && residual_ratio_near < 1.0) {
    threshold_ = 0.5 * (residual_ratio_near + 1.0);
  }
}

void ConsistencyMonitor::Observe(double residual_sq_at_estimate,
                                 double mean_residual_sq_along_route) {
  const double ratio = mean_residual_sq_along_route > 0.0
                           ? residual_sq_at_estimate / mean_residual_sq_along_route
                           : 1.0;
  // The first observations average with equal weights, then exponentially.
  ++observed_;
  const double rate = std::max(rate_, 1.0 / observed_);
  average_ += rate * (ratio - average_);
}

bool ConsistencyMonitor::consistent() const {
  return threshold_ == 0.0 || (observed_ > 0 && average_ <= threshold_);
}

LocalizationState AssessState(const std::vector<PoseMode>& modes, bool consistent,
                              double route_distance_m, const StateOptions& options) {
  if (modes.empty()) return LocalizationState::kLost;
  constexpr double total = 1.0;
  const PoseMode& top = modes.front();
  if (consistent && top.weight >= options.min_mode_weight * total &&
      top.position_std_m() <= options.converged_std_m &&
      (!options.check_route_distance || route_distance_m <= options.converged_std_m)) {
    return LocalizationState::kLocalized;
  }
  int significant = 0;
  for (const PoseMode& mode : modes) significant += mode.weight >= 0.05 * total ? 1 : 0;
  return significant >= 2 ? LocalizationState::kAmbiguous : LocalizationState::kLost;
}

LocalizationEstimate EstimateFromPoints(const std::vector<Particle>& points, bool has_heading,
                                        const ConsistencyMonitor& consistency,
                                        const StateOptions& options,
                                        const HeadingVectors& headings) {
  LocalizationEstimate estimate;
  double mean_x = 0.0;
  double mean_y = 0.0;
  for (const Particle& p : points) {
    mean_x += p.weight * p.pose.x_m;
    mean_y += p.weight * p.pose.y_m;
  }
  double spread = 0.0;
  for (const Particle& p : points) {
    spread += p.weight * ((p.pose.x_m - mean_x) * (p.pose.x_m - mean_x) +
                          (p.pose.y_m - mean_y) * (p.pose.y_m - mean_y));
  }
  estimate.cloud_std_m = std::sqrt(spread);
  SetModesAndState(FindModes(points, options.mode_cell_m, has_heading, headings), consistency,
                   options, &estimate);
  return estimate;
}

namespace {

// The state and converged flag of `estimate` from its modes, consistency
// and route distance.
void Reassess(const StateOptions& options, LocalizationEstimate* estimate) {
  estimate->state = AssessState(estimate->modes, estimate->observations_consistent,
                                estimate->route_distance_m, options);
  estimate->converged = estimate->state == LocalizationState::kLocalized;
}

}  // namespace

void SetModesAndState(std::vector<PoseMode> modes, const ConsistencyMonitor& consistency,
                      const StateOptions& options, LocalizationEstimate* estimate) {
  estimate->num_modes = static_cast<int>(modes.size());
  if (static_cast<int>(modes.size()) > options.max_modes) modes.resize(options.max_modes);
  if (!modes.empty()) {
    estimate->pose = modes.front().pose;
    estimate->covariance = modes.front().covariance;
  }
  estimate->modes = std::move(modes);
  estimate->observations_consistent = consistency.consistent();
  estimate->mean_residual_ratio = consistency.average();
  Reassess(options, estimate);
}

void ObserveAtEstimate(double residual_sq_at_estimate, double mean_residual_sq_along_route,
                       const StateOptions& options, ConsistencyMonitor* consistency,
                       LocalizationEstimate* estimate) {
  consistency->Observe(residual_sq_at_estimate, mean_residual_sq_along_route);
  estimate->observations_consistent = consistency->consistent();
  estimate->mean_residual_ratio = consistency->average();
  Reassess(options, estimate);
}

void SetRouteDistance(double route_distance_m, const StateOptions& options,
                      LocalizationEstimate* estimate) {
  estimate->route_distance_m = route_distance_m;
  Reassess(options, estimate);
}

}  // namespace flatvpr::mcl
