// Prometheus metrics of one flatvpr-server (prometheus-cpp, pull model):
// counted as things happen (RPCs, jobs) and sampled at each scrape (job
// queue, map cache, database size, Localize streams), served as text on
// GET http://<metrics_address>/metrics by an HTTP server of its own, apart
// from the gRPC port.
//
//   flatvpr_requests_total{method,code}          counter  finished RPCs
//   flatvpr_request_duration_seconds{method}     histogram  RPC latency (a
//                                                stream: its whole life), 100 µs … 60 s
//   flatvpr_job_duration_seconds{kind,state}     histogram  a job's start on a job
//                                                thread → its final state, 0.1 s … 4 h
//   flatvpr_jobs_queued, flatvpr_jobs_running    gauges  the JobPool
//   flatvpr_map_cache_hits_total, _misses_total  counters  loaded-map cache lookups
//   flatvpr_map_cache_entries                    gauge  maps held in the cache
//   flatvpr_database_size_bytes                  gauge  database file + its -wal
//   flatvpr_localize_streams                     gauge  Localize streams open
//   flatvpr_connections                          gauge  client connections open
//   flatvpr_connections_refused_total            counter  connections closed at once
//                                                (max_connections, max_connections_per_peer)
//   flatvpr_upload_buffer_bytes                  gauge  bytes held by uploads and imports
//                                                in progress
//   flatvpr_idle_streams_cancelled_total         counter  streams ended by
//                                                stream_idle_timeout_ms
//
// The metrics carry no secret and no map data: method names, status codes,
// counts, durations and sizes only (no peer, key name, request id or id of a
// stored object), so the port needs no authentication; still, expose it only
// to the monitoring network.
//
// Recording works whether or not the metrics are served. The request log
// labels RPCs with the served methods only ("unknown" for any other name);
// as a second bound, at most kMaxMethods distinct method labels are kept,
// further ones counting as "other".
//
// Thread-safety: every method may be called from any thread. The sampler
// runs on the HTTP server's threads, one scrape at a time; StopServing()
// must be called before whatever the sampler reads is destroyed.
#ifndef FLATVPR_SERVER_METRICS_H_
#define FLATVPR_SERVER_METRICS_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>

#include "absl/status/status.h"

namespace flatvpr::server {

class ServerMetrics {
 public:
  // What is sampled at each scrape. Counts are totals since start-up.
  struct Snapshot {
    int jobs_queued = 0;
    int jobs_running = 0;
    int64_t map_cache_hits = 0;
    int64_t map_cache_misses = 0;
    int map_cache_entries = 0;
    int64_t database_size_bytes = 0;
    int localize_streams = 0;
    int64_t open_connections = 0;
    int64_t refused_connections = 0;
    int64_t inflight_upload_bytes = 0;
    int64_t idle_streams_cancelled = 0;
  };
  using Sampler = std::function<Snapshot()>;

  static constexpr int kMaxMethods = 256;

  ServerMetrics();
  ~ServerMetrics();  // StopServing()
  ServerMetrics(const ServerMetrics&) = delete;
  ServerMetrics& operator=(const ServerMetrics&) = delete;

  // Serves GET /metrics on `address` (IP:port, e.g. "0.0.0.0:9464" or
  // "[::1]:9464"; port 0 picks a free port, see port()), calling `sampler`
  // at each scrape (may be empty). Unavailable when the address cannot be
  // bound; FailedPrecondition when already serving.
  absl::Status Serve(const std::string& address, Sampler sampler);

  // Stops the HTTP server; a scrape in flight finishes first. Takes up to
  // 2 s: civetweb's accept thread checks its stop flag between 2 s waits.
  // Idempotent.
  void StopServing();

  // The port bound by Serve(), 0 when not serving.
  int port() const;

  // One finished RPC: its full method name ("/flatvpr.v1.MapService/GetMap"),
  // its status code name ("OK", "NOT_FOUND", …) and its duration, seconds.
  void RecordRpc(std::string_view method, std::string_view code, double duration_s);

  // One job that reached a final state: its kind ("train_adapter",
  // "build_map"), that state ("succeeded", "failed", "cancelled") and its
  // duration, seconds.
  void RecordJob(std::string_view kind, std::string_view state, double duration_s);

  // The Prometheus text exposition of every metric, sampling first (what a
  // scrape answers, without the HTTP server's own exposer_* metrics).
  std::string ExpositionText();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Bytes of the SQLite database at `database_path` plus its write-ahead log
// (`database_path`-wal); a missing file counts 0 (e.g. ":memory:").
int64_t DatabaseSizeBytes(const std::string& database_path);

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_METRICS_H_
