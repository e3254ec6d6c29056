#include "server/job_tracker.h"

#include <chrono>
#include <thread>

#include <gtest/gtest.h>

namespace flatvpr::server {
namespace {

TEST(JobTrackerTest, UpdatesBumpTheVersion) {
  JobTracker tracker;
  tracker.Add(3, "build_map");
  const int64_t v0 = tracker.Get(3)->version;
  tracker.Update(3, [](JobProgress* p) {
    p->state = JobState::kRunning;
    p->epoch = 2;
  });
  auto now = tracker.Get(3);
  ASSERT_TRUE(now.has_value());
  EXPECT_EQ(now->version, v0 + 1);
  EXPECT_EQ(now->state, JobState::kRunning);
  EXPECT_EQ(now->epoch, 2);
  EXPECT_EQ(now->kind, "build_map");
  EXPECT_FALSE(tracker.Get(4).has_value());
}

TEST(JobTrackerTest, WaitForUpdateWakesOnAChange) {
  JobTracker tracker;
  tracker.Add(1, "train_adapter");
  const int64_t v0 = tracker.Get(1)->version;
  std::thread reporter([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    tracker.Update(1, [](JobProgress* p) { p->state = JobState::kSucceeded; });
  });
  auto seen = tracker.WaitForUpdate(1, v0, std::chrono::steady_clock::now() + std::chrono::seconds(30));
  reporter.join();
  ASSERT_TRUE(seen.has_value());
  EXPECT_EQ(seen->state, JobState::kSucceeded);
  EXPECT_GT(seen->version, v0);
}

TEST(JobTrackerTest, WaitForUpdateReturnsTheSameSnapshotAtTheDeadline) {
  JobTracker tracker;
  tracker.Add(1, "train_adapter");
  const int64_t v0 = tracker.Get(1)->version;
  auto seen = tracker.WaitForUpdate(1, v0, std::chrono::steady_clock::now());
  ASSERT_TRUE(seen.has_value());
  EXPECT_EQ(seen->version, v0);
}

TEST(JobTrackerTest, FinalStates) {
  EXPECT_FALSE(storage::IsTerminal(JobState::kQueued));
  EXPECT_FALSE(storage::IsTerminal(JobState::kRunning));
  EXPECT_TRUE(storage::IsTerminal(JobState::kSucceeded));
  EXPECT_TRUE(storage::IsTerminal(JobState::kFailed));
  EXPECT_TRUE(storage::IsTerminal(JobState::kCancelled));
}

}  // namespace
}  // namespace flatvpr::server

namespace flatvpr::server {
namespace {

TEST(JobTrackerTest, ForgetsAllButTheLastFinishedJobs) {
  JobTracker tracker;
  const int64_t total = JobTracker::kKeptFinishedJobs + 10;
  tracker.Add(0, "build_map");  // stays running throughout
  tracker.Update(0, [](JobProgress* p) { p->state = JobState::kRunning; });
  for (int64_t id = 1; id <= total; ++id) {
    tracker.Add(id, "build_map");
    tracker.Update(id, [](JobProgress* p) { p->state = JobState::kSucceeded; });
    // A second terminal update does not count the job twice.
    tracker.Update(id, [](JobProgress* p) { p->message = "done"; });
  }
  EXPECT_TRUE(tracker.Get(0).has_value());  // running jobs are never forgotten
  for (int64_t id = 1; id <= 10; ++id) EXPECT_FALSE(tracker.Get(id).has_value()) << id;
  for (int64_t id = 11; id <= total; ++id) EXPECT_TRUE(tracker.Get(id).has_value()) << id;
}

}  // namespace
}  // namespace flatvpr::server
