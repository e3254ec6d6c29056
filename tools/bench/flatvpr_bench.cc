// flatvpr-bench: the paper's experiments, offline.
//
//   flatvpr-bench table [--data DIR] [--train NAME] [--spacing M] [--tau M]
//                       [--length-m M] [--epochs N] [--json FILE]
//                       [--metric cosine|l2] [--sampled-anchors]
//   flatvpr-bench em    (the same) [--iterations K] [--epochs-per-iteration N]
//                       [--curve-spacings 25,50,100,200,400]
//   flatvpr-bench mcl   [--out-dir out/mcl] [--max-steps 1500] [--epochs 500] ...
//   flatvpr-bench nav   [--out-dir out/nav] [--thresholds 0.3,0.4,0.5] ...
//   flatvpr-bench frontier (the same as table) [--svg FILE]
//                       [--pq-bytes 4,8,...] [--spacings 25,...] [--knot-spacings 2,4,8]
//                       [--knot-bytes 16,32,64] [--coarse-spacings 0,100] [--no-faiss]
//                       [--sequence-lengths 1,5,10,20] [--sequence-spacing-m 5]
//
// Without --data, a synthetic world (docs/WORLD.md) of one training traversal
// plus --seasons evaluation seasons is generated in memory.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <functional>
#include <iostream>
#include <string>
#include <vector>

#include "absl/strings/str_format.h"
#include "core/io/binary_file.h"
#include "core/io/world_folder.h"
#include "core/learn/adapter_codec.h"
#include "core/sim/world.h"
#include "tools/bench/em_experiment.h"
#include "tools/bench/frontier.h"
#include "tools/bench/mcl_experiment.h"
#include "tools/bench/nav_experiment.h"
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
  std::string metric = "cosine";  // table and em: how every method ranks
  bool sampled_anchors = false;   // table: the anchor frames' own values
  flatvpr::tools::SequenceProtocol sequences;  // table and frontier
  bool run_sequences = false;                  // table: the sequence columns
};

struct EmFlags {
  int iterations = 5;
  int epochs_per_iteration = 100;
  double keep_ratio = 0.4;
  double linearity_weight = 1.0;
  double curvature_weight = 0.5;
  std::vector<double> curve_spacings_m = {25.0, 50.0, 100.0, 200.0, 400.0};
};

int Fail(const std::string& what, const absl::Status& status) {
  std::cerr << "flatvpr-bench: " << what << ": " << status.ToString() << "\n";
  return 1;
}

// The training session and the evaluation seasons: from --data, or a
// synthetic world of one training traversal plus --seasons seasons.
absl::Status LoadSessions(const TableFlags& flags, flatvpr::Session* training,
                          std::vector<flatvpr::Session>* seasons) {
  using flatvpr::Session;
  const auto FailStatus = [](const std::string& what, const absl::Status& status) {
    return absl::Status(status.code(), what + ": " + std::string(status.message()));
  };
  if (!flags.data_dir.empty()) {
    auto sessions = flatvpr::io::ReadWorldFolder(flags.data_dir);
    if (!sessions.ok()) return FailStatus("reading " + flags.data_dir, sessions.status());
    const std::string train_name =
        flags.train_name.empty() ? sessions->front().name : flags.train_name;
    bool found = false;
    for (Session& s : *sessions) {
      if (s.name == train_name) {
        *training = s;
        found = true;
      } else {
        seasons->push_back(std::move(s));
      }
    }
    if (!found) {
      return absl::NotFoundError("no session named '" + train_name + "' in " + flags.data_dir);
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
    if (!world.ok()) return FailStatus("generating the world", world.status());
    *training = world->sessions.front();
    seasons->assign(world->sessions.begin() + 1, world->sessions.end());
    if (!flags.train_name.empty()) {
      return absl::InvalidArgumentError("--train applies to --data only");
    }
  }

  return absl::OkStatus();
}

flatvpr::tools::SeasonTableOptions TableOptions(const TableFlags& flags) {
  flatvpr::tools::SeasonTableOptions options;
  options.anchor_spacing_m = flags.spacing_m;
  options.adapter.hidden_dim = flags.hidden;
  options.trainer.epochs = flags.epochs;
  options.trainer.seed = flags.seed;
  options.trainer.num_threads = flags.threads;
  options.adapter_seed = flags.seed;
  options.evaluation.tau_m = flags.tau_m;
  options.metric = flags.metric == "l2" ? flatvpr::map::Metric::kL2 : flatvpr::map::Metric::kCosine;
  options.fitted_anchors = !flags.sampled_anchors;
  options.sequences = flags.sequences;
  options.sequence_methods = flags.run_sequences;
  return options;
}

// Writes a table's JSON to --json with the world it ran on; 1 on failure.
int WriteJson(const TableFlags& flags, nlohmann::json j) {
  j["data"] = flags.data_dir.empty() ? "synthetic" : flags.data_dir;
  j["route_length_m"] = flags.length_m;
  std::ofstream out(flags.json_path);
  out << j.dump(2) << "\n";
  if (!out) {
    std::cerr << "flatvpr-bench: cannot write " << flags.json_path << "\n";
    return 1;
  }
  return 0;
}

int RunTable(const TableFlags& flags) {
  using flatvpr::Session;
  const auto start = std::chrono::steady_clock::now();
  Session training;
  std::vector<Session> seasons;
  if (absl::Status loaded = LoadSessions(flags, &training, &seasons); !loaded.ok()) {
    return Fail("loading the sessions", loaded);
  }

  const flatvpr::tools::SeasonTableOptions options = TableOptions(flags);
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
    return WriteJson(flags, std::move(j));
  }
  return 0;
}

