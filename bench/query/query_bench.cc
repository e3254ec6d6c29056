// Retrieval speed and recall: exact (blocked GEMV/GEMM), HNSW and FLANN on
// route-like 384-d descriptors.
//
//   bench_query [--data=sim|pseudo|walk] [benchmark flags]
//
// --data=sim (default): the synthetic multi-season world (core/sim/world.h);
//   the database is sessions 0..9 of the route concatenated (a multi-session
//   map, truncated to N rows) and the queries are frames of session 10.
// --data=pseudo: what a large FlatVPR map searches — the pseudo-descriptors of
//   ONE long synthetic route (route length = N metres, frames every ~1 m),
//   reconstructed by linear interpolation between raw anchors every 100 m at
//   the DB frames' arc lengths; queries are raw frames of a second session.
// --data=walk: a smooth random walk on the unit sphere (database) and
//   database rows perturbed by a fixed "season" shift plus noise (queries).
//
// Recall@10 is measured against ExactIndex over kNumQueries queries
// (recall_dist@10 also accepts an equally distant neighbour with another id).
// `speedup` = CPU time per query of single-threaded exact search over that of
// the method (HNSW and FLANN searches are single-threaded); thread CPU time is
// used so that other processes on the two cores do not skew the ratio. The
// exact benchmarks report wall-clock time (UseRealTime), threads = 0 meaning
// all OpenMP threads. Indexes are built once per configuration; HNSW is built
// with 2 insertion threads, so its graph (and recall) varies slightly between
// runs.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <map>
#include <memory>
#include <random>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include <benchmark/benchmark.h>

#include "core/map/anchors.h"
#include "core/map/route.h"
#include "core/map/sparse_map.h"
#include "core/query/exact_index.h"
#include "core/query/flann_index.h"
#include "core/query/hnsw_index.h"
#include "core/sim/world.h"

