#include "core/mcl/route_grid_filter.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/map/route.h"
#include "core/mcl/plane_cells.h"

namespace flatvpr::mcl {
namespace {

// The turn term's σ with the odometry's own heading noise added (the map's
// σ_θ is measured on poses).
LikelihoodParameters WithOdometryHeadingNoise(LikelihoodParameters parameters,
                                              double heading_noise_std_rad) {
  if (parameters.turn_sigma_rad > 0.0) {
    parameters.turn_sigma_rad = std::hypot(parameters.turn_sigma_rad, heading_noise_std_rad);
  }
  return parameters;
}

// The mass outside the highest-density region that forms the modes.
constexpr double kOutsideModesMass = 1e-3;

bool Finite(const Pose2& pose) {
  return std::isfinite(pose.x_m) && std::isfinite(pose.y_m) && std::isfinite(pose.theta_rad);
}

absl::Status OutOfRange(const char* field, double value, const char* range) {
  return absl::InvalidArgumentError(
      absl::StrCat("route grid options: ", field, " must be finite and ", range, ", got ", value));
}

}  // namespace

absl::Status RouteGridOptions::Validate() const {
  if (!(std::isfinite(cell_m) && cell_m > 0.0)) return OutOfRange("cell_m", cell_m, "> 0");
  if (!(std::isfinite(motion_noise_std_m) && motion_noise_std_m >= 0.0)) {
    return OutOfRange("motion_noise_std_m", motion_noise_std_m, ">= 0");
  }
  if (!(std::isfinite(motion_noise_fraction) && motion_noise_fraction >= 0.0)) {
    return OutOfRange("motion_noise_fraction", motion_noise_fraction, ">= 0");
  }
  if (!(std::isfinite(heading_noise_std_rad) && heading_noise_std_rad >= 0.0)) {
    return OutOfRange("heading_noise_std_rad", heading_noise_std_rad, ">= 0");
  }
  if (!(reverse_probability >= 0.0 && reverse_probability <= 0.5)) {
    return OutOfRange("reverse_probability", reverse_probability, "in [0, 0.5]");
  }
  if (!(recovery_floor >= 0.0 && recovery_floor < 1.0)) {
    return OutOfRange("recovery_floor", recovery_floor, "in [0, 1)");
  }
  if (!(residual_ratio_near >= 0.0 && residual_ratio_near <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "route grid options: residual_ratio_near must be in [0, 1], got ", residual_ratio_near));
  }
  if (!(std::isfinite(junction_radius_m) && junction_radius_m >= 0.0)) {
    return OutOfRange("junction_radius_m", junction_radius_m, ">= 0");
  }
  if (max_cells < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("route grid options: max_cells must be >= 2, got ", max_cells));
  }
  if (absl::Status status = likelihood.Validate(); !status.ok()) return status;
  return state.Validate();
}

absl::StatusOr<RouteGridFilter> RouteGridFilter::Create(
    std::shared_ptr<const RouteObservationModel> model, const RouteGridOptions& options) {
  if (model == nullptr) return absl::InvalidArgumentError("route grid: the observation model is null");
  if (absl::Status status = options.Validate(); !status.ok()) return status;
  const double length_m = model->map().polyline().total_length_m();
  const double cells = std::floor(length_m / options.cell_m) + 1.0;
  if (!(cells <= options.max_cells)) {
    return absl::InvalidArgumentError(absl::StrCat("route grid: a ", length_m, " m route at ",
                                                   options.cell_m, " m cells needs ", cells,
                                                   " cells, more than max_cells ",
                                                   options.max_cells));
  }
  return RouteGridFilter(std::move(model), options, std::max(2, static_cast<int>(cells)));
}

RouteGridFilter::RouteGridFilter(std::shared_ptr<const RouteObservationModel> model,
                                 const RouteGridOptions& options, int num_cells)
    : model_(std::move(model)),
      options_(options),
      likelihood_(WithOdometryHeadingNoise(options.likelihood, options.heading_noise_std_rad),
                  model_->descriptor_dim()),
      consistency_(options.residual_ratio_near, options.state.consistency_window),
      start_m_(model_->map().polyline().start_arc_length_m()),
      end_m_(model_->map().polyline().end_arc_length_m()),
      num_cells_(num_cells) {
  for (const map::Anchor& anchor : model_->map().anchors()) anchor_s_m_.push_back(anchor.arc_length_m);
  BuildJunctions();
  BuildTurnTangents();
  InitializeGlobal();
}

