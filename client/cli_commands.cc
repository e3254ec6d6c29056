#include "client/cli_commands.h"

#include <google/protobuf/util/json_util.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <utility>

#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/time/time.h"
#include "client/client.h"
#include "client/percentile.h"
#include "client/pose_graph_files.h"
#include "client/progress_bar.h"
#include "client/session_files.h"
#include "core/io/binary_file.h"
#include "core/io/npy.h"
#include "core/io/pose_graph_io.h"
#include "core/io/svg_plot.h"
#include "core/io/text.h"

namespace flatvpr::client::cli {

ClientOptions ClientOptionsOf(const GlobalOptions& global) {
  ClientOptions options;
  options.connect_timeout = absl::Seconds(global.connect_timeout_s);
  options.api_key = global.api_key;
  options.tls_ca_path = global.tls_ca_path;
  options.tls_cert_path = global.tls_cert_path;
  options.tls_key_path = global.tls_key_path;
  return options;
}

namespace {

absl::StatusOr<std::unique_ptr<Client>> ConnectTo(const GlobalOptions& global) {
  return Client::Connect(global.server, ClientOptionsOf(global));
}

// Proto message -> JSON value (field names as in the .proto files).
nlohmann::json ToJson(const google::protobuf::Message& message) {
  google::protobuf::util::JsonPrintOptions options;
  options.preserve_proto_field_names = true;
  options.always_print_primitive_fields = true;
  std::string text;
  if (!google::protobuf::util::MessageToJsonString(message, &text, options).ok()) return {};
  return nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
}

// ASCII JSON: every control, bidirectional or other non-ASCII character of
// a server's strings is written \uXXXX, so nothing printed can drive the
// terminal.
void PrintJson(const nlohmann::json& value) {
  std::printf("%s\n", value.dump(2, ' ', /*ensure_ascii=*/true).c_str());
}

// Text from the server (names, labels, messages: what some client chose)
// as the terminal may show it (core/io/text.h).
std::string Shown(const std::string& text) { return EscapeUntrusted(text); }

absl::StatusOr<v1::SearchMode> ParseMode(const std::string& mode) {
  if (mode == "dense") return v1::SEARCH_MODE_DENSE;
  if (mode == "segment") return v1::SEARCH_MODE_SEGMENT;
  if (mode == "anchors") return v1::SEARCH_MODE_ANCHORS;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown search mode '", mode, "' (dense, segment or anchors)"));
}

const char* JobStateName(v1::JobState state) {
  switch (state) {
    case v1::JOB_STATE_QUEUED:
      return "queued";
    case v1::JOB_STATE_RUNNING:
      return "running";
    case v1::JOB_STATE_SUCCEEDED:
      return "succeeded";
    case v1::JOB_STATE_FAILED:
      return "failed";
    case v1::JOB_STATE_CANCELLED:
      return "cancelled";
    default:
      return "unknown";
  }
}

const char* MapStateName(v1::MapState state) {
  switch (state) {
    case v1::MAP_STATE_BUILDING:
      return "building";
    case v1::MAP_STATE_READY:
      return "ready";
    case v1::MAP_STATE_FAILED:
      return "failed";
    default:
      return "unknown";
  }
}

// "float32" / "float16" (empty: unspecified) as the API's ValueStorage.
absl::StatusOr<v1::ValueStorage> ParseStorage(const std::string& name, const char* flag) {
  if (name.empty()) return v1::VALUE_STORAGE_UNSPECIFIED;
  if (name == "float32") return v1::VALUE_STORAGE_FLOAT32;
  if (name == "float16") return v1::VALUE_STORAGE_FLOAT16;
  return absl::InvalidArgumentError(
      absl::StrCat(flag, " must be float32 or float16, got '", name, "'"));
}

void FillTraining(const TrainingFlags& flags, v1::TrainingParameters* parameters) {
  if (flags.epochs >= 0) parameters->set_epochs(flags.epochs);
  if (flags.hidden_dim >= 0) parameters->mutable_adapter()->set_hidden_dim(flags.hidden_dim);
  if (flags.learning_rate >= 0) parameters->set_learning_rate(flags.learning_rate);
  if (flags.batch_frames >= 0) parameters->set_batch_frames(flags.batch_frames);
  if (flags.residual_scale >= 0) {
    parameters->mutable_adapter()->set_residual_scale(flags.residual_scale);
  }
  if (flags.anchor_spacing_m >= 0) parameters->set_anchor_spacing_m(flags.anchor_spacing_m);
  if (flags.seed >= 0) parameters->set_seed(static_cast<uint64_t>(flags.seed));
  // Validated by the callers (ParseStorage) before they fill.
  parameters->set_weight_storage(
      ParseStorage(flags.weight_storage, "--weight-storage").value_or(v1::VALUE_STORAGE_UNSPECIFIED));
}

// Follows `job_id` to its end with a progress bar; returns the final
// progress of a SUCCEEDED job, or the job's failure as a Status.
absl::StatusOr<v1::JobProgress> FollowJob(Client& client, const GlobalOptions& global,
                                          int64_t job_id, const std::string& title) {
  ProgressBar bar(stderr, title);
  auto describe = [](const v1::JobProgress& progress) {
    std::string detail = Shown(progress.stage());
    if (progress.state() == v1::JOB_STATE_QUEUED && progress.queue_position() > 0) {
      absl::StrAppend(&detail, " (place ", progress.queue_position(), " in the job queue)");
    }
    if (progress.epochs() > 0) {
      absl::StrAppendFormat(&detail, "  epoch %d/%d  loss %.4g", progress.epoch(),
                            progress.epochs(), progress.losses().total());
    }
    if (progress.eta_s() >= 0 && progress.state() == v1::JOB_STATE_RUNNING) {
      absl::StrAppendFormat(&detail, "  eta %.0fs", progress.eta_s());
    }
    return detail;
  };
  absl::StatusOr<v1::JobProgress> last =
      client.WatchJob(job_id, [&](const v1::JobProgress& progress) {
        if (global.quiet) return;
        const double fraction =
            progress.state() == v1::JOB_STATE_SUCCEEDED
                ? 1.0
                : (progress.epochs() > 0 ? static_cast<double>(progress.epoch()) / progress.epochs()
                                         : 0.0);
        bar.Update(fraction, describe(progress));
      });
  if (!last.ok()) return last.status();
  if (!global.quiet) {
    bar.Finish(absl::StrCat(describe(*last), "  [", JobStateName(last->state()), " in ",
                            absl::StrFormat("%.1f", last->elapsed_s()), " s]"));
  }
  switch (last->state()) {
    case v1::JOB_STATE_SUCCEEDED:
      return last;
    case v1::JOB_STATE_CANCELLED:
      return absl::CancelledError(absl::StrCat("job ", job_id, " was cancelled"));
    default: {
      const auto code = last->status_code() != 0
                            ? static_cast<absl::StatusCode>(last->status_code())
                            : absl::StatusCode::kUnknown;
      return absl::Status(code, absl::StrCat("job ", job_id, " failed: ", Shown(last->message())));
    }
  }
}

std::string FormatMetrics(const v1::RetrievalMetrics& metrics) {
  return absl::StrFormat("%6.3f %6.3f %6.3f %6.3f %6.3f", metrics.mrr(), metrics.recall_at_1(),
                         metrics.recall_at_5(), metrics.recall_at_10(), metrics.recall_at_20());
}

}  // namespace

absl::Status RunHealth(const GlobalOptions& global) {
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  if (absl::Status health = (*client)->Health(); !health.ok()) return health;
  if (global.json) {
    PrintJson({{"server", global.server}, {"status", "SERVING"}});
  } else {
    std::printf("flatvpr-server at %s: SERVING\n", global.server.c_str());
  }
  return absl::OkStatus();
}

absl::Status RunUpload(const GlobalOptions& global, const UploadOptions& options) {
  const int sources =
      !options.session_dir.empty() + !options.world_dir.empty() + !options.nclt_csv.empty();
  if (sources != 1) {
    return absl::InvalidArgumentError(
        "give exactly one of: a session folder, --world DIR, or --nclt CSV --npy FILE");
  }
  std::vector<LabeledSession> sessions;
  if (!options.world_dir.empty()) {
    absl::StatusOr<std::vector<LabeledSession>> read = ReadWorldForUpload(options.world_dir);
    if (!read.ok()) return read.status();
    sessions = *std::move(read);
  } else {
    absl::StatusOr<LabeledSession> read =
        options.nclt_csv.empty() ? ReadSessionFolderForUpload(options.session_dir, options.label)
                                 : ReadNcltForUpload(options.nclt_csv, options.descriptors_npy,
                                                     options.name, options.label);
    if (!read.ok()) return read.status();
    sessions.push_back(*std::move(read));
  }
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();

  nlohmann::json uploaded = nlohmann::json::array();
  for (const LabeledSession& labeled : sessions) {
    UploadSpec spec;
    spec.name = sessions.size() == 1 && !options.name.empty() ? options.name : labeled.session.name;
    spec.season = options.label.empty() ? labeled.label : options.label;
    if (!options.idempotency_key.empty()) {
      spec.idempotency_key = sessions.size() == 1
                                 ? options.idempotency_key
                                 : absl::StrCat(options.idempotency_key, "/", spec.name);
    }
    ProgressBar bar(stderr, absl::StrCat("upload ", spec.name));
    const absl::Time start = absl::Now();
    absl::StatusOr<v1::UploadSessionResponse> response =
        (*client)->UploadSession(labeled.session, spec, [&](int64_t sent, int64_t total) {
          if (!global.quiet) {
            bar.Update(static_cast<double>(sent) / total,
                       absl::StrCat(sent, "/", total, " frames"));
          }
        });
    if (!response.ok()) {
      return absl::Status(
          response.status().code(),
          absl::StrCat("upload of '", spec.name, "': ", response.status().message()));
    }
    const double seconds = absl::ToDoubleSeconds(absl::Now() - start);
    if (!global.quiet) {
      bar.Finish(absl::StrFormat("%d frames in %.2f s", response->num_frames(), seconds));
    }
    if (global.json) {
      uploaded.push_back({{"session_id", response->session_id()},
                          {"name", spec.name},
                          {"season", spec.season},
                          {"num_frames", response->num_frames()},
                          {"deduplicated", response->deduplicated()},
                          {"seconds", seconds}});
    } else {
      std::printf("session %lld  %s  (%lld frames, D=%d)%s\n",
                  static_cast<long long>(response->session_id()), spec.name.c_str(),
                  static_cast<long long>(response->num_frames()), labeled.session.descriptor_dim(),
                  response->deduplicated() ? "  already stored (idempotency key)" : "");
    }
  }
  if (global.json) PrintJson(uploaded);
  return absl::OkStatus();
}

absl::Status RunSessions(const GlobalOptions& global) {
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::StatusOr<std::vector<v1::SessionInfo>> sessions = (*client)->ListSessions();
  if (!sessions.ok()) return sessions.status();
  if (global.json) {
    nlohmann::json out = nlohmann::json::array();
    for (const v1::SessionInfo& info : *sessions) out.push_back(ToJson(info));
    PrintJson(out);
    return absl::OkStatus();
  }
  std::printf("%6s  %-20s  %-24s  %5s  %8s  %10s  %s\n", "id", "name", "season", "D", "frames",
              "length_m", "odometry");
  for (const v1::SessionInfo& info : *sessions) {
    std::printf("%6lld  %-20s  %-24s  %5d  %8lld  %10.1f  %s\n",
                static_cast<long long>(info.session_id()), Shown(info.name()).c_str(),
                Shown(info.season()).c_str(), info.descriptor_dim(),
                static_cast<long long>(info.num_frames()), info.length_m(),
                info.has_odometry() ? "yes" : "no");
  }
  return absl::OkStatus();
}

absl::Status RunAdapters(const GlobalOptions& global) {
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::StatusOr<std::vector<v1::AdapterInfo>> adapters = (*client)->ListAdapters();
  if (!adapters.ok()) return adapters.status();
  if (global.json) {
    nlohmann::json out = nlohmann::json::array();
    for (const v1::AdapterInfo& info : *adapters) out.push_back(ToJson(info));
    PrintJson(out);
    return absl::OkStatus();
  }
  std::printf("%6s  %-20s  %5s  %6s  %7s  %10s  %5s\n", "id", "name", "D", "H", "epochs",
              "final_loss", "maps");
  for (const v1::AdapterInfo& info : *adapters) {
    std::printf(
        "%6lld  %-20s  %5d  %6d  %7d  %10.4g  %5d\n", static_cast<long long>(info.adapter_id()),
        Shown(info.name()).c_str(), info.config().descriptor_dim(), info.config().hidden_dim(),
        info.metrics().epochs_run(), info.metrics().final_losses().total(), info.num_maps());
  }
  return absl::OkStatus();
}

absl::Status RunTrainAdapter(const GlobalOptions& global, const TrainAdapterOptions& options) {
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  v1::TrainAdapterRequest request;
  for (int64_t id : options.session_ids) request.add_session_ids(id);
  if (absl::Status s = ParseStorage(options.training.weight_storage, "--weight-storage").status();
      !s.ok()) {
    return s;
  }
  FillTraining(options.training, request.mutable_parameters());
  request.set_name(options.name);
  absl::StatusOr<int64_t> job_id = (*client)->TrainAdapter(request);
  if (!job_id.ok()) return job_id.status();
  if (options.no_wait) {
    if (global.json) {
      PrintJson({{"job_id", *job_id}});
    } else {
      std::printf("job %lld\n", static_cast<long long>(*job_id));
    }
    return absl::OkStatus();
  }
  absl::StatusOr<v1::JobProgress> done =
      FollowJob(**client, global, *job_id, absl::StrCat("train job ", *job_id));
  if (!done.ok()) return done.status();
  if (global.json) {
    PrintJson({{"job_id", *job_id}, {"adapter_id", done->result_id()}});
  } else {
    std::printf("adapter %lld  (job %lld)\n", static_cast<long long>(done->result_id()),
                static_cast<long long>(*job_id));
  }
  return absl::OkStatus();
}

// The per-iteration table of an EM build (nothing for other builds).
void PrintEmTable(const v1::MapMetrics& metrics) {
  if (metrics.em_iterations().empty()) return;
  std::printf("%-9s  %9s  %9s  %7s  %8s  %6s  %7s  %8s  %6s\n", "iteration", "L_flat", "mean R",
              "Jaccard", "val MRR", "val R1", "anchors", "bytes", "wall s");
  for (const v1::EmIterationRow& row : metrics.em_iterations()) {
    const std::string name = row.iteration() < 0 ? "identity" : std::to_string(row.iteration());
    const std::string flat =
        row.has_flat_loss() ? absl::StrFormat("%.5f", row.flat_loss()) : std::string("-");
    std::printf("%-9s  %9s  %9.5f  %7.3f  %8.4f  %5.1f%%  %7d  %8lld  %6.1f\n", name.c_str(),
                flat.c_str(), row.mean_residual(), row.jaccard(), row.validation_mrr(),
                100 * row.validation_recall_at_1(), row.num_anchors(),
                static_cast<long long>(row.storage_bytes()), row.wall_s());
  }
  if (metrics.em_fell_back_to_identity()) {
    std::printf("shipped: the identity adapter (no trained adapter validated better than raw "
                "features)\n");
  } else {
    std::printf("shipped: iteration %d\n", metrics.em_best_iteration());
  }
}

absl::Status RunBuild(const GlobalOptions& global, const BuildOptions& options) {
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  v1::BuildMapRequest request;
  request.set_session_id(options.session_id);
  if (options.identity_adapter && options.adapter_id != 0) {
    return absl::InvalidArgumentError("--identity-adapter and --adapter exclude each other");
  }
  if (options.identity_adapter) {
    request.set_identity_adapter(true);
  } else if (options.adapter_id != 0) {
    request.set_adapter_id(options.adapter_id);
  } else {
    FillTraining(options.training, request.mutable_train());
  }
  if (options.anchor_spacing_m >= 0) request.set_anchor_spacing_m(options.anchor_spacing_m);
  request.set_name(options.name);
  if (!options.em && (options.em_iterations >= 0 || options.em_epochs_per_iteration >= 0 ||
                      options.keep_ratio >= 0 || options.curvature_weight >= 0 ||
                      options.robustness_weight >= 0 || options.target_residual >= 0 ||
                      options.anchor_budget >= 0 || !options.traversal_session_ids.empty())) {
    return absl::InvalidArgumentError(
        "--em-iterations, --em-epochs, --keep-ratio, --curvature-weight, --robustness-weight, "
        "--target-residual, --anchor-budget and --traversal need --em");
  }
  absl::StatusOr<v1::ValueStorage> anchor_storage =
      ParseStorage(options.anchor_storage, "--anchor-storage");
  if (!anchor_storage.ok()) return anchor_storage.status();
  request.set_anchor_storage(*anchor_storage);
  if (absl::Status s = ParseStorage(options.training.weight_storage, "--weight-storage").status();
      !s.ok()) {
    return s;
  }
  if (options.fitted_anchors && options.sampled_anchors) {
    return absl::InvalidArgumentError("--fitted-anchors and --sampled-anchors contradict");
  }
  if (options.metric == "l2") {
    request.set_metric(v1::METRIC_L2);
  } else if (options.metric == "cosine") {
    request.set_metric(v1::METRIC_COSINE);
  } else if (!options.metric.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("--metric must be l2 or cosine, got '", options.metric, "'"));
  }
  if (options.knots_m != 0.0) {
    request.mutable_knots()->set_spacing_m(options.knots_m);
    request.mutable_knots()->set_code_bytes(options.knot_bytes);
    for (const int64_t id : options.codebook_session_ids) {
      request.mutable_knots()->add_codebook_session_ids(id);
    }
  } else if (options.knot_bytes != 0 || !options.codebook_session_ids.empty()) {
    return absl::InvalidArgumentError("--knot-bytes and --codebook-session need --knots-m");
  }
  for (const int64_t id : options.calibration_session_ids) {
    request.add_calibration_session_ids(id);
  }
  v1::AnchorSelection* anchors = request.mutable_anchors();
  anchors->set_values(options.sampled_anchors ? v1::ANCHOR_VALUES_SAMPLED
                                              : v1::ANCHOR_VALUES_FITTED);
  if (options.em) {
    anchors->set_method(v1::ANCHOR_METHOD_EM);
    if (options.em_iterations >= 0) anchors->set_iterations(options.em_iterations);
    if (options.em_epochs_per_iteration >= 0) {
      anchors->set_epochs_per_iteration(options.em_epochs_per_iteration);
    }
    if (options.keep_ratio >= 0) anchors->set_keep_ratio(options.keep_ratio);
    if (options.curvature_weight >= 0) anchors->set_curvature_weight(options.curvature_weight);
    if (options.anchor_budget >= 0) anchors->set_anchor_budget(options.anchor_budget);
    if (options.robustness_weight >= 0) anchors->set_robustness_weight(options.robustness_weight);
    if (options.target_residual >= 0) anchors->set_target_mean_residual(options.target_residual);
    for (int64_t id : options.traversal_session_ids) anchors->add_traversal_session_ids(id);
  }
  absl::StatusOr<v1::BuildMapResponse> started = (*client)->BuildMap(request);
  if (!started.ok()) return started.status();
  if (options.no_wait) {
    if (global.json) {
      PrintJson({{"job_id", started->job_id()},
                 {"map_id", started->map_id()},
                 {"queue_position", started->queue_position()}});
    } else {
      std::printf("map %lld  (job %lld, building%s)\n", static_cast<long long>(started->map_id()),
                  static_cast<long long>(started->job_id()),
                  started->queue_position() > 0
                      ? absl::StrCat("; place ", started->queue_position(), " in the job queue")
                            .c_str()
                      : "");
    }
    return absl::OkStatus();
  }
  absl::StatusOr<v1::JobProgress> done =
      FollowJob(**client, global, started->job_id(),
                started->map_id() != 0 ? absl::StrCat("build map ", started->map_id())
                                       : absl::StrCat("build job ", started->job_id()));
  if (!done.ok()) return done.status();
  // A succeeded build job's result is its map (the same id BuildMap reserved).
  const int64_t map_id = started->map_id() != 0 ? started->map_id() : done->result_id();
  absl::StatusOr<v1::MapInfo> map = (*client)->GetMap(map_id);
  if (!map.ok()) return map.status();
  if (global.json) {
    PrintJson({{"job_id", started->job_id()},
               {"map_id", map->map_id()},
               {"adapter_id", map->adapter_id()},
               {"map", ToJson(*map)}});
  } else {
    std::printf("map %lld  (adapter %lld, %d anchors, %lld bytes, compression %.1fx)\n",
                static_cast<long long>(map->map_id()), static_cast<long long>(map->adapter_id()),
                map->num_anchors(), static_cast<long long>(map->storage_bytes()),
                map->metrics().compression_ratio());
    const v1::LocalizationCalibration& calibration = map->parameters().localization();
    if (calibration.num_frames() > 0) {
      std::printf(
          "localization calibration: sigma_obs %.3f, k %.1f, corridor %.1f m (%.0f %% off "
          "it), turns %.3f rad (%.0f %% off), on %d frames of session%s %s\n",
          calibration.sigma_obs(), calibration.dof(), calibration.corridor_sigma_m(),
          100.0 * calibration.corridor_outlier_fraction(), calibration.turn_sigma_rad(),
          100.0 * calibration.turn_outlier_fraction(), calibration.num_frames(),
          calibration.session_ids_size() == 1 ? "" : "s",
          absl::StrJoin(calibration.session_ids(), ", ").c_str());
    }
    if (calibration.includes_adapter_training_frames()) {
      std::printf(
          "warning: the calibration includes frames adapter %lld was trained on, which it "
          "fits better than another traversal: localization on this map will be "
          "over-confident; rebuild with --calibration-session naming another traversal\n",
          static_cast<long long>(map->adapter_id()));
    }
    PrintEmTable(map->metrics());
  }
  return absl::OkStatus();
}

