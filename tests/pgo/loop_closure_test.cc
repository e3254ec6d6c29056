#include "core/pgo/loop_closure.h"

#include "core/pgo/se2.h"
#include "gtest/gtest.h"

namespace flatvpr::pgo {
namespace {

// A straight line of 5 poses 1 m apart.
PoseGraph Line() {
  PoseGraph graph;
  for (int i = 0; i < 5; ++i) graph.poses.push_back(Pose2{static_cast<double>(i), 0.0, 0.0});
  for (int i = 0; i + 1 < 5; ++i) {
    graph.edges.push_back(PoseGraphEdge{i, i + 1, Pose2{1.0, 0.0, 0.0}, Eigen::Matrix3d::Identity(),
                                        EdgeClass::kOdometry});
  }
  return graph;
}

TEST(VerifyAndAddLoopClosures, AddsConsistentCandidatesAsLoopEdgesAndRejectsOthers) {
  PoseGraph graph = Line();
  const Eigen::Matrix3d information = Eigen::Matrix3d::Identity() * 4.0;
  // 0 → 4: truly (4, 0, 0). 0.5 m off: χ² = 4·0.25 = 1 (accepted);
  // 3 m off: χ² = 36 (rejected).
  const std::vector<LoopClosureCandidate> candidates = {
      {0, 4, Pose2{4.5, 0.0, 0.0}, information},
      {0, 3, Pose2{6.0, 0.0, 0.0}, information},
  };
  absl::StatusOr<LoopClosureVerification> result =
      VerifyAndAddLoopClosures(candidates, LoopClosureGateOptions{}, &graph);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_EQ(result->chi2.size(), 2u);
  EXPECT_NEAR(result->chi2[0], 1.0, 1e-12);
  EXPECT_NEAR(result->chi2[1], 36.0, 1e-12);
  EXPECT_EQ(result->accepted, (std::vector<bool>{true, false}));
  EXPECT_EQ(result->num_added, 1);
  ASSERT_EQ(graph.num_edges(), 5);
  EXPECT_EQ(graph.edges.back().from, 0);
  EXPECT_EQ(graph.edges.back().to, 4);
  EXPECT_EQ(graph.edges.back().edge_class, EdgeClass::kLoop);
}

TEST(VerifyAndAddLoopClosures, RejectsTemporalNeighboursBelowTheSeparation) {
  PoseGraph graph = Line();
  LoopClosureGateOptions options;
  options.min_index_separation = 3;
  absl::StatusOr<LoopClosureVerification> result = VerifyAndAddLoopClosures(
      {{1, 3, Pose2{2.0, 0.0, 0.0}, Eigen::Matrix3d::Identity()}}, options, &graph);
  ASSERT_TRUE(result.ok());
  EXPECT_EQ(result->chi2[0], 0.0);
  EXPECT_FALSE(result->accepted[0]);
  EXPECT_EQ(graph.num_edges(), 4);
}

TEST(VerifyAndAddLoopClosures, AnInvalidCandidateIsAnErrorAndAddsNothing) {
  PoseGraph graph = Line();
  absl::StatusOr<LoopClosureVerification> result =
      VerifyAndAddLoopClosures({{0, 4, Pose2{4.0, 0.0, 0.0}, Eigen::Matrix3d::Identity()},
                                {0, 9, Pose2{4.0, 0.0, 0.0}, Eigen::Matrix3d::Identity()}},
                               LoopClosureGateOptions{}, &graph);
  EXPECT_EQ(result.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(result.status().message().find("candidate 1"), absl::string_view::npos)
      << result.status();
  EXPECT_EQ(graph.num_edges(), 4);
  LoopClosureGateOptions bad;
  bad.chi2_threshold = 0.0;
  EXPECT_EQ(VerifyAndAddLoopClosures({}, bad, &graph).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::pgo
