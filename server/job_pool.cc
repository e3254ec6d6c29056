#include "server/job_pool.h"

#include <utility>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include "absl/strings/str_cat.h"

namespace flatvpr::server {

JobPool::JobPool(int num_threads, int queue_capacity) : queue_capacity_(queue_capacity) {
  if (num_threads < 1 || queue_capacity < 0) {
    std::fprintf(stderr, "JobPool: num_threads %d must be >= 1, queue_capacity %d >= 0\n",
                 num_threads, queue_capacity);
    std::abort();
  }
  threads_.reserve(num_threads);
  for (int i = 0; i < num_threads; ++i) threads_.emplace_back([this] { WorkerLoop(); });
}

JobPool::~JobPool() { Shutdown(); }

absl::Status JobPool::Submit(int64_t job_id, Task task, int* queue_position) {
  std::lock_guard<std::mutex> lock(mu_);
  if (stopping_) return absl::UnavailableError("the server is shutting down");
  if (flags_.count(job_id) > 0) {
    return absl::AlreadyExistsError(absl::StrCat("job ", job_id, " is already queued"));
  }
  // A free thread takes the job at once, so it does not count against the queue.
  const int idle = static_cast<int>(threads_.size()) - running_;
  const int waiting_after = static_cast<int>(queue_.size()) + 1 - std::max(idle, 0);
  if (waiting_after > queue_capacity_) {
    return absl::ResourceExhaustedError(
        absl::StrCat("the job queue is full (", queue_capacity_, " waiting)"));
  }
  auto flag = std::make_shared<std::atomic<bool>>(false);
  flags_[job_id] = flag;
  queue_.push_back(Entry{job_id, std::move(task), std::move(flag)});
  if (queue_position != nullptr) *queue_position = std::max(waiting_after, 0);
  work_available_.notify_one();
  return absl::OkStatus();
}

JobPool::CancelOutcome JobPool::Cancel(int64_t job_id) {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = flags_.find(job_id);
  if (it == flags_.end()) return CancelOutcome::kUnknown;
  auto queued = std::find_if(queue_.begin(), queue_.end(),
                             [&](const Entry& entry) { return entry.job_id == job_id; });
  if (queued != queue_.end()) {
    queue_.erase(queued);
    flags_.erase(it);
    return CancelOutcome::kDequeued;
  }
  it->second->store(true);
  return CancelOutcome::kSignalled;
}

void JobPool::Shutdown() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopping_ && threads_.empty()) return;
    stopping_ = true;
    for (auto& [id, flag] : flags_) flag->store(true);
  }
  work_available_.notify_all();
  for (std::thread& thread : threads_) {
    if (thread.joinable()) thread.join();
  }
  std::lock_guard<std::mutex> lock(mu_);
  threads_.clear();
}

int JobPool::QueuePosition(int64_t job_id) const {
  std::lock_guard<std::mutex> lock(mu_);
  for (size_t i = 0; i < queue_.size(); ++i) {
    if (queue_[i].job_id == job_id) return static_cast<int>(i) + 1;
  }
  return 0;
}

int JobPool::num_queued() const {
  std::lock_guard<std::mutex> lock(mu_);
  return static_cast<int>(queue_.size());
}

int JobPool::num_running() const {
  std::lock_guard<std::mutex> lock(mu_);
  return running_;
}

void JobPool::WorkerLoop() {
  for (;;) {
    Entry entry;
    {
      std::unique_lock<std::mutex> lock(mu_);
      work_available_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
      // On shutdown the queue is still drained: each queued job runs with its
      // flag raised so that it can record itself as cancelled.
      if (queue_.empty()) return;
      entry = std::move(queue_.front());
      queue_.pop_front();
      ++running_;
    }
    // A task that throws must not end the thread (std::terminate): the
    // server wraps every job to record it failed; this is the last guard.
    try {
      entry.task(*entry.cancel);
    } catch (...) {
      std::fprintf(stderr, "JobPool: job %lld threw; it was not recorded\n",
                   static_cast<long long>(entry.job_id));
    }
    std::lock_guard<std::mutex> lock(mu_);
    --running_;
    flags_.erase(entry.job_id);
  }
}

}  // namespace flatvpr::server
