#include "core/pgo/pose_graph.h"

#include <cmath>
#include <numbers>

#include "gtest/gtest.h"

namespace flatvpr::pgo {
namespace {

PoseGraphEdge Edge(int from, int to, Pose2 measurement) {
  return PoseGraphEdge{from, to, measurement, Eigen::Matrix3d::Identity(), ClassifyEdge(from, to)};
}

TEST(ClassifyEdge, ConsecutiveIndicesAreOdometryOthersLoops) {
  EXPECT_EQ(ClassifyEdge(3, 4), EdgeClass::kOdometry);
  EXPECT_EQ(ClassifyEdge(4, 3), EdgeClass::kOdometry);
  EXPECT_EQ(ClassifyEdge(0, 2), EdgeClass::kLoop);
}

TEST(InitializeFromOdometry, ChainsConsecutiveEdgesFromTheIdentity) {
  PoseGraph graph;
  graph.poses.assign(3, Pose2{});
  graph.poses_initialized = false;
  const double quarter = std::numbers::pi / 2;
  graph.edges = {Edge(0, 1, {1.0, 0.0, quarter}), Edge(1, 2, {2.0, 0.0, 0.0}),
                 Edge(0, 2, {5.0, 5.0, 0.0})};  // the loop is not used
  ASSERT_TRUE(InitializeFromOdometry(&graph).ok());
  EXPECT_TRUE(graph.poses_initialized);
  EXPECT_NEAR(graph.poses[1].x_m, 1.0, 1e-15);
  EXPECT_NEAR(graph.poses[1].theta_rad, quarter, 1e-15);
  // 2 m forward while facing +y.
  EXPECT_NEAR(graph.poses[2].x_m, 1.0, 1e-15);
  EXPECT_NEAR(graph.poses[2].y_m, 2.0, 1e-15);
  EXPECT_NEAR(graph.poses[2].theta_rad, quarter, 1e-15);
}

TEST(InitializeFromOdometry, InvertsEdgesStoredBackwardsAndKeepsAnInitializedFirstPose) {
  PoseGraph graph;
  graph.poses = {Pose2{10.0, 0.0, 0.0}, Pose2{}};
  graph.edges = {Edge(1, 0, {-1.0, 0.0, 0.0})};  // node 0 seen from node 1: 1 m behind
  ASSERT_TRUE(InitializeFromOdometry(&graph).ok());
  EXPECT_EQ(graph.poses[0].x_m, 10.0);
  EXPECT_NEAR(graph.poses[1].x_m, 11.0, 1e-15);
}

TEST(InitializeFromOdometry, MissingOdometryIsInvalidArgumentNamingThePair) {
  PoseGraph graph;
  graph.poses.assign(3, Pose2{});
  graph.edges = {Edge(0, 1, {1.0, 0.0, 0.0}), Edge(0, 2, {2.0, 0.0, 0.0})};
  const absl::Status status = InitializeFromOdometry(&graph);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("nodes 1 and 2"), absl::string_view::npos) << status;
}

TEST(ValidatePoseGraph, RejectsBadEdgesAndNodes) {
  PoseGraph graph;
  EXPECT_EQ(ValidatePoseGraph(graph).code(), absl::StatusCode::kInvalidArgument);  // no nodes
  graph.poses.assign(2, Pose2{});
  graph.edges = {Edge(0, 1, {1.0, 0.0, 0.0})};
  EXPECT_TRUE(ValidatePoseGraph(graph).ok());

  PoseGraph out_of_range = graph;
  out_of_range.edges[0].to = 2;
  EXPECT_EQ(ValidatePoseGraph(out_of_range).code(), absl::StatusCode::kInvalidArgument);
  PoseGraph self_loop = graph;
  self_loop.edges[0].to = 0;
  EXPECT_EQ(ValidatePoseGraph(self_loop).code(), absl::StatusCode::kInvalidArgument);
  PoseGraph asymmetric = graph;
  asymmetric.edges[0].information(0, 1) = 0.5;
  EXPECT_EQ(ValidatePoseGraph(asymmetric).code(), absl::StatusCode::kInvalidArgument);
  PoseGraph not_finite = graph;
  not_finite.poses[1].x_m = std::nan("");
  EXPECT_EQ(ValidatePoseGraph(not_finite).code(), absl::StatusCode::kInvalidArgument);
  PoseGraph bad_fixed = graph;
  bad_fixed.fixed_nodes = {5};
  EXPECT_EQ(ValidatePoseGraph(bad_fixed).code(), absl::StatusCode::kInvalidArgument);
  PoseGraph bad_ids = graph;
  bad_ids.node_ids = {7};
  EXPECT_EQ(ValidatePoseGraph(bad_ids).code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::pgo
