// The paper's Monte Carlo localization experiment (DESIGN.md §6, paper
// Supplementary B; issue 6 "The paper's experiment"): global localization,
// classical vs diffusion MCL (MclOptions defaults, N = 2000, uniform start
// over the map's extent), of every query season against one map, on
//
//   synthetic  the docs/WORLD.md world: map = session 0 (Δ = 100 m anchors),
//              queries = sessions 1.., odometry = Session::odometry;
//   nclt       the NCLT 1 Hz routes (shared/data/nclt_1hz): real ground truth,
//              descriptors rendered along it by the synthetic appearance
//              model (sim::RenderAlongTrajectories, one season per session,
//              by its date), map = one session, queries = the others;
//              odometry from the wheel speeds (wheel base and speed scale
//              calibrated on the map session by least squares) or from the
//              ground-truth increments plus the synthetic world's noise.
//
// Each run: filter seed = base seed + query index (the same for both modes);
// the shared heading ψ starts at the query's true initial heading and is
// integrated from the odometry (the paper's 2-D state). Step 0 is a Correct
// with frame 0's adapted descriptor, step f ≥ 1 an Update with odometry[f]
// and frame f. The error at a step is the distance from the weighted-mean
// estimate to the true position.
//
// Metrics per (configuration, mode), over the query seasons:
//   steps to converge  first step from which the error stays ≤ radius to the
//                      end of the run (a run whose final error exceeds the
//                      radius has not converged);
//   success rate       fraction of runs whose final error ≤ radius;
//   final error        mean and std across seasons of the final error.
#ifndef FLATVPR_TOOLS_BENCH_MCL_EXPERIMENT_H_
#define FLATVPR_TOOLS_BENCH_MCL_EXPERIMENT_H_

#include <cstdint>
#include <functional>
#include <iosfwd>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/mcl/localization_state.h"
#include "core/mcl/route_grid_filter.h"

namespace CLI {
class App;
}  // namespace CLI

namespace flatvpr::tools {

enum class NcltOdometrySource {
  kWheels,            // wheel speeds, calibrated on the map session
  kGroundTruthNoise,  // ground-truth increments + the synthetic world's noise
};

struct MclExperimentOptions {
  // Frames per run (0: every frame of the query session).
  int max_steps = 1500;
  // Correctness radius of "converged" and "success", metres.
  double radius_m = 20.0;
  int num_particles = 2000;
  // KLD-adaptive particle count between min_particles and max_particles
  // (MclOptions::kld_adaptive); num_particles is then the count at the global start.
  // The route grid sees every cell with its own pass's view whatever its
  // direction (RouteGridOptions::heading_aware_views false), and MCL a
  // particle with the view of a segment that runs its way, or none
  // (MclOptions::heading_aware_views true): each the other way from its default.
  bool grid_heading_blind_views = false;
  // The route grid's motion noise fraction f (RouteGridOptions).
  double grid_motion_noise_fraction = mcl::RouteGridOptions().motion_noise_fraction;
  bool mcl_heading_aware_views = false;
  bool kld_adaptive = false;
  int min_particles = 500;
  int max_particles = 5000;
  // MclOptions::Paper() (2-D state with the odometry-integrated heading,
  // σ_obs = 0.20 Gaussian, no corridor, uniform start over the bounding box,
  // no injection) instead of the defaults with the map's calibration.
  bool paper = false;
  // Where the map's observation calibration comes from: false, the map
  // session's own frames (what BuildMap does by default); true, a held-out
  // traversal (the dataset's last query session, which is then not
  // queried: another traversal, as every robot that localizes is; BuildMap's
  // calibration_session_ids).
  bool calibrate_held_out = false;
  // Filters run: "classical", "diffusion", "route-grid".
  std::vector<std::string> modes = {"classical", "diffusion", "route-grid"};
  // Run r (query index r) uses filter seed seed + r in both modes; the
  // adapter's initialisation and training use `seed` too.
  uint64_t seed = 1;
  // Adapter training epochs (core/learn TrainAdapter on the map session);
  // 0 runs the identity adapter only.
  int adapter_epochs = 500;
  int threads = 0;  // training threads, 0 = all cores
  double anchor_spacing_m = 100.0;
  double polyline_tolerance_m = 0.25;

  bool run_synthetic = true;
  double synthetic_length_m = 5000.0;  // docs/WORLD.md default

