#include "server/auth.h"

#include <gtest/gtest.h>

#include <string>

#include "absl/strings/ascii.h"
#include "server/server_config.h"

namespace flatvpr::server {
namespace {

TEST(Sha256Hex, MatchesTheFips180Vectors) {
  EXPECT_EQ(Sha256Hex("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(Sha256Hex(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
}

TEST(ParseRole, KnowsTheThreeRoles) {
  EXPECT_EQ(*ParseRole("read"), Role::kRead);
  EXPECT_EQ(*ParseRole("write"), Role::kWrite);
  EXPECT_EQ(*ParseRole("admin"), Role::kAdmin);
  EXPECT_FALSE(ParseRole("root").ok());
  EXPECT_FALSE(ParseRole("Read").ok());
}

Authenticator ThreeKeys() {
  absl::StatusOr<Authenticator> auth = Authenticator::Create({
      {"robot-7", "read", Sha256Hex("r-key")},
      {"mapper", "write", Sha256Hex("w-key")},
      // Upper-case hex is accepted.
      {"ops", "admin", absl::AsciiStrToUpper(Sha256Hex("a-key"))},
  });
  EXPECT_TRUE(auth.ok()) << auth.status();
  return *std::move(auth);
}

TEST(Authenticator, WithoutKeysEverythingIsAllowed) {
  absl::StatusOr<Authenticator> auth = Authenticator::Create({});
  ASSERT_TRUE(auth.ok());
  EXPECT_FALSE(auth->enabled());
  EXPECT_TRUE(auth->CheckHeader(std::nullopt, Role::kAdmin, "Anything").ok());
}

TEST(Authenticator, MissingOrUnknownKeysAreUnauthenticated) {
  const Authenticator auth = ThreeKeys();
  EXPECT_TRUE(auth.enabled());
  for (const std::optional<absl::string_view> header :
       {std::optional<absl::string_view>(), std::optional<absl::string_view>("r-key"),
        std::optional<absl::string_view>("Bearer"), std::optional<absl::string_view>("Bearer "),
        std::optional<absl::string_view>("Bearer r-key "),
        std::optional<absl::string_view>("bearer r-key"),
        std::optional<absl::string_view>("Bearer nope")}) {
    const grpc::Status status = auth.CheckHeader(header, Role::kRead, "ListMaps");
    EXPECT_EQ(status.error_code(), grpc::StatusCode::UNAUTHENTICATED)
        << (header ? std::string(*header) : "(none)");
    // The message never echoes what was presented.
    if (header.has_value() && header->size() > 7) {
      EXPECT_EQ(status.error_message().find(std::string(header->substr(7))), std::string::npos);
    }
  }
}

TEST(Authenticator, RolesIncludeTheLowerOnesAndNothingMore) {
  const Authenticator auth = ThreeKeys();
  const struct {
    const char* header;
    Role required;
    bool allowed;
  } cases[] = {
      {"Bearer r-key", Role::kRead, true},   {"Bearer r-key", Role::kWrite, false},
      {"Bearer r-key", Role::kAdmin, false}, {"Bearer w-key", Role::kRead, true},
      {"Bearer w-key", Role::kWrite, true},  {"Bearer w-key", Role::kAdmin, false},
      {"Bearer a-key", Role::kRead, true},   {"Bearer a-key", Role::kWrite, true},
      {"Bearer a-key", Role::kAdmin, true},
  };
  for (const auto& c : cases) {
    const grpc::Status status = auth.CheckHeader(c.header, c.required, "UploadSession");
    SCOPED_TRACE(std::string(c.header) + " needs " + RoleName(c.required));
    if (c.allowed) {
      EXPECT_TRUE(status.ok()) << status.error_message();
    } else {
      EXPECT_EQ(status.error_code(), grpc::StatusCode::PERMISSION_DENIED);
      // Names the key's name, its role, the method and the role needed; not the key.
      EXPECT_NE(status.error_message().find("UploadSession"), std::string::npos);
      EXPECT_NE(status.error_message().find(RoleName(c.required)), std::string::npos);
      EXPECT_EQ(status.error_message().find("-key"), std::string::npos) << status.error_message();
    }
  }
  EXPECT_NE(auth.CheckHeader("Bearer r-key", Role::kWrite, "BuildMap")
                .error_message()
                .find("'robot-7' has role read"),
            std::string::npos);
}

TEST(Authenticator, TheLegacyAuthTokenIsAnAdminKey) {
  absl::StatusOr<Authenticator> auth = Authenticator::Create({}, "s3cret");
  ASSERT_TRUE(auth.ok());
  EXPECT_TRUE(auth->enabled());
  EXPECT_TRUE(auth->CheckHeader("Bearer s3cret", Role::kAdmin, "X").ok());
  EXPECT_EQ(auth->CheckHeader("Bearer s3cre", Role::kRead, "X").error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
}

TEST(Authenticator, CreateNamesTheBadKey) {
  const std::string good = Sha256Hex("k");
  const struct {
    std::vector<ApiKeyConfig> keys;
    const char* words;
  } cases[] = {
      {{{"", "read", good}}, "api_keys[0]: name"},
      {{{"a b", "read", good}}, "api_keys[0]: name may hold"},
      {{{std::string(65, 'a'), "read", good}}, "1 to 64"},
      {{{"a", "read", good}, {"a", "write", good}}, "api_keys[1]: duplicate name 'a'"},
      {{{"a", "superuser", good}}, "unknown role 'superuser'"},
      {{{"a", "read", good.substr(1)}}, "64 hex digits"},
      {{{"a", "read", "z" + good.substr(1)}}, "64 hex digits"},
      {{{"auth_token", "read", good}}, "reserved"},
  };
  for (const auto& c : cases) {
    absl::StatusOr<Authenticator> auth = Authenticator::Create(c.keys, "tok");
    ASSERT_FALSE(auth.ok()) << c.words;
    EXPECT_EQ(auth.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_NE(auth.status().message().find(c.words), std::string::npos) << auth.status();
  }
}

// Two "authorization" entries: which one counts would be the server's
// guess, so neither does (issue 13).
TEST(Authenticator, TwoAuthorizationHeadersAreUnauthenticated) {
  absl::StatusOr<Authenticator> auth =
      Authenticator::Create({{"reader", "read", Sha256Hex("good")}});
  ASSERT_TRUE(auth.ok()) << auth.status();
  Authenticator::Metadata one = {{"authorization", "Bearer good"}};
  absl::StatusOr<Authenticator::Caller> caller = auth->Identify(one);
  ASSERT_TRUE(caller.ok()) << caller.status();
  EXPECT_EQ(caller->key_name, "reader");
  EXPECT_EQ(caller->role, Role::kRead);
  Authenticator::Metadata two = {{"authorization", "Bearer good"},
                                 {"authorization", "Bearer other"}};
  absl::StatusOr<Authenticator::Caller> twice = auth->Identify(two);
  ASSERT_FALSE(twice.ok());
  EXPECT_EQ(twice.status().code(), absl::StatusCode::kUnauthenticated);
  EXPECT_NE(twice.status().message().find("more than one"), std::string::npos) << twice.status();
  EXPECT_EQ(auth->Identify({}).status().code(), absl::StatusCode::kUnauthenticated);
  // Without keys every caller is anonymous and allowed.
  absl::StatusOr<Authenticator> open = Authenticator::Create({});
  ASSERT_TRUE(open.ok());
  ASSERT_TRUE(open->Identify(two).ok());
  EXPECT_EQ(open->Identify(two)->key_name, "");
}

TEST(ServerConfig, ReadsApiKeysTlsAndInsecureFromJson) {
  ServerConfig config;
  ASSERT_TRUE(ApplyJsonConfig(R"({
      "api_keys": [{"name": "robot-7", "role": "read", "sha256": "ab"},
                   {"name": "ops", "role": "admin", "sha256": "cd"}],
      "insecure": true,
      "tls_cert_path": "/etc/flatvpr/cert.pem", "tls_key_path": "/etc/flatvpr/key.pem",
      "tls_client_ca_path": "/etc/flatvpr/ca.pem"})",
                              &config)
                  .ok());
  ASSERT_EQ(config.api_keys.size(), 2u);
  EXPECT_EQ(config.api_keys[1].name, "ops");
  EXPECT_EQ(config.api_keys[1].role, "admin");
  EXPECT_EQ(config.api_keys[1].sha256_hex, "cd");
  EXPECT_TRUE(config.insecure);
  EXPECT_EQ(config.tls_client_ca_path, "/etc/flatvpr/ca.pem");
  EXPECT_TRUE(config.Validate().ok());

  for (const char* bad : {R"({"api_keys": {}})", R"({"api_keys": [{"name": "a", "role": "read"}]})",
                          R"({"api_keys": [{"name": "a", "role": "read", "sha256": 5}]})",
                          R"({"api_keys": [{"name": "a", "role": "read", "sha256": "x", "k": 1}]})",
                          R"({"insecure": "yes"})"}) {
    ServerConfig c;
    EXPECT_EQ(ApplyJsonConfig(bad, &c).code(), absl::StatusCode::kInvalidArgument) << bad;
  }
  ServerConfig half;
  half.tls_cert_path = "cert.pem";
  EXPECT_EQ(half.Validate().code(), absl::StatusCode::kInvalidArgument);
  ServerConfig ca_only;
  ca_only.tls_client_ca_path = "ca.pem";
  EXPECT_EQ(ca_only.Validate().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::server
