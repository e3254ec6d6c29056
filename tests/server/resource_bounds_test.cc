// Unit tests of the server's resource bounds: the upload byte budget, the
// idle-stream watchdog, deferred writes and list pages.
#include <chrono>
#include <thread>

#include <gtest/gtest.h>

#include "server/byte_budget.h"
#include "server/deferred_writes.h"
#include "server/paging.h"

namespace flatvpr::server {
namespace {

TEST(ByteBudgetTest, ReservationsGrowWithinTheBudgetAndGiveBackOnDestruction) {
  ByteBudget budget(1000, "max_inflight_upload_bytes");
  ByteBudget::Reservation a = budget.Open();
  ASSERT_TRUE(a.Grow(600).ok());
  {
    ByteBudget::Reservation b = budget.Open();
    ASSERT_TRUE(b.GrowTo(300).ok());
    EXPECT_EQ(budget.held(), 900);
    const absl::Status refused = b.Grow(101);
    EXPECT_EQ(refused.code(), absl::StatusCode::kResourceExhausted);
    EXPECT_NE(refused.message().find("max_inflight_upload_bytes 1000"), std::string::npos)
        << refused;
    EXPECT_EQ(b.bytes(), 300);  // a refused growth holds nothing more
    EXPECT_TRUE(b.GrowTo(200).ok());  // already holds more: nothing to do
    EXPECT_EQ(budget.held(), 900);
  }
  EXPECT_EQ(budget.held(), 600);
  ByteBudget::Reservation moved = std::move(a);
  EXPECT_EQ(budget.held(), 600);
  moved.Release();
  EXPECT_EQ(budget.held(), 0);
}

TEST(DeferredWritesTest, RetriesUntilTheWriteLandsAndDropsWhatNoLongerApplies) {
  DeferredWrites deferred(std::chrono::milliseconds(10));
  int attempts = 0;
  deferred.Add("job 7's final state", [&attempts]() -> absl::Status {
    return ++attempts < 3 ? absl::ResourceExhaustedError("database or disk is full")
                          : absl::OkStatus();
  });
  deferred.Add("map 8's failed state",
               [] { return absl::NotFoundError("map 8 not found"); });  // deleted meanwhile
  deferred.Start();
  for (int i = 0; i < 500 && deferred.pending() > 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  EXPECT_EQ(deferred.pending(), 0u);
  deferred.Stop();
  EXPECT_EQ(attempts, 3);
}

TEST(PagingTest, PagesResumeAfterTheLastIdAndEndWithAnEmptyToken) {
  absl::StatusOr<storage::ListPage> first = PageFromRequest("maps", false, 2, "");
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_EQ(first->limit, 3);  // one more than the page, to know whether more follow
  EXPECT_EQ(first->after_id, 0);
  PageWriter writer("maps", *first, 1 << 20);
  EXPECT_TRUE(writer.Add(4, 100));
  EXPECT_TRUE(writer.Add(9, 100));
  EXPECT_FALSE(writer.Add(12, 100));  // the extra one: the page is full
  const std::string token = writer.next_page_token();
  ASSERT_FALSE(token.empty());
  absl::StatusOr<storage::ListPage> second = PageFromRequest("maps", false, 2, token);
  ASSERT_TRUE(second.ok()) << second.status();
  EXPECT_EQ(second->after_id, 9);
  PageWriter last("maps", *second, 1 << 20);
  EXPECT_TRUE(last.Add(12, 100));
  EXPECT_EQ(last.next_page_token(), "");
  // Jobs page newest first.
  absl::StatusOr<storage::ListPage> jobs = PageFromRequest("jobs", true, 0, PageToken("jobs", 50));
  ASSERT_TRUE(jobs.ok()) << jobs.status();
  EXPECT_EQ(jobs->before_id, 50);
  EXPECT_EQ(jobs->limit, kDefaultPageSize + 1);
  EXPECT_EQ(PageFromRequest("jobs", true, 5000, "")->limit, kMaxPageSize + 1);
}

TEST(PagingTest, BadSizesAndForeignTokensAreInvalidArgument) {
  EXPECT_EQ(PageFromRequest("maps", false, -1, "").status().code(),
            absl::StatusCode::kInvalidArgument);
  for (const std::string& token :
       {std::string("garbage"), PageToken("sessions", 3), PageToken("maps", 0),
        std::string("ZmxhdHZwci5wYWdlLnYxOm1hcHM6eA")}) {  // "…:maps:x"
    const absl::Status status = PageFromRequest("maps", false, 10, token).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << token;
    EXPECT_NE(status.message().find("page_token"), std::string::npos) << status;
  }
}

TEST(PagingTest, APageEndsBeforeItsAnswerOutgrowsTheMessageBudget) {
  absl::StatusOr<storage::ListPage> page = PageFromRequest("sessions", false, 1000, "");
  ASSERT_TRUE(page.ok());
  PageWriter writer("sessions", *page, 4000);  // a 2000-byte page budget
  EXPECT_TRUE(writer.Add(1, 900));
  EXPECT_TRUE(writer.Add(2, 900));
  EXPECT_FALSE(writer.Add(3, 900));
  EXPECT_EQ(PageFromRequest("sessions", false, 1000, writer.next_page_token())->after_id, 2);
  // One object larger than the budget still makes a page on its own.
  PageWriter big("sessions", *page, 4000);
  EXPECT_TRUE(big.Add(1, 10000));
  EXPECT_FALSE(big.Add(2, 1));
}

}  // namespace
}  // namespace flatvpr::server
