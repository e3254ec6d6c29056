// server/pgo_convert: request graphs to core graphs (ids, classes,
// information, ground truth) with the errors naming node or edge, the
// odometry graph of a stored session, and the solver / proposal options.
#include "server/pgo_convert.h"

#include <cmath>

#include <gtest/gtest.h>

namespace flatvpr::server {
namespace {

v1::PoseGraphInput Line(int num_nodes) {
  v1::PoseGraphInput input;
  for (int i = 0; i < num_nodes; ++i) {
    v1::PoseGraphNode* node = input.add_nodes();
    node->set_id(100 + 2 * i);
    node->mutable_initial_pose()->set_x_m(i);
  }
  for (int i = 0; i + 1 < num_nodes; ++i) {
    v1::PoseGraphEdge* edge = input.add_edges();
    edge->set_from_id(100 + 2 * i);
    edge->set_to_id(100 + 2 * (i + 1));
    edge->mutable_measurement()->set_x_m(1.0);
  }
  return input;
}

TEST(PoseGraphFromProto, MapsIdsToIndicesAndClassifiesEdges) {
  v1::PoseGraphInput input = Line(4);
  v1::PoseGraphEdge* loop = input.add_edges();
  loop->set_from_id(100);
  loop->set_to_id(106);
  loop->mutable_measurement()->set_x_m(3.0);
  Eigen::Matrix3d information;
  information << 4, 1, 0.5, 1, 3, 0.25, 0.5, 0.25, 2;
  InformationToProto(information, loop->mutable_information());
  input.mutable_nodes(2)->set_fixed(true);
  absl::StatusOr<RequestGraph> converted = PoseGraphFromProto(input);
  ASSERT_TRUE(converted.ok()) << converted.status();
  const pgo::PoseGraph& graph = converted->graph;
  EXPECT_EQ(graph.node_ids, (std::vector<int64_t>{100, 102, 104, 106}));
  ASSERT_EQ(graph.num_edges(), 4);
  EXPECT_EQ(graph.edges[0].edge_class, pgo::EdgeClass::kOdometry);
  EXPECT_EQ(graph.edges[0].information, Eigen::Matrix3d::Identity());  // unset
  EXPECT_EQ(graph.edges[3].from, 0);
  EXPECT_EQ(graph.edges[3].to, 3);
  EXPECT_EQ(graph.edges[3].edge_class, pgo::EdgeClass::kLoop);
  EXPECT_EQ(graph.edges[3].information, information);  // upper triangle, mirrored
  EXPECT_EQ(graph.fixed_nodes, std::vector<int>{2});
  EXPECT_FALSE(converted->ground_truth.has_value());
}

TEST(PoseGraphFromProto, ErrorsNameTheNodeOrEdge) {
  v1::PoseGraphInput input = Line(3);
  input.mutable_nodes(1)->set_id(100);
  EXPECT_NE(PoseGraphFromProto(input).status().message().find("node 1 (id 100)"),
            std::string::npos);
  input = Line(3);
  input.mutable_edges(1)->mutable_information()->set_xx(1.0);
  input.mutable_edges(1)->mutable_information()->set_yy(1.0);
  input.mutable_edges(1)->mutable_information()->set_tt(-1.0);
  absl::Status status = PoseGraphFromProto(input).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("edge 1 (102 -> 104)"), std::string::npos) << status;
  input = Line(3);
  input.mutable_nodes(0)->mutable_ground_truth();
  EXPECT_NE(PoseGraphFromProto(input).status().message().find("node 1"), std::string::npos);
  input = Line(3);
  input.mutable_nodes(2)->mutable_initial_pose()->set_y_m(std::nan(""));
  EXPECT_NE(PoseGraphFromProto(input).status().message().find("node 2"), std::string::npos);
  EXPECT_EQ(PoseGraphFromProto(v1::PoseGraphInput()).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(OdometryGraphFromSession, ChainsOdometryWithDistanceScaledInformation) {
  Session session;
  session.name = "s";
  session.poses = {Pose2{1.0, 2.0, 0.5}, Pose2{}, Pose2{}};
  session.odometry = {Pose2{}, Pose2{4.0, 0.0, 0.1}, Pose2{0.0, 1.0, 0.0}};
  v1::StoredSessionGraph params;
  absl::StatusOr<pgo::PoseGraph> graph = OdometryGraphFromSession(session, params);
  ASSERT_TRUE(graph.ok()) << graph.status();
  ASSERT_EQ(graph->num_edges(), 2);
  // d = 4 m: Ω_xx = 1/(0.02² · 4), Ω_θθ = 1/((0.5°)² · 4).
  EXPECT_NEAR(graph->edges[0].information(0, 0), 1.0 / (0.0004 * 4.0), 1e-9);
  const double sigma_theta = 0.5 * M_PI / 180.0;
  EXPECT_NEAR(graph->edges[0].information(2, 2), 1.0 / (sigma_theta * sigma_theta * 4.0), 1e-6);
  // X_1 = X_0 ∘ (4, 0, 0.1).
  EXPECT_NEAR(graph->poses[1].x_m, 1.0 + 4.0 * std::cos(0.5), 1e-12);
  EXPECT_NEAR(graph->poses[1].y_m, 2.0 + 4.0 * std::sin(0.5), 1e-12);
  EXPECT_NEAR(graph->poses[1].theta_rad, 0.6, 1e-12);
  session.odometry.clear();
  EXPECT_EQ(OdometryGraphFromSession(session, params).status().code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST(SolverOptionsFromProto, DefaultsAndErrors) {
  v1::OptimizePoseGraphRequest request;
  absl::StatusOr<pgo::PoseGraphSolverOptions> options = SolverOptionsFromProto(request);
  ASSERT_TRUE(options.ok());
  EXPECT_EQ(options->convention, pgo::ResidualConvention::kG2o);
  EXPECT_EQ(options->max_iterations, 15);
  EXPECT_EQ(options->loop_kernel.type, pgo::RobustKernelType::kNone);
  request.set_convention(v1::RESIDUAL_CONVENTION_PAPER);
  request.mutable_loop_kernel()->set_type(v1::ROBUST_KERNEL_TYPE_CAUCHY);
  request.mutable_loop_kernel()->set_delta(2.0);
  options = SolverOptionsFromProto(request);
  ASSERT_TRUE(options.ok());
  EXPECT_EQ(options->convention, pgo::ResidualConvention::kPaper);
  EXPECT_EQ(options->loop_kernel.type, pgo::RobustKernelType::kCauchy);
  EXPECT_EQ(options->loop_kernel.delta, 2.0);
  request.set_max_iterations(0);
  EXPECT_EQ(SolverOptionsFromProto(request).status().code(), absl::StatusCode::kInvalidArgument);
  request.set_max_iterations(10);
  request.set_feature_weight(-1.0);
  EXPECT_EQ(SolverOptionsFromProto(request).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(LoopProposalOptionsFromProto, UnsetFieldsKeepTheCoreDefaults) {
  v1::LoopProposalParameters params;
  absl::StatusOr<pgo::LoopProposalOptions> options =
      LoopProposalOptionsFromProto(params, pgo::ResidualConvention::kPaper);
  ASSERT_TRUE(options.ok());
  EXPECT_EQ(options->places_per_query, pgo::LoopProposalOptions{}.places_per_query);
  EXPECT_EQ(options->gate.convention, pgo::ResidualConvention::kPaper);
  params.set_min_arc_separation_m(250.0);
  params.set_places_per_query(1001);
  EXPECT_EQ(LoopProposalOptionsFromProto(params, pgo::ResidualConvention::kG2o).status().code(),
            absl::StatusCode::kInvalidArgument);
  params.set_places_per_query(20);
  options = LoopProposalOptionsFromProto(params, pgo::ResidualConvention::kG2o);
  ASSERT_TRUE(options.ok());
  EXPECT_EQ(options->min_arc_separation_m, 250.0);
  EXPECT_EQ(options->places_per_query, 20);
}

}  // namespace
}  // namespace flatvpr::server
