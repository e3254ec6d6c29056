// Monte Carlo localization on a sparse FlatVPR map (DESIGN.md §6, paper
// Supplementary B), classical and diffusion, with the options a user of nav2's
// AMCL looks for (KLD-adaptive particle count, random-particle injection,
// an estimate with covariance and a convergence flag).
//
// State per particle: position x = (x, y) in the map frame, metres, and — with
// MclOptions::estimate_heading — a heading θ. Without it every particle uses
// one heading ψ, integrated from the odometry (ψ ← ψ + Δθ) from the value
// given at initialisation or by SetHeading (e.g. a compass); the choice keeps
// the paper's 2-D state.
//
// Motion (Predict), odometry increment (Δx, Δy, Δθ) in the previous robot frame:
//
//   x ← x + R(φ)·((Δx, Δy) + n),   n ~ N(0, σ_m²·I₂),  σ_m = 0.10 m,
//   φ = θ_i (estimated, then θ_i ← θ_i + Δθ + N(0, σ_θ²)) or ψ (shared).
//
// Observation (Correct), z_obs an adapted descriptor, ẑ from RouteObservationModel,
// ℓ_d and ℓ_c of observation_likelihood.h (descriptor term, robust Student-t
// over the calibrated scaled χ²; route corridor term):
//
//   log w_i ← log w_i + ℓ_d(‖z_obs − ẑ(x_i)‖²) + ℓ_c(d⊥(x_i)),
//
// then normalisation, N_eff = 1/Σw_i², and low-variance systematic resampling
// when N_eff < resample_threshold·N (weights become uniform). MclOptions::Paper()
// is the paper's Gaussian exp(−‖z_obs − ẑ‖² / (2σ_obs²)), σ_obs = 0.20, no
// corridor.
//
// Diffusion MCL: before the weighting, M = 3 unadjusted Langevin steps on the
// observation log-likelihood, each
//
//   x ← x + η·∇_x (ℓ_d + ℓ_c) + sqrt(2η)·σ_diff·ξ,   ξ ~ N(0, I₂),
//   ∇_x ℓ_d = ℓ_d'(e)·∇_x‖z_obs − ẑ(x)‖²,  ∇_x ℓ_c = ℓ_c'(d⊥²)·2(x − p(x)),
//
// η = 0.05, σ_diff = 0.01; the weights are then computed at the moved
// particles, as in the paper (no proposal correction).
//
// Global initialisation (and injected particles) along the route by default:
// an arc length uniform over the route, a lateral offset N(0, σ_c²) clipped
// to the corridor, and the route's tangent heading in either direction plus
// N(0, heading_init_noise_rad²); or uniform over the polyline's bounding box
// (the paper's).
//
// Random-particle injection (Thrun, Burgard & Fox, Probabilistic Robotics,
// Table 8.3, Augmented MCL; AMCL's recovery_alpha_slow/fast): with
// w_avg = Σ_i w_i·p(z_obs | x_i) (previous normalised weights),
//
//   w_slow ← w_slow + α_slow (w_avg − w_slow),  w_fast ← w_fast + α_fast (w_avg − w_fast),
//
// kept in log space, each resampled particle is replaced with probability
// max(0, 1 − w_fast/w_slow) by one drawn uniformly over the map's extent
// (both averages reset to 0 after an injection, as AMCL does). On by default
// (0.001, 0.1, AMCL's suggestion).
//
// KLD-adaptive count (Fox 2003, see resampling.h): at a resampling, a
// systematic draw of max_particles is binned (bin_xy_m, bin_heading_rad);
// its k occupied bins give n = clamp(KldSampleCount(k, ε, z), min, max) and
// the particles are resampled systematically to n.
//
// Estimate: the modes of the particles, the heaviest mode's mean and
// covariance, and an honest state (localization_state.h): localized only
// when one mode holds the weight, is tight, and the observations agree with
// the map's calibration.
//
// Seeded: the same options, model and calls give bit-identical results.
// A filter is a value owning its particles and random stream; not
// thread-safe; filters sharing one model may run on different threads.
#ifndef FLATVPR_CORE_MCL_MONTE_CARLO_LOCALIZER_H_
#define FLATVPR_CORE_MCL_MONTE_CARLO_LOCALIZER_H_

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/mcl/localization_state.h"
#include "core/mcl/observation_likelihood.h"
#include "core/mcl/random.h"
#include "core/mcl/route_observation_model.h"

namespace flatvpr::mcl {

enum class MclMode {
  kClassical,  // motion, weighting, resampling
  kDiffusion,  // plus langevin_steps Langevin steps before the weighting
};

enum class GlobalInitialization {
  kAlongRoute,   // arc length, lateral offset and tangent heading (both ways)
  kBoundingBox,  // uniform over the polyline's padded bounding box (the paper's)
};

struct MclOptions {
  MclMode mode = MclMode::kDiffusion;
  // Particles at initialisation (and always, unless KLD is enabled). Paper: 2000.
  int num_particles = 2000;
  // Seed of the filter's own random stream.
  uint64_t seed = 1;

