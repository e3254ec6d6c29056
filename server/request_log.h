// One structured log line per RPC (spdlog, key=value): method, status code,
// latency in milliseconds, request id, peer and the name of the caller's API
// key (key=- without keys, key=? for a key that matched none), and the error
// message when the status is not OK, e.g.
//
//   rpc method=/flatvpr.v1.QueryService/QueryPlace code=OK ms=0.412
//       request_id=abc-123 peer=ipv4:127.0.0.1:53412 key=robot-7
//   rpc method=/flatvpr.v1.MapService/GetMap code=NOT_FOUND ms=0.120
//       request_id=9f3c01d2a4b5e6f7 peer=ipv4:127.0.0.1:53412 key=- error="map 42 not found"
//
// (one line each; wrapped here). Text a client chose (a made-up method
// name, an error message quoting a request) is logged escaped
// (core/io/text.h), so that no request can forge a log line; metrics are
// labelled with the served methods only (method_table.h), a made-up method
// counting as "unknown".
//
// A request gRPC could not parse into its message (malformed protobuf, or a
// string field that is not valid UTF-8, which protobuf refuses in proto3)
// never reaches a handler; gRPC answers it INTERNAL with an empty message.
// The interceptor turns that answer into UNAUTHENTICATED / PERMISSION_DENIED
// when the caller's key does not allow the method (the key is checked
// first), else into INVALID_ARGUMENT saying so (no handler of ours returns
// INTERNAL without a message).
//
// The log and the metrics record the status the client got: an answer
// larger than the message limit is refused here with RESOURCE_EXHAUSTED (a
// unary call) or recorded as failed (a stream's write), instead of being
// logged OK while gRPC's transport fails it.
//
// Installed as a gRPC server interceptor, so no handler has to remember it.
// It also counts the RPC and its latency in ServerMetrics, and tags it with
// a request id: the client's "x-request-id" metadata when valid (see
// IsValidRequestId), otherwise a fresh one (NewRequestId); the id is sent
// back as initial metadata "x-request-id". An RPC that ends without the
// server sending a status (the client went away first) is logged with
// code=CANCELLED_BY_CLIENT and counted as CANCELLED.
//
// Thread-safety: interceptors are per RPC; the factory only holds the
// (thread-safe) metrics, which must outlive the gRPC server.
#ifndef FLATVPR_SERVER_REQUEST_LOG_H_
#define FLATVPR_SERVER_REQUEST_LOG_H_

#include <string>
#include <string_view>

#include <grpcpp/support/server_interceptor.h>

#include "server/auth.h"
#include "server/metrics.h"

namespace flatvpr::server {

// The metadata key of the request id, in both directions.
inline constexpr char kRequestIdKey[] = "x-request-id";

class RequestLogInterceptorFactory
    : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  // `metrics` may be null (nothing counted), `auth` null (no key names);
  // otherwise both must outlive the server. `max_send_bytes` is the
  // server's message limit (0: answers are not measured).
  explicit RequestLogInterceptorFactory(ServerMetrics* metrics = nullptr,
                                        const Authenticator* auth = nullptr,
                                        int max_send_bytes = 0)
      : metrics_(metrics), auth_(auth), max_send_bytes_(max_send_bytes) {}

  grpc::experimental::Interceptor* CreateServerInterceptor(
      grpc::experimental::ServerRpcInfo* info) override;

 private:
  ServerMetrics* metrics_;
  const Authenticator* auth_;
  int max_send_bytes_;
};

// True for what gRPC answers when a synchronous handler throws (it catches
// the exception): UNKNOWN "Unexpected error in RPC handling". The
// interceptor logs it and answers INTERNAL instead.
bool IsHandlerExceptionStatus(const grpc::Status& status);

// True for gRPC's answer to a request it could not deserialize: INTERNAL
// with an empty message.
bool IsUnparsedRequestStatus(const grpc::Status& status);
// What such a request gets instead: INVALID_ARGUMENT naming the likely causes.
grpc::Status UnparsedRequestStatus();

// The name of a gRPC status code, e.g. "INVALID_ARGUMENT".
const char* GrpcCodeName(grpc::StatusCode code);

// True for 1 to 64 characters of [A-Za-z0-9._-]: what a client's
// x-request-id must be to be kept (safe to log and to echo unquoted).
bool IsValidRequestId(std::string_view id);

// A fresh request id: 16 lowercase hex digits from a per-thread generator
// seeded from std::random_device.
std::string NewRequestId();

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_REQUEST_LOG_H_