int RunEmBench(const TableFlags& flags, const EmFlags& em_flags) {
  const auto start = std::chrono::steady_clock::now();
  flatvpr::Session training;
  std::vector<flatvpr::Session> seasons;
  if (absl::Status loaded = LoadSessions(flags, &training, &seasons); !loaded.ok()) {
    return Fail("loading the sessions", loaded);
  }
  flatvpr::tools::EmExperimentOptions options;
  options.table = TableOptions(flags);
  options.em.iterations = em_flags.iterations;
  options.em.epochs_per_iteration = em_flags.epochs_per_iteration;
  options.em.e_step.keep_ratio = em_flags.keep_ratio;
  options.em.e_step.linearity_weight = em_flags.linearity_weight;
  options.em.e_step.curvature_weight = em_flags.curvature_weight;
  options.curve_spacings_m = em_flags.curve_spacings_m;
  auto result = flatvpr::tools::RunEmExperiment(
      training, seasons, options, std::cout,
      [](const std::string& line) { std::cerr << line << "\n"; });
  if (!result.ok()) return Fail("em", result.status());
  const double total_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::cout << absl::StrFormat("\nTotal wall time: %.1f s\n", total_s);
  if (!flags.json_path.empty()) {
    (*result)["total_wall_s"] = total_s;
    (*result)["data"] = flags.data_dir.empty() ? "synthetic" : flags.data_dir;
    std::ofstream out(flags.json_path);
    out << result->dump(2) << "\n";
    if (!out) {
      std::cerr << "flatvpr-bench: cannot write " << flags.json_path << "\n";
      return 1;
    }
  }
  return 0;
}

struct FrontierFlags {
  std::string svg_path = "out/frontier.svg";
  flatvpr::tools::FrontierOptions options;
  bool no_faiss = false;
};

int RunFrontierBench(const TableFlags& flags, FrontierFlags frontier_flags) {
  flatvpr::Session training;
  std::vector<flatvpr::Session> seasons;
  if (absl::Status loaded = LoadSessions(flags, &training, &seasons); !loaded.ok()) {
    return Fail("loading the sessions", loaded);
  }
  flatvpr::tools::FrontierOptions options = frontier_flags.options;
  options.table = TableOptions(flags);
  options.faiss = !frontier_flags.no_faiss;
  auto frontier = flatvpr::tools::RunFrontier(
      training, seasons, options, [](const std::string& line) { std::cerr << line << "\n"; });
  if (!frontier.ok()) return Fail("frontier", frontier.status());
  flatvpr::tools::PrintFrontier(*frontier, std::cout);
  if (!frontier_flags.svg_path.empty()) {
    const absl::Status written = flatvpr::io::WriteFileBytesAtomic(
        frontier_flags.svg_path, flatvpr::tools::FrontierSvg(*frontier));
    if (!written.ok()) return Fail("writing the SVG", written);
    std::cerr << "SVG written to " << frontier_flags.svg_path << "\n";
  }
  if (!flags.json_path.empty()) return WriteJson(flags, flatvpr::tools::FrontierToJson(*frontier));
  return 0;
}

// The sequence protocol's flags (table and frontier).
void AddSequenceFlags(CLI::App* command, TableFlags* flags) {
  command->add_option("--sequence-lengths", flags->sequences.lengths, "sequence lengths L")
      ->delimiter(',')
      ->capture_default_str();
  command->add_option("--sequence-spacing-m", flags->sequences.spacing_m,
                      "odometry distance between a sequence's frames, metres")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  command->add_option("--sequence-stride", flags->sequences.end_stride,
                      "every N-th query frame ends a sequence")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
}

