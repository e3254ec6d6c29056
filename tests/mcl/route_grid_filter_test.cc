#include "core/mcl/route_grid_filter.h"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <numbers>
#include <random>
#include <vector>

#include "core/mcl/localization_state.h"
#include "core/mcl/monte_carlo_localizer.h"
#include "core/mcl/observation_likelihood.h"
#include "tests/mcl/test_route.h"

namespace flatvpr::mcl {
namespace {

using testing::Drive;
using testing::MakeDrive;
using testing::MakeMapAlong;
using testing::MakeThreeLegMap;
using testing::ObservationRows;

constexpr int kDim = 32;

std::shared_ptr<const RouteObservationModel> MakeModel(uint32_t seed, double spacing_m = 20.0) {
  absl::StatusOr<RouteObservationModel> model =
      RouteObservationModel::Create(MakeThreeLegMap(kDim, seed, spacing_m));
  EXPECT_TRUE(model.ok()) << model.status();
  return std::make_shared<const RouteObservationModel>(*std::move(model));
}

double Error(const LocalizationEstimate& estimate, const Pose2& truth) {
  return std::hypot(estimate.pose.x_m - truth.x_m, estimate.pose.y_m - truth.y_m);
}

TEST(ObservationCalibration, RecoversTheNoiseOfAKnownNoiseRoute) {
  // Frames every metre: the map's own interpolation plus N(0, 0.05²) per value.
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(3);
  const double sigma = 0.05;
  const Drive drive = MakeDrive(model->map(), 0.0, 550.0, 1.0, sigma, 4);
  const DescriptorMatrix frames = ObservationRows(drive);
  absl::StatusOr<ObservationCalibration> calibration =
      CalibrateObservations(*model, {{&drive.poses, &frames}});
  ASSERT_TRUE(calibration.ok()) << calibration.status();
  EXPECT_NEAR(calibration->sigma_obs, sigma, 0.2 * sigma);
  EXPECT_NEAR(calibration->dof, kDim, 0.2 * kDim);
  EXPECT_NEAR(calibration->residual_sq_near, kDim * sigma * sigma, 0.1 * kDim * sigma * sigma);
  // On the route: the corridor is its floor. Independent noise: L_c is one frame.
  EXPECT_EQ(calibration->corridor_sigma_m, 2.0);
  EXPECT_LE(calibration->correlation_length_m, 1.5);
  EXPECT_LT(calibration->residual_ratio_near, 0.5);
}

TEST(ObservationCalibration, FitsTheCorridorMixtureOfARouteWithDetours) {
  // 85 % of the frames N(0, 3²) to the side of the route, 15 % anywhere
  // within 25 m of it: the EM fit recovers σ_c and ε.
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(3);
  const Drive drive = MakeDrive(model->map(), 0.0, 550.0, 0.25, 0.05, 4);
  const int frames = static_cast<int>(drive.poses.size());
  const DescriptorMatrix rows = ObservationRows(drive);
  std::vector<Pose2> poses = drive.poses;
  std::mt19937 rng(11);
  std::normal_distribution<double> core(0.0, 3.0);
  std::uniform_real_distribution<double> detour(-25.0, 25.0);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int k = 0; k < frames; ++k) {
    const double offset = unit(rng) < 0.15 ? detour(rng) : core(rng);
    poses[k].x_m -= std::sin(poses[k].theta_rad) * offset;
    poses[k].y_m += std::cos(poses[k].theta_rad) * offset;
  }
  auto calibration = CalibrateObservations(*model, {{&poses, &rows}});
  ASSERT_TRUE(calibration.ok()) << calibration.status();
  EXPECT_NEAR(calibration->corridor_sigma_m, 3.0, 0.3);
  EXPECT_NEAR(calibration->corridor_outlier_fraction, 0.15, 0.04);
  // The frames on the route fit no uniform share.
  auto on_route = CalibrateObservations(*model, {{&drive.poses, &rows}});
  ASSERT_TRUE(on_route.ok()) << on_route.status();
  EXPECT_LT(on_route->corridor_outlier_fraction, 1e-3);
}

TEST(ObservationCalibration, FitsTheTurnTermOfADriveWithHeadingNoise) {
  // Headings that follow the route's smoothed tangent, plus N(0, 0.1²) per
  // frame: consecutive frames' u has σ_θ = 0.1·√2, and no uniform share.
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(3);
  const map::Route& route = model->map().polyline();
  const Drive drive = MakeDrive(model->map(), 0.0, 550.0, 1.0, 0.05, 4);
  const int frames = static_cast<int>(drive.poses.size());
  const DescriptorMatrix rows = ObservationRows(drive);
  std::vector<Pose2> poses = drive.poses;
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, 0.1);
  for (int k = 0; k < frames; ++k) {
    poses[k].theta_rad = map::NormalizeAngle(TurnTangent(route, k * 1.0) + noise(rng));
  }
  auto calibration = CalibrateObservations(*model, {{&poses, &rows}});
  ASSERT_TRUE(calibration.ok()) << calibration.status();
  EXPECT_NEAR(calibration->turn_sigma_rad, 0.1 * std::sqrt(2.0), 0.015);
  EXPECT_LT(calibration->turn_outlier_fraction, 0.02);
  // The likelihood's factor: 1 at no mismatch, the uniform's floor far from it.
  LikelihoodParameters parameters = Calibrated(LikelihoodParameters(), *calibration);
  const ObservationLikelihood likelihood(parameters, kDim);
  EXPECT_DOUBLE_EQ(likelihood.TurnFactor(0.0), 1.0);
  EXPECT_DOUBLE_EQ(likelihood.TurnFactor(2.0 * std::numbers::pi), 1.0);  // wrapped
  EXPECT_LT(likelihood.TurnFactor(1.0), 0.05);
  // The grid's vectorised form gives the same factors.
  Eigen::ArrayXd mismatch = Eigen::ArrayXd::LinSpaced(41, -std::numbers::pi, std::numbers::pi);
  const Eigen::ArrayXd angles = mismatch;
  likelihood.TurnFactorInPlace(mismatch);
  for (Eigen::Index i = 0; i < angles.size(); ++i) {
    EXPECT_NEAR(mismatch[i], likelihood.TurnFactor(angles[i]), 1e-12) << angles[i];
  }
  parameters.turn_outlier_fraction = 1.0;
  EXPECT_EQ(parameters.Validate().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ObservationLikelihood, TheMixtureCorridorIsGaussianNearTheRouteAndFlatFarFromIt) {
  LikelihoodParameters gaussian;
  gaussian.corridor_sigma_m = 3.0;
  gaussian.corridor_half_width_m = 25.0;
  LikelihoodParameters mixture = gaussian;
  mixture.corridor_outlier_fraction = 0.1;
  const ObservationLikelihood g(gaussian, kDim), m(mixture, kDim);
  EXPECT_DOUBLE_EQ(m.Corridor(0.0), 0.0);
  // Near the route the uniform share barely matters.
  EXPECT_NEAR(m.Corridor(1.0), g.Corridor(1.0), 0.01);
  // Far from it the mixture's floor: log(ε/w / ((1 − ε)·h(0) + ε/w)).
  const double core = 0.9 * 2.0 / (3.0 * std::sqrt(2.0 * std::numbers::pi));
  const double floor = std::log((0.1 / 25.0) / (core + 0.1 / 25.0));
  EXPECT_NEAR(m.Corridor(20.0 * 20.0), floor, 1e-6);
  EXPECT_LT(g.Corridor(20.0 * 20.0), floor - 15.0);
  // Off the map, both pay the penalty.
  EXPECT_NEAR(m.Corridor(26.0 * 26.0), floor - kOffMapLogPenalty, 1e-6);
  // The slope is the derivative in d².
  for (const double d : {0.5, 3.0, 6.0, 12.0}) {
    double slope = 0.0;
    (void)m.Corridor(d * d, &slope);
    const double h = 1e-4;
    const double numeric = (m.Corridor(d * d + h) - m.Corridor(d * d - h)) / (2.0 * h);
    EXPECT_NEAR(slope, numeric, 1e-6) << d;
    // CorridorSlope in single precision.
    EXPECT_NEAR(m.CorridorSlope(d * d), slope, 1e-6 * std::abs(slope)) << d;
  }
  // ε outside [0, 1) is refused.
  mixture.corridor_outlier_fraction = 1.0;
  EXPECT_EQ(mixture.Validate().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ObservationLikelihood, StudentTBoundsTheWeightOfOneBadFrame) {
  LikelihoodParameters t;
  t.sigma_obs = 0.05;
  t.dof = 32;
  LikelihoodParameters gaussian = t;
  gaussian.student_t_nu = 0.0;
  const ObservationLikelihood robust(t, kDim), plain(gaussian, kDim);
  // An occluded frame: e = 2.0 at the true place, 1.8 at a wrong one.
  const double robust_gap = robust.Descriptor(1.8) - robust.Descriptor(2.0);
  const double plain_gap = plain.Descriptor(1.8) - plain.Descriptor(2.0);
  EXPECT_NEAR(plain_gap, 0.2 / (2 * 0.05 * 0.05), 1e-9);  // 40 log-units
  EXPECT_LT(robust_gap, 2.0);
  // The slope is the derivative.
  double slope = 0.0;
  const double h = 1e-6;
  (void)robust.Descriptor(0.3, &slope);
  EXPECT_NEAR(slope, (robust.Descriptor(0.3 + h) - robust.Descriptor(0.3 - h)) / (2 * h), 1e-4);
  EXPECT_EQ(robust.DescriptorSlope(0.3), slope);  // the slope alone, the same bits
  (void)plain.Descriptor(0.3, &slope);
  EXPECT_EQ(plain.DescriptorSlope(0.3), slope);
}

// Uniform prior: p(i, r) ∝ exp(ℓ_d(e(i, r))), ẑ evaluated directly. Forward
// cells face the map's views: e = ‖q − ẑ(s_i)‖². Backward cells on a route
// with no pass driven the other way have no view: e is the route's mean
// (heading-aware views), or, without them, their own pass's ‖q − ẑ(s_i)‖².
void ExpectBruteForceBayesUpdate(bool heading_aware_views) {
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(5);
  RouteGridOptions options;
  options.likelihood.sigma_obs = 0.1;
  options.likelihood.dof = kDim;
  options.heading_aware_views = heading_aware_views;
  absl::StatusOr<RouteGridFilter> filter = RouteGridFilter::Create(model, options);
  ASSERT_TRUE(filter.ok()) << filter.status();
  ASSERT_TRUE(filter->junctions().empty());
  const Eigen::VectorXf q = model->map().InterpolateAt(123.0);
  ASSERT_TRUE(filter->Correct(q).ok());
  const double mean_e = model->MeanSquaredResidual(*model->PrepareObservation(q));
  const ObservationLikelihood likelihood(options.likelihood, kDim);
  std::vector<double> expected;
  double total = 0.0;
  for (int r : {1, -1}) {
    for (int i = 0; i < filter->num_cells(); ++i) {
      const Eigen::VectorXf z = model->map().InterpolateAt(filter->arc_length_m(i, r));
      const double e = r < 0 && heading_aware_views ? mean_e : (q - z).squaredNorm();
      expected.push_back(std::exp(likelihood.Descriptor(e)));
      total += expected.back();
    }
  }
  size_t k = 0;
  for (int r : {1, -1}) {
    for (int i = 0; i < filter->num_cells(); ++i, ++k) {
      ASSERT_NEAR(filter->probability(i, r), expected[k] / total, 1e-9 + 1e-6 * expected[k] / total)
          << "cell " << i << " direction " << r;
    }
  }
}

TEST(RouteGridFilter, OneObservationEqualsTheBruteForceBayesUpdate) {
  ExpectBruteForceBayesUpdate(/*heading_aware_views=*/true);
  ExpectBruteForceBayesUpdate(/*heading_aware_views=*/false);
}

TEST(RouteGridFilter, MotionShiftsEachDirectionExactly) {
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(6);
  RouteGridOptions options;
  options.motion_noise_std_m = 0.0;
  options.motion_noise_fraction = 0.0;
  options.reverse_probability = 0.0;
  options.recovery_floor = 0.0;
  absl::StatusOr<RouteGridFilter> filter = RouteGridFilter::Create(model, options);
  ASSERT_TRUE(filter.ok());
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  covariance(2, 2) = 100.0;  // no heading information: both directions
  ASSERT_TRUE(filter->InitializeGaussian(model->map().PoseAt(200.0), covariance).ok());
  for (int step = 0; step < 7; ++step) ASSERT_TRUE(filter->Predict({2.5, 0.0, 0.0}).ok());
  // 17.5 m forward: the forward mass is at 217.5 m, the backward at 182.5 m.
  double forward_s = 0.0, backward_s = 0.0, forward_w = 0.0, backward_w = 0.0;
  for (int i = 0; i < filter->num_cells(); ++i) {
    forward_s += filter->probability(i, 1) * filter->arc_length_m(i, 1);
    forward_w += filter->probability(i, 1);
    backward_s += filter->probability(i, -1) * filter->arc_length_m(i, -1);
    backward_w += filter->probability(i, -1);
  }
  EXPECT_NEAR(forward_w, 0.5, 1e-9);
  EXPECT_NEAR(forward_s / forward_w, 217.5, 1e-6);
  EXPECT_NEAR(backward_s / backward_w, 182.5, 1e-6);
}

TEST(RouteGridFilter, TheTurnTermPutsTheRobotAtTheCornersThatTurnItsWay) {
  // A robot that follows the route's smoothed tangent drives 100 m from
  // s = 150 m, through the first corner (a left turn, at 200 m), with no
  // descriptor observation. The route's other corner (350 m) is also a left
  // turn driven forward; driven backward, both are right turns. With the
  // turn term the mass ends near 250 m and 400 m, forward; without it, it is
  // spread over the route.
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(6);
  const map::Route& route = model->map().polyline();
  for (const bool turns : {true, false}) {
    SCOPED_TRACE(turns ? "with the turn term" : "without it");
    RouteGridOptions options;
    options.recovery_floor = 0.0;
    options.reverse_probability = 0.0;  // no U-turns: the directions stay apart
    if (turns) options.likelihood.turn_sigma_rad = 0.05;
    absl::StatusOr<RouteGridFilter> filter = RouteGridFilter::Create(model, options);
    ASSERT_TRUE(filter.ok()) << filter.status();
    filter->InitializeGlobal();
    for (double s = 150.0; s < 250.0 - 1e-9; s += 1.0) {
      const double turn = map::NormalizeAngle(TurnTangent(route, s + 1.0) - TurnTangent(route, s));
      ASSERT_TRUE(filter->Predict({1.0, 0.0, turn}).ok());
    }
    double near_corners = 0.0, forward = 0.0;
    for (int i = 0; i < filter->num_cells(); ++i) {
      const double s = filter->arc_length_m(i, 1);
      forward += filter->probability(i, 1);
      if (std::abs(s - 250.0) < 10.0 || std::abs(s - 400.0) < 10.0) {
        near_corners += filter->probability(i, 1);
      }
    }
    if (turns) {
      EXPECT_GT(near_corners, 0.99);
      EXPECT_GT(forward, 0.99);
    } else {
      EXPECT_LT(near_corners, 0.1);
      EXPECT_NEAR(forward, 0.5, 0.01);
    }
  }
}

TEST(RouteGridFilter, LocalizesFromAGlobalStartAndRecoversFromAKidnapping) {
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(7);
  RouteGridOptions options;
  options.likelihood.sigma_obs = 0.05;
  options.likelihood.dof = kDim;
  absl::StatusOr<RouteGridFilter> filter = RouteGridFilter::Create(model, options);
  ASSERT_TRUE(filter.ok());
  const Drive first = MakeDrive(model->map(), 20.0, 220.0, 2.0, 0.05, 8);
  LocalizationEstimate last;
  for (size_t k = 0; k < first.poses.size(); ++k) {
    auto stats = k == 0 ? filter->Correct(first.observations[k])
                        : filter->Update(first.odometry[k], first.observations[k]);
    ASSERT_TRUE(stats.ok()) << stats.status();
    last = stats->estimate;
    if (last.converged) {
      EXPECT_LT(Error(last, first.poses[k]), 20.0) << "step " << k;
    }
  }
  EXPECT_LT(Error(last, first.poses.back()), 5.0);
  EXPECT_TRUE(last.converged);
  // Kidnapped 300 m along the route; the odometry says 2 m.
  const Drive moved = MakeDrive(model->map(), 300.0, 540.0, 2.0, 0.05, 10);
  int recovered_at = -1;
  for (size_t k = 0; k < moved.poses.size(); ++k) {
    auto stats = filter->Update(k == 0 ? Pose2{2.0, 0.0, 0.0} : moved.odometry[k],
                                moved.observations[k]);
    ASSERT_TRUE(stats.ok());
    if (stats->estimate.converged && Error(stats->estimate, moved.poses[k]) > 20.0) {
      ADD_FAILURE() << "converged " << Error(stats->estimate, moved.poses[k]) << " m off at step "
                    << k;
    }
    if (recovered_at < 0 && Error(stats->estimate, moved.poses[k]) < 5.0) {
      recovered_at = static_cast<int>(k);
    }
  }
  EXPECT_GE(recovered_at, 0);
  EXPECT_LT(recovered_at, 40);  // 80 m
}

TEST(RouteGridFilter, TheThinRecoveryMassIsInNoMode) {
  // A belief N(300 m, 3²) along the route; one motion update spreads a
  // recovery floor of 5·10⁻⁴ uniformly over the route. That mass lies in
  // every bin, but it is no mode: the mode is the Gaussian's (a mode that
  // took the floor in would have a std of ~4.7 m).
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(7);
  RouteGridOptions options;
  options.recovery_floor = 5e-4;
  options.motion_noise_std_m = 0.0;
  options.motion_noise_fraction = 0.0;
  absl::StatusOr<RouteGridFilter> filter = RouteGridFilter::Create(model, options);
  ASSERT_TRUE(filter.ok());
  const Pose2 mean = model->map().PoseAt(300.0);
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  covariance.diagonal() << 4.5, 4.5, 0.01;  // trace 9 m²: σ 3 m along the route
  ASSERT_TRUE(filter->InitializeGaussian(mean, covariance).ok());
  auto moved = filter->Predict(Pose2{0.0, 0.0, 0.0});
  ASSERT_TRUE(moved.ok()) << moved.status();
  const LocalizationEstimate& estimate = moved->estimate;
  ASSERT_FALSE(estimate.modes.empty());
  EXPECT_NEAR(estimate.modes.front().position_std_m(), 3.0, 0.3);
  EXPECT_GT(estimate.modes.front().weight, 0.999 - 1e-6);
  EXPECT_NEAR(Error(estimate, mean), 0.0, 1.0);
  // The whole belief holds the floor: its spread is wider.
  EXPECT_GT(estimate.cloud_std_m, 4.0);
}

TEST(ObservationCalibration, FramesOffTheRouteAreNotUsed) {
  // A second traversal that leaves the route for its last third (60 m to
  // the side): calibrated on its on-route frames, it equals the calibration
  // of those frames alone.
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(3);
  const Drive drive = MakeDrive(model->map(), 0.0, 550.0, 1.0, 0.05, 4);
  const int frames = static_cast<int>(drive.poses.size());
  const int on_route = 2 * frames / 3;
  const DescriptorMatrix all = ObservationRows(drive);
  std::vector<Pose2> poses = drive.poses;
  for (int k = 0; k < frames; ++k) {
    if (k >= on_route) poses[k].y_m += 60.0, poses[k].x_m += 60.0;
  }
  const std::vector<Pose2> kept(drive.poses.begin(), drive.poses.begin() + on_route);
  const DescriptorMatrix kept_rows = all.topRows(on_route);
  auto with_excursion = CalibrateObservations(*model, {{&poses, &all}});
  auto on_route_only = CalibrateObservations(*model, {{&kept, &kept_rows}});
  ASSERT_TRUE(with_excursion.ok() && on_route_only.ok()) << with_excursion.status();
  // The excursion's frames are ~60–85 m off: none is used.
  EXPECT_EQ(with_excursion->num_frames, on_route_only->num_frames);
  EXPECT_DOUBLE_EQ(with_excursion->sigma_obs, on_route_only->sigma_obs);
  EXPECT_DOUBLE_EQ(with_excursion->corridor_sigma_m, 2.0);
  // A traversal entirely off the route cannot calibrate.
  std::vector<Pose2> away = drive.poses;
  for (Pose2& p : away) p.y_m += 500.0;
  auto none = CalibrateObservations(*model, {{&away, &all}});
  EXPECT_EQ(none.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(none.status().message().find("on the map"), std::string::npos) << none.status();
}

TEST(MonteCarloLocalizer, DefaultsLocalizeFromAGlobalStartAlongTheRoute) {
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(11);
  MclOptions options;
  options.seed = 3;
  options.likelihood.sigma_obs = 0.05;
  options.likelihood.dof = kDim;
  absl::StatusOr<MonteCarloLocalizer> filter = MonteCarloLocalizer::Create(model, options);
  ASSERT_TRUE(filter.ok());
  const Drive drive = MakeDrive(model->map(), 0.0, 540.0, 2.0, 0.05, 12);
  LocalizationEstimate last;
  for (size_t k = 0; k < drive.poses.size(); ++k) {
    auto stats = k == 0 ? filter->Correct(drive.observations[k])
                        : filter->Update(drive.odometry[k], drive.observations[k]);
    ASSERT_TRUE(stats.ok());
    last = stats->estimate;
    if (last.converged) {
      EXPECT_LT(Error(last, drive.poses[k]), 20.0) << "step " << k;
    }
  }
  EXPECT_LT(Error(last, drive.poses.back()), 5.0);
  EXPECT_TRUE(last.converged);
}

// The calibration a build would store for a map whose frames carry N(0, 0.05²)
// per value.
ObservationCalibration CalibrationOf(const RouteObservationModel& model) {
  const Drive drive = MakeDrive(model.map(), 0.0, 550.0, 1.0, 0.05, 99);
  const DescriptorMatrix frames = ObservationRows(drive);
  absl::StatusOr<ObservationCalibration> calibration =
      CalibrateObservations(model, {{&drive.poses, &frames}});
  EXPECT_TRUE(calibration.ok()) << calibration.status();
  return *calibration;
}

TEST(MonteCarloLocalizer, DefaultsRecoverFromAKidnappingAndSayLostMeanwhile) {
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(17);
  const ObservationCalibration calibration = CalibrationOf(*model);
  MclOptions options;
  options.seed = 6;
  options.likelihood = Calibrated(options.likelihood, calibration);
  options.residual_ratio_near = calibration.residual_ratio_near;
  absl::StatusOr<MonteCarloLocalizer> filter = MonteCarloLocalizer::Create(model, options);
  ASSERT_TRUE(filter.ok());
  const Drive first = MakeDrive(model->map(), 20.0, 220.0, 2.0, 0.05, 18);
  for (size_t k = 0; k < first.poses.size(); ++k) {
    ASSERT_TRUE((k == 0 ? filter->Correct(first.observations[k])
                        : filter->Update(first.odometry[k], first.observations[k]))
                    .ok());
  }
  ASSERT_LT(Error(filter->Estimate(), first.poses.back()), 5.0);
  ASSERT_TRUE(filter->Estimate().converged);
  // Moved to 300 m (another leg) while the odometry says 2 m. Until the
  // observations' average turns inconsistent (its window is 10
  // observations) the filter still says localized: that detection delay is
  // bounded; after it, never localized while off.
  const Drive moved = MakeDrive(model->map(), 300.0, 540.0, 2.0, 0.05, 19);
  int recovered_at = -1;
  int last_false_converged = -1;
  for (size_t k = 0; k < moved.poses.size(); ++k) {
    auto stats = filter->Update(k == 0 ? Pose2{2.0, 0.0, 0.0} : moved.odometry[k],
                                moved.observations[k]);
    ASSERT_TRUE(stats.ok());
    const double error = Error(stats->estimate, moved.poses[k]);
    if (stats->estimate.converged && error > 20.0) last_false_converged = static_cast<int>(k);
    if (recovered_at < 0 && error < 5.0) recovered_at = static_cast<int>(k);
  }
  EXPECT_LT(last_false_converged, 10);
  EXPECT_GE(recovered_at, 0);
  EXPECT_LT(recovered_at, 60);  // 120 m
}

TEST(MonteCarloLocalizer, TheCorridorKeepsTheCloudOnTheRoute) {
  // Odometry that drifts 0.5 m sideways per 2 m step (30 m over the run),
  // and observations that favour no place. Without the corridor the cloud
  // leaves the route with the odometry; with it (σ_c = 2 m, diffusion's
  // corridor score ~4 % of the offset per update) it settles ~13 m off,
  // inside the 25 m half-width.
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(13);
  const Eigen::VectorXf nowhere = Eigen::VectorXf::Constant(kDim, 5.0f);
  for (const bool corridor : {true, false}) {
    MclOptions options;
    options.seed = 4;
    options.alpha_slow = options.alpha_fast = 0.0;
    if (!corridor) options.likelihood.corridor_sigma_m = 0.0;
    absl::StatusOr<MonteCarloLocalizer> filter = MonteCarloLocalizer::Create(model, options);
    ASSERT_TRUE(filter.ok());
    ASSERT_TRUE(filter->InitializeGaussian(model->map().PoseAt(10.0),
                                           Eigen::Vector3d(4.0, 4.0, 0.001).asDiagonal())
                    .ok());
    for (int k = 0; k < 60; ++k) ASSERT_TRUE(filter->Update({2.0, 0.5, 0.0}, nowhere).ok());
    const LocalizationEstimate estimate = filter->Estimate();
    const double off_route =
        model->Project(Eigen::Vector2d(estimate.pose.x_m, estimate.pose.y_m)).distance_m;
    if (corridor) {
      EXPECT_LT(off_route, 16.0);
    } else {
      EXPECT_GT(off_route, 25.0);  // 30 m of drift, the first leg being the nearest
    }
  }
}

TEST(LocalizationState, TwoSeparatedClustersAreAmbiguousOneIsLocalized) {
  std::vector<Particle> points;
  for (int i = 0; i < 100; ++i) points.push_back({{0.1 * i, 0.0, 0.0}, 0.006});
  for (int i = 0; i < 100; ++i) points.push_back({{500.0 + 0.1 * i, 0.0, 0.0}, 0.004});
  const std::vector<PoseMode> modes = FindModes(points, 20.0, true);
  ASSERT_EQ(modes.size(), 2u);
  EXPECT_NEAR(modes[0].weight, 0.6, 1e-9);
  EXPECT_NEAR(modes[0].pose.x_m, 4.95, 1e-9);
  EXPECT_NEAR(modes[1].pose.x_m, 504.95, 1e-9);
  const StateOptions options;
  EXPECT_EQ(AssessState(modes, true, 0.0, options), LocalizationState::kAmbiguous);
  std::vector<PoseMode> one = {modes[0]};
  one[0].weight = 1.0;
  EXPECT_EQ(AssessState(one, true, 0.0, options), LocalizationState::kLocalized);
  EXPECT_EQ(AssessState(one, false, 0.0, options), LocalizationState::kLost);
  // Farther from the route than converged_std_m: its mirror image across the
  // route (which the observations cannot tell apart) is outside the claim.
  EXPECT_EQ(AssessState(one, true, options.converged_std_m, options),
            LocalizationState::kLocalized);
  EXPECT_EQ(AssessState(one, true, options.converged_std_m + 0.1, options),
            LocalizationState::kLost);
}

}  // namespace
}  // namespace flatvpr::mcl

namespace flatvpr::mcl {
namespace {

// A route that drives one street twice in the same direction: (0, 0) → (100, 0),
// a loop north (100, 50) → (50, 50) → (50, 0), then east again to (150, 0). The
// stretch x ∈ [50, 100] is s ∈ [50, 100] on the first pass and s ∈ [250, 300] on
// the second; 350 m in all, anchors every 10 m with random unit descriptors.
std::shared_ptr<const RouteObservationModel> MakeRevisitModel(uint32_t seed) {
  // One place looks the same from both passes (anchors 25..30 are 5..10).
  const auto same_place_same_view = [](DescriptorMatrix* z) {
    for (int k = 25; k <= 30; ++k) z->row(k) = z->row(k - 20);
  };
  absl::StatusOr<RouteObservationModel> model =
      RouteObservationModel::Create(MakeMapAlong({{0, 0, 0},
                                                  {100, 0, M_PI / 2},
                                                  {100, 50, M_PI},
                                                  {50, 50, -M_PI / 2},
                                                  {50, 0, 0},
                                                  {150, 0, 0}},
                                                 10.0, kDim, seed, same_place_same_view));
  EXPECT_TRUE(model.ok()) << model.status();
  return std::make_shared<const RouteObservationModel>(*std::move(model));
}

TEST(RouteGridFilter, JunctionsPairTheCellsOfAStreetDrivenTwice) {
  const std::shared_ptr<const RouteObservationModel> model = MakeRevisitModel(5);
  absl::StatusOr<RouteGridFilter> filter = RouteGridFilter::Create(model);
  ASSERT_TRUE(filter.ok()) << filter.status();
  // Mutual nearest cells: (i, i + 200) along the shared stretch, a cell of
  // each pass once at most; nothing on the loop or the ends.
  ASSERT_GE(filter->junctions().size(), 40u);
  std::vector<int> seen(filter->num_cells(), 0);
  for (const RouteGridFilter::Junction& k : filter->junctions()) {
    SCOPED_TRACE(::testing::Message() << k.i << " ~ " << k.j);
    EXPECT_GE(k.i, 45);
    EXPECT_LE(k.i, 105);
    EXPECT_EQ(k.j - k.i, 200);
    EXPECT_TRUE(k.same_direction);
    EXPECT_EQ(++seen[k.i], 1);
    EXPECT_EQ(++seen[k.j], 1);
  }
  RouteGridOptions off;
  off.junction_radius_m = 0.0;
  absl::StatusOr<RouteGridFilter> without = RouteGridFilter::Create(model, off);
  ASSERT_TRUE(without.ok());
  EXPECT_TRUE(without->junctions().empty());
}

// The robot drives the first pass to x = 100, then straight on east to x = 140,
// where only the second pass goes (the first turns north at x = 100). With
// junctions the belief crosses to the second pass on the shared stretch and
// follows the robot at every step; without, it follows the first pass's turn
// north and is wrong until the observations rebuild it from the recovery mass.
TEST(RouteGridFilter, TheBeliefFollowsTheRobotFromOnePassToAnother) {
  const std::shared_ptr<const RouteObservationModel> model = MakeRevisitModel(9);
  const map::SparseMap& map = model->map();
  std::vector<double> s;
  for (double x = 10.0; x <= 140.0 + 1e-9; x += 1.0) s.push_back(x <= 100.0 ? x : x + 200.0);
  const auto worst_error_past_the_turn = [&](const RouteGridOptions& options) {
    absl::StatusOr<RouteGridFilter> filter = RouteGridFilter::Create(model, options);
    EXPECT_TRUE(filter.ok());
    Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
    covariance(0, 0) = 4.0, covariance(1, 1) = 1.0, covariance(2, 2) = 0.01;
    EXPECT_TRUE(filter->InitializeGaussian({10.0, 0.0, 0.0}, covariance).ok());
    std::mt19937 rng(3);
    std::normal_distribution<float> noise(0.0f, 0.25f);
    double worst = 0.0;
    for (size_t k = 1; k < s.size(); ++k) {
      Eigen::VectorXf z = map.InterpolateAt(s[k]);
      for (int d = 0; d < z.size(); ++d) z[d] += noise(rng);
      absl::StatusOr<RouteGridUpdateStats> stats = filter->Update({1.0, 0.0, 0.0}, z);
      EXPECT_TRUE(stats.ok());
      const double x = 10.0 + static_cast<double>(k);
      if (x > 100.0) worst = std::max(worst, Error(stats->estimate, {x, 0.0, 0.0}));
    }
    return worst;
  };
  RouteGridOptions options;
  options.likelihood.sigma_obs = 0.25;
  options.likelihood.dof = kDim;
  options.likelihood.correlation_length_m = 10.0;  // a metre's frame is a tenth of the evidence
  EXPECT_LT(worst_error_past_the_turn(options), 3.0);
  options.junction_radius_m = 0.0;
  EXPECT_GT(worst_error_past_the_turn(options), 10.0);
}

// Out and back on one street: east along y = 0 to x = 100, then west along
// y = 3 (cell j = 203 − i is at the x of cell i). The passes face opposite
// ways, so a backward cell of one pass faces where the other pass's forward
// view looks: it is seen with that view.
TEST(RouteGridFilter, ABackwardCellTakesTheViewOfThePassDrivenItsWay) {
  absl::StatusOr<RouteObservationModel> created = RouteObservationModel::Create(
      MakeMapAlong({{0, 0, 0}, {100, 0, M_PI / 2}, {100, 3, M_PI}, {0, 3, M_PI}}, 10.3, kDim, 4));
  ASSERT_TRUE(created.ok());
  const auto model = std::make_shared<const RouteObservationModel>(*std::move(created));
  RouteGridOptions options;
  options.likelihood.sigma_obs = 0.1;
  options.likelihood.dof = kDim;
  absl::StatusOr<RouteGridFilter> filter = RouteGridFilter::Create(model, options);
  ASSERT_TRUE(filter.ok());
  ASSERT_GE(filter->junctions().size(), 50u);
  for (const RouteGridFilter::Junction& k : filter->junctions()) {
    EXPECT_FALSE(k.same_direction);
    EXPECT_NEAR(k.i + k.j, 203, 1);
  }
  const int i0 = 40;
  int j0 = -1;
  for (const RouteGridFilter::Junction& k : filter->junctions()) j0 = k.i == i0 ? k.j : j0;
  ASSERT_GE(j0, 0);
  ASSERT_TRUE(filter->Correct(model->map().InterpolateAt(filter->arc_length_m(i0, 1))).ok());
  // The same physical state, one view: equal probabilities; and they hold the most.
  EXPECT_EQ(filter->probability(j0, -1), filter->probability(i0, 1));
  EXPECT_EQ(filter->probability(i0, -1), filter->probability(j0, 1));
  EXPECT_GT(filter->probability(i0, 1), 10.0 * filter->probability(i0, -1));
  // A backward cell with no pass driven its way (the hairpin's) has no view.
  EXPECT_EQ(filter->probability(101, -1), filter->probability(102, -1));
}

// On the shared stretch the two passes hold one place: one mode, not two.
TEST(RouteGridFilter, CoLocatedPassesAreOneMode) {
  const std::shared_ptr<const RouteObservationModel> model = MakeRevisitModel(11);
  absl::StatusOr<RouteGridFilter> filter = RouteGridFilter::Create(model);
  ASSERT_TRUE(filter.ok());
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  covariance(0, 0) = 9.0, covariance(1, 1) = 1.0, covariance(2, 2) = 0.01;
  ASSERT_TRUE(filter->InitializeGaussian({60.0, 0.0, 0.0}, covariance).ok());
  // Drive 15 m east with no information: the mass spreads onto the second pass.
  for (int k = 0; k < 15; ++k) ASSERT_TRUE(filter->Predict({1.0, 0.0, 0.0}).ok());
  const LocalizationEstimate estimate = filter->Estimate();
  EXPECT_GT(filter->probability(275, 1), 0.1 * filter->probability(75, 1));
  ASSERT_FALSE(estimate.modes.empty());
  EXPECT_GT(estimate.modes.front().weight, 0.99);
  EXPECT_LT(Error(estimate, {75.0, 0.0, 0.0}), 2.0);
  EXPECT_LT(estimate.modes.front().position_std_m(), 6.0);
}

}  // namespace
}  // namespace flatvpr::mcl