absl::Status RunWatch(const GlobalOptions& global, int64_t job_id) {
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::StatusOr<v1::JobProgress> done =
      FollowJob(**client, global, job_id, absl::StrCat("job ", job_id));
  if (!done.ok()) return done.status();
  if (global.json) {
    PrintJson(ToJson(*done));
  } else {
    std::printf("job %lld succeeded: result %lld\n", static_cast<long long>(job_id),
                static_cast<long long>(done->result_id()));
  }
  return absl::OkStatus();
}

absl::Status RunCancel(const GlobalOptions& global, int64_t job_id) {
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::StatusOr<v1::JobProgress> progress = (*client)->CancelJob(job_id);
  if (!progress.ok()) return progress.status();
  if (global.json) {
    PrintJson(ToJson(*progress));
  } else {
    std::printf("job %lld: %s\n", static_cast<long long>(job_id), JobStateName(progress->state()));
  }
  return absl::OkStatus();
}

absl::Status RunJobs(const GlobalOptions& global, int max_jobs) {
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::StatusOr<std::vector<v1::JobProgress>> jobs = (*client)->ListJobs(max_jobs);
  if (!jobs.ok()) return jobs.status();
  if (global.json) {
    nlohmann::json out = nlohmann::json::array();
    for (const v1::JobProgress& job : *jobs) out.push_back(ToJson(job));
    PrintJson(out);
    return absl::OkStatus();
  }
  std::printf("%6s  %-13s  %-9s  %-10s  %7s  %9s  %s\n", "id", "kind", "state", "stage", "result",
              "elapsed_s", "message");
  for (const v1::JobProgress& job : *jobs) {
    std::printf("%6lld  %-13s  %-9s  %-10s  %7lld  %9.1f  %s\n",
                static_cast<long long>(job.job_id()),
                job.kind() == v1::JOB_KIND_TRAIN_ADAPTER ? "train_adapter" : "build_map",
                JobStateName(job.state()), Shown(job.stage()).c_str(),
                static_cast<long long>(job.result_id()), job.elapsed_s(),
                Shown(job.message()).c_str());
  }
  return absl::OkStatus();
}