void RouteGridFilter::BuildTurnTangents() {
  turn_tangent_.clear();
  if (!likelihood_.has_turn()) return;
  const map::Route& route = model_->map().polyline();
  turn_tangent_.resize(num_cells_);
  for (int i = 0; i < num_cells_; ++i) turn_tangent_[i] = TurnTangent(route, arc_length_m(i, 1));
}

void RouteGridFilter::MatchTurns(int r, int shift_cells, double turn_rad) {
  if (turn_tangent_.empty()) return;
  const int begin = std::max(0, shift_cells);
  const int end = std::min(num_cells_, num_cells_ + shift_cells);
  if (end <= begin) return;
  std::vector<double>& route_turn = route_turn_[r];
  if (route_turn.empty() || shift_cells != turn_shift_[r]) {
    route_turn.assign(num_cells_, 0.0);
    for (int i = begin; i < end; ++i) {
      route_turn[i] = map::NormalizeAngle(turn_tangent_[i] - turn_tangent_[i - shift_cells]);
    }
    turn_shift_[r] = shift_cells;
  }
  const double turn = map::NormalizeAngle(turn_rad);
  turn_factor_.resize(end - begin);
  for (int i = begin; i < end; ++i) {
    // Both angles in (−π, π]: one correction brings the difference there.
    double u = turn - route_turn[i];
    if (u > std::numbers::pi) u -= 2.0 * std::numbers::pi;
    if (u < -std::numbers::pi) u += 2.0 * std::numbers::pi;
    turn_factor_[i - begin] = u;
  }
  likelihood_.TurnFactorInPlace(turn_factor_);
  std::vector<double>& p = p_[r];
  for (int i = begin; i < end; ++i) p[i] *= turn_factor_[i - begin];
}

void RouteGridFilter::BuildJunctions() {
  junctions_.clear();
  const double radius = options_.junction_radius_m;
  if (!(radius > 0.0)) return;
  const map::Route& route = model_->map().polyline();
  // Each cell's position, and its tangent from its neighbours' positions
  // (the geometry's, not the vertices' interpolated headings).
  std::vector<Pose2> at(num_cells_);
  for (int i = 0; i < num_cells_; ++i) at[i] = route.PoseAtArcLength(arc_length_m(i, 1));
  std::vector<double> tangent(num_cells_);
  for (int i = 0; i < num_cells_; ++i) {
    const Pose2& a = at[std::max(0, i - 1)];
    const Pose2& b = at[std::min(num_cells_ - 1, i + 1)];
    tangent[i] = std::atan2(b.y_m - a.y_m, b.x_m - a.x_m);
  }
  // Cells by their square of edge `radius`: the candidates of a cell lie in
  // the 3×3 squares about its own.
  const double inv_radius = 1.0 / radius;
  std::vector<std::pair<uint64_t, int>> keyed(num_cells_);
  for (int i = 0; i < num_cells_; ++i) keyed[i] = {CellKeyOf(at[i].x_m, at[i].y_m, inv_radius), i};
  std::sort(keyed.begin(), keyed.end());
  const int separation_cells = static_cast<int>(std::ceil(4.0 * radius / options_.cell_m));
  const double min_alignment = std::cos(std::numbers::pi / 4.0);
  // partners[i]: the nearest candidate of each other pass (ascending j).
  std::vector<std::vector<int>> partners(num_cells_);
  std::vector<std::pair<int, double>> candidates;  // (j, squared distance)
  for (int i = 0; i < num_cells_; ++i) {
    candidates.clear();
    const uint64_t own = CellKeyOf(at[i].x_m, at[i].y_m, inv_radius);
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        const uint64_t key = CellKey(CellX(own) + dx, CellY(own) + dy);
        auto it = std::lower_bound(keyed.begin(), keyed.end(), std::make_pair(key, -1));
        for (; it != keyed.end() && it->first == key; ++it) {
          const int j = it->second;
          if (std::abs(j - i) < separation_cells) continue;
          const double d2 = (at[j].x_m - at[i].x_m) * (at[j].x_m - at[i].x_m) +
                            (at[j].y_m - at[i].y_m) * (at[j].y_m - at[i].y_m);
          if (d2 > radius * radius) continue;
          if (std::abs(std::cos(tangent[j] - tangent[i])) < min_alignment) continue;
          candidates.emplace_back(j, d2);
        }
      }
    }
    // Candidates by arc length; a gap of more than the separation starts
    // another pass, whose nearest candidate is kept.
    std::sort(candidates.begin(), candidates.end());
    double best_d2 = 0.0;
    for (size_t c = 0; c < candidates.size(); ++c) {
      const auto [j, d2] = candidates[c];
      if (c == 0 || j - candidates[c - 1].first > separation_cells) {
        partners[i].push_back(j);
        best_d2 = d2;
      } else if (d2 < best_d2) {
        partners[i].back() = j;
        best_d2 = d2;
      }
    }
  }
  for (int i = 0; i < num_cells_; ++i) {
    for (const int j : partners[i]) {
      if (j <= i || std::find(partners[j].begin(), partners[j].end(), i) == partners[j].end()) {
        continue;
      }
      junctions_.push_back({i, j, std::cos(tangent[j] - tangent[i]) > 0.0});
    }
  }
}

