#include "core/pgo/pose_graph_solver.h"

#include <Eigen/Cholesky>
#include <cmath>
#include <random>

#include "core/pgo/se2.h"
#include "gtest/gtest.h"

namespace flatvpr::pgo {
namespace {

struct Synthetic {
  std::vector<Pose2> truth;
  PoseGraph graph;  // poses = a perturbed initial estimate, node 0 = truth
};

// A random walk of `num_nodes` poses with odometry and a loop edge from every
// 5th node to one 4..10 nodes back; anisotropic Ω. Measurements are made so
// that the g2o residual at the ground truth is noise_scale · n with
// n ~ N(0, Ω⁻¹): Z = T ∘ SE2(n)⁻¹ for the true relative pose T.
Synthetic MakeSynthetic(int num_nodes, double noise_scale, double init_sigma, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_int_distribution<int> back(4, 10);
  Synthetic out;
  SE2 pose;
  for (int i = 0; i < num_nodes; ++i) {
    out.truth.push_back(pose.ToPose2());
    pose = pose.Compose(SE2(1.0 + 0.2 * normal(rng), 0.1 * normal(rng), 0.4 * normal(rng)));
  }
  Eigen::Matrix3d information;
  information << 50.0, 10.0, 2.0, 10.0, 20.0, 1.0, 2.0, 1.0, 200.0;
  // Ω = L Lᵀ: n = L⁻ᵀ z has covariance Ω⁻¹.
  const Eigen::Matrix3d L = information.llt().matrixL();
  auto add_edge = [&](int a, int b) {
    const SE2 relative = SE2(out.truth[a]).Between(SE2(out.truth[b]));
    const Eigen::Vector3d z(normal(rng), normal(rng), normal(rng));
    const Eigen::Vector3d n = noise_scale * L.transpose().triangularView<Eigen::Upper>().solve(z);
    const SE2 noisy = relative.Compose(SE2::FromVector(n).Inverse());
    out.graph.edges.push_back(
        PoseGraphEdge{a, b, noisy.ToPose2(), information, ClassifyEdge(a, b)});
  };
  for (int i = 0; i + 1 < num_nodes; ++i) add_edge(i, i + 1);
  for (int i = 10; i < num_nodes; i += 5) add_edge(i - back(rng), i);
  out.graph.poses = out.truth;
  for (int i = 1; i < num_nodes; ++i) {
    out.graph.poses[i] =
        SE2(out.truth[i])
            .Retract(init_sigma * Eigen::Vector3d(normal(rng), normal(rng), normal(rng)))
            .ToPose2();
  }
  return out;
}

double MaxPoseError(const std::vector<Pose2>& a, const std::vector<Pose2>& b) {
  double error = 0.0;
  for (size_t i = 0; i < a.size(); ++i) {
    error = std::max({error, std::abs(a[i].x_m - b[i].x_m), std::abs(a[i].y_m - b[i].y_m),
                      std::abs(std::remainder(a[i].theta_rad - b[i].theta_rad, 2.0 * M_PI))});
  }
  return error;
}

std::vector<LinearSolverType> AvailableSolvers() {
  std::vector<LinearSolverType> solvers = {LinearSolverType::kSimplicialLdlt};
  if (CholmodAvailable()) solvers.push_back(LinearSolverType::kCholmod);
  return solvers;
}

TEST(SolvePoseGraph, NoiseFreeGraphConvergesToTheGroundTruth) {
  for (const ResidualConvention convention :
       {ResidualConvention::kG2o, ResidualConvention::kPaper}) {
    for (const LinearSolverType solver : AvailableSolvers()) {
      Synthetic synthetic = MakeSynthetic(60, 0.0, 0.3, 21);
      PoseGraphSolverOptions options;
      options.convention = convention;
      options.linear_solver = solver;
      options.max_iterations = 50;
      absl::StatusOr<PoseGraphSummary> summary = SolvePoseGraph(options, &synthetic.graph);
      ASSERT_TRUE(summary.ok()) << summary.status();
      EXPECT_EQ(summary->termination, TerminationType::kConvergence) << summary->BriefReport();
      EXPECT_GT(summary->initial_chi2, 100.0);
      EXPECT_LT(summary->final_chi2, 1e-12);
      EXPECT_LT(MaxPoseError(synthetic.graph.poses, synthetic.truth), 1e-7);
    }
  }
}

TEST(SolvePoseGraph, GaugeKeepsNodeZeroWhereItStarted) {
  Synthetic synthetic = MakeSynthetic(40, 0.0, 0.2, 22);
  // Move node 0 away from the truth: the solution is the truth moved rigidly
  // with it, node 0 staying put.
  const SE2 offset(3.0, -2.0, 0.7);
  synthetic.graph.poses[0] = offset.ToPose2();
  PoseGraphSolverOptions options;
  options.max_iterations = 50;
  absl::StatusOr<PoseGraphSummary> summary = SolvePoseGraph(options, &synthetic.graph);
  ASSERT_TRUE(summary.ok()) << summary.status();
  EXPECT_LT(summary->final_chi2, 1e-12);
  EXPECT_LT(MaxPoseError({synthetic.graph.poses[0]}, {offset.ToPose2()}), 1e-9);
  for (size_t i = 0; i < synthetic.truth.size(); ++i) {
    const SE2 expected = offset.Compose(SE2(synthetic.truth[i]));
    EXPECT_LT(MaxPoseError({synthetic.graph.poses[i]}, {expected.ToPose2()}), 1e-7) << "node " << i;
  }
}

TEST(SolvePoseGraph, SummaryRecordsEveryIterationAndCostNeverIncreases) {
  Synthetic synthetic = MakeSynthetic(80, 1.0, 0.3, 23);
  PoseGraphSolverOptions options;
  absl::StatusOr<PoseGraphSummary> summary = SolvePoseGraph(options, &synthetic.graph);
  ASSERT_TRUE(summary.ok()) << summary.status();
  ASSERT_EQ(summary->iterations.size(), static_cast<size_t>(summary->num_iterations) + 1);
  EXPECT_LE(summary->num_iterations, 15);
  EXPECT_EQ(summary->iterations[0].cost, summary->initial_cost);
  EXPECT_EQ(summary->iterations.back().cost, summary->final_cost);
  int accepted = 0;
  for (size_t k = 1; k < summary->iterations.size(); ++k) {
    const IterationStats& stats = summary->iterations[k];
    EXPECT_EQ(stats.iteration, static_cast<int>(k));
    EXPECT_LE(stats.cost, summary->iterations[k - 1].cost);
    EXPECT_GT(stats.damping, 0.0);
    EXPECT_GE(stats.time_s, 0.0);
    if (stats.step_accepted) {
      ++accepted;
      EXPECT_EQ(stats.cost, stats.trial_cost);
      EXPECT_GT(stats.step_norm, 0.0);
    }
  }
  EXPECT_EQ(accepted, summary->num_accepted_steps);
  EXPECT_NEAR(summary->final_cost, 0.5 * summary->final_chi2, 1e-9 * summary->final_cost);
  // The noise matches Ω, so χ² at the optimum follows χ²(dof) with
  // dof = #residuals − #unknowns (mean dof, sd √(2 dof)).
  const double dof = 3.0 * (synthetic.graph.num_edges() - synthetic.graph.num_nodes() + 1);
  EXPECT_GT(summary->final_chi2, 0.5 * dof);
  EXPECT_LT(summary->final_chi2, 1.5 * dof);
  // The reported cost is the objective at the returned poses.
  absl::StatusOr<PoseGraphCost> cost = EvaluatePoseGraph(options, synthetic.graph);
  ASSERT_TRUE(cost.ok());
  EXPECT_NEAR(cost->cost, summary->final_cost, 1e-9 * summary->final_cost);
}

TEST(SolvePoseGraph, BothLinearSolversReachTheSameOptimum) {
  if (!CholmodAvailable()) GTEST_SKIP() << "built without CHOLMOD";
  Synthetic a = MakeSynthetic(100, 0.5, 0.3, 24);
  Synthetic b = a;
  PoseGraphSolverOptions options;
  options.max_iterations = 50;
  options.linear_solver = LinearSolverType::kSimplicialLdlt;
  const absl::StatusOr<PoseGraphSummary> ldlt = SolvePoseGraph(options, &a.graph);
  options.linear_solver = LinearSolverType::kCholmod;
  const absl::StatusOr<PoseGraphSummary> cholmod = SolvePoseGraph(options, &b.graph);
  ASSERT_TRUE(ldlt.ok() && cholmod.ok());
  EXPECT_NEAR(ldlt->final_chi2, cholmod->final_chi2, 1e-6 * ldlt->final_chi2);
  EXPECT_LT(MaxPoseError(a.graph.poses, b.graph.poses), 1e-5);
}

TEST(SolvePoseGraph, HuberOnLoopEdgesResistsAWrongLoopClosure) {
  Synthetic clean = MakeSynthetic(60, 0.1, 0.05, 25);
  // A false loop closure: nodes 5 and 50 measured 0.5 m apart.
  clean.graph.edges.push_back(PoseGraphEdge{
      5, 50, Pose2{0.5, 0.0, 0.0}, clean.graph.edges.back().information, EdgeClass::kLoop});
  Synthetic plain = clean;
  Synthetic robust = clean;
  PoseGraphSolverOptions options;
  options.max_iterations = 100;
  ASSERT_TRUE(SolvePoseGraph(options, &plain.graph).ok());
  options.loop_kernel = RobustKernel{RobustKernelType::kHuber, 1.0};
  absl::StatusOr<PoseGraphSummary> summary = SolvePoseGraph(options, &robust.graph);
  ASSERT_TRUE(summary.ok());
  const double plain_error = MaxPoseError(plain.graph.poses, clean.truth);
  const double robust_error = MaxPoseError(robust.graph.poses, clean.truth);
  EXPECT_LT(robust_error, 0.5 * plain_error) << plain_error << " vs " << robust_error;
  // With a kernel, the cost is ½ Σ ρ(s) < ½ χ².
  EXPECT_LT(summary->final_cost, 0.5 * summary->final_chi2);
}

TEST(SolvePoseGraph, FeatureTermLowersItsObjectiveAndIsReportedInTheCost) {
  Synthetic synthetic = MakeSynthetic(40, 0.2, 0.1, 26);
  std::mt19937_64 rng(27);
  std::normal_distribution<double> normal(0.0, 1.0);
  DescriptorMatrixD descriptors(40, 8);
  for (int i = 0; i < descriptors.size(); ++i) descriptors.data()[i] = normal(rng);
  PoseGraphSolverOptions options;
  options.feature_weight = 1.0;
  options.max_iterations = 50;
  const absl::StatusOr<PoseGraphCost> before =
      EvaluatePoseGraph(options, synthetic.graph, &descriptors);
  ASSERT_TRUE(before.ok());
  absl::StatusOr<PoseGraphSummary> summary =
      SolvePoseGraph(options, &synthetic.graph, &descriptors);
  ASSERT_TRUE(summary.ok()) << summary.status();
  EXPECT_NEAR(summary->initial_cost, before->cost, 1e-12 * before->cost);
  EXPECT_LT(summary->final_cost, summary->initial_cost);
  // The feature term adds to ½ χ².
  EXPECT_GT(summary->final_cost, 0.5 * summary->final_chi2);
  const absl::StatusOr<PoseGraphCost> after =
      EvaluatePoseGraph(options, synthetic.graph, &descriptors);
  ASSERT_TRUE(after.ok());
  EXPECT_NEAR(after->cost, summary->final_cost, 1e-9 * summary->final_cost);
}

TEST(SolvePoseGraph, IndefiniteInformationIsShiftedNotFatal) {
  // Ω with a negative θ entry makes H indefinite.
  PoseGraph graph;
  graph.poses = {Pose2{}, Pose2{1.0, 0.1, 0.2}};
  Eigen::Matrix3d information = Eigen::Matrix3d::Identity();
  information(2, 2) = -1.0;
  graph.edges = {PoseGraphEdge{0, 1, Pose2{1.0, 0.0, 0.0}, information, EdgeClass::kOdometry}};
  PoseGraphSolverOptions options;
  options.max_iterations = 3;
  absl::StatusOr<PoseGraphSummary> summary = SolvePoseGraph(options, &graph);
  ASSERT_TRUE(summary.ok()) << summary.status();
  ASSERT_GE(summary->iterations.size(), 2u);
  EXPECT_GT(summary->iterations[1].shift, 0.0);
  EXPECT_NE(summary->termination, TerminationType::kLinearSolverFailure);
}

TEST(SolvePoseGraph, InvalidInputsAreInvalidArgument) {
  Synthetic synthetic = MakeSynthetic(10, 0.0, 0.1, 28);
  PoseGraphSolverOptions options;
  options.feature_weight = 1.0;  // but no descriptors
  EXPECT_EQ(SolvePoseGraph(options, &synthetic.graph).status().code(),
            absl::StatusCode::kInvalidArgument);
  DescriptorMatrixD wrong_rows(3, 4);
  wrong_rows.setZero();
  EXPECT_EQ(SolvePoseGraph(options, &synthetic.graph, &wrong_rows).status().code(),
            absl::StatusCode::kInvalidArgument);
  PoseGraph uninitialized = synthetic.graph;
  uninitialized.poses_initialized = false;
  EXPECT_EQ(SolvePoseGraph(PoseGraphSolverOptions{}, &uninitialized).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(PoseGraphSolverOptions, ValidateNamesTheBadField) {
  EXPECT_TRUE(PoseGraphSolverOptions{}.Validate().ok());
  EXPECT_EQ(PoseGraphSolverOptions{}.max_iterations, 15);
  auto expect_invalid = [](PoseGraphSolverOptions options, absl::string_view field) {
    const absl::Status status = options.Validate();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << field;
    EXPECT_NE(status.message().find(field), absl::string_view::npos) << status;
  };
  PoseGraphSolverOptions options;
  options.max_iterations = 0;
  expect_invalid(options, "max_iterations");
  options = {};
  options.initial_damping = -1.0;
  expect_invalid(options, "initial_damping");
  options = {};
  options.gauge_stiffness = 0.0;
  expect_invalid(options, "gauge_stiffness");
  options = {};
  options.feature_weight = -0.1;
  expect_invalid(options, "feature_weight");
  options = {};
  options.feature_epsilon = 0.0;
  expect_invalid(options, "feature_epsilon");
  options = {};
  options.loop_kernel = RobustKernel{RobustKernelType::kCauchy, 0.0};
  expect_invalid(options, "delta");
  options = {};
  options.function_tolerance = std::nan("");
  expect_invalid(options, "function_tolerance");
}

}  // namespace
}  // namespace flatvpr::pgo
