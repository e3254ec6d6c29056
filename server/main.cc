// flatvpr-server: the FlatVPR map service. See server/server_config.h for the
// flags and config file, DESIGN.md §9 for the API.
#include <cstdio>
#include <thread>

#include <spdlog/spdlog.h>

#include "server/flatvpr_server.h"
#include "server/server_config.h"
#include "server/shutdown_signal.h"
#include "storage/backup.h"

int main(int argc, char** argv) {
  using flatvpr::server::FlatVprServer;
  // Before any thread exists, so that only the watcher below receives them.
  flatvpr::server::BlockShutdownSignals();

  auto parsed = flatvpr::server::ParseCommandLine(argc, argv);
  if (!parsed.ok()) {
    std::fprintf(stderr, "flatvpr-server: %s\n", std::string(parsed.status().message()).c_str());
    return 2;
  }
  if (parsed->exit_now) {
    std::fputs(parsed->message.c_str(), parsed->exit_code == 0 ? stdout : stderr);
    return parsed->exit_code;
  }
  if (!parsed->restore_from.empty()) {
    auto restored =
        flatvpr::storage::RestoreDatabase(parsed->restore_from, parsed->config.database_path);
    if (!restored.ok()) {
      std::fprintf(stderr, "flatvpr-server: restore failed: %s\n",
                   std::string(restored.status().message()).c_str());
      return 1;
    }
    std::printf("restored %s into %s: %lld bytes, schema %d, sha256 %s\n",
                parsed->restore_from.c_str(), parsed->config.database_path.c_str(),
                static_cast<long long>(restored->bytes), restored->schema_version,
                restored->sha256_hex.c_str());
    return 0;
  }
  auto server = FlatVprServer::Start(parsed->config);
  if (!server.ok()) {
    spdlog::critical("cannot start: {}", server.status().ToString());
    return 1;
  }
  FlatVprServer* running = server->get();
  std::thread watcher([running] {
    const int signal_number = flatvpr::server::WaitForShutdownSignal();
    spdlog::info("signal {} received: shutting down", signal_number);
    running->Shutdown();
  });
  running->Wait();
  watcher.join();
  server->reset();  // closes the database
  spdlog::info("stopped");
  return 0;
}