std::vector<PoseMode> RouteGridFilter::JoinAtJunctions(const std::vector<PoseMode>& runs,
                                                       const std::vector<int>& run_of_bin,
                                                       int bin_cells) const {
  std::vector<int> parent(runs.size());
  for (size_t m = 0; m < runs.size(); ++m) parent[m] = static_cast<int>(m);
  const auto find = [&](int m) {
    while (parent[m] != m) m = parent[m] = parent[parent[m]];
    return m;
  };
  for (const Junction& k : junctions_) {
    const int a = run_of_bin[k.i / bin_cells];
    const int b = run_of_bin[k.j / bin_cells];
    if (a < 0 || b < 0) continue;
    const int ra = find(a), rb = find(b);
    if (ra != rb) parent[std::max(ra, rb)] = std::min(ra, rb);
  }
  // Per class: the weights add, the positions' moments combine in the plane
  // (parallel axes), the heaviest run gives the heading and its variance.
  std::vector<PoseMode> joined;
  std::vector<int> index_of_root(runs.size(), -1);
  std::vector<int> heaviest;
  for (size_t m = 0; m < runs.size(); ++m) {
    const int root = find(static_cast<int>(m));
    if (index_of_root[root] < 0) {
      index_of_root[root] = static_cast<int>(joined.size());
      joined.emplace_back();
      heaviest.push_back(static_cast<int>(m));
    }
    const int c = index_of_root[root];
    PoseMode& mode = joined[c];
    mode.weight += runs[m].weight;
    mode.pose.x_m += runs[m].weight * runs[m].pose.x_m;
    mode.pose.y_m += runs[m].weight * runs[m].pose.y_m;
    if (runs[m].weight > runs[heaviest[c]].weight) heaviest[c] = static_cast<int>(m);
  }
  for (size_t c = 0; c < joined.size(); ++c) {
    joined[c].pose.x_m /= joined[c].weight;
    joined[c].pose.y_m /= joined[c].weight;
    joined[c].pose.theta_rad = runs[heaviest[c]].pose.theta_rad;
    joined[c].covariance(2, 2) = runs[heaviest[c]].covariance(2, 2);
  }
  for (size_t m = 0; m < runs.size(); ++m) {
    PoseMode& mode = joined[index_of_root[find(static_cast<int>(m))]];
    const Eigen::Vector2d d(runs[m].pose.x_m - mode.pose.x_m, runs[m].pose.y_m - mode.pose.y_m);
    mode.covariance.topLeftCorner<2, 2>() +=
        (runs[m].weight / mode.weight) *
        (runs[m].covariance.topLeftCorner<2, 2>() + d * d.transpose());
  }
  return joined;
}

void RouteGridFilter::ShareAtJunctions() {
  for (const Junction& k : junctions_) {
    for (int r = 0; r < 2; ++r) {
      double& a = p_[r][k.i];
      double& b = p_[k.same_direction ? r : 1 - r][k.j];
      a = b = 0.5 * (a + b);
    }
  }
}

