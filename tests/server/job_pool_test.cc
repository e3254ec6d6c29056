#include "server/job_pool.h"

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

namespace flatvpr::server {
namespace {

// A latch the tests open by hand, so that jobs block at a known point.
class Gate {
 public:
  void Open() {
    std::lock_guard<std::mutex> lock(mu_);
    open_ = true;
    cv_.notify_all();
  }
  void Wait() {
    std::unique_lock<std::mutex> lock(mu_);
    cv_.wait(lock, [this] { return open_; });
  }

 private:
  std::mutex mu_;
  std::condition_variable cv_;
  bool open_ = false;
};

void WaitUntil(const std::function<bool()>& condition) {
  while (!condition()) std::this_thread::sleep_for(std::chrono::milliseconds(1));
}

TEST(JobPoolTest, RunsEveryJobOnce) {
  JobPool pool(2, 16);
  std::atomic<int> runs{0};
  for (int i = 1; i <= 10; ++i) {
    ASSERT_TRUE(pool.Submit(i, [&](const std::atomic<bool>&) { runs.fetch_add(1); }).ok());
  }
  WaitUntil([&] { return runs.load() == 10; });
  pool.Shutdown();
  EXPECT_EQ(runs.load(), 10);
}

TEST(JobPoolTest, RefusesJobsBeyondTheQueueBound) {
  JobPool pool(1, 1);
  Gate gate;
  std::atomic<bool> started{false};
  ASSERT_TRUE(pool.Submit(1, [&](const std::atomic<bool>&) {
                    started = true;
                    gate.Wait();
                  }).ok());
  WaitUntil([&] { return started.load(); });
  // One thread busy, one slot in the queue: the second job waits, the third is refused.
  EXPECT_TRUE(pool.Submit(2, [](const std::atomic<bool>&) {}).ok());
  const absl::Status third = pool.Submit(3, [](const std::atomic<bool>&) {});
  EXPECT_EQ(third.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(pool.num_queued(), 1);
  EXPECT_EQ(pool.num_running(), 1);
  gate.Open();
}

TEST(JobPoolTest, ReportsEachWaitingJobsPlaceInTheQueue) {
  JobPool pool(1, 4);
  Gate gate;
  std::atomic<bool> started{false};
  int position = -1;
  ASSERT_TRUE(pool.Submit(1, [&](const std::atomic<bool>&) {
                    started = true;
                    gate.Wait();
                  }, &position).ok());
  EXPECT_EQ(position, 0);  // an idle thread takes it
  WaitUntil([&] { return started.load(); });
  for (int id = 2; id <= 4; ++id) {
    ASSERT_TRUE(pool.Submit(id, [](const std::atomic<bool>&) {}, &position).ok());
    EXPECT_EQ(position, id - 1);
  }
  EXPECT_EQ(pool.QueuePosition(1), 0);  // running
  EXPECT_EQ(pool.QueuePosition(3), 2);
  EXPECT_EQ(pool.QueuePosition(99), 0);  // unknown
  // Cancelling a waiting job moves the ones behind it up.
  EXPECT_EQ(pool.Cancel(2), JobPool::CancelOutcome::kDequeued);
  EXPECT_EQ(pool.QueuePosition(3), 1);
  EXPECT_EQ(pool.QueuePosition(4), 2);
  gate.Open();
  WaitUntil([&] { return pool.num_queued() == 0; });
  EXPECT_EQ(pool.QueuePosition(4), 0);
}

TEST(JobPoolTest, RefusesADuplicateId) {
  JobPool pool(1, 4);
  Gate gate;
  ASSERT_TRUE(pool.Submit(7, [&](const std::atomic<bool>&) { gate.Wait(); }).ok());
  EXPECT_EQ(pool.Submit(7, [](const std::atomic<bool>&) {}).code(),
            absl::StatusCode::kAlreadyExists);
  gate.Open();
}

TEST(JobPoolTest, CancelRaisesTheRunningJobsFlag) {
  JobPool pool(1, 4);
  std::atomic<bool> started{false};
  std::atomic<bool> saw_cancel{false};
  ASSERT_TRUE(pool.Submit(1, [&](const std::atomic<bool>& cancel) {
                    started = true;
                    while (!cancel.load()) std::this_thread::yield();
                    saw_cancel = true;
                  }).ok());
  WaitUntil([&] { return started.load(); });
  EXPECT_EQ(pool.Cancel(1), JobPool::CancelOutcome::kSignalled);
  WaitUntil([&] { return saw_cancel.load(); });
  EXPECT_EQ(pool.Cancel(99), JobPool::CancelOutcome::kUnknown);
}

TEST(JobPoolTest, CancellingAQueuedJobRemovesItBeforeItRuns) {
  JobPool pool(1, 4);
  Gate gate;
  std::atomic<bool> started{false};
  std::atomic<bool> second_ran{false};
  ASSERT_TRUE(pool.Submit(1, [&](const std::atomic<bool>&) {
                    started = true;
                    gate.Wait();
                  }).ok());
  WaitUntil([&] { return started.load(); });
  ASSERT_TRUE(pool.Submit(2, [&](const std::atomic<bool>&) { second_ran = true; }).ok());
  EXPECT_EQ(pool.Cancel(2), JobPool::CancelOutcome::kDequeued);
  EXPECT_EQ(pool.num_queued(), 0);
  gate.Open();
  pool.Shutdown();
  EXPECT_FALSE(second_ran.load());
}

TEST(JobPoolTest, ShutdownRunsQueuedJobsWithTheirFlagRaised) {
  JobPool pool(1, 4);
  Gate gate;
  std::atomic<bool> started{false};
  std::vector<int> flags_seen;
  std::mutex mu;
  ASSERT_TRUE(pool.Submit(1, [&](const std::atomic<bool>& cancel) {
                    started = true;
                    gate.Wait();
                    std::lock_guard<std::mutex> lock(mu);
                    flags_seen.push_back(cancel.load() ? 1 : 0);
                  }).ok());
  ASSERT_TRUE(pool.Submit(2, [&](const std::atomic<bool>& cancel) {
                    std::lock_guard<std::mutex> lock(mu);
                    flags_seen.push_back(cancel.load() ? 1 : 0);
                  }).ok());
  WaitUntil([&] { return started.load(); });
  std::thread stopper([&] { pool.Shutdown(); });
  // Shutdown raises the flags first, then waits for the running job.
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  gate.Open();
  stopper.join();
  EXPECT_EQ(flags_seen, (std::vector<int>{1, 1}));
  EXPECT_EQ(pool.Submit(3, [](const std::atomic<bool>&) {}).code(),
            absl::StatusCode::kUnavailable);
}

}  // namespace
}  // namespace flatvpr::server
