// `flatvpr bench-query`: a bounded, loopback-only load generator for
// QueryPlace. N connections (each its own channel and TCP connection, driven
// by its own thread through a completion queue) keep M calls in flight each,
// until `count` queries have completed or `duration_s` has passed.
#include <grpcpp/create_channel.h>
#include <grpcpp/grpcpp.h>
#include <grpcpp/security/credentials.h>
#include <grpcpp/support/channel_arguments.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/cli_commands.h"
#include "client/client.h"
#include "client/grpc_status.h"
#include "client/percentile.h"
#include "client/target.h"
#include "core/io/npy.h"

namespace flatvpr::client::cli {
namespace {

using Clock = std::chrono::steady_clock;

// Hard limits, whatever the flags say: the generator is for this machine.
constexpr int kMaxConnections = 64;
constexpr int kMaxInFlight = 256;
constexpr int64_t kMaxCount = 10'000'000;
constexpr double kMaxDurationS = 300.0;

// One outstanding call.
struct Call {
  grpc::ClientContext context;
  v1::QueryPlaceResponse response;
  grpc::Status status;
  std::unique_ptr<grpc::ClientAsyncResponseReader<v1::QueryPlaceResponse>> reader;
  Clock::time_point start;
  bool counted = false;
};

// What one connection's thread measured.
struct WorkerResult {
  std::vector<double> latencies_us;
  int64_t completed = 0;  // successful calls, warm-up included
  int64_t errors = 0;
  grpc::Status first_error;
};

}  // namespace

absl::Status RunBenchQuery(const GlobalOptions& global, const BenchQueryOptions& options) {
  if (!IsLoopbackTarget(global.server)) {
    return absl::PermissionDeniedError(absl::StrCat(
        "bench-query only targets this machine (127.0.0.1 / localhost / [::1]); refusing '",
        global.server, "'"));
  }
  if (!global.tls_ca_path.empty()) {
    return absl::InvalidArgumentError("bench-query measures plaintext loopback calls; drop --tls-ca");
  }
  if (options.connections < 1 || options.connections > kMaxConnections || options.in_flight < 1 ||
      options.in_flight > kMaxInFlight || options.count < 1 || options.count > kMaxCount ||
      !(options.duration_s > 0) || options.duration_s > kMaxDurationS || options.warmup < 0 ||
      options.k < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("bench-query bounds: 1 <= connections <= ", kMaxConnections,
                     ", 1 <= in-flight <= ", kMaxInFlight, ", 1 <= count <= ", kMaxCount,
                     ", 0 < duration-s <= ", kMaxDurationS, ", warmup >= 0, k >= 1"));
  }
  v1::SearchMode mode = v1::SEARCH_MODE_DENSE;
  if (options.mode == "segment") {
    mode = v1::SEARCH_MODE_SEGMENT;
  } else if (options.mode == "anchors") {
    mode = v1::SEARCH_MODE_ANCHORS;
  } else if (options.mode != "dense") {
    return absl::InvalidArgumentError(absl::StrCat("unknown search mode '", options.mode, "'"));
  }
  absl::StatusOr<DescriptorMatrix> queries = io::ReadNpyMatrix(options.descriptors_npy);
  if (!queries.ok()) return queries.status();
  if (queries->rows() == 0) return absl::InvalidArgumentError("no query descriptors");

  // Requests are prepared once; the generator measures the service, not encoding.
  std::vector<v1::QueryPlaceRequest> requests(queries->rows());
  for (int row = 0; row < queries->rows(); ++row) {
    requests[row].set_map_id(options.map_id);
    requests[row].set_mode(mode);
    requests[row].set_k(options.k);
    requests[row].set_descriptors_f32(EncodeDescriptors(queries->middleRows(row, 1)));
  }

  // Check the map answers before loading it, so errors are reported plainly.
  {
    absl::StatusOr<std::unique_ptr<Client>> probe =
        Client::Connect(global.server, ClientOptionsOf(global));
    if (!probe.ok()) return probe.status();
    absl::StatusOr<v1::QueryPlaceResponse> first = (*probe)->QueryPlaceRaw(requests[0]);
    if (!first.ok()) return first.status();
  }

