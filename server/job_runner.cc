#include "server/job_runner.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <exception>
#include <optional>
#include <utility>

#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/learn/adapter_codec.h"
#include "core/map/anchor_selection.h"
#include "core/map/anchors.h"
#include "core/map/coded_map.h"
#include "core/map/map_codec.h"
#include "core/map/product_quantizer.h"
#include "core/map/route.h"
#include "core/map/sparse_map.h"
#include "core/mcl/observation_likelihood.h"
#include "core/mcl/route_observation_model.h"
#include "server/localization_convert.h"
#include "server/stored_json.h"

namespace flatvpr::server {
namespace {

using Clock = std::chrono::steady_clock;

int64_t NowUnixMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string ProgressJson(ServerState* state, storage::JobId job_id) {
  v1::JobProgress proto;
  if (auto progress = state->tracker.Get(job_id.value)) JobProgressToProto(*progress, &proto);
  return ToStoredJson(proto);
}

// Reports a job's stages and epochs to the tracker and (throttled) to storage.
class JobReporter {
 public:
  JobReporter(ServerState* state, storage::JobId job_id)
      : state_(state), job_id_(job_id), start_(Clock::now()) {}

  void Stage(const std::string& stage) {
    Update([&](JobProgress* p) {
      p->state = JobState::kRunning;
      p->phase = stage;
    });
    Persist(/*force=*/true);
  }

  void Epoch(const learn::EpochStats& stats) {
    Update([&](JobProgress* p) {
      p->epoch = stats.epoch;
      p->epochs = stats.epochs;
      p->losses = stats.losses;
      // Remaining epochs at the mean pace so far (training dominates a job).
      p->eta_s = stats.epoch > 0 ? stats.elapsed_s / stats.epoch * (stats.epochs - stats.epoch)
                                 : -1.0;
    });
    Persist(/*force=*/false);
  }

  void SetAdapter(storage::AdapterId adapter_id) {
    Update([&](JobProgress* p) { p->adapter_id = adapter_id.value; });
  }

  // The map reserved for this job: marked failed when the job ends without
  // succeeding.
  void SetReservedMap(storage::MapId map_id) { reserved_map_ = map_id; }

  // Records the final state in storage first (durable), then in the tracker.
  void Finish(JobState final_state, const absl::Status& error,
              std::optional<storage::AdapterId> adapter_id, std::optional<storage::MapId> map_id) {
    // First, so that whoever sees the final state (WatchJob, GetJob) sees it counted.
    if (std::optional<JobProgress> progress = state_->tracker.Get(job_id_.value)) {
      state_->metrics.RecordJob(progress->kind, JobStateName(final_state),
                                std::chrono::duration<double>(Clock::now() - start_).count());
    }
    Update([&](JobProgress* p) {
      p->phase = final_state == JobState::kSucceeded ? "done" : JobStateName(final_state);
      p->eta_s = 0.0;
      p->status_code = final_state == JobState::kFailed ? static_cast<int>(error.code()) : 0;
      p->message = std::string(error.message());
    });
    storage::JobUpdate update;
    update.state = final_state;
    update.adapter_id = adapter_id;
    update.map_id = map_id;
    update.message = std::string(error.message());
    update.progress_json = ProgressJson(state_, job_id_);
    // A final state that cannot be written now (a full disk) is retried
    // until it is (deferred_writes.h); readers see it from the tracker.
    storage::Repository* repository = state_->repository.get();
    const storage::JobId job_id = job_id_;
    const absl::Status stored = repository->UpdateJob(job_id, update);
    if (!stored.ok()) {
      spdlog::error("job {}: cannot record its final state: {}", job_id.value, stored.ToString());
      if (!absl::IsNotFound(stored) && !absl::IsFailedPrecondition(stored)) {
        state_->deferred.Add(absl::StrCat("job ", job_id.value, "'s final state"),
                             [repository, job_id, update] {
                               return repository->UpdateJob(job_id, update);
                             });
      }
    }
    if (final_state != JobState::kSucceeded && reserved_map_.has_value()) {
      const storage::MapId map_id = *reserved_map_;
      const std::string reason = absl::StrCat("build job ", job_id.value, " ",
                                              JobStateName(final_state), ": ", error.message());
      const absl::Status failed = repository->FailMap(map_id, reason);
      if (!failed.ok()) {
        spdlog::error("job {}: cannot mark map {} failed: {}", job_id.value, map_id.value,
                      failed.ToString());
        if (!absl::IsNotFound(failed) && !absl::IsFailedPrecondition(failed)) {
          state_->deferred.Add(absl::StrCat("map ", map_id.value, "'s failed state"),
                               [repository, map_id, reason] {
                                 return repository->FailMap(map_id, reason);
                               });
        }
      }
    }
    state_->tracker.Update(job_id_.value, [&](JobProgress* p) {
      p->state = final_state;
      if (adapter_id) p->adapter_id = adapter_id->value;
      if (map_id) p->map_id = map_id->value;
      p->finished_unix_ms = NowUnixMs();
    });
    spdlog::info("job {} {}{}{}", job_id_.value, JobStateName(final_state),
                 error.ok() ? "" : ": ", std::string(error.message()));
  }

