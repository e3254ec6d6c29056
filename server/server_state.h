// What every service of one flatvpr-server shares: the configuration, the
// authenticator, admission control, the repository, the metrics, the job
// pool with its live progress, the loaded-map cache, the budget of bytes
// held by uploads and imports, and the idle-stream watchdog.
//
// Thread-safety: every member is itself safe for concurrent use; the struct
// is created once by FlatVprServer and outlives the services.
#ifndef FLATVPR_SERVER_SERVER_STATE_H_
#define FLATVPR_SERVER_SERVER_STATE_H_

#include <atomic>
#include <chrono>
#include <functional>
#include <memory>
#include <string_view>

#include <google/protobuf/message.h>
#include <grpcpp/server_context.h>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"

#include "server/admission.h"
#include "server/auth.h"
#include "server/byte_budget.h"
#include "server/deferred_writes.h"
#include "server/job_pool.h"
#include "server/job_tracker.h"
#include "server/loaded_map.h"
#include "server/metrics.h"
#include "server/server_config.h"
#include "server/stream_watchdog.h"
#include "storage/repository.h"

namespace flatvpr::server {

// Why `context`'s call is over: DeadlineExceeded(`deadline_message`) once
// its deadline has passed, else Cancelled(`cancelled_message`) once the
// client cancelled it; OK while it is live. Long work asks between steps.
absl::Status CallOver(const grpc::ServerContextBase& context, absl::string_view deadline_message,
                      absl::string_view cancelled_message);

// ResourceExhausted when `answer` is larger than `max_message_bytes`: the
// transport would fail it with a status the handler never sees, so the
// handler refuses it first, saying what to ask for instead (`hint`).
absl::Status CheckAnswerSize(const google::protobuf::Message& answer, int max_message_bytes,
                             absl::string_view hint);

// Runs `answer` (a callback-API handler's work, on gRPC's own thread, where
// an exception would end the process): an exception becomes Internal,
// logged with the method's name.
absl::Status Guarded(absl::string_view method, const std::function<absl::Status()>& answer);

struct ServerState {
  ServerState(ServerConfig server_config, Authenticator authenticator,
              std::unique_ptr<storage::Repository> repo)
      : config(std::move(server_config)),
        auth(std::move(authenticator)),
        admission(AdmissionLimits{config.limits.max_inflight_requests,
                                  config.limits.max_open_streams,
                                  config.limits.max_streams_per_connection,
                                  config.limits.max_streams_per_client}),
        repository(std::move(repo)),
        jobs(config.job_threads, config.job_queue_capacity),
        maps(config.map_cache_capacity),
        upload_bytes(config.limits.max_inflight_upload_bytes, "max_inflight_upload_bytes"),
        streams(std::chrono::milliseconds(config.limits.stream_idle_timeout_ms)) {}

  const ServerConfig config;
  const Authenticator auth;
  Admission admission;
  std::unique_ptr<storage::Repository> repository;
  // Before `jobs`, so that it outlives the job threads that record into it;
  // FlatVprServer stops its HTTP server (whose sampler reads `jobs` and
  // `maps`) at shutdown.
  ServerMetrics metrics;
  JobPool jobs;
  JobTracker tracker;
  MapCache maps;
  // Raised when shutdown begins: jobs stopped by it are recorded as failed
  // ("interrupted by server shutdown"), not as cancelled by a client.
  std::atomic<bool> shutting_down{false};
  // Localize streams open now (LocalizationService).
  std::atomic<int> localize_streams{0};
  // Bytes buffered by uploads and imports in progress.
  ByteBudget upload_bytes;
  // Cancels streams whose client has gone quiet (started by FlatVprServer).
  StreamWatchdog streams;
  // Final states of jobs and maps that could not be written yet.
  DeferredWrites deferred;

  // What every handler does first for its RPC `method` (a name of
  // method_table.h, e.g. "BuildMap"): checks the caller's key for the
  // method's role (Authenticator::Check), refuses a call whose deadline has
  // already passed (DEADLINE_EXCEEDED), then admits it by its call kind
  // (Admission::Enter; the client is its key's name, or its IP address on a
  // server without keys) and puts its place in `ticket`, to be held until
  // the call ends.
  grpc::Status Admit(const grpc::ServerContextBase& context, std::string_view method,
                     Admission::Ticket* ticket);
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_SERVER_STATE_H_
