#include "client/grpc_status.h"

#include <string>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "proto/status_mapping.h"

namespace flatvpr::client {

absl::Status FromGrpcStatus(const grpc::Status& status, absl::string_view target) {
  if (status.ok()) return absl::OkStatus();
  const absl::StatusCode code = flatvpr::FromGrpcCode(status.error_code());
  // gRPC reports a refused or timed-out connection as UNAVAILABLE (or as
  // DEADLINE_EXCEEDED when the channel never became ready); say what that
  // means for a user instead of the transport's wording alone.
  // The server itself may answer UNAVAILABLE (e.g. a busy database), so only
  // transport messages about the connection are reworded.
  const std::string lower = absl::AsciiStrToLower(status.error_message());
  const bool connect_failure =
      (code == absl::StatusCode::kUnavailable || code == absl::StatusCode::kDeadlineExceeded) &&
      (lower.find("connect") != std::string::npos || lower.find("dns") != std::string::npos);
  if (connect_failure) {
    return absl::Status(code, absl::StrCat("cannot reach flatvpr-server at ", target, ": ",
                                           status.error_message()));
  }
  return absl::Status(code, status.error_message());
}

}  // namespace flatvpr::client
