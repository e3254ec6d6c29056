// Every RPC of the service in one table: the role its caller's key needs
// (auth.h) and whether it is a unary call or a stream (admission.h). The
// handlers admit their calls by name through it (ServerState::Admit), the
// request log labels its metrics with its methods only (a made-up method
// name of a client is counted as "unknown") and checks the key of a request
// gRPC could not parse before saying so.
//
// Health checks (grpc.health.v1) and reflection ask for no key (Find
// returns them with `open` set).
//
// Thread-safety: an immutable table; pure functions.
#ifndef FLATVPR_SERVER_METHOD_TABLE_H_
#define FLATVPR_SERVER_METHOD_TABLE_H_

#include <string_view>
#include <vector>

#include "server/admission.h"
#include "server/auth.h"

namespace flatvpr::server {

struct MethodInfo {
  std::string_view path;  // "/flatvpr.v1.MapService/BuildMap"
  std::string_view name;  // "BuildMap" (unique over the services)
  Role role = Role::kRead;
  CallKind kind = CallKind::kUnary;
  bool open = false;  // health and reflection: no key, no admission
};

// Every method the server serves, ours first.
const std::vector<MethodInfo>& Methods();

// The method with full path `path`, or nullptr for one the server does not serve.
const MethodInfo* FindMethodByPath(std::string_view path);
// The flatvpr.v1 method called `name` ("BuildMap"), or nullptr.
const MethodInfo* FindMethodByName(std::string_view name);

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_METHOD_TABLE_H_
