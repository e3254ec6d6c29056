// Test harness of the integration tests: the real flatvpr-server binary run
// as a child process on a free loopback port, and the real `flatvpr` CLI run
// to completion with its output captured.
//
// Paths of the binaries are compiled in from CMake generator expressions
// (FLATVPR_SERVER_BIN, FLATVPR_CLI_BIN, FLATVPR_SIM_BIN). Every wait is
// bounded; a ServerProcess still running at destruction is SIGKILLed.
// Not thread-safe.
#ifndef FLATVPR_TESTS_INTEGRATION_SERVER_PROCESS_H_
#define FLATVPR_TESTS_INTEGRATION_SERVER_PROCESS_H_

#include <sys/types.h>

#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/client.h"

namespace flatvpr::integration {

// The flatvpr-server binary the tests run: $FLATVPR_TEST_SERVER_BIN when set
// (e.g. an older build, to show what a regression test catches), else the
// one built with the tests.
const char* ServerBinary();

// A free TCP port on 127.0.0.1 (bound once and released; the small race with
// other processes is acceptable in tests).
absl::StatusOr<int> PickFreeLoopbackPort();

// A fresh directory under the system temp directory, removed by the destructor.
class TempDir {
 public:
  TempDir();
  ~TempDir();
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  const std::string& path() const { return path_; }
  std::string File(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

class ServerProcess {
 public:
  // Starts flatvpr-server --listen 127.0.0.1:<free port> --db `db_path`
  // (plus `extra_flags`), its output appended to `db_path`.log, and waits up
  // to 20 s until its health check answers SERVING (probed with
  // `probe`'s TLS settings, for a server started with TLS flags).
  static absl::StatusOr<std::unique_ptr<ServerProcess>> Start(
      const std::string& db_path, const std::vector<std::string>& extra_flags = {},
      const client::ClientOptions& probe = {});
  ~ServerProcess();
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;

  // "127.0.0.1:<port>".
  const std::string& target() const { return target_; }
  pid_t pid() const { return pid_; }

  // SIGTERM, then waits up to 20 s (SIGKILL after that). Returns the exit
  // status: OK for exit code 0, Internal otherwise (with the code or signal).
  absl::Status Stop();
  // SIGKILL and reap, at once (a crash).
  void Kill();
  // The server's log so far (for failure messages).
  std::string Log() const;

 private:
  ServerProcess(pid_t pid, std::string target, std::string log_path)
      : pid_(pid), target_(std::move(target)), log_path_(std::move(log_path)) {}

  pid_t pid_;
  std::string target_;
  std::string log_path_;
};

// The result of running a program to completion.
struct CommandResult {
  int exit_code = -1;  // -1 when killed by a signal or not run
  std::string out;     // stdout
  std::string err;     // stderr
};

// Runs `binary` with `args`, waiting up to `timeout_s` (then SIGKILL).
CommandResult RunCommand(const std::string& binary, const std::vector<std::string>& args,
                         double timeout_s = 60.0);

// Runs the flatvpr CLI with `--server target` prepended to `args`.
CommandResult RunCli(const std::string& target, const std::vector<std::string>& args);

// Writes a synthetic world with flatvpr-sim (fixed documented parameters:
// `length_m`, `sessions`, `dim`, seed 7) into `dir`.
absl::Status GenerateWorld(const std::string& dir, int length_m, int sessions, int dim);

}  // namespace flatvpr::integration

#endif  // FLATVPR_TESTS_INTEGRATION_SERVER_PROCESS_H_