absl::Status RunMaps(const GlobalOptions& global) {
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::StatusOr<std::vector<v1::MapInfo>> maps = (*client)->ListMaps();
  if (!maps.ok()) return maps.status();
  if (global.json) {
    nlohmann::json out = nlohmann::json::array();
    for (const v1::MapInfo& info : *maps) out.push_back(ToJson(info));
    PrintJson(out);
    return absl::OkStatus();
  }
  std::printf("%6s  %-20s  %-9s  %-20s  %7s  %8s  %10s  %8s  %9s\n", "id", "name", "state",
              "session", "adapter", "anchors", "length_m", "bytes", "compress");
  for (const v1::MapInfo& info : *maps) {
    std::printf("%6lld  %-20s  %-9s  %-20s  %7lld  %8d  %10.1f  %8lld  %8.1fx\n",
                static_cast<long long>(info.map_id()), Shown(info.name()).c_str(),
                MapStateName(info.state()), Shown(info.session_name()).c_str(),
                static_cast<long long>(info.adapter_id()), info.num_anchors(), info.length_m(),
                static_cast<long long>(info.storage_bytes()), info.metrics().compression_ratio());
  }
  return absl::OkStatus();
}

// One QueryPlaceStream request per row (as a robot querying every frame
// would), the answers collected in order.
absl::StatusOr<std::vector<v1::PlaceList>> StreamQueries(Client& client, int64_t map_id,
                                                         const DescriptorMatrix& queries, int k,
                                                         v1::SearchMode mode) {
  absl::StatusOr<std::unique_ptr<PlaceQueryStream>> stream =
      client.OpenPlaceQueryStream(map_id, k, mode);
  if (!stream.ok()) return stream.status();
  std::vector<v1::PlaceList> results;
  for (Eigen::Index row = 0; row < queries.rows(); ++row) {
    absl::StatusOr<v1::QueryPlaceResponse> answer =
        (*stream)->Query(queries.middleRows(row, 1), static_cast<uint64_t>(row));
    if (!answer.ok()) return answer.status();
    if (answer->request_tag() != static_cast<uint64_t>(row) || answer->results_size() != 1) {
      return absl::DataLossError(absl::StrCat("stream answer ", row, " is out of order"));
    }
    results.push_back(answer->results(0));
  }
  if (absl::Status finished = (*stream)->Finish(); !finished.ok()) return finished;
  return results;
}

