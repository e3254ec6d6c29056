// Bearer-token check of the optional shared secret (ServerConfig::auth_token).
// A request must carry the metadata "authorization: Bearer <token>".
//
// Thread-safety: pure.
#ifndef FLATVPR_SERVER_AUTH_H_
#define FLATVPR_SERVER_AUTH_H_

#include <string>

#include <grpcpp/server_context.h>

namespace flatvpr::server {

// OK when `expected_token` is empty (auth disabled) or the context carries
// it; UNAUTHENTICATED when the metadata is missing, PERMISSION_DENIED when it
// carries another token.
grpc::Status CheckAuth(const grpc::ServerContextBase& context, const std::string& expected_token);

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_AUTH_H_
