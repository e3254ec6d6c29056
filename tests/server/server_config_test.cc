#include "server/server_config.h"

#include <cstdio>
#include <fstream>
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

}  // namespace
}  // namespace flatvpr::server
