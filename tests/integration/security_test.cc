// API keys with roles and TLS against the real server binary and CLI:
// UNAUTHENTICATED / PERMISSION_DENIED by role, health open without a key,
// refusal to serve beyond loopback without keys, TLS and mutual TLS with
// certificates made at test time by openssl.
#include <cstdlib>
#include <fstream>

#include "server/auth.h"
#include "tests/integration/service_fixture.h"

namespace flatvpr::integration {
namespace {

constexpr char kReadKey[] = "read-key-4f1c";
constexpr char kWriteKey[] = "write-key-9a2e";

class SecurityTest : public ServiceTest {
 protected:
  std::string WriteConfig(const std::string& json) {
    const std::string path = dir_.File("server.jsonc");
    std::ofstream(path) << json;
    return path;
  }

  CommandResult Cli(const std::string& key, std::vector<std::string> args) {
    if (!key.empty()) args.insert(args.begin(), {"--api-key", key});
    return RunCli(server_->target(), args);
  }

  // openssl: a CA, and a certificate it signs for `cn` (SAN 127.0.0.1, localhost).
  void MakeCertificate(const std::string& name, const std::string& cn) {
    const std::string key = dir_.File(name + ".key"), csr = dir_.File(name + ".csr");
    const std::string ext = dir_.File(name + ".ext");
    std::ofstream(ext) << "subjectAltName=IP:127.0.0.1,DNS:localhost\n";
    ASSERT_EQ(RunCommand("/usr/bin/openssl", {"req", "-new", "-newkey", "rsa:2048", "-nodes",
                                              "-keyout", key, "-out", csr, "-subj", "/CN=" + cn})
                  .exit_code,
              0);
    ASSERT_EQ(RunCommand("/usr/bin/openssl",
                         {"x509", "-req", "-in", csr, "-CA", dir_.File("ca.pem"), "-CAkey",
                          dir_.File("ca.key"), "-CAcreateserial", "-out", dir_.File(name + ".pem"),
                          "-days", "2", "-extfile", ext})
                  .exit_code,
              0);
  }
  void MakeCa() {
    const CommandResult ca = RunCommand(
        "/usr/bin/openssl", {"req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout",
                             dir_.File("ca.key"), "-out", dir_.File("ca.pem"), "-days", "2",
                             "-subj", "/CN=flatvpr test CA"});
    ASSERT_EQ(ca.exit_code, 0) << ca.err;
  }
};

TEST_F(SecurityTest, RolesDecideWhatEachKeyMayDo) {
  const std::string config = WriteConfig(absl::StrCat(R"({
    // Keys are stored as their SHA-256.
    "api_keys": [
      {"name": "robot", "role": "read", "sha256": ")", server::Sha256Hex(kReadKey), R"("},
      {"name": "mapper", "role": "write", "sha256": ")", server::Sha256Hex(kWriteKey), R"("}
    ]})"));
  StartServer({"--log-level", "warn", "--config", config});
  // Health needs no key.
  EXPECT_EQ(Cli("", {"health"}).exit_code, 0);
  // No key, a wrong key: UNAUTHENTICATED; the message never shows the key.
  const CommandResult none = Cli("", {"sessions"});
  EXPECT_NE(none.exit_code, 0);
  EXPECT_NE(none.err.find("UNAUTHENTICATED"), std::string::npos) << none.err;
  const CommandResult wrong = Cli("not-a-key", {"sessions"});
  EXPECT_NE(wrong.err.find("UNAUTHENTICATED"), std::string::npos) << wrong.err;
  EXPECT_EQ(wrong.err.find("not-a-key"), std::string::npos) << wrong.err;
  // read: list yes, upload no (PERMISSION_DENIED naming the role), nothing stored.
  EXPECT_EQ(Cli(kReadKey, {"sessions"}).exit_code, 0);
  const CommandResult denied = Cli(kReadKey, {"upload", "--world", world_dir_});
  EXPECT_NE(denied.exit_code, 0);
  EXPECT_NE(denied.err.find("PERMISSION_DENIED"), std::string::npos) << denied.err;
  EXPECT_NE(denied.err.find("'robot' has role read; UploadSession needs write"), std::string::npos)
      << denied.err;
  EXPECT_EQ(denied.err.find(kReadKey), std::string::npos);
  // write: upload works; read then sees the sessions; the env variable works too.
  const CommandResult uploaded = Cli(kWriteKey, {"upload", "--world", world_dir_});
  ASSERT_EQ(uploaded.exit_code, 0) << uploaded.err;
  ASSERT_EQ(setenv("FLATVPR_API_KEY", kReadKey, 1), 0);
  const CommandResult listed = RunCli(server_->target(), {"--json", "sessions"});
  unsetenv("FLATVPR_API_KEY");
  ASSERT_EQ(listed.exit_code, 0) << listed.err;
  EXPECT_EQ(ParseJson(listed).size(), static_cast<size_t>(kSessions)) << listed.out;
  // read may not delete; write may.
  EXPECT_NE(Cli(kReadKey, {"delete", "session", "1"}).err.find("PERMISSION_DENIED"),
            std::string::npos);
  EXPECT_EQ(Cli(kWriteKey, {"delete", "session", "1"}).exit_code, 0);
}

TEST_F(SecurityTest, RefusesToServeBeyondLoopbackWithoutKeys) {
  // Exits before binding anything: no socket is opened on 0.0.0.0.
  const CommandResult refused = RunCommand(
      FLATVPR_SERVER_BIN_FOR_TEST, {"--listen", "0.0.0.0:0", "--db", dir_.File("x.db")}, 20);
  EXPECT_EQ(refused.exit_code, 1);
  EXPECT_NE((refused.out + refused.err).find("without API keys"), std::string::npos)
      << refused.out << refused.err;
  const CommandResult half_tls = RunCommand(
      FLATVPR_SERVER_BIN_FOR_TEST,
      {"--listen", "127.0.0.1:0", "--db", dir_.File("y.db"), "--tls-cert", dir_.File("none.pem")},
      20);
  EXPECT_EQ(half_tls.exit_code, 2);
  EXPECT_NE(half_tls.err.find("tls_key_path"), std::string::npos) << half_tls.err;
}

TEST_F(SecurityTest, TlsAndMutualTls) {
  MakeCa();
  ASSERT_NO_FATAL_FAILURE(MakeCertificate("server", "localhost"));
  ASSERT_NO_FATAL_FAILURE(MakeCertificate("robot", "robot-7"));
  client::ClientOptions tls;
  tls.tls_ca_path = dir_.File("ca.pem");
  {
    absl::StatusOr<std::unique_ptr<ServerProcess>> server = ServerProcess::Start(
        db_path_,
        {"--log-level", "warn", "--tls-cert", dir_.File("server.pem"), "--tls-key",
         dir_.File("server.key")},
        tls);
    ASSERT_TRUE(server.ok()) << server.status();
    const std::string target = (*server)->target();
    EXPECT_EQ(RunCli(target, {"--tls-ca", dir_.File("ca.pem"), "health"}).exit_code, 0);
    const CommandResult listed =
        RunCli(target, {"--tls-ca", dir_.File("ca.pem"), "--json", "sessions"});
    EXPECT_EQ(listed.exit_code, 0) << listed.err;
    // A plaintext client cannot talk to a TLS server.
    EXPECT_NE(RunCli(target, {"--connect-timeout-s", "2", "health"}).exit_code, 0);
    // Nor can one that trusts another CA (the server's own certificate as CA).
    EXPECT_NE(RunCli(target, {"--connect-timeout-s", "2", "--tls-ca", dir_.File("robot.pem"),
                              "health"})
                  .exit_code,
              0);
  }
  {
    client::ClientOptions mutual = tls;
    mutual.tls_cert_path = dir_.File("robot.pem");
    mutual.tls_key_path = dir_.File("robot.key");
    absl::StatusOr<std::unique_ptr<ServerProcess>> server = ServerProcess::Start(
        db_path_,
        {"--log-level", "warn", "--tls-cert", dir_.File("server.pem"), "--tls-key",
         dir_.File("server.key"), "--tls-client-ca", dir_.File("ca.pem")},
        mutual);
    ASSERT_TRUE(server.ok()) << server.status();
    const std::string target = (*server)->target();
    EXPECT_EQ(RunCli(target, {"--tls-ca", dir_.File("ca.pem"), "--tls-cert", dir_.File("robot.pem"),
                              "--tls-key", dir_.File("robot.key"), "sessions"})
                  .exit_code,
              0);
    // Without a client certificate the handshake fails.
    EXPECT_NE(RunCli(target, {"--connect-timeout-s", "2", "--tls-ca", dir_.File("ca.pem"),
                              "sessions"})
                  .exit_code,
              0);
  }
}

}  // namespace
}  // namespace flatvpr::integration
