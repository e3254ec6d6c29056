#include "server/server_state.h"

#include <chrono>
#include <exception>

#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "proto/status_mapping.h"
#include "server/method_table.h"

namespace flatvpr::server {

absl::Status CallOver(const grpc::ServerContextBase& context, absl::string_view deadline_message,
                      absl::string_view cancelled_message) {
  if (context.deadline() <= std::chrono::system_clock::now()) {
    return absl::DeadlineExceededError(deadline_message);
  }
  if (context.IsCancelled()) return absl::CancelledError(cancelled_message);
  return absl::OkStatus();
}

absl::Status CheckAnswerSize(const google::protobuf::Message& answer, int max_message_bytes,
                             absl::string_view hint) {
  const size_t bytes = answer.ByteSizeLong();
  if (bytes <= static_cast<size_t>(max_message_bytes)) return absl::OkStatus();
  return absl::ResourceExhaustedError(absl::StrCat(
      "the answer would be ", bytes, " bytes, more than the server's message limit of ",
      max_message_bytes, " bytes (max_message_bytes): ", hint));
}

absl::Status Guarded(absl::string_view method, const std::function<absl::Status()>& answer) {
  try {
    return answer();
  } catch (const std::exception& error) {
    spdlog::error("{} failed with an exception: {}", std::string(method), error.what());
  } catch (...) {
    spdlog::error("{} failed with an unknown exception", std::string(method));
  }
  return absl::InternalError(absl::StrCat(method, ": internal error (see the server log)"));
}

// The IP address of a gRPC peer ("ipv4:127.0.0.1:53412" → "127.0.0.1",
// "ipv6:[::1]:5000" → "::1"); the peer as it is when it has another form.
std::string PeerIp(std::string_view peer) {
  for (std::string_view scheme : {"ipv4:", "ipv6:"}) {
    if (peer.substr(0, scheme.size()) != scheme) continue;
    std::string_view rest = peer.substr(scheme.size());
    const size_t colon = rest.rfind(':');
    if (colon != std::string_view::npos) rest = rest.substr(0, colon);
    if (rest.size() >= 2 && rest.front() == '[' && rest.back() == ']') {
      rest = rest.substr(1, rest.size() - 2);
    }
    return std::string(rest);
  }
  return std::string(peer);
}

grpc::Status ServerState::Admit(const grpc::ServerContextBase& context, std::string_view method,
                                Admission::Ticket* ticket) {
  const MethodInfo* info = FindMethodByName(method);
  const absl::string_view name(method.data(), method.size());
  if (info == nullptr) {
    return grpc::Status(grpc::StatusCode::INTERNAL, absl::StrCat(name, " is not in the method table"));
  }
  std::string key_name;
  if (grpc::Status authorized = auth.Check(context, info->role, name, &key_name);
      !authorized.ok()) {
    return authorized;
  }
  if (context.deadline() <= std::chrono::system_clock::now()) {
    return grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED,
                        absl::StrCat(name, ": the deadline passed before it started"));
  }
  const std::string peer = context.peer();
  const std::string client = key_name.empty() ? PeerIp(peer) : key_name;
  absl::StatusOr<Admission::Ticket> admitted = admission.Enter(peer, client, info->kind, method);
  if (!admitted.ok()) return ToGrpcStatus(admitted.status());
  *ticket = std::move(*admitted);
  return grpc::Status::OK;
}

}  // namespace flatvpr::server
