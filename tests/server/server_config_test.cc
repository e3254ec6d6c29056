#include "server/server_config.h"

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace flatvpr::server {
namespace {

absl::StatusOr<ParsedCommandLine> Parse(std::vector<std::string> args) {
  args.insert(args.begin(), "flatvpr-server");
  std::vector<const char*> argv;
  for (const std::string& arg : args) argv.push_back(arg.c_str());
  return ParseCommandLine(static_cast<int>(argv.size()), argv.data());
}

TEST(ServerConfigTest, DefaultsAreValidAndDocumented) {
  auto parsed = Parse({});
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_FALSE(parsed->exit_now);
  EXPECT_EQ(parsed->config.listen_address, "127.0.0.1:50051");
  EXPECT_EQ(parsed->config.database_path, "./flatvpr.db");
  EXPECT_EQ(parsed->config.log_level, "info");
  EXPECT_TRUE(parsed->config.auth_token.empty());
}

TEST(ServerConfigTest, FlagsOverrideTheConfigFile) {
  const std::string path = ::testing::TempDir() + "/flatvpr_server_config_test.json";
  {
    std::ofstream out(path);
    out << R"({"listen_address": "127.0.0.1:6000", "database_path": "/tmp/a.db",
               "job_threads": 3, "log_level": "debug"})";
  }
  auto parsed = Parse({"--config", path, "--db", "/tmp/b.db", "--map-cache", "2"});
  std::remove(path.c_str());
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_EQ(parsed->config.listen_address, "127.0.0.1:6000");  // file
  EXPECT_EQ(parsed->config.database_path, "/tmp/b.db");        // flag beats file
  EXPECT_EQ(parsed->config.job_threads, 3);                     // file
  EXPECT_EQ(parsed->config.log_level, "debug");                 // file
  EXPECT_EQ(parsed->config.map_cache_capacity, 2);              // flag
}

// A secret on the command line is readable by every local user (ps,
// /proc/PID/cmdline): --auth-token is refused, saying where to put it.
TEST(ServerConfigTest, AuthTokenFlagIsRefusedAndTheFileOrEnvironmentTakeIt) {
  auto refused = Parse({"--auth-token", "s3cret"});
  ASSERT_TRUE(refused.ok()) << refused.status();
  EXPECT_TRUE(refused->exit_now);
  EXPECT_EQ(refused->exit_code, 2);
  EXPECT_NE(refused->message.find("--auth-token-file"), std::string::npos) << refused->message;
  EXPECT_EQ(refused->message.find("s3cret"), std::string::npos) << refused->message;

  const std::string path = ::testing::TempDir() + "/flatvpr_token";
  {
    std::ofstream out(path);
    out << "from-file\nsecond line ignored\n";
  }
  auto from_file = Parse({"--auth-token-file", path});
  ASSERT_TRUE(from_file.ok()) << from_file.status();
  EXPECT_EQ(from_file->config.auth_token, "from-file");

  ::setenv("FLATVPR_AUTH_TOKEN", "from-env", 1);
  auto from_env = Parse({});
  auto file_wins = Parse({"--auth-token-file", path});
  ::unsetenv("FLATVPR_AUTH_TOKEN");
  ASSERT_TRUE(from_env.ok() && file_wins.ok());
  EXPECT_EQ(from_env->config.auth_token, "from-env");
  EXPECT_EQ(file_wins->config.auth_token, "from-file");

  {
    std::ofstream out(path);
    out << "\n";
  }
  EXPECT_EQ(Parse({"--auth-token-file", path}).status().code(), absl::StatusCode::kInvalidArgument);
  std::remove(path.c_str());
  EXPECT_EQ(Parse({"--auth-token-file", path}).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ServerConfigTest, ChannelArgumentLimitsMustFitAnInt) {
  ServerConfig config;
  config.limits.keepalive_time_ms = int64_t{1} << 40;
  const absl::Status status = config.Validate();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("keepalive_time_ms"), std::string::npos) << status;
}

TEST(ServerConfigTest, UnknownJsonKeyIsRefused) {
  ServerConfig config;
  const absl::Status status = ApplyJsonConfig(R"({"listen_adress": "x:1"})", &config);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("listen_adress"), std::string::npos);
}