 private:
  void Update(const std::function<void(JobProgress*)>& update) {
    const double elapsed = std::chrono::duration<double>(Clock::now() - start_).count();
    state_->tracker.Update(job_id_.value, [&](JobProgress* p) {
      p->elapsed_s = elapsed;
      update(p);
    });
  }

  void Persist(bool force) {
    const auto now = Clock::now();
    if (!force && now - last_persist_ < std::chrono::seconds(1)) return;
    last_persist_ = now;
    auto progress = state_->tracker.Get(job_id_.value);
    if (!progress) return;
    storage::JobUpdate update;
    update.state = storage::JobState::kRunning;
    update.progress_json = ProgressJson(state_, job_id_);
    if (progress->adapter_id > 0) update.adapter_id = storage::AdapterId{progress->adapter_id};
    const absl::Status stored = state_->repository->UpdateJob(job_id_, update);
    if (!stored.ok()) spdlog::warn("job {}: progress not stored: {}", job_id_.value, stored.ToString());
  }

  ServerState* state_;
  storage::JobId job_id_;
  Clock::time_point start_;
  Clock::time_point last_persist_{};
  std::optional<storage::MapId> reserved_map_;
};

// A stopped job: cancelled by a client, or interrupted by shutdown (failed).
void FinishStopped(ServerState* state, JobReporter* reporter) {
  if (state->shutting_down.load()) {
    reporter->Finish(JobState::kFailed, absl::UnavailableError("interrupted by server shutdown"),
                     std::nullopt, std::nullopt);
  } else {
    reporter->Finish(JobState::kCancelled, absl::CancelledError("cancelled by request"),
                     std::nullopt, std::nullopt);
  }
}

absl::StatusOr<learn::TrainingSession> ToTrainingSession(const Session& session,
                                                         double anchor_spacing_m) {
  learn::TrainingSession training;
  training.descriptors = session.descriptors;
  training.arc_length_m = map::ArcLengths(session.poses);
  training.poses = session.poses;
  FLATVPR_ASSIGN_OR_RETURN(training.anchor_indices,
                           map::SelectUniformAnchors(training.arc_length_m, anchor_spacing_m));
  return training;
}

// Trains and stores an adapter; nullopt when cancelled (nothing stored).
absl::StatusOr<storage::AdapterId> StoreAdapter(
    ServerState* state, storage::JobId job_id, const std::vector<storage::SessionId>& ids,
    const std::vector<Session>& sessions, const TrainingPlan& plan,
    const learn::AdapterConfig& config, const std::string& name, const learn::Adapter& adapter,
    const v1::TrainingMetrics& metrics, JobReporter* reporter);

// The metric of a map built from `session`: the one asked for, else cosine
// when the session's descriptors are unit-norm (map/metric.h), else L2.
map::Metric MapMetric(std::optional<map::Metric> asked, const Session& session) {
  return asked.value_or(map::RowsAreUnitNorm(session.descriptors) ? map::Metric::kCosine
                                                                  : map::Metric::kL2);
}

// Runs the EM loop on `session` from a fresh adapter of `plan` and stores
// the adapter it ships; nullopt when cancelled. The summary goes to `em_out`.
// `traversals` holds the map's session first, then the other traversals.
absl::StatusOr<std::optional<std::pair<storage::AdapterId, std::vector<int>>>> RunEmAndStore(
    ServerState* state, storage::JobId job_id, const std::vector<storage::SessionId>& ids,
    const std::vector<Session>& traversals, const TrainingPlan& plan, em::EmOptions options,
    std::optional<map::Metric> job_metric, const std::string& name, const std::atomic<bool>& cancel, JobReporter* reporter,
    em::EmSummary* em_out) {
  learn::AdapterConfig config = plan.adapter;
  config.descriptor_dim = traversals.front().descriptor_dim();
  FLATVPR_RETURN_IF_ERROR(config.Validate());
  options.initial_training = plan.trainer;
  options.validation_metric = MapMetric(job_metric, traversals.front());
  reporter->Stage("em");
  em::EmCallbacks callbacks;
  callbacks.on_epoch = [reporter](int, const learn::EpochStats& s) { reporter->Epoch(s); };
  FLATVPR_ASSIGN_OR_RETURN(
      em::EmResult result,
      em::RunEm(traversals, options, learn::Adapter::Initialize(config, plan.trainer.seed),
                callbacks, &cancel));
  if (result.summary.termination == em::EmTermination::kCancelled || cancel.load()) {
    return std::optional<std::pair<storage::AdapterId, std::vector<int>>>();
  }
  *em_out = result.summary;
  v1::TrainingMetrics metrics;  // the EM table is stored with the map
  FLATVPR_ASSIGN_OR_RETURN(storage::AdapterId adapter_id,
                           StoreAdapter(state, job_id, ids, traversals, plan, config, name,
                                        result.adapter, metrics, reporter));
  return std::optional<std::pair<storage::AdapterId, std::vector<int>>>(
      std::make_pair(adapter_id, std::move(result.anchors)));
}

absl::StatusOr<std::optional<storage::AdapterId>> TrainAndStore(
    ServerState* state, storage::JobId job_id, const std::vector<storage::SessionId>& ids,
    const std::vector<Session>& sessions, const TrainingPlan& plan, const std::string& name,
    const std::atomic<bool>& cancel, JobReporter* reporter) {
    std::vector<learn::TrainingSession> training;
  for (const Session& session : sessions) {
    FLATVPR_ASSIGN_OR_RETURN(learn::TrainingSession t,
                             ToTrainingSession(session, plan.anchor_spacing_m));
    training.push_back(std::move(t));
  }
  learn::AdapterConfig config = plan.adapter;
  config.descriptor_dim = sessions.front().descriptor_dim();
  FLATVPR_RETURN_IF_ERROR(config.Validate());
  learn::Adapter adapter = learn::Adapter::Initialize(config, plan.trainer.seed);
  reporter->Stage("training");
  FLATVPR_ASSIGN_OR_RETURN(
      learn::TrainingSummary summary,
      learn::TrainAdapter(training, plan.trainer, &adapter,
                          [&](const learn::EpochStats& s) { reporter->Epoch(s); }, &cancel));
  if (summary.termination == learn::TrainingTermination::kCancelled || cancel.load()) {
    return std::optional<storage::AdapterId>();
  }
  v1::TrainingMetrics metrics;
  TrainingSummaryToProto(summary, &metrics);
  FLATVPR_ASSIGN_OR_RETURN(storage::AdapterId adapter_id,
                           StoreAdapter(state, job_id, ids, sessions, plan, config, name, adapter,
                                        metrics, reporter));
  return std::optional<storage::AdapterId>(adapter_id);
}

// Stores a trained (or, for an EM build that fell back, the identity) adapter.
absl::StatusOr<storage::AdapterId> StoreAdapter(
    ServerState* state, storage::JobId job_id, const std::vector<storage::SessionId>& ids,
    const std::vector<Session>& sessions, const TrainingPlan& plan,
    const learn::AdapterConfig& config, const std::string& name, const learn::Adapter& adapter,
    const v1::TrainingMetrics& metrics, JobReporter* reporter) {
  reporter->Stage("saving");
  TrainingPlan used = plan;
  used.adapter = config;
  v1::TrainingParameters parameters;
  TrainingSetupToProto(used, &parameters);
  storage::AdapterMetadata meta;
  meta.name = name.empty() ? "adapter" : name;
  meta.config_json = ToStoredJson(parameters);
  meta.training_session_ids = ids;
  meta.metrics_json = ToStoredJson(metrics);
  nlohmann::json build = {{"job_id", job_id.value}};
  for (const Session& s : sessions) build["training_sessions"].push_back(s.name);
  build["parameters"] = nlohmann::json::parse(meta.config_json, nullptr, false);
  const std::string bytes = learn::EncodeAdapter(adapter, {build.dump(), plan.weight_storage});
  FLATVPR_ASSIGN_OR_RETURN(storage::AdapterId adapter_id,
                           state->repository->CreateAdapter(meta, bytes));
  reporter->SetAdapter(adapter_id);
  return adapter_id;
}

// RMS over the source frames of ‖ẑ(s_i) − z_i‖.
double ReconstructionRmse(const map::SparseMap& sparse, const std::vector<double>& arc_length_m,
                          const DescriptorMatrix& adapted) {
  const DescriptorMatrix reconstructed = sparse.ReconstructAt(arc_length_m);
  const double sum_sq = (reconstructed - adapted).cast<double>().squaredNorm();
  return adapted.rows() > 0 ? std::sqrt(sum_sq / static_cast<double>(adapted.rows())) : 0.0;
}

}  // namespace

namespace {

// The trainer may list at most this many positive pairs: ~16 bytes each
// (both directions, in a per-frame list and in the flat index).
int64_t MaxPositivePairs(const ServerState& state) {
  return std::max<int64_t>(1, state.config.limits.max_job_memory_bytes / 16);
}

// Building the map itself: the session's adapted descriptors, their
// reconstruction and the forward pass's N × H activations.
MemoryEstimate EstimateBuildMemory(int64_t num_frames, int descriptor_dim, int hidden_dim) {
  MemoryEstimate estimate;
  const double n = static_cast<double>(std::max<int64_t>(num_frames, 1));
  estimate.Add(absl::StrCat(num_frames, " frames of descriptor_dim ", descriptor_dim,
                            " through an adapter of hidden_dim ", hidden_dim, " (the map build)"),
               n * (4.0 * descriptor_dim + 6.0 * hidden_dim) * sizeof(float));
  return estimate;
}

}  // namespace

absl::Status CheckTrainAdapterMemory(const ServerState& state, int64_t num_frames,
                                     TrainAdapterJob* job) {
  job->plan.trainer.max_positive_pairs = MaxPositivePairs(state);
  return learn::EstimateTrainingMemory(job->plan.adapter, job->plan.trainer, num_frames)
      .CheckWithin(state.config.limits.max_job_memory_bytes, "this training",
                   "max_job_memory_bytes");
}

absl::Status CheckBuildMapMemory(const ServerState& state, int64_t num_frames,
                                 int descriptor_dim, int adapter_hidden_dim, BuildMapJob* job) {
  MemoryEstimate estimate;
  int hidden_dim = adapter_hidden_dim;
  if (job->train.has_value()) {
    job->train->trainer.max_positive_pairs = MaxPositivePairs(state);
    learn::AdapterConfig config = job->train->adapter;
    config.descriptor_dim = descriptor_dim;
    hidden_dim = config.hidden_dim;
    if (job->em.has_value()) {
      em::EmOptions options = *job->em;
      options.initial_training = job->train->trainer;
      estimate = em::EstimateEmMemory(config, options, num_frames);
    } else {
      estimate = learn::EstimateTrainingMemory(config, job->train->trainer, num_frames);
    }
  }
  estimate.Append(EstimateBuildMemory(num_frames, descriptor_dim, hidden_dim));
  return estimate.CheckWithin(state.config.limits.max_job_memory_bytes, "this map build",
                              "max_job_memory_bytes");
}

void JobProgressToProto(const JobProgress& p, v1::JobProgress* out) {
  out->set_job_id(p.job_id);
  out->set_kind(p.kind == "train_adapter" ? v1::JOB_KIND_TRAIN_ADAPTER : v1::JOB_KIND_BUILD_MAP);
  switch (p.state) {
    case JobState::kQueued:
      out->set_state(v1::JOB_STATE_QUEUED);
      break;
    case JobState::kRunning:
      out->set_state(v1::JOB_STATE_RUNNING);
      break;
    case JobState::kSucceeded:
      out->set_state(v1::JOB_STATE_SUCCEEDED);
      break;
    case JobState::kFailed:
      out->set_state(v1::JOB_STATE_FAILED);
      break;
    case JobState::kCancelled:
      out->set_state(v1::JOB_STATE_CANCELLED);
      break;
  }
  out->set_stage(p.phase);
  out->set_epoch(p.epoch);
  out->set_epochs(p.epochs);
  LossTermsToProto(p.losses, out->mutable_losses());
  out->set_elapsed_s(p.elapsed_s);
  out->set_eta_s(p.eta_s);
  out->set_message(p.message);
  if (p.state == JobState::kSucceeded) {
    out->set_result_id(p.kind == "train_adapter" ? p.adapter_id : p.map_id);
  }
  out->set_adapter_id(p.adapter_id);
  out->set_status_code(p.status_code);
  out->set_created_unix_ms(p.created_unix_ms);
  out->set_finished_unix_ms(p.finished_unix_ms);
}

absl::StatusOr<storage::JobId> SubmitJob(
    ServerState* state, const std::string& kind, const google::protobuf::Message& params,
    std::function<void(storage::JobId, const std::atomic<bool>&)> run, int* queue_position) {
  FLATVPR_ASSIGN_OR_RETURN(storage::JobId job_id,
                           state->repository->CreateJob(kind, ToStoredJson(params)));
  FLATVPR_RETURN_IF_ERROR(
      SubmitStoredJob(state, kind, job_id, std::nullopt, std::move(run), queue_position));
  return job_id;
}

absl::Status SubmitStoredJob(ServerState* state, const std::string& kind, storage::JobId job_id,
                             std::optional<storage::MapId> reserved_map,
                             std::function<void(storage::JobId, const std::atomic<bool>&)> run,
                             int* queue_position) {
  state->tracker.Add(job_id.value, kind);
  state->tracker.Update(job_id.value, [&](JobProgress* p) {
    p->phase = "queued";
    p->eta_s = -1.0;
    p->created_unix_ms = NowUnixMs();
    if (reserved_map.has_value()) p->map_id = reserved_map->value;
  });
  absl::Status submitted = state->jobs.Submit(
      job_id.value,
      [state, job_id, reserved_map, run = std::move(run)](const std::atomic<bool>& cancel) {
        // An exception (std::bad_alloc on a size no estimate foresaw, a bug)
        // fails this job only: the server keeps serving.
        std::string what;
        try {
          run(job_id, cancel);
          return;
        } catch (const std::exception& error) {
          what = error.what();
        } catch (...) {
          what = "an unknown exception";
        }
        spdlog::error("job {} failed with an exception: {}", job_id.value, what);
        JobReporter reporter(state, job_id);
        if (reserved_map.has_value()) reporter.SetReservedMap(*reserved_map);
        reporter.Finish(JobState::kFailed,
                        absl::InternalError(absl::StrCat("the job failed on the server (", what,
                                                         "); see the server log")),
                        std::nullopt, std::nullopt);
      },
      queue_position);
  if (!submitted.ok()) {
    storage::JobUpdate update;
    update.state = storage::JobState::kFailed;
    update.message = std::string(submitted.message());
    (void)state->repository->UpdateJob(job_id, update);
    if (reserved_map.has_value()) {
      (void)state->repository->FailMap(*reserved_map, std::string(submitted.message()));
    }
    state->tracker.Remove(job_id.value);
    return submitted;
  }
  return absl::OkStatus();
}

void RecordCancelledBeforeStart(ServerState* state, storage::JobId job_id) {
  JobReporter reporter(state, job_id);
  absl::StatusOr<storage::JobRecord> record = state->repository->GetJob(job_id);
  if (record.ok() && record->map_id.has_value()) reporter.SetReservedMap(*record->map_id);
  reporter.Finish(JobState::kCancelled, absl::CancelledError("cancelled before it started"),
                  std::nullopt, std::nullopt);
}

void RunTrainAdapterJob(ServerState* state, storage::JobId job_id, const TrainAdapterJob& job,
                        const std::atomic<bool>& cancel) {
  JobReporter reporter(state, job_id);
  if (cancel.load()) return FinishStopped(state, &reporter);
  reporter.Stage("loading");
  std::vector<Session> sessions;
  for (storage::SessionId id : job.session_ids) {
    absl::StatusOr<Session> session = state->repository->LoadSession(id);
    if (!session.ok()) {
      return reporter.Finish(JobState::kFailed, session.status(), std::nullopt, std::nullopt);
    }
    sessions.push_back(*std::move(session));
  }
  auto trained = TrainAndStore(state, job_id, job.session_ids, sessions, job.plan, job.name,
                               cancel, &reporter);
  if (!trained.ok()) {
    return reporter.Finish(JobState::kFailed, trained.status(), std::nullopt, std::nullopt);
  }
  if (!trained->has_value()) return FinishStopped(state, &reporter);
  reporter.Finish(JobState::kSucceeded, absl::OkStatus(), **trained, std::nullopt);
}

namespace {

// A coded map's knots over `polyline` from the session's adapted frames,
// and their codebook: trained on knots.codebook_session_ids, else on the
// adapter's training sessions (the frontier's protocol: the training
// session), else — an identity adapter, or sessions deleted since — on the
// session itself; with the trainer's default seed.
// The observation calibration Localize uses by default (MapParameters.
// localization), from the adapted frames of the traversals `traversal_ids`
// and, `with_source` or when they give none (too few frames on the route),
// of the source session; with the other sessions it was measured on and
// whether the source session was one. nullopt, with a warning, when it
// cannot be measured (the map is still built; Localize then uses
// uncalibrated defaults).
struct MapCalibration {
  mcl::ObservationCalibration calibration;
  std::vector<int64_t> other_session_ids;
  bool used_source = false;
};
std::optional<MapCalibration> CalibrateMap(ServerState* state, storage::JobId job_id,
                                           const map::SparseMap& map,
                                           const learn::Adapter& adapter, const Session& session,
                                           const DescriptorMatrix& adapted,
                                           const std::vector<storage::SessionId>& traversal_ids,
                                           bool with_source) {
  absl::StatusOr<mcl::RouteObservationModel> model = mcl::RouteObservationModel::Create(map);
  if (!model.ok()) {
    spdlog::warn("job {}: no localization calibration: {}", job_id.value, model.status().ToString());
    return std::nullopt;
  }
  std::vector<Session> others;
  std::vector<DescriptorMatrix> others_adapted;
  MapCalibration out;
  for (const storage::SessionId id : traversal_ids) {
    absl::StatusOr<Session> other = state->repository->LoadSession(id);
    if (!other.ok()) {
      spdlog::warn("job {}: calibration session {} not loaded: {}", job_id.value, id.value,
                   other.status().ToString());
      continue;
    }
    others_adapted.push_back(adapter.Forward(other->descriptors));
    others.push_back(*std::move(other));
    out.other_session_ids.push_back(id.value);
  }
  if (!others.empty()) {
    std::vector<mcl::CalibrationTraversal> traversals;
    if (with_source) traversals.push_back({&session.poses, &adapted});
    for (size_t k = 0; k < others.size(); ++k) {
      traversals.push_back({&others[k].poses, &others_adapted[k]});
    }
    absl::StatusOr<mcl::ObservationCalibration> calibration =
        mcl::CalibrateObservations(*model, traversals);
    if (calibration.ok()) {
      out.calibration = *calibration;
      out.used_source = with_source;
      return out;
    }
    spdlog::warn("job {}: calibration on the other traversals failed ({}); using the source "
                 "session",
                 job_id.value, calibration.status().ToString());
  }
  absl::StatusOr<mcl::ObservationCalibration> calibration =
      mcl::CalibrateObservations(*model, {{&session.poses, &adapted}});
  if (!calibration.ok()) {
    spdlog::warn("job {}: no localization calibration: {}", job_id.value,
                 calibration.status().ToString());
    return std::nullopt;
  }
  out.calibration = *calibration;
  out.other_session_ids.clear();
  out.used_source = true;
  return out;
}

absl::StatusOr<map::CodedSection> CodeKnots(ServerState* state, storage::AdapterId adapter_id,
                                            const learn::Adapter& adapter,
                                            const MapBuildSetup::Knots& knots,
                                            const Session& session, const DescriptorMatrix& adapted,
                                            const std::vector<double>& arc_length_m,
                                            const map::Route& polyline, FloatStorage storage) {
  if (session.descriptor_dim() % knots.code_bytes != 0 ||
      knots.code_bytes > session.descriptor_dim()) {
    return absl::InvalidArgumentError(
        absl::StrCat("knots.code_bytes ", knots.code_bytes, " must divide D = ",
                     session.descriptor_dim()));
  }
  std::vector<storage::SessionId> ids;
  for (const int64_t id : knots.codebook_session_ids) ids.push_back(storage::SessionId{id});
  if (ids.empty()) {
    FLATVPR_ASSIGN_OR_RETURN(storage::AdapterInfo info,
                             state->repository->GetAdapter(adapter_id));
    ids = info.training_session_ids;
  }
  std::vector<DescriptorMatrix> frames;
  std::vector<std::vector<double>> arcs;
  for (const storage::SessionId id : ids) {
    absl::StatusOr<Session> training = state->repository->LoadSession(id);
    if (absl::IsNotFound(training.status()) && knots.codebook_session_ids.empty()) {
      continue;  // an adapter's training session deleted since
    }
    if (!training.ok()) return training.status();
    frames.push_back(adapter.Forward(training->descriptors));
    arcs.push_back(map::ArcLengths(training->poses));
  }
  std::vector<map::KnotTrainingSession> sources;
  for (size_t i = 0; i < frames.size(); ++i) sources.push_back({&frames[i], &arcs[i], nullptr});
  if (sources.empty()) sources.push_back({&adapted, &arc_length_m, nullptr});
  map::ProductQuantizerOptions options;
  options.num_subspaces = knots.code_bytes;
  options.seed = learn::TrainerOptions{}.seed;
  FLATVPR_ASSIGN_OR_RETURN(map::ProductQuantizer codebook,
                           map::TrainKnotCodebook(sources, knots.spacing_m, options));
  if (storage == FloatStorage::kFloat16) {
    // The codes are chosen against the codebook as the file stores it.
    std::vector<float> rounded = codebook.centroid_values();
    for (float& v : rounded) v = RoundTripFloat16(v);
    FLATVPR_ASSIGN_OR_RETURN(codebook, map::ProductQuantizer::FromCentroids(
                                           codebook.dim(), codebook.num_subspaces(),
                                           codebook.num_centroids(), std::move(rounded)));
  }
  FLATVPR_ASSIGN_OR_RETURN(std::vector<double> knot_m,
                           map::KnotArcLengths(polyline.start_arc_length_m(),
                                               polyline.end_arc_length_m(), knots.spacing_m));
  FLATVPR_ASSIGN_OR_RETURN(DescriptorMatrix values,
                           map::KnotResiduals(adapted, arc_length_m, knot_m, nullptr));
  FLATVPR_ASSIGN_OR_RETURN(map::CodedKnots coded,
                           map::EncodeKnots(values, knots.spacing_m, codebook));
  return map::CodedSection{std::move(coded), std::move(codebook)};
}

}  // namespace

void RunBuildMapJob(ServerState* state, storage::JobId job_id, const BuildMapJob& job,
                    const std::atomic<bool>& cancel) {
  JobReporter reporter(state, job_id);
  reporter.SetReservedMap(job.map_id);
  if (cancel.load()) return FinishStopped(state, &reporter);
  auto fail = [&](const absl::Status& status, std::optional<storage::AdapterId> adapter) {
    reporter.Finish(JobState::kFailed, status, adapter, std::nullopt);
  };
  reporter.Stage("loading");
  absl::StatusOr<Session> session = state->repository->LoadSession(job.session_id);
  if (!session.ok()) return fail(session.status(), std::nullopt);

  // The adapter: stored, or trained on this session first (by the EM loop,
  // which also chooses the anchors, when asked for).
  storage::AdapterId adapter_id;
  std::optional<em::EmSummary> em_summary;
  std::optional<std::vector<int>> em_anchors;
  if (job.adapter_id.has_value()) {
    adapter_id = *job.adapter_id;
  } else if (job.identity_adapter) {
    learn::AdapterConfig config;
    config.descriptor_dim = session->descriptor_dim();
    TrainingPlan plan;
    plan.trainer.epochs = 0;
    auto stored = StoreAdapter(state, job_id, {}, {}, plan, config,
                               absl::StrCat(job.name.empty() ? session->name : job.name,
                                            " identity adapter"),
                               learn::Adapter::Identity(session->descriptor_dim()),
                               v1::TrainingMetrics(), &reporter);
    if (!stored.ok()) return fail(stored.status(), std::nullopt);
    adapter_id = *stored;
  } else if (job.em.has_value()) {
    em::EmSummary summary;
    std::vector<storage::SessionId> ids = {job.session_id};
    std::vector<Session> traversals = {*session};
    for (storage::SessionId id : job.traversal_session_ids) {
      absl::StatusOr<Session> other = state->repository->LoadSession(id);
      if (!other.ok()) return fail(other.status(), std::nullopt);
      ids.push_back(id);
      traversals.push_back(*std::move(other));
    }
    auto built = RunEmAndStore(
        state, job_id, ids, traversals, job.train.value_or(TrainingPlan{}), *job.em,
        job.metric, absl::StrCat(job.name.empty() ? session->name : job.name, " adapter (EM)"), cancel,
        &reporter, &summary);
    if (!built.ok()) return fail(built.status(), std::nullopt);
    if (!built->has_value()) return FinishStopped(state, &reporter);
    adapter_id = (*built)->first;
    em_anchors = std::move((*built)->second);
    em_summary = std::move(summary);
  } else {
    auto trained = TrainAndStore(state, job_id, {job.session_id}, {*session},
                                 job.train.value_or(TrainingPlan{}),
                                 absl::StrCat(job.name.empty() ? session->name : job.name,
                                              " adapter"),
                                 cancel, &reporter);
    if (!trained.ok()) return fail(trained.status(), std::nullopt);
    if (!trained->has_value()) return FinishStopped(state, &reporter);
    adapter_id = **trained;
  }
  reporter.SetAdapter(adapter_id);
  absl::StatusOr<std::string> adapter_bytes = state->repository->LoadAdapterBytes(adapter_id);
  if (!adapter_bytes.ok()) return fail(adapter_bytes.status(), adapter_id);
  auto decoded = learn::DecodeAdapter(*adapter_bytes);
  if (!decoded.ok()) return fail(decoded.status(), adapter_id);
  if (decoded->adapter.descriptor_dim() != session->descriptor_dim()) {
    return fail(absl::InvalidArgumentError(absl::StrCat(
                    "adapter ", adapter_id.value, " has descriptor dimension ",
                    decoded->adapter.descriptor_dim(), ", session ", job.session_id.value, " ",
                    session->descriptor_dim())),
                adapter_id);
  }
  if (cancel.load()) return FinishStopped(state, &reporter);

  reporter.Stage("anchors");
  const map::Metric metric = MapMetric(job.metric, *session);
  const std::vector<double> arc_length_m = map::ArcLengths(session->poses);
  const DescriptorMatrix adapted = decoded->adapter.Forward(session->descriptors);
  absl::StatusOr<std::vector<int>> anchors;
  if (em_anchors.has_value()) {
    anchors = *std::move(em_anchors);
  } else if (job.em.has_value()) {
    anchors = em::SelectAnchorsForMap(adapted, arc_length_m, *job.em);  // one E-step
  } else {
    anchors = map::SelectUniformAnchors(arc_length_m, job.anchor_spacing_m);
  }
  if (!anchors.ok()) return fail(anchors.status(), adapter_id);
  reporter.Stage("building");
  // Metrics describe the map as stored (and as it will be searched). A coded
  // map only takes the polyline of this one: its values are the knots below.
  const bool coded_map = job.knots.has_value();
  absl::StatusOr<map::SparseMap> sparse = map::BuildAnchorMap(
      session->poses, adapted, arc_length_m, *anchors, job.polyline_tolerance_m,
      job.fitted_anchors && !coded_map,
      coded_map ? FloatStorage::kFloat32 : job.anchor_storage);
  if (!sparse.ok()) return fail(sparse.status(), adapter_id);
  if (cancel.load()) return FinishStopped(state, &reporter);
  std::optional<map::CodedSection> coded;
  if (coded_map) {
    reporter.Stage("coding");
    absl::StatusOr<map::CodedSection> made =
        CodeKnots(state, adapter_id, decoded->adapter, *job.knots, *session, adapted,
                  arc_length_m, sparse->polyline(), job.anchor_storage);
    if (!made.ok()) return fail(made.status(), adapter_id);
    coded = *std::move(made);
    sparse = map::DecodeKnots(sparse->polyline(), nullptr, coded->knots, coded->codebook);
    if (!sparse.ok()) return fail(sparse.status(), adapter_id);
  }
  if (cancel.load()) return FinishStopped(state, &reporter);

  reporter.Stage("saving");
  const int64_t dense_bytes =
      map::SparseMap::DenseStorageBytes(session->num_frames(), session->descriptor_dim());
  v1::MapMetrics metrics;
  map::MapFileContents contents{std::string(), *std::move(sparse), "", "", job.anchor_storage,
                                metric, std::move(coded)};
  const int64_t sparse_bytes = map::MapStorageBytes(contents);
  const map::SparseMap& stored = contents.sparse_map;
  metrics.set_codebook_bytes(map::CodebookStorageBytes(contents));
  metrics.set_num_source_frames(session->num_frames());
  metrics.set_dense_bytes(dense_bytes);
  metrics.set_compression_ratio(sparse_bytes > 0 ? static_cast<double>(dense_bytes) / sparse_bytes
                                                 : 0.0);
  metrics.set_reconstruction_rmse(ReconstructionRmse(stored, arc_length_m, adapted));
  if (em_summary.has_value()) EmSummaryToProto(*em_summary, &metrics);
  v1::MapParameters build;
  build.set_anchor_spacing_m(job.anchor_spacing_m);
  build.set_polyline_tolerance_m(job.polyline_tolerance_m);
  build.set_descriptor_dim(session->descriptor_dim());
  *build.mutable_anchors() = job.anchors;
  build.mutable_anchors()->set_values(job.fitted_anchors ? v1::ANCHOR_VALUES_FITTED
                                                         : v1::ANCHOR_VALUES_SAMPLED);
  build.set_anchor_storage(FloatStorageToProto(job.anchor_storage));
  build.set_metric(MetricToProto(metric));
  if (job.knots.has_value()) {
    build.mutable_knots()->set_spacing_m(job.knots->spacing_m);
    build.mutable_knots()->set_code_bytes(job.knots->code_bytes);
    for (const int64_t id : job.knots->codebook_session_ids) {
      build.mutable_knots()->add_codebook_session_ids(id);
    }
  }
  nlohmann::json provenance = {{"session_id", job.session_id.value},
                               {"session_name", session->name},
                               {"adapter_id", adapter_id.value},
                               {"job_id", job_id.value},
                               {"built_unix_ms", NowUnixMs()}};
  // Named calibration sessions alone; else the source session with the EM
  // traversals.
  const bool named = !job.calibration_session_ids.empty();
  if (std::optional<MapCalibration> calibration =
          CalibrateMap(state, job_id, stored, decoded->adapter, *session, adapted,
                       named ? job.calibration_session_ids : job.traversal_session_ids,
                       /*with_source=*/!named)) {
    CalibrationToProto(calibration->calibration, build.mutable_localization());
    if (calibration->used_source) {
      build.mutable_localization()->add_session_ids(job.session_id.value);
    }
    for (const int64_t id : calibration->other_session_ids) {
      build.mutable_localization()->add_session_ids(id);
    }
    absl::StatusOr<storage::AdapterInfo> adapter_info = state->repository->GetAdapter(adapter_id);
    if (adapter_info.ok()) {
      for (const int64_t id : build.localization().session_ids()) {
        for (const storage::SessionId trained : adapter_info->training_session_ids) {
          if (trained.value == id)
            build.mutable_localization()->set_includes_adapter_training_frames(true);
        }
      }
    }
  }
  contents.build_parameters_json = ToStoredJson(build);
  contents.provenance_json = provenance.dump();
  const absl::Status completed =
      state->repository->CompleteMap(job.map_id, adapter_id, ToStoredJson(metrics), contents);
  if (!completed.ok()) return fail(completed, adapter_id);
  reporter.Finish(JobState::kSucceeded, absl::OkStatus(), adapter_id, job.map_id);
}

}  // namespace flatvpr::server
