// Ends streams whose client has gone quiet. A stream that waits for client
// messages (an upload, an import, a query or Localize stream) registers a
// Watch and touches it whenever a message arrives; a stream untouched for
// `idle_timeout` is cancelled (ServerContext::TryCancel), which ends the
// handler's pending read: an upload or import then stores nothing, and the
// client sees CANCELLED. Without it a client could hold a stream, a worker
// thread and its buffered bytes for as long as it liked.
//
// One thread checks every watch about four times per timeout (at most once
// a second).
//
// Thread-safety: Register, Touch and the Watch's destruction may run on any
// thread; Start and Stop are called once by the server.
#ifndef FLATVPR_SERVER_STREAM_WATCHDOG_H_
#define FLATVPR_SERVER_STREAM_WATCHDOG_H_

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <thread>
#include <unordered_map>

#include <grpcpp/server_context.h>

#include "absl/base/thread_annotations.h"

namespace flatvpr::server {

class StreamWatchdog {
 public:
  explicit StreamWatchdog(std::chrono::milliseconds idle_timeout);
  ~StreamWatchdog();  // Stop()
  StreamWatchdog(const StreamWatchdog&) = delete;
  StreamWatchdog& operator=(const StreamWatchdog&) = delete;

  // A registered stream; move-only, unregistered when destroyed (so the
  // watchdog never touches a context after its call has ended).
  class Watch {
   public:
    Watch() = default;
    Watch(Watch&& other) noexcept;
    Watch& operator=(Watch&& other) noexcept;
    ~Watch();
    // The stream waits for its client from now on (a message just arrived
    // or the server just answered): the idle clock restarts.
    void Touch();
    // The server is working on the stream (answering, storing): not idle
    // until the next Touch.
    void Pause();
    // True once the watchdog has cancelled this stream for being idle.
    bool expired() const;

   private:
    friend class StreamWatchdog;
    struct Entry;
    Watch(StreamWatchdog* owner, std::shared_ptr<Entry> entry, int64_t id)
        : owner_(owner), entry_(std::move(entry)), id_(id) {}
    void Release();
    StreamWatchdog* owner_ = nullptr;
    std::shared_ptr<Entry> entry_;
    int64_t id_ = 0;
  };

  // Watches the stream of `context` (which must outlive the Watch).
  Watch Register(grpc::ServerContextBase* context);

  void Start();
  void Stop();

  std::chrono::milliseconds idle_timeout() const { return idle_timeout_; }
  // Streams cancelled for idleness since start.
  int64_t expired_streams() const { return expired_.load(); }

 private:
  void Loop();

  const std::chrono::milliseconds idle_timeout_;
  std::mutex mu_;
  std::condition_variable wake_;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  int64_t next_id_ ABSL_GUARDED_BY(mu_) = 1;
  std::unordered_map<int64_t, std::shared_ptr<Watch::Entry>> watched_ ABSL_GUARDED_BY(mu_);
  std::thread thread_;
  std::atomic<int64_t> expired_{0};
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_STREAM_WATCHDOG_H_
