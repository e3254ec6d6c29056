// The pose-graph solver on the public 2-D benchmark graphs of
// ../shared/data/pgo_2d (every pure SE(2) file of reference_results.csv),
// with each linear solver, from each file's own initial estimate (odometry
// chaining when it has none), g2o convention. Counters: LM iterations,
// final χ², the reference χ² (chi2_g2o_convention_local_opt) and their
// relative difference, converged (1/0); each also from the rotation-first
// initialization (initialization.h) instead of the file's estimate. Plus the speed target:
// a 5,000-node graph with ~7,400 edges and the feature residual, 15 iterations.
//
//   build/bench/pgo/bench_pgo                       (all)
//   build/bench/pgo/bench_pgo --benchmark_filter=intel
#include <benchmark/benchmark.h>

#include <cmath>
#include <filesystem>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"
#include "core/io/binary_file.h"
#include "core/io/pose_graph_io.h"
#include "core/pgo/initialization.h"
#include "core/pgo/pose_graph.h"
#include "core/pgo/pose_graph_solver.h"
#include "core/pgo/se2.h"

namespace flatvpr::pgo {
namespace {

const std::string kDataDir = std::string(FLATVPR_SHARED_DIR) + "/data/pgo_2d";

// Enough for every file to stop on its own; the default 15 is not.
constexpr int kMaxIterations = 200;

const char* const kFiles[] = {
    "CSAIL.g2o",          "FR079.g2o",  "intel.g2o",  "MITb.g2o",      "M3500.g2o",
    "M3500a.g2o",         "M3500b.g2o", "M3500c.g2o", "manhattan.g2o", "manhattanOlson3500.g2o",
    "input_INTEL_g2o.g2o"};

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

// `rotation_first`: replace the file's initial estimate by
// InitializeRotationFirst (timed with the solve).
void BM_SolveFile(benchmark::State& state, const std::string& file, LinearSolverType solver,
                  bool rotation_first, double reference_chi2) {
  absl::StatusOr<PoseGraph> graph = io::ReadG2o(kDataDir + "/g2o/" + file);
  if (graph.ok() && !graph->poses_initialized) {
    const absl::Status status = InitializeFromOdometry(&*graph);
    if (!status.ok()) graph = status;
  }
  if (!graph.ok()) {
    state.SkipWithError(std::string(graph.status().message()).c_str());
    return;
  }
  PoseGraphSolverOptions options;
  options.linear_solver = solver;
  options.max_iterations = kMaxIterations;
  PoseGraphSummary summary;
  for (auto _ : state) {
    PoseGraph work = *graph;
    if (rotation_first) {
      const absl::Status status = InitializeRotationFirst(options.convention, &work);
      if (!status.ok()) {
        state.SkipWithError(std::string(status.message()).c_str());
        return;
      }
    }
    absl::StatusOr<PoseGraphSummary> result = SolvePoseGraph(options, &work);
    if (!result.ok()) {
      state.SkipWithError(std::string(result.status().message()).c_str());
      return;
    }
    summary = *std::move(result);
  }
  state.counters["iterations"] = summary.num_iterations;
  state.counters["final_chi2"] = summary.final_chi2;
  state.counters["reference_chi2"] = reference_chi2;
  state.counters["rel_diff"] = (summary.final_chi2 - reference_chi2) / reference_chi2;
  state.counters["converged"] = summary.termination == TerminationType::kConvergence ? 1 : 0;
  state.counters["nodes"] = graph->num_nodes();
  state.counters["edges"] = graph->num_edges();
}

// The paper's NCLT-like setting: 9 traversals of one closed route (5,000
// poses in all, ~556 per traversal), odometry edges between consecutive
// poses and 2,400 loop edges from a pose to the same place on the previous
// traversal (7,399 edges), a perturbed initial estimate, D = 384 random
// descriptors, λ = 5: the speed target (15 iterations ≤ 0.5 s on
// this 2-core machine).
void BM_FeatureGraph5000(benchmark::State& state, LinearSolverType solver) {
  constexpr int kNodes = 5000;
  constexpr int kPerTraversal = 556;
  constexpr int kDescriptorDim = 384;
  constexpr int kEdges = 7399;
  std::mt19937_64 rng(5);
  std::normal_distribution<double> normal(0.0, 1.0);
  PoseGraph graph;
  std::vector<SE2> truth;
  // A circle of circumference 556 m, one pose a metre.
  const double radius_m = kPerTraversal / (2.0 * M_PI);
  for (int i = 0; i < kNodes; ++i) {
    const double angle = 2.0 * M_PI * (i % kPerTraversal) / kPerTraversal;
    const SE2 pose(radius_m * std::cos(angle) + 0.5 * normal(rng),
                   radius_m * std::sin(angle) + 0.5 * normal(rng), angle + M_PI / 2);
    truth.push_back(pose);
    graph.poses.push_back(
        pose.Retract(Eigen::Vector3d(2.0 * normal(rng), 2.0 * normal(rng), 0.05 * normal(rng)))
            .ToPose2());
  }
  const Eigen::Matrix3d information = Eigen::Vector3d(100.0, 100.0, 400.0).asDiagonal();
  auto add_edge = [&](int a, int b) {
    graph.edges.push_back(
        PoseGraphEdge{a, b, truth[a].Between(truth[b]).ToPose2(), information, ClassifyEdge(a, b)});
  };
  for (int i = 0; i + 1 < kNodes; ++i) add_edge(i, i + 1);
  const int num_loops = kEdges - (kNodes - 1);
  const int candidates = kNodes - kPerTraversal;
  for (int k = 0; k < num_loops; ++k) {
    const int b =
        kPerTraversal + static_cast<int>(static_cast<int64_t>(k) * candidates / num_loops);
    add_edge(b - kPerTraversal, b);
  }
  DescriptorMatrixD descriptors(kNodes, kDescriptorDim);
  for (Eigen::Index i = 0; i < descriptors.size(); ++i) descriptors.data()[i] = normal(rng);
  PoseGraphSolverOptions options;
  options.linear_solver = solver;
  options.feature_weight = 5.0;
  options.function_tolerance = 0.0;  // always 15 iterations
  options.parameter_tolerance = 0.0;
  options.max_iterations = 15;
  PoseGraphSummary summary;
  for (auto _ : state) {
    PoseGraph work = graph;
    absl::StatusOr<PoseGraphSummary> result = SolvePoseGraph(options, &work, &descriptors);
    if (!result.ok()) {
      state.SkipWithError(std::string(result.status().message()).c_str());
      return;
    }
    summary = *std::move(result);
  }
  state.counters["iterations"] = summary.num_iterations;
  state.counters["edges"] = graph.num_edges();
  state.counters["final_cost"] = summary.final_cost;
}

const char* SolverName(LinearSolverType solver) {
  return solver == LinearSolverType::kCholmod ? "CHOLMOD" : "SimplicialLDLT";
}

void RegisterAll() {
  std::vector<LinearSolverType> solvers = {LinearSolverType::kSimplicialLdlt};
  if (CholmodAvailable()) solvers.push_back(LinearSolverType::kCholmod);
  const std::map<std::string, double> reference = ReadReferenceChi2();
  for (const char* file : kFiles) {
    if (!std::filesystem::exists(kDataDir + "/g2o/" + file) || !reference.count(file)) continue;
    for (const bool rotation_first : {false, true}) {
      for (LinearSolverType solver : solvers) {
        benchmark::RegisterBenchmark(
            (std::string("BM_SolveFile/") + file + "/" + SolverName(solver) +
             (rotation_first ? "/rotation_first" : "/own_init"))
                .c_str(),
            [file = std::string(file), solver, rotation_first,
             chi2 = reference.at(file)](benchmark::State& state) {
              BM_SolveFile(state, file, solver, rotation_first, chi2);
            })
            ->Unit(benchmark::kMillisecond)
            ->MinTime(0.3);
      }
    }
  }
  for (LinearSolverType solver : solvers) {
    benchmark::RegisterBenchmark(
        (std::string("BM_FeatureGraph5000/") + SolverName(solver)).c_str(),
        [solver](benchmark::State& state) { BM_FeatureGraph5000(state, solver); })
        ->Unit(benchmark::kMillisecond)
        ->MinTime(0.3);
  }
}

}  // namespace
}  // namespace flatvpr::pgo

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  flatvpr::pgo::RegisterAll();
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
