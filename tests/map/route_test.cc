#include "core/map/route.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <random>
#include <vector>

namespace flatvpr::map {
namespace {

constexpr double kPi = std::numbers::pi;

// The boundary of a 100 m square, counter-clockwise from the origin, a vertex
// every metre (so each side has 99 collinear interior vertices).
std::vector<Pose2> SquarePoses() {
  std::vector<Pose2> poses;
  const double corners[5][2] = {{0, 0}, {100, 0}, {100, 100}, {0, 100}, {0, 0}};
  for (int side = 0; side < 4; ++side) {
    const double heading = side * kPi / 2.0;
    for (int k = 0; k < 100; ++k) {
      const double t = k / 100.0;
      poses.push_back({(1 - t) * corners[side][0] + t * corners[side + 1][0],
                       (1 - t) * corners[side][1] + t * corners[side + 1][1], heading});
    }
  }
  poses.push_back({0, 0, 3 * kPi / 2.0});
  return poses;
}

TEST(NormalizeAngle, WrapsIntoHalfOpenInterval) {
  EXPECT_DOUBLE_EQ(NormalizeAngle(0.0), 0.0);
  EXPECT_DOUBLE_EQ(NormalizeAngle(kPi), kPi);
  EXPECT_DOUBLE_EQ(NormalizeAngle(-kPi), kPi);
  EXPECT_NEAR(NormalizeAngle(3 * kPi / 2), -kPi / 2, 1e-12);
  EXPECT_NEAR(NormalizeAngle(-5 * kPi / 2), -kPi / 2, 1e-12);
  EXPECT_NEAR(NormalizeAngle(7.0), 7.0 - 2 * kPi, 1e-12);
}

TEST(ArcLengths, AccumulatesPlanarDistanceFromZero) {
  const std::vector<Pose2> poses = {{0, 0, 0}, {3, 4, 1.0}, {3, 4, 2.0}, {3, 10, 0}};
  const std::vector<double> s = ArcLengths(poses);
  ASSERT_EQ(s.size(), 4u);
  EXPECT_DOUBLE_EQ(s[0], 0.0);
  EXPECT_DOUBLE_EQ(s[1], 5.0);
  EXPECT_DOUBLE_EQ(s[2], 5.0);
  EXPECT_DOUBLE_EQ(s[3], 11.0);
  EXPECT_TRUE(ArcLengths({}).empty());
}

TEST(Route, PoseAtArcLengthInterpolatesLinearlyAndClamps) {
  absl::StatusOr<Route> route = Route::Create({{0, 0, 0}, {10, 0, 0}, {10, 20, kPi / 2}});
  ASSERT_TRUE(route.ok()) << route.status();
  EXPECT_DOUBLE_EQ(route->total_length_m(), 30.0);
  Pose2 p = route->PoseAtArcLength(4.0);
  EXPECT_DOUBLE_EQ(p.x_m, 4.0);
  EXPECT_DOUBLE_EQ(p.y_m, 0.0);
  p = route->PoseAtArcLength(15.0);
  EXPECT_DOUBLE_EQ(p.x_m, 10.0);
  EXPECT_DOUBLE_EQ(p.y_m, 5.0);
  EXPECT_DOUBLE_EQ(p.theta_rad, kPi / 8);
  p = route->PoseAtArcLength(10.0);  // a vertex exactly
  EXPECT_DOUBLE_EQ(p.x_m, 10.0);
  EXPECT_DOUBLE_EQ(p.y_m, 0.0);
  p = route->PoseAtArcLength(-5.0);
  EXPECT_DOUBLE_EQ(p.x_m, 0.0);
  p = route->PoseAtArcLength(100.0);
  EXPECT_DOUBLE_EQ(p.x_m, 10.0);
  EXPECT_DOUBLE_EQ(p.y_m, 20.0);
  EXPECT_DOUBLE_EQ(p.theta_rad, kPi / 2);
}

TEST(Route, HeadingInterpolatesTheShortWayAcrossPi) {
  // From +170° to −170°: the short way passes through 180°, not through 0°.
  const double a = 170.0 * kPi / 180.0;
  absl::StatusOr<Route> route = Route::Create({{0, 0, a}, {10, 0, -a}});
  ASSERT_TRUE(route.ok());
  EXPECT_NEAR(route->PoseAtArcLength(5.0).theta_rad, kPi, 1e-12);
  EXPECT_NEAR(route->PoseAtArcLength(2.5).theta_rad, 175.0 * kPi / 180.0, 1e-12);
  EXPECT_NEAR(route->PoseAtArcLength(7.5).theta_rad, -175.0 * kPi / 180.0, 1e-12);
}

TEST(Route, StationaryVerticesDoNotBreakInterpolation) {
  absl::StatusOr<Route> route = Route::Create({{0, 0, 0}, {5, 0, 0}, {5, 0, 0}, {10, 0, 0}});
  ASSERT_TRUE(route.ok());
  EXPECT_DOUBLE_EQ(route->PoseAtArcLength(5.0).x_m, 5.0);
  EXPECT_DOUBLE_EQ(route->PoseAtArcLength(7.0).x_m, 7.0);
  EXPECT_DOUBLE_EQ(route->PoseAtArcLength(3.0).x_m, 3.0);
}

TEST(Route, CreateRejectsInvalidInput) {
  EXPECT_EQ(Route::Create({{0, 0, 0}}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(Route::Create({{0, 0, 0}, {NAN, 0, 0}}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(Route::Create({{0, 0, 0}, {1, 0, INFINITY}}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(Route::Create({{0, 0, 0}, {1, 0, 0}}, {0.0}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(Route::Create({{0, 0, 0}, {1, 0, 0}, {2, 0, 0}}, {0.0, 2.0, 1.0}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(Route::Create({{0, 0, 0}, {1, 0, 0}}, {0.0, NAN}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(Route::Create({{0, 0, 0}, {1, 0, 0}, {1, 0, 0}}, {0.0, 1.0, 1.0}).ok());
}

TEST(Route, SimplificationKeepsSquareCornersAndDropsCollinearVertices) {
  absl::StatusOr<Route> route = Route::Create(SquarePoses());
  ASSERT_TRUE(route.ok());
  ASSERT_EQ(route->num_vertices(), 401);
  absl::StatusOr<Route> simple = route->SimplifiedPolyline(0.5);
  ASSERT_TRUE(simple.ok()) << simple.status();
  ASSERT_EQ(simple->num_vertices(), 5);
  const double expected_xy[5][2] = {{0, 0}, {100, 0}, {100, 100}, {0, 100}, {0, 0}};
  for (int i = 0; i < 5; ++i) {
    EXPECT_NEAR(simple->vertices()[i].x_m, expected_xy[i][0], 1e-9) << i;
    EXPECT_NEAR(simple->vertices()[i].y_m, expected_xy[i][1], 1e-9) << i;
    EXPECT_NEAR(simple->arc_lengths_m()[i], 100.0 * i, 1e-9) << i;
  }
}

TEST(Route, SimplifiedRouteStaysWithinToleranceAtEveryArcLength) {
  // A wiggly route with uneven frame spacing.
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> step(0.5, 1.5);
  std::vector<Pose2> poses;
  double x = 0.0;
  for (int i = 0; i < 2000; ++i) {
    poses.push_back({x, 20.0 * std::sin(x / 40.0) + 3.0 * std::sin(x / 7.0), 0.0});
    x += step(rng);
  }
  absl::StatusOr<Route> route = Route::Create(poses);
  ASSERT_TRUE(route.ok());
  for (double tolerance_m : {0.1, 0.5, 2.0}) {
    absl::StatusOr<Route> simple = route->SimplifiedPolyline(tolerance_m);
    ASSERT_TRUE(simple.ok());
    EXPECT_LT(simple->num_vertices(), route->num_vertices());
    EXPECT_DOUBLE_EQ(simple->end_arc_length_m(), route->end_arc_length_m());
    double worst_m = 0.0;
    for (double s = 0.0; s <= route->total_length_m(); s += 0.05) {
      const Pose2 a = route->PoseAtArcLength(s);
      const Pose2 b = simple->PoseAtArcLength(s);
      worst_m = std::max(worst_m, std::hypot(a.x_m - b.x_m, a.y_m - b.y_m));
    }
    EXPECT_LE(worst_m, tolerance_m + 1e-9) << "tolerance " << tolerance_m;
  }
}

TEST(Route, ZeroToleranceKeepsEveryNonCollinearVertex) {
  absl::StatusOr<Route> route = Route::Create({{0, 0, 0}, {1, 1, 0}, {2, 0, 0}, {3, 1, 0}});
  ASSERT_TRUE(route.ok());
  absl::StatusOr<Route> simple = route->SimplifiedPolyline(0.0);
  ASSERT_TRUE(simple.ok());
  EXPECT_EQ(simple->num_vertices(), 4);
}

TEST(Route, SimplificationRejectsBadTolerance) {
  absl::StatusOr<Route> route = Route::Create({{0, 0, 0}, {1, 0, 0}});
  ASSERT_TRUE(route.ok());
  EXPECT_EQ(route->SimplifiedPolyline(-1.0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(route->SimplifiedPolyline(NAN).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::map
