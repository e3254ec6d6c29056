// One structured log line per RPC (spdlog): method, status code, latency,
// and the error message when the status is not OK, e.g.
//
//   rpc method=/flatvpr.v1.QueryService/QueryPlace status=OK latency_ms=0.412
//
// Installed as a gRPC server interceptor, so no handler has to remember it.
// An RPC that ends without the server sending a status (the client went
// away first) is logged with status=CANCELLED_BY_CLIENT.
//
// Thread-safety: interceptors are per RPC; the factory is stateless.
#ifndef FLATVPR_SERVER_REQUEST_LOG_H_
#define FLATVPR_SERVER_REQUEST_LOG_H_

#include <grpcpp/support/server_interceptor.h>

namespace flatvpr::server {

class RequestLogInterceptorFactory
    : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  grpc::experimental::Interceptor* CreateServerInterceptor(
      grpc::experimental::ServerRpcInfo* info) override;
};

// The name of a gRPC status code, e.g. "INVALID_ARGUMENT".
const char* GrpcCodeName(grpc::StatusCode code);

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_REQUEST_LOG_H_