void RouteGridFilter::InitializeGlobal() {
  const double uniform = 1.0 / (2.0 * num_cells_);
  for (int r = 0; r < 2; ++r) {
    p_[r].assign(num_cells_, uniform);
    offset_[r] = 0.0;
  }
  consistency_.Reset();
  travelled_m_ = std::numeric_limits<double>::infinity();
}

absl::Status RouteGridFilter::InitializeGaussian(const Pose2& mean,
                                                 const Eigen::Matrix3d& covariance) {
  if (!Finite(mean) || !covariance.allFinite()) {
    return absl::InvalidArgumentError("route grid: the prior mean or covariance is not finite");
  }
  if (covariance(0, 0) < 0.0 || covariance(1, 1) < 0.0 || covariance(2, 2) < 0.0) {
    return absl::InvalidArgumentError("route grid: the prior covariance has a negative variance");
  }
  const RouteProjection projection = model_->Project(Eigen::Vector2d(mean.x_m, mean.y_m));
  const double std_m = std::max(options_.cell_m, std::sqrt(covariance(0, 0) + covariance(1, 1)));
  const double tangent = model_->map().polyline().PoseAtArcLength(projection.arc_length_m).theta_rad;
  const double agreement = std::cos(map::NormalizeAngle(mean.theta_rad - tangent));
  const double theta_var = covariance(2, 2);
  const double kappa = theta_var >= std::numbers::pi * std::numbers::pi ? 0.0
                       : theta_var > 0.0                                 ? std::min(1e3, 1.0 / theta_var)
                                                                         : 1e3;
  // Weights of (forward, backward) ∝ exp(±κ·cos Δ), shifted for range.
  const double direction_weight[2] = {1.0, std::exp(-2.0 * kappa * agreement)};
  const double scale = 1.0 / (direction_weight[0] + direction_weight[1]);
  for (int r = 0; r < 2; ++r) {
    offset_[r] = 0.0;
    p_[r].resize(num_cells_);
    for (int i = 0; i < num_cells_; ++i) {
      const double z = (arc_length_m(i, r == 0 ? 1 : -1) - projection.arc_length_m) / std_m;
      p_[r][i] = direction_weight[r] * scale * std::exp(-0.5 * z * z);
    }
  }
  Normalize();
  consistency_.Reset();
  travelled_m_ = std::numeric_limits<double>::infinity();
  return absl::OkStatus();
}

double RouteGridFilter::arc_length_m(int cell, int direction) const {
  const double offset = offset_[direction > 0 ? 0 : 1];
  return std::min(end_m_, start_m_ + (cell + offset) * options_.cell_m);
}

double RouteGridFilter::probability(int cell, int direction) const {
  return p_[direction > 0 ? 0 : 1][cell];
}

double RouteGridFilter::Shift(int r, double cells, int* whole_cells) {
  const double total = offset_[r] + cells;
  const double whole = std::floor(total);
  offset_[r] = total - whole;
  *whole_cells = static_cast<int>(
      std::clamp(whole, -static_cast<double>(num_cells_), static_cast<double>(num_cells_)));
  std::vector<double>& p = p_[r];
  if (whole == 0.0) return 0.0;
  double dropped = 0.0;
  if (std::abs(whole) >= num_cells_) {
    for (const double v : p) dropped += v;
    std::fill(p.begin(), p.end(), 0.0);
    return dropped;
  }
  const int k = static_cast<int>(whole);
  if (k > 0) {
    for (int i = num_cells_ - k; i < num_cells_; ++i) dropped += p[i];
    std::move_backward(p.begin(), p.end() - k, p.end());
    std::fill(p.begin(), p.begin() + k, 0.0);
  } else {
    for (int i = 0; i < -k; ++i) dropped += p[i];
    std::move(p.begin() - k, p.end(), p.begin());
    std::fill(p.end() + k, p.end(), 0.0);
  }
  return dropped;
}

