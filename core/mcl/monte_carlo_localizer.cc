#include "core/mcl/monte_carlo_localizer.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/map/route.h"
#include "core/mcl/resampling.h"

namespace flatvpr::mcl {
namespace {

constexpr double kNegativeInfinity = -std::numeric_limits<double>::infinity();

bool IsFinite(const Pose2& pose) {
  return std::isfinite(pose.x_m) && std::isfinite(pose.y_m) && std::isfinite(pose.theta_rad);
}

absl::Status NotFiniteAndPositive(const char* field, double value) {
  return absl::InvalidArgumentError(
      absl::StrCat("mcl options: ", field, " must be finite and > 0, got ", value));
}

absl::Status NotFiniteAndNonNegative(const char* field, double value) {
  return absl::InvalidArgumentError(
      absl::StrCat("mcl options: ", field, " must be finite and >= 0, got ", value));
}

bool PositiveFinite(double value) { return std::isfinite(value) && value > 0.0; }
bool NonNegativeFinite(double value) { return std::isfinite(value) && value >= 0.0; }

// log(exp(a) + exp(b)) for a, b possibly −∞.
double LogAddExp(double a, double b) {
  if (a == kNegativeInfinity) return b;
  if (b == kNegativeInfinity) return a;
  const double high = std::max(a, b);
  return high + std::log1p(std::exp(-std::abs(a - b)));
}

// A histogram bin of the KLD count: three 21-bit signed cell indices.
uint64_t BinKey(double x, double y, double theta, double bin_xy, double bin_theta) {
  const auto cell = [](double value, double edge) {
    return static_cast<uint64_t>(static_cast<int64_t>(std::floor(value / edge))) & 0x1FFFFF;
  };
  return (cell(x, bin_xy) << 42) | (cell(y, bin_xy) << 21) | cell(theta, bin_theta);
}

}  // namespace

absl::Status MclOptions::Validate() const {
  if (num_particles < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("mcl options: num_particles must be >= 1, got ", num_particles));
  }
  if (!NonNegativeFinite(motion_noise_std_m)) {
    return NotFiniteAndNonNegative("motion_noise_std_m", motion_noise_std_m);
  }
  if (!NonNegativeFinite(heading_noise_std_rad)) {
    return NotFiniteAndNonNegative("heading_noise_std_rad", heading_noise_std_rad);
  }
  if (absl::Status status = likelihood.Validate(); !status.ok()) return status;
  if (!(residual_ratio_near >= 0.0 && residual_ratio_near <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "mcl options: residual_ratio_near must be in [0, 1], got ", residual_ratio_near));
  }
  if (langevin_steps < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("mcl options: langevin_steps must be >= 0, got ", langevin_steps));
  }
  if (!NonNegativeFinite(langevin_step_size)) {
    return NotFiniteAndNonNegative("langevin_step_size", langevin_step_size);
  }
  if (!NonNegativeFinite(langevin_noise_std)) {
    return NotFiniteAndNonNegative("langevin_noise_std", langevin_noise_std);
  }
  if (!(resample_threshold >= 0.0 && resample_threshold <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "mcl options: resample_threshold must be in [0, 1], got ", resample_threshold));
  }
  if (!(std::isfinite(view_radius_m) && view_radius_m >= 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("mcl options: view_radius_m must be finite and >= 0, got ", view_radius_m));
  }
  if (!(std::isfinite(regularization_cell_m) && regularization_cell_m >= 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "mcl options: regularization_cell_m must be finite and >= 0, got ", regularization_cell_m));
  }
  if (!NonNegativeFinite(extent_padding_m)) {
    return NotFiniteAndNonNegative("extent_padding_m", extent_padding_m);
  }
  if (!NonNegativeFinite(heading_init_noise_rad)) {
    return NotFiniteAndNonNegative("heading_init_noise_rad", heading_init_noise_rad);
  }
  if (kld_adaptive) {
    if (!PositiveFinite(kld_epsilon)) return NotFiniteAndPositive("kld_epsilon", kld_epsilon);
    if (!PositiveFinite(kld_z)) return NotFiniteAndPositive("kld_z", kld_z);
    if (!PositiveFinite(kld_bin_xy_m)) return NotFiniteAndPositive("kld_bin_xy_m", kld_bin_xy_m);
    if (!PositiveFinite(kld_bin_heading_rad)) {
      return NotFiniteAndPositive("kld_bin_heading_rad", kld_bin_heading_rad);
    }
    if (min_particles < 1 || min_particles > num_particles || num_particles > max_particles) {
      return absl::InvalidArgumentError(absl::StrCat(
          "mcl options: need 1 <= min_particles <= num_particles <= max_particles, got ",
          min_particles, ", ", num_particles, ", ", max_particles));
    }
  }
  const bool recovery_off = alpha_slow == 0.0 && alpha_fast == 0.0;
  if (!recovery_off && !(alpha_slow > 0.0 && alpha_slow < alpha_fast && alpha_fast <= 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "mcl options: need alpha_slow = alpha_fast = 0 (off) or 0 < alpha_slow < alpha_fast <= 1, "
        "got ",
        alpha_slow, ", ", alpha_fast));
  }
  return state.Validate();
}

