// The paper's active-navigation experiment (DESIGN.md §8, Supplementary D;
// issue 16): the POMDP along a route (core/nav/route_env.h) with the pole
// landmark layer (core/nav/landmark_layer.h), on
//
//   synthetic  the docs/WORLD.md world: its kPole landmarks, every session's
//              poses and season;
//   nclt       the NCLT 1 Hz routes (shared/data/nclt_1hz), poles placed
//              along them by sim::RenderAlongTrajectories (synthetic poles on
//              real trajectories), each session's season by its date.
//
// Session 0 of each dataset is the training session (the learned policies
// pre-train on it) and is not evaluated; every other session is one episode
// from its first frame to its last, per detection threshold (0.3, 0.4, 0.5).
//
// Methods: fixed strides (1 m, 5 m) and the oracle (baselines.h), the
// bounds of the table; FlatQP (flat_qp_policy.h) on the training session's
// map, with a diagnostic variant localized by the truth;
// FlatDQN (core/policy/dqn.h) trained on the training session per threshold,
// and FlatDM (core/policy/diffusion_policy.h) trained on the oracle's
// trajectories there, both on observations PCA-256 of the descriptors
// stacked over 3 landings. Every method sees the descriptors adapted by the
// FlatVPR adapter trained on the training session (--epochs; 0: raw).
// FlatDT is to come.
//
// Metrics per (dataset, threshold, method), summed over the evaluated
// sessions: recall = detected / detectable poles, steps, distance travelled,
// the return, and the mean decision time.
#ifndef FLATVPR_TOOLS_BENCH_NAV_EXPERIMENT_H_
#define FLATVPR_TOOLS_BENCH_NAV_EXPERIMENT_H_

#include <functional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/nav/observation.h"

namespace CLI {
class App;
}  // namespace CLI

namespace flatvpr::tools {

struct NavExperimentOptions {
  std::string out_dir = "out/nav";
  std::vector<double> thresholds = {0.3, 0.4, 0.5};
  bool skip_synthetic = false;
  bool skip_nclt = false;
  double synthetic_length_m = 5000.0;
  std::string nclt_dir = "../shared/data/nclt_1hz";
  // FlatDQN's training episodes on the training session (0: no FlatDQN).
  int dqn_episodes = 500;
  // FlatDM's logged oracle episodes on the training session (0: no FlatDM).
  int dm_episodes = 500;
  // The FlatVPR adapter's training epochs on the training session (0: the
  // identity adapter).
  int adapter_epochs = 500;
  // The learned policies' PCA of the adapted descriptors, fitted on the
  // training session (0: none, the whole descriptor).
  int pca_dim = nav::ObservationOptions().pca_dim;
  uint64_t seed = 1;
};

// One method's episode on one session.
struct NavEpisodeRow {
  std::string dataset;
  double threshold = 0.0;
  std::string method;
  std::string session;
  int detected = 0;
  int detectable = 0;
  int steps = 0;
  double distance_m = 0.0;
  double episode_return = 0.0;
  double decision_us = 0.0;  // mean per step
};

struct NavExperimentResult {
  std::vector<NavEpisodeRow> rows;
  std::vector<std::string> notes;  // poles, detectable poles, runs per dataset
  std::vector<std::string> plots;
};

using NavProgress = std::function<void(const std::string&)>;

absl::StatusOr<NavExperimentResult> RunNavExperiment(const NavExperimentOptions& options,
                                                     const NavProgress& progress = {});

// The summary tables (markdown) of a result.
std::string NavSummary(const NavExperimentResult& result);

// Registers `flatvpr-bench nav`; *run is set when the subcommand is parsed.
void AddNavCommand(CLI::App* app, std::function<int()>* run);

}  // namespace flatvpr::tools

#endif  // FLATVPR_TOOLS_BENCH_NAV_EXPERIMENT_H_
