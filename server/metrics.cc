#include "server/metrics.h"

#include <exception>
#include <filesystem>
#include <mutex>
#include <sstream>
#include <system_error>
#include <unordered_map>
#include <utility>
#include <vector>

#include <prometheus/collectable.h>
#include <prometheus/counter.h>
#include <prometheus/exposer.h>
#include <prometheus/family.h>
#include <prometheus/gauge.h>
#include <prometheus/histogram.h>
#include <prometheus/registry.h>
#include <prometheus/text_serializer.h>

#include "absl/base/thread_annotations.h"
#include "absl/strings/str_cat.h"

namespace flatvpr::server {
namespace {

using prometheus::Counter;
using prometheus::Family;
using prometheus::Gauge;
using prometheus::Histogram;

// RPC latency: 100 µs (a cached lookup) … 60 s (a large upload); longer
// streams fall in +Inf.
const Histogram::BucketBoundaries& RpcBuckets() {
  static const Histogram::BucketBoundaries buckets = {
      0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05,
      0.1,    0.25,    0.5,    1.0,   2.5,    5.0,   10.0, 30.0,  60.0};
  return buckets;
}

// Job duration: 0.1 s (a job that fails at once) … 4 h (a long training).
const Histogram::BucketBoundaries& JobBuckets() {
  static const Histogram::BucketBoundaries buckets = {
      0.1, 0.5, 1, 5, 10, 30, 60, 120, 300, 600, 1800, 3600, 7200, 14400};
  return buckets;
}

// Raises `counter` to `total` (a count kept elsewhere, e.g. by the cache).
void AdvanceTo(Counter& counter, int64_t total) {
  const double delta = static_cast<double>(total) - counter.Value();
  if (delta > 0) counter.Increment(delta);
}

}  // namespace

struct ServerMetrics::Impl {
  // What the HTTP server collects: the registry, sampled first.
  class SampledRegistry : public prometheus::Collectable {
   public:
    explicit SampledRegistry(Impl* impl) : impl_(impl) {}
    std::vector<prometheus::MetricFamily> Collect() const override {
      impl_->Sample();
      return impl_->registry->Collect();
    }

   private:
    Impl* impl_;
  };

  Impl()
      : registry(std::make_shared<prometheus::Registry>()),
        requests(prometheus::BuildCounter()
                     .Name("flatvpr_requests_total")
                     .Help("Finished RPCs by full method name and gRPC status code")
                     .Register(*registry)),
        request_duration(prometheus::BuildHistogram()
                             .Name("flatvpr_request_duration_seconds")
                             .Help("RPC duration by method, seconds (a stream: its whole life)")
                             .Register(*registry)),
        job_duration(prometheus::BuildHistogram()
                         .Name("flatvpr_job_duration_seconds")
                         .Help("Job duration from its start on a job thread to its final "
                               "state, by kind and final state, seconds")
                         .Register(*registry)),
        jobs_queued(prometheus::BuildGauge()
                        .Name("flatvpr_jobs_queued")
                        .Help("Jobs waiting for a job thread")
                        .Register(*registry)
                        .Add({})),
        jobs_running(prometheus::BuildGauge()
                         .Name("flatvpr_jobs_running")
                         .Help("Jobs running on a job thread")
                         .Register(*registry)
                         .Add({})),
        cache_hits(prometheus::BuildCounter()
                       .Name("flatvpr_map_cache_hits_total")
                       .Help("Loaded-map cache lookups that found the map")
                       .Register(*registry)
                       .Add({})),
        cache_misses(prometheus::BuildCounter()
                         .Name("flatvpr_map_cache_misses_total")
                         .Help("Loaded-map cache lookups that had to load the map")
                         .Register(*registry)
                         .Add({})),
        cache_entries(prometheus::BuildGauge()
                          .Name("flatvpr_map_cache_entries")
                          .Help("Maps held in the loaded-map cache")
                          .Register(*registry)
                          .Add({})),
        database_size(prometheus::BuildGauge()
                          .Name("flatvpr_database_size_bytes")
                          .Help("Size of the SQLite database file plus its -wal file, bytes")
                          .Register(*registry)
                          .Add({})),
        localize_streams(prometheus::BuildGauge()
                             .Name("flatvpr_localize_streams")
                             .Help("Localize streams open")
                             .Register(*registry)
                             .Add({})),
        connections(prometheus::BuildGauge()
                        .Name("flatvpr_connections")
                        .Help("Client connections open")
                        .Register(*registry)
                        .Add({})),
        connections_refused(prometheus::BuildCounter()
                                .Name("flatvpr_connections_refused_total")
                                .Help("Connections closed at once: over max_connections or "
                                      "max_connections_per_peer")
                                .Register(*registry)
                                .Add({})),
        upload_buffer(prometheus::BuildGauge()
                          .Name("flatvpr_upload_buffer_bytes")
                          .Help("Bytes held by uploads and imports in progress")
                          .Register(*registry)
                          .Add({})),
        idle_streams(prometheus::BuildCounter()
                         .Name("flatvpr_idle_streams_cancelled_total")
                         .Help("Streams cancelled after stream_idle_timeout_ms without a message")
                         .Register(*registry)
                         .Add({})),
        collectable(std::make_shared<SampledRegistry>(this)) {}

