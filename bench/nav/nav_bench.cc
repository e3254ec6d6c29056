// Active navigation (core/nav). FlatQP (flat_qp.h, issue 16): one plan with
// the default options (N = 10, Δt = 0.2 s, 20 variables, 20 cones Q³) from
// rest toward a target 3 m away (the limits partly active) and 30 m away
// (the speed limit active from step 8 on). The target: ≤ 1 ms per plan (the
// paper's ECOS: 1–2 ms). Counters: interior-point iterations, the terminal
// distance, optimal (1/0). Also the horizon's effect at 30 m (N = 10, 25, 50).
//
//   build/bench/nav/bench_nav --benchmark_filter=FlatTrajectory
#include <benchmark/benchmark.h>

#include <Eigen/Core>

#include "core/nav/flat_qp.h"
#include "core/nav/socp.h"

namespace flatvpr::nav {
namespace {

void RecordPlan(benchmark::State& state, const FlatQpPlan& plan) {
  state.counters["iterations"] = plan.iterations;
  state.counters["terminal_m"] = plan.terminal_distance_m;
  state.counters["optimal"] = plan.status == SocpStatus::kOptimal ? 1.0 : 0.0;
}

// Plans from (1, 2) at rest toward a target `distance_m` away along a diagonal.
void PlanRepeatedly(benchmark::State& state, double distance_m, const FlatQpOptions& options) {
  const Eigen::Vector2d start(1.0, 2.0);
  const Eigen::Vector2d target = start + distance_m * Eigen::Vector2d(0.6, 0.8);
  absl::StatusOr<FlatQpPlan> plan;
  for (auto _ : state) {
    plan = PlanFlatTrajectory(start, Eigen::Vector2d::Zero(), target, options);
    benchmark::DoNotOptimize(plan);
  }
  if (!plan.ok()) {
    state.SkipWithError(std::string(plan.status().message()).c_str());
    return;
  }
  RecordPlan(state, *plan);
}

// Arg: the target's distance, metres.
void BM_PlanFlatTrajectory(benchmark::State& state) {
  PlanRepeatedly(state, static_cast<double>(state.range(0)), FlatQpOptions());
}
BENCHMARK(BM_PlanFlatTrajectory)
    ->ArgName("target_m")
    ->Arg(3)
    ->Arg(30)
    ->Unit(benchmark::kMicrosecond);

// Arg: the horizon N; the target 30 m away.
void BM_PlanFlatTrajectoryHorizon(benchmark::State& state) {
  FlatQpOptions options;
  options.horizon_steps = static_cast<int>(state.range(0));
  PlanRepeatedly(state, 30.0, options);
}
BENCHMARK(BM_PlanFlatTrajectoryHorizon)
    ->ArgName("steps")
    ->Arg(10)
    ->Arg(25)
    ->Arg(50)
    ->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace flatvpr::nav

BENCHMARK_MAIN();