  // --- Motion. ---
  // σ_m: standard deviation of each translation component added to every
  // odometry increment, metres (Σ = diag(0.10², 0.10²)).
  double motion_noise_std_m = 0.10;
  // Estimate a heading per particle (3-D state) instead of sharing the
  // odometry-integrated heading ψ (the paper's 2-D state).
  bool estimate_heading = true;
  // σ_θ: heading noise per increment when estimate_heading, radians.
  double heading_noise_std_rad = 0.02;

  // --- Observation (observation_likelihood.h). ---
  // σ_obs, k, ν, the corridor. Maps carry a calibration of σ_obs, k and σ_c
  // (Calibrated(); the service applies it unless a request overrides it).
  LikelihoodParameters likelihood;
  // The calibration's residual_ratio_near, for the consistency check of the
  // state (0: no check).
  double residual_ratio_near = 0.0;

  // Heading-aware views (RouteObservationModel::Evaluate with a heading): a
  // particle is seen with the view of the nearest segment that runs its way
  // (within view_radius_m beyond the nearest of all), else the observation
  // tells it nothing; with a shared heading ψ, ψ is every particle's. Off by
  // default: the route grid gains from it, MCL did not (more false
  // "converged" steps on the synthetic world, 2 → 54 for diffusion;
  // docs/RESULTS.md), so MCL sees a particle with its nearest segment's view.
  bool heading_aware_views = false;
  double view_radius_m = 5.0;

  // --- Diffusion MCL (mode kDiffusion). ---
  // M: Langevin steps per observation.
  int langevin_steps = 3;
  // η: step size of the score term (m² per unit of log-likelihood gradient).
  double langevin_step_size = 0.05;
  // σ_diff: scale of the sqrt(2η)·σ_diff·ξ noise term.
  double langevin_noise_std = 0.01;

  // --- Resampling. ---
  // Resample when N_eff < resample_threshold · N. 0 never resamples, 1 always.
  double resample_threshold = 0.5;
  // Local kernel regularisation after each resampling (resampling.h
  // RegularizeLocally), neighbourhoods of 3×3 cells of this edge, metres;
  // 0: none (the paper's filter). Without it a cloud whose motion noise is
  // small against its belief collapses onto a few ancestors and claims a
  // precision the posterior does not have.
  double regularization_cell_m = 20.0;

  // --- Global initialisation and injected particles. ---
  GlobalInitialization global_initialization = GlobalInitialization::kAlongRoute;
  // kBoundingBox: the polyline's bounding box grown by this much on every side, metres.
  double extent_padding_m = 0.0;
  // kAlongRoute: heading noise about the route's tangent, radians.
  double heading_init_noise_rad = 0.2;

  // --- KLD-adaptive particle count (off: the count stays num_particles). ---
  bool kld_adaptive = false;
  // ε: bound on the K–L divergence (AMCL pf_err).
  double kld_epsilon = 0.05;
  // z_{1−δ}: standard normal upper quantile; 2.326 for δ = 0.01 (AMCL pf_z = 0.99).
  double kld_z = 2.326;
  // Histogram bins: position edge in metres, heading edge in radians (10°).
  double kld_bin_xy_m = 0.5;
  double kld_bin_heading_rad = 0.17453292519943295;
  int min_particles = 500;
  int max_particles = 5000;

  // --- Random-particle injection (off when both are 0; AMCL suggests 0.001, 0.1). ---
  double alpha_slow = 0.001;
  double alpha_fast = 0.1;

  // --- Estimate and state (localization_state.h). ---
  StateOptions state;

  // The paper's configuration (Supplementary B): 2-D state with the shared
  // heading, Gaussian likelihood σ_obs = 0.20, no corridor, uniform start
  // over the bounding box, no injection, "localized" from the cloud's std
  // alone (no route-distance check).
  static MclOptions Paper();

  // InvalidArgument naming the first field out of range.
  absl::Status Validate() const;
};

using MclEstimate = LocalizationEstimate;

// What one Predict or Correct did.
struct [[nodiscard]] MclUpdateStats {
  double effective_sample_size = 0.0;  // before any resampling
  bool resampled = false;
  int num_particles = 0;  // after the update
  int num_injected = 0;   // random particles injected at this resampling
  // log Σ_i w_i·p(z_obs | x_i) (Correct only; 0 for Predict): the
  // observation's log marginal likelihood under the filter, up to a constant.
  double log_mean_likelihood = 0.0;
  MclEstimate estimate;
};

class MonteCarloLocalizer {
 public:
  // A filter on `model` (not null), initialised by InitializeGlobal(0).
  // InvalidArgument from options.Validate() or a null model.
  static absl::StatusOr<MonteCarloLocalizer> Create(
      std::shared_ptr<const RouteObservationModel> model, const MclOptions& options = {});