  void Sample() {
    std::lock_guard<std::mutex> lock(sample_mu);
    if (!sampler) return;
    const Snapshot snapshot = sampler();
    jobs_queued.Set(snapshot.jobs_queued);
    jobs_running.Set(snapshot.jobs_running);
    AdvanceTo(cache_hits, snapshot.map_cache_hits);
    AdvanceTo(cache_misses, snapshot.map_cache_misses);
    cache_entries.Set(snapshot.map_cache_entries);
    database_size.Set(static_cast<double>(snapshot.database_size_bytes));
    localize_streams.Set(snapshot.localize_streams);
    connections.Set(static_cast<double>(snapshot.open_connections));
    AdvanceTo(connections_refused, snapshot.refused_connections);
    upload_buffer.Set(static_cast<double>(snapshot.inflight_upload_bytes));
    AdvanceTo(idle_streams, snapshot.idle_streams_cancelled);
  }

  // The series of one method (created on first use; "other" beyond kMaxMethods).
  struct MethodSeries {
    std::string label;  // the method, or "other"
    Histogram* duration = nullptr;
    std::unordered_map<std::string, Counter*> by_code;
  };
  MethodSeries& SeriesLocked(std::string_view method) ABSL_EXCLUSIVE_LOCKS_REQUIRED(series_mu) {
    auto it = methods.find(std::string(method));
    if (it != methods.end()) return it->second;
    const std::string label =
        methods.size() < static_cast<size_t>(kMaxMethods) ? std::string(method) : "other";
    it = methods.find(label);
    if (it != methods.end()) return it->second;
    MethodSeries& series = methods[label];
    series.label = label;
    series.duration = &request_duration.Add({{"method", label}}, RpcBuckets());
    return series;
  }

  std::shared_ptr<prometheus::Registry> registry;
  Family<Counter>& requests;
  Family<Histogram>& request_duration;
  Family<Histogram>& job_duration;
  Gauge& jobs_queued;
  Gauge& jobs_running;
  Counter& cache_hits;
  Counter& cache_misses;
  Gauge& cache_entries;
  Gauge& database_size;
  Gauge& localize_streams;
  Gauge& connections;
  Counter& connections_refused;
  Gauge& upload_buffer;
  Counter& idle_streams;

  std::mutex series_mu;
  std::unordered_map<std::string, MethodSeries> methods ABSL_GUARDED_BY(series_mu);
  // kind + "/" + state → its histogram.
  std::unordered_map<std::string, Histogram*> jobs ABSL_GUARDED_BY(series_mu);

  std::mutex sample_mu;  // one scrape samples at a time
  Sampler sampler ABSL_GUARDED_BY(sample_mu);