namespace {

// The odometry distances between a sequence's rows (empty unless
// --sequence). InvalidArgument for both or neither of --steps-m/--step-m
// with more than one row, or a count other than rows − 1.
absl::StatusOr<std::vector<double>> SequenceSteps(const QueryOptions& options) {
  if (!options.sequence) {
    if (!options.steps_m.empty() || options.step_m != 0.0) {
      return absl::InvalidArgumentError("--steps-m and --step-m need --sequence");
    }
    return std::vector<double>();
  }
  if (options.stream) return absl::InvalidArgumentError("--sequence and --stream exclude each other");
  const int steps = options.num_rows - 1;
  if (!options.steps_m.empty() && options.step_m != 0.0) {
    return absl::InvalidArgumentError("give one of --steps-m and --step-m");
  }
  if (!options.steps_m.empty()) {
    if (static_cast<int>(options.steps_m.size()) != steps) {
      return absl::InvalidArgumentError(absl::StrCat("--steps-m has ", options.steps_m.size(),
                                                     " values; ", options.num_rows,
                                                     " rows need ", steps));
    }
    return options.steps_m;
  }
  if (steps > 0 && !(options.step_m > 0.0)) {
    return absl::InvalidArgumentError(
        "a sequence of more than one row needs --steps-m or --step-m (metres between rows)");
  }
  return std::vector<double>(steps, options.step_m);
}

// The pose prior of --near with --radius-m or --sigma-m (nullopt without
// --near). InvalidArgument for one without the other, both, or a value
// that is not finite and > 0.
absl::StatusOr<std::optional<v1::PlacePrior>> QueryPrior(const QueryOptions& options) {
  const bool disc = options.radius_m != 0.0, gaussian = options.sigma_m != 0.0;
  if (options.near_xy.empty()) {
    if (disc || gaussian) return absl::InvalidArgumentError("--radius-m and --sigma-m need --near");
    return std::nullopt;
  }
  if (options.sequence) {
    return absl::InvalidArgumentError("--near applies to place queries, not --sequence");
  }
  if (disc == gaussian) {
    return absl::InvalidArgumentError("--near needs exactly one of --radius-m and --sigma-m");
  }
  const double value = disc ? options.radius_m : options.sigma_m;
  if (!std::isfinite(value) || value <= 0.0 || !std::isfinite(options.near_xy[0]) ||
      !std::isfinite(options.near_xy[1])) {
    return absl::InvalidArgumentError(absl::StrCat(
        "--near x,y and ", disc ? "--radius-m" : "--sigma-m", " must be finite (and > 0)"));
  }
  v1::PlacePrior prior;
  if (disc) {
    prior.mutable_disc()->mutable_center()->set_x_m(options.near_xy[0]);
    prior.mutable_disc()->mutable_center()->set_y_m(options.near_xy[1]);
    prior.mutable_disc()->set_radius_m(value);
  } else {
    v1::PosePrior* g = prior.mutable_gaussian();
    g->mutable_mean()->set_x_m(options.near_xy[0]);
    g->mutable_mean()->set_y_m(options.near_xy[1]);
    const double variance = value * value;
    // Row-major 3 × 3 over (x, y, θ); the heading is not used.
    for (const double c : {variance, 0.0, 0.0, 0.0, variance, 0.0, 0.0, 0.0, 1.0}) {
      g->add_covariance(c);
    }
  }
  return prior;
}

}  // namespace

absl::Status RunQuery(const GlobalOptions& global, const QueryOptions& options) {
  absl::StatusOr<v1::SearchMode> mode = ParseMode(options.mode);
  if (!mode.ok()) return mode.status();
  absl::StatusOr<DescriptorMatrix> all = io::ReadNpyMatrix(options.descriptors_npy);
  if (!all.ok()) return all.status();
  if (options.first_row < 0 || options.num_rows < 1 ||
      options.first_row + options.num_rows > all->rows()) {
    return absl::OutOfRangeError(
        absl::StrCat("rows [", options.first_row, ", ", options.first_row + options.num_rows,
                     ") outside ", options.descriptors_npy, "'s ", all->rows(), " rows"));
  }
  const DescriptorMatrix queries = all->middleRows(options.first_row, options.num_rows);
  absl::StatusOr<std::vector<double>> steps = SequenceSteps(options);
  if (!steps.ok()) return steps.status();
  absl::StatusOr<std::optional<v1::PlacePrior>> prior = QueryPrior(options);
  if (!prior.ok()) return prior.status();
  if (prior->has_value() && options.stream) {
    return absl::InvalidArgumentError("--near is sent with a batch, not --stream");
  }
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::StatusOr<std::vector<v1::PlaceList>> results;
  if (options.sequence) {
    absl::StatusOr<v1::PlaceList> end =
        (*client)->QueryPlaceSequence(options.map_id, queries, *steps, options.k);
    if (!end.ok()) return end.status();
    results = std::vector<v1::PlaceList>{*std::move(end)};
  } else {
    results = options.stream ? StreamQueries(**client, options.map_id, queries, options.k, *mode)
                             : (*client)->QueryPlace(options.map_id, queries, options.k, *mode,
                                                     prior->has_value() ? &**prior : nullptr);
  }
  if (!results.ok()) return results.status();
  // A sequence answers for its last row.
  const int first_answered =
      options.sequence ? options.first_row + options.num_rows - 1 : options.first_row;
  if (global.json) {
    nlohmann::json out = nlohmann::json::array();
    for (size_t i = 0; i < results->size(); ++i) {
      nlohmann::json entry = ToJson((*results)[i]);
      entry["row"] = first_answered + static_cast<int>(i);
      if (options.sequence) entry["sequence_rows"] = options.num_rows;
      out.push_back(std::move(entry));
    }
    PrintJson(out);
    return absl::OkStatus();
  }
  for (size_t i = 0; i < results->size(); ++i) {
    if (options.sequence) {
      std::printf("query row %d, the end of a sequence of %d rows\n", first_answered,
                  options.num_rows);
    } else {
      std::printf("query row %d\n", first_answered + static_cast<int>(i));
    }
    std::printf("  %4s  %10s  %10s  %9s  %12s  %7s  %12s%s\n", "rank", "x_m", "y_m", "theta_rad",
                "arc_length_m", "segment", "distance_sq",
                options.sigma_m > 0 ? "         score" : "");
    if ((*results)[i].places_size() == 0) std::printf("  (no place of the map within the prior)\n");
    int rank = 1;
    for (const v1::Place& place : (*results)[i].places()) {
      std::printf("  %4d  %10.2f  %10.2f  %9.3f  %12.2f  %7d  %12.5g", rank++, place.pose().x_m(),
                  place.pose().y_m(), place.pose().theta_rad(), place.arc_length_m(),
                  place.segment(), place.distance_sq());
      if (options.sigma_m > 0) std::printf("  %12.4f", place.score());
      std::printf("\n");
    }
  }
  return absl::OkStatus();
}

