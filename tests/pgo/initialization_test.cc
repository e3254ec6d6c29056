#include "core/pgo/initialization.h"

#include <cmath>
#include <numbers>
#include <random>

#include "core/map/route.h"
#include "core/pgo/se2.h"
#include "gtest/gtest.h"

namespace flatvpr::pgo {
namespace {

// A noise-free graph (a random walk with loop edges) whose poses are
// scrambled: headings anywhere in (−π, π], positions off by metres.
struct Scrambled {
  std::vector<Pose2> truth;
  PoseGraph graph;
};

Scrambled MakeScrambled(uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> angle(-std::numbers::pi, std::numbers::pi);
  Scrambled out;
  SE2 pose(1.0, -2.0, 0.5);
  constexpr int kNodes = 50;
  for (int i = 0; i < kNodes; ++i) {
    out.truth.push_back(pose.ToPose2());
    pose = pose.Compose(SE2(1.0, 0.2 * normal(rng), 0.8 * normal(rng)));
  }
  Eigen::Matrix3d information;
  information << 40.0, 5.0, 1.0, 5.0, 10.0, 0.5, 1.0, 0.5, 100.0;
  auto add_edge = [&](int a, int b) {
    out.graph.edges.push_back(PoseGraphEdge{a, b,
                                            SE2(out.truth[a]).Between(SE2(out.truth[b])).ToPose2(),
                                            information, ClassifyEdge(a, b)});
  };
  for (int i = 0; i + 1 < kNodes; ++i) add_edge(i, i + 1);
  for (int i = 7; i < kNodes; i += 3) add_edge(i, i - 7);  // some stored b → a
  out.graph.poses = out.truth;
  for (int i = 1; i < kNodes; ++i) {
    out.graph.poses[i] = Pose2{out.truth[i].x_m + 5.0 * normal(rng),
                               out.truth[i].y_m + 5.0 * normal(rng), angle(rng)};
  }
  return out;
}

TEST(InitializeRotationFirst, RecoversANoiseFreeGraphExactlyFromScrambledPoses) {
  for (const ResidualConvention convention :
       {ResidualConvention::kG2o, ResidualConvention::kPaper}) {
    Scrambled scrambled = MakeScrambled(31);
    ASSERT_TRUE(InitializeRotationFirst(convention, &scrambled.graph).ok());
    for (size_t i = 0; i < scrambled.truth.size(); ++i) {
      const Pose2& got = scrambled.graph.poses[i];
      const Pose2& want = scrambled.truth[i];
      EXPECT_NEAR(got.x_m, want.x_m, 1e-9) << "node " << i;
      EXPECT_NEAR(got.y_m, want.y_m, 1e-9) << "node " << i;
      EXPECT_NEAR(map::NormalizeAngle(got.theta_rad - want.theta_rad), 0.0, 1e-9) << "node " << i;
    }
  }
}

TEST(InitializeRotationFirst, StartsFromTheIdentityWhenPosesAreUninitialized) {
  Scrambled scrambled = MakeScrambled(32);
  scrambled.graph.poses_initialized = false;
  ASSERT_TRUE(InitializeRotationFirst(ResidualConvention::kG2o, &scrambled.graph).ok());
  EXPECT_TRUE(scrambled.graph.poses_initialized);
  const Pose2& first = scrambled.graph.poses[0];
  EXPECT_EQ(first.x_m, 0.0);
  EXPECT_EQ(first.theta_rad, 0.0);
  // Node 1 is the first odometry measurement from the identity.
  const Pose2& measured = scrambled.graph.edges[0].measurement;
  EXPECT_NEAR(scrambled.graph.poses[1].x_m, measured.x_m, 1e-9);
  EXPECT_NEAR(scrambled.graph.poses[1].y_m, measured.y_m, 1e-9);
}

TEST(InitializeRotationFirst, DisconnectedGraphIsInvalidArgumentNamingTheNode) {
  PoseGraph graph;
  graph.poses.assign(4, Pose2{});
  graph.edges = {
      PoseGraphEdge{0, 1, Pose2{1.0, 0.0, 0.0}, Eigen::Matrix3d::Identity(), EdgeClass::kOdometry},
      PoseGraphEdge{2, 3, Pose2{1.0, 0.0, 0.0}, Eigen::Matrix3d::Identity(), EdgeClass::kOdometry}};
  const absl::Status status = InitializeRotationFirst(ResidualConvention::kG2o, &graph);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("node 2"), absl::string_view::npos) << status;
}

}  // namespace
}  // namespace flatvpr::pgo