void RouteGridFilter::Blur(int r, double variance_cells) {
  if (!(variance_cells > 0.0)) return;
  const int passes = static_cast<int>(std::ceil(variance_cells / 0.5));
  const double a = variance_cells / (2.0 * passes);
  std::vector<double>& p = p_[r];
  scratch_.resize(num_cells_);
  for (int pass = 0; pass < passes; ++pass) {
    for (int i = 0; i < num_cells_; ++i) {
      const double left = i > 0 ? p[i - 1] : 0.0;
      const double right = i + 1 < num_cells_ ? p[i + 1] : 0.0;
      scratch_[i] = a * (left + right) + (1.0 - 2.0 * a) * p[i];
    }
    p.swap(scratch_);
  }
}

void RouteGridFilter::Normalize() {
  double total = 0.0;
  for (int r = 0; r < 2; ++r) {
    for (const double v : p_[r]) total += v;
  }
  if (!(total > 0.0) || !std::isfinite(total)) {
    InitializeGlobal();
    return;
  }
  const double inv = 1.0 / total;
  for (int r = 0; r < 2; ++r) {
    for (double& v : p_[r]) v *= inv;
  }
}

absl::StatusOr<RouteGridUpdateStats> RouteGridFilter::Predict(const Pose2& odometry_increment) {
  if (!Finite(odometry_increment)) {
    return absl::InvalidArgumentError(
        absl::StrCat("route grid: odometry increment is not finite: (", odometry_increment.x_m,
                     ", ", odometry_increment.y_m, ", ", odometry_increment.theta_rad, ")"));
  }
  RouteGridUpdateStats stats;
  stats.dropped_mass = Move(odometry_increment);
  stats.estimate = Estimate();
  return stats;
}

double RouteGridFilter::Move(const Pose2& odometry_increment) {
  double dropped_mass = 0.0;
  const double distance = odometry_increment.x_m;
  travelled_m_ += std::hypot(odometry_increment.x_m, odometry_increment.y_m);
  const double sigma =
      std::hypot(options_.motion_noise_std_m, options_.motion_noise_fraction * distance);
  const double variance_cells = (sigma / options_.cell_m) * (sigma / options_.cell_m);
  for (int r = 0; r < 2; ++r) {
    const double direction = r == 0 ? 1.0 : -1.0;
    int whole = 0;  // the cells the mass moved by, for the turn term
    dropped_mass += Shift(r, direction * distance / options_.cell_m, &whole);
    MatchTurns(r, whole, odometry_increment.theta_rad);
    Blur(r, variance_cells);
  }
  ShareAtJunctions();
  // Turns: exchange reverse_probability of each direction's mass (by cell
  // index; the two grids' offsets differ by less than a cell).
  const double q = options_.reverse_probability;
  if (q > 0.0) {
    for (int i = 0; i < num_cells_; ++i) {
      const double forward = p_[0][i];
      const double backward = p_[1][i];
      p_[0][i] = (1.0 - q) * forward + q * backward;
      p_[1][i] = (1.0 - q) * backward + q * forward;
    }
  }
  Normalize();
  const double floor = options_.recovery_floor;
  if (floor > 0.0) {
    const double uniform = floor / (2.0 * num_cells_);
    for (int r = 0; r < 2; ++r) {
      for (double& v : p_[r]) v = (1.0 - floor) * v + uniform;
    }
  }
  return dropped_mass;
}

