#include "server/job_tracker.h"

namespace flatvpr::server {

void JobTracker::Add(int64_t job_id, const std::string& kind) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    JobProgress progress;
    progress.job_id = job_id;
    progress.kind = kind;
    progress.version = 1;
    jobs_[job_id] = progress;
  }
  changed_.notify_all();
}

void JobTracker::Update(int64_t job_id, const std::function<void(JobProgress*)>& update) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = jobs_.find(job_id);
    if (it == jobs_.end()) return;
    const bool was_finished = storage::IsTerminal(it->second.state);
    update(&it->second);
    ++it->second.version;
    if (!was_finished && storage::IsTerminal(it->second.state)) {
      finished_.push_back(job_id);
      while (finished_.size() > kKeptFinishedJobs) {
        auto oldest = jobs_.find(finished_.front());
        // An id re-added since (Add replaces) is live again: keep it.
        if (oldest != jobs_.end() && storage::IsTerminal(oldest->second.state)) {
          jobs_.erase(oldest);
        }
        finished_.pop_front();
      }
    }
  }
  changed_.notify_all();
}

std::optional<JobProgress> JobTracker::Get(int64_t job_id) const {
  std::lock_guard<std::mutex> lock(mu_);
  auto it = jobs_.find(job_id);
  if (it == jobs_.end()) return std::nullopt;
  return it->second;
}

std::optional<JobProgress> JobTracker::FindByMap(int64_t map_id) const {
  std::lock_guard<std::mutex> lock(mu_);
  const JobProgress* newest = nullptr;
  for (const auto& [id, job] : jobs_) {
    if (job.map_id == map_id && (newest == nullptr || id > newest->job_id)) newest = &job;
  }
  if (newest == nullptr) return std::nullopt;
  return *newest;
}

std::optional<JobProgress> JobTracker::WaitForUpdate(
    int64_t job_id, int64_t after_version, std::chrono::steady_clock::time_point deadline) const {
  std::unique_lock<std::mutex> lock(mu_);
  changed_.wait_until(lock, deadline, [&] {
    auto it = jobs_.find(job_id);
    return it == jobs_.end() || it->second.version > after_version;
  });
  auto it = jobs_.find(job_id);
  if (it == jobs_.end()) return std::nullopt;
  return it->second;
}

void JobTracker::Remove(int64_t job_id) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    jobs_.erase(job_id);
  }
  changed_.notify_all();
}

}  // namespace flatvpr::server
