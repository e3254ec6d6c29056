// The one translation between absl::Status (the core's and storage's error
// values) and grpc::Status (what the service answers), code by code; the
// message is carried over unchanged, payloads are dropped. The reverse
// direction serves clients that turn an RPC's status back into an
// absl::Status.
//
// The two code sets have the same members (both follow google.rpc.Code), but
// the mapping is written out case by case so that it never depends on the
// numeric values; a code outside the known set maps to UNKNOWN.
//
// Shared by the server (absl → gRPC at its edge) and the client library
// (gRPC → absl), so there is exactly one mapping.
//
// Thread-safety: pure functions.
#ifndef FLATVPR_PROTO_STATUS_MAPPING_H_
#define FLATVPR_PROTO_STATUS_MAPPING_H_

#include <grpcpp/support/status.h>

#include "absl/status/status.h"

namespace flatvpr {

// The gRPC code of an absl code.
grpc::StatusCode ToGrpcCode(absl::StatusCode code);
// The absl code of a gRPC code.
absl::StatusCode FromGrpcCode(grpc::StatusCode code);

// `status` as a grpc::Status: the mapped code and the same message.
grpc::Status ToGrpcStatus(const absl::Status& status);
// `status` as an absl::Status: the mapped code and the same error message.
absl::Status FromGrpcStatus(const grpc::Status& status);

}  // namespace flatvpr

#endif  // FLATVPR_PROTO_STATUS_MAPPING_H_
