#include "server/localization_convert.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "server/proto_convert.h"

namespace flatvpr::server {
namespace {

bool Finite(const v1::Pose2& pose) {
  return std::isfinite(pose.x_m()) && std::isfinite(pose.y_m()) && std::isfinite(pose.theta_rad());
}

// InvalidArgument naming `what` unless |value| ≤ bound (and finite).
absl::Status WithinBound(double value, double bound, const std::string& what) {
  if (!std::isfinite(value)) return absl::InvalidArgumentError(absl::StrCat(what, " is not finite"));
  if (std::abs(value) > bound) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " = ", value, " is beyond the accepted range ±", bound));
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status ValidateOdometry(const v1::Pose2& odometry, const std::string& what) {
  FLATVPR_RETURN_IF_ERROR(WithinBound(odometry.x_m(), kMaxOdometryStepM, what + ".x_m"));
  FLATVPR_RETURN_IF_ERROR(WithinBound(odometry.y_m(), kMaxOdometryStepM, what + ".y_m"));
  return WithinBound(odometry.theta_rad(), kMaxAngleRad, what + ".theta_rad");
}

absl::Status ValidateHeading(double heading_rad, const std::string& what) {
  return WithinBound(heading_rad, kMaxAngleRad, what);
}

absl::StatusOr<LocalizeSetup> LocalizeSetupFromProto(const v1::LocalizeStart& start,
                                                     int max_particles_allowed) {
  LocalizeSetup setup;
  setup.map_id = start.map_id();
  const bool paper = start.profile() == v1::FILTER_PROFILE_PAPER;
  if (start.profile() != v1::FILTER_PROFILE_UNSPECIFIED && !paper) {
    return absl::InvalidArgumentError(absl::StrCat("start.profile: unknown value ", start.profile()));
  }
  setup.calibrated = !paper;
  mcl::MclOptions& options = setup.options;
  options = paper ? mcl::MclOptions::Paper() : mcl::MclOptions();
  if (paper) options.state.converged_std_m = 5.0;
  switch (start.mode()) {
    case v1::LOCALIZATION_MODE_UNSPECIFIED:
    case v1::LOCALIZATION_MODE_DIFFUSION:
      options.mode = mcl::MclMode::kDiffusion;
      break;
    case v1::LOCALIZATION_MODE_CLASSICAL:
      options.mode = mcl::MclMode::kClassical;
      break;
    case v1::LOCALIZATION_MODE_ROUTE_GRID:
      setup.route_grid = true;
      break;
    default:
      return absl::InvalidArgumentError(absl::StrCat("start.mode: unknown value ", start.mode()));
  }
  if (start.has_num_particles()) options.num_particles = start.num_particles();
  if (start.has_seed()) options.seed = start.seed();
  if (start.has_estimate_heading()) options.estimate_heading = start.estimate_heading();
  if (start.has_sigma_obs()) {
    options.likelihood.sigma_obs = start.sigma_obs();
    setup.sigma_obs_given = true;
  }
  if (start.has_corridor_sigma_m()) {
    options.likelihood.corridor_sigma_m = start.corridor_sigma_m();
    setup.corridor_sigma_given = true;
  }
  if (start.has_corridor_outlier_fraction()) {
    options.likelihood.corridor_outlier_fraction = start.corridor_outlier_fraction();
    setup.corridor_outlier_given = true;
  }
  if (start.has_corridor_half_width_m()) {
    options.likelihood.corridor_half_width_m = start.corridor_half_width_m();
  }
  if (start.has_student_t_nu()) options.likelihood.student_t_nu = start.student_t_nu();
  if (start.has_motion_noise_std_m()) options.motion_noise_std_m = start.motion_noise_std_m();
  if (start.has_heading_noise_std_rad()) {
    options.heading_noise_std_rad = start.heading_noise_std_rad();
  }
  options.kld_adaptive = start.kld_adaptive();
  if (start.has_min_particles()) options.min_particles = start.min_particles();
  if (start.has_max_particles()) options.max_particles = start.max_particles();
  if (start.has_alpha_slow()) options.alpha_slow = start.alpha_slow();
  if (start.has_alpha_fast()) options.alpha_fast = start.alpha_fast();
  if (start.has_converged_std_m()) options.state.converged_std_m = start.converged_std_m();
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  // Finite but astronomically large values pass Validate and then drive
  // every particle to infinity.
  FLATVPR_RETURN_IF_ERROR(
      WithinBound(options.likelihood.sigma_obs, kMaxSpreadM, "start.sigma_obs"));
  FLATVPR_RETURN_IF_ERROR(WithinBound(options.likelihood.corridor_sigma_m, kMaxSpreadM,
                                      "start.corridor_sigma_m"));
  FLATVPR_RETURN_IF_ERROR(WithinBound(options.likelihood.corridor_half_width_m, kMaxSpreadM,
                                      "start.corridor_half_width_m"));
  FLATVPR_RETURN_IF_ERROR(
      WithinBound(options.likelihood.student_t_nu, kMaxSpreadM, "start.student_t_nu"));
  FLATVPR_RETURN_IF_ERROR(
      WithinBound(options.motion_noise_std_m, kMaxSpreadM, "start.motion_noise_std_m"));
  FLATVPR_RETURN_IF_ERROR(
      WithinBound(options.heading_noise_std_rad, kMaxAngleRad, "start.heading_noise_std_rad"));
  FLATVPR_RETURN_IF_ERROR(
      WithinBound(options.state.converged_std_m, kMaxCoordinateM, "start.converged_std_m"));
  const int most = options.kld_adaptive ? std::max(options.num_particles, options.max_particles)
                                        : options.num_particles;
  if (most > max_particles_allowed) {
    return absl::ResourceExhaustedError(absl::StrCat("start: ", most,
                                                     " particles requested, the server allows at most ",
                                                     max_particles_allowed));
  }

  switch (start.initialization_case()) {
    case v1::LocalizeStart::kPrior: {
      const v1::PosePrior& prior = start.prior();
      if (!Finite(prior.mean())) return absl::InvalidArgumentError("start.prior.mean is not finite");
      FLATVPR_RETURN_IF_ERROR(
          WithinBound(prior.mean().x_m(), kMaxCoordinateM, "start.prior.mean.x_m"));
      FLATVPR_RETURN_IF_ERROR(
          WithinBound(prior.mean().y_m(), kMaxCoordinateM, "start.prior.mean.y_m"));
      FLATVPR_RETURN_IF_ERROR(
          WithinBound(prior.mean().theta_rad(), kMaxAngleRad, "start.prior.mean.theta_rad"));
      if (prior.covariance_size() != 9) {
        return absl::InvalidArgumentError(absl::StrCat(
            "start.prior.covariance must have 9 values (3x3, row-major), got ",
            prior.covariance_size()));
      }
      for (int k = 0; k < prior.covariance_size(); ++k) {
        FLATVPR_RETURN_IF_ERROR(WithinBound(prior.covariance(k), kMaxSpreadM * kMaxSpreadM,
                                            absl::StrCat("start.prior.covariance[", k, "]")));
      }
      setup.gaussian_prior = true;
      setup.prior_mean = PoseFromProto(prior.mean());
      for (int k = 0; k < 9; ++k) setup.prior_covariance(k / 3, k % 3) = prior.covariance(k);
      break;
    }
    case v1::LocalizeStart::kGlobal:
      setup.heading_rad = start.global().heading_rad();
      FLATVPR_RETURN_IF_ERROR(ValidateHeading(setup.heading_rad, "start.global.heading_rad"));
      break;
    case v1::LocalizeStart::INITIALIZATION_NOT_SET:
      break;
  }
  if (start.snapshot_every() < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("start.snapshot_every must be >= 0, got ", start.snapshot_every()));
  }
  setup.snapshot_every = start.snapshot_every();
  if (start.has_snapshot_max_particles()) {
    if (start.snapshot_max_particles() < 1) {
      return absl::InvalidArgumentError(absl::StrCat(
          "start.snapshot_max_particles must be >= 1, got ", start.snapshot_max_particles()));
    }
    setup.snapshot_max_particles = start.snapshot_max_particles();
  }
  return setup;
}

