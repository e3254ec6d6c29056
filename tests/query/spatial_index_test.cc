#include "core/query/spatial_index.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

namespace flatvpr::query {
namespace {

using ::testing::HasSubstr;

std::vector<Eigen::Vector2d> RandomPoints(int count, double extent_m, uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> uniform(-extent_m, extent_m);
  std::vector<Eigen::Vector2d> points;
  for (int i = 0; i < count; ++i) points.emplace_back(uniform(rng), uniform(rng));
  return points;
}

std::vector<PointNeighbor> BruteForceAll(const std::vector<Eigen::Vector2d>& points, double x,
                                         double y) {
  std::vector<PointNeighbor> all;
  for (int i = 0; i < static_cast<int>(points.size()); ++i) {
    const double dx = points[i].x() - x;
    const double dy = points[i].y() - y;
    all.push_back({i, dx * dx + dy * dy});
  }
  std::sort(all.begin(), all.end());
  return all;
}

TEST(SpatialIndex, NearestMatchesBruteForce) {
  const auto points = RandomPoints(2000, 500.0, 1);
  auto index = SpatialIndex::Build(points);
  ASSERT_TRUE(index.ok()) << index.status();
  EXPECT_EQ(index->size(), 2000);
  const auto queries = RandomPoints(50, 600.0, 2);
  for (const Eigen::Vector2d& q : queries) {
    auto result = index->Nearest(q.x(), q.y(), 8);
    ASSERT_TRUE(result.ok()) << result.status();
    auto all = BruteForceAll(points, q.x(), q.y());
    all.resize(8);
    EXPECT_EQ(*result, all);
  }
}

TEST(SpatialIndex, RadiusMatchesBruteForce) {
  const auto points = RandomPoints(2000, 500.0, 3);
  auto index = SpatialIndex::Build(points);
  ASSERT_TRUE(index.ok());
  const auto queries = RandomPoints(50, 500.0, 4);
  for (const Eigen::Vector2d& q : queries) {
    auto result = index->Radius(q.x(), q.y(), 40.0);
    ASSERT_TRUE(result.ok()) << result.status();
    auto all = BruteForceAll(points, q.x(), q.y());
    std::vector<PointNeighbor> within;
    for (const PointNeighbor& n : all) {
      if (n.distance_sq_m2 <= 40.0 * 40.0) within.push_back(n);
    }
    EXPECT_EQ(*result, within);
  }
}

TEST(SpatialIndex, RadiusIncludesPointsExactlyOnTheBoundary) {
  // A unit grid: the 4 axis neighbours of (0, 0) lie at exactly 1 m.
  std::vector<Eigen::Vector2d> grid;
  for (int x = -3; x <= 3; ++x) {
    for (int y = -3; y <= 3; ++y) grid.emplace_back(x, y);
  }
  auto index = SpatialIndex::Build(grid);
  ASSERT_TRUE(index.ok());
  auto result = index->Radius(0.0, 0.0, 1.0);
  ASSERT_TRUE(result.ok());
  ASSERT_EQ(result->size(), 5u);
  EXPECT_EQ((*result)[0].distance_sq_m2, 0.0);
  for (int i = 1; i < 5; ++i) EXPECT_EQ((*result)[i].distance_sq_m2, 1.0);
  // Ties in ascending id order: (-1,0)=17, (0,-1)=23, (0,1)=25, (1,0)=31.
  EXPECT_EQ((*result)[1].id, 17);
  EXPECT_EQ((*result)[2].id, 23);
  EXPECT_EQ((*result)[3].id, 25);
  EXPECT_EQ((*result)[4].id, 31);
  auto zero = index->Radius(0.5, 0.5, 0.1);
  ASSERT_TRUE(zero.ok());
  EXPECT_TRUE(zero->empty());
}

TEST(SpatialIndex, KIsClampedAndPosesAreIndexed) {
  std::vector<Pose2> poses = {{0.0, 0.0, 0.0}, {10.0, 0.0, 1.0}, {0.0, 3.0, -1.0}};
  auto index = SpatialIndex::BuildFromPoses(poses);
  ASSERT_TRUE(index.ok());
  auto result = index->Nearest(4.0, 0.0, 10);
  ASSERT_TRUE(result.ok());
  ASSERT_EQ(result->size(), 3u);
  // Hand-computed: pose0 16 m^2, pose2 16 + 9 = 25 m^2, pose1 36 m^2.
  EXPECT_EQ((*result)[0], (PointNeighbor{0, 16.0}));
  EXPECT_EQ((*result)[1], (PointNeighbor{2, 25.0}));
  EXPECT_EQ((*result)[2], (PointNeighbor{1, 36.0}));
}

TEST(SpatialIndex, RejectsBadInput) {
  EXPECT_EQ(SpatialIndex::Build({}).status().code(), absl::StatusCode::kInvalidArgument);
  std::vector<Eigen::Vector2d> bad = {{0, 0}, {1, std::numeric_limits<double>::quiet_NaN()}};
  auto bad_build = SpatialIndex::Build(bad);
  EXPECT_EQ(bad_build.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(bad_build.status().message(), HasSubstr("point 1"));

  auto index = SpatialIndex::Build(RandomPoints(10, 5.0, 5));
  ASSERT_TRUE(index.ok());
  EXPECT_EQ(index->Nearest(0, 0, 0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(index->Nearest(std::nan(""), 0, 1).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(index->Radius(0, 0, -1.0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(index->Radius(0, std::numeric_limits<double>::infinity(), 1.0).status().code(),
            absl::StatusCode::kInvalidArgument);
  SpatialIndexOptions options;
  options.leaf_max_size = 0;
  EXPECT_EQ(SpatialIndex::Build(RandomPoints(10, 5.0, 6), options).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::query
