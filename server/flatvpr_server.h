// The flatvpr-server process in one object: locks the database for this
// process (storage/database_lock.h), removes backup copies a killed server
// left, binds its port (server/listener.h), opens the database (marking
// jobs a previous process left running as failed), registers the services,
// the health and reflection services and the request log, serves the
// metrics (when configured), and accepts connections.
//
// Shutdown order (graceful): mark the state shutting down, stop accepting
// and give in-flight RPCs a grace period, stop the metrics endpoint, cancel the job pool and wait for
// its threads (interrupted jobs are recorded failed), then close the
// database. Used by main.cc and, in-process on an ephemeral port, by tests.
//
// Thread-safety: Shutdown() may be called from any thread (e.g. a signal
// watcher) while another thread is in Wait().
#ifndef FLATVPR_SERVER_FLATVPR_SERVER_H_
#define FLATVPR_SERVER_FLATVPR_SERVER_H_

#include <chrono>
#include <memory>
#include <mutex>
#include <vector>

#include <grpcpp/server.h>
#include <grpcpp/server_builder.h>

#include "absl/status/statusor.h"
#include "server/listener.h"
#include "server/server_config.h"
#include "server/server_state.h"
#include "storage/database_lock.h"

namespace flatvpr::server {

class FlatVprServer {
 public:
  // Opens config.database_path and starts serving on config.listen_address
  // (port 0 picks a free port). Errors: InvalidArgument for an invalid
  // config; FailedPrecondition naming the pid when another process holds
  // the database, or for a non-loopback address without keys (unless
  // insecure); the repository's errors (FailedPrecondition for a database
  // of a newer schema, DataLoss for a damaged file); NotFound when the host
  // does not resolve; Unavailable when the address (e.g. a port another
  // process holds) or config.metrics_address cannot be bound.
  static absl::StatusOr<std::unique_ptr<FlatVprServer>> Start(const ServerConfig& config);

  ~FlatVprServer();  // Shutdown()

  // The port actually bound.
  int port() const { return port_; }
  // The port of the metrics endpoint (config.metrics_address), 0 when none.
  int metrics_port() const { return state_->metrics.port(); }
  ServerState& state() { return *state_; }

  // Graceful shutdown (see the header comment). Idempotent.
  void Shutdown(std::chrono::milliseconds grace = std::chrono::milliseconds(2000));

  // Blocks until the gRPC server has shut down.
  void Wait();

 private:
  FlatVprServer() = default;

  // Declared first, destroyed last: the database stays this process's
  // until everything that uses it is gone.
  storage::DatabaseLock database_lock_;
  std::unique_ptr<Listener> listener_;
  std::unique_ptr<ServerState> state_;
  std::vector<std::unique_ptr<grpc::Service>> services_;
  std::unique_ptr<grpc::experimental::ExternalConnectionAcceptor> acceptor_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
  std::mutex shutdown_mu_;
  bool shut_down_ = false;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_FLATVPR_SERVER_H_
