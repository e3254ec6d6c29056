#include "server/server_state.h"

#include <chrono>

#include "absl/strings/str_cat.h"
#include "proto/status_mapping.h"

namespace flatvpr::server {

absl::Status CallOver(const grpc::ServerContextBase& context, absl::string_view deadline_message,
                      absl::string_view cancelled_message) {
  if (context.deadline() <= std::chrono::system_clock::now()) {
    return absl::DeadlineExceededError(deadline_message);
  }
  if (context.IsCancelled()) return absl::CancelledError(cancelled_message);
  return absl::OkStatus();
}

grpc::Status ServerState::Admit(const grpc::ServerContextBase& context, Role role,
                                std::string_view method, CallKind kind,
                                Admission::Ticket* ticket) {
  const absl::string_view name(method.data(), method.size());
  if (grpc::Status authorized = auth.Check(context, role, name); !authorized.ok()) {
    return authorized;
  }
  if (context.deadline() <= std::chrono::system_clock::now()) {
    return grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED,
                        absl::StrCat(name, ": the deadline passed before it started"));
  }
  absl::StatusOr<Admission::Ticket> admitted = admission.Enter(context.peer(), kind, method);
  if (!admitted.ok()) return ToGrpcStatus(admitted.status());
  *ticket = std::move(*admitted);
  return grpc::Status::OK;
}

}  // namespace flatvpr::server