  // Global initialisation (options.global_initialization), equal weights:
  // along the route, or positions uniform over the map's padded extent with
  // headings uniform in (−π, π] when estimated; without estimate_heading
  // ψ = heading_rad.
  void InitializeGlobal(double heading_rad = 0.0);

  // options.num_particles poses drawn from N(mean, covariance) over (x, y, θ)
  // (without estimate_heading only the 2×2 position block is used and
  // ψ = mean.theta_rad). InvalidArgument when a value is not finite or the
  // covariance is not symmetric positive semi-definite.
  absl::Status InitializeGaussian(const Pose2& mean, const Eigen::Matrix3d& covariance);

  // The motion update with an odometry increment (Δx_m, Δy_m, Δθ_rad in the
  // previous robot frame, as Session::odometry). InvalidArgument (nothing
  // changed) when a value is not finite.
  absl::StatusOr<MclUpdateStats> Predict(const Pose2& odometry_increment);

  // The observation update with `z_obs` (an adapted descriptor): Langevin
  // steps (diffusion), weighting, resampling. InvalidArgument (nothing
  // changed) when its dimension is not the map's or a value is not finite.
  absl::StatusOr<MclUpdateStats> Correct(const Eigen::VectorXf& z_obs);

  // Predict then Correct (one frame). Errors as those; the odometry is
  // checked before anything changes.
  absl::StatusOr<MclUpdateStats> Update(const Pose2& odometry_increment,
                                        const Eigen::VectorXf& z_obs);

  // Sets the shared heading ψ (ignored with estimate_heading).
  void SetHeading(double heading_rad);
  double heading_rad() const { return heading_rad_; }

  MclEstimate Estimate() const;
  int num_particles() const { return static_cast<int>(x_m_.size()); }
  std::vector<Particle> Particles() const;
  const MclOptions& options() const { return options_; }

 private:
  MonteCarloLocalizer(std::shared_ptr<const RouteObservationModel> model,
                      const MclOptions& options);

  // Predict's motion of every particle (the increment is finite).
  void Move(const Pose2& odometry_increment);
  // Steps of Correct.
  // `weight`: the observation's ObservationWeight.
  void LangevinSteps(const ObservationTerms& terms, double weight);
  // Particle i's heading as a unit vector; `shared` (SharedHeading()) is ψ's,
  // every particle's without estimate_heading.
  Eigen::Vector2d Heading(int i, const Eigen::Vector2d& shared) const;
  Eigen::Vector2d SharedHeading() const;
  // The model's Evaluate, heading-aware when the options say so.
  PositionResidual Evaluate(const ObservationTerms& terms, const Eigen::Vector2d& position,
                            bool gradients, const Eigen::Vector2d& heading) const;
  double Weight(const ObservationTerms& terms, double weight);  // returns log_mean_likelihood
  void UpdateRecoveryAverages(double log_mean_likelihood);
  int Resample();  // returns the number of injected particles

  void Resize(int n);
  void DrawGlobalParticle(int i);
  // θ_i and its cosine and sine.
  void SetParticleHeading(int i, double theta_rad);

  std::shared_ptr<const RouteObservationModel> model_;
  MclOptions options_;
  ObservationLikelihood likelihood_;
  ConsistencyMonitor consistency_;
  Rng rng_;
  Eigen::Vector2d extent_min_m_;
  Eigen::Vector2d extent_max_m_;
  double heading_rad_ = 0.0;  // ψ, without estimate_heading
  // Distance driven since the previous observation (∞ before the first).
  double travelled_m_ = std::numeric_limits<double>::infinity();

  // Particles, structure of arrays; theta_rad_ is empty without estimate_heading.
  std::vector<double> x_m_;
  std::vector<double> y_m_;
  std::vector<double> theta_rad_;
  // cos θ_i, sin θ_i of theta_rad_ (kept with it: Move rotates by them, the
  // heading-aware views compare them with the route's direction).
  std::vector<double> cos_theta_, sin_theta_;
  std::vector<double> log_weight_;  // normalised: log Σ exp = 0
  std::vector<double> weight_;      // exp(log_weight_)

  // log w_slow, log w_fast; −∞ for 0.
  double log_w_slow_;
  double log_w_fast_;

  // Scratch buffers, kept to avoid allocation per update.
  std::vector<int> indices_;
  std::vector<double> scratch_x_, scratch_y_, scratch_theta_, scratch_cos_, scratch_sin_;
  std::vector<uint64_t> bin_keys_;
};

}  // namespace flatvpr::mcl

#endif  // FLATVPR_CORE_MCL_MONTE_CARLO_LOCALIZER_H_
