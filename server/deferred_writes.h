// Writes that must land eventually: the final state of a job and of the map
// it was building. When the disk is full (or the database briefly locked)
// at the moment a job ends, its record cannot be written; left as it was,
// the job would read "running" and its map "building" — a map that can then
// neither be queried nor deleted — until the next restart. Such a write is
// handed here and retried every `period` until it succeeds or can no longer
// apply (NotFound, FailedPrecondition: the object is gone or already final).
// Meanwhile readers see the outcome from the job tracker (the map service
// reports a BUILDING map whose job has ended as FAILED).
//
// Thread-safety: Add may be called from any thread; Start/Stop once.
#ifndef FLATVPR_SERVER_DEFERRED_WRITES_H_
#define FLATVPR_SERVER_DEFERRED_WRITES_H_

#include <chrono>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"

namespace flatvpr::server {

class DeferredWrites {
 public:
  using Write = std::function<absl::Status()>;

  explicit DeferredWrites(std::chrono::milliseconds period = std::chrono::seconds(2))
      : period_(period) {}
  ~DeferredWrites();  // Stop()
  DeferredWrites(const DeferredWrites&) = delete;
  DeferredWrites& operator=(const DeferredWrites&) = delete;

  // Retries `write` (described by `what` in the log) until it is done.
  void Add(std::string what, Write write);

  void Start();
  // Stops retrying (one last attempt of each first); what is still pending
  // is left to the next start-up's recovery (interrupted jobs are marked).
  void Stop();

  size_t pending() const;

 private:
  struct Pending {
    std::string what;
    Write write;
  };
  // Tries every pending write once; keeps those to retry.
  void RetryLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void Loop();

  const std::chrono::milliseconds period_;
  mutable std::mutex mu_;
  std::condition_variable wake_;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  std::vector<Pending> pending_ ABSL_GUARDED_BY(mu_);
  std::thread thread_;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_DEFERRED_WRITES_H_
