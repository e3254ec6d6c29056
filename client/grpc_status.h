// Translation of gRPC statuses into absl::Status at the client's edge.
//
// Codes map through the project's one status mapping (proto/status_mapping.h,
// shared with the server); on top of it, a connection failure (UNAVAILABLE before any reply) gets a message that names
// the target, e.g. "cannot reach flatvpr-server at 127.0.0.1:50051: ...".
#ifndef FLATVPR_CLIENT_GRPC_STATUS_H_
#define FLATVPR_CLIENT_GRPC_STATUS_H_

#include <grpcpp/support/status.h>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"

namespace flatvpr::client {

// Returns `status` as an absl::Status with the same code and message; OK
// stays OK. UNAVAILABLE and DEADLINE_EXCEEDED about the connection are reported
// as "cannot reach flatvpr-server at <target>: <message>" (same code).
absl::Status FromGrpcStatus(const grpc::Status& status, absl::string_view target);

}  // namespace flatvpr::client

#endif  // FLATVPR_CLIENT_GRPC_STATUS_H_
