// Server addresses ("host:port") as the CLI receives them.
#ifndef FLATVPR_CLIENT_TARGET_H_
#define FLATVPR_CLIENT_TARGET_H_

#include "absl/strings/string_view.h"

namespace flatvpr::client {

// True when `target` names this machine's loopback interface: host
// "127.x.y.z", "localhost" or "[::1]" (optionally with gRPC's "ipv4:",
// "ipv6:" or "dns:///" scheme prefix), followed by ":port". Used to keep
// the load generator (bench-query) off other machines.
bool IsLoopbackTarget(absl::string_view target);

}  // namespace flatvpr::client

#endif  // FLATVPR_CLIENT_TARGET_H_
