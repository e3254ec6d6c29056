#include "server/auth.h"

#include <string_view>

namespace flatvpr::server {

grpc::Status CheckAuth(const grpc::ServerContextBase& context, const std::string& expected_token) {
  if (expected_token.empty()) return grpc::Status::OK;
  const auto& metadata = context.client_metadata();
  auto it = metadata.find("authorization");
  if (it == metadata.end()) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "missing 'authorization: Bearer <token>' metadata");
  }
  const std::string_view value(it->second.data(), it->second.size());
  constexpr std::string_view kPrefix = "Bearer ";
  if (value.substr(0, kPrefix.size()) != kPrefix || value.substr(kPrefix.size()) != expected_token) {
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED, "invalid auth token");
  }
  return grpc::Status::OK;
}

}  // namespace flatvpr::server