absl::Status RunEvaluate(const GlobalOptions& global, const EvaluateOptions& options) {
  absl::StatusOr<v1::SearchMode> mode = ParseMode(options.mode);
  if (!mode.ok()) return mode.status();
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  v1::EvaluateMapRequest request;
  request.set_map_id(options.map_id);
  request.set_mode(*mode);
  if (options.tau_m >= 0) request.set_tau_m(options.tau_m);
  if (options.k_max >= 0) request.set_k_max(options.k_max);
  if (options.query_session_ids.empty()) {
    // Every other stored session of the map's dimension: one row per season.
    absl::StatusOr<v1::MapInfo> map = (*client)->GetMap(options.map_id);
    if (!map.ok()) return map.status();
    absl::StatusOr<std::vector<v1::SessionInfo>> sessions = (*client)->ListSessions();
    if (!sessions.ok()) return sessions.status();
    for (const v1::SessionInfo& session : *sessions) {
      if (session.session_id() != map->session_id() &&
          session.descriptor_dim() == map->parameters().descriptor_dim()) {
        request.add_query_session_ids(session.session_id());
      }
    }
  } else {
    for (int64_t id : options.query_session_ids) request.add_query_session_ids(id);
  }
  absl::StatusOr<v1::EvaluateMapResponse> result = (*client)->Evaluate(request);
  if (!result.ok()) return result.status();
  if (global.json) {
    PrintJson(ToJson(*result));
    return absl::OkStatus();
  }
  std::printf("map %lld, database %s, tau %.0f m, k_max %d, dense at %s\n",
              static_cast<long long>(result->map_id()), Shown(result->db_session_name()).c_str(),
              result->tau_m(), result->k_max(),
              result->dense_at_source_frames() ? "the source frames" : "every 1 m");
  const std::string columns =
      absl::StrFormat("%6s %6s %6s %6s %6s", "MRR", "R@1", "R@5", "R@10", "R@20");
  const bool baseline = result->has_baseline();
  const auto baseline_cell = [baseline](const v1::RetrievalMetrics& metrics) {
    return baseline ? FormatMetrics(metrics) : std::string("(no source session: no baseline)");
  };
  std::printf("%-12s %-12s | %-34s | %-34s\n", "", "", "FlatVPR", "baseline (raw interpolation)");
  std::printf("%-12s %-12s | %s | %s\n", "db", "query", columns.c_str(), columns.c_str());
  for (const v1::EvaluationRow& row : result->rows()) {
    std::printf("%-12s %-12s | %s | %s\n", Shown(result->db_session_name()).c_str(),
                Shown(row.query_session_name()).c_str(), FormatMetrics(row.flatvpr()).c_str(),
                baseline_cell(row.baseline()).c_str());
  }
  std::printf("%-12s %-12s | %s | %s\n", "mean", "", FormatMetrics(result->mean_flatvpr()).c_str(),
              baseline_cell(result->mean_baseline()).c_str());
  if (baseline) {
    std::printf("win rate %.2f, delta MRR %+.4f, %.2f s\n", result->win_rate(),
                result->delta_mrr(), result->wall_s());
  } else {
    std::printf("%.2f s\n", result->wall_s());
  }
  return absl::OkStatus();
}

absl::Status RunReconstruct(const GlobalOptions& global, const ReconstructOptions& options) {
  const int ways = (options.arc_lengths_m.empty() ? 0 : 1) + (options.every_m > 0 ? 1 : 0) +
                   (options.positions_xy.empty() ? 0 : 1);
  if (ways != 1) {
    return absl::InvalidArgumentError(
        "give exactly one of --arc-lengths-m, --every-m and --positions");
  }
  if (options.positions_xy.size() % 2 != 0) {
    return absl::InvalidArgumentError("--positions takes x y pairs: an even count of numbers");
  }
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::StatusOr<Reconstruction> result;
  if (!options.positions_xy.empty()) {
    std::vector<Eigen::Vector2d> positions;
    for (size_t i = 0; i + 1 < options.positions_xy.size(); i += 2) {
      positions.emplace_back(options.positions_xy[i], options.positions_xy[i + 1]);
    }
    result = (*client)->ReconstructAtPositions(options.map_id, positions);
  } else {
    std::vector<double> arc_lengths_m = options.arc_lengths_m;
    if (options.every_m > 0) {
      absl::StatusOr<v1::MapInfo> map = (*client)->GetMap(options.map_id);
      if (!map.ok()) return map.status();
      const int64_t count = static_cast<int64_t>(std::floor(map->length_m() / options.every_m));
      for (int64_t i = 0; i <= count; ++i) arc_lengths_m.push_back(options.every_m * i);
    }
    result = (*client)->Reconstruct(options.map_id, arc_lengths_m);
  }
  if (!result.ok()) return result.status();
  if (!options.out_npy.empty()) {
    if (absl::Status written = io::WriteNpyMatrix(options.out_npy, result->descriptors);
        !written.ok()) {
      return written;
    }
  }
  if (global.json) {
    nlohmann::json out = nlohmann::json::array();
    for (size_t i = 0; i < result->arc_lengths_m.size(); ++i) {
      out.push_back({{"arc_length_m", result->arc_lengths_m[i]},
                     {"x_m", result->poses[i].x_m},
                     {"y_m", result->poses[i].y_m},
                     {"theta_rad", result->poses[i].theta_rad},
                     {"norm", result->descriptors.row(static_cast<Eigen::Index>(i)).norm()}});
    }
    PrintJson(out);
    return absl::OkStatus();
  }
  std::printf("%12s  %10s  %10s  %9s  %8s\n", "arc_length_m", "x_m", "y_m", "theta_rad", "norm");
  for (size_t i = 0; i < result->arc_lengths_m.size(); ++i) {
    std::printf("%12.2f  %10.2f  %10.2f  %9.3f  %8.4f\n", result->arc_lengths_m[i],
                result->poses[i].x_m, result->poses[i].y_m, result->poses[i].theta_rad,
                result->descriptors.row(static_cast<Eigen::Index>(i)).norm());
  }
  if (!options.out_npy.empty()) {
    std::printf("%lld x %lld descriptors -> %s\n",
                static_cast<long long>(result->descriptors.rows()),
                static_cast<long long>(result->descriptors.cols()), options.out_npy.c_str());
  }
  return absl::OkStatus();
}

absl::Status RunDelete(const GlobalOptions& global, const DeleteOptions& options) {
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::Status deleted;
  if (options.kind == "session") {
    deleted = (*client)->DeleteSession(options.id);
  } else if (options.kind == "adapter") {
    deleted = (*client)->DeleteAdapter(options.id);
  } else if (options.kind == "map") {
    deleted = (*client)->DeleteMap(options.id);
  } else {
    return absl::InvalidArgumentError(absl::StrCat(
        "cannot delete a '", options.kind, "': give session, adapter or map"));
  }
  if (!deleted.ok()) return deleted;
  if (global.json) {
    PrintJson({{"deleted", options.kind}, {"id", options.id}});
  } else {
    std::printf("deleted %s %lld\n", options.kind.c_str(), static_cast<long long>(options.id));
  }
  return absl::OkStatus();
}

