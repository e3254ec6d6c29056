#include "core/nav/landmark_layer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <vector>

#include "core/sim/world.h"

namespace flatvpr::nav {
namespace {

Pole PoleAt(double x, double y) { return {x, y, 1.0, 0.0}; }

TEST(PoleConfidence, FallsWithDistanceAndLeavesTheFieldOfView) {
  const LandmarkLayerOptions options;
  const SeasonConditions clear{0.0, 0.0, options.light_reference};
  const Pole pole = PoleAt(10.0, 0.0);
  // Facing the pole from 2, 8 and 16 m: exp(−d²/(2·8²)).
  for (const double d : {2.0, 8.0, 16.0}) {
    EXPECT_NEAR(PoleConfidence(pole, {10.0 - d, 0.0, 0.0}, clear, options),
                std::exp(-d * d / (2.0 * 64.0)), 1e-12)
        << d;
  }
  // At 40° off the heading full weight, at 60° less, at 70° and behind none.
  const auto at_bearing = [&](double deg) {
    const double rad = deg * std::numbers::pi / 180.0;
    return PoleConfidence(pole, {10.0 - 4.0 * std::cos(rad), -4.0 * std::sin(rad), 0.0}, clear,
                          options);
  };
  EXPECT_NEAR(at_bearing(40.0), std::exp(-16.0 / 128.0), 1e-12);
  EXPECT_GT(at_bearing(60.0), 0.0);
  EXPECT_LT(at_bearing(60.0), at_bearing(40.0));
  EXPECT_EQ(at_bearing(70.0), 0.0);
  EXPECT_EQ(PoleConfidence(pole, {12.0, 0.0, 0.0}, clear, options), 0.0);  // passed it
}

TEST(PoleConfidence, SnowFoliageAndLightLowerIt) {
  const LandmarkLayerOptions options;
  Pole pole = PoleAt(5.0, 0.0);
  pole.detectability = 0.9;
  pole.foliage_cover = 0.6;
  const Pose2 camera{0.0, 0.0, 0.0};
  const double clear = PoleConfidence(pole, camera, {0.0, 0.0, options.light_reference}, options);
  EXPECT_NEAR(clear, 0.9 * std::exp(-25.0 / 128.0), 1e-12);
  EXPECT_NEAR(PoleConfidence(pole, camera, {1.0, 0.0, options.light_reference}, options),
              clear * (1.0 - options.snow_loss), 1e-12);
  EXPECT_NEAR(PoleConfidence(pole, camera, {0.0, 1.0, options.light_reference}, options),
              clear * (1.0 - options.foliage_loss * 0.6), 1e-12);
  EXPECT_NEAR(PoleConfidence(pole, camera, {0.0, 0.0, 0.5}, options),
              clear * (1.0 - options.light_loss * 0.3), 1e-12);
}

// A centreline every 0.25 m through `corners` (straight legs).
sim::RouteCentreline Centreline(const std::vector<std::pair<double, double>>& corners) {
  sim::RouteCentreline route;
  for (size_t c = 0; c + 1 < corners.size(); ++c) {
    const double dx = corners[c + 1].first - corners[c].first;
    const double dy = corners[c + 1].second - corners[c].second;
    const double length = std::hypot(dx, dy);
    const double theta = std::atan2(dy, dx);
    for (double t = 0.0; t < length; t += 0.25) {
      const double s = route.s_m.empty() ? 0.0 : route.s_m.back() + 0.25;
      route.points.push_back(
          {corners[c].first + dx * t / length, corners[c].second + dy * t / length, theta});
      route.s_m.push_back(s);
    }
  }
  return route;
}

TEST(PlacePoles, PlacesPolesAtTheRoadsideAtTheSpacing) {
  const LandmarkLayerOptions options;
  absl::StatusOr<std::vector<Pole>> poles = PlacePoles(Centreline({{0, 0}, {3000, 0}}), options);
  ASSERT_TRUE(poles.ok()) << poles.status();
  // 3 km at 30–90 m: 3000 / 60 ≈ 50 poles.
  EXPECT_GE(poles->size(), 34u);
  EXPECT_LE(poles->size(), 100u);
  for (size_t l = 0; l < poles->size(); ++l) {
    const Pole& pole = (*poles)[l];
    EXPECT_GE(std::abs(pole.y_m), options.pole_offset_min_m - 1e-9);
    EXPECT_LE(std::abs(pole.y_m), options.pole_offset_max_m + 1e-9);
    EXPECT_GE(pole.detectability, options.detectability_min);
    EXPECT_LE(pole.detectability, 1.0);
    EXPECT_GE(pole.foliage_cover, 0.0);
    EXPECT_LT(pole.foliage_cover, 1.0);
    if (l > 0) {
      const double gap = pole.x_m - (*poles)[l - 1].x_m;
      EXPECT_GE(gap, options.pole_spacing_min_m - 0.25);
      EXPECT_LE(gap, options.pole_spacing_max_m + 0.25);
    }
  }
  absl::StatusOr<std::vector<Pole>> again = PlacePoles(Centreline({{0, 0}, {3000, 0}}), options);
  ASSERT_TRUE(again.ok());
  ASSERT_EQ(again->size(), poles->size());
  EXPECT_EQ(again->back().x_m, poles->back().x_m);
}

TEST(PlacePoles, AStreetDrivenTwiceGetsItsPolesOnce) {
  const LandmarkLayerOptions options;
  absl::StatusOr<std::vector<Pole>> once = PlacePoles(Centreline({{0, 0}, {1500, 0}}), options);
  // Out along y = 0 and back along y = 1.
  absl::StatusOr<std::vector<Pole>> twice =
      PlacePoles(Centreline({{0, 0}, {1500, 0}, {1500, 1}, {0, 1}}), options);
  ASSERT_TRUE(once.ok() && twice.ok());
  EXPECT_LE(twice->size(), once->size() + 8);  // the way back adds few
  for (size_t a = 0; a < twice->size(); ++a) {
    for (size_t b = a + 1; b < twice->size(); ++b) {
      EXPECT_GE(std::hypot((*twice)[a].x_m - (*twice)[b].x_m, (*twice)[a].y_m - (*twice)[b].y_m),
                0.5 * options.pole_spacing_min_m);
    }
  }
  LandmarkLayerOptions bad;
  bad.pole_spacing_min_m = 0.0;
  EXPECT_EQ(PlacePoles(Centreline({{0, 0}, {100, 0}}), bad).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(DetectPoles, MatchesTheConfidenceOfEveryFrameAndPole) {
  // A straight drive along x past poles 3 m and 9 m to its side.
  std::vector<Pose2> poses;
  for (int f = 0; f <= 60; ++f) poses.push_back({static_cast<double>(f), 0.0, 0.0});
  std::vector<Pole> poles = {PoleAt(20.0, 3.0), PoleAt(40.0, -9.0), PoleAt(500.0, 0.0)};
  poles[1].detectability = 0.8;
  const LandmarkLayerOptions options;
  const SeasonConditions conditions{0.3, 0.5, 0.3};
  absl::StatusOr<SessionDetections> detections = DetectPoles(poses, poles, conditions, options);
  ASSERT_TRUE(detections.ok()) << detections.status();
  ASSERT_EQ(detections->num_frames(), 61);
  int kept = 0;
  for (int f = 0; f <= 60; ++f) {
    for (int l = 0; l < 3; ++l) {
      const double c = PoleConfidence(poles[l], poses[f], conditions, options);
      const double expected = c >= options.min_confidence ? c : 0.0;
      EXPECT_NEAR(detections->Confidence(f, l), expected, 1e-6) << f << " " << l;
      kept += expected > 0.0;
    }
  }
  EXPECT_EQ(kept, static_cast<int>(detections->detections.size()));
  EXPECT_GT(kept, 10);
}

TEST(DetectPoles, RejectsBadInput) {
  const std::vector<Pose2> poses = {{0.0, 0.0, 0.0}, {1.0, 0.0, 0.0}};
  const std::vector<Pole> poles = {PoleAt(5.0, 1.0)};
  EXPECT_EQ(DetectPoles(poses, poles, {1.5, 0.0, 0.2}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(DetectPoles({{NAN, 0.0, 0.0}}, poles, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
  LandmarkLayerOptions bad;
  bad.fov_full_deg = 80.0;
  EXPECT_EQ(DetectPoles(poses, poles, {}, bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = {};
  bad.range_sigma_m = 0.0;
  EXPECT_EQ(DetectPoles(poses, poles, {}, bad).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::nav
