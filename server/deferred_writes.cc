#include "server/deferred_writes.h"

#include <utility>

#include <spdlog/spdlog.h>

namespace flatvpr::server {

DeferredWrites::~DeferredWrites() { Stop(); }

void DeferredWrites::Add(std::string what, Write write) {
  std::lock_guard<std::mutex> lock(mu_);
  spdlog::warn("{}: not recorded yet, retrying every {} ms", what, period_.count());
  pending_.push_back({std::move(what), std::move(write)});
}

void DeferredWrites::Start() {
  std::lock_guard<std::mutex> lock(mu_);
  if (thread_.joinable() || stopping_) return;
  thread_ = std::thread([this] { Loop(); });
}

void DeferredWrites::Stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopping_) return;
    stopping_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
  std::lock_guard<std::mutex> lock(mu_);
  RetryLocked();
  for (const Pending& write : pending_) {
    spdlog::error("{}: still not recorded at shutdown (the next start marks it)", write.what);
  }
  pending_.clear();
}

size_t DeferredWrites::pending() const {
  std::lock_guard<std::mutex> lock(mu_);
  return pending_.size();
}

void DeferredWrites::RetryLocked() {
  std::vector<Pending> keep;
  for (Pending& write : pending_) {
    const absl::Status status = write.write();
    if (status.ok()) {
      spdlog::info("{}: recorded", write.what);
    } else if (absl::IsNotFound(status) || absl::IsFailedPrecondition(status)) {
      spdlog::info("{}: no longer applies ({})", write.what, status.ToString());
    } else {
      keep.push_back(std::move(write));
    }
  }
  pending_ = std::move(keep);
}

void DeferredWrites::Loop() {
  std::unique_lock<std::mutex> lock(mu_);
  while (!stopping_) {
    wake_.wait_for(lock, period_, [this] { return stopping_; });
    if (stopping_) return;
    RetryLocked();
  }
}

}  // namespace flatvpr::server