absl::Status RunExport(const GlobalOptions& global, int64_t map_id, const std::string& out_path) {
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::StatusOr<std::string> bytes = (*client)->ExportMap(map_id);
  if (!bytes.ok()) return bytes.status();
  if (absl::Status written = io::WriteFileBytesAtomic(out_path, *bytes); !written.ok()) {
    return written;
  }
  if (global.json) {
    PrintJson({{"map_id", map_id}, {"path", out_path}, {"bytes", bytes->size()}});
  } else {
    std::printf("map %lld -> %s (%zu bytes)\n", static_cast<long long>(map_id), out_path.c_str(),
                bytes->size());
  }
  return absl::OkStatus();
}

absl::Status RunImport(const GlobalOptions& global, const std::string& in_path,
                       const std::string& name) {
  absl::StatusOr<std::string> bytes = io::ReadFileBytes(in_path);
  if (!bytes.ok()) return bytes.status();
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::StatusOr<v1::ImportMapResponse> imported = (*client)->ImportMap(*bytes, name);
  if (!imported.ok()) return imported.status();
  if (global.json) {
    PrintJson({{"map_id", imported->map_id()}, {"adapter_id", imported->adapter_id()}});
  } else {
    std::printf("map %lld  (adapter %lld)  imported from %s\n",
                static_cast<long long>(imported->map_id()),
                static_cast<long long>(imported->adapter_id()), in_path.c_str());
  }
  return absl::OkStatus();
}

namespace {

absl::StatusOr<v1::RobustKernelType> ParseKernel(const std::string& kernel) {
  if (kernel == "none") return v1::ROBUST_KERNEL_TYPE_NONE;
  if (kernel == "huber") return v1::ROBUST_KERNEL_TYPE_HUBER;
  if (kernel == "cauchy") return v1::ROBUST_KERNEL_TYPE_CAUCHY;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown kernel '", kernel, "' (none, huber or cauchy)"));
}

const char* TerminationName(v1::PoseGraphTermination termination) {
  switch (termination) {
    case v1::POSE_GRAPH_TERMINATION_CONVERGENCE:
      return "CONVERGENCE";
    case v1::POSE_GRAPH_TERMINATION_MAX_ITERATIONS:
      return "MAX_ITERATIONS";
    case v1::POSE_GRAPH_TERMINATION_DAMPING_LIMIT:
      return "DAMPING_LIMIT";
    case v1::POSE_GRAPH_TERMINATION_LINEAR_SOLVER_FAILURE:
      return "LINEAR_SOLVER_FAILURE";
    default:
      return "UNSPECIFIED";
  }
}

// The optimized graph of a stored-session answer (return_edges).
pgo::PoseGraph GraphFromResponse(const v1::OptimizePoseGraphResponse& response) {
  pgo::PoseGraph graph;
  std::vector<int64_t> ids(response.node_ids().begin(), response.node_ids().end());
  graph.node_ids = ids;
  for (const v1::Pose2& pose : response.poses()) {
    graph.poses.push_back(Pose2{pose.x_m(), pose.y_m(), pose.theta_rad()});
  }
  auto index_of = [&](int64_t id) {
    return static_cast<int>(std::lower_bound(ids.begin(), ids.end(), id) - ids.begin());
  };
  for (const v1::OptimizedEdge& edge : response.edges()) {
    const v1::Information3& in = edge.information();
    Eigen::Matrix3d information;
    information << in.xx(), in.xy(), in.xt(), in.xy(), in.yy(), in.yt(), in.xt(), in.yt(),
        in.tt();
    graph.edges.push_back(pgo::PoseGraphEdge{
        index_of(edge.from_id()), index_of(edge.to_id()),
        Pose2{edge.measurement().x_m(), edge.measurement().y_m(), edge.measurement().theta_rad()},
        information,
        edge.edge_class() == v1::EDGE_CLASS_ODOMETRY ? pgo::EdgeClass::kOdometry
                                                     : pgo::EdgeClass::kLoop});
  }
  return graph;
}

void PrintPgoSummary(const v1::OptimizePoseGraphResponse& result) {
  const v1::PoseGraphSummary& summary = result.summary();
  std::printf("%d nodes, %d edges, linear solver %s\n", result.num_nodes(), result.num_edges(),
              summary.linear_solver().c_str());
  if (result.has_loop_closures()) {
    const v1::LoopClosureReport& loops = result.loop_closures();
    std::printf(
        "loop closures: %d queries, %d proposed, %d accepted by the gate (%d temporal-neighbour "
        "places, %d indistinct)\n",
        loops.num_queries(), loops.num_proposed(), loops.num_accepted(),
        loops.num_temporal_rejected(), loops.num_indistinct_rejected());
  }
  std::printf("%5s %16s %16s %12s %10s %10s %4s %9s\n", "iter", "cost", "chi2", "step", "damping",
              "gain", "acc", "time_ms");
  for (const v1::PoseGraphIteration& it : summary.iterations()) {
    std::printf("%5d %16.6f %16.6f %12.4e %10.3e %10.3f %4s %9.2f\n", it.iteration(), it.cost(),
                it.chi2(), it.step_norm(), it.damping(), it.gain_ratio(),
                it.iteration() == 0 ? "-" : (it.step_accepted() ? "yes" : "no"),
                1e3 * it.time_s());
  }
  std::printf("initial chi2 %.6f, final chi2 %.6f (cost %.6f -> %.6f)\n", summary.initial_chi2(),
              summary.final_chi2(), summary.initial_cost(), summary.final_cost());
  std::printf("termination %s after %d iterations (%d accepted), %.3f s: %s\n",
              TerminationName(summary.termination()), summary.num_iterations(),
              summary.num_accepted_steps(), summary.total_time_s(), Shown(summary.message()).c_str());
  if (result.has_final_ate()) {
    std::printf(
        "ATE (rigid alignment) mean %.3f m -> %.3f m, rmse %.3f -> %.3f m, max %.3f m -> %.3f m\n",
        result.initial_ate().mean_m(), result.final_ate().mean_m(), result.initial_ate().rmse_m(),
        result.final_ate().rmse_m(), result.initial_ate().max_m(), result.final_ate().max_m());
  }
}

}  // namespace