void ApplyCalibration(const mcl::ObservationCalibration& calibration, LocalizeSetup* setup) {
  if (!setup->calibrated) return;
  // The map's calibration, then what the request set itself.
  mcl::LikelihoodParameters& likelihood = setup->options.likelihood;
  const mcl::LikelihoodParameters requested = likelihood;
  likelihood = mcl::Calibrated(likelihood, calibration);
  if (setup->sigma_obs_given) {
    likelihood.sigma_obs = requested.sigma_obs;
    likelihood.dof = requested.dof;
  }
  // A corridor σ_c of the request's own comes with its ε (0 unless given).
  if (setup->corridor_sigma_given) likelihood.corridor_sigma_m = requested.corridor_sigma_m;
  if (setup->corridor_sigma_given || setup->corridor_outlier_given) {
    likelihood.corridor_outlier_fraction = requested.corridor_outlier_fraction;
  }
  setup->options.residual_ratio_near = calibration.residual_ratio_near;
}

mcl::RouteGridOptions RouteGridOptionsOf(const LocalizeSetup& setup) {
  mcl::RouteGridOptions grid;
  grid.likelihood = setup.options.likelihood;
  grid.residual_ratio_near = setup.options.residual_ratio_near;
  grid.state = setup.options.state;
  grid.motion_noise_std_m = setup.options.motion_noise_std_m;
  grid.heading_noise_std_rad = setup.options.heading_noise_std_rad;
  return grid;
}

