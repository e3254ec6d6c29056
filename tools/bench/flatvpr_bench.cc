// flatvpr-bench: the paper's experiments, offline.
//
//   flatvpr-bench table [--data DIR] [--train NAME] [--spacing M] [--tau M]
//                       [--length-m M] [--epochs N] [--json FILE]
//
// Without --data, a synthetic world (docs/WORLD.md) of one training traversal
// plus --seasons evaluation seasons is generated in memory.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "absl/strings/str_format.h"
#include "core/io/binary_file.h"
#include "core/io/world_folder.h"
#include "core/learn/adapter_codec.h"
#include "core/sim/world.h"
#include "tools/bench/season_table.h"

namespace {

struct TableFlags {
  std::string data_dir;
  std::string train_name;
  std::string json_path;
  std::string adapter_path;
  double spacing_m = 100.0;
  double tau_m = 25.0;
  double length_m = 5000.0;
  int seasons = 11;
  int dim = 384;
  int hidden = 512;
  int epochs = 500;
  uint64_t world_seed = flatvpr::sim::WorldOptions{}.seed;
  uint64_t seed = 1;
  int threads = 0;
};

int Fail(const std::string& what, const absl::Status& status) {
  std::cerr << "flatvpr-bench: " << what << ": " << status.ToString() << "\n";
  return 1;
}

int RunTable(const TableFlags& flags) {
  using flatvpr::Session;
  const auto start = std::chrono::steady_clock::now();
  Session training;
  std::vector<Session> seasons;
  if (!flags.data_dir.empty()) {
    auto sessions = flatvpr::io::ReadWorldFolder(flags.data_dir);
    if (!sessions.ok()) return Fail("reading " + flags.data_dir, sessions.status());
    const std::string train_name =
        flags.train_name.empty() ? sessions->front().name : flags.train_name;
    bool found = false;
    for (Session& s : *sessions) {
      if (s.name == train_name) {
        training = s;
        found = true;
      } else {
        seasons.push_back(std::move(s));
      }
    }
    if (!found) {
      std::cerr << "flatvpr-bench: no session named '" << train_name << "' in " << flags.data_dir
                << "\n";
      return 1;
    }
  } else {
    flatvpr::sim::WorldOptions world_options;
    world_options.route_length_m = flags.length_m;
    world_options.num_sessions = flags.seasons + 1;  // a training traversal + the seasons
    world_options.descriptor_dim = flags.dim;
    world_options.seed = flags.world_seed;
    std::cerr << absl::StrFormat("generating the synthetic world: %d sessions, %.0f m, D = %d\n",
                                 world_options.num_sessions, flags.length_m, flags.dim);
    auto world = flatvpr::sim::GenerateWorld(world_options);
    if (!world.ok()) return Fail("generating the world", world.status());
    training = world->sessions.front();
    seasons.assign(world->sessions.begin() + 1, world->sessions.end());
    if (!flags.train_name.empty()) {
      std::cerr << "flatvpr-bench: --train applies to --data only\n";
      return 1;
    }
  }

  flatvpr::tools::SeasonTableOptions options;
  options.anchor_spacing_m = flags.spacing_m;
  options.adapter.hidden_dim = flags.hidden;
  options.trainer.epochs = flags.epochs;
  options.trainer.seed = flags.seed;
  options.trainer.num_threads = flags.threads;
  options.adapter_seed = flags.seed;
  options.evaluation.tau_m = flags.tau_m;
  auto table = flatvpr::tools::RunSeasonTable(
      training, seasons, options, [](const std::string& line) { std::cerr << line << "\n"; });
  if (!table.ok()) return Fail("table", table.status());
  flatvpr::tools::PrintSeasonTable(*table, std::cout);
  const double total_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::cout << absl::StrFormat("Total wall time: %.1f s\n", total_s);
  if (!flags.adapter_path.empty()) {
    nlohmann::json build;
    build["training_session"] = table->training_session;
    build["epochs"] = table->options.trainer.epochs;
    build["learning_rate"] = table->options.trainer.learning_rate;
    build["seed"] = flags.seed;
    build["anchor_spacing_m"] = flags.spacing_m;
    const std::string bytes =
        flatvpr::learn::EncodeAdapter(table->adapter, {build.dump()});
    const absl::Status written = flatvpr::io::WriteFileBytesAtomic(flags.adapter_path, bytes);
    if (!written.ok()) return Fail("saving the adapter", written);
    std::cerr << "adapter written to " << flags.adapter_path << " (" << bytes.size()
              << " bytes)\n";
  }
  if (!flags.json_path.empty()) {
    nlohmann::json j = flatvpr::tools::SeasonTableToJson(*table);
    j["total_wall_s"] = total_s;
    j["data"] = flags.data_dir.empty() ? "synthetic" : flags.data_dir;
    j["route_length_m"] = flags.length_m;
    std::ofstream out(flags.json_path);
    out << j.dump(2) << "\n";
    if (!out) {
      std::cerr << "flatvpr-bench: cannot write " << flags.json_path << "\n";
      return 1;
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"flatvpr-bench: the FlatVPR paper's experiments, offline"};
  app.require_subcommand(1);
  TableFlags table;
  CLI::App* table_cmd = app.add_subcommand(
      "table", "Table I: train on one session, evaluate every ordered pair of seasons");
  table_cmd->add_option("--data", table.data_dir, "world folder (default: synthetic world)")
      ->check(CLI::ExistingDirectory);
  table_cmd->add_option("--train", table.train_name,
                        "training session's name in --data (default: the first)");
  table_cmd->add_option("--spacing", table.spacing_m, "anchor spacing, metres")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  table_cmd->add_option("--tau", table.tau_m, "correctness radius, metres")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  table_cmd->add_option("--length-m", table.length_m, "synthetic route length, metres")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  table_cmd->add_option("--seasons", table.seasons, "synthetic evaluation seasons")
      ->check(CLI::Range(2, 100))
      ->capture_default_str();
  table_cmd->add_option("--dim", table.dim, "synthetic descriptor dimension")
      ->check(CLI::Range(2, 4096))
      ->capture_default_str();
  table_cmd->add_option("--hidden", table.hidden, "adapter hidden width H")
      ->check(CLI::Range(1, 8192))
      ->capture_default_str();
  table_cmd->add_option("--epochs", table.epochs, "training epochs")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  table_cmd->add_option("--world-seed", table.world_seed, "synthetic world seed")
      ->capture_default_str();
  table_cmd->add_option("--seed", table.seed, "adapter init and training seed")
      ->capture_default_str();
  table_cmd->add_option("--threads", table.threads, "threads (0 = all cores)")
      ->capture_default_str();
  table_cmd->add_option("--json", table.json_path, "also write the results as JSON");
  table_cmd->add_option("--save-adapter", table.adapter_path,
                        "write the trained adapter (versioned, checksummed file)");
  CLI11_PARSE(app, argc, argv);
  if (table_cmd->parsed()) return RunTable(table);
  return 0;
}
