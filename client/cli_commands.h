// The subcommands of the `flatvpr` command-line tool, one function each.
//
// Each command connects to the server, does its work through the client
// library and prints its result to stdout (progress to stderr); it returns
// the first error as a Status, which main() prints. Options structs are
// filled by CLI11 in flatvpr_main.cc.
#ifndef FLATVPR_CLIENT_CLI_COMMANDS_H_
#define FLATVPR_CLIENT_CLI_COMMANDS_H_

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "client/client.h"

namespace flatvpr::client::cli {

// Options common to every command.
struct GlobalOptions {
  std::string server = "127.0.0.1:50051";  // host:port of flatvpr-server
  bool json = false;                       // machine-readable output (JSON on stdout)
  double connect_timeout_s = 5.0;          // wait for the connection this long
  bool quiet = false;                      // no progress bars
  std::string api_key;                     // --api-key or $FLATVPR_API_KEY
  std::string tls_ca_path;                 // TLS: the server's CA (empty: plaintext)
  std::string tls_cert_path;               // mutual TLS: this client's certificate …
  std::string tls_key_path;                // … and key
};


struct UploadOptions {
  std::string session_dir;      // one session folder
  std::string world_dir;        // every session of a world folder
  std::string nclt_csv;         // NCLT ground truth (with descriptors_npy)
  std::string descriptors_npy;  // N x D descriptors for the NCLT rows
  std::string name;             // session name (NCLT: required; folder: overrides)
  std::string label;            // season/date label (overrides labels.csv)
  std::string idempotency_key;  // for one session; a world derives "<key>/<name>"
};

// Training flags shared by train-adapter and build; a value < 0 (or empty)
// leaves the server's default.
struct TrainingFlags {
  int epochs = -1;
  int hidden_dim = -1;
  double learning_rate = -1.0;
  int batch_frames = -1;
  double residual_scale = -1.0;
  double anchor_spacing_m = -1.0;
  int64_t seed = -1;
  std::string weight_storage;  // "float32" | "float16" | empty (server default float32)
};

struct TrainAdapterOptions {
  std::vector<int64_t> session_ids;
  TrainingFlags training;
  std::string name;
  bool no_wait = false;  // print the job id and return at once
};

struct BuildOptions {
  int64_t session_id = 0;
  int64_t adapter_id = 0;  // 0: train one with `training`
  TrainingFlags training;
  double anchor_spacing_m = -1.0;
  std::string name;
  bool no_wait = false;
  // EM anchor selection (a value < 0 leaves the server's default).
  bool em = false;
  int em_iterations = -1;
  int em_epochs_per_iteration = -1;
  double keep_ratio = -1.0;
  double curvature_weight = -1.0;
  int anchor_budget = -1;
  double robustness_weight = -1.0;
  double target_residual = -1.0;
  std::vector<int64_t> traversal_session_ids;  // other traversals for the EM loop
  std::vector<int64_t> calibration_session_ids;  // traversals to calibrate localization on
  bool fitted_anchors = false;   // the default anyway: kept for old scripts
  bool sampled_anchors = false;  // the anchor frames' own values instead of fitted ones
  std::string anchor_storage;  // "float32" | "float16" | empty (float32)
  std::string metric;          // "l2" | "cosine" | empty (chosen by the server)
  double knots_m = 0.0;        // > 0: a coded map, knots every knots_m metres
  int knot_bytes = 0;          // code bytes per knot (0: the server's default, 64)
  std::vector<int64_t> codebook_session_ids;  // the codebook's sessions (empty: the server's choice)
  bool identity_adapter = false;  // no adapter: raw descriptors
};

struct QueryOptions {
  int64_t map_id = 0;
  std::string descriptors_npy;  // query descriptors, one per row
  int first_row = 0;            // rows [first_row, first_row + num_rows)
  int num_rows = 1;
  int k = 5;
  std::string mode = "dense";  // dense | segment | anchors
  bool stream = false;         // one QueryPlaceStream request per row instead of one batch
  // The rows as ONE sequence (oldest first) for QueryPlaceSequence, with the
  // odometry distances between consecutive rows: `steps_m` (rows − 1
  // values) or every step `step_m` (> 0).
  bool sequence = false;
  std::vector<double> steps_m;
  double step_m = 0.0;
  // A pose prior: near the position `near_xy` (2 values), within
  // `radius_m` (a disc) or with an isotropic Gaussian of `sigma_m`.
  std::vector<double> near_xy;
  double radius_m = 0.0;
  double sigma_m = 0.0;
};

// Where `flatvpr reconstruct` asks for pseudo-descriptors: exactly one of
// the three.
struct ReconstructOptions {
  int64_t map_id = 0;
  std::vector<double> arc_lengths_m;  // explicit arc lengths
  double every_m = 0.0;               // > 0: every `every_m` metres along the whole map
  std::vector<double> positions_xy;   // x1 y1 x2 y2 ...: planar positions
  std::string out_npy;                // optional: write the N x D descriptors here
};

// `flatvpr delete session|adapter|map ID`.
struct DeleteOptions {
  std::string kind;  // session | adapter | map
  int64_t id = 0;
};

struct EvaluateOptions {
  int64_t map_id = 0;
  std::vector<int64_t> query_session_ids;  // empty: every other stored session of the map's D
  double tau_m = -1.0;                     // < 0: server default (25 m)
  int k_max = -1;                          // < 0: server default (20)
  std::string mode = "dense";
};

struct BenchQueryOptions {
  int64_t map_id = 0;
  std::string descriptors_npy;  // queries, cycled through
  int connections = 2;          // separate TCP connections
  int in_flight = 4;            // outstanding calls per connection
  int64_t count = 10000;        // total queries (bound)
  double duration_s = 10.0;     // wall-time bound
  int warmup = 200;             // queries not counted
  int k = 10;
  std::string mode = "dense";
};

// `flatvpr pgo`: exactly one of g2o_path and session_id. A value < 0 (or
// empty) leaves the server's default.
struct PgoOptions {
  std::string g2o_path;    // a g2o file (VERTEX_SE2 / EDGE_SE2 / FIX)
  int64_t session_id = 0;  // a stored session with odometry …
  int64_t map_id = 0;      // … and a map built from it
  std::string out_path;    // write the optimized graph (g2o) or trajectory (--tum)
  bool tum = false;        // --out as a TUM trajectory instead of g2o
  std::string convention = "g2o";  // g2o | paper
  std::string kernel = "none";     // none | huber | cauchy: on every edge …
  double kernel_delta = -1.0;      // δ (server default 1)
  bool loop_kernel_only = false;   // … or on loop edges only
  int iterations = -1;             // LM iterations (server default 15)
  double lambda = -1.0;            // feature weight λ (server default 0)
  bool no_loops = false;           // session: odometry only, no loop proposals
  std::string mode = "segment";    // session: how the map is searched for loops
  int places_per_query = -1;       // session: places per loop query
};

// `flatvpr localize`: replays a stored session through Localize streams on
// a map — odometry then descriptor per frame — and reports the position
// error against the session's poses over time.
struct LocalizeOptions {
  int64_t map_id = 0;
  int64_t session_id = 0;
  // classical | diffusion | route-grid | both (classical, diffusion) | all
  std::string mode = "all";
  int particles = 2000;
  uint64_t seed = 1;
  bool paper = false;           // FILTER_PROFILE_PAPER (MCL modes)
  bool shared_heading = false;  // the paper's 2-D state: ψ from the first pose, then odometry
  bool kld = false;             // KLD-adaptive particle count
  std::optional<double> alpha_slow;  // random-particle injection (server default: 0.001, 0.1)
  std::optional<double> alpha_fast;
  int first_frame = 0;
  int max_frames = 0;          // 0: to the end
  double radius_m = 20.0;      // success / convergence radius
  int print_every = 0;         // 0: about 20 rows
  std::string svg_path;        // error vs step for each mode
};

// The client library's options for the global flags.
ClientOptions ClientOptionsOf(const GlobalOptions& global);

absl::Status RunHealth(const GlobalOptions& global);
absl::Status RunUpload(const GlobalOptions& global, const UploadOptions& options);
absl::Status RunSessions(const GlobalOptions& global);
absl::Status RunAdapters(const GlobalOptions& global);
absl::Status RunTrainAdapter(const GlobalOptions& global, const TrainAdapterOptions& options);
absl::Status RunBuild(const GlobalOptions& global, const BuildOptions& options);
absl::Status RunWatch(const GlobalOptions& global, int64_t job_id);
absl::Status RunCancel(const GlobalOptions& global, int64_t job_id);
absl::Status RunMaps(const GlobalOptions& global);
// The newest `max_jobs` jobs (0: all), newest first.
absl::Status RunJobs(const GlobalOptions& global, int max_jobs);
absl::Status RunQuery(const GlobalOptions& global, const QueryOptions& options);
absl::Status RunReconstruct(const GlobalOptions& global, const ReconstructOptions& options);
absl::Status RunDelete(const GlobalOptions& global, const DeleteOptions& options);
absl::Status RunEvaluate(const GlobalOptions& global, const EvaluateOptions& options);
absl::Status RunExport(const GlobalOptions& global, int64_t map_id, const std::string& out_path);
absl::Status RunImport(const GlobalOptions& global, const std::string& in_path,
                       const std::string& name);
absl::Status RunPgo(const GlobalOptions& global, const PgoOptions& options);
absl::Status RunLocalize(const GlobalOptions& global, const LocalizeOptions& options);
// `flatvpr backup --out FILE`: an online backup of the server's database.
absl::Status RunBackup(const GlobalOptions& global, const std::string& out_path);
absl::Status RunBenchQuery(const GlobalOptions& global, const BenchQueryOptions& options);

}  // namespace flatvpr::client::cli

#endif  // FLATVPR_CLIENT_CLI_COMMANDS_H_