absl::StatusOr<RouteGridUpdateStats> RouteGridFilter::Correct(const Eigen::VectorXf& z_obs) {
  absl::StatusOr<ObservationTerms> terms = model_->PrepareObservation(z_obs);
  if (!terms.ok()) return terms.status();
  const double weight = likelihood_.ObservationWeight(travelled_m_);
  travelled_m_ = 0.0;
  const int last_segment = static_cast<int>(anchor_s_m_.size()) - 2;
  // e of every cell, then ℓ_d of all of them at once (vectorised). With
  // heading-aware views the backward cells' own views are never used (they
  // are set below), so only the forward cells' are computed.
  log_likelihood_.resize(2 * static_cast<Eigen::Index>(num_cells_));
  const int own_view_directions = options_.heading_aware_views ? 1 : 2;
  for (int r = 0; r < own_view_directions; ++r) {
    double* residual_sq = log_likelihood_.data() + static_cast<size_t>(r) * num_cells_;
    int j = 0;  // anchor segment, moving with s (the cells are in increasing s)
    for (int i = 0; i < num_cells_; ++i) {
      const double s = arc_length_m(i, r == 0 ? 1 : -1);
      while (j < last_segment && s >= anchor_s_m_[j + 1]) ++j;
      const double t =
          std::clamp((s - anchor_s_m_[j]) / (anchor_s_m_[j + 1] - anchor_s_m_[j]), 0.0, 1.0);
      residual_sq[i] = std::max(0.0, terms->a[j] - 2.0 * t * terms->b[j] + t * t * terms->c[j]);
    }
  }
  // The map's views face its direction of travel. A cell facing the other
  // way is seen with the view of another pass that drove its way at that
  // place (an opposite junction); without one the map has no view of what
  // it faces, and the observation tells it nothing: e is the route's mean.
  double* forward_e = log_likelihood_.data();
  double* backward_e = log_likelihood_.data() + num_cells_;
  if (options_.heading_aware_views) {
    std::fill(backward_e, backward_e + num_cells_, terms->mean_residual_sq);
    for (const Junction& k : junctions_) {
      if (k.same_direction) continue;
      backward_e[k.j] = forward_e[k.i];
      backward_e[k.i] = forward_e[k.j];
    }
  }
  likelihood_.DescriptorInPlace(log_likelihood_);
  log_likelihood_ *= weight;
  const double max_log = log_likelihood_.maxCoeff();
  // Whole-array operations on the aligned array (the split into packets
  // depends only on its size), then a scalar product and sum: the same bits
  // in every process, whatever the alignment of p_.
  log_likelihood_ = (log_likelihood_ - max_log).exp();
  double sum = 0.0;
  for (int r = 0; r < 2; ++r) {
    const double* factor = log_likelihood_.data() + static_cast<size_t>(r) * num_cells_;
    for (int i = 0; i < num_cells_; ++i) {
      p_[r][i] *= factor[i];
      sum += p_[r][i];
    }
  }
  RouteGridUpdateStats stats;
  stats.log_mean_likelihood = max_log + std::log(sum);
  Normalize();
  stats.estimate = Estimate();
  LocalizationEstimate& estimate = stats.estimate;
  ObserveAtEstimate(
      model_->SquaredResidual(*terms, Eigen::Vector2d(estimate.pose.x_m, estimate.pose.y_m)),
      model_->MeanSquaredResidual(*terms), options_.state, &consistency_, &estimate);
  return stats;
}

absl::StatusOr<RouteGridUpdateStats> RouteGridFilter::Update(const Pose2& odometry_increment,
                                                             const Eigen::VectorXf& z_obs) {
  if (!Finite(odometry_increment)) return Predict(odometry_increment);
  if (z_obs.size() != model_->descriptor_dim() || !z_obs.allFinite()) {
    return model_->PrepareObservation(z_obs).status();
  }
  // The motion without Predict's estimate, which Correct replaces.
  const double dropped_mass = Move(odometry_increment);
  absl::StatusOr<RouteGridUpdateStats> corrected = Correct(z_obs);
  if (corrected.ok()) corrected->dropped_mass = dropped_mass;
  return corrected;
}

std::vector<Particle> RouteGridFilter::Cells(double min_weight) const {
  const map::Route& route = model_->map().polyline();
  std::vector<Particle> cells;
  for (int r = 0; r < 2; ++r) {
    for (int i = 0; i < num_cells_; ++i) {
      if (p_[r][i] < min_weight || p_[r][i] == 0.0) continue;
      Pose2 pose = route.PoseAtArcLength(arc_length_m(i, r == 0 ? 1 : -1));
      if (r == 1) pose.theta_rad = map::NormalizeAngle(pose.theta_rad + std::numbers::pi);
      cells.push_back({pose, p_[r][i]});
    }
  }
  return cells;
}

