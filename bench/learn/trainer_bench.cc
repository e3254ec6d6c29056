// Trainer speed at the paper's size: 5,000 frames × 384-d, H = 512, all
// losses on. Target: 500 epochs ≤ 120 s on the 2-core dev machine
// (≈ 240 ms/epoch). BM_TrainEpoch reports one epoch (manual time: the
// second of two epochs, so set-up and evaluation passes are excluded) with
// ms_per_epoch, projected_500_epochs_s and GFLOP/s counters; the other
// benchmarks time the phases of one 1024-row minibatch. cpu_ms_per_epoch is
// the process CPU time of that epoch (all threads).

#include <benchmark/benchmark.h>

#include <cmath>
#include <ctime>
#include <random>
#include <vector>

#include "core/learn/adapter.h"
#include "core/learn/losses.h"
#include "core/learn/trainer.h"

namespace flatvpr::learn {
namespace {

constexpr int kFrames = 5000;
constexpr int kDim = 384;
constexpr int kHidden = 512;
constexpr int kAnchorEveryFrames = 100;  // 100 m at ~1 m per frame
constexpr int kBatchRows = 1024;

// Smooth random data: unit descriptors mixing sinusoids of arc length along
// random directions, on a gently winding route.
TrainingSession SmoothSession() {
  std::mt19937_64 rng(42);
  std::normal_distribution<float> normal(0.0f, 1.0f);
  constexpr int kComponents = 24;
  Eigen::MatrixXf directions(kComponents, kDim);
  for (int k = 0; k < kComponents; ++k) {
    for (int d = 0; d < kDim; ++d) directions(k, d) = normal(rng);
  }
  TrainingSession session;
  session.descriptors.resize(kFrames, kDim);
  double x_m = 0.0, y_m = 0.0;
  for (int i = 0; i < kFrames; ++i) {
    const double s_m = static_cast<double>(i);
    const double heading = s_m / 300.0 + 0.5 * std::sin(s_m / 90.0);
    if (i > 0) {
      x_m += std::cos(heading);
      y_m += std::sin(heading);
    }
    session.arc_length_m.push_back(s_m);
    session.poses.push_back({x_m, y_m, heading});
    Eigen::RowVectorXf f = Eigen::RowVectorXf::Zero(kDim);
    for (int k = 0; k < kComponents; ++k) {
      f += static_cast<float>(std::sin(2.0 * M_PI * s_m / (60.0 + 13.0 * k) + k)) *
           directions.row(k);
    }
    session.descriptors.row(i) = f / f.norm();
  }
  for (int a = 0; a < kFrames - 1; a += kAnchorEveryFrames) session.anchor_indices.push_back(a);
  session.anchor_indices.push_back(kFrames - 1);
  return session;
}

const std::vector<TrainingSession>& Sessions() {
  static const std::vector<TrainingSession> sessions = {SmoothSession()};
  return sessions;
}

AdapterConfig BenchConfig() {
  AdapterConfig config;
  config.descriptor_dim = kDim;
  config.hidden_dim = kHidden;
  return config;
}

void BM_TrainEpoch(benchmark::State& state) {
  TrainerOptions options;
  options.epochs = 2;
  options.num_threads = static_cast<int>(state.range(0));
  double gflops = 0.0;
  double epoch_s = 0.0;
  double epoch_cpu_s = 0.0;
  for (auto _ : state) {
    Adapter adapter = Adapter::Initialize(BenchConfig(), 1);
    // Process CPU time at the end of each epoch: on a shared machine the CPU
    // time of a 1-thread run is a steadier estimate than its wall time.
    std::vector<std::clock_t> cpu_at_epoch;
    absl::StatusOr<TrainingSummary> summary =
        TrainAdapter(Sessions(), options, &adapter,
                     [&cpu_at_epoch](const EpochStats&) { cpu_at_epoch.push_back(std::clock()); });
    if (!summary.ok() || summary->history.size() != 2) {
      state.SkipWithError("training failed");
      return;
    }
    epoch_s = summary->history[1].elapsed_s - summary->history[0].elapsed_s;
    gflops = summary->gflops_per_s;
    epoch_cpu_s = static_cast<double>(cpu_at_epoch[1] - cpu_at_epoch[0]) / CLOCKS_PER_SEC;
    state.SetIterationTime(epoch_s);
  }
  state.counters["ms_per_epoch"] = epoch_s * 1e3;
  state.counters["projected_500_epochs_s"] = epoch_s * 500.0;
  state.counters["cpu_ms_per_epoch"] = epoch_cpu_s * 1e3;
  state.counters["GFLOPs"] = gflops;
}
BENCHMARK(BM_TrainEpoch)
    ->Arg(0)
    ->Arg(1)
    ->UseManualTime()
    ->Iterations(2)
    ->Unit(benchmark::kMillisecond);

DescriptorMatrix BatchRows() { return Sessions().front().descriptors.topRows(kBatchRows); }

void BM_ForwardTrainBatch(benchmark::State& state) {
  const Adapter adapter = Adapter::Initialize(BenchConfig(), 1);
  const DescriptorMatrix f = BatchRows();
  DescriptorMatrix z;
  Adapter::Workspace workspace;
  for (auto _ : state) {
    adapter.ForwardTrain(f, &z, &workspace);
    benchmark::DoNotOptimize(z.data());
  }
}
BENCHMARK(BM_ForwardTrainBatch)->Unit(benchmark::kMillisecond);

void BM_BackwardBatch(benchmark::State& state) {
  const Adapter adapter = Adapter::Initialize(BenchConfig(), 1);
  const DescriptorMatrix f = BatchRows();
  DescriptorMatrix z;
  Adapter::Workspace workspace;
  adapter.ForwardTrain(f, &z, &workspace);
  const DescriptorMatrix dloss_dz = DescriptorMatrix::Constant(z.rows(), z.cols(), 1e-3f);
  Adapter::Gradients grads = Adapter::Gradients::Zero(adapter.config());
  for (auto _ : state) {
    adapter.Backward(workspace, dloss_dz, &grads);
    benchmark::DoNotOptimize(grads.w1.data());
  }
}
BENCHMARK(BM_BackwardBatch)->Unit(benchmark::kMillisecond);

void BM_LossesBatch(benchmark::State& state) {
  const LossOptions options;
  const DescriptorMatrix f = BatchRows();
  const DescriptorMatrix z = 0.9f * f;
  LossBatch batch;
  for (int a = 0; a + kAnchorEveryFrames < kBatchRows; a += kAnchorEveryFrames) {
    for (int t = a + 1; t < a + kAnchorEveryFrames; ++t) {
      batch.flatness_targets.push_back(
          {t, a, a + kAnchorEveryFrames, static_cast<double>(t - a) / kAnchorEveryFrames});
    }
  }
  std::mt19937_64 rng(3);
  for (int k = 0; k < options.keep_pairs_per_batch; ++k) {
    batch.keep_pairs.push_back(
        {static_cast<int>(rng() % kBatchRows), static_cast<int>(rng() % kBatchRows)});
  }
  for (int k = 0; k < options.triplets_per_batch; ++k) {
    const int a = static_cast<int>(rng() % (kBatchRows - 200));
    batch.triplets.push_back({a, a + 3, a + 150});
  }
  DescriptorMatrix dloss_dz(z.rows(), z.cols());
  for (auto _ : state) {
    dloss_dz.setZero();
    const LossTerms terms = ComputeLosses<float>(z, f, batch, options, &dloss_dz);
    benchmark::DoNotOptimize(terms.total);
  }
}
BENCHMARK(BM_LossesBatch)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace flatvpr::learn

BENCHMARK_MAIN();
