// The work of the server's jobs, run on the JobPool: train an adapter, build
// a map (training its adapter first when asked). Each job reports progress
// to the JobTracker (epoch, losses, ETA, stage), records its durable state in
// the repository (running → succeeded / failed / cancelled with result ids)
// and stores nothing when it does not succeed.
//
// Thread-safety: the Run* functions run on job threads; they only touch
// thread-safe members of ServerState.
#ifndef FLATVPR_SERVER_JOB_RUNNER_H_
#define FLATVPR_SERVER_JOB_RUNNER_H_

#include <atomic>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/em/em_builder.h"
#include "core/learn/adapter.h"
#include "core/learn/trainer.h"
#include "server/proto_convert.h"
#include "server/server_state.h"
#include "storage/ids.h"

namespace flatvpr::server {

// Training parameters with defaults applied (proto_convert.h's TrainingSetup).
using TrainingPlan = TrainingSetup;

// A TrainAdapter job.
struct TrainAdapterJob {
  std::vector<storage::SessionId> session_ids;  // ≥ 1, same descriptor_dim
  TrainingPlan plan;
  std::string name;  // adapter label; "adapter" when empty
};

// A BuildMap job.
struct BuildMapJob {
  // The map reserved (kBuilding) by BuildMap: the job completes or fails it.
  storage::MapId map_id;
  storage::SessionId session_id;
  // Exactly one of the two: a stored adapter or a plan to train one on the
  // session first.
  std::optional<storage::AdapterId> adapter_id;
  std::optional<TrainingPlan> train;
  // Neither: no adapter (an identity adapter is stored for the map).
  bool identity_adapter = false;
  double anchor_spacing_m = 100.0;
  double polyline_tolerance_m = 0.25;
  std::string name;  // map label; the session's name when empty
  // EM anchor selection (with `train`: the whole loop; with `adapter_id`:
  // one E-step), and least-squares anchor values.
  std::optional<em::EmOptions> em;
  bool fitted_anchors = true;
  // The metric asked for; nullopt: kCosine when the session's descriptors
  // are unit-norm (map::RowsAreUnitNorm), else kL2.
  std::optional<map::Metric> metric;
  v1::AnchorSelection anchors;  // as requested, stored in the map's parameters
  FloatStorage anchor_storage = FloatStorage::kFloat32;
  std::vector<storage::SessionId> traversal_session_ids;  // EM: other traversals
  // Traversals the localization calibration is measured on alone (empty:
  // the source session with the EM traversals).
  std::vector<storage::SessionId> calibration_session_ids;
  // A coded map: knots instead of anchors (the anchors above then only give
  // the polyline); the codebook is trained on the adapter's training sessions.
  std::optional<MapBuildSetup::Knots> knots;
};

// Before a job is submitted: RESOURCE_EXHAUSTED naming the parameter when
// its memory estimate (core/common/memory_estimate.h) on `num_frames`
// frames in all exceeds the server's max_job_memory_bytes. They also bound
// the positive pairs the trainer may list (TrainerOptions::
// max_positive_pairs) by the same budget. `adapter_hidden_dim` is the
// stored adapter's H for a build that uses one.
absl::Status CheckTrainAdapterMemory(const ServerState& state, int64_t num_frames,
                                     TrainAdapterJob* job);
absl::Status CheckBuildMapMemory(const ServerState& state, int64_t num_frames,
                                 int descriptor_dim, int adapter_hidden_dim, BuildMapJob* job);

// A job's live progress as the API reports it (also its stored progress_json).
void JobProgressToProto(const JobProgress& progress, v1::JobProgress* out);

// Runs a job to its end. `cancel` is the job pool's flag.
void RunTrainAdapterJob(ServerState* state, storage::JobId job_id, const TrainAdapterJob& job,
                        const std::atomic<bool>& cancel);
void RunBuildMapJob(ServerState* state, storage::JobId job_id, const BuildMapJob& job,
                    const std::atomic<bool>& cancel);

// Records a job removed from the queue by CancelJob as cancelled (storage,
// then tracker); it never ran. The map it was to build, if any (the job
// record's map_id), is marked failed.
void RecordCancelledBeforeStart(ServerState* state, storage::JobId job_id);

// Creates the job record (queued; params_json = `params` as stored JSON)
// in storage and submits it (SubmitStoredJob).
absl::StatusOr<storage::JobId> SubmitJob(
    ServerState* state, const std::string& kind, const google::protobuf::Message& params,
    std::function<void(storage::JobId, const std::atomic<bool>&)> run,
    int* queue_position = nullptr);

// Adds the stored job `job_id` (a build's reserved with its map by
// Repository::ReserveMapBuild: `reserved_map`) to the tracker and submits
// `run` to the pool; an exception escaping `run` fails the job (and its
// map), logged. On a refused submission (queue full, shutting down) the
// record and the reserved map are marked failed and the pool's error
// returned. `queue_position` (optional) receives the job's place in the
// queue (JobPool::Submit).
absl::Status SubmitStoredJob(ServerState* state, const std::string& kind, storage::JobId job_id,
                             std::optional<storage::MapId> reserved_map,
                             std::function<void(storage::JobId, const std::atomic<bool>&)> run,
                             int* queue_position = nullptr);

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_JOB_RUNNER_H_
