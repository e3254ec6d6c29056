#include "server/admission.h"

#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace flatvpr::server {

Admission::Ticket& Admission::Ticket::operator=(Ticket&& other) noexcept {
  if (this != &other) {
    Release();
    owner_ = std::exchange(other.owner_, nullptr);
    kind_ = other.kind_;
    peer_ = std::move(other.peer_);
    client_ = std::move(other.client_);
  }
  return *this;
}

void Admission::Ticket::Release() {
  if (owner_ != nullptr) std::exchange(owner_, nullptr)->Leave(kind_, peer_, client_);
}

absl::StatusOr<Admission::Ticket> Admission::Enter(std::string_view peer,
                                                   std::string_view client, CallKind kind,
                                                   std::string_view method) {
  const absl::string_view name(method.data(), method.size());
  std::lock_guard<std::mutex> lock(mu_);
  if (kind == CallKind::kUnary) {
    if (inflight_ >= limits_.max_inflight_requests) {
      return absl::UnavailableError(absl::StrCat(
          "server overloaded: ", inflight_, " requests in progress (max_inflight_requests ",
          limits_.max_inflight_requests, "); ", name, " not started, retry with backoff"));
    }
    ++inflight_;
    return Ticket(this, kind, std::string(), std::string());
  }
  if (streams_ >= limits_.max_open_streams) {
    return absl::UnavailableError(absl::StrCat(
        "server overloaded: ", streams_, " streams open (max_open_streams ",
        limits_.max_open_streams, "); ", name, " not started, retry with backoff"));
  }
  std::string key(peer);
  int64_t& of_peer = streams_by_peer_[key];
  if (of_peer >= limits_.max_streams_per_connection) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "this connection has ", of_peer, " streams open, the limit (max_streams_per_connection) is ",
        limits_.max_streams_per_connection, "; ", name, " refused"));
  }
  std::string client_key(client);
  const auto of_client = streams_by_client_.find(client_key);
  if (of_client != streams_by_client_.end() &&
      of_client->second >= limits_.max_streams_per_client) {
    if (of_peer == 0) streams_by_peer_.erase(key);
    return absl::ResourceExhaustedError(absl::StrCat(
        "client '", client_key, "' has ", of_client->second,
        " streams open, the limit (max_streams_per_client) is ", limits_.max_streams_per_client,
        "; ", name, " refused (close some of its streams)"));
  }
  ++of_peer;
  ++streams_by_client_[client_key];
  ++streams_;
  return Ticket(this, kind, std::move(key), std::move(client_key));
}

void Admission::Leave(CallKind kind, const std::string& peer, const std::string& client) {
  std::lock_guard<std::mutex> lock(mu_);
  if (kind == CallKind::kUnary) {
    --inflight_;
    return;
  }
  --streams_;
  auto it = streams_by_peer_.find(peer);
  if (it != streams_by_peer_.end() && --it->second <= 0) streams_by_peer_.erase(it);
  auto of_client = streams_by_client_.find(client);
  if (of_client != streams_by_client_.end() && --of_client->second <= 0) {
    streams_by_client_.erase(of_client);
  }
}

int64_t Admission::inflight_requests() const {
  std::lock_guard<std::mutex> lock(mu_);
  return inflight_;
}

int64_t Admission::open_streams() const {
  std::lock_guard<std::mutex> lock(mu_);
  return streams_;
}

int64_t Admission::streams_of_client(std::string_view client) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = streams_by_client_.find(std::string(client));
  return it == streams_by_client_.end() ? 0 : it->second;
}

int64_t Admission::streams_of(std::string_view peer) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = streams_by_peer_.find(std::string(peer));
  return it == streams_by_peer_.end() ? 0 : it->second;
}

}  // namespace flatvpr::server