  std::vector<std::shared_ptr<grpc::Channel>> channels;
  for (int c = 0; c < options.connections; ++c) {
    grpc::ChannelArguments arguments;
    // A private subchannel pool gives each channel its own TCP connection.
    arguments.SetInt(GRPC_ARG_USE_LOCAL_SUBCHANNEL_POOL, 1);
    arguments.SetInt("flatvpr.bench_connection", c);
    channels.push_back(
        grpc::CreateCustomChannel(global.server, grpc::InsecureChannelCredentials(), arguments));
    const auto deadline = std::chrono::system_clock::now() + std::chrono::seconds(5);
    if (!channels.back()->WaitForConnected(deadline)) {
      return absl::UnavailableError(
          absl::StrCat("cannot reach flatvpr-server at ", global.server, ": connection ", c));
    }
  }

  std::atomic<int64_t> started{0};  // calls issued, warm-up included
  const int64_t total_calls = options.count + options.warmup;
  const Clock::time_point bench_start = Clock::now();
  const Clock::time_point stop_at =
      bench_start + std::chrono::microseconds(static_cast<int64_t>(options.duration_s * 1e6));
  std::vector<WorkerResult> results(options.connections);
  std::vector<std::thread> threads;
  for (int c = 0; c < options.connections; ++c) {
    threads.emplace_back([&, c] {
      std::unique_ptr<v1::QueryService::Stub> stub = v1::QueryService::NewStub(channels[c]);
      grpc::CompletionQueue queue;
      WorkerResult& result = results[c];
      int outstanding = 0;
      auto issue = [&]() -> bool {
        const int64_t index = started.fetch_add(1);
        if (index >= total_calls || Clock::now() >= stop_at) return false;
        auto* call = new Call;
        call->counted = index >= options.warmup;
        call->context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
        if (!global.api_key.empty()) {
          call->context.AddMetadata("authorization", absl::StrCat("Bearer ", global.api_key));
        }
        call->start = Clock::now();
        call->reader =
            stub->AsyncQueryPlace(&call->context, requests[index % requests.size()], &queue);
        call->reader->Finish(&call->response, &call->status, call);
        ++outstanding;
        return true;
      };
      for (int i = 0; i < options.in_flight; ++i) {
        if (!issue()) break;
      }
      void* tag = nullptr;
      bool ok = false;
      while (outstanding > 0 && queue.Next(&tag, &ok)) {
        std::unique_ptr<Call> call(static_cast<Call*>(tag));
        --outstanding;
        const double latency_us =
            std::chrono::duration<double, std::micro>(Clock::now() - call->start).count();
        if (!call->status.ok()) {
          if (result.errors++ == 0) result.first_error = call->status;
        } else {
          ++result.completed;
          if (call->counted) result.latencies_us.push_back(latency_us);
        }
        issue();
      }
      queue.Shutdown();
      while (queue.Next(&tag, &ok)) {
      }
    });
  }
  for (std::thread& thread : threads) thread.join();
  const double wall_s = std::chrono::duration<double>(Clock::now() - bench_start).count();

  std::vector<double> latencies;
  int64_t errors = 0;
  int64_t completed_all = 0;
  grpc::Status first_error;
  for (WorkerResult& result : results) {
    completed_all += result.completed;
    latencies.insert(latencies.end(), result.latencies_us.begin(), result.latencies_us.end());
    if (result.errors > 0 && errors == 0) first_error = result.first_error;
    errors += result.errors;
  }
  std::sort(latencies.begin(), latencies.end());
  const double p50_us = Percentile(latencies, 0.50);
  const double p99_us = Percentile(latencies, 0.99);
  // QPS over the whole run (warm-up calls included in both count and time).
  const int64_t completed = static_cast<int64_t>(latencies.size());
  const double qps = wall_s > 0 ? static_cast<double>(completed_all) / wall_s : 0.0;
  if (global.json) {
    std::printf("%s\n", nlohmann::json({{"connections", options.connections},
                                        {"in_flight", options.in_flight},
                                        {"queries", completed},
                                        {"errors", errors},
                                        {"wall_s", wall_s},
                                        {"qps", qps},
                                        {"p50_us", p50_us},
                                        {"p99_us", p99_us}})
                            .dump(2)
                            .c_str());
  } else {
    std::printf(
        "bench-query map %lld: %d connections x %d in flight, %lld queries (+%d warm-up) in "
        "%.2f s\n  p50 %.0f us  p99 %.0f us  %.0f queries/s  errors %lld\n",
        static_cast<long long>(options.map_id), options.connections, options.in_flight,
        static_cast<long long>(completed), options.warmup, wall_s, p50_us, p99_us, qps,
        static_cast<long long>(errors));
  }
  if (errors > 0) return FromGrpcStatus(first_error, global.server);
  return absl::OkStatus();
}

}  // namespace flatvpr::client::cli