MclOptions MclOptions::Paper() {
  MclOptions options;
  options.estimate_heading = false;
  options.likelihood.sigma_obs = 0.20;
  options.likelihood.dof = 0.0;
  options.likelihood.student_t_nu = 0.0;
  options.likelihood.corridor_sigma_m = 0.0;
  options.global_initialization = GlobalInitialization::kBoundingBox;
  options.alpha_slow = 0.0;
  options.alpha_fast = 0.0;
  options.regularization_cell_m = 0.0;
  options.state.check_route_distance = false;
  return options;
}

absl::StatusOr<MonteCarloLocalizer> MonteCarloLocalizer::Create(
    std::shared_ptr<const RouteObservationModel> model, const MclOptions& options) {
  if (model == nullptr) return absl::InvalidArgumentError("mcl: the observation model is null");
  if (absl::Status status = options.Validate(); !status.ok()) return status;
  return MonteCarloLocalizer(std::move(model), options);
}

MonteCarloLocalizer::MonteCarloLocalizer(std::shared_ptr<const RouteObservationModel> model,
                                         const MclOptions& options)
    : model_(std::move(model)),
      options_(options),
      likelihood_(options.likelihood, model_->descriptor_dim()),
      consistency_(options.residual_ratio_near, options.state.consistency_window),
      rng_(options.seed),
      log_w_slow_(kNegativeInfinity),
      log_w_fast_(kNegativeInfinity) {
  const Eigen::Vector2d padding = Eigen::Vector2d::Constant(options_.extent_padding_m);
  extent_min_m_ = model_->extent_min_m() - padding;
  extent_max_m_ = model_->extent_max_m() + padding;
  InitializeGlobal(0.0);
}

void MonteCarloLocalizer::Resize(int n) {
  x_m_.resize(n);
  y_m_.resize(n);
  if (options_.estimate_heading) {
    theta_rad_.resize(n);
    cos_theta_.resize(n);
    sin_theta_.resize(n);
  }
  log_weight_.assign(n, -std::log(static_cast<double>(n)));
  weight_.assign(n, 1.0 / n);
}

