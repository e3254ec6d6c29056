// Speed of the sparse map's hot paths (targets in the issue: ReconstructAt of
// a 5 km map at 1 m, D = 384, ≤ 20 ms).
//
//   build/bench/map/bench_map --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <random>
#include <vector>

#include "core/map/route.h"
#include "core/map/sparse_map.h"

namespace flatvpr::map {
namespace {

constexpr double kRouteLengthM = 5000.0;
constexpr double kAnchorSpacingM = 100.0;
constexpr int kDescriptorDim = 384;

// A 5 km straight route with anchors every 100 m and seeded random
// descriptors (the values do not affect the speed).
SparseMap MakeMap() {
  std::vector<Pose2> poses;
  for (int i = 0; i <= static_cast<int>(kRouteLengthM); ++i) poses.push_back({1.0 * i, 0.0, 0.0});
  Route polyline = *Route::Create(poses);
  std::vector<Anchor> anchors;
  for (double s = 0.0; s <= kRouteLengthM; s += kAnchorSpacingM) {
    anchors.push_back({static_cast<int>(s), {s, 0.0, 0.0}, s});
  }
  std::mt19937 rng(42);
  std::normal_distribution<float> normal;
  DescriptorMatrix z(static_cast<Eigen::Index>(anchors.size()), kDescriptorDim);
  for (Eigen::Index i = 0; i < z.size(); ++i) z.data()[i] = normal(rng);
  return *SparseMap::Create(std::move(anchors), std::move(z), std::move(polyline));
}

void BM_ReconstructAt5kmEveryMetre(benchmark::State& state) {
  const SparseMap map = MakeMap();
  std::vector<double> s(5000);
  for (size_t i = 0; i < s.size(); ++i) s[i] = i * (kRouteLengthM / s.size());
  for (auto _ : state) {
    DescriptorMatrix rows = map.ReconstructAt(s);
    benchmark::DoNotOptimize(rows.data());
  }
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(s.size()));
}
BENCHMARK(BM_ReconstructAt5kmEveryMetre)->Unit(benchmark::kMillisecond);

void BM_NearestOnAllSegments(benchmark::State& state) {
  const SparseMap map = MakeMap();
  std::mt19937 rng(7);
  std::normal_distribution<float> normal;
  Eigen::VectorXf q(kDescriptorDim);
  for (int j = 0; j < kDescriptorDim; ++j) q[j] = normal(rng);
  for (auto _ : state) {
    double best = 1e300;
    for (int segment = 0; segment < map.num_segments(); ++segment) {
      const SegmentPoint point = map.NearestOnSegment(segment, q.data());
      if (point.squared_distance < best) best = point.squared_distance;
    }
    benchmark::DoNotOptimize(best);
  }
  state.SetItemsProcessed(state.iterations() * map.num_segments());
}
BENCHMARK(BM_NearestOnAllSegments)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace flatvpr::map

BENCHMARK_MAIN();