// The options `table` and `em` share: data, world, training, evaluation.
void AddCommonFlags(CLI::App* command, TableFlags* flags) {
  command->add_option("--data", flags->data_dir, "world folder (default: synthetic world)")
      ->check(CLI::ExistingDirectory);
  command->add_option("--train", flags->train_name,
                      "training session's name in --data (default: the first)");
  command->add_option("--spacing", flags->spacing_m, "anchor spacing, metres")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  command->add_option("--tau", flags->tau_m, "correctness radius, metres")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  command->add_option("--length-m", flags->length_m, "synthetic route length, metres")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  command->add_option("--seasons", flags->seasons, "synthetic evaluation seasons")
      ->check(CLI::Range(2, 100))
      ->capture_default_str();
  command->add_option("--dim", flags->dim, "synthetic descriptor dimension")
      ->check(CLI::Range(2, 4096))
      ->capture_default_str();
  command->add_option("--hidden", flags->hidden, "adapter hidden width H")
      ->check(CLI::Range(1, 8192))
      ->capture_default_str();
  command->add_option("--epochs", flags->epochs, "training epochs")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  command->add_option("--world-seed", flags->world_seed, "synthetic world seed")
      ->capture_default_str();
  command->add_option("--seed", flags->seed, "adapter init and training seed")
      ->capture_default_str();
  command->add_option("--threads", flags->threads, "threads (0 = all cores)")
      ->capture_default_str();
  command->add_option("--json", flags->json_path, "also write the results as JSON");
  command->add_option("--metric", flags->metric, "how every method ranks: cosine or l2")
      ->check(CLI::IsMember({"cosine", "l2"}))
      ->capture_default_str();
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"flatvpr-bench: the FlatVPR paper's experiments, offline"};
  app.require_subcommand(1);
  TableFlags table;
  CLI::App* table_cmd = app.add_subcommand(
      "table", "Table I: train on one session, evaluate every ordered pair of seasons");
  AddCommonFlags(table_cmd, &table);
  AddSequenceFlags(table_cmd, &table);
  table.run_sequences = true;
  table_cmd->add_flag("--sampled-anchors", table.sampled_anchors,
                      "anchor values are the anchor frames' own descriptors (default: fitted)");
  table_cmd->add_option("--save-adapter", table.adapter_path,
                        "write the trained adapter (versioned, checksummed file)");
  TableFlags em_table;
  EmFlags em;
  CLI::App* em_cmd = app.add_subcommand(
      "em", "EM map construction: iteration table, uniform vs E-step anchors at the same budget, "
            "fitted and float16 anchors, accuracy-storage curve, bytes per km");
  AddCommonFlags(em_cmd, &em_table);
  em_cmd->add_option("--iterations", em.iterations, "E/M rounds after iteration 0")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  em_cmd->add_option("--epochs-per-iteration", em.epochs_per_iteration,
                     "epochs of each warm-started M-step")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  em_cmd->add_option("--keep-ratio", em.keep_ratio, "previous anchors kept per E-step")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  em_cmd->add_option("--linearity-weight", em.linearity_weight, "E-step linearity weight")
      ->capture_default_str();
  em_cmd->add_option("--curvature-weight", em.curvature_weight, "E-step curvature weight")
      ->capture_default_str();
  em_cmd->add_option("--curve-spacings", em.curve_spacings_m,
                     "anchor intervals of the accuracy-storage curve, metres")
      ->delimiter(',')
      ->capture_default_str();
  TableFlags frontier_table;
  FrontierFlags frontier;
  CLI::App* frontier_cmd = app.add_subcommand(
      "frontier", "MRR against bytes per map: dense raw, Faiss PQ/OPQ, every FlatVPR variant, "
                  "coded maps, sequences; writes an SVG");
  AddCommonFlags(frontier_cmd, &frontier_table);
  frontier_cmd->add_option("--svg", frontier.svg_path, "the frontier plot ('' for none)")
      ->capture_default_str();
  frontier_cmd->add_option("--pq-bytes", frontier.options.pq_bytes, "PQ/OPQ code bytes")
      ->delimiter(',')
      ->capture_default_str();
  frontier_cmd->add_flag("--no-faiss", frontier.no_faiss, "skip the PQ/OPQ rows");
  frontier_cmd->add_option("--spacings", frontier.options.anchor_spacings_m,
                           "FlatVPR anchor intervals, metres")
      ->delimiter(',')
      ->capture_default_str();
  frontier_cmd->add_option("--coarse-spacings", frontier.options.coarse_spacings_m,
                           "coded maps' coarse anchor intervals (0: none), metres")
      ->delimiter(',')
      ->capture_default_str();
  frontier_cmd->add_option("--knot-spacings", frontier.options.knot_spacings_m,
                           "coded maps' knot intervals, metres")
      ->delimiter(',')
      ->capture_default_str();
  frontier_cmd->add_option("--knot-bytes", frontier.options.knot_bytes,
                           "coded maps' code bytes per knot")
      ->delimiter(',')
      ->capture_default_str();
  AddSequenceFlags(frontier_cmd, &frontier_table);
  std::function<int()> run_mcl;
  flatvpr::tools::AddMclCommand(&app, &run_mcl);
  std::function<int()> run_nav;
  flatvpr::tools::AddNavCommand(&app, &run_nav);
  CLI11_PARSE(app, argc, argv);
  if (run_mcl) return run_mcl();
  if (run_nav) return run_nav();
  if (table_cmd->parsed()) return RunTable(table);
  if (em_cmd->parsed()) return RunEmBench(em_table, em);
  if (frontier_cmd->parsed()) return RunFrontierBench(frontier_table, frontier);
  return 0;
}
