// What every service of one flatvpr-server shares: the configuration, the
// authenticator, admission control, the repository, the metrics, the job
// pool with its live progress, and the loaded-map cache.
//
// Thread-safety: every member is itself safe for concurrent use; the struct
// is created once by FlatVprServer and outlives the services.
#ifndef FLATVPR_SERVER_SERVER_STATE_H_
#define FLATVPR_SERVER_SERVER_STATE_H_

#include <atomic>
#include <memory>
#include <string_view>

#include <grpcpp/server_context.h>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"

#include "server/admission.h"
#include "server/auth.h"
#include "server/job_pool.h"
#include "server/job_tracker.h"
#include "server/loaded_map.h"
#include "server/metrics.h"
#include "server/server_config.h"
#include "storage/repository.h"

namespace flatvpr::server {

// Why `context`'s call is over: DeadlineExceeded(`deadline_message`) once
// its deadline has passed, else Cancelled(`cancelled_message`) once the
// client cancelled it; OK while it is live. Long work asks between steps.
absl::Status CallOver(const grpc::ServerContextBase& context, absl::string_view deadline_message,
                      absl::string_view cancelled_message);

struct ServerState {
  ServerState(ServerConfig server_config, Authenticator authenticator,
              std::unique_ptr<storage::Repository> repo)
      : config(std::move(server_config)),
        auth(std::move(authenticator)),
        admission(AdmissionLimits{config.limits.max_inflight_requests,
                                  config.limits.max_open_streams,
                                  config.limits.max_streams_per_connection}),
        repository(std::move(repo)),
        jobs(config.job_threads, config.job_queue_capacity),
        maps(config.map_cache_capacity) {}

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

  // What every handler does first: checks the caller's key for `role`
  // (Authenticator::Check), refuses a call whose deadline has already
  // passed (DEADLINE_EXCEEDED), then admits it (Admission::Enter) and puts
  // its place in `ticket`, to be held until the call ends.
  grpc::Status Admit(const grpc::ServerContextBase& context, Role role, std::string_view method,
                     CallKind kind, Admission::Ticket* ticket);
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_SERVER_STATE_H_
