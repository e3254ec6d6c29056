// flatvpr-sim: writes the synthetic multi-season world (docs/WORLD.md) as a
// world folder (core/io/world_folder.h) and prints one line per session.
//
//   flatvpr-sim --out DIR [--length-m 5000] [--sessions 11] [--dim 384] [--seed N]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <string>

#include "CLI/CLI.hpp"
#include "core/io/world_folder.h"
#include "core/sim/world.h"

int main(int argc, char** argv) {
  flatvpr::sim::WorldOptions options;
  std::string out_dir;
  CLI::App app{"Generate the synthetic multi-season FlatVPR world (see docs/WORLD.md)."};
  app.add_option("--out", out_dir, "Output world folder (created if missing)")->required();
  app.add_option("--length-m", options.route_length_m, "Route length in metres")
      ->capture_default_str();
  app.add_option("--sessions", options.num_sessions, "Number of sessions (seasons)")
      ->capture_default_str();
  app.add_option("--dim", options.descriptor_dim, "Descriptor dimension")->capture_default_str();
  app.add_option("--seed", options.seed, "Random seed")->capture_default_str();
  CLI11_PARSE(app, argc, argv);

  // Fewer sessions than the default: keep the gap sessions a minority.
  if (options.num_sessions_with_gap > options.num_sessions - 1) {
    options.num_sessions_with_gap = options.num_sessions - 1;
  }
  if (options.gap_max_m > 0.5 * options.route_length_m) {
    options.gap_max_m = 0.5 * options.route_length_m;
    options.gap_min_m = std::min(options.gap_min_m, options.gap_max_m);
  }

  const auto start = std::chrono::steady_clock::now();
  absl::StatusOr<flatvpr::sim::World> world = flatvpr::sim::GenerateWorld(options);
  if (!world.ok()) {
    std::fprintf(stderr, "flatvpr-sim: %s\n", world.status().ToString().c_str());
    return 2;
  }
  const auto generated = std::chrono::steady_clock::now();
  const absl::Status written =
      flatvpr::io::WriteWorldFolder(out_dir, world->sessions, world->season_labels);
  if (!written.ok()) {
    std::fprintf(stderr, "flatvpr-sim: %s\n", written.ToString().c_str());
    return 1;
  }
  const auto end = std::chrono::steady_clock::now();

  for (size_t k = 0; k < world->sessions.size(); ++k) {
    const flatvpr::Session& session = world->sessions[k];
    const flatvpr::sim::SessionInfo& info = world->info[k];
    double driven_m = 0.0;
    for (int f = 1; f < session.num_frames(); ++f) {
      const double ds = info.route_s_m[f] - info.route_s_m[f - 1];
      if (ds < 5.0) driven_m += ds;  // a skipped stretch is not driven
    }
    std::printf("%s  label=\"%s\"  frames=%d  length=%.0f m%s\n", session.name.c_str(),
                world->season_labels[k].c_str(), session.num_frames(), driven_m,
                info.gap_start_m >= 0.0 ? "  (skips a stretch)" : "");
  }
  const double generate_s = std::chrono::duration<double>(generated - start).count();
  const double write_s = std::chrono::duration<double>(end - generated).count();
  std::printf(
      "route %.0f m, %zu landmarks, %.1f%% revisited; D=%d; generated in %.2f s, written in %.2f s "
      "to %s\n",
      world->route.length_m(), world->landmarks.size(), 100.0 * world->revisited_fraction,
      options.descriptor_dim, generate_s, write_s, out_dir.c_str());
  return 0;
}
