// server/localization_convert: which of the map's calibration a Localize
// start gets, and what the request's own values keep.
#include "server/localization_convert.h"

#include <gtest/gtest.h>

namespace flatvpr::server {
namespace {

mcl::ObservationCalibration MapCalibration() {
  mcl::ObservationCalibration calibration;
  calibration.sigma_obs = 0.3;
  calibration.dof = 12.0;
  calibration.corridor_sigma_m = 2.5;
  calibration.corridor_outlier_fraction = 0.1;
  calibration.turn_sigma_rad = 0.08;
  calibration.turn_outlier_fraction = 0.03;
  calibration.correlation_length_m = 30.0;
  calibration.residual_ratio_near = 0.6;
  calibration.num_frames = 100;
  return calibration;
}

LocalizeSetup SetupOf(const v1::LocalizeStart& start) {
  absl::StatusOr<LocalizeSetup> setup = LocalizeSetupFromProto(start, 100000);
  EXPECT_TRUE(setup.ok()) << setup.status();
  return *setup;
}

TEST(ApplyCalibration, FillsWhatTheRequestLeftUnset) {
  v1::LocalizeStart start;
  start.set_mode(v1::LOCALIZATION_MODE_DIFFUSION);
  LocalizeSetup setup = SetupOf(start);
  ApplyCalibration(MapCalibration(), &setup);
  const mcl::LikelihoodParameters& l = setup.options.likelihood;
  EXPECT_EQ(l.sigma_obs, 0.3);
  EXPECT_EQ(l.dof, 12.0);
  EXPECT_EQ(l.corridor_sigma_m, 2.5);
  EXPECT_EQ(l.corridor_outlier_fraction, 0.1);
  EXPECT_EQ(l.turn_sigma_rad, 0.08);
  EXPECT_EQ(l.turn_outlier_fraction, 0.03);
  EXPECT_EQ(l.correlation_length_m, 30.0);
  EXPECT_EQ(setup.options.residual_ratio_near, 0.6);
  // The route grid gets the same likelihood and the odometry's heading noise.
  const mcl::RouteGridOptions grid = RouteGridOptionsOf(setup);
  EXPECT_EQ(grid.likelihood.turn_sigma_rad, 0.08);
  EXPECT_EQ(grid.heading_noise_std_rad, setup.options.heading_noise_std_rad);
}

TEST(ApplyCalibration, KeepsTheRequestsOwnValues) {
  v1::LocalizeStart start;
  start.set_mode(v1::LOCALIZATION_MODE_CLASSICAL);
  start.set_sigma_obs(0.5);
  start.set_corridor_sigma_m(4.0);
  LocalizeSetup setup = SetupOf(start);
  ApplyCalibration(MapCalibration(), &setup);
  const mcl::LikelihoodParameters& l = setup.options.likelihood;
  EXPECT_EQ(l.sigma_obs, 0.5);
  EXPECT_EQ(l.dof, mcl::LikelihoodParameters().dof);
  // A corridor σ of its own is Gaussian unless ε is given too.
  EXPECT_EQ(l.corridor_sigma_m, 4.0);
  EXPECT_EQ(l.corridor_outlier_fraction, 0.0);
  EXPECT_EQ(l.turn_sigma_rad, 0.08);
  start.set_corridor_outlier_fraction(0.2);
  setup = SetupOf(start);
  ApplyCalibration(MapCalibration(), &setup);
  EXPECT_EQ(setup.options.likelihood.corridor_outlier_fraction, 0.2);
  // ε alone keeps the map's σ_c.
  start.clear_corridor_sigma_m();
  setup = SetupOf(start);
  ApplyCalibration(MapCalibration(), &setup);
  EXPECT_EQ(setup.options.likelihood.corridor_sigma_m, 2.5);
  EXPECT_EQ(setup.options.likelihood.corridor_outlier_fraction, 0.2);
}

TEST(ApplyCalibration, ThePapersProfileTakesNone) {
  v1::LocalizeStart start;
  start.set_mode(v1::LOCALIZATION_MODE_DIFFUSION);
  start.set_profile(v1::FILTER_PROFILE_PAPER);
  LocalizeSetup setup = SetupOf(start);
  const mcl::LikelihoodParameters before = setup.options.likelihood;
  ApplyCalibration(MapCalibration(), &setup);
  EXPECT_EQ(setup.options.likelihood.sigma_obs, before.sigma_obs);
  EXPECT_EQ(setup.options.likelihood.turn_sigma_rad, 0.0);
}

TEST(CalibrationFromProto, RoundTripsAndRefusesWhatTheFiltersWould) {
  v1::LocalizationCalibration proto;
  CalibrationToProto(MapCalibration(), &proto);
  std::optional<mcl::ObservationCalibration> back = CalibrationFromProto(proto);
  ASSERT_TRUE(back.has_value());
  EXPECT_EQ(back->corridor_outlier_fraction, 0.1);
  EXPECT_EQ(back->turn_sigma_rad, 0.08);
  EXPECT_EQ(back->turn_outlier_fraction, 0.03);
  proto.set_turn_outlier_fraction(1.0);
  EXPECT_FALSE(CalibrationFromProto(proto).has_value());
  proto.set_turn_outlier_fraction(0.0);
  proto.set_num_frames(0);  // a map built before calibrations
  EXPECT_FALSE(CalibrationFromProto(proto).has_value());
}

}  // namespace
}  // namespace flatvpr::server
