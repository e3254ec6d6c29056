// A bounded pool of job threads (adapter training, map builds).
//
// Jobs run on `num_threads` threads in submission order; at most
// `queue_capacity` jobs may wait for a thread, more are refused. Every job
// has a cancellation flag that its task polls (e.g. the trainer checks it
// before each epoch). A job does not belong to the RPC that started it: it
// keeps running when that client disconnects.
//
// Shutdown() stops accepting, raises the flag of every queued and running
// job and joins the threads; queued jobs still run their task once, with the
// flag already raised, so that each can record itself as cancelled.
//
// Thread-safety: all methods may be called from any thread.
#ifndef FLATVPR_SERVER_JOB_POOL_H_
#define FLATVPR_SERVER_JOB_POOL_H_

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <mutex>
#include <thread>
#include <unordered_map>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"

namespace flatvpr::server {

class JobPool {
 public:
  // The work of one job; `cancel` is raised by Cancel() or Shutdown().
  using Task = std::function<void(const std::atomic<bool>& cancel)>;

  // num_threads ≥ 1, queue_capacity ≥ 0 (checked: a violation aborts).
  JobPool(int num_threads, int queue_capacity);
  ~JobPool();  // Shutdown()
  JobPool(const JobPool&) = delete;
  JobPool& operator=(const JobPool&) = delete;

  // Queues `task` as job `job_id`. ResourceExhausted when the queue is
  // full, Unavailable after Shutdown(), AlreadyExists when the id is queued
  // or running. `queue_position` (optional) receives its place among the
  // jobs that wait for a thread (1 = next), or 0 when an idle thread takes it.
  absl::Status Submit(int64_t job_id, Task task, int* queue_position = nullptr);

  enum class CancelOutcome {
    kUnknown,    // neither queued nor running (e.g. already finished)
    kDequeued,   // it was waiting: removed from the queue, its task never runs
    kSignalled,  // it is running: its flag is raised, the task stops at its next check
  };
  // Cancels a job (see CancelOutcome).
  CancelOutcome Cancel(int64_t job_id);

  // Stops accepting, cancels everything and waits for the threads. Idempotent.
  void Shutdown();

  // Where job `job_id` waits: 1 when it is the next to run, 2 after that,
  // …; 0 when it is not waiting (running, finished or unknown).
  int QueuePosition(int64_t job_id) const;

  int num_queued() const;
  int num_running() const;

 private:
  struct Entry {
    int64_t job_id = 0;
    Task task;
    std::shared_ptr<std::atomic<bool>> cancel;
  };

  void WorkerLoop();

  const int queue_capacity_;
  mutable std::mutex mu_;
  std::condition_variable work_available_;
  std::deque<Entry> queue_ ABSL_GUARDED_BY(mu_);
  // Flags of queued and running jobs.
  std::unordered_map<int64_t, std::shared_ptr<std::atomic<bool>>> flags_ ABSL_GUARDED_BY(mu_);
  int running_ ABSL_GUARDED_BY(mu_) = 0;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::vector<std::thread> threads_;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_JOB_POOL_H_