  std::shared_ptr<SampledRegistry> collectable;
  mutable std::mutex serve_mu;
  std::unique_ptr<prometheus::Exposer> exposer ABSL_GUARDED_BY(serve_mu);
  int port ABSL_GUARDED_BY(serve_mu) = 0;
};

ServerMetrics::ServerMetrics() : impl_(std::make_unique<Impl>()) {}

ServerMetrics::~ServerMetrics() { StopServing(); }

absl::Status ServerMetrics::Serve(const std::string& address, Sampler sampler) {
  std::lock_guard<std::mutex> lock(impl_->serve_mu);
  if (impl_->exposer != nullptr) {
    return absl::FailedPreconditionError("metrics are already served");
  }
  std::unique_ptr<prometheus::Exposer> exposer;
  try {
    // civetweb throws when it cannot bind (address in use, bad address).
    exposer = std::make_unique<prometheus::Exposer>(address, /*num_threads=*/2);
  } catch (const std::exception& error) {
    return absl::UnavailableError(
        absl::StrCat("cannot serve metrics on ", address, ": ", error.what()));
  }
  const std::vector<int> ports = exposer->GetListeningPorts();
  if (ports.empty()) {
    return absl::UnavailableError(absl::StrCat("cannot serve metrics on ", address));
  }
  {
    std::lock_guard<std::mutex> sample_lock(impl_->sample_mu);
    impl_->sampler = std::move(sampler);
  }
  exposer->RegisterCollectable(impl_->collectable);
  impl_->port = ports.front();
  impl_->exposer = std::move(exposer);
  return absl::OkStatus();
}

void ServerMetrics::StopServing() {
  std::unique_ptr<prometheus::Exposer> exposer;
  {
    std::lock_guard<std::mutex> lock(impl_->serve_mu);
    exposer = std::move(impl_->exposer);
    impl_->port = 0;
  }
  exposer.reset();  // joins the HTTP threads
  std::lock_guard<std::mutex> sample_lock(impl_->sample_mu);
  impl_->sampler = nullptr;
}

int ServerMetrics::port() const {
  std::lock_guard<std::mutex> lock(impl_->serve_mu);
  return impl_->port;
}

void ServerMetrics::RecordRpc(std::string_view method, std::string_view code, double duration_s) {
  Counter* counter = nullptr;
  Histogram* duration = nullptr;
  {
    std::lock_guard<std::mutex> lock(impl_->series_mu);
    Impl::MethodSeries& series = impl_->SeriesLocked(method);
    duration = series.duration;
    Counter*& by_code = series.by_code[std::string(code)];
    if (by_code == nullptr) {
      by_code = &impl_->requests.Add({{"method", series.label}, {"code", std::string(code)}});
    }
    counter = by_code;
  }
  counter->Increment();
  duration->Observe(duration_s);
}

void ServerMetrics::RecordJob(std::string_view kind, std::string_view state, double duration_s) {
  Histogram* histogram = nullptr;
  {
    std::lock_guard<std::mutex> lock(impl_->series_mu);
    Histogram*& entry = impl_->jobs[std::string(kind) + "/" + std::string(state)];
    if (entry == nullptr) {
      entry = &impl_->job_duration.Add({{"kind", std::string(kind)}, {"state", std::string(state)}},
                                       JobBuckets());
    }
    histogram = entry;
  }
  histogram->Observe(duration_s);
}

std::string ServerMetrics::ExpositionText() {
  std::ostringstream out;
  prometheus::TextSerializer().Serialize(out, impl_->collectable->Collect());
  return out.str();
}

int64_t DatabaseSizeBytes(const std::string& database_path) {
  int64_t total = 0;
  for (const std::string& path : {database_path, database_path + "-wal"}) {
    std::error_code error;
    const std::uintmax_t bytes = std::filesystem::file_size(path, error);
    if (!error) total += static_cast<int64_t>(bytes);
  }
  return total;
}

}  // namespace flatvpr::server
