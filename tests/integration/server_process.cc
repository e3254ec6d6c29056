#include "tests/integration/server_process.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <thread>

#include "absl/strings/str_cat.h"
#include "client/client.h"

namespace flatvpr::integration {
namespace {

using Clock = std::chrono::steady_clock;

std::string ReadWholeFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// Forks and execs `binary args...` with stdout/stderr redirected to files
// (append mode). Returns the child's pid, or -1.
pid_t Spawn(const std::string& binary, const std::vector<std::string>& args,
            const std::string& out_path, const std::string& err_path) {
  std::vector<std::string> argv_storage = {binary};
  argv_storage.insert(argv_storage.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (std::string& arg : argv_storage) argv.push_back(arg.data());
  argv.push_back(nullptr);
  const pid_t pid = fork();
  if (pid == 0) {
    const int out = open(out_path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    const int err =
        out_path == err_path ? out : open(err_path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (out < 0 || err < 0) _exit(126);
    dup2(out, STDOUT_FILENO);
    dup2(err, STDERR_FILENO);
    execv(binary.c_str(), argv.data());
    _exit(127);
  }
  return pid;
}

// Waits up to `timeout_s` for `pid`; returns true and its wait status when
// it ended in time.
bool WaitFor(pid_t pid, double timeout_s, int* wait_status) {
  const auto deadline = Clock::now() + std::chrono::duration<double>(timeout_s);
  while (true) {
    const pid_t done = waitpid(pid, wait_status, WNOHANG);
    if (done == pid) return true;
    if (done < 0) return false;
    if (Clock::now() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

}  // namespace

const char* ServerBinary() {
  const char* other = std::getenv("FLATVPR_TEST_SERVER_BIN");
  return other != nullptr && *other != '\0' ? other : FLATVPR_SERVER_BIN;
}

absl::StatusOr<int> PickFreeLoopbackPort() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return absl::InternalError("socket() failed");
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  address.sin_port = 0;
  socklen_t length = sizeof(address);
  if (bind(fd, reinterpret_cast<sockaddr*>(&address), sizeof(address)) != 0 ||
      getsockname(fd, reinterpret_cast<sockaddr*>(&address), &length) != 0) {
    close(fd);
    return absl::InternalError("bind/getsockname on 127.0.0.1:0 failed");
  }
  const int port = ntohs(address.sin_port);
  close(fd);
  return port;
}

TempDir::TempDir() {
  std::string pattern = (std::filesystem::temp_directory_path() / "flatvpr_it_XXXXXX").string();
  if (mkdtemp(pattern.data()) == nullptr) std::abort();
  path_ = pattern;
}

TempDir::~TempDir() {
  std::error_code ignored;
  std::filesystem::remove_all(path_, ignored);
}

absl::StatusOr<std::unique_ptr<ServerProcess>> ServerProcess::Start(
    const std::string& db_path, const std::vector<std::string>& extra_flags,
    const client::ClientOptions& probe) {
  absl::StatusOr<int> port = PickFreeLoopbackPort();
  if (!port.ok()) return port.status();
  const std::string target = absl::StrCat("127.0.0.1:", *port);
  std::vector<std::string> args = {"--listen", target, "--db", db_path};
  args.insert(args.end(), extra_flags.begin(), extra_flags.end());
  const std::string log_path = db_path + ".log";
  const pid_t pid = Spawn(ServerBinary(), args, log_path, log_path);
  if (pid < 0) return absl::InternalError("fork failed");
  std::unique_ptr<ServerProcess> server(new ServerProcess(pid, target, log_path));

  const auto deadline = Clock::now() + std::chrono::seconds(20);
  client::ClientOptions options = probe;
  options.connect_timeout = absl::Milliseconds(250);
  options.call_timeout = absl::Seconds(2);
  while (Clock::now() < deadline) {
    int wait_status = 0;
    if (waitpid(pid, &wait_status, WNOHANG) == pid) {
      server->pid_ = -1;
      return absl::InternalError(
          absl::StrCat("flatvpr-server exited during start-up; log:\n", ReadWholeFile(log_path)));
    }
    absl::StatusOr<std::unique_ptr<client::Client>> client =
        client::Client::Connect(target, options);
    if (client.ok() && (*client)->Health().ok()) return server;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  return absl::DeadlineExceededError(
      absl::StrCat("flatvpr-server not healthy within 20 s; log:\n", ReadWholeFile(log_path)));
}

ServerProcess::~ServerProcess() {
  if (pid_ > 0) Kill();
}

absl::Status ServerProcess::Stop() {
  if (pid_ <= 0) return absl::FailedPreconditionError("not running");
  kill(pid_, SIGTERM);
  int wait_status = 0;
  if (!WaitFor(pid_, 20.0, &wait_status)) {
    Kill();
    return absl::InternalError("flatvpr-server ignored SIGTERM for 20 s (killed)");
  }
  pid_ = -1;
  if (WIFEXITED(wait_status) && WEXITSTATUS(wait_status) == 0) return absl::OkStatus();
  return absl::InternalError(absl::StrCat("flatvpr-server ended with ",
                                          WIFEXITED(wait_status)
                                              ? absl::StrCat("exit code ", WEXITSTATUS(wait_status))
                                              : absl::StrCat("signal ", WTERMSIG(wait_status))));
}

void ServerProcess::Kill() {
  if (pid_ <= 0) return;
  kill(pid_, SIGKILL);
  int wait_status = 0;
  waitpid(pid_, &wait_status, 0);
  pid_ = -1;
}

std::string ServerProcess::Log() const { return ReadWholeFile(log_path_); }

CommandResult RunCommand(const std::string& binary, const std::vector<std::string>& args,
                         double timeout_s) {
  TempDir scratch;
  const std::string out_path = scratch.File("stdout");
  const std::string err_path = scratch.File("stderr");
  CommandResult result;
  const pid_t pid = Spawn(binary, args, out_path, err_path);
  if (pid < 0) return result;
  int wait_status = 0;
  if (!WaitFor(pid, timeout_s, &wait_status)) {
    kill(pid, SIGKILL);
    waitpid(pid, &wait_status, 0);
    result.err = "(killed: timeout)\n";
  } else if (WIFEXITED(wait_status)) {
    result.exit_code = WEXITSTATUS(wait_status);
  }
  result.out = ReadWholeFile(out_path);
  result.err += ReadWholeFile(err_path);
  return result;
}

CommandResult RunCli(const std::string& target, const std::vector<std::string>& args) {
  std::vector<std::string> full = {"--server", target};
  full.insert(full.end(), args.begin(), args.end());
  return RunCommand(FLATVPR_CLI_BIN, full);
}

absl::Status GenerateWorld(const std::string& dir, int length_m, int sessions, int dim) {
  const CommandResult result = RunCommand(
      FLATVPR_SIM_BIN, {"--out", dir, "--length-m", std::to_string(length_m), "--sessions",
                        std::to_string(sessions), "--dim", std::to_string(dim), "--seed", "7"});
  if (result.exit_code != 0) {
    return absl::InternalError(absl::StrCat("flatvpr-sim failed: ", result.err));
  }
  return absl::OkStatus();
}

}  // namespace flatvpr::integration
