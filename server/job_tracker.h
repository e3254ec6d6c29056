// Live progress of jobs, shared between the job threads that report it and
// the WatchJob streams that follow it.
//
// Each job has a snapshot (state, epoch, losses, ETA, message, result) and a
// version that grows on every update; a watcher waits for a version newer
// than the one it last sent. The durable record of a job (its final state)
// lives in storage; this tracker holds what is in flight in this process,
// and the last kKeptFinishedJobs finished jobs (older ones are forgotten, so
// that a long-running server does not grow with every job; readers fall
// back to the stored record).
//
// Thread-safety: all methods may be called from any thread.
#ifndef FLATVPR_SERVER_JOB_TRACKER_H_
#define FLATVPR_SERVER_JOB_TRACKER_H_

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <mutex>
#include <optional>
#include <string>
#include <unordered_map>

#include "absl/base/thread_annotations.h"
#include "core/learn/losses.h"
#include "storage/repository.h"

namespace flatvpr::server {

// A job's life cycle is the stored one: one enum, one name function, one
// "is it over" test (storage::IsTerminal).
using storage::JobState;
using storage::JobStateName;

struct JobProgress {
  int64_t job_id = 0;
  std::string kind;  // "train_adapter", "build_map", ...
  JobState state = JobState::kQueued;
  std::string phase;  // what the job is doing now, e.g. "training", "building"
  int epoch = 0;      // last finished epoch (training phases)
  int epochs = 0;
  learn::LossTerms losses;  // of the last finished epoch
  double elapsed_s = 0.0;
  double eta_s = 0.0;  // estimate of the remaining time, seconds (0 = unknown)
  std::string message;  // failure reason on kFailed
  int status_code = 0;  // kFailed: the absl/gRPC status code of the failure
  int64_t adapter_id = 0;  // result ids, 0 until known
  int64_t map_id = 0;
  int64_t created_unix_ms = 0;
  int64_t finished_unix_ms = 0;  // 0 until a final state
  int64_t version = 0;  // grows on every update
};

class JobTracker {
 public:
  static constexpr size_t kKeptFinishedJobs = 256;

  // Starts tracking a queued job (replacing any previous entry of that id).
  void Add(int64_t job_id, const std::string& kind);

  // Applies `update` to the job's snapshot and wakes its watchers. No-op for
  // an unknown job.
  void Update(int64_t job_id, const std::function<void(JobProgress*)>& update);

  // The current snapshot, or nullopt for an unknown job.
  std::optional<JobProgress> Get(int64_t job_id) const;
  // The snapshot of the newest tracked job that builds map `map_id`, or nullopt.
  std::optional<JobProgress> FindByMap(int64_t map_id) const;

  // Waits until the job's version exceeds `after_version` or `deadline`
  // passes, then returns the snapshot (nullopt for an unknown job).
  std::optional<JobProgress> WaitForUpdate(int64_t job_id, int64_t after_version,
                                           std::chrono::steady_clock::time_point deadline) const;

  // Forgets a job (e.g. once its final state is stored and no one watches).
  void Remove(int64_t job_id);

 private:
  mutable std::mutex mu_;
  mutable std::condition_variable changed_;
  std::unordered_map<int64_t, JobProgress> jobs_ ABSL_GUARDED_BY(mu_);
  // Ids of finished jobs still in jobs_, oldest first.
  std::deque<int64_t> finished_ ABSL_GUARDED_BY(mu_);
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_JOB_TRACKER_H_
