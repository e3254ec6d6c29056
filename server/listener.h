// The server's listening sockets, bound and accepted by flatvpr-server itself
// and handed to gRPC one connection at a time (gRPC's external connection
// acceptor), so that the server decides three things gRPC's own listener
// does not let it decide:
//
//   - the port is its own: sockets are bound without SO_REUSEPORT, so a
//     second server on a port another process holds fails to start
//     (EADDRINUSE) instead of sharing the port and splitting the clients;
//   - where it listens is known by address, not by name: the host is
//     resolved once and every bound address is checked, so "is this
//     loopback?" is answered for the addresses actually bound (a name like
//     127.evil.invalid is not loopback because it starts with "127.");
//   - connections are bounded: at most `max_connections` open at once and
//     `max_connections_per_peer` from one IP address; a connection beyond
//     either is closed at once (the client sees UNAVAILABLE and retries
//     with backoff), and counted.
//
// An open connection is tracked by its file descriptor and the socket's
// inode: gRPC closes the descriptor when the connection ends, and the count
// drops the next time connections are counted (each accept, each metrics
// scrape), when the descriptor is closed or names another file.
//
// Thread-safety: Start and Stop are called once each by the owner; the
// counters may be read from any thread.
#ifndef FLATVPR_SERVER_LISTENER_H_
#define FLATVPR_SERVER_LISTENER_H_

#include <sys/types.h>

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include <grpcpp/server_builder.h>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"

namespace flatvpr::server {

struct ListenerOptions {
  // host:port, [v6]:port or a name that resolves (localhost:port); port 0
  // picks a free port (the same one for every address of the host).
  std::string address;
  // Connections open at once, in all and from one peer IP address (≥ 1).
  int64_t max_connections = 256;
  int64_t max_connections_per_peer = 64;
};

class Listener {
 public:
  // Resolves options.address and binds and listens on every address it
  // resolves to. InvalidArgument for a malformed address; NotFound when the
  // host does not resolve; Unavailable naming the port when it is in use
  // (by another process) or cannot be bound.
  static absl::StatusOr<std::unique_ptr<Listener>> Bind(const ListenerOptions& options);

  ~Listener();  // Stop()
  Listener(const Listener&) = delete;
  Listener& operator=(const Listener&) = delete;

  // The port bound (the one picked, for port 0).
  int port() const { return port_; }
  // True when every bound address is a loopback one (127.0.0.0/8, ::1, or
  // ::ffff:127.0.0.0/104).
  bool loopback_only() const { return loopback_only_; }
  // The bound addresses, e.g. "127.0.0.1:50051" and "[::1]:50051".
  const std::vector<std::string>& bound_addresses() const { return bound_; }

  // Starts accepting on a thread of its own, handing every admitted
  // connection to `acceptor` (which must outlive Stop()).
  void Start(grpc::experimental::ExternalConnectionAcceptor* acceptor);
  // Stops accepting and closes the listening sockets (open connections are
  // gRPC's to close). Idempotent.
  void Stop();

  // Connections open now (counted afresh), and refused since Start.
  int64_t OpenConnections();
  int64_t refused_connections() const { return refused_.load(); }

 private:
  // One connection handed to gRPC.
  struct Tracked {
    int fd = -1;
    dev_t device = 0;
    ino_t inode = 0;
    std::string peer_ip;
  };

  Listener(ListenerOptions options, std::vector<int> listen_fds, int port, bool loopback_only,
           std::vector<std::string> bound);

  void AcceptLoop(grpc::experimental::ExternalConnectionAcceptor* acceptor);
  // Handles one accepted socket: hands it to gRPC (it is gRPC's from then
  // on) or, beyond a bound, closes it.
  void AdmitConnection(int fd, grpc::experimental::ExternalConnectionAcceptor* acceptor);
  // Drops the tracked connections gRPC has closed since.
  void PruneLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  const ListenerOptions options_;
  std::vector<int> listen_fds_;
  const int port_;
  const bool loopback_only_;
  const std::vector<std::string> bound_;
  int wake_fd_ = -1;  // an eventfd that Stop() signals
  std::thread thread_;
  std::mutex stop_mu_;
  bool stopped_ = false;
  std::mutex mu_;
  std::vector<Tracked> open_ ABSL_GUARDED_BY(mu_);
  std::atomic<int64_t> refused_{0};
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_LISTENER_H_
