#include "server/auth.h"

#include <openssl/crypto.h>
#include <openssl/evp.h>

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

grpc::Status Authenticator::CheckHeader(std::optional<absl::string_view> authorization,
                                        Role required, absl::string_view method) const {
  if (keys_.empty()) return grpc::Status::OK;
  constexpr absl::string_view kPrefix = "Bearer ";
  if (!authorization.has_value() || authorization->substr(0, kPrefix.size()) != kPrefix) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "missing 'authorization: Bearer <api key>' metadata");
  }
  const std::array<uint8_t, 32> presented = Sha256(authorization->substr(kPrefix.size()));
  const Key* match = nullptr;
  for (const Key& key : keys_) {  // every key, whatever matched: constant time
    if (CRYPTO_memcmp(presented.data(), key.sha256.data(), presented.size()) == 0) match = &key;
  }
  if (match == nullptr) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED, "invalid API key");
  }
  if (static_cast<int>(match->role) < static_cast<int>(required)) {
    return grpc::Status(grpc::StatusCode::PERMISSION_DENIED,
                        absl::StrCat("API key '", match->name, "' has role ",
                                     RoleName(match->role), "; ", method, " needs ",
                                     RoleName(required)));
  }
  return grpc::Status::OK;
}

grpc::Status Authenticator::Check(const grpc::ServerContextBase& context, Role required,
                                  absl::string_view method) const {
  const auto& metadata = context.client_metadata();
  const auto it = metadata.find("authorization");
  std::optional<absl::string_view> header;
  if (it != metadata.end()) header = absl::string_view(it->second.data(), it->second.size());
  return CheckHeader(header, required, method);
}

}  // namespace flatvpr::server
