// API-key authentication and role-based authorisation of RPCs.
//
// A request carries "authorization: Bearer <key>" in its metadata. The
// server stores only the SHA-256 of each key (ServerConfig::api_keys, hex),
// hashes the presented key and compares it with every stored hash in
// constant time (CRYPTO_memcmp, and no early exit over the keys), so that
// neither a key nor which key nearly matched leaks through timing.
//
// Roles are ordered, each including the ones before it:
//   read  — queries, Localize, Reconstruct, evaluation, pose graphs, get/list/
//           watch, export and session download;
//   write — uploads, builds, training, imports, deletes, cancels;
//   admin — everything (backups and administration).
// With no key configured (and no legacy auth_token) every RPC is allowed:
// the server then refuses to listen beyond loopback unless started with
// --insecure (FlatVprServer::Start). Health checks and reflection never ask.
//
// Errors: UNAUTHENTICATED without the metadata, with more than one
// "authorization" entry (which one would count is ambiguous) or with a key
// that matches none; PERMISSION_DENIED for a valid key whose role is below
// the RPC's. Messages name the key (its configured name) and the roles,
// never the key.
//
// Thread-safety: immutable after Create; Check is const and safe to call
// concurrently.
#ifndef FLATVPR_SERVER_AUTH_H_
#define FLATVPR_SERVER_AUTH_H_

#include <array>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <grpcpp/server_context.h>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "server/server_config.h"

namespace flatvpr::server {

enum class Role : int { kRead = 1, kWrite = 2, kAdmin = 3 };

// "read" | "write" | "admin"; InvalidArgument otherwise.
absl::StatusOr<Role> ParseRole(absl::string_view name);
const char* RoleName(Role role);

// SHA-256 of `text` as 64 lowercase hex digits (as `sha256sum` prints it).
std::string Sha256Hex(absl::string_view text);

class Authenticator {
 public:
  // Keys from the configuration, plus the legacy shared `auth_token` (when
  // not empty) as an admin key named "auth_token". InvalidArgument naming
  // the key: an empty or duplicate name, an unknown role, a hash that is not
  // 64 hex digits.
  static absl::StatusOr<Authenticator> Create(const std::vector<ApiKeyConfig>& keys,
                                              const std::string& auth_token = "");

  // True when at least one key is configured.
  bool enabled() const { return !keys_.empty(); }

  // Who sends a request with this client metadata: the configured name of
  // its key (empty when no key is configured), or UNAUTHENTICATED (no
  // header, several, or an unknown key).
  struct Caller {
    std::string key_name;
    Role role = Role::kAdmin;
  };
  using Metadata = std::multimap<grpc::string_ref, grpc::string_ref>;
  absl::StatusOr<Caller> Identify(const Metadata& metadata) const;

  // OK, UNAUTHENTICATED or PERMISSION_DENIED for a request whose
  // "authorization" metadata is `authorization` (nullopt when absent) and
  // that needs `required`; `method` names the RPC in the message.
  grpc::Status CheckHeader(std::optional<absl::string_view> authorization, Role required,
                           absl::string_view method) const;

  // As CheckHeader with the metadata of `context` (several headers:
  // UNAUTHENTICATED); `key_name` (optional) receives the caller's key name.
  grpc::Status Check(const grpc::ServerContextBase& context, Role required,
                     absl::string_view method, std::string* key_name = nullptr) const;

 private:
  struct Key {
    std::string name;
    Role role;
    std::array<uint8_t, 32> sha256;
  };
  // The key of the header, or UNAUTHENTICATED (keys_ not empty).
  absl::StatusOr<const Key*> Match(std::optional<absl::string_view> authorization) const;
  // PERMISSION_DENIED unless `caller`'s role includes `required`.
  static grpc::Status Authorize(const Caller& caller, Role required, absl::string_view method);
  // The one "authorization" value of `metadata` (nullopt when absent), or
  // UNAUTHENTICATED when there are several.
  static absl::StatusOr<std::optional<absl::string_view>> AuthorizationOf(const Metadata& metadata);

  std::vector<Key> keys_;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_AUTH_H_