absl::Status RunPgo(const GlobalOptions& global, const PgoOptions& options) {
  if (options.g2o_path.empty() == (options.session_id == 0)) {
    return absl::InvalidArgumentError("give exactly one of --g2o FILE and --session ID");
  }
  if (options.session_id != 0 && options.map_id == 0) {
    return absl::InvalidArgumentError("--session needs --map (a map built from that session)");
  }
  if (options.tum && options.out_path.empty()) {
    return absl::InvalidArgumentError("--tum needs --out FILE");
  }
  v1::OptimizePoseGraphRequest request;
  if (options.convention == "g2o") {
    request.set_convention(v1::RESIDUAL_CONVENTION_G2O);
  } else if (options.convention == "paper") {
    request.set_convention(v1::RESIDUAL_CONVENTION_PAPER);
  } else {
    return absl::InvalidArgumentError(
        absl::StrCat("unknown convention '", options.convention, "' (g2o or paper)"));
  }
  absl::StatusOr<v1::RobustKernelType> kernel = ParseKernel(options.kernel);
  if (!kernel.ok()) return kernel.status();
  v1::RobustKernel robust;
  robust.set_type(*kernel);
  if (options.kernel_delta >= 0.0) robust.set_delta(options.kernel_delta);
  *request.mutable_loop_kernel() = robust;
  if (!options.loop_kernel_only) *request.mutable_odometry_kernel() = robust;
  if (options.iterations >= 0) request.set_max_iterations(options.iterations);
  if (options.lambda >= 0.0) request.set_feature_weight(options.lambda);

  pgo::PoseGraph graph;
  if (!options.g2o_path.empty()) {
    absl::StatusOr<pgo::PoseGraph> read = io::ReadG2o(options.g2o_path);
    if (!read.ok()) return read.status();
    graph = *std::move(read);
    if (!graph.poses_initialized) {
      if (absl::Status chained = pgo::InitializeFromOdometry(&graph); !chained.ok()) {
        return chained;
      }
    }
    *request.mutable_graph() = PoseGraphToProto(graph);
  } else {
    v1::StoredSessionGraph* session = request.mutable_session();
    session->set_session_id(options.session_id);
    session->set_map_id(options.map_id);
    v1::LoopProposalParameters* loops = session->mutable_loop_proposals();
    loops->set_enabled(!options.no_loops);
    absl::StatusOr<v1::SearchMode> mode = ParseMode(options.mode);
    if (!mode.ok()) return mode.status();
    loops->set_mode(*mode);
    if (options.places_per_query > 0) loops->set_places_per_query(options.places_per_query);
    request.set_return_edges(!options.out_path.empty() && !options.tum);
  }

  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::StatusOr<v1::OptimizePoseGraphResponse> result = (*client)->OptimizePoseGraph(request);
  if (!result.ok()) return result.status();

  if (!options.out_path.empty()) {
    if (options.g2o_path.empty()) {
      graph = GraphFromResponse(*result);
    } else if (absl::Status applied = ApplyOptimizedPoses(*result, &graph); !applied.ok()) {
      return applied;
    }
    if (options.tum) {
      std::vector<Pose2> poses;
      for (const v1::Pose2& pose : result->poses()) {
        poses.push_back(Pose2{pose.x_m(), pose.y_m(), pose.theta_rad()});
      }
      if (absl::Status written = io::WriteTumTrajectory(options.out_path, {}, poses);
          !written.ok()) {
        return written;
      }
    } else if (absl::Status written = io::WriteG2o(options.out_path, graph); !written.ok()) {
      return written;
    }
  }
  if (global.json) {
    PrintJson(ToJson(*result));
    return absl::OkStatus();
  }
  PrintPgoSummary(*result);
  if (!options.out_path.empty()) {
    std::printf("wrote %s (%s)\n", options.out_path.c_str(), options.tum ? "TUM" : "g2o");
  }
  return absl::OkStatus();
}

// ---------------------------------------------------------------- localize

namespace {

// One replay of a session through a Localize stream.
struct LocalizeRun {
  std::string mode;
  std::vector<double> error_m;  // after each frame's observation
  std::vector<double> std_m;
  std::vector<double> effective_sample_size;
  std::vector<int> num_particles;
  std::vector<bool> converged;
  std::vector<v1::LocalizationState> state;
  std::vector<int> num_modes;
  double seconds = 0.0;  // wall time of the stream's messages
  int messages = 0;
  // Each observation's round trip (its update and answer), ascending.
  std::vector<double> observe_sorted_ms;
};

const char* LocalizationStateText(v1::LocalizationState state) {
  switch (state) {
    case v1::LOCALIZATION_STATE_LOCALIZED:
      return "localized";
    case v1::LOCALIZATION_STATE_AMBIGUOUS:
      return "ambiguous";
    case v1::LOCALIZATION_STATE_LOST:
      return "lost";
    default:
      return "?";
  }
}

// First step from which the error stays within `radius_m`; -1 when the
// last error is outside it.
int StepsToConverge(const std::vector<double>& error_m, double radius_m) {
  int step = static_cast<int>(error_m.size());
  while (step > 0 && error_m[step - 1] <= radius_m) --step;
  return step == static_cast<int>(error_m.size()) ? -1 : step;
}

absl::StatusOr<LocalizeRun> ReplaySession(Client& client, const LocalizeOptions& options,
                                          const std::string& mode, const Session& session,
                                          const std::vector<Pose2>& odometry, int first, int last) {
  v1::LocalizeStart start;
  start.set_map_id(options.map_id);
  start.set_mode(mode == "classical"    ? v1::LOCALIZATION_MODE_CLASSICAL
                 : mode == "route-grid" ? v1::LOCALIZATION_MODE_ROUTE_GRID
                                        : v1::LOCALIZATION_MODE_DIFFUSION);
  start.set_num_particles(options.particles);
  start.set_seed(options.seed);
  if (options.paper) start.set_profile(v1::FILTER_PROFILE_PAPER);
  if (options.shared_heading) start.set_estimate_heading(false);
  start.mutable_global()->set_heading_rad(session.poses[first].theta_rad);
  start.set_kld_adaptive(options.kld);
  if (options.kld) {
    start.set_min_particles(std::min(500, options.particles));
    start.set_max_particles(std::max(5000, options.particles));
  }
  if (options.alpha_slow.has_value()) start.set_alpha_slow(*options.alpha_slow);
  if (options.alpha_fast.has_value()) start.set_alpha_fast(*options.alpha_fast);
  LocalizeRun run;
  run.mode = mode;
  const auto began = std::chrono::steady_clock::now();
  absl::StatusOr<std::unique_ptr<LocalizeStream>> stream = client.OpenLocalizeStream(start);
  if (!stream.ok()) return stream.status();
  run.messages = 1;
  for (int i = first; i < last; ++i) {
    if (i > first) {
      absl::StatusOr<v1::LocalizeResponse> moved = (*stream)->Odometry(odometry[i], i);
      if (!moved.ok()) return moved.status();
      ++run.messages;
    }
    const auto sent = std::chrono::steady_clock::now();
    absl::StatusOr<v1::LocalizeResponse> seen =
        (*stream)->Observe(session.descriptors.row(i).transpose(), i);
    if (!seen.ok()) return seen.status();
    run.observe_sorted_ms.push_back(
        1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - sent).count());
    ++run.messages;
    const Pose2& truth = session.poses[i];
    run.error_m.push_back(
        std::hypot(seen->estimate().x_m() - truth.x_m, seen->estimate().y_m() - truth.y_m));
    run.std_m.push_back(seen->position_std_m());
    run.effective_sample_size.push_back(seen->effective_sample_size());
    run.num_particles.push_back(seen->num_particles());
    run.converged.push_back(seen->converged());
    run.state.push_back(seen->state());
    run.num_modes.push_back(seen->num_modes());
  }
  if (absl::Status finished = (*stream)->Finish(); !finished.ok()) return finished;
  run.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - began).count();
  std::sort(run.observe_sorted_ms.begin(), run.observe_sorted_ms.end());
  return run;
}

absl::Status WriteLocalizeSvg(const std::string& path, const std::string& title,
                              const std::vector<LocalizeRun>& runs, double radius_m) {
  constexpr double kMinError = 0.1;
  double max_error = 10.0 * radius_m;
  size_t steps = 1;
  for (const LocalizeRun& run : runs) {
    for (double e : run.error_m) max_error = std::max(max_error, e);
    steps = std::max(steps, run.error_m.size());
  }
  max_error = std::pow(10.0, std::ceil(std::log10(max_error)));
  io::SvgPlot plot(title, io::PlotAxis{0.0, static_cast<double>(steps - 1), false, "frame"},
                   io::PlotAxis{kMinError, max_error, true, "position error (m, log)"});
  plot.Add(io::PlotSeries{"#888888", 1.0, 1.0, {{0.0, radius_m}, {steps - 1.0, radius_m}},
                          absl::StrFormat("%.0f m", radius_m)});
  for (const LocalizeRun& run : runs) {
    const char* colour = run.mode == "classical"    ? "#1f77b4"
                         : run.mode == "route-grid" ? "#2ca02c"
                                                    : "#d62728";
    io::PlotSeries series{colour, 2.0, 1.0, {}, run.mode};
    for (size_t k = 0; k < run.error_m.size(); ++k) {
      series.points.emplace_back(static_cast<double>(k), std::max(kMinError, run.error_m[k]));
    }
    plot.Add(std::move(series));
  }
  return io::WriteFileBytesAtomic(path, plot.Render());
}

// FailedPrecondition naming the runs whose final error exceeds the radius.
absl::Status LocalizeVerdict(const std::vector<LocalizeRun>& runs, double radius_m) {
  std::string failed;
  for (const LocalizeRun& run : runs) {
    if (run.error_m.back() > radius_m) {
      absl::StrAppend(&failed, failed.empty() ? "" : ", ", run.mode, " ended ",
                      absl::StrFormat("%.1f", run.error_m.back()), " m off");
    }
  }
  if (failed.empty()) return absl::OkStatus();
  return absl::FailedPreconditionError(
      absl::StrCat("localization failed (radius ", radius_m, " m): ", failed));
}

}  // namespace