void MonteCarloLocalizer::DrawGlobalParticle(int i) {
  if (options_.global_initialization == GlobalInitialization::kBoundingBox) {
    x_m_[i] = rng_.Uniform(extent_min_m_.x(), extent_max_m_.x());
    y_m_[i] = rng_.Uniform(extent_min_m_.y(), extent_max_m_.y());
    if (options_.estimate_heading) {
      SetParticleHeading(i, map::NormalizeAngle(rng_.Uniform(-std::numbers::pi, std::numbers::pi)));
    }
    return;
  }
  const map::Route& route = model_->map().polyline();
  const Pose2 on_route =
      route.PoseAtArcLength(rng_.Uniform(route.start_arc_length_m(), route.end_arc_length_m()));
  const LikelihoodParameters& corridor = options_.likelihood;
  double lateral = 0.0;
  if (corridor.corridor_sigma_m > 0.0) {
    lateral = std::clamp(corridor.corridor_sigma_m * rng_.Normal(),
                         -corridor.corridor_half_width_m, corridor.corridor_half_width_m);
  }
  x_m_[i] = on_route.x_m - std::sin(on_route.theta_rad) * lateral;
  y_m_[i] = on_route.y_m + std::cos(on_route.theta_rad) * lateral;
  if (options_.estimate_heading) {
    const double reverse = rng_.Uniform() < 0.5 ? std::numbers::pi : 0.0;
    SetParticleHeading(i, map::NormalizeAngle(on_route.theta_rad + reverse +
                                              options_.heading_init_noise_rad * rng_.Normal()));
  }
}

void MonteCarloLocalizer::SetParticleHeading(int i, double theta_rad) {
  theta_rad_[i] = theta_rad;
  cos_theta_[i] = std::cos(theta_rad);
  sin_theta_[i] = std::sin(theta_rad);
}

void MonteCarloLocalizer::InitializeGlobal(double heading_rad) {
  Resize(options_.num_particles);
  for (int i = 0; i < options_.num_particles; ++i) DrawGlobalParticle(i);
  heading_rad_ = map::NormalizeAngle(heading_rad);
  log_w_slow_ = log_w_fast_ = kNegativeInfinity;
  consistency_.Reset();
  travelled_m_ = std::numeric_limits<double>::infinity();
}

