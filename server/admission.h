// Admission control of flatvpr-server: whether a call may start now.
//
// Unary calls are counted against `max_inflight_requests` and streaming
// calls against `max_open_streams` (both server-wide),
// `max_streams_per_connection` (per peer address, which gRPC gives per
// connection, e.g. "ipv4:127.0.0.1:53412") and `max_streams_per_client`
// (per client: its API key's name, or its IP address on a server without
// keys, however many connections it opens). Past a server-wide bound the
// call is shed at once with Unavailable — the server is busy and the client
// should retry with backoff — rather than queued without bound; past the
// connection's or the client's bound it gets ResourceExhausted, since that
// client alone asks for too much (and the others keep their share). A call admitted holds a Ticket; destroying the ticket
// (when the call ends) frees its place.
//
// Thread-safety: Enter and Ticket destruction may run on any thread.
#ifndef FLATVPR_SERVER_ADMISSION_H_
#define FLATVPR_SERVER_ADMISSION_H_

#include <cstdint>
#include <mutex>
#include <string>
#include <string_view>
#include <unordered_map>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"

namespace flatvpr::server {

enum class CallKind { kUnary, kStream };

struct AdmissionLimits {
  int64_t max_inflight_requests = 256;
  int64_t max_open_streams = 1024;
  int64_t max_streams_per_connection = 100;
  int64_t max_streams_per_client = 256;
};

class Admission {
 public:
  explicit Admission(AdmissionLimits limits) : limits_(limits) {}
  Admission(const Admission&) = delete;
  Admission& operator=(const Admission&) = delete;

  // A place held by an admitted call; move-only, frees the place when destroyed.
  class Ticket {
   public:
    Ticket() = default;
    Ticket(Ticket&& other) noexcept { *this = std::move(other); }
    Ticket& operator=(Ticket&& other) noexcept;
    ~Ticket() { Release(); }

   private:
    friend class Admission;
    Ticket(Admission* owner, CallKind kind, std::string peer, std::string client)
        : owner_(owner), kind_(kind), peer_(std::move(peer)), client_(std::move(client)) {}
    void Release();

    Admission* owner_ = nullptr;
    CallKind kind_ = CallKind::kUnary;
    std::string peer_;
    std::string client_;
  };

  // Admits a call of `kind` on the connection `peer` from `client` (a key
  // name or an IP address); `method` only names it in the error.
  absl::StatusOr<Ticket> Enter(std::string_view peer, std::string_view client, CallKind kind,
                               std::string_view method);

  int64_t inflight_requests() const;
  int64_t open_streams() const;
  // Streams open from `peer` now.
  int64_t streams_of(std::string_view peer) const;
  // Streams open by `client` now.
  int64_t streams_of_client(std::string_view client) const;

 private:
  void Leave(CallKind kind, const std::string& peer, const std::string& client);

  const AdmissionLimits limits_;
  mutable std::mutex mu_;
  int64_t inflight_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t streams_ ABSL_GUARDED_BY(mu_) = 0;
  // Open streams by peer; a peer without any is erased.
  std::unordered_map<std::string, int64_t> streams_by_peer_ ABSL_GUARDED_BY(mu_);
  // Open streams by client; a client without any is erased.
  std::unordered_map<std::string, int64_t> streams_by_client_ ABSL_GUARDED_BY(mu_);
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_ADMISSION_H_