namespace flatvpr::query {
namespace {

constexpr int kDim = 384;
constexpr int kNumQueries = 200;
constexpr int kTopK = 10;
constexpr int kBatch = 256;

enum class Data { kSim, kPseudo, kWalk };
Data g_data = Data::kSim;

using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point since) {
  return std::chrono::duration<double>(Clock::now() - since).count();
}

// CPU time of the calling thread: robust to other processes competing for
// the two cores, and fair between single-threaded searches.
double ThreadCpuSeconds() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

struct Dataset {
  DescriptorMatrix database;  // N x kDim
  DescriptorMatrix queries;   // kBatch x kDim (the first kNumQueries score recall)
};

// A route-like random walk: x_{i+1} = normalize(x_i + step * e_i) on S^383.
Dataset MakeWalkDataset(int num_rows) {
  std::mt19937 rng(7);
  std::normal_distribution<float> normal(0.f, 1.f);
  Dataset data;
  data.database.resize(num_rows, kDim);
  Eigen::RowVectorXf x(kDim);
  for (int j = 0; j < kDim; ++j) x[j] = normal(rng);
  x.normalize();
  const float step = 0.03f;
  for (int i = 0; i < num_rows; ++i) {
    for (int j = 0; j < kDim; ++j) x[j] += step * normal(rng);
    x.normalize();
    data.database.row(i) = x;
  }
  Eigen::RowVectorXf season(kDim);
  for (int j = 0; j < kDim; ++j) season[j] = normal(rng);
  season *= 0.3f / season.norm();
  std::uniform_int_distribution<int> pick(0, num_rows - 1);
  data.queries.resize(kBatch, kDim);
  for (int m = 0; m < kBatch; ++m) {
    Eigen::RowVectorXf q = data.database.row(pick(rng)) + season;
    for (int j = 0; j < kDim; ++j) q[j] += 0.1f / std::sqrt(float{kDim}) * normal(rng);
    data.queries.row(m) = q.normalized();
  }
  return data;
}

Dataset MakeSimDataset(int num_rows) {
  sim::WorldOptions options;
  options.descriptor_dim = kDim;
  // 10 database sessions of ~1 frame per metre must cover num_rows frames
  // despite the skipped stretches of some sessions.
  options.route_length_m = num_rows / 9.0;
  options.num_sessions = 11;
  const auto start = Clock::now();
  absl::StatusOr<sim::World> world = sim::GenerateWorld(options);
  if (!world.ok()) {
    std::fprintf(stderr, "GenerateWorld failed: %s\n", world.status().ToString().c_str());
    std::exit(1);
  }
  std::fprintf(stderr, "[data] sim world, route %.0f m, generated in %.1f s\n",
               options.route_length_m, Seconds(start));
  Dataset data;
  data.database.resize(num_rows, kDim);
  int filled = 0;
  for (int s = 0; s < 10 && filled < num_rows; ++s) {
    const DescriptorMatrix& d = world->sessions[s].descriptors;
    const int take = std::min<int>(d.rows(), num_rows - filled);
    data.database.middleRows(filled, take) = d.topRows(take);
    filled += take;
  }
  if (filled < num_rows) {
    std::fprintf(stderr, "sim world too small: %d of %d rows\n", filled, num_rows);
    std::exit(1);
  }
  const DescriptorMatrix& query_session = world->sessions[10].descriptors;
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> pick(0, static_cast<int>(query_session.rows()) - 1);
  data.queries.resize(kBatch, kDim);
  for (int m = 0; m < kBatch; ++m) data.queries.row(m) = query_session.row(pick(rng));
  return data;
}

Dataset MakePseudoDataset(int num_rows) {
  sim::WorldOptions options;
  options.descriptor_dim = kDim;
  options.route_length_m = num_rows * 1.05;  // ~1 frame per metre, some to spare
  options.num_sessions = 2;
  options.num_sessions_with_gap = 0;
  const auto start = Clock::now();
  absl::StatusOr<sim::World> world = sim::GenerateWorld(options);
  if (!world.ok()) {
    std::fprintf(stderr, "GenerateWorld failed: %s\n", world.status().ToString().c_str());
    std::exit(1);
  }
  const Session& db = world->sessions[0];
  const std::vector<double> s_m = map::ArcLengths(db.poses);
  absl::StatusOr<std::vector<int>> anchors = map::SelectUniformAnchors(s_m, 100.0);
  absl::StatusOr<map::SparseMap> sparse =
      map::BuildSparseMap(db.poses, db.descriptors, *anchors, 0.25);
  if (!sparse.ok() || db.num_frames() < num_rows) {
    std::fprintf(stderr, "pseudo map failed (%d frames)\n", db.num_frames());
    std::exit(1);
  }
  Dataset data;
  data.database = sparse->ReconstructAt(std::vector<double>(s_m.begin(), s_m.begin() + num_rows));
  std::fprintf(stderr, "[data] pseudo-descriptors of a %.0f m route (%d anchors), %.1f s\n",
               options.route_length_m, sparse->num_anchors(), Seconds(start));
  const DescriptorMatrix& query_session = world->sessions[1].descriptors;
  std::mt19937 rng(11);
  std::uniform_int_distribution<int> pick(0, static_cast<int>(query_session.rows()) - 1);
  data.queries.resize(kBatch, kDim);
  for (int m = 0; m < kBatch; ++m) data.queries.row(m) = query_session.row(pick(rng));
  return data;
}

const Dataset& GetDataset(int num_rows) {
  static std::map<int, std::unique_ptr<Dataset>> cache;
  auto& slot = cache[num_rows];
  if (!slot) {
    switch (g_data) {
      case Data::kSim:
        slot = std::make_unique<Dataset>(MakeSimDataset(num_rows));
        break;
      case Data::kPseudo:
        slot = std::make_unique<Dataset>(MakePseudoDataset(num_rows));
        break;
      case Data::kWalk:
        slot = std::make_unique<Dataset>(MakeWalkDataset(num_rows));
        break;
    }
  }
  return *slot;
}

// num_threads 0 = all OpenMP threads (2 on the project machines).
const ExactIndex& GetExact(int num_rows, int num_threads = 0) {
  static std::map<std::pair<int, int>, std::unique_ptr<ExactIndex>> cache;
  auto& slot = cache[{num_rows, num_threads}];
  if (!slot) {
    ExactIndexOptions options;
    options.num_threads = num_threads;
    slot = std::make_unique<ExactIndex>(
        *ExactIndex::BuildView(GetDataset(num_rows).database, options));
  }
  return *slot;
}

struct GroundTruth {
  std::vector<std::vector<Neighbor>> top_k;  // per query, exact
  double exact_cpu_ms = 0.0;                 // mean single-query CPU time, 1 thread
};

const GroundTruth& GetGroundTruth(int num_rows) {
  static std::map<int, std::unique_ptr<GroundTruth>> cache;
  auto& slot = cache[num_rows];
  if (!slot) {
    slot = std::make_unique<GroundTruth>();
    const ExactIndex& exact = GetExact(num_rows, /*num_threads=*/1);
    const Dataset& data = GetDataset(num_rows);
    const double start = ThreadCpuSeconds();
    for (int m = 0; m < kNumQueries; ++m) {
      slot->top_k.push_back(*exact.Search(data.queries.row(m).data(), kTopK));
    }
    slot->exact_cpu_ms = 1e3 * (ThreadCpuSeconds() - start) / kNumQueries;
  }
  return *slot;
}

// recall@10: |approx ids ∩ exact ids| / 10. recall_dist@10 also counts a
// returned neighbour whose distance ties the exact 10th distance (within
// float rounding), i.e. an equally good answer with another id.
void RecallAtK(const std::vector<std::vector<Neighbor>>& approx, const GroundTruth& truth,
               double* recall, double* recall_dist) {
  int hits = 0;
  int dist_hits = 0;
  int total = 0;
  for (size_t m = 0; m < truth.top_k.size(); ++m) {
    std::set<int> ids;
    for (const Neighbor& n : truth.top_k[m]) ids.insert(n.id);
    const float kth = truth.top_k[m].back().distance_sq;
    for (const Neighbor& n : approx[m]) {
      hits += static_cast<int>(ids.count(n.id));
      dist_hits += ids.count(n.id) > 0 || n.distance_sq <= kth * (1.f + 1e-5f) ? 1 : 0;
    }
    total += static_cast<int>(truth.top_k[m].size());
  }
  *recall = static_cast<double>(hits) / total;
  *recall_dist = static_cast<double>(dist_hits) / total;
}

// Runs `search(m)` over the recall queries and sets recall@10 and the
// speed-up over single-threaded exact search, by thread CPU time per query
// (`cpu_ms_per_query` is the method's, measured in the benchmark loop).
template <typename SearchFn>
void SetRecallCounters(benchmark::State& state, int num_rows, double cpu_ms_per_query,
                       SearchFn search) {
  const GroundTruth& truth = GetGroundTruth(num_rows);
  std::vector<std::vector<Neighbor>> results;
  for (int m = 0; m < kNumQueries; ++m) results.push_back(search(m));
  double recall = 0.0;
  double recall_dist = 0.0;
  RecallAtK(results, truth, &recall, &recall_dist);
  state.counters["recall@10"] = recall;
  state.counters["recall_dist@10"] = recall_dist;
  state.counters["cpu_ms"] = cpu_ms_per_query;
  state.counters["exact1_cpu_ms"] = truth.exact_cpu_ms;
  state.counters["speedup"] = truth.exact_cpu_ms / cpu_ms_per_query;
}

// Args: rows, OpenMP threads (0 = all).
void BM_ExactSingle(benchmark::State& state) {
  const int num_rows = static_cast<int>(state.range(0));
  const Dataset& data = GetDataset(num_rows);
  const ExactIndex& exact = GetExact(num_rows, static_cast<int>(state.range(1)));
  int m = 0;
  for (auto _ : state) {
    auto result = exact.Search(data.queries.row(m).data(), kTopK);
    benchmark::DoNotOptimize(result);
    m = (m + 1) % kNumQueries;
  }
  state.SetItemsProcessed(state.iterations());
}

void BM_ExactBatch(benchmark::State& state) {
  const int num_rows = static_cast<int>(state.range(0));
  const Dataset& data = GetDataset(num_rows);
  const ExactIndex& exact = GetExact(num_rows, static_cast<int>(state.range(1)));
  for (auto _ : state) {
    auto result = exact.SearchBatch(data.queries, kTopK);
    benchmark::DoNotOptimize(result);
  }
  state.SetItemsProcessed(state.iterations() * data.queries.rows());  // queries/s
}

const HnswIndex& GetHnsw(int num_rows, int M, int ef_construction, double* build_s) {
  static std::map<std::tuple<int, int, int>, std::pair<std::unique_ptr<HnswIndex>, double>> cache;
  auto& slot = cache[{num_rows, M, ef_construction}];
  if (!slot.first) {
    HnswIndexOptions options;
    options.M = M;
    options.ef_construction = ef_construction;
    options.build_threads = 2;  // concurrent insertion: graph not bit-reproducible
    const auto start = Clock::now();
    slot.first =
        std::make_unique<HnswIndex>(*HnswIndex::Build(GetDataset(num_rows).database, options));
    slot.second = Seconds(start);
    std::fprintf(stderr, "[hnsw] %d rows, M %d, ef_construction %d built in %.1f s\n", num_rows,
                 M, ef_construction, slot.second);
  }
  *build_s = slot.second;
  return *slot.first;
}

// Args: rows, M, ef_search, ef_construction.
void BM_HnswSingle(benchmark::State& state) {
  const int num_rows = static_cast<int>(state.range(0));
  const int ef = static_cast<int>(state.range(2));
  const Dataset& data = GetDataset(num_rows);
  double build_s = 0.0;
  const HnswIndex& hnsw = GetHnsw(num_rows, static_cast<int>(state.range(1)),
                                  static_cast<int>(state.range(3)), &build_s);
  int m = 0;
  const double cpu_start = ThreadCpuSeconds();
  for (auto _ : state) {
    auto result = hnsw.Search(data.queries.row(m).data(), kTopK, ef);
    benchmark::DoNotOptimize(result);
    m = (m + 1) % kNumQueries;
  }
  const double cpu_ms = 1e3 * (ThreadCpuSeconds() - cpu_start) / state.iterations();
  state.SetItemsProcessed(state.iterations());
  SetRecallCounters(state, num_rows, cpu_ms,
                    [&](int q) { return *hnsw.Search(data.queries.row(q).data(), kTopK, ef); });
  state.counters["build_s"] = build_s;
}

const FlannIndex& GetFlann(int num_rows, FlannIndexOptions::Algorithm algorithm, double* build_s) {
  static std::map<std::pair<int, int>, std::pair<std::unique_ptr<FlannIndex>, double>> cache;
  auto& slot = cache[{num_rows, static_cast<int>(algorithm)}];
  if (!slot.first) {
    FlannIndexOptions options;
    options.algorithm = algorithm;
    const auto start = Clock::now();
    slot.first =
        std::make_unique<FlannIndex>(*FlannIndex::Build(GetDataset(num_rows).database, options));
    slot.second = Seconds(start);
    std::fprintf(stderr, "[flann] %d rows, algorithm %d built in %.1f s\n", num_rows,
                 static_cast<int>(algorithm), slot.second);
  }
  *build_s = slot.second;
  return *slot.first;
}

void BM_FlannSingle(benchmark::State& state, FlannIndexOptions::Algorithm algorithm) {
  const int num_rows = static_cast<int>(state.range(0));
  const int checks = static_cast<int>(state.range(1));
  const Dataset& data = GetDataset(num_rows);
  double build_s = 0.0;
  const FlannIndex& flann = GetFlann(num_rows, algorithm, &build_s);
  int m = 0;
  const double cpu_start = ThreadCpuSeconds();
  for (auto _ : state) {
    auto result = flann.Search(data.queries.row(m).data(), kTopK, checks);
    benchmark::DoNotOptimize(result);
    m = (m + 1) % kNumQueries;
  }
  const double cpu_ms = 1e3 * (ThreadCpuSeconds() - cpu_start) / state.iterations();
  state.SetItemsProcessed(state.iterations());
  SetRecallCounters(state, num_rows, cpu_ms, [&](int q) {
    return *flann.Search(data.queries.row(q).data(), kTopK, checks);
  });
  state.counters["build_s"] = build_s;
}

void BM_FlannKdTree(benchmark::State& state) {
  BM_FlannSingle(state, FlannIndexOptions::Algorithm::kKdTreeForest);
}
void BM_FlannKMeans(benchmark::State& state) {
  BM_FlannSingle(state, FlannIndexOptions::Algorithm::kKMeansTree);
}

// Multi-threaded: wall-clock time is the figure of merit (UseRealTime).
BENCHMARK(BM_ExactSingle)
    ->Args({50000, 0})
    ->Args({50000, 1})
    ->Args({200000, 0})
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ExactBatch)
    ->Args({50000, 0})
    ->Args({50000, 1})
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_HnswSingle)
    ->ArgsProduct({{200000}, {16}, {16, 32, 64, 128, 256, 512, 1024, 2048}, {200}})
    ->ArgsProduct({{200000}, {48}, {64, 128, 256, 512, 1024}, {200}})
    ->ArgsProduct({{200000}, {32}, {256, 512, 1024}, {800}})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FlannKdTree)->ArgsProduct({{200000}, {128, 512, 2048}})->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_FlannKMeans)->ArgsProduct({{200000}, {128, 512, 2048}})->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace flatvpr::query

int main(int argc, char** argv) {
  // Our own flag first; the rest goes to Google Benchmark.
  std::vector<char*> args;
  for (int i = 0; i < argc; ++i) {
    using flatvpr::query::Data;
    if (std::strcmp(argv[i], "--data=walk") == 0) {
      flatvpr::query::g_data = Data::kWalk;
    } else if (std::strcmp(argv[i], "--data=sim") == 0) {
      flatvpr::query::g_data = Data::kSim;
    } else if (std::strcmp(argv[i], "--data=pseudo") == 0) {
      flatvpr::query::g_data = Data::kPseudo;
    } else {
      args.push_back(argv[i]);
    }
  }
  int bench_argc = static_cast<int>(args.size());
  benchmark::Initialize(&bench_argc, args.data());
  if (benchmark::ReportUnrecognizedArguments(bench_argc, args.data())) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