  bool run_nclt = true;
  // A world folder (README format): map = data_map (default: the first
  // session), queries = the others; odometry from the sessions' odometry.csv,
  // else ground-truth increments plus the synthetic world's noise.
  std::string data_dir;
  std::string data_map;
  std::string nclt_dir = "../shared/data/nclt_1hz";
  std::string nclt_map_session = "2012-11-04";
  std::vector<NcltOdometrySource> nclt_odometry = {NcltOdometrySource::kWheels,
                                                   NcltOdometrySource::kGroundTruthNoise};

  // SVG plots and summary.md go here (created when missing); empty: none.
  std::string out_dir = "out/mcl";
  // Also write <configuration>_trace.csv per configuration in out_dir: one
  // row per step (mode, session, error, signed along-route error, the truth's
  // distance to the route, the top mode's std and weight, the state).
  bool trace = false;

  absl::Status Validate() const;
};

// One filter run.
struct MclRun {
  std::string query_session;
  std::vector<double> error_m;  // per step
  int converge_step = -1;       // -1: not converged
  int first_hit_step = -1;      // first step with error ≤ radius, -1: never
  double final_error_m = 0.0;
  double update_ms = 0.0;  // mean wall time of one update
  std::vector<bool> converged;    // the filter's own flag, per step
  // Per step: the estimate's arc length minus the truth's (both projected on
  // the route), the truth's distance to the route, the top mode's position
  // std and weight, and the state.
  std::vector<double> along_error_m, truth_lateral_m, estimate_lateral_m, mode_std_m, mode_weight;
  // +1 when the robot faces the route's direction at its projection, −1 against it; and the
  // estimate's heading minus the truth's, radians in (−π, π].
  std::vector<int> truth_facing;
  std::vector<double> heading_error_rad;
  std::vector<double> residual_ratio;  // the consistency average ρ̄
  std::vector<mcl::LocalizationState> state;
  int converged_steps = 0;        // steps it said converged
  int false_converged_steps = 0;  // ... while the error exceeded the radius
  bool final_converged = false;
  std::string final_state;  // the filter's final state, modes and consistency, as text
  // Fraction of the steps from converge_step on with error ≤ 5 m.
  double within_5m_after_converge = 0.0;
};

// One configuration (dataset × adapter × odometry) in one mode.
struct MclModeResult {
  std::string mode;  // "classical" | "diffusion" | "route-grid"
  std::vector<MclRun> runs;
  int num_converged = 0;
  double mean_converge_step = 0.0;  // over converged runs
  double median_converge_step = 0.0;
  double success_rate = 0.0;
  double final_error_mean_m = 0.0;
  double final_error_std_m = 0.0;  // across seasons (population std)
  double final_error_median_m = 0.0;
  int num_hit = 0;                     // runs that ever came within the radius
  double median_first_hit_step = 0.0;  // over those runs
  // Median across seasons of the error at steps 100 and 300 (runs that long).
  double median_error_step100_m = 0.0;
  double median_error_step300_m = 0.0;
  int converged_steps = 0;
  int false_converged_steps = 0;
  int total_steps = 0;
  double within_5m_after_converge = 0.0;  // mean over converged runs
};

struct MclConfiguration {
  std::string name;  // e.g. "synthetic_trained", "nclt_wheels_identity"
  std::string dataset;
  std::string adapter;   // "identity" | "trained (N epochs)"
  std::string odometry;  // description
  std::string map_session;
  int map_anchors = 0;
  std::string calibration;  // the map's observation calibration, as text
  double map_length_m = 0.0;
  std::vector<MclModeResult> modes;  // classical, diffusion
  std::vector<std::string> plots;    // SVG paths written
};

struct MclExperimentResult {
  std::vector<MclConfiguration> configurations;
  std::vector<std::string> notes;  // calibration values, training times
  double wall_s = 0.0;
};

using MclProgress = std::function<void(const std::string&)>;

// Runs the experiment and prints the tables (markdown) to `out`; progress
// lines go to `progress`. Errors: InvalidArgument from options.Validate();
// NotFound / InvalidArgument reading the NCLT files; those of the world
// generator, the renderer, the map builder, the trainer and the filter;
// Internal when an output file cannot be written.
absl::StatusOr<MclExperimentResult> RunMclExperiment(const MclExperimentOptions& options,
                                                     std::ostream& out,
                                                     const MclProgress& progress = {});

// The paper's table of `result` as markdown.
void PrintMclTables(const MclExperimentResult& result, double radius_m, std::ostream& out);

// Registers `flatvpr-bench mcl` on `app`. When the subcommand is parsed,
// *run becomes the function that runs it (returns the exit code); it stays
// empty otherwise.
void AddMclCommand(CLI::App* app, std::function<int()>* run);

}  // namespace flatvpr::tools

#endif  // FLATVPR_TOOLS_BENCH_MCL_EXPERIMENT_H_
