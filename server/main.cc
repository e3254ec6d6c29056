// flatvpr-server: the FlatVPR map service. See server/server_config.h for the
// flags and config file, DESIGN.md §9 for the API.
#include <cstdio>
#include <thread>

#include <spdlog/spdlog.h>

#include "server/flatvpr_server.h"
#include "server/server_config.h"
#include "server/shutdown_signal.h"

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