void CalibrationToProto(const mcl::ObservationCalibration& calibration,
                        v1::LocalizationCalibration* out) {
  out->set_sigma_obs(calibration.sigma_obs);
  out->set_dof(calibration.dof);
  out->set_corridor_sigma_m(calibration.corridor_sigma_m);
  out->set_corridor_outlier_fraction(calibration.corridor_outlier_fraction);
  out->set_turn_sigma_rad(calibration.turn_sigma_rad);
  out->set_turn_outlier_fraction(calibration.turn_outlier_fraction);
  out->set_correlation_length_m(calibration.correlation_length_m);
  out->set_residual_sq_near(calibration.residual_sq_near);
  out->set_residual_ratio_near(calibration.residual_ratio_near);
  out->set_num_frames(calibration.num_frames);
}

std::optional<mcl::ObservationCalibration> CalibrationFromProto(
    const v1::LocalizationCalibration& calibration) {
  mcl::ObservationCalibration out;
  out.sigma_obs = calibration.sigma_obs();
  out.dof = calibration.dof();
  out.corridor_sigma_m = calibration.corridor_sigma_m();
  out.corridor_outlier_fraction = calibration.corridor_outlier_fraction();
  out.turn_sigma_rad = calibration.turn_sigma_rad();
  out.turn_outlier_fraction = calibration.turn_outlier_fraction();
  out.correlation_length_m = calibration.correlation_length_m();
  out.residual_sq_near = calibration.residual_sq_near();
  out.residual_ratio_near = calibration.residual_ratio_near();
  out.num_frames = calibration.num_frames();
  // A stored calibration the filters would refuse (or none) is not used.
  if (out.num_frames <= 0 || !mcl::Calibrated(mcl::LikelihoodParameters(), out).Validate().ok() ||
      !(out.residual_ratio_near >= 0.0 && out.residual_ratio_near <= 1.0)) {
    return std::nullopt;
  }
  return out;
}

void EstimateToProto(const mcl::LocalizationEstimate& estimate,
                     const mcl::RouteObservationModel& model, v1::LocalizeResponse* out) {
  PoseToProto(estimate.pose, out->mutable_estimate());
  out->clear_covariance();
  for (int k = 0; k < 9; ++k) out->add_covariance(estimate.covariance(k / 3, k % 3));
  out->set_position_std_m(
      std::sqrt(std::max(0.0, estimate.covariance(0, 0) + estimate.covariance(1, 1))));
  out->set_converged(estimate.converged);
  switch (estimate.state) {
    case mcl::LocalizationState::kLocalized:
      out->set_state(v1::LOCALIZATION_STATE_LOCALIZED);
      break;
    case mcl::LocalizationState::kAmbiguous:
      out->set_state(v1::LOCALIZATION_STATE_AMBIGUOUS);
      break;
    case mcl::LocalizationState::kLost:
      out->set_state(v1::LOCALIZATION_STATE_LOST);
      break;
  }
  out->clear_modes();
  for (const mcl::PoseMode& mode : estimate.modes) {
    v1::LocalizeMode* m = out->add_modes();
    PoseToProto(mode.pose, m->mutable_pose());
    m->set_weight(mode.weight);
    m->set_position_std_m(mode.position_std_m());
  }
  out->set_num_modes(estimate.num_modes);
  out->set_residual_ratio(estimate.mean_residual_ratio);
  out->set_observations_consistent(estimate.observations_consistent);
  const mcl::RouteProjection projection =
      model.Project(Eigen::Vector2d(estimate.pose.x_m, estimate.pose.y_m));
  out->set_arc_length_m(projection.arc_length_m);
  out->set_distance_to_route_m(projection.distance_m);
}

void SnapshotToProto(const std::vector<mcl::Particle>& particles, int max_particles,
                     v1::LocalizeResponse* out) {
  const size_t n = particles.size();
  const size_t count = std::min(n, static_cast<size_t>(std::max(1, max_particles)));
  for (size_t k = 0; k < count; ++k) {
    const mcl::Particle& p = particles[k * n / count];
    v1::LocalizeParticle* particle = out->add_particles();
    PoseToProto(p.pose, particle->mutable_pose());
    particle->set_weight(p.weight);
  }
}

}  // namespace flatvpr::server
