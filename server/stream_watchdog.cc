#include "server/stream_watchdog.h"

#include <algorithm>
#include <limits>
#include <utility>

#include <spdlog/spdlog.h>

namespace flatvpr::server {

using Clock = std::chrono::steady_clock;

struct StreamWatchdog::Watch::Entry {
  grpc::ServerContextBase* context = nullptr;
  std::atomic<Clock::rep> last_touch{0};
  std::atomic<bool> expired{false};
};

StreamWatchdog::StreamWatchdog(std::chrono::milliseconds idle_timeout)
    : idle_timeout_(idle_timeout) {}

StreamWatchdog::~StreamWatchdog() { Stop(); }

StreamWatchdog::Watch::Watch(Watch&& other) noexcept { *this = std::move(other); }

StreamWatchdog::Watch& StreamWatchdog::Watch::operator=(Watch&& other) noexcept {
  if (this != &other) {
    Release();
    owner_ = std::exchange(other.owner_, nullptr);
    entry_ = std::move(other.entry_);
    id_ = other.id_;
  }
  return *this;
}

StreamWatchdog::Watch::~Watch() { Release(); }

void StreamWatchdog::Watch::Release() {
  if (owner_ == nullptr) return;
  std::lock_guard<std::mutex> lock(owner_->mu_);
  owner_->watched_.erase(id_);
  owner_ = nullptr;
}

void StreamWatchdog::Watch::Touch() {
  if (entry_ != nullptr) entry_->last_touch.store(Clock::now().time_since_epoch().count());
}

void StreamWatchdog::Watch::Pause() {
  if (entry_ != nullptr) entry_->last_touch.store(std::numeric_limits<Clock::rep>::max());
}

bool StreamWatchdog::Watch::expired() const {
  return entry_ != nullptr && entry_->expired.load();
}

StreamWatchdog::Watch StreamWatchdog::Register(grpc::ServerContextBase* context) {
  auto entry = std::make_shared<Watch::Entry>();
  entry->context = context;
  entry->last_touch.store(Clock::now().time_since_epoch().count());
  std::lock_guard<std::mutex> lock(mu_);
  const int64_t id = next_id_++;
  watched_[id] = entry;
  return Watch(this, std::move(entry), id);
}

void StreamWatchdog::Start() {
  std::lock_guard<std::mutex> lock(mu_);
  if (thread_.joinable() || stopping_) return;
  thread_ = std::thread([this] { Loop(); });
}

void StreamWatchdog::Stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stopping_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
}

void StreamWatchdog::Loop() {
  const auto period = std::clamp<std::chrono::milliseconds>(
      idle_timeout_ / 4, std::chrono::milliseconds(10), std::chrono::milliseconds(1000));
  std::unique_lock<std::mutex> lock(mu_);
  while (!stopping_) {
    wake_.wait_for(lock, period, [this] { return stopping_; });
    if (stopping_) return;
    const Clock::rep now = Clock::now().time_since_epoch().count();
    const Clock::rep timeout =
        std::chrono::duration_cast<Clock::duration>(idle_timeout_).count();
    for (auto& [id, entry] : watched_) {
      const Clock::rep touched = entry->last_touch.load();
      if (entry->expired.load() || touched > now || now - touched < timeout) continue;
      // Under mu_: the Watch (and with it the call) cannot end meanwhile.
      entry->expired.store(true);
      entry->context->TryCancel();
      const int64_t expired = expired_.fetch_add(1) + 1;
      if (expired % 100 == 1) {
        spdlog::warn("cancelled a stream from {}: no message for {} ms (stream_idle_timeout_ms; "
                     "{} so far)",
                     entry->context->peer(), idle_timeout_.count(), expired);
      }
    }
  }
}

}  // namespace flatvpr::server
