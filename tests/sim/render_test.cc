// Tests of RenderAlongTrajectories: the appearance model of the synthetic
// world rendered along trajectories it did not generate (e.g. NCLT ground truth).
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "core/sim/world.h"

namespace flatvpr::sim {
namespace {

// A straight drive of `length_m` along x at y = `y_m`, one pose per metre.
std::vector<Pose2> StraightDrive(double length_m, double y_m = 0.0) {
  std::vector<Pose2> poses;
  for (int i = 0; i <= static_cast<int>(length_m); ++i) poses.push_back({1.0 * i, y_m, 0.0});
  return poses;
}

WorldOptions SmallOptions() {
  WorldOptions options;
  options.descriptor_dim = 64;
  return options;
}

TEST(RenderAlongTrajectories, ShapesAndUnitNorms) {
  const std::vector<TrajectorySpec> specs = {{2012, 7, 1, StraightDrive(300.0)},
                                             {2013, 1, 10, StraightDrive(150.0)}};
  auto rendered = RenderAlongTrajectories(SmallOptions(), specs);
  ASSERT_TRUE(rendered.ok()) << rendered.status();
  ASSERT_EQ(rendered->descriptors.size(), 2u);
  ASSERT_EQ(rendered->info.size(), 2u);
  EXPECT_EQ(rendered->descriptors[0].rows(), 301);
  EXPECT_EQ(rendered->descriptors[1].rows(), 151);
  for (const DescriptorMatrix& d : rendered->descriptors) {
    EXPECT_EQ(d.cols(), 64);
    for (int i = 0; i < d.rows(); ++i) EXPECT_NEAR(d.row(i).norm(), 1.0f, 1e-5f);
  }
  EXPECT_FALSE(rendered->landmarks.empty());
  // The concatenated centreline: 301 + 151 poses, the jump back included.
  EXPECT_EQ(rendered->route.points.size(), 452u);
  EXPECT_DOUBLE_EQ(rendered->route.length_m(), 300.0 + 300.0 + 150.0);
}

TEST(RenderAlongTrajectories, SeasonsFollowTheDates) {
  const std::vector<TrajectorySpec> specs = {{2012, 7, 1, StraightDrive(100.0)},
                                             {2013, 1, 10, StraightDrive(100.0)},
                                             {2012, 11, 4, StraightDrive(100.0)}};
  auto rendered = RenderAlongTrajectories(SmallOptions(), specs);
  ASSERT_TRUE(rendered.ok()) << rendered.status();
  EXPECT_EQ(rendered->info[0].season, "summer");
  EXPECT_DOUBLE_EQ(rendered->info[0].foliage, 1.0);
  EXPECT_DOUBLE_EQ(rendered->info[0].snow, 0.0);
  EXPECT_EQ(rendered->info[1].season, "winter");
  EXPECT_DOUBLE_EQ(rendered->info[1].foliage, 0.0);
  EXPECT_GE(rendered->info[1].snow, 0.5);  // snow_min
  EXPECT_EQ(rendered->info[2].season, "autumn");
  EXPECT_EQ(rendered->info[2].day_of_year, 308);  // 2012 is a leap year: 305 + 4 - 1
  EXPECT_GT(rendered->info[2].foliage, 0.0);      // leaves falling (days 280..320)
  EXPECT_LT(rendered->info[2].foliage, 1.0);
}

TEST(RenderAlongTrajectories, AStreetDrivenTwiceGetsItsLandmarksOnce) {
  const std::vector<Pose2> drive = StraightDrive(400.0);
  auto once = RenderAlongTrajectories(SmallOptions(), {{2012, 7, 1, drive}});
  auto twice = RenderAlongTrajectories(SmallOptions(), {{2012, 7, 1, drive}, {2012, 8, 1, drive}});
  ASSERT_TRUE(once.ok() && twice.ok());
  // The second pass is a revisit: it places no landmark of its own (about
  // twice as many otherwise). The landmarks of the left side (y > 0, placed
  // first) are the same draws; the right side's draws shift because the
  // left side's loop runs over the longer concatenated route.
  EXPECT_LE(twice->landmarks.size(), once->landmarks.size() + 3);
  EXPECT_GE(twice->landmarks.size() + 3, once->landmarks.size());
  std::vector<Landmark> left_once, left_twice;
  for (const Landmark& l : once->landmarks)
    if (l.y_m > 0.0) left_once.push_back(l);
  for (const Landmark& l : twice->landmarks)
    if (l.y_m > 0.0) left_twice.push_back(l);
  ASSERT_EQ(left_once.size(), left_twice.size());
  for (size_t l = 0; l < left_once.size(); ++l) {
    EXPECT_EQ(left_once[l].x_m, left_twice[l].x_m);
    EXPECT_EQ(left_once[l].y_m, left_twice[l].y_m);
  }
  for (const Landmark& l : twice->landmarks) EXPECT_LE(l.x_m, 400.0 + 3.0);
}

TEST(RenderAlongTrajectories, NearbyPosesLookAlikeAndSeasonsSeeTheSamePlace) {
  // Two summer drives of one street: the same place in both is closer than
  // places 100 m apart within one drive.
  const std::vector<Pose2> drive = StraightDrive(400.0);
  auto rendered =
      RenderAlongTrajectories(SmallOptions(), {{2012, 7, 1, drive}, {2012, 7, 20, drive}});
  ASSERT_TRUE(rendered.ok());
  const DescriptorMatrix& a = rendered->descriptors[0];
  const DescriptorMatrix& b = rendered->descriptors[1];
  double same_place = 0.0, one_metre = 0.0, far = 0.0;
  int count = 0;
  for (int i = 50; i + 100 <= 350; i += 10, ++count) {
    same_place += a.row(i).dot(b.row(i));
    one_metre += a.row(i).dot(a.row(i + 1));
    far += a.row(i).dot(a.row(i + 100));
  }
  same_place /= count;
  one_metre /= count;
  far /= count;
  EXPECT_GT(one_metre, 0.9);
  EXPECT_GT(same_place, far + 0.2);
  EXPECT_GT(one_metre, same_place);
}

TEST(RenderAlongTrajectories, IsDeterministic) {
  const std::vector<TrajectorySpec> specs = {{2013, 2, 23, StraightDrive(200.0, 3.0)}};
  auto first = RenderAlongTrajectories(SmallOptions(), specs);
  auto second = RenderAlongTrajectories(SmallOptions(), specs);
  ASSERT_TRUE(first.ok() && second.ok());
  EXPECT_EQ(first->descriptors[0], second->descriptors[0]);
}

TEST(RenderAlongTrajectories, RejectsBadInput) {
  const WorldOptions options = SmallOptions();
  EXPECT_EQ(RenderAlongTrajectories(options, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(RenderAlongTrajectories(options, {{2012, 1, 1, {}}}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(RenderAlongTrajectories(options, {{2012, 13, 1, StraightDrive(10.0)}}).status().code(),
            absl::StatusCode::kInvalidArgument);
  std::vector<Pose2> with_nan = StraightDrive(10.0);
  with_nan[3].y_m = std::nan("");
  EXPECT_EQ(RenderAlongTrajectories(options, {{2012, 1, 1, with_nan}}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(RenderAlongTrajectories(options, {{2012, 1, 1, {Pose2{}, Pose2{}}}}).status().code(),
            absl::StatusCode::kInvalidArgument);  // covers 0 m
  WorldOptions bad = options;
  bad.descriptor_dim = 1;
  EXPECT_EQ(RenderAlongTrajectories(bad, {{2012, 1, 1, StraightDrive(10.0)}}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::sim