absl::Status MonteCarloLocalizer::InitializeGaussian(const Pose2& mean,
                                                     const Eigen::Matrix3d& covariance) {
  if (!IsFinite(mean) || !covariance.allFinite()) {
    return absl::InvalidArgumentError("mcl: the prior mean or covariance is not finite");
  }
  const int dim = options_.estimate_heading ? 3 : 2;
  const Eigen::MatrixXd block = covariance.topLeftCorner(dim, dim);
  const double scale = std::max(1.0, block.cwiseAbs().maxCoeff());
  if ((block - block.transpose()).cwiseAbs().maxCoeff() > 1e-12 * scale) {
    return absl::InvalidArgumentError("mcl: the prior covariance is not symmetric");
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(block);
  if (eigen.eigenvalues().minCoeff() < -1e-12 * scale) {
    return absl::InvalidArgumentError(
        absl::StrCat("mcl: the prior covariance is not positive semi-definite (eigenvalue ",
                     eigen.eigenvalues().minCoeff(), ")"));
  }
  // covariance = V·Λ·Vᵀ; samples mean + V·sqrt(Λ)·ξ.
  const Eigen::MatrixXd root =
      eigen.eigenvectors() * eigen.eigenvalues().cwiseMax(0.0).cwiseSqrt().asDiagonal();
  Resize(options_.num_particles);
  Eigen::VectorXd xi(dim);
  for (int i = 0; i < options_.num_particles; ++i) {
    for (int k = 0; k < dim; ++k) xi[k] = rng_.Normal();
    const Eigen::VectorXd delta = root * xi;
    x_m_[i] = mean.x_m + delta[0];
    y_m_[i] = mean.y_m + delta[1];
    if (options_.estimate_heading)
      SetParticleHeading(i, map::NormalizeAngle(mean.theta_rad + delta[2]));
  }
  heading_rad_ = map::NormalizeAngle(mean.theta_rad);
  log_w_slow_ = log_w_fast_ = kNegativeInfinity;
  consistency_.Reset();
  travelled_m_ = std::numeric_limits<double>::infinity();
  return absl::OkStatus();
}

void MonteCarloLocalizer::SetHeading(double heading_rad) {
  heading_rad_ = map::NormalizeAngle(heading_rad);
}

absl::StatusOr<MclUpdateStats> MonteCarloLocalizer::Predict(const Pose2& odometry_increment) {
  if (!IsFinite(odometry_increment)) {
    return absl::InvalidArgumentError(
        absl::StrCat("mcl: odometry increment is not finite: (", odometry_increment.x_m, ", ",
                     odometry_increment.y_m, ", ", odometry_increment.theta_rad, ")"));
  }
  Move(odometry_increment);
  MclUpdateStats stats;
  stats.effective_sample_size = EffectiveSampleSize(weight_);
  stats.num_particles = num_particles();
  stats.estimate = Estimate();
  return stats;
}

void MonteCarloLocalizer::Move(const Pose2& odometry_increment) {
  const int n = num_particles();
  const double sigma = options_.motion_noise_std_m;
  const double dx = odometry_increment.x_m;
  const double dy = odometry_increment.y_m;
  if (options_.estimate_heading) {
    const double sigma_theta = options_.heading_noise_std_rad;
    for (int i = 0; i < n; ++i) {
      const double mx = dx + sigma * rng_.Normal();
      const double my = dy + sigma * rng_.Normal();
      const double c = cos_theta_[i];
      const double s = sin_theta_[i];
      x_m_[i] += c * mx - s * my;
      y_m_[i] += s * mx + c * my;
      SetParticleHeading(i, map::NormalizeAngle(theta_rad_[i] + odometry_increment.theta_rad +
                                                sigma_theta * rng_.Normal()));
    }
  } else {
    // The noise is isotropic, so it is added in the map frame directly.
    const double c = std::cos(heading_rad_);
    const double s = std::sin(heading_rad_);
    const double world_dx = c * dx - s * dy;
    const double world_dy = s * dx + c * dy;
    for (int i = 0; i < n; ++i) {
      x_m_[i] += world_dx + sigma * rng_.Normal();
      y_m_[i] += world_dy + sigma * rng_.Normal();
    }
    heading_rad_ = map::NormalizeAngle(heading_rad_ + odometry_increment.theta_rad);
  }
  travelled_m_ += std::hypot(dx, dy);
}

Eigen::Vector2d MonteCarloLocalizer::Heading(int i, const Eigen::Vector2d& shared) const {
  return options_.estimate_heading ? Eigen::Vector2d(cos_theta_[i], sin_theta_[i]) : shared;
}

Eigen::Vector2d MonteCarloLocalizer::SharedHeading() const {
  return options_.estimate_heading
             ? Eigen::Vector2d::Zero()
             : Eigen::Vector2d(std::cos(heading_rad_), std::sin(heading_rad_));
}

PositionResidual MonteCarloLocalizer::Evaluate(const ObservationTerms& terms,
                                               const Eigen::Vector2d& position, bool gradients,
                                               const Eigen::Vector2d& heading) const {
  if (!options_.heading_aware_views) return model_->Evaluate(terms, position, gradients);
  return model_->Evaluate(terms, position, gradients, heading, options_.view_radius_m);
}

void MonteCarloLocalizer::LangevinSteps(const ObservationTerms& terms, double weight) {
  const int n = num_particles();
  const double eta = options_.langevin_step_size;
  const double noise = std::sqrt(2.0 * eta) * options_.langevin_noise_std;
  const Eigen::Vector2d shared = SharedHeading();
  for (int i = 0; i < n; ++i) {
    Eigen::Vector2d position(x_m_[i], y_m_[i]);
    const Eigen::Vector2d heading = Heading(i, shared);
    for (int m = 0; m < options_.langevin_steps; ++m) {
      const PositionResidual r = Evaluate(terms, position, /*gradients=*/true, heading);
      const double descriptor_slope = likelihood_.DescriptorSlope(r.residual_sq);
      const double corridor_slope = likelihood_.CorridorSlope(r.lateral_sq_m2);
      position += (eta * weight) * (descriptor_slope * r.residual_gradient +
                                    corridor_slope * r.lateral_gradient);
      position.x() += noise * rng_.Normal();
      position.y() += noise * rng_.Normal();
    }
    x_m_[i] = position.x();
    y_m_[i] = position.y();
  }
}

double MonteCarloLocalizer::Weight(const ObservationTerms& terms, double weight) {
  const Eigen::Vector2d shared = SharedHeading();
  const int n = num_particles();
  double max_log_weight = kNegativeInfinity;
  for (int i = 0; i < n; ++i) {
    const PositionResidual r =
        Evaluate(terms, Eigen::Vector2d(x_m_[i], y_m_[i]), /*gradients=*/false, Heading(i, shared));
    log_weight_[i] +=
        weight * (likelihood_.Descriptor(r.residual_sq) + likelihood_.Corridor(r.lateral_sq_m2));
    max_log_weight = std::max(max_log_weight, log_weight_[i]);
  }
  // log Σ w_prev·p = log Σ exp(log w_new) since log_weight_ was normalised;
  // shifted by the maximum so that no term underflows to an all-zero sum.
  double sum = 0.0;
  for (int i = 0; i < n; ++i) {
    weight_[i] = std::exp(log_weight_[i] - max_log_weight);
    sum += weight_[i];
  }
  const double log_normalizer = max_log_weight + std::log(sum);
  const double inv_sum = 1.0 / sum;
  for (int i = 0; i < n; ++i) {
    log_weight_[i] -= log_normalizer;
    weight_[i] *= inv_sum;
  }
  return log_normalizer;
}

void MonteCarloLocalizer::UpdateRecoveryAverages(double log_mean_likelihood) {
  if (options_.alpha_fast == 0.0) return;
  // log((1 − α)·w + α·w_avg) for each average.
  const auto update = [&](double log_w, double alpha) {
    return LogAddExp(log_w + std::log1p(-alpha), std::log(alpha) + log_mean_likelihood);
  };
  log_w_slow_ = update(log_w_slow_, options_.alpha_slow);
  log_w_fast_ = update(log_w_fast_, options_.alpha_fast);
}

int MonteCarloLocalizer::Resample() {
  const int n = num_particles();
  int new_count = n;
  if (options_.kld_adaptive) {
    SystematicResample(weight_, options_.max_particles, rng_.Uniform(), &indices_);
    bin_keys_.clear();
    int previous = -1;
    for (const int i : indices_) {
      if (i == previous) continue;  // copies of one particle share its bin
      previous = i;
      bin_keys_.push_back(BinKey(x_m_[i], y_m_[i], options_.estimate_heading ? theta_rad_[i] : 0.0,
                                 options_.kld_bin_xy_m, options_.kld_bin_heading_rad));
    }
    std::sort(bin_keys_.begin(), bin_keys_.end());
    const int occupied =
        static_cast<int>(std::unique(bin_keys_.begin(), bin_keys_.end()) - bin_keys_.begin());
    new_count = std::clamp(KldSampleCount(occupied, options_.kld_epsilon, options_.kld_z),
                           options_.min_particles, options_.max_particles);
  }
  SystematicResample(weight_, new_count, rng_.Uniform(), &indices_);

  double inject_probability = 0.0;
  if (options_.alpha_fast > 0.0 && log_w_slow_ > kNegativeInfinity) {
    inject_probability = std::max(0.0, 1.0 - std::exp(log_w_fast_ - log_w_slow_));
  }
  scratch_x_.resize(new_count);
  scratch_y_.resize(new_count);
  if (options_.estimate_heading) {
    scratch_theta_.resize(new_count);
    scratch_cos_.resize(new_count);
    scratch_sin_.resize(new_count);
  }
  for (int m = 0; m < new_count; ++m) {
    const int i = indices_[m];
    scratch_x_[m] = x_m_[i];
    scratch_y_[m] = y_m_[i];
    if (options_.estimate_heading) {
      scratch_theta_[m] = theta_rad_[i];
      scratch_cos_[m] = cos_theta_[i];
      scratch_sin_[m] = sin_theta_[i];
    }
  }
  x_m_.swap(scratch_x_);
  y_m_.swap(scratch_y_);
  if (options_.estimate_heading) {
    theta_rad_.swap(scratch_theta_);
    cos_theta_.swap(scratch_cos_);
    sin_theta_.swap(scratch_sin_);
  }
  log_weight_.assign(new_count, -std::log(static_cast<double>(new_count)));
  weight_.assign(new_count, 1.0 / new_count);
  if (options_.regularization_cell_m > 0.0) {
    RegularizeLocally(options_.regularization_cell_m, &rng_, &x_m_, &y_m_);
  }

  int injected = 0;
  if (inject_probability > 0.0) {
    for (int m = 0; m < new_count; ++m) {
      if (rng_.Uniform() < inject_probability) {
        DrawGlobalParticle(m);
        ++injected;
      }
    }
    if (injected > 0) log_w_slow_ = log_w_fast_ = kNegativeInfinity;
  }
  return injected;
}

absl::StatusOr<MclUpdateStats> MonteCarloLocalizer::Correct(const Eigen::VectorXf& z_obs) {
  absl::StatusOr<ObservationTerms> terms = model_->PrepareObservation(z_obs);
  if (!terms.ok()) return terms.status();
  const double weight = likelihood_.ObservationWeight(travelled_m_);
  travelled_m_ = 0.0;
  if (options_.mode == MclMode::kDiffusion && options_.langevin_steps > 0) {
    LangevinSteps(*terms, weight);
  }
  MclUpdateStats stats;
  stats.log_mean_likelihood = Weight(*terms, weight);
  UpdateRecoveryAverages(stats.log_mean_likelihood);
  stats.effective_sample_size = EffectiveSampleSize(weight_);
  if (stats.effective_sample_size < options_.resample_threshold * num_particles() ||
      options_.resample_threshold == 1.0) {
    stats.num_injected = Resample();
    stats.resampled = true;
  }
  stats.num_particles = num_particles();
  // The consistency of this observation is judged at the estimate it leads to.
  stats.estimate = Estimate();
  MclEstimate& estimate = stats.estimate;
  ObserveAtEstimate(
      model_->SquaredResidual(*terms, Eigen::Vector2d(estimate.pose.x_m, estimate.pose.y_m)),
      model_->MeanSquaredResidual(*terms), options_.state, &consistency_, &estimate);
  return stats;
}

absl::StatusOr<MclUpdateStats> MonteCarloLocalizer::Update(const Pose2& odometry_increment,
                                                           const Eigen::VectorXf& z_obs) {
  // Check the observation first so that a bad one leaves the filter untouched.
  if (z_obs.size() != model_->descriptor_dim() || !z_obs.allFinite()) {
    return model_->PrepareObservation(z_obs).status();
  }
  // The motion without Predict's estimate, which Correct replaces.
  if (!IsFinite(odometry_increment)) return Predict(odometry_increment).status();
  Move(odometry_increment);
  return Correct(z_obs);
}

MclEstimate MonteCarloLocalizer::Estimate() const {
  MclEstimate estimate = EstimateFromPoints(Particles(), options_.estimate_heading, consistency_,
                                            options_.state, {cos_theta_, sin_theta_});
  SetRouteDistance(
      model_->Project(Eigen::Vector2d(estimate.pose.x_m, estimate.pose.y_m)).distance_m,
      options_.state, &estimate);
  return estimate;
}

std::vector<Particle> MonteCarloLocalizer::Particles() const {
  std::vector<Particle> particles(num_particles());
  for (int i = 0; i < num_particles(); ++i) {
    particles[i].pose = {x_m_[i], y_m_[i],
                         options_.estimate_heading ? theta_rad_[i] : heading_rad_};
    particles[i].weight = weight_[i];
  }
  return particles;
}

}  // namespace flatvpr::mcl
