// NextAction of the learned navigation policies at the paper's sizes
// (issue 16: ≤ 1 ms for FlatDQN and FlatDM): the stacked PCA-256 observation
// of 3 landings (768 values), hidden layers of 256, 7 actions. The networks
// are barely trained (the time of a forward pass does not depend on the
// weights); the observation is built from random encoded frames.
#include <benchmark/benchmark.h>

#include <optional>
#include <random>
#include <vector>

#include "core/nav/observation.h"
#include "core/nav/route_env.h"
#include "core/policy/diffusion_policy.h"
#include "core/policy/dqn.h"

namespace flatvpr::policy {
namespace {

constexpr int kFrames = 2000;
constexpr int kDescriptorDim = 384;

// A random route of kFrames frames, its environment and encoded frames.
struct Setup {
  std::vector<Pose2> poses;
  DescriptorMatrix descriptors;
  nav::SessionDetections detections;
  std::optional<nav::RouteEnvironment> env;
  std::optional<nav::ObservationEncoder> encoder;
  DescriptorMatrix encoded;
  Setup() {
    std::mt19937 rng(5);
    std::normal_distribution<float> normal;
    descriptors.resize(kFrames, kDescriptorDim);
    detections.num_poles = 1;
    detections.begin.push_back(0);
    for (int f = 0; f < kFrames; ++f) {
      poses.push_back({static_cast<double>(f), 0.0, 0.0});
      for (int j = 0; j < kDescriptorDim; ++j) descriptors(f, j) = normal(rng);
      if (f == 500) detections.detections.push_back({0, 0.9f});
      detections.begin.push_back(static_cast<int>(detections.detections.size()));
    }
    env = *nav::RouteEnvironment::Create(poses, detections);
    encoder = *nav::ObservationEncoder::Fit(descriptors);
    encoded = *encoder->Encode(descriptors);
  }
};

void BM_FlatDqnNextAction(benchmark::State& state) {
  Setup setup;
  DqnOptions options;
  options.episodes = 1;
  options.max_episode_steps = 5;
  absl::StatusOr<DqnPolicy> policy =
      DqnPolicy::Train(*setup.env, *setup.encoder, setup.encoded, options);
  if (!policy.ok()) {
    state.SkipWithError(std::string(policy.status().message()).c_str());
    return;
  }
  const std::vector<int> landings = {100, 105, 125};
  for (auto _ : state) benchmark::DoNotOptimize(policy->Act(setup.encoded, landings));
}
BENCHMARK(BM_FlatDqnNextAction)->Unit(benchmark::kMicrosecond);

void BM_FlatDmNextAction(benchmark::State& state) {
  Setup setup;
  FlatDmOptions options;
  options.episodes = 2;
  options.diffusion.gradient_steps = 1;
  absl::StatusOr<FlatDmPolicy> policy =
      FlatDmPolicy::Train(*setup.env, *setup.encoder, setup.encoded, options);
  if (!policy.ok()) {
    state.SkipWithError(std::string(policy.status().message()).c_str());
    return;
  }
  const std::vector<int> landings = {100, 105, 125};
  for (auto _ : state) benchmark::DoNotOptimize(policy->Act(setup.encoded, landings));
}
BENCHMARK(BM_FlatDmNextAction)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace flatvpr::policy

BENCHMARK_MAIN();