LocalizationEstimate RouteGridFilter::Estimate() const {
  // Modes along the route: bins of ~mode_cell_m of the mass summed over both
  // directions; runs of bins holding ≥ kEstimateMinWeight form a mode.
  const map::Route& route = model_->map().polyline();
  const int bin_cells =
      std::max(1, static_cast<int>(std::lround(options_.state.mode_cell_m / options_.cell_m)));
  struct Run {
    double weight = 0.0, forward = 0.0, sum_s = 0.0, sum_s2 = 0.0;
  };
  std::vector<Run> bins;
  bins.reserve(num_cells_ / bin_cells + 1);
  double total = 0.0, total_s = 0.0, total_s2 = 0.0;
  for (int begin = 0; begin < num_cells_; begin += bin_cells) {
    const int end = std::min(num_cells_, begin + bin_cells);
    Run& bin = bins.emplace_back();
    for (int i = begin; i < end; ++i) {
      for (int r = 0; r < 2; ++r) {
        const double w = p_[r][i];
        const double si = arc_length_m(i, r == 0 ? 1 : -1) - start_m_;
        bin.weight += w;
        if (r == 0) bin.forward += w;
        bin.sum_s += w * si;
        bin.sum_s2 += w * si * si;
      }
    }
    total += bin.weight;
    total_s += bin.sum_s;
    total_s2 += bin.sum_s2;
  }
  // The highest-density region: bins by mass, heaviest first, until the
  // rest holds at most kOutsideModesMass of the total.
  std::vector<int> order(bins.size());
  for (size_t b = 0; b < bins.size(); ++b) order[b] = static_cast<int>(b);
  std::sort(order.begin(), order.end(), [&](int a, int b) {
    return bins[a].weight > bins[b].weight || (bins[a].weight == bins[b].weight && a < b);
  });
  std::vector<bool> in_region(bins.size(), false);
  double kept = 0.0;
  for (const int b : order) {
    if (kept >= (1.0 - kOutsideModesMass) * total || bins[b].weight <= 0.0) break;
    in_region[b] = true;
    kept += bins[b].weight;
  }
  std::vector<Run> runs;
  std::vector<int> run_of_bin(bins.size(), -1);
  bool open = false;
  for (size_t b = 0; b < bins.size(); ++b) {
    if (!in_region[b]) {
      open = false;
      continue;
    }
    if (!open) runs.emplace_back();
    open = true;
    run_of_bin[b] = static_cast<int>(runs.size()) - 1;
    Run& run = runs.back();
    run.weight += bins[b].weight;
    run.forward += bins[b].forward;
    run.sum_s += bins[b].sum_s;
    run.sum_s2 += bins[b].sum_s2;
  }
  LocalizationEstimate estimate;
  if (total > 0.0) {
    const double mean = total_s / total;
    estimate.cloud_std_m = std::sqrt(std::max(0.0, total_s2 / total - mean * mean));
  }
  std::vector<PoseMode> modes;
  for (const Run& run : runs) {
    PoseMode mode;
    mode.weight = run.weight;
    const double mean_s = run.sum_s / run.weight;
    const double var_s = std::max(0.0, run.sum_s2 / run.weight - mean_s * mean_s);
    mode.pose = route.PoseAtArcLength(start_m_ + mean_s);
    const double forward = run.forward / run.weight;
    if (forward < 0.5) mode.pose.theta_rad = map::NormalizeAngle(mode.pose.theta_rad + std::numbers::pi);
    // Along-route spread in the plane of the tangent; the heading's circular
    // variance from the two directions' shares (R = |2f − 1|).
    const Eigen::Vector2d tangent(std::cos(mode.pose.theta_rad), std::sin(mode.pose.theta_rad));
    mode.covariance.topLeftCorner<2, 2>() = var_s * tangent * tangent.transpose();
    const double resultant = std::abs(2.0 * forward - 1.0);
    mode.covariance(2, 2) = resultant > 0.0 ? std::min(std::numbers::pi * std::numbers::pi,
                                                       -2.0 * std::log(resultant))
                                            : std::numbers::pi * std::numbers::pi;
    modes.push_back(mode);
  }
  if (!junctions_.empty() && modes.size() > 1)
    modes = JoinAtJunctions(modes, run_of_bin, bin_cells);
  std::stable_sort(modes.begin(), modes.end(),
                   [](const PoseMode& a, const PoseMode& b) { return a.weight > b.weight; });
  SetModesAndState(std::move(modes), consistency_, options_.state, &estimate);
  return estimate;
}

}  // namespace flatvpr::mcl