absl::Status RunLocalize(const GlobalOptions& global, const LocalizeOptions& options) {
  std::vector<std::string> modes;
  if (options.mode == "both") {
    modes = {"classical", "diffusion"};
  } else if (options.mode == "all") {
    modes = {"classical", "diffusion", "route-grid"};
  } else if (options.mode == "classical" || options.mode == "diffusion" ||
             options.mode == "route-grid") {
    modes = {options.mode};
  } else {
    return absl::InvalidArgumentError(absl::StrCat(
        "--mode must be classical, diffusion, route-grid, both or all, got \"", options.mode,
        "\""));
  }
  if (options.first_frame < 0 || options.max_frames < 0) {
    return absl::InvalidArgumentError("--first-frame and --max-frames must be >= 0");
  }
  if (!(options.radius_m > 0.0)) return absl::InvalidArgumentError("--radius-m must be > 0");
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::StatusOr<Session> session = (*client)->DownloadSession(options.session_id);
  if (!session.ok()) return session.status();
  const int num_frames = session->num_frames();
  const int first = options.first_frame;
  const int last =
      options.max_frames == 0 ? num_frames : std::min(num_frames, first + options.max_frames);
  if (first >= last) {
    return absl::InvalidArgumentError(absl::StrCat("--first-frame ", first, " leaves no frames of ",
                                                   num_frames));
  }
  // The session's own odometry when it has it, else increments between its poses.
  const bool own_odometry = !session->odometry.empty();
  std::vector<Pose2> odometry = session->odometry;
  if (!own_odometry) {
    odometry.assign(num_frames, Pose2{});
    for (int i = 1; i < num_frames; ++i) {
      odometry[i] = RelativePose(session->poses[i - 1], session->poses[i]);
    }
  }
  if (!global.json) {
    std::printf("localize: map %lld, session %lld \"%s\", frames %d..%d, %d particles, seed %llu\n",
                static_cast<long long>(options.map_id), static_cast<long long>(options.session_id),
                session->name.c_str(), first, last - 1, options.particles,
                static_cast<unsigned long long>(options.seed));
    std::printf("  odometry: %s; %s\n",
                own_odometry ? "the session's own" : "increments of its poses (it has none)",
                options.paper ? "the paper's MCL (shared heading from the first pose)"
                : options.shared_heading
                    ? "calibrated, shared heading from the first pose, then odometry"
                    : "calibrated, route-aware, heading estimated per particle");
  }
  std::vector<LocalizeRun> runs;
  for (const std::string& mode : modes) {
    absl::StatusOr<LocalizeRun> run =
        ReplaySession(**client, options, mode, *session, odometry, first, last);
    if (!run.ok()) return run.status();
    runs.push_back(*std::move(run));
  }
  if (!options.svg_path.empty()) {
    const std::string title = absl::StrFormat("MCL replay: map %d, session %d (%s)", options.map_id,
                                              options.session_id, session->name);
    if (absl::Status written = WriteLocalizeSvg(options.svg_path, title, runs, options.radius_m);
        !written.ok()) {
      return written;
    }
  }
  if (global.json) {
    nlohmann::json out = {{"map_id", options.map_id},
                          {"session_id", options.session_id},
                          {"first_frame", first},
                          {"radius_m", options.radius_m},
                          {"runs", nlohmann::json::array()}};
    for (const LocalizeRun& run : runs) {
      const int converge = StepsToConverge(run.error_m, options.radius_m);
      int false_converged = 0;
      for (size_t k = 0; k < run.error_m.size(); ++k) {
        false_converged += run.converged[k] && run.error_m[k] > options.radius_m ? 1 : 0;
      }
      out["runs"].push_back(
          {{"mode", run.mode},
           {"error_m", run.error_m},
           {"std_m", run.std_m},
           {"num_particles", run.num_particles},
           {"converged", run.converged},
           {"steps_to_converge", converge},
           {"final_error_m", run.error_m.back()},
           {"final_state", LocalizationStateText(run.state.back())},
           {"false_converged_steps", false_converged},
           {"success", run.error_m.back() <= options.radius_m},
           {"seconds", run.seconds},
           {"messages", run.messages},
           {"observe_round_trip_ms_p50", Percentile(run.observe_sorted_ms, 0.5)},
           {"observe_round_trip_ms_p95", Percentile(run.observe_sorted_ms, 0.95)}});
    }
    PrintJson(out);
    return LocalizeVerdict(runs, options.radius_m);
  }
  const int steps = last - first;
  const int every = options.print_every > 0 ? options.print_every : std::max(1, steps / 20);
  std::printf("\n%6s", "frame");
  for (const LocalizeRun& run : runs) {
    std::printf(" | %10s %8s %7s %6s %9s", run.mode.c_str(), "std_m", "N_eff", "N", "state");
  }
  std::printf("\n");
  for (int k = 0; k < steps; ++k) {
    if (k % every != 0 && k != steps - 1) continue;
    std::printf("%6d", first + k);
    for (const LocalizeRun& run : runs) {
      std::printf(" | %9.1fm %8.1f %7.0f %6d %9s", run.error_m[k], run.std_m[k],
                  run.effective_sample_size[k], run.num_particles[k],
                  LocalizationStateText(run.state[k]));
    }
    std::printf("\n");
  }
  std::printf("\n%-10s %18s %14s %13s %8s %11s %16s %14s %20s\n", "mode", "steps to converge",
              "final error", "mean error", "success", "final state", "false converged",
              "per message", "observe p50 / p95");
  for (const LocalizeRun& run : runs) {
    const int converge = StepsToConverge(run.error_m, options.radius_m);
    double mean = 0.0;
    int false_converged = 0;
    for (size_t k = 0; k < run.error_m.size(); ++k) {
      mean += run.error_m[k];
      false_converged += run.converged[k] && run.error_m[k] > options.radius_m ? 1 : 0;
    }
    mean /= static_cast<double>(run.error_m.size());
    std::printf("%-10s %18s %12.1f m %11.1f m %8s %11s %10d steps %11.3f ms %8.3f / %.3f ms\n",
                run.mode.c_str(), converge < 0 ? "never" : absl::StrCat(converge).c_str(),
                run.error_m.back(), mean, run.error_m.back() <= options.radius_m ? "yes" : "no",
                LocalizationStateText(run.state.back()), false_converged,
                1e3 * run.seconds / std::max(1, run.messages),
                Percentile(run.observe_sorted_ms, 0.5), Percentile(run.observe_sorted_ms, 0.95));
  }
  std::printf(
      "(steps to converge: the error stays within %.0f m from that step on; success: the "
      "final error within it; final state: what the filter says of itself; false "
      "converged: steps it said localized while more than %.0f m off; per message: the "
      "stream's wall time over its messages; observe: the round trip of one observation, "
      "its update and its answer)\n",
      options.radius_m, options.radius_m);
  if (!options.svg_path.empty()) std::printf("error vs frame -> %s\n", options.svg_path.c_str());
  return LocalizeVerdict(runs, options.radius_m);
}

absl::Status RunBackup(const GlobalOptions& global, const std::string& out_path) {
  absl::StatusOr<std::unique_ptr<Client>> client = ConnectTo(global);
  if (!client.ok()) return client.status();
  absl::StatusOr<BackupResult> backup = (*client)->Backup(out_path);
  if (!backup.ok()) return backup.status();
  if (global.json) {
    PrintJson({{"path", out_path},
               {"bytes", backup->bytes},
               {"sha256", backup->sha256_hex},
               {"schema_version", backup->schema_version}});
    return absl::OkStatus();
  }
  std::printf("backup -> %s: %lld bytes, schema %d, sha256 %s (checked)\n", out_path.c_str(),
              static_cast<long long>(backup->bytes), backup->schema_version,
              backup->sha256_hex.c_str());
  std::printf("restore with: flatvpr-server --restore %s --db NEW.db\n", out_path.c_str());
  return absl::OkStatus();
}

}  // namespace flatvpr::client::cli
