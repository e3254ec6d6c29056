#include "core/mcl/monte_carlo_localizer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <set>
#include <utility>
#include <vector>

#include "core/map/route.h"
#include "tests/mcl/test_route.h"

namespace flatvpr::mcl {
namespace {

using testing::Drive;
using testing::MakeDrive;
using testing::MakeThreeLegMap;

constexpr int kDim = 32;

std::shared_ptr<const RouteObservationModel> MakeModel(uint32_t seed = 1) {
  absl::StatusOr<RouteObservationModel> model =
      RouteObservationModel::Create(MakeThreeLegMap(kDim, seed));
  EXPECT_TRUE(model.ok()) << model.status();
  return std::make_shared<const RouteObservationModel>(*std::move(model));
}

MonteCarloLocalizer MakeFilter(std::shared_ptr<const RouteObservationModel> model,
                               const MclOptions& options) {
  absl::StatusOr<MonteCarloLocalizer> filter = MonteCarloLocalizer::Create(model, options);
  EXPECT_TRUE(filter.ok()) << filter.status();
  return *std::move(filter);
}


double PositionError(const MclEstimate& estimate, const Pose2& truth) {
  return std::hypot(estimate.pose.x_m - truth.x_m, estimate.pose.y_m - truth.y_m);
}

TEST(MclOptions, PaperIsThePapersConfigurationAndValid) {
  const MclOptions options = MclOptions::Paper();
  EXPECT_TRUE(options.Validate().ok());
  EXPECT_TRUE(MclOptions().Validate().ok());
  EXPECT_EQ(options.num_particles, 2000);
  EXPECT_EQ(options.motion_noise_std_m, 0.10);
  EXPECT_EQ(options.likelihood.sigma_obs, 0.20);
  EXPECT_EQ(options.likelihood.student_t_nu, 0.0);  // Gaussian
  EXPECT_EQ(options.likelihood.corridor_sigma_m, 0.0);
  EXPECT_FALSE(options.estimate_heading);
  EXPECT_EQ(options.global_initialization, GlobalInitialization::kBoundingBox);
  EXPECT_EQ(options.langevin_steps, 3);
  EXPECT_EQ(options.langevin_step_size, 0.05);
  EXPECT_EQ(options.langevin_noise_std, 0.01);
  EXPECT_EQ(options.resample_threshold, 0.5);
}

TEST(MclOptions, ValidateRejectsEachBadField) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const std::vector<std::pair<const char*, void (*)(MclOptions&)>> cases = {
      {"num_particles", [](MclOptions& o) { o.num_particles = 0; }},
      {"motion_noise_std_m", [](MclOptions& o) { o.motion_noise_std_m = -0.1; }},
      {"heading_noise_std_rad", [](MclOptions& o) { o.heading_noise_std_rad = -1; }},
      {"sigma_obs", [](MclOptions& o) { o.likelihood.sigma_obs = 0.0; }},
      {"corridor_sigma_m", [](MclOptions& o) { o.likelihood.corridor_sigma_m = -1.0; }},
      {"heading_init_noise_rad", [](MclOptions& o) { o.heading_init_noise_rad = -1.0; }},
      {"langevin_steps", [](MclOptions& o) { o.langevin_steps = -1; }},
      {"langevin_step_size", [](MclOptions& o) { o.langevin_step_size = -0.05; }},
      {"langevin_noise_std", [](MclOptions& o) { o.langevin_noise_std = -0.01; }},
      {"resample_threshold", [](MclOptions& o) { o.resample_threshold = 1.5; }},
      {"extent_padding_m", [](MclOptions& o) { o.extent_padding_m = -1.0; }},
      {"kld_epsilon",
       [](MclOptions& o) {
         o.kld_adaptive = true;
         o.kld_epsilon = 0.0;
       }},
      {"kld_z",
       [](MclOptions& o) {
         o.kld_adaptive = true;
         o.kld_z = -1.0;
       }},
      {"kld_bin_xy_m",
       [](MclOptions& o) {
         o.kld_adaptive = true;
         o.kld_bin_xy_m = 0.0;
       }},
      {"min_particles",
       [](MclOptions& o) {
         o.kld_adaptive = true;
         o.min_particles = 3000;
       }},
      {"max_particles",
       [](MclOptions& o) {
         o.kld_adaptive = true;
         o.max_particles = 1000;
       }},
      {"alpha_slow",
       [](MclOptions& o) {
         o.alpha_slow = 0.2;
         o.alpha_fast = 0.1;
       }},
      {"alpha_fast",
       [](MclOptions& o) {
         o.alpha_slow = 0.001;
         o.alpha_fast = 2.0;
       }},
      {"converged_std_m", [](MclOptions& o) { o.state.converged_std_m = 0.0; }},
      {"view_radius_m", [](MclOptions& o) { o.view_radius_m = -1.0; }},
      {"regularization_cell_m", [](MclOptions& o) { o.regularization_cell_m = -1.0; }},
  };
  for (const auto& [field, breaks] : cases) {
    MclOptions options = MclOptions::Paper();
    breaks(options);
    const absl::Status status = options.Validate();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << field;
    EXPECT_NE(status.message().find(field), std::string::npos) << status.message();
  }
  MclOptions options = MclOptions::Paper();
  options.likelihood.sigma_obs = nan;
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MonteCarloLocalizer::Create(MakeModel(), options).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(MonteCarloLocalizer::Create(nullptr, MclOptions{}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(MonteCarloLocalizer, UniformInitialisationCoversTheRoutesBoundingBox) {
  MclOptions options = MclOptions::Paper();
  options.extent_padding_m = 10.0;
  const MonteCarloLocalizer filter = MakeFilter(MakeModel(), options);
  ASSERT_EQ(filter.num_particles(), 2000);
  double min_x = 1e9, max_x = -1e9, min_y = 1e9, max_y = -1e9, sum_w = 0.0;
  for (const Particle& p : filter.Particles()) {
    min_x = std::min(min_x, p.pose.x_m);
    max_x = std::max(max_x, p.pose.x_m);
    min_y = std::min(min_y, p.pose.y_m);
    max_y = std::max(max_y, p.pose.y_m);
    sum_w += p.weight;
  }
  // The box is [−10, 210] × [−10, 160]; 2000 uniform draws come within 1 m
  // of each side with probability > 1 − 4·(1 − 1/220)^2000 ≈ 1 − 4e-4.
  EXPECT_GE(min_x, -10.0);
  EXPECT_LT(min_x, -9.0);
  EXPECT_LE(max_x, 210.0);
  EXPECT_GT(max_x, 209.0);
  EXPECT_GE(min_y, -10.0);
  EXPECT_LT(min_y, -9.0);
  EXPECT_LE(max_y, 160.0);
  EXPECT_GT(max_y, 159.0);
  EXPECT_NEAR(sum_w, 1.0, 1e-12);
}

TEST(MonteCarloLocalizer, PredictWithoutNoiseMovesEveryParticleByTheRotatedIncrement) {
  MclOptions options = MclOptions::Paper();
  options.motion_noise_std_m = 0.0;
  MonteCarloLocalizer filter = MakeFilter(MakeModel(), options);
  filter.InitializeGlobal(M_PI / 2);
  const std::vector<Particle> before = filter.Particles();
  ASSERT_TRUE(filter.Predict({2.0, 1.0, 0.5}).ok());
  const std::vector<Particle> after = filter.Particles();
  for (size_t i = 0; i < before.size(); ++i) {
    // Heading π/2: forward 2 m is +y, left 1 m is −x.
    EXPECT_NEAR(after[i].pose.x_m - before[i].pose.x_m, -1.0, 1e-12);
    EXPECT_NEAR(after[i].pose.y_m - before[i].pose.y_m, 2.0, 1e-12);
  }
  EXPECT_NEAR(filter.heading_rad(), M_PI / 2 + 0.5, 1e-15);
}

TEST(MonteCarloLocalizer, PredictWithEstimatedHeadingRotatesEachParticlesOwnIncrement) {
  MclOptions options = MclOptions::Paper();
  options.motion_noise_std_m = 0.0;
  options.heading_noise_std_rad = 0.0;
  options.estimate_heading = true;
  MonteCarloLocalizer filter = MakeFilter(MakeModel(), options);
  const std::vector<Particle> before = filter.Particles();
  ASSERT_TRUE(filter.Predict({1.0, 0.0, 0.25}).ok());
  const std::vector<Particle> after = filter.Particles();
  for (size_t i = 0; i < before.size(); ++i) {
    EXPECT_NEAR(after[i].pose.x_m - before[i].pose.x_m, std::cos(before[i].pose.theta_rad), 1e-12);
    EXPECT_NEAR(after[i].pose.y_m - before[i].pose.y_m, std::sin(before[i].pose.theta_rad), 1e-12);
    EXPECT_NEAR(map::NormalizeAngle(after[i].pose.theta_rad - before[i].pose.theta_rad), 0.25,
                1e-12);
  }
}

TEST(MonteCarloLocalizer, MotionNoiseHasTheConfiguredCovariance) {
  // From a point prior, one zero increment spreads the particles by σ_m:
  // the sample covariance of 2000 particles is diag(0.01, 0.01) within 5
  // standard errors (0.01·sqrt(2/2000) each).
  MclOptions options = MclOptions::Paper();
  MonteCarloLocalizer filter = MakeFilter(MakeModel(), options);
  ASSERT_TRUE(filter.InitializeGaussian({100, 0, 0}, Eigen::Matrix3d::Zero()).ok());
  absl::StatusOr<MclUpdateStats> stats = filter.Predict({0, 0, 0});
  ASSERT_TRUE(stats.ok());
  const Eigen::Matrix3d& cov = stats->estimate.covariance;
  const double se = 0.01 * std::sqrt(2.0 / 2000);
  EXPECT_NEAR(cov(0, 0), 0.01, 5 * se);
  EXPECT_NEAR(cov(1, 1), 0.01, 5 * se);
  EXPECT_NEAR(cov(0, 1), 0.0, 5 * 0.01 / std::sqrt(2000.0));
  EXPECT_EQ(cov(2, 2), 0.0);
}

TEST(MonteCarloLocalizer, GaussianInitialisationDrawsTheGivenMeanAndCovariance) {
  MclOptions options = MclOptions::Paper();
  options.estimate_heading = true;
  MonteCarloLocalizer filter = MakeFilter(MakeModel(), options);
  Eigen::Matrix3d cov;
  cov << 4.0, 1.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 0.01;
  ASSERT_TRUE(filter.InitializeGaussian({50, 20, 1.0}, cov).ok());
  const MclEstimate estimate = filter.Estimate();
  // Standard errors with n = 2000: mean sqrt(σ²/n), variance σ²·sqrt(2/n).
  EXPECT_NEAR(estimate.pose.x_m, 50.0, 5 * std::sqrt(4.0 / 2000));
  EXPECT_NEAR(estimate.pose.y_m, 20.0, 5 * std::sqrt(2.0 / 2000));
  EXPECT_NEAR(estimate.pose.theta_rad, 1.0, 5 * std::sqrt(0.01 / 2000));
  EXPECT_NEAR(estimate.covariance(0, 0), 4.0, 5 * 4.0 * std::sqrt(2.0 / 2000));
  EXPECT_NEAR(estimate.covariance(1, 1), 2.0, 5 * 2.0 * std::sqrt(2.0 / 2000));
  EXPECT_NEAR(estimate.covariance(0, 1), 1.0, 5 * std::sqrt((4.0 * 2.0 + 1.0) / 2000));
  EXPECT_NEAR(estimate.covariance(2, 2), 0.01, 5 * 0.01 * std::sqrt(2.0 / 2000));
  EXPECT_TRUE(estimate.converged);  // sqrt(4 + 2) ≤ 5 m
}

TEST(MonteCarloLocalizer, GaussianInitialisationRejectsABadCovariance) {
  MonteCarloLocalizer filter = MakeFilter(MakeModel(), MclOptions::Paper());
  Eigen::Matrix3d cov = Eigen::Matrix3d::Identity();
  cov(0, 0) = -1.0;
  EXPECT_EQ(filter.InitializeGaussian({0, 0, 0}, cov).code(), absl::StatusCode::kInvalidArgument);
  cov = Eigen::Matrix3d::Identity();
  cov(0, 1) = 0.5;  // not symmetric
  EXPECT_EQ(filter.InitializeGaussian({0, 0, 0}, cov).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(filter.InitializeGaussian({std::nan(""), 0, 0}, Eigen::Matrix3d::Identity()).code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(MonteCarloLocalizer, MalformedInputIsInvalidAndLeavesTheFilterUnchanged) {
  MonteCarloLocalizer filter = MakeFilter(MakeModel(), MclOptions::Paper());
  const std::vector<Particle> before = filter.Particles();
  const auto unchanged = [&] {
    const std::vector<Particle> now = filter.Particles();
    for (size_t i = 0; i < now.size(); ++i) {
      if (now[i].pose.x_m != before[i].pose.x_m || now[i].pose.y_m != before[i].pose.y_m ||
          now[i].weight != before[i].weight) {
        return false;
      }
    }
    return now.size() == before.size();
  };
  // Wrong dimension.
  EXPECT_EQ(filter.Correct(Eigen::VectorXf::Zero(kDim + 1)).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(filter.Update({1, 0, 0}, Eigen::VectorXf::Zero(kDim - 1)).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(unchanged());
  // NaN in the observation.
  Eigen::VectorXf z = Eigen::VectorXf::Zero(kDim);
  z[5] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(filter.Correct(z).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(filter.Update({1, 0, 0}, z).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(unchanged());
  // NaN in the odometry.
  EXPECT_EQ(filter.Predict({std::nan(""), 0, 0}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(filter.Update({0, 0, std::nan("")}, Eigen::VectorXf::Zero(kDim)).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(unchanged());
}

TEST(MonteCarloLocalizer, IsDeterministicForASeed) {
  const std::shared_ptr<const RouteObservationModel> model = MakeModel();
  const Drive drive = MakeDrive(model->map(), 0.0, 60.0, 2.0, 0.01, 3);
  for (const MclMode mode : {MclMode::kClassical, MclMode::kDiffusion}) {
    MclOptions options = MclOptions::Paper();
    options.mode = mode;
    options.seed = 17;
    MonteCarloLocalizer a = MakeFilter(model, options);
    MonteCarloLocalizer b = MakeFilter(model, options);
    options.seed = 18;
    MonteCarloLocalizer c = MakeFilter(model, options);
    for (size_t k = 0; k < drive.poses.size(); ++k) {
      ASSERT_TRUE(a.Update(drive.odometry[k], drive.observations[k]).ok());
      ASSERT_TRUE(b.Update(drive.odometry[k], drive.observations[k]).ok());
      ASSERT_TRUE(c.Update(drive.odometry[k], drive.observations[k]).ok());
    }
    const std::vector<Particle> pa = a.Particles();
    const std::vector<Particle> pb = b.Particles();
    const std::vector<Particle> pc = c.Particles();
    ASSERT_EQ(pa.size(), pb.size());
    int differing = 0;
    for (size_t i = 0; i < pa.size(); ++i) {
      EXPECT_EQ(pa[i].pose.x_m, pb[i].pose.x_m);
      EXPECT_EQ(pa[i].pose.y_m, pb[i].pose.y_m);
      EXPECT_EQ(pa[i].weight, pb[i].weight);
      differing += pa[i].pose.x_m != pc[i].pose.x_m;
    }
    EXPECT_GT(differing, 1000);
  }
}

TEST(MonteCarloLocalizer, ResamplesWhenTheEffectiveSampleSizeDropsBelowHalf) {
  const std::shared_ptr<const RouteObservationModel> model = MakeModel();
  MclOptions options = MclOptions::Paper();
  options.mode = MclMode::kClassical;
  MonteCarloLocalizer filter = MakeFilter(model, options);
  // A uniform start and an observation of one place: most weight on a few
  // particles.
  absl::StatusOr<MclUpdateStats> stats = filter.Correct(model->map().InterpolateAt(100.0));
  ASSERT_TRUE(stats.ok());
  EXPECT_LT(stats->effective_sample_size, 1000.0);
  EXPECT_TRUE(stats->resampled);
  for (const Particle& p : filter.Particles()) ASSERT_EQ(p.weight, 1.0 / 2000);
  // With no information (the same likelihood everywhere: σ_obs huge) the
  // weights stay uniform: N_eff = N, no resampling.
  options.likelihood.sigma_obs = 1e6;
  MonteCarloLocalizer flat = MakeFilter(model, options);
  stats = flat.Correct(model->map().InterpolateAt(100.0));
  ASSERT_TRUE(stats.ok());
  EXPECT_NEAR(stats->effective_sample_size, 2000.0, 1e-6);
  EXPECT_FALSE(stats->resampled);
}

// A resampling copies the heavy particles; without the regularisation the
// copies stay stacked on their ancestor (and the cloud can collapse onto a
// few of them), with it every particle holds a position of its own, and the
// cloud keeps its place.
TEST(MonteCarloLocalizer, RegularisationSpreadsTheCopiesOfAResampling) {
  const std::shared_ptr<const RouteObservationModel> model = MakeModel();
  MclOptions options;
  options.mode = MclMode::kClassical;
  const auto after_resampling = [&](const MclOptions& o) {
    MonteCarloLocalizer filter = MakeFilter(model, o);
    Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
    covariance(0, 0) = 15.0 * 15.0;
    covariance(1, 1) = 1.0;
    covariance(2, 2) = 0.01;
    EXPECT_TRUE(filter.InitializeGaussian({100.0, 0.0, 0.0}, covariance).ok());
    absl::StatusOr<MclUpdateStats> stats = filter.Correct(model->map().InterpolateAt(100.0));
    EXPECT_TRUE(stats.ok() && stats->resampled);
    return filter.Particles();
  };
  const auto distinct = [](const std::vector<Particle>& particles) {
    std::set<std::pair<double, double>> positions;
    for (const Particle& p : particles) positions.insert({p.pose.x_m, p.pose.y_m});
    return static_cast<int>(positions.size());
  };
  const auto mean_x = [](const std::vector<Particle>& particles) {
    double mean = 0.0;
    for (const Particle& p : particles) mean += p.pose.x_m / particles.size();
    return mean;
  };
  options.regularization_cell_m = 0.0;
  const std::vector<Particle> stacked = after_resampling(options);
  EXPECT_LT(distinct(stacked), 1000);
  options.regularization_cell_m = 20.0;
  const std::vector<Particle> spread = after_resampling(options);
  EXPECT_EQ(distinct(spread), 2000);
  EXPECT_NEAR(mean_x(spread), mean_x(stacked), 1.0);
}

// Global localisation on the three-leg route from a uniform start; the
// cross-track position is unobservable on a straight leg (ẑ depends on x only
// through its projection), so the filter is judged at the end of the drive,
// after both turns. 5 m is a quarter of the anchor spacing.
void ExpectGlobalLocalisation(MclMode mode) {
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(21);
  const Drive drive = MakeDrive(model->map(), 0.0, 550.0, 2.0, 0.01, 22);
  MclOptions options = MclOptions::Paper();
  options.mode = mode;
  options.seed = 5;
  MonteCarloLocalizer filter = MakeFilter(model, options);
  filter.InitializeGlobal(drive.poses[0].theta_rad);
  MclUpdateStats last;
  for (size_t k = 0; k < drive.poses.size(); ++k) {
    absl::StatusOr<MclUpdateStats> stats = filter.Update(drive.odometry[k], drive.observations[k]);
    ASSERT_TRUE(stats.ok()) << stats.status();
    last = *stats;
  }
  EXPECT_LT(PositionError(last.estimate, drive.poses.back()), 5.0);
  EXPECT_TRUE(last.estimate.converged);
  EXPECT_EQ(last.num_particles, 2000);
}

TEST(MonteCarloLocalizer, ClassicalConvergesFromAUniformStart) {
  ExpectGlobalLocalisation(MclMode::kClassical);
}

TEST(MonteCarloLocalizer, DiffusionConvergesFromAUniformStart) {
  ExpectGlobalLocalisation(MclMode::kDiffusion);
}

TEST(MonteCarloLocalizer, TracksPositionAndHeadingWhenTheHeadingIsEstimated) {
  // From a prior 2 m / 0.1 rad around the true start pose, with a heading per
  // particle; the mean is judged at the end of the drive (5 m as above,
  // 0.1 rad = the prior's spread).
  const std::shared_ptr<const RouteObservationModel> model = MakeModel(21);
  const Drive drive = MakeDrive(model->map(), 0.0, 550.0, 2.0, 0.01, 23);
  MclOptions options = MclOptions::Paper();
  options.estimate_heading = true;
  options.seed = 6;
  MonteCarloLocalizer filter = MakeFilter(model, options);
  const Eigen::Matrix3d prior = Eigen::Vector3d(4.0, 4.0, 0.01).asDiagonal();
  ASSERT_TRUE(filter.InitializeGaussian(drive.poses[0], prior).ok());
  MclUpdateStats last;
  for (size_t k = 0; k < drive.poses.size(); ++k) {
    absl::StatusOr<MclUpdateStats> stats = filter.Update(drive.odometry[k], drive.observations[k]);
    ASSERT_TRUE(stats.ok()) << stats.status();
    last = *stats;
  }
  EXPECT_LT(PositionError(last.estimate, drive.poses.back()), 5.0);
  EXPECT_LT(
      std::abs(map::NormalizeAngle(last.estimate.pose.theta_rad - drive.poses.back().theta_rad)),
      0.1);
  EXPECT_GT(last.estimate.covariance(2, 2), 0.0);
  // Not asserted: `converged`. The heading noise lets particles drift across
  // the last leg, which the observations cannot see (ẑ depends on x only
  // through its projection), so the spread is mostly across the leg (y).
  EXPECT_GT(last.estimate.covariance(1, 1), last.estimate.covariance(0, 0));
}

TEST(MonteCarloLocalizer, KldShrinksAConcentratedSetAndGrowsASpreadOne) {
  const std::shared_ptr<const RouteObservationModel> model = MakeModel();
  MclOptions options = MclOptions::Paper();
  options.kld_adaptive = true;
  options.resample_threshold = 1.0;  // resample at every observation
  MonteCarloLocalizer filter = MakeFilter(model, options);
  // σ = 0.1 m around one point: a handful of 0.5 m bins, Fox's n ≪ 500.
  ASSERT_TRUE(filter.InitializeGaussian({100, 0, 0}, 0.01 * Eigen::Matrix3d::Identity()).ok());
  absl::StatusOr<MclUpdateStats> stats = filter.Correct(model->map().InterpolateAt(100.0));
  ASSERT_TRUE(stats.ok());
  EXPECT_TRUE(stats->resampled);
  EXPECT_EQ(stats->num_particles, options.min_particles);
  EXPECT_EQ(filter.num_particles(), options.min_particles);
  // Spread uniformly over the 200 m × 150 m box and an uninformative
  // likelihood (σ_obs huge): nearly every particle has its own bin, k ≈ 2000
  // gives n ≈ 2·10⁴, clamped to the maximum.
  options.likelihood.sigma_obs = 1e6;
  MonteCarloLocalizer spread = MakeFilter(model, options);
  stats = spread.Correct(model->map().InterpolateAt(100.0));
  ASSERT_TRUE(stats.ok());
  EXPECT_EQ(stats->num_particles, options.max_particles);
}

TEST(MonteCarloLocalizer, InjectsRandomParticlesAfterAKidnapping) {
  // Tracking at s = 100 (tight prior, exact observations: w_avg ≈ 1) for 30
  // frames, then the robot is carried to s = 400 and w_avg ≈ 0. From
  // w_slow = w_fast = 0, after 30 frames w_slow ≈ 1 − 0.999³⁰ ≈ 0.030 and
  // w_fast ≈ 1 − 0.9³⁰ ≈ 0.958; w_fast then decays by 0.9 a frame and drops
  // below w_slow after ~33 frames, when injection starts.
  const std::shared_ptr<const RouteObservationModel> model = MakeModel();
  MclOptions options = MclOptions::Paper();
  options.mode = MclMode::kClassical;
  options.alpha_slow = 0.001;
  options.alpha_fast = 0.1;
  MonteCarloLocalizer filter = MakeFilter(model, options);
  ASSERT_TRUE(filter.InitializeGaussian({100, 0, 0}, Eigen::Matrix3d::Identity()).ok());
  int injected_before = 0;
  for (int k = 0; k < 30; ++k) {
    absl::StatusOr<MclUpdateStats> stats =
        filter.Update({0, 0, 0}, model->map().InterpolateAt(100.0));
    ASSERT_TRUE(stats.ok());
    injected_before += stats->num_injected;
  }
  EXPECT_EQ(injected_before, 0);
  int first_injection = -1;
  for (int k = 0; k < 60 && first_injection < 0; ++k) {
    absl::StatusOr<MclUpdateStats> stats =
        filter.Update({0, 0, 0}, model->map().InterpolateAt(400.0));
    ASSERT_TRUE(stats.ok());
    if (stats->num_injected > 0) first_injection = k;
  }
  EXPECT_GE(first_injection, 30);
  EXPECT_LE(first_injection, 40);
}

}  // namespace
}  // namespace flatvpr::mcl
