// Conversions between flatvpr.v1 localization messages (localization.proto)
// and the core's particle filter (core/mcl), in one place, with the
// validation of what a stream's start may contain. The particle limit is
// the service's.
//
// Thread-safety: pure functions.
#ifndef FLATVPR_SERVER_LOCALIZATION_CONVERT_H_
#define FLATVPR_SERVER_LOCALIZATION_CONVERT_H_

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/mcl/localizer.h"
#include "core/mcl/monte_carlo_localizer.h"
#include "core/mcl/observation_likelihood.h"
#include "core/mcl/route_observation_model.h"
#include "flatvpr/v1/localization.pb.h"
#include "flatvpr/v1/maps.pb.h"

namespace flatvpr::server {

// The magnitudes a Localize stream accepts, beyond which a finite value
// would still overflow the filter's arithmetic (1e308 odometry gave x = inf):
// coordinates (a prior's mean, converged_std_m) within ±1e7 m (UTM
// northings reach 1e7), spreads (σ_obs, motion noise, the prior's σ) within
// 1e6 m, one message's odometry within ±1e4 m, angles within ±1e6 rad.
inline constexpr double kMaxCoordinateM = 1e7;
inline constexpr double kMaxSpreadM = 1e6;
inline constexpr double kMaxOdometryStepM = 1e4;
inline constexpr double kMaxAngleRad = 1e6;

// InvalidArgument naming `what` for odometry or a heading beyond those bounds.
absl::Status ValidateOdometry(const v1::Pose2& odometry, const std::string& what);
absl::Status ValidateHeading(double heading_rad, const std::string& what);

// What a LocalizeStart asks for.
struct LocalizeSetup {
  int64_t map_id = 0;
  // MCL's options (the grid takes its likelihood, state and motion noise).
  mcl::MclOptions options;
  bool route_grid = false;
  // Route-aware (not FILTER_PROFILE_PAPER): the map's calibration fills
  // what the request left unset.
  bool calibrated = true;
  bool sigma_obs_given = false;
  bool corridor_sigma_given = false;
  bool corridor_outlier_given = false;
  // Uniform over the map's extent with shared heading `heading_rad`, or
  // Gaussian around `prior_mean` with `prior_covariance`.
  bool gaussian_prior = false;
  double heading_rad = 0.0;
  Pose2 prior_mean;
  Eigen::Matrix3d prior_covariance = Eigen::Matrix3d::Zero();
  int snapshot_every = 0;  // 0: never
  int snapshot_max_particles = 500;
};

// The setup of `start`. InvalidArgument naming the field (options out of
// range, a heading, prior or spread that is not finite or beyond the
// bounds above, a covariance without 9 values);
// ResourceExhausted when num_particles or max_particles exceeds
// `max_particles_allowed`. Positive-definiteness of the prior is checked by
// the filter when it initialises.
absl::StatusOr<LocalizeSetup> LocalizeSetupFromProto(const v1::LocalizeStart& start,
                                                     int max_particles_allowed);

// `setup` with the map's calibration in the fields the request left unset
// (nothing for the paper's profile).
void ApplyCalibration(const mcl::ObservationCalibration& calibration, LocalizeSetup* setup);

// The route-grid filter's options of `setup`.
mcl::RouteGridOptions RouteGridOptionsOf(const LocalizeSetup& setup);

// A map's calibration and back (MapParameters.localization; nullopt when
// the map has none).
void CalibrationToProto(const mcl::ObservationCalibration& calibration,
                        v1::LocalizationCalibration* out);
std::optional<mcl::ObservationCalibration> CalibrationFromProto(
    const v1::LocalizationCalibration& calibration);

// Fills the estimate fields of `out` (pose, covariance, spread, state,
// modes, consistency, projection onto the route) from `estimate`; the
// caller sets the rest.
void EstimateToProto(const mcl::LocalizationEstimate& estimate,
                     const mcl::RouteObservationModel& model, v1::LocalizeResponse* out);

// Appends up to `max_particles` of `particles`, evenly subsampled.
void SnapshotToProto(const std::vector<mcl::Particle>& particles, int max_particles,
                     v1::LocalizeResponse* out);

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_LOCALIZATION_CONVERT_H_
