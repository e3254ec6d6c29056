// Benchmarks of the M-step's hot loop: the adapter's training pass.
//
//   ./bench_learn --benchmark_min_time=1
//
// FLOP counts cover the GEMMs that run: forward 2·N·(D·H + H·H + H·D);
// backward 2·N·(3·D·H + 2·H·H) (the three weight gradients and the two hidden
// activations' gradients; dL/df is not requested). LayerNorm, GELU and their
// backward passes are not counted.

#include <benchmark/benchmark.h>

#include <random>

#include "core/learn/adapter.h"

namespace flatvpr::learn {
namespace {

DescriptorMatrix RandomBatch(int rows, int cols, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> normal;
  DescriptorMatrix m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = normal(rng);
  return m;
}

double ForwardFlops(int64_t rows, int64_t descriptor_dim, int64_t hidden_dim) {
  return 2.0 * rows * (2 * descriptor_dim * hidden_dim + hidden_dim * hidden_dim);
}
double BackwardFlops(int64_t rows, int64_t descriptor_dim, int64_t hidden_dim) {
  return 2.0 * rows * (3 * descriptor_dim * hidden_dim + 2 * hidden_dim * hidden_dim);
}

AdapterConfig BenchConfig(const benchmark::State& state) {
  AdapterConfig config;
  config.descriptor_dim = static_cast<int>(state.range(1));
  config.hidden_dim = static_cast<int>(state.range(2));
  return config;
}

void BM_AdapterForwardBackward(benchmark::State& state) {
  const int rows = static_cast<int>(state.range(0));
  const AdapterConfig config = BenchConfig(state);
  const Adapter adapter = Adapter::Initialize(config, 1);
  const DescriptorMatrix f = RandomBatch(rows, config.descriptor_dim, 2);
  const DescriptorMatrix dloss_dz = RandomBatch(rows, config.descriptor_dim, 3);
  Adapter::Workspace workspace;
  Adapter::Gradients grads = Adapter::Params::Zero(config);
  DescriptorMatrix z;
  for (auto _ : state) {
    adapter.ForwardTrain(f, &z, &workspace);
    adapter.Backward(workspace, dloss_dz, &grads);
    benchmark::DoNotOptimize(grads.w1.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * rows);
  state.counters["FLOP/s"] = benchmark::Counter(
      ForwardFlops(rows, config.descriptor_dim, config.hidden_dim) +
          BackwardFlops(rows, config.descriptor_dim, config.hidden_dim),
      benchmark::Counter::kIsIterationInvariantRate, benchmark::Counter::OneK::kIs1000);
}
BENCHMARK(BM_AdapterForwardBackward)
    ->ArgNames({"N", "D", "H"})
    ->Args({1024, 384, 512})
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

void BM_AdapterForwardTrain(benchmark::State& state) {
  const int rows = static_cast<int>(state.range(0));
  const AdapterConfig config = BenchConfig(state);
  const Adapter adapter = Adapter::Initialize(config, 1);
  const DescriptorMatrix f = RandomBatch(rows, config.descriptor_dim, 2);
  Adapter::Workspace workspace;
  DescriptorMatrix z;
  for (auto _ : state) {
    adapter.ForwardTrain(f, &z, &workspace);
    benchmark::DoNotOptimize(z.data());
    benchmark::ClobberMemory();
  }
  state.SetItemsProcessed(state.iterations() * rows);
  state.counters["FLOP/s"] = benchmark::Counter(
      ForwardFlops(rows, config.descriptor_dim, config.hidden_dim),
      benchmark::Counter::kIsIterationInvariantRate, benchmark::Counter::OneK::kIs1000);
}
BENCHMARK(BM_AdapterForwardTrain)
    ->ArgNames({"N", "D", "H"})
    ->Args({1024, 384, 512})
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace flatvpr::learn

BENCHMARK_MAIN();