TEST(ServerConfigTest, WrongJsonTypeIsRefused) {
  ServerConfig config;
  EXPECT_EQ(ApplyJsonConfig(R"({"job_threads": "two"})", &config).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ApplyJsonConfig("not json", &config).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ApplyJsonConfig("[1, 2]", &config).code(), absl::StatusCode::kInvalidArgument);
}

TEST(ServerConfigTest, InvalidValuesAreRefused) {
  EXPECT_EQ(Parse({"--job-threads", "0"}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(Parse({"--log-level", "loud"}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(Parse({"--listen", "nocolon"}).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(Parse({"--config", "/nonexistent/flatvpr.json"}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ServerConfigTest, MetricsAddressIsOffByDefaultAndSetByKeyOrFlag) {
  auto defaults = Parse({});
  ASSERT_TRUE(defaults.ok()) << defaults.status();
  EXPECT_EQ(defaults->config.metrics_address, "");
  ServerConfig config;
  ASSERT_TRUE(ApplyJsonConfig(R"({"metrics_address": "0.0.0.0:9464"})", &config).ok());
  EXPECT_EQ(config.metrics_address, "0.0.0.0:9464");
  auto flag = Parse({"--metrics-listen", "127.0.0.1:0"});
  ASSERT_TRUE(flag.ok()) << flag.status();
  EXPECT_EQ(flag->config.metrics_address, "127.0.0.1:0");
  EXPECT_EQ(Parse({"--metrics-listen", "9464"}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(Parse({"--metrics-listen", "127.0.0.1:1,127.0.0.1:2"}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ServerConfigTest, BadFlagAsksToExitWithUsage) {
  auto parsed = Parse({"--no-such-flag"});
  ASSERT_TRUE(parsed.ok());
  EXPECT_TRUE(parsed->exit_now);
  EXPECT_NE(parsed->exit_code, 0);
  auto help = Parse({"--help"});
  ASSERT_TRUE(help.ok());
  EXPECT_TRUE(help->exit_now);
  EXPECT_EQ(help->exit_code, 0);
  EXPECT_NE(help->message.find("--db"), std::string::npos);
}

TEST(ServerConfigTest, JsonCommentsAreAccepted) {
  ServerConfig config;
  const absl::Status status = ApplyJsonConfig(R"({
    // a line comment
    "job_threads": 3,  /* a block comment */
    /* spanning
       lines */ "auth_token": "a//b/*c*/"
  })",
                                              &config);
  ASSERT_TRUE(status.ok()) << status;
  EXPECT_EQ(config.job_threads, 3);
  EXPECT_EQ(config.auth_token, "a//b/*c*/");  // comment markers inside a string are text
  EXPECT_EQ(ApplyJsonConfig("{\"job_threads\": 2 /* unterminated", &config).code(),
            absl::StatusCode::kInvalidArgument);
}

// deploy/flatvpr-server.jsonc, found from this source file's path (the build
// passes absolute source paths to the compiler).
std::string ReadExampleConfig() {
  const std::filesystem::path path =
      std::filesystem::path(__FILE__).parent_path() / "../../deploy/flatvpr-server.jsonc";
  std::ifstream in(path);
  EXPECT_TRUE(in.good()) << "cannot read " << path;
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

TEST(ServerConfigTest, DeployExampleConfigParsesAndValidates) {
  ServerConfig config;
  const absl::Status status = ApplyJsonConfig(ReadExampleConfig(), &config);
  ASSERT_TRUE(status.ok()) << status;
  EXPECT_TRUE(config.Validate().ok()) << config.Validate();
  EXPECT_EQ(config.database_path, "/var/lib/flatvpr/flatvpr.db");
}

TEST(ServerConfigTest, DeployExampleConfigSetsEveryField) {
  // Every field starts at a value no sane config holds; after the file is
  // applied, none may be left. A field added to ServerConfig must be added
  // here and to deploy/flatvpr-server.jsonc.
  ServerConfig config;
  config.listen_address = "<unset>";
  config.database_path = "<unset>";
  config.worker_threads = -7;
  config.job_threads = -7;
  config.job_queue_capacity = -7;
  config.max_message_bytes = -7;
  config.log_level = "<unset>";
  config.map_cache_capacity = -7;
  config.auth_token = "<unset>";
  config.api_keys = {{"<unset>", "<unset>", "<unset>"}};
  config.insecure = true;
  config.tls_cert_path = "<unset>";
  config.tls_key_path = "<unset>";
  config.tls_client_ca_path = "<unset>";
  config.metrics_address = "<unset>";
  for (std::string_view name : LimitNames()) ASSERT_TRUE(SetLimit(name, -7, &config.limits).ok());
  ASSERT_TRUE(ApplyJsonConfig(ReadExampleConfig(), &config).ok());
  for (std::string_view name : LimitNames()) {
    absl::StatusOr<int64_t> value = GetLimit(name, config.limits);
    ASSERT_TRUE(value.ok());
    EXPECT_NE(*value, -7) << "deploy/flatvpr-server.jsonc does not set limits." << name;
  }
  EXPECT_NE(config.listen_address, "<unset>");
  EXPECT_NE(config.database_path, "<unset>");
  EXPECT_NE(config.worker_threads, -7);
  EXPECT_NE(config.job_threads, -7);
  EXPECT_NE(config.job_queue_capacity, -7);
  EXPECT_NE(config.max_message_bytes, -7);
  EXPECT_NE(config.log_level, "<unset>");
  EXPECT_NE(config.map_cache_capacity, -7);
  EXPECT_NE(config.auth_token, "<unset>");
  ASSERT_FALSE(config.api_keys.empty());
  EXPECT_NE(config.api_keys[0].name, "<unset>");
  EXPECT_FALSE(config.insecure);
  EXPECT_NE(config.tls_cert_path, "<unset>");
  EXPECT_NE(config.tls_key_path, "<unset>");
  EXPECT_NE(config.tls_client_ca_path, "<unset>");
  EXPECT_NE(config.metrics_address, "<unset>");
}

TEST(ServerConfigTest, LimitsComeFromTheFileAndFromRepeatedLimitFlags) {
  const std::string path = ::testing::TempDir() + "/flatvpr_server_limits_test.json";
  {
    std::ofstream out(path);
    out << R"({"limits": {"max_sessions": 10, "max_maps": 20, "max_inflight_requests": 3}})";
  }
  auto parsed = Parse({"--config", path, "--limit", "max_maps=5", "--limit",
                       "max_streams_per_connection=7"});
  std::remove(path.c_str());
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  const ServerLimits& limits = parsed->config.limits;
  EXPECT_EQ(limits.max_sessions, 10);
  EXPECT_EQ(limits.max_maps, 5);  // the flag wins
  EXPECT_EQ(limits.max_inflight_requests, 3);
  EXPECT_EQ(limits.max_streams_per_connection, 7);
  EXPECT_EQ(limits.max_localize_particles, ServerLimits{}.max_localize_particles);
}

TEST(ServerConfigTest, BadLimitsAreRefusedByName) {
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"--limit", "max_bananas=3"},
        std::vector<std::string>{"--limit", "max_maps"},
        std::vector<std::string>{"--limit", "max_maps=many"},
        std::vector<std::string>{"--limit", "max_maps=0"}}) {
    auto parsed = Parse(args);
    ASSERT_FALSE(parsed.ok()) << args[1];
    EXPECT_EQ(parsed.status().code(), absl::StatusCode::kInvalidArgument);
    const std::string name = args[1].substr(0, args[1].find('='));
    EXPECT_NE(parsed.status().message().find(name), std::string::npos) << parsed.status();
  }
  ServerConfig config;
  EXPECT_FALSE(ApplyJsonConfig(R"({"limits": {"max_maps": "ten"}})", &config).ok());
  EXPECT_FALSE(ApplyJsonConfig(R"({"limits": [1]})", &config).ok());
  const absl::Status unknown = ApplyJsonConfig(R"({"limits": {"max_frogs": 1}})", &config);
  EXPECT_NE(unknown.message().find("max_frogs"), std::string::npos) << unknown;
}

}  // namespace
}  // namespace flatvpr::server
