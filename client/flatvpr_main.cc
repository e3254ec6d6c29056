// `flatvpr`: the command-line client of flatvpr-server. See client/README.md.
#include <CLI/CLI.hpp>
#include <cstdio>
#include <string>

#include "absl/status/status.h"
#include "client/cli_commands.h"
#include "core/io/text.h"

namespace {

using flatvpr::client::cli::TrainingFlags;

void AddTrainingFlags(CLI::App* command, TrainingFlags* flags) {
  command->add_option("--epochs", flags->epochs, "Training epochs (server default 500)");
  command->add_option("--hidden-dim", flags->hidden_dim, "Adapter hidden width H (default 512)");
  command->add_option("--learning-rate", flags->learning_rate, "Learning rate (default 1e-4)");
  command->add_option("--batch-frames", flags->batch_frames, "Frames per minibatch (default 1024)");
  command->add_option("--residual-scale", flags->residual_scale, "Residual scale (default 0.1)");
  command->add_option("--train-anchor-spacing-m", flags->anchor_spacing_m,
                      "Anchor spacing of the training segments, m (default 100)");
  command->add_option("--seed", flags->seed, "Training seed (default 1)");
  command->add_option("--weight-storage", flags->weight_storage,
                      "Stored adapter weights: float32 (default) or float16");
}

}  // namespace

