#include "server/auth.h"

#include <openssl/crypto.h>
#include <openssl/evp.h>

#include <iterator>
#include <set>

#include "absl/strings/ascii.h"
#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"

namespace flatvpr::server {
namespace {

std::array<uint8_t, 32> Sha256(absl::string_view text) {
  std::array<uint8_t, 32> digest{};
  unsigned int length = 0;
  EVP_Digest(text.data(), text.size(), digest.data(), &length, EVP_sha256(), nullptr);
  return digest;
}

}  // namespace

absl::StatusOr<Role> ParseRole(absl::string_view name) {
  if (name == "read") return Role::kRead;
  if (name == "write") return Role::kWrite;
  if (name == "admin") return Role::kAdmin;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown role '", name, "' (read, write or admin)"));
}

const char* RoleName(Role role) {
  switch (role) {
    case Role::kRead:
      return "read";
    case Role::kWrite:
      return "write";
    case Role::kAdmin:
      return "admin";
  }
  return "unknown";
}

std::string Sha256Hex(absl::string_view text) {
  const std::array<uint8_t, 32> digest = Sha256(text);
  return absl::BytesToHexString(
      absl::string_view(reinterpret_cast<const char*>(digest.data()), digest.size()));
}

absl::StatusOr<Authenticator> Authenticator::Create(const std::vector<ApiKeyConfig>& keys,
                                                    const std::string& auth_token) {
  Authenticator auth;
  std::set<std::string> names;
  for (size_t i = 0; i < keys.size(); ++i) {
    const ApiKeyConfig& key = keys[i];
    const std::string which = absl::StrCat("api_keys[", i, "]");
    if (key.name.empty() || key.name.size() > 64) {
      return absl::InvalidArgumentError(absl::StrCat(which, ": name must be 1 to 64 characters"));
    }
    for (const char c : key.name) {
      if (!absl::ascii_isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '_' && c != '.') {
        return absl::InvalidArgumentError(
            absl::StrCat(which, ": name may hold only letters, digits, '-', '_' and '.'"));
      }
    }
    if (!names.insert(key.name).second) {
      return absl::InvalidArgumentError(absl::StrCat(which, ": duplicate name '", key.name, "'"));
    }
    absl::StatusOr<Role> role = ParseRole(key.role);
    if (!role.ok()) return absl::InvalidArgumentError(absl::StrCat(which, ": ", role.status().message()));
    const std::string hex = absl::AsciiStrToLower(key.sha256_hex);
    if (hex.size() != 64 || hex.find_first_not_of("0123456789abcdef") != std::string::npos) {
      return absl::InvalidArgumentError(absl::StrCat(
          which, " ('", key.name, "'): sha256 must be 64 hex digits (printf %s KEY | sha256sum)"));
    }
    Key stored{key.name, *role, {}};
    const std::string bytes = absl::HexStringToBytes(hex);
    std::copy(bytes.begin(), bytes.end(), stored.sha256.begin());
    auth.keys_.push_back(std::move(stored));
  }
  if (!auth_token.empty()) {
    if (!names.insert("auth_token").second) {
      return absl::InvalidArgumentError("the key name 'auth_token' is reserved for auth_token");
    }
    auth.keys_.push_back(Key{"auth_token", Role::kAdmin, Sha256(auth_token)});
  }
  return auth;
}

absl::StatusOr<const Authenticator::Key*> Authenticator::Match(
    std::optional<absl::string_view> authorization) const {
  constexpr absl::string_view kPrefix = "Bearer ";
  if (!authorization.has_value() || authorization->substr(0, kPrefix.size()) != kPrefix) {
    return absl::UnauthenticatedError("missing 'authorization: Bearer <api key>' metadata");
  }
  const std::array<uint8_t, 32> presented = Sha256(authorization->substr(kPrefix.size()));
  const Key* match = nullptr;
  for (const Key& key : keys_) {  // every key, whatever matched: constant time
    if (CRYPTO_memcmp(presented.data(), key.sha256.data(), presented.size()) == 0) match = &key;
  }
  if (match == nullptr) return absl::UnauthenticatedError("invalid API key");
  return match;
}

grpc::Status Authenticator::Authorize(const Caller& caller, Role required,
                                      absl::string_view method) {
  if (static_cast<int>(caller.role) < static_cast<int>(required)) {
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED,
                        absl::StrCat("API key '", caller.key_name, "' has role ",
                                     RoleName(caller.role), "; ", method, " needs ",
                                     RoleName(required)));
  }
  return grpc::Status::OK;
}

absl::StatusOr<std::optional<absl::string_view>> Authenticator::AuthorizationOf(
    const Metadata& metadata) {
  const auto [first, last] = metadata.equal_range("authorization");
  if (first == last) return std::optional<absl::string_view>();
  if (std::next(first) != last) {
    return absl::UnauthenticatedError(
        "more than one 'authorization' metadata entry: send exactly one");
  }
  return std::optional<absl::string_view>(
      absl::string_view(first->second.data(), first->second.size()));
}

absl::StatusOr<Authenticator::Caller> Authenticator::Identify(const Metadata& metadata) const {
  if (keys_.empty()) return Caller{};
  absl::StatusOr<std::optional<absl::string_view>> header = AuthorizationOf(metadata);
  if (!header.ok()) return header.status();
  absl::StatusOr<const Key*> key = Match(*header);
  if (!key.ok()) return key.status();
  return Caller{(*key)->name, (*key)->role};
}

grpc::Status Authenticator::CheckHeader(std::optional<absl::string_view> authorization,
                                        Role required, absl::string_view method) const {
  if (keys_.empty()) return grpc::Status::OK;
  absl::StatusOr<const Key*> key = Match(authorization);
  if (!key.ok()) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, std::string(key.status().message()));
  }
  return Authorize(Caller{(*key)->name, (*key)->role}, required, method);
}

grpc::Status Authenticator::Check(const grpc::ServerContextBase& context, Role required,
                                  absl::string_view method, std::string* key_name) const {
  if (keys_.empty()) return grpc::Status::OK;
  absl::StatusOr<Caller> caller = Identify(context.client_metadata());
  if (!caller.ok()) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, std::string(caller.status().message()));
  }
  if (key_name != nullptr) *key_name = caller->key_name;
  return Authorize(*caller, required, method);
}

}  // namespace flatvpr::server
