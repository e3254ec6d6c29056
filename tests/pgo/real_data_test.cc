// The solver on the public 2-D benchmark graphs of ../shared/data/pgo_2d:
// from each file's own initial estimate (odometry chaining when it has none),
// g2o convention, the final χ² must match reference_results.csv's
// chi2_g2o_convention_local_opt within 1e-4 relative.
#include <cmath>
#include <filesystem>
#include <map>
#include <string>

#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"
#include "core/io/binary_file.h"
#include "core/io/pose_graph_io.h"
#include "core/pgo/initialization.h"
#include "core/pgo/pose_graph.h"
#include "core/pgo/pose_graph_solver.h"
#include "core/pgo/residuals.h"
#include "core/pgo/trajectory_error.h"
#include "gtest/gtest.h"

namespace flatvpr::pgo {
namespace {

const std::string kDataDir = std::string(FLATVPR_SHARED_DIR) + "/data/pgo_2d";

// file name → chi2_g2o_convention_local_opt.
std::map<std::string, double> ReadReferenceChi2() {
  std::map<std::string, double> reference;
  absl::StatusOr<std::string> text = io::ReadFileBytes(kDataDir + "/reference_results.csv");
  if (!text.ok()) return reference;
  const std::vector<std::string> lines = absl::StrSplit(*text, '\n', absl::SkipEmpty());
  const std::vector<std::string> header = absl::StrSplit(lines[0], ',');
  size_t column = 0;
  while (column < header.size() && header[column] != "chi2_g2o_convention_local_opt") ++column;
  for (size_t i = 1; i < lines.size(); ++i) {
    const std::vector<std::string> fields = absl::StrSplit(lines[i], ',');
    double value = 0.0;
    if (column < fields.size() && absl::SimpleAtod(fields[column], &value)) {
      reference[fields[0]] = value;
    }
  }
  return reference;
}

absl::StatusOr<PoseGraph> LoadInitialized(const std::string& path) {
  absl::StatusOr<PoseGraph> graph = io::ReadG2o(path);
  if (graph.ok() && !graph->poses_initialized) {
    const absl::Status status = InitializeFromOdometry(&*graph);
    if (!status.ok()) return status;
  }
  return graph;
}

class RealDataTest : public ::testing::TestWithParam<std::string> {};

TEST_P(RealDataTest, ReachesTheReferenceChi2FromTheFilesOwnInitialEstimate) {
  const std::string path = kDataDir + "/g2o/" + GetParam();
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "no " << path;
  const std::map<std::string, double> reference = ReadReferenceChi2();
  ASSERT_TRUE(reference.count(GetParam())) << "no reference for " << GetParam();
  absl::StatusOr<PoseGraph> graph = LoadInitialized(path);
  ASSERT_TRUE(graph.ok()) << graph.status();

  PoseGraphSolverOptions options;
  options.convention = ResidualConvention::kG2o;
  options.max_iterations = 100;  // the default 15 is not enough for every file
  absl::StatusOr<PoseGraphSummary> summary = SolvePoseGraph(options, &*graph);
  ASSERT_TRUE(summary.ok()) << summary.status();
  const double expected = reference.at(GetParam());
  std::cout << GetParam() << ": " << summary->BriefReport() << ", reference chi2 " << expected
            << "\n";
  EXPECT_EQ(summary->termination, TerminationType::kConvergence) << summary->message;
  EXPECT_NEAR(summary->final_chi2, expected, 1e-4 * expected);
}

INSTANTIATE_TEST_SUITE_P(SmallFiles, RealDataTest,
                         ::testing::Values("CSAIL.g2o", "FR079.g2o", "intel.g2o"));

// Files where LM from the file's own estimate stops far above the reference
// (ours: MITb 5,169 vs 41.2; input_INTEL 3,291 vs 216; M3500a 15,155 vs 912;
// M3500b 9,436 vs 2,055): from the rotation-first estimate it reaches it.
class RotationFirstTest : public ::testing::TestWithParam<std::string> {};

TEST_P(RotationFirstTest, ReachesTheReferenceChi2FromTheRotationFirstEstimate) {
  const std::string path = kDataDir + "/g2o/" + GetParam();
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "no " << path;
  const std::map<std::string, double> reference = ReadReferenceChi2();
  ASSERT_TRUE(reference.count(GetParam())) << "no reference for " << GetParam();
  absl::StatusOr<PoseGraph> graph = io::ReadG2o(path);
  ASSERT_TRUE(graph.ok()) << graph.status();
  ASSERT_TRUE(InitializeRotationFirst(ResidualConvention::kG2o, &*graph).ok());
  PoseGraphSolverOptions options;
  options.max_iterations = 100;
  absl::StatusOr<PoseGraphSummary> summary = SolvePoseGraph(options, &*graph);
  ASSERT_TRUE(summary.ok()) << summary.status();
  const double expected = reference.at(GetParam());
  std::cout << GetParam() << " (rotation-first): " << summary->BriefReport() << ", reference chi2 "
            << expected << "\n";
  EXPECT_EQ(summary->termination, TerminationType::kConvergence) << summary->message;
  EXPECT_NEAR(summary->final_chi2, expected, 1e-4 * expected);
}

INSTANTIATE_TEST_SUITE_P(HardFiles, RotationFirstTest,
                         ::testing::Values("MITb.g2o", "input_INTEL_g2o.g2o", "M3500a.g2o",
                                           "M3500b.g2o"));

TEST(RealData, CsailInThePapersConventionHasADifferentMinimum) {
  const std::string path = kDataDir + "/g2o/CSAIL.g2o";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "no " << path;
  absl::StatusOr<PoseGraph> graph = LoadInitialized(path);
  ASSERT_TRUE(graph.ok()) << graph.status();
  PoseGraphSolverOptions options;
  options.convention = ResidualConvention::kPaper;
  options.max_iterations = 100;
  absl::StatusOr<PoseGraphSummary> summary = SolvePoseGraph(options, &*graph);
  ASSERT_TRUE(summary.ok()) << summary.status();
  std::cout << "CSAIL (paper convention): " << summary->BriefReport() << "\n";
  // The figure for the paper's r_geo with the same Ω: 61.14.
  EXPECT_NEAR(summary->final_chi2, 61.14, 0.01);
}

// manhattanOlson3500's ground truth (id,x,y,theta; ids 0…N−1 in order).
absl::StatusOr<std::vector<Pose2>> ReadGroundTruth(const std::string& path) {
  absl::StatusOr<std::string> text = io::ReadFileBytes(path);
  if (!text.ok()) return text.status();
  std::vector<Pose2> poses;
  const std::vector<std::string> lines = absl::StrSplit(*text, '\n', absl::SkipEmpty());
  for (size_t i = 1; i < lines.size(); ++i) {
    const std::vector<std::string> fields = absl::StrSplit(lines[i], ',');
    Pose2 pose;
    if (fields.size() != 4 || !absl::SimpleAtod(fields[1], &pose.x_m) ||
        !absl::SimpleAtod(fields[2], &pose.y_m) || !absl::SimpleAtod(fields[3], &pose.theta_rad)) {
      return absl::InvalidArgumentError("bad ground-truth line " + std::to_string(i + 1));
    }
    poses.push_back(pose);
  }
  return poses;
}

TEST(RealData, OptimizingManhattanOlson3500ReducesItsTrajectoryError) {
  const std::string path = kDataDir + "/g2o/manhattanOlson3500.g2o";
  const std::string truth_path =
      kDataDir + "/olson_kaess_groundtruth/manhattanOlson3500_gt_poses.csv";
  if (!std::filesystem::exists(path) || !std::filesystem::exists(truth_path)) {
    GTEST_SKIP() << "no manhattanOlson3500 files";
  }
  absl::StatusOr<PoseGraph> graph = LoadInitialized(path);
  absl::StatusOr<std::vector<Pose2>> truth = ReadGroundTruth(truth_path);
  ASSERT_TRUE(graph.ok()) << graph.status();
  ASSERT_TRUE(truth.ok()) << truth.status();
  ASSERT_EQ(truth->size(), graph->poses.size());
  const absl::StatusOr<TrajectoryError> before =
      AbsoluteTrajectoryError(graph->poses, *truth, TrajectoryAlignment::kRigid);
  PoseGraphSolverOptions options;
  options.max_iterations = 100;
  const absl::StatusOr<PoseGraphSummary> summary = SolvePoseGraph(options, &*graph);
  ASSERT_TRUE(summary.ok()) << summary.status();
  const absl::StatusOr<TrajectoryError> after =
      AbsoluteTrajectoryError(graph->poses, *truth, TrajectoryAlignment::kRigid);
  ASSERT_TRUE(before.ok() && after.ok());
  std::cout << "manhattanOlson3500 ATE (rigidly aligned): mean " << before->mean_m << " m, max "
            << before->max_m << " m (initial) -> mean " << after->mean_m << " m, max "
            << after->max_m << " m (" << summary->BriefReport() << ")\n";
  EXPECT_LT(after->mean_m, 0.5 * before->mean_m);
}

// CSAIL_P_toro.graph is CSAIL.g2o with the information rotated for the
// unrotated residual (Ω_toro = R̃ Ω_g2o R̃ᵀ) and vertices from odometry.
TEST(RealData, ToroTwinOfCsailIsTheSameGraph) {
  const std::string g2o_path = kDataDir + "/g2o/CSAIL.g2o";
  const std::string toro_path = kDataDir + "/toro/CSAIL_P_toro.graph";
  if (!std::filesystem::exists(g2o_path) || !std::filesystem::exists(toro_path)) {
    GTEST_SKIP() << "no CSAIL files";
  }
  absl::StatusOr<PoseGraph> g2o = LoadInitialized(g2o_path);
  absl::StatusOr<PoseGraph> toro = io::ReadToro(toro_path);
  ASSERT_TRUE(g2o.ok()) << g2o.status();
  ASSERT_TRUE(toro.ok()) << toro.status();
  ASSERT_TRUE(toro->poses_initialized);
  ASSERT_EQ(g2o->num_nodes(), toro->num_nodes());
  ASSERT_EQ(g2o->num_edges(), toro->num_edges());
  for (int k = 0; k < g2o->num_edges(); ++k) {
    const PoseGraphEdge& a = g2o->edges[k];
    const PoseGraphEdge& b = toro->edges[k];
    ASSERT_EQ(a.from, b.from);
    ASSERT_EQ(a.to, b.to);
    EXPECT_EQ(a.measurement.x_m, b.measurement.x_m);
    EXPECT_EQ(a.measurement.theta_rad, b.measurement.theta_rad);
    const Eigen::Matrix3d converted =
        ConvertInformation(b.information, b.measurement.theta_rad, ResidualConvention::kPaper,
                           ResidualConvention::kG2o);
    // Both files print 6 decimals.
    EXPECT_LT((converted - a.information).cwiseAbs().maxCoeff(),
              1e-5 * a.information.cwiseAbs().maxCoeff() + 2e-6)
        << "edge " << k;
  }
  // The TORO vertices are the g2o file's odometry chain (6 decimals).
  for (int i = 0; i < g2o->num_nodes(); ++i) {
    EXPECT_NEAR(g2o->poses[i].x_m, toro->poses[i].x_m, 1e-5) << "node " << i;
    EXPECT_NEAR(g2o->poses[i].y_m, toro->poses[i].y_m, 1e-5) << "node " << i;
  }
  // Same objective: TORO under the paper's residual, g2o under g2o's.
  PoseGraphSolverOptions g2o_options;
  g2o_options.convention = ResidualConvention::kG2o;
  PoseGraphSolverOptions paper_options;
  paper_options.convention = ResidualConvention::kPaper;
  toro->poses = g2o->poses;
  const absl::StatusOr<PoseGraphCost> g2o_cost = EvaluatePoseGraph(g2o_options, *g2o);
  const absl::StatusOr<PoseGraphCost> toro_cost = EvaluatePoseGraph(paper_options, *toro);
  ASSERT_TRUE(g2o_cost.ok() && toro_cost.ok());
  EXPECT_NEAR(toro_cost->chi2, g2o_cost->chi2, 1e-5 * g2o_cost->chi2);
}

}  // namespace
}  // namespace flatvpr::pgo
