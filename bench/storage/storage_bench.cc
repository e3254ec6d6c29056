// Reads while large uploads commit (issue 13: with one connection behind one
// mutex, a 30 MB upload's commit held GetSession up to 249 ms). A writer
// thread stores and deletes a 20,000-frame 384-d session (30.7 MB of
// descriptors) in a loop; the benchmark reads one session's info every 5 ms,
// as a polling client would, and reports the read latency's p50, p99 and
// maximum. Arg = reader connections: 0 is the old behaviour (reads share the
// writer's connection), 4 the server's default.
//
//   build/bench/storage/bench_storage
#include <benchmark/benchmark.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "storage/repository.h"

namespace flatvpr::storage {
namespace {

using Clock = std::chrono::steady_clock;

Session MakeSession(int n, int dim) {
  Session session;
  std::mt19937 rng(3);
  std::normal_distribution<float> normal;
  session.descriptors.resize(n, dim);
  for (Eigen::Index i = 0; i < session.descriptors.size(); ++i) {
    session.descriptors.data()[i] = normal(rng);
  }
  for (int i = 0; i < n; ++i) {
    session.timestamps_s.push_back(0.5 * i);
    session.poses.push_back({1.0 * i, 0.0, 0.0});
  }
  return session;
}

void BM_GetSessionInfoWhileUploadsCommit(benchmark::State& state) {
  const std::string path =
      "/tmp/flatvpr_bench_storage_" + std::to_string(::getpid()) + "_" +
      std::to_string(state.range(0)) + ".db";
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path + suffix).c_str());
  {
    RepositoryOptions options;
    options.reader_connections = static_cast<int>(state.range(0));
    std::unique_ptr<Repository> repo = *Repository::Open(path, options);
    const Session small = MakeSession(10, 384);
    const SessionId probe = *repo->CreateSession({"probe", "", 384, std::nullopt}, small);
    const Session big = MakeSession(20000, 384);
    std::atomic<bool> stop{false};
    std::atomic<int> commits{0};
    std::thread writer([&] {
      while (!stop.load()) {
        absl::StatusOr<SessionId> id = repo->CreateSession({"big", "", 384, std::nullopt}, big);
        if (id.ok()) {
          ++commits;
          (void)repo->DeleteSession(*id);
        }
      }
    });
    while (commits.load() == 0) std::this_thread::sleep_for(std::chrono::milliseconds(10));
    std::vector<double> latency_ms;
    for (auto _ : state) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
      const Clock::time_point start = Clock::now();
      benchmark::DoNotOptimize(repo->GetSessionInfo(probe));
      latency_ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - start).count());
    }
    stop = true;
    writer.join();
    std::sort(latency_ms.begin(), latency_ms.end());
    const auto at = [&](double q) {
      return latency_ms[std::min(latency_ms.size() - 1, static_cast<size_t>(q * latency_ms.size()))];
    };
    state.counters["p50_ms"] = at(0.5);
    state.counters["p99_ms"] = at(0.99);
    state.counters["max_ms"] = latency_ms.back();
    state.counters["commits"] = commits.load();
  }
  for (const char* suffix : {"", "-wal", "-shm", ".lock"}) std::remove((path + suffix).c_str());
}
BENCHMARK(BM_GetSessionInfoWhileUploadsCommit)
    ->Arg(0)
    ->Arg(4)
    ->Iterations(300)
    ->UseRealTime()
    ->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace flatvpr::storage

BENCHMARK_MAIN();