int main(int argc, char** argv) {
  namespace cli = flatvpr::client::cli;
  CLI::App app{"flatvpr: client of the FlatVPR map service (flatvpr-server)"};
  app.require_subcommand(1);
  app.fallthrough();  // global flags may also follow the subcommand
  cli::GlobalOptions global;
  app.add_option("--server", global.server, "flatvpr-server address host:port")
      ->capture_default_str();
  app.add_flag("--json", global.json, "Print results as JSON");
  app.add_flag("-q,--quiet", global.quiet, "No progress bars");
  app.add_option("--connect-timeout-s", global.connect_timeout_s,
                 "Seconds to wait for the connection")
      ->capture_default_str();
  app.add_option("--api-key", global.api_key, "API key (default: $FLATVPR_API_KEY)")
      ->envname("FLATVPR_API_KEY");
  app.add_option("--tls-ca", global.tls_ca_path, "TLS: PEM CA of the server's certificate");
  app.add_option("--tls-cert", global.tls_cert_path, "Mutual TLS: this client's PEM certificate");
  app.add_option("--tls-key", global.tls_key_path, "Mutual TLS: this client's PEM key");

  absl::Status status = absl::OkStatus();
  auto run = [&status](absl::Status result) { status = std::move(result); };

  app.add_subcommand("health", "Check that the server is serving")->callback([&] {
    run(cli::RunHealth(global));
  });

  cli::UploadOptions upload;
  CLI::App* upload_command = app.add_subcommand(
      "upload",
      "Upload a session folder, every session of a world folder (--world), or NCLT "
      "ground truth + NPY descriptors (--nclt, --npy, --name)");
  upload_command->add_option("session_dir", upload.session_dir,
                             "A session folder (poses.csv, descriptors.npy[, odometry.csv])");
  upload_command->add_option("--world", upload.world_dir, "A world folder: upload every session");
  upload_command->add_option("--nclt", upload.nclt_csv,
                             "NCLT ground-truth CSV (official or 1 Hz), with --npy and --name");
  upload_command->add_option("--npy", upload.descriptors_npy,
                             "N x D float32 descriptors, one row per ground-truth row");
  upload_command->add_option("--name", upload.name, "Session name (default: the folder's name)");
  upload_command->add_option("--label", upload.label, "Season/date label (default: labels.csv)");
  upload_command->add_option("--idempotency-key", upload.idempotency_key,
                             "Key that makes a re-sent upload a no-op");
  upload_command->callback([&] { run(cli::RunUpload(global, upload)); });

  app.add_subcommand("sessions", "List stored sessions")->callback([&] {
    run(cli::RunSessions(global));
  });
  app.add_subcommand("adapters", "List stored adapters")->callback([&] {
    run(cli::RunAdapters(global));
  });

  cli::TrainAdapterOptions train;
  CLI::App* train_command =
      app.add_subcommand("train-adapter", "Train an adapter on stored sessions (follows the job)");
  train_command->add_option("--session", train.session_ids, "Training session id (repeatable)")
      ->required();
  train_command->add_option("--name", train.name, "Label of the adapter");
  train_command->add_flag("--no-wait", train.no_wait, "Print the job id and return");
  AddTrainingFlags(train_command, &train.training);
  train_command->callback([&] { run(cli::RunTrainAdapter(global, train)); });

  cli::BuildOptions build;
  CLI::App* build_command = app.add_subcommand(
      "build", "Build a map from a stored session (follows the job with a progress bar)");
  build_command->add_option("--session", build.session_id, "Source session id")->required();
  build_command->add_option("--adapter", build.adapter_id,
                            "Stored adapter id (without it, one is trained with the flags below)");
  build_command->add_option("--anchor-spacing-m", build.anchor_spacing_m,
                            "Map anchor spacing, m (default 100)");
  build_command->add_option("--name", build.name, "Label of the map");
  build_command->add_flag("--no-wait", build.no_wait, "Print the job and map ids and return");
  build_command->add_flag("--em", build.em,
                          "EM anchor selection (with training: the M/E loop with rollback; with "
                          "--adapter: one E-step)");
  build_command->add_option("--em-iterations", build.em_iterations, "EM rounds (default 5)");
  build_command->add_option("--em-epochs", build.em_epochs_per_iteration,
                            "Epochs of each warm-started M-step (default 100)");
  build_command->add_option("--keep-ratio", build.keep_ratio,
                            "Previous anchors kept per E-step (default 0.4)");
  build_command->add_option("--curvature-weight", build.curvature_weight,
                            "E-step curvature weight (default 0)");
  build_command->add_option("--anchor-budget", build.anchor_budget,
                            "Anchors of the map (default: the uniform count)");
  build_command->add_option("--robustness-weight", build.robustness_weight,
                            "E-step robustness weight (default 0; needs --traversal)");
  build_command->add_option("--target-residual", build.target_residual,
                            "Stop adding anchors at this mean interpolation residual");
  build_command->add_option("--traversal", build.traversal_session_ids,
                            "Another stored traversal of the route for the EM loop (repeatable)");
  build_command->add_option("--anchor-storage", build.anchor_storage,
                            "Stored anchor descriptors: float32 (default) or float16");
  build_command->add_flag("--fitted-anchors", build.fitted_anchors,
                          "Least-squares anchor values (the default)");
  build_command->add_flag("--sampled-anchors", build.sampled_anchors,
                          "The anchor frames' own descriptors as anchor values");
  build_command->add_option("--knots-m", build.knots_m,
                            "A coded map: knots every M metres coded as product-quantizer codes "
                            "(e.g. 8; docs/RESULTS.md frontier)");
  build_command->add_option("--knot-bytes", build.knot_bytes,
                            "Code bytes per knot (must divide D; default 64)");
  build_command->add_option("--calibration-session", build.calibration_session_ids,
                            "Other traversal(s) of the route to calibrate localization on "
                            "(default: the source session, with the EM traversals)");
  build_command->add_option("--codebook-session", build.codebook_session_ids,
                            "Session(s) the knot codebook is trained on (default: the adapter's "
                            "training sessions)");
  build_command->add_flag("--identity-adapter", build.identity_adapter,
                          "No adapter: the map keeps the raw descriptors");
  build_command->add_option("--metric", build.metric,
                            "l2 | cosine (default: cosine for unit-norm descriptors, else l2)");
  AddTrainingFlags(build_command, &build.training);
  build_command->callback([&] { run(cli::RunBuild(global, build)); });

  int64_t job_id = 0;
  CLI::App* watch_command = app.add_subcommand("watch", "Follow a job to its end");
  watch_command->add_option("job_id", job_id, "Job id")->required();
  watch_command->callback([&] { run(cli::RunWatch(global, job_id)); });
  CLI::App* cancel_command = app.add_subcommand("cancel", "Cancel a job");
  cancel_command->add_option("job_id", job_id, "Job id")->required();
  cancel_command->callback([&] { run(cli::RunCancel(global, job_id)); });

  app.add_subcommand("maps", "List stored maps")->callback([&] { run(cli::RunMaps(global)); });
  int max_jobs = 20;
  CLI::App* jobs_command = app.add_subcommand("jobs", "List jobs, newest first");
  jobs_command->add_option("--last", max_jobs, "How many (0: all)")->capture_default_str();
  jobs_command->callback([&] { run(cli::RunJobs(global, max_jobs)); });

  cli::QueryOptions query;
  CLI::App* query_command =
      app.add_subcommand("query", "Ranked places for descriptors (rows of an NPY file)");
  query_command->add_option("--map", query.map_id, "Map id")->required();
  query_command->add_option("--npy", query.descriptors_npy, "Raw query descriptors (N x D)")
      ->required();
  query_command->add_option("--row", query.first_row, "First row to query")->capture_default_str();
  query_command->add_option("--rows", query.num_rows, "Number of rows (one batch call)")
      ->capture_default_str();
  query_command->add_option("-k", query.k, "Places per query")->capture_default_str();
  query_command->add_option("--mode", query.mode, "dense | segment | anchors")
      ->capture_default_str();
  query_command->add_flag("--stream", query.stream,
                          "Send each row as its own request on one QueryPlaceStream");
  query_command->add_flag("--sequence", query.sequence,
                          "The rows are one sequence, oldest first (QueryPlaceSequence): "
                          "answers the last row's place");
  query_command->add_option("--steps-m", query.steps_m,
                            "Odometry distances between consecutive rows, m (rows - 1 values)")
      ->delimiter(',');
  query_command->add_option("--step-m", query.step_m,
                            "One odometry distance for every step of the sequence, m");
  query_command->add_option("--near", query.near_xy,
                            "A pose prior: I am roughly at x,y (the map's frame, m)")
      ->delimiter(',')
      ->expected(2);
  query_command->add_option("--radius-m", query.radius_m,
                            "With --near: only places within this distance");
  query_command->add_option("--sigma-m", query.sigma_m,
                            "With --near: a Gaussian prior of this std (gated at 3 sigma)");
  query_command->callback([&] { run(cli::RunQuery(global, query)); });

  cli::ReconstructOptions reconstruct;
  CLI::App* reconstruct_command = app.add_subcommand(
      "reconstruct", "Pseudo-descriptors of a map along its route (optionally into an NPY file)");
  reconstruct_command->add_option("--map", reconstruct.map_id, "Map id")->required();
  reconstruct_command->add_option("--arc-lengths-m", reconstruct.arc_lengths_m,
                                  "Arc lengths along the route, m (space or comma separated)")
      ->delimiter(',');
  reconstruct_command->add_option("--every-m", reconstruct.every_m,
                                  "Every this many metres along the whole map");
  reconstruct_command->add_option("--positions", reconstruct.positions_xy,
                                  "Planar positions x1,y1,x2,y2,... (projected onto the route)")
      ->delimiter(',');
  reconstruct_command->add_option("--out", reconstruct.out_npy, "Write the N x D descriptors (NPY)");
  reconstruct_command->callback([&] { run(cli::RunReconstruct(global, reconstruct)); });

  cli::DeleteOptions to_delete;
  CLI::App* delete_command = app.add_subcommand(
      "delete", "Delete a stored session, adapter or map (refused while something uses it)");
  delete_command->add_option("kind", to_delete.kind, "session | adapter | map")
      ->required()
      ->check(CLI::IsMember({"session", "adapter", "map"}));
  delete_command->add_option("id", to_delete.id, "Its id")->required();
  delete_command->callback([&] { run(cli::RunDelete(global, to_delete)); });

  cli::EvaluateOptions evaluate;
  CLI::App* evaluate_command = app.add_subcommand(
      "evaluate", "Evaluate a map against stored query sessions (paper-style table)");
  evaluate_command->add_option("--map", evaluate.map_id, "Map id")->required();
  evaluate_command->add_option("--query-session", evaluate.query_session_ids,
                               "Query session id (repeatable; default: every other session)");
  evaluate_command->add_option("--tau-m", evaluate.tau_m, "Correctness radius, m (default 25)");
  evaluate_command->add_option("--k-max", evaluate.k_max, "Ranks counted (default 20)");
  evaluate_command->add_option("--mode", evaluate.mode, "dense | segment | anchors")
      ->capture_default_str();
  evaluate_command->callback([&] { run(cli::RunEvaluate(global, evaluate)); });

  cli::PgoOptions pgo_options;
  CLI::App* pgo_command = app.add_subcommand(
      "pgo", "Optimize a pose graph (a g2o file, or a stored session with loop closures)");
  pgo_command->add_option("--g2o", pgo_options.g2o_path, "g2o file to optimize");
  pgo_command->add_option("--session", pgo_options.session_id, "Stored session id (odometry)");
  pgo_command->add_option("--map", pgo_options.map_id, "Map built from the session");
  pgo_command->add_option("--out", pgo_options.out_path, "Write the optimized graph (g2o)");
  pgo_command->add_flag("--tum", pgo_options.tum, "Write --out as a TUM trajectory instead");
  pgo_command->add_option("--convention", pgo_options.convention, "g2o | paper")
      ->capture_default_str();
  pgo_command->add_option("--kernel", pgo_options.kernel, "none | huber | cauchy (every edge)")
      ->capture_default_str();
  pgo_command->add_option("--kernel-delta", pgo_options.kernel_delta, "Kernel delta (default 1)");
  pgo_command->add_flag("--loop-kernel-only", pgo_options.loop_kernel_only,
                        "Apply the kernel to loop edges only");
  pgo_command->add_option("--iterations", pgo_options.iterations, "LM iterations (default 15)");
  pgo_command->add_option("--lambda", pgo_options.lambda, "Feature weight lambda (default 0)");
  pgo_command->add_flag("--no-loops", pgo_options.no_loops, "Session: no loop-closure proposals");
  pgo_command->add_option("--mode", pgo_options.mode, "Session: dense | segment | anchors")
      ->capture_default_str();
  pgo_command->add_option("--places", pgo_options.places_per_query,
                          "Session: places per loop query (default 8)");
  pgo_command->callback([&] { run(cli::RunPgo(global, pgo_options)); });

  cli::LocalizeOptions localize;
  CLI::App* localize_command = app.add_subcommand(
      "localize",
      "Replay a stored session through Localize (MCL, route grid) and report the error against "
      "its poses; exits 1 when a final error exceeds --radius-m");
  localize_command->add_option("--map", localize.map_id, "Map id")->required();
  localize_command->add_option("--session", localize.session_id, "Stored session id")->required();
  localize_command
      ->add_option("--mode", localize.mode,
                   "classical | diffusion | route-grid | both (classical, diffusion) | all")
      ->capture_default_str()
      ->check(CLI::IsMember({"classical", "diffusion", "route-grid", "both", "all"}));
  localize_command->add_option("--particles", localize.particles, "Particles")
      ->capture_default_str();
  localize_command->add_option("--seed", localize.seed, "Filter seed")->capture_default_str();
  localize_command->add_flag("--paper", localize.paper,
                             "The paper's MCL (shared heading, sigma_obs 0.20, uniform start, no "
                             "corridor, no injection) instead of the calibrated route-aware one");
  localize_command->add_flag("--shared-heading", localize.shared_heading,
                             "One heading for all particles: the first pose's, then odometry");
  localize_command->add_flag("--kld", localize.kld, "KLD-adaptive particle count");
  localize_command->add_option("--alpha-slow", localize.alpha_slow, "Injection alpha_slow");
  localize_command->add_option("--alpha-fast", localize.alpha_fast, "Injection alpha_fast");
  localize_command->add_option("--first-frame", localize.first_frame, "First frame replayed");
  localize_command->add_option("--max-frames", localize.max_frames, "Frames replayed (0: all)");
  localize_command->add_option("--radius-m", localize.radius_m, "Success radius, m")
      ->capture_default_str();
  localize_command->add_option("--every", localize.print_every, "Print every N frames");
  localize_command->add_option("--svg", localize.svg_path, "Write error vs frame (SVG)");
  localize_command->callback([&] { run(cli::RunLocalize(global, localize)); });

  std::string backup_path;
  CLI::App* backup_command = app.add_subcommand(
      "backup", "Online backup of the server's database into a local file (admin key)");
  backup_command->add_option("--out", backup_path, "Backup file")->required();
  backup_command->callback([&] { run(cli::RunBackup(global, backup_path)); });

  int64_t map_id = 0;
  std::string path;
  std::string name;
  CLI::App* export_command = app.add_subcommand("export", "Write a map to one file");
  export_command->add_option("--map", map_id, "Map id")->required();
  export_command->add_option("--out", path, "Output file")->required();
  export_command->callback([&] { run(cli::RunExport(global, map_id, path)); });
  CLI::App* import_command = app.add_subcommand("import", "Store a map file as a new map");
  import_command->add_option("file", path, "Map file (from export)")->required();
  import_command->add_option("--name", name, "Label of the imported map");
  import_command->callback([&] { run(cli::RunImport(global, path, name)); });

  cli::BenchQueryOptions bench;
  CLI::App* bench_command = app.add_subcommand(
      "bench-query", "Load generator for QueryPlace (loopback only; bounded count and time)");
  bench_command->add_option("--map", bench.map_id, "Map id")->required();
  bench_command->add_option("--npy", bench.descriptors_npy, "Query descriptors, cycled")
      ->required();
  bench_command->add_option("--connections", bench.connections, "TCP connections")
      ->capture_default_str();
  bench_command->add_option("--in-flight", bench.in_flight, "Outstanding calls per connection")
      ->capture_default_str();
  bench_command->add_option("--count", bench.count, "Queries measured (bound)")
      ->capture_default_str();
  bench_command->add_option("--duration-s", bench.duration_s, "Wall-time bound, s")
      ->capture_default_str();
  bench_command->add_option("--warmup", bench.warmup, "Queries before measuring")
      ->capture_default_str();
  bench_command->add_option("-k", bench.k, "Places per query")->capture_default_str();
  bench_command->add_option("--mode", bench.mode, "dense | segment | anchors")
      ->capture_default_str();
  bench_command->callback([&] { run(cli::RunBenchQuery(global, bench)); });

  CLI11_PARSE(app, argc, argv);
  if (!status.ok()) {
    // The message may quote what another client stored (a name): escaped.
    std::fprintf(stderr, "flatvpr: %s\n", flatvpr::EscapeUntrusted(status.ToString()).c_str());
    return 1;
  }
  return 0;
}
