#include "core/sim/world.h"

#include <omp.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <set>

#include "gtest/gtest.h"

namespace flatvpr::sim {
namespace {

WorldOptions SmallOptions() {
  WorldOptions options;
  options.route_length_m = 600.0;
  options.num_sessions = 3;
  options.descriptor_dim = 32;
  options.num_sessions_with_gap = 1;
  options.gap_min_m = 100.0;
  options.gap_max_m = 150.0;
  return options;
}

const World& SmallWorld() {
  static const World* world = [] {
    absl::StatusOr<World> generated = GenerateWorld(SmallOptions());
    EXPECT_TRUE(generated.ok()) << generated.status();
    return new World(std::move(generated).value());
  }();
  return *world;
}

double Cosine(const DescriptorMatrix& a, int i, const DescriptorMatrix& b, int j) {
  return a.row(i).dot(b.row(j)) / (a.row(i).norm() * b.row(j).norm());
}

bool BitIdentical(const World& a, const World& b) {
  if (a.sessions.size() != b.sessions.size()) return false;
  for (size_t k = 0; k < a.sessions.size(); ++k) {
    const Session& x = a.sessions[k];
    const Session& y = b.sessions[k];
    if (x.name != y.name || x.timestamps_s != y.timestamps_s || x.num_frames() != y.num_frames() ||
        x.descriptors.rows() != y.descriptors.rows() ||
        x.descriptors.cols() != y.descriptors.cols()) {
      return false;
    }
    if (std::memcmp(x.descriptors.data(), y.descriptors.data(),
                    sizeof(float) * x.descriptors.size()) != 0) {
      return false;
    }
    for (int f = 0; f < x.num_frames(); ++f) {
      if (std::memcmp(&x.poses[f], &y.poses[f], sizeof(Pose2)) != 0 ||
          std::memcmp(&x.odometry[f], &y.odometry[f], sizeof(Pose2)) != 0) {
        return false;
      }
    }
  }
  return a.season_labels == b.season_labels;
}

Pose2 Compose(const Pose2& a, const Pose2& delta) {
  const double c = std::cos(a.theta_rad), s = std::sin(a.theta_rad);
  return {a.x_m + c * delta.x_m - s * delta.y_m, a.y_m + s * delta.x_m + c * delta.y_m,
          a.theta_rad + delta.theta_rad};
}

TEST(GenerateWorld, SameOptionsGiveBitIdenticalWorlds) {
  absl::StatusOr<World> again = GenerateWorld(SmallOptions());
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_TRUE(BitIdentical(SmallWorld(), *again));
}

TEST(GenerateWorld, OutputDoesNotDependOnThreadCount) {
  const int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  absl::StatusOr<World> single = GenerateWorld(SmallOptions());
  omp_set_num_threads(std::max(2, threads));
  absl::StatusOr<World> multi = GenerateWorld(SmallOptions());
  omp_set_num_threads(threads);
  ASSERT_TRUE(single.ok() && multi.ok());
  EXPECT_TRUE(BitIdentical(*single, *multi));
}

TEST(GenerateWorld, DifferentSeedGivesDifferentWorld) {
  WorldOptions options = SmallOptions();
  options.seed += 1;
  absl::StatusOr<World> other = GenerateWorld(options);
  ASSERT_TRUE(other.ok()) << other.status();
  EXPECT_FALSE(BitIdentical(SmallWorld(), *other));
  EXPECT_NE(SmallWorld().sessions[0].descriptors(0, 0), other->sessions[0].descriptors(0, 0));
}

TEST(GenerateWorld, SessionsHaveConsistentShapes) {
  const World& world = SmallWorld();
  ASSERT_EQ(world.sessions.size(), 3u);
  ASSERT_EQ(world.season_labels.size(), 3u);
  ASSERT_EQ(world.info.size(), 3u);
  EXPECT_NEAR(world.route.length_m(), 600.0, 1e-9);
  std::set<std::string> names;
  for (size_t k = 0; k < world.sessions.size(); ++k) {
    const Session& session = world.sessions[k];
    const int n = session.num_frames();
    EXPECT_GT(n, 300);
    EXPECT_EQ(session.timestamps_s.size(), static_cast<size_t>(n));
    EXPECT_EQ(session.odometry.size(), static_cast<size_t>(n));
    EXPECT_EQ(session.descriptors.rows(), n);
    EXPECT_EQ(session.descriptor_dim(), 32);
    EXPECT_EQ(world.info[k].route_s_m.size(), static_cast<size_t>(n));
    EXPECT_EQ(session.odometry[0].x_m, 0.0);
    EXPECT_EQ(session.odometry[0].y_m, 0.0);
    EXPECT_EQ(session.odometry[0].theta_rad, 0.0);
    for (int f = 1; f < n; ++f) ASSERT_GT(session.timestamps_s[f], session.timestamps_s[f - 1]);
    names.insert(session.name);
  }
  EXPECT_EQ(names.size(), 3u);
}

TEST(GenerateWorld, DescriptorRowsAreUnitNormAndFinite) {
  for (const Session& session : SmallWorld().sessions) {
    ASSERT_TRUE(session.descriptors.allFinite());
    for (int f = 0; f < session.num_frames(); ++f) {
      ASSERT_NEAR(session.descriptors.row(f).norm(), 1.0f, 1e-5f) << session.name << " frame " << f;
    }
  }
}

TEST(GenerateWorld, FrameSpacingStaysWithinBounds) {
  const World& world = SmallWorld();
  const WorldOptions& options = world.options;
  const double lo = options.frame_spacing_mean_m - options.frame_spacing_variation_m;
  const double hi = options.frame_spacing_mean_m + options.frame_spacing_variation_m;
  for (size_t k = 0; k < world.sessions.size(); ++k) {
    const SessionInfo& info = world.info[k];
    const Session& session = world.sessions[k];
    for (int f = 1; f < session.num_frames(); ++f) {
      const double ds = info.route_s_m[f] - info.route_s_m[f - 1];
      const bool jumps_gap = info.gap_start_m >= 0.0 && info.route_s_m[f - 1] < info.gap_start_m &&
                             info.route_s_m[f] >= info.gap_end_m;
      if (jumps_gap) continue;
      ASSERT_GE(ds, lo - 1e-9) << session.name << " frame " << f;
      ASSERT_LE(ds, hi + 1e-9) << session.name << " frame " << f;
      // The driven spacing differs from the route spacing only through the
      // lateral offset on turns (|offset| <= 2 m on a 12 m radius).
      const double step = std::hypot(session.poses[f].x_m - session.poses[f - 1].x_m,
                                     session.poses[f].y_m - session.poses[f - 1].y_m);
      ASSERT_GT(step, 0.5 * lo) << session.name << " frame " << f;
      ASSERT_LT(step, 1.5 * hi) << session.name << " frame " << f;
    }
  }
}

TEST(GenerateWorld, PosesStayWithinTheLateralOffsetOfTheRoute) {
  const World& world = SmallWorld();
  const double max_offset_m =
      world.options.lateral_offset_mean_max_m + world.options.lateral_offset_variation_m;
  for (const Session& session : world.sessions) {
    for (int f = 0; f < session.num_frames(); f += 7) {
      double nearest = std::numeric_limits<double>::infinity();
      for (const Pose2& p : world.route.points) {
        nearest = std::min(nearest,
                           std::hypot(p.x_m - session.poses[f].x_m, p.y_m - session.poses[f].y_m));
      }
      ASSERT_LE(nearest, max_offset_m + 0.05) << session.name << " frame " << f;
    }
  }
}

TEST(GenerateWorld, GapSessionsSkipTheirStretchAndSessionZeroDoesNot) {
  const World& world = SmallWorld();
  int with_gap = 0;
  EXPECT_LT(world.info[0].gap_start_m, 0.0);
  for (size_t k = 0; k < world.sessions.size(); ++k) {
    const SessionInfo& info = world.info[k];
    if (info.gap_start_m < 0.0) continue;
    ++with_gap;
    EXPECT_GE(info.gap_end_m - info.gap_start_m, 100.0);
    EXPECT_LE(info.gap_end_m - info.gap_start_m, 150.0);
    for (const double s : info.route_s_m) {
      EXPECT_FALSE(s >= info.gap_start_m && s < info.gap_end_m) << "frame inside the gap at " << s;
    }
  }
  EXPECT_EQ(with_gap, 1);
}

TEST(GenerateWorld, ConsecutiveFramesAreMuchMoreSimilarThanFramesFarApart) {
  const World& world = SmallWorld();
  const Session& session = world.sessions[0];
  const SessionInfo& info = world.info[0];
  double consecutive = 0.0, far = 0.0;
  int consecutive_count = 0, far_count = 0;
  for (int f = 1; f < session.num_frames(); ++f) {
    consecutive += Cosine(session.descriptors, f - 1, session.descriptors, f);
    ++consecutive_count;
  }
  for (int f = 0; f < session.num_frames(); ++f) {
    for (int g = f + 1; g < session.num_frames(); ++g) {
      if (info.route_s_m[g] - info.route_s_m[f] < 200.0) continue;
      const double distance = std::hypot(session.poses[g].x_m - session.poses[f].x_m,
                                         session.poses[g].y_m - session.poses[f].y_m);
      if (distance > 100.0) {
        far += Cosine(session.descriptors, f, session.descriptors, g);
        ++far_count;
      }
      break;  // the first frame 200 m further on
    }
  }
  ASSERT_GT(far_count, 50);
  consecutive /= consecutive_count;
  far /= far_count;
  EXPECT_GT(consecutive, 0.9);
  EXPECT_GT(consecutive - far, 0.3) << "consecutive " << consecutive << " far " << far;
}

TEST(GenerateWorld, SamePlaceAcrossSeasonsIsMoreSimilarThanOtherPlaces) {
  const World& world = SmallWorld();
  const Session& db = world.sessions[0];
  for (size_t k = 1; k < world.sessions.size(); ++k) {
    const Session& query = world.sessions[k];
    double same = 0.0, other = 0.0;
    int count = 0;
    for (int q = 0; q < query.num_frames(); q += 5) {
      int nearest = 0, far = -1;
      double nearest_m = std::numeric_limits<double>::infinity();
      for (int f = 0; f < db.num_frames(); ++f) {
        const double d =
            std::hypot(db.poses[f].x_m - query.poses[q].x_m, db.poses[f].y_m - query.poses[q].y_m);
        if (d < nearest_m) {
          nearest_m = d;
          nearest = f;
        }
        if (far < 0 && d > 150.0) far = f;
      }
      if (far < 0) continue;
      same += Cosine(query.descriptors, q, db.descriptors, nearest);
      other += Cosine(query.descriptors, q, db.descriptors, far);
      ++count;
    }
    ASSERT_GT(count, 20);
    EXPECT_GT(same / count, other / count + 0.1)
        << world.season_labels[k] << ": same " << same / count << " other " << other / count;
  }
}

TEST(GenerateWorld, OdometryIsAccurateOverShortStretchesButDrifts) {
  const World& world = SmallWorld();
  double short_error_sum = 0.0;
  int windows = 0;
  double final_error_sum = 0.0;
  for (const Session& session : world.sessions) {
    // 20-frame windows (~20 m).
    for (int start = 0; start + 20 < session.num_frames(); start += 20) {
      Pose2 estimate = session.poses[start];
      for (int f = start + 1; f <= start + 20; ++f)
        estimate = Compose(estimate, session.odometry[f]);
      short_error_sum += std::hypot(estimate.x_m - session.poses[start + 20].x_m,
                                    estimate.y_m - session.poses[start + 20].y_m);
      ++windows;
    }
    Pose2 estimate = session.poses[0];
    for (int f = 1; f < session.num_frames(); ++f)
      estimate = Compose(estimate, session.odometry[f]);
    final_error_sum += std::hypot(estimate.x_m - session.poses.back().x_m,
                                  estimate.y_m - session.poses.back().y_m);
  }
  // Expected over 20 m: heading random walk 0.5 deg/sqrt(m) -> ~0.25 m.
  EXPECT_LT(short_error_sum / windows, 0.6);
  // Over ~600 m the heading error reaches ~12 deg: tens of metres.
  EXPECT_GT(final_error_sum / world.sessions.size(), 5.0);
}

TEST(GenerateWorld, DefaultRouteHasTheRequestedLengthAndLoopClosures) {
  WorldOptions options;
  options.num_sessions = 1;
  options.num_sessions_with_gap = 0;
  options.descriptor_dim = 8;
  absl::StatusOr<World> world = GenerateWorld(options);
  ASSERT_TRUE(world.ok()) << world.status();
  EXPECT_NEAR(world->route.length_m(), 5000.0, 1e-9);
  EXPECT_GT(world->revisited_fraction, 0.05);
  EXPECT_LT(world->revisited_fraction, 0.5);
  EXPECT_GT(world->landmarks.size(), 400u);
}

TEST(GenerateWorld, SeasonLabelsFollowTheSessionDates) {
  WorldOptions options = SmallOptions();
  options.num_sessions = 11;
  options.descriptor_dim = 8;
  options.route_length_m = 100.0;
  options.num_sessions_with_gap = 0;
  absl::StatusOr<World> world = GenerateWorld(options);
  ASSERT_TRUE(world.ok()) << world.status();
  ASSERT_EQ(world->season_labels.size(), 11u);
  EXPECT_EQ(world->season_labels.front(), "2012-01-08 winter");
  EXPECT_EQ(world->sessions.front().name, "2012-01-08");
  EXPECT_EQ(world->season_labels.back(), "2013-04-02 spring");
  for (size_t k = 0; k < world->info.size(); ++k) {
    const SessionInfo& info = world->info[k];
    if (info.season == "winter") {
      EXPECT_GE(info.snow, options.snow_min) << world->season_labels[k];
      EXPECT_EQ(info.foliage, 0.0) << world->season_labels[k];
    }
    if (info.season == "summer") {
      EXPECT_EQ(info.snow, 0.0);
      EXPECT_EQ(info.foliage, 1.0) << world->season_labels[k];
    }
  }
}

TEST(WorldOptions, ValidateRejectsOutOfRangeFields) {
  EXPECT_TRUE(WorldOptions{}.Validate().ok());
  std::vector<WorldOptions> bad(8);
  bad[0].route_length_m = 0.0;
  bad[1].num_sessions = 0;
  bad[2].descriptor_dim = 1;
  bad[3].frame_spacing_variation_m = 1.0;  // spacing could reach 0
  bad[4].num_sessions_with_gap = 11;       // session 0 never skips
  bad[5].gap_max_m = 3000.0;               // more than half the route
  bad[6].building_probability = 0.8;       // probabilities sum above 1
  bad[7].turn_radius_m = 70.0;             // wider than half a block
  for (size_t k = 0; k < bad.size(); ++k) {
    EXPECT_EQ(bad[k].Validate().code(), absl::StatusCode::kInvalidArgument) << "case " << k;
  }
  EXPECT_EQ(GenerateWorld(bad[0]).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::sim
