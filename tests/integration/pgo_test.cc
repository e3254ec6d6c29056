// OptimizePoseGraph through the real flatvpr-server and the real CLI: the
// CSAIL benchmark graph reaches its reference χ² through the RPC and through
// `flatvpr pgo --g2o … --out …` (re-read and re-evaluated); a stored session
// with a map of itself returns the ATE; limits, malformed graphs and unknown
// ids give their documented codes.
#include <cmath>
#include <fstream>
#include <iostream>
#include <sstream>

#include "client/pose_graph_files.h"
#include "core/io/pose_graph_io.h"
#include "core/pgo/pose_graph_solver.h"
#include "tests/integration/service_fixture.h"

namespace flatvpr::integration {
namespace {

const std::string kCsailPath = std::string(FLATVPR_SHARED_DIR) + "/data/pgo_2d/g2o/CSAIL.g2o";
constexpr double kCsailChi2 = 40.5551;  // reference_results.csv, g2o convention

bool Exists(const std::string& path) { return std::ifstream(path).good(); }

class PgoTest : public ServiceTest {};

v1::OptimizePoseGraphRequest CsailRequest(const pgo::PoseGraph& graph) {
  v1::OptimizePoseGraphRequest request;
  *request.mutable_graph() = client::PoseGraphToProto(graph);
  request.set_convention(v1::RESIDUAL_CONVENTION_G2O);
  request.set_max_iterations(100);
  return request;
}

// A 3-node line graph 0 → 1 → 2 with ids 10, 20, 30.
v1::OptimizePoseGraphRequest LineRequest() {
  v1::OptimizePoseGraphRequest request;
  v1::PoseGraphInput* graph = request.mutable_graph();
  for (int i = 0; i < 3; ++i) {
    v1::PoseGraphNode* node = graph->add_nodes();
    node->set_id(10 * (i + 1));
    node->mutable_initial_pose()->set_x_m(i + 0.1 * i);
  }
  for (int i = 0; i < 2; ++i) {
    v1::PoseGraphEdge* edge = graph->add_edges();
    edge->set_from_id(10 * (i + 1));
    edge->set_to_id(10 * (i + 2));
    edge->mutable_measurement()->set_x_m(1.0);
  }
  return request;
}

void ExpectInvalid(Client& client, const v1::OptimizePoseGraphRequest& request,
                   const std::string& needle) {
  absl::StatusOr<v1::OptimizePoseGraphResponse> result = client.OptimizePoseGraph(request);
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().code(), absl::StatusCode::kInvalidArgument) << result.status();
  EXPECT_NE(result.status().message().find(needle), std::string::npos) << result.status();
}

TEST_F(PgoTest, CsailThroughTheRpcReachesTheReferenceChi2) {
  if (!Exists(kCsailPath)) GTEST_SKIP() << "no " << kCsailPath;
  StartServer();
  absl::StatusOr<pgo::PoseGraph> graph = io::ReadG2o(kCsailPath);
  ASSERT_TRUE(graph.ok()) << graph.status();
  // The file has no vertices: its initial estimate is the odometry chain.
  ASSERT_FALSE(graph->poses_initialized);
  ASSERT_TRUE(pgo::InitializeFromOdometry(&*graph).ok());
  absl::StatusOr<v1::OptimizePoseGraphResponse> result =
      client_->OptimizePoseGraph(CsailRequest(*graph));
  ASSERT_TRUE(result.ok()) << result.status();
  const v1::PoseGraphSummary& summary = result->summary();
  std::cout << "CSAIL via RPC: chi2 " << summary.initial_chi2() << " -> " << summary.final_chi2()
            << ", " << summary.num_iterations() << " iterations, " << summary.total_time_s()
            << " s, " << summary.message() << "\n";
  EXPECT_NEAR(summary.final_chi2(), kCsailChi2, 1e-4 * kCsailChi2);
  EXPECT_EQ(result->num_nodes(), graph->num_nodes());
  EXPECT_EQ(result->poses_size(), graph->num_nodes());
  EXPECT_EQ(summary.iterations_size(), summary.num_iterations() + 1);
  EXPECT_FALSE(result->has_final_ate());  // no ground truth in a g2o file
  EXPECT_EQ(result->node_ids(0), graph->node_ids[0]);
}

TEST_F(PgoTest, CliRoundTripWritesAnOptimizedG2oAndATumTrajectory) {
  if (!Exists(kCsailPath)) GTEST_SKIP() << "no " << kCsailPath;
  StartServer();
  const std::string out = dir_.File("csail_opt.g2o");
  CommandResult run = RunCli(server_->target(),
                             {"pgo", "--g2o", kCsailPath, "--out", out, "--iterations", "100"});
  ASSERT_EQ(run.exit_code, 0) << run.err;
  std::cout << run.out;
  EXPECT_NE(run.out.find("final chi2"), std::string::npos);
  EXPECT_NE(run.out.find("termination"), std::string::npos);
  absl::StatusOr<pgo::PoseGraph> original = io::ReadG2o(kCsailPath);
  absl::StatusOr<pgo::PoseGraph> optimized = io::ReadG2o(out);
  ASSERT_TRUE(original.ok() && optimized.ok()) << optimized.status();
  EXPECT_EQ(optimized->num_nodes(), original->num_nodes());
  EXPECT_EQ(optimized->num_edges(), original->num_edges());
  EXPECT_EQ(optimized->node_ids, original->node_ids);
  absl::StatusOr<pgo::PoseGraphCost> cost = pgo::EvaluatePoseGraph({}, *optimized);
  ASSERT_TRUE(cost.ok()) << cost.status();
  EXPECT_NEAR(cost->chi2, kCsailChi2, 1e-4 * kCsailChi2);

  const std::string tum = dir_.File("csail.tum");
  run = RunCli(server_->target(), {"pgo", "--g2o", kCsailPath, "--out", tum, "--tum",
                                   "--iterations", "100", "--kernel", "huber", "--kernel-delta",
                                   "1", "--convention", "paper"});
  ASSERT_EQ(run.exit_code, 0) << run.err;
  std::ifstream in(tum);
  int lines = 0;
  for (std::string line; std::getline(in, line);) lines += !line.empty() && line[0] != '#';
  EXPECT_EQ(lines, original->num_nodes());
}

TEST_F(PgoTest, StoredSessionWithItsMapReturnsTheAte) {
  StartServer();
  const std::vector<int64_t> ids = UploadWorld();
  ASSERT_EQ(static_cast<int>(ids.size()), kSessions);
  const int64_t map_id = BuildMapWithTraining(ids[0]);
  ASSERT_GT(map_id, 0);

  v1::OptimizePoseGraphRequest request;
  request.mutable_session()->set_session_id(ids[0]);
  request.mutable_session()->set_map_id(map_id);
  // Odometry only: the chained odometry is the optimum of its own graph.
  absl::StatusOr<v1::OptimizePoseGraphResponse> odometry = client_->OptimizePoseGraph(request);
  ASSERT_TRUE(odometry.ok()) << odometry.status();
  ASSERT_TRUE(odometry->has_initial_ate() && odometry->has_final_ate());
  EXPECT_EQ(odometry->num_nodes(), world_[0].num_frames());
  EXPECT_EQ(odometry->num_edges(), world_[0].num_frames() - 1);
  EXPECT_GT(odometry->initial_ate().mean_m(), 0.0);
  EXPECT_NEAR(odometry->final_ate().mean_m(), odometry->initial_ate().mean_m(), 1e-6);
  EXPECT_LT(odometry->summary().final_chi2(), 1e-12);

  request.mutable_session()->mutable_loop_proposals()->set_enabled(true);
  absl::StatusOr<v1::OptimizePoseGraphResponse> loops = client_->OptimizePoseGraph(request);
  ASSERT_TRUE(loops.ok()) << loops.status();
  const v1::LoopClosureReport& report = loops->loop_closures();
  std::cout << "session " << world_[0].num_frames() << " frames: " << report.num_queries()
            << " queries, " << report.num_proposed() << " proposed, " << report.num_accepted()
            << " accepted; ATE mean " << loops->initial_ate().mean_m() << " -> "
            << loops->final_ate().mean_m() << " m, max " << loops->initial_ate().max_m() << " -> "
            << loops->final_ate().max_m() << " m\n";
  EXPECT_EQ(report.num_queries(), world_[0].num_frames());
  EXPECT_EQ(loops->num_edges(), world_[0].num_frames() - 1 + report.num_accepted());
  EXPECT_DOUBLE_EQ(loops->initial_ate().mean_m(), odometry->initial_ate().mean_m());
  // Measured on this 800 m world (seed 7): 120 proposed, none passes the
  // gate, so the ATE stays that of the odometry (3.26 m mean).
  EXPECT_LE(loops->final_ate().mean_m(), loops->initial_ate().mean_m() + 1e-9);

  // The feature term from the session's own descriptors, through the CLI.
  CommandResult run = RunCli(server_->target(), {"pgo", "--session", std::to_string(ids[0]),
                                                 "--map", std::to_string(map_id), "--lambda", "5"});
  ASSERT_EQ(run.exit_code, 0) << run.err;
  std::cout << run.out;
  EXPECT_NE(run.out.find("ATE"), std::string::npos);

  // A map of another session is refused.
  request.mutable_session()->set_session_id(ids[1]);
  absl::StatusOr<v1::OptimizePoseGraphResponse> other = client_->OptimizePoseGraph(request);
  EXPECT_EQ(other.status().code(), absl::StatusCode::kFailedPrecondition) << other.status();
}

TEST_F(PgoTest, LimitsMalformedGraphsAndUnknownIdsGiveTheirCodes) {
  StartServer();
  {
    absl::StatusOr<v1::OptimizePoseGraphResponse> ok = client_->OptimizePoseGraph(LineRequest());
    ASSERT_TRUE(ok.ok()) << ok.status();
    EXPECT_EQ(ok->node_ids(2), 30);
    EXPECT_NEAR(ok->poses(2).x_m(), 2.0, 1e-6);
  }
  // Limits.
  {
    v1::OptimizePoseGraphRequest request;
    for (int i = 0; i <= 50000; ++i) request.mutable_graph()->add_nodes()->set_id(i);
    EXPECT_EQ(client_->OptimizePoseGraph(request).status().code(),
              absl::StatusCode::kResourceExhausted);
    v1::OptimizePoseGraphRequest iterations = LineRequest();
    iterations.set_max_iterations(1001);
    EXPECT_EQ(client_->OptimizePoseGraph(iterations).status().code(),
              absl::StatusCode::kResourceExhausted);
  }
  // Malformed graphs name the node or edge.
  {
    v1::OptimizePoseGraphRequest request = LineRequest();
    request.mutable_graph()->mutable_edges(1)->set_to_id(99);
    ExpectInvalid(*client_, request, "edge 1");
    request = LineRequest();
    request.mutable_graph()->mutable_edges(0)->set_to_id(10);
    ExpectInvalid(*client_, request, "self-loop");
    request = LineRequest();
    request.mutable_graph()->mutable_nodes(2)->set_id(15);
    ExpectInvalid(*client_, request, "node 2");
    request = LineRequest();
    v1::Information3* information = request.mutable_graph()->mutable_edges(0)->mutable_information();
    information->set_xx(1.0);
    information->set_yy(1.0);
    information->set_tt(1.0);
    information->set_xy(5.0);  // not positive semi-definite
    ExpectInvalid(*client_, request, "positive semi-definite");
    request = LineRequest();
    request.mutable_graph()->mutable_edges(0)->mutable_measurement()->set_theta_rad(std::nan(""));
    ExpectInvalid(*client_, request, "edge 0");
    request = LineRequest();
    request.mutable_graph()->mutable_nodes(1)->mutable_ground_truth()->set_x_m(1.0);
    ExpectInvalid(*client_, request, "ground_truth");
    request = LineRequest();
    request.set_feature_weight(5.0);
    ExpectInvalid(*client_, request, "descriptors");
    request = LineRequest();
    request.mutable_odometry_kernel()->set_type(v1::ROBUST_KERNEL_TYPE_HUBER);
    request.mutable_odometry_kernel()->set_delta(-1.0);
    ExpectInvalid(*client_, request, "delta");
    ExpectInvalid(*client_, v1::OptimizePoseGraphRequest(), "graph or a stored session");
  }
  // Unknown ids.
  {
    v1::OptimizePoseGraphRequest request;
    request.mutable_session()->set_session_id(999);
    request.mutable_session()->set_map_id(999);
    EXPECT_EQ(client_->OptimizePoseGraph(request).status().code(), absl::StatusCode::kNotFound);
    request = LineRequest();
    request.mutable_graph()->set_map_id(999);
    request.mutable_graph()->set_node_descriptors_f32(std::string(3 * 4 * kDim, '\0'));
    EXPECT_EQ(client_->OptimizePoseGraph(request).status().code(), absl::StatusCode::kNotFound);
  }
}

}  // namespace
}  // namespace flatvpr::integration
