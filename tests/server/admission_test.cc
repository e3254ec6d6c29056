#include "server/admission.h"

#include <gtest/gtest.h>

#include <utility>
#include <vector>

namespace flatvpr::server {
namespace {

TEST(AdmissionTest, UnaryCallsBeyondTheBoundAreShedWithUnavailable) {
  Admission admission({.max_inflight_requests = 2, .max_open_streams = 8,
                       .max_streams_per_connection = 8});
  absl::StatusOr<Admission::Ticket> a = admission.Enter("ipv4:127.0.0.1:1", "ipv4:127.0.0.1:1", CallKind::kUnary, "A");
  absl::StatusOr<Admission::Ticket> b = admission.Enter("ipv4:127.0.0.1:2", "ipv4:127.0.0.1:2", CallKind::kUnary, "B");
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(admission.inflight_requests(), 2);
  absl::StatusOr<Admission::Ticket> c = admission.Enter("ipv4:127.0.0.1:3", "ipv4:127.0.0.1:3", CallKind::kUnary, "C");
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_NE(c.status().message().find("max_inflight_requests 2"), std::string::npos) << c.status();
  EXPECT_NE(c.status().message().find("C not started"), std::string::npos) << c.status();
  // Streams are counted apart: a full unary gate does not stop them.
  EXPECT_TRUE(admission.Enter("ipv4:127.0.0.1:3", "ipv4:127.0.0.1:3", CallKind::kStream, "S").ok());
  { Admission::Ticket done = *std::move(a); }  // the call ends
  EXPECT_EQ(admission.inflight_requests(), 1);
  EXPECT_TRUE(admission.Enter("ipv4:127.0.0.1:3", "ipv4:127.0.0.1:3", CallKind::kUnary, "C").ok());
  EXPECT_EQ(admission.inflight_requests(), 1);  // that ticket was dropped at once
}

TEST(AdmissionTest, StreamsAreBoundedPerConnectionAndInTotal) {
  Admission admission({.max_inflight_requests = 8, .max_open_streams = 3,
                       .max_streams_per_connection = 2});
  std::vector<Admission::Ticket> held;
  for (int i = 0; i < 2; ++i) {
    absl::StatusOr<Admission::Ticket> t = admission.Enter("peer-a", "peer-a", CallKind::kStream, "Localize");
    ASSERT_TRUE(t.ok()) << t.status();
    held.push_back(*std::move(t));
  }
  absl::StatusOr<Admission::Ticket> third = admission.Enter("peer-a", "peer-a", CallKind::kStream, "Localize");
  ASSERT_FALSE(third.ok());
  EXPECT_EQ(third.status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(third.status().message().find("max_streams_per_connection"), std::string::npos);
  EXPECT_EQ(admission.streams_of("peer-a"), 2);
  // Another connection has its own allowance, up to the server's total.
  absl::StatusOr<Admission::Ticket> other = admission.Enter("peer-b", "peer-b", CallKind::kStream, "X");
  ASSERT_TRUE(other.ok());
  held.push_back(*std::move(other));
  absl::StatusOr<Admission::Ticket> over = admission.Enter("peer-c", "peer-c", CallKind::kStream, "X");
  ASSERT_FALSE(over.ok());
  EXPECT_EQ(over.status().code(), absl::StatusCode::kUnavailable);
  EXPECT_NE(over.status().message().find("max_open_streams 3"), std::string::npos);
  EXPECT_EQ(admission.streams_of("peer-c"), 0);
  // Moving a ticket moves the place; destroying it frees the place once.
  Admission::Ticket moved = std::move(held.front());
  held.erase(held.begin());
  EXPECT_EQ(admission.open_streams(), 3);
  moved = Admission::Ticket();
  EXPECT_EQ(admission.open_streams(), 2);
  EXPECT_EQ(admission.streams_of("peer-a"), 1);
  held.clear();
  EXPECT_EQ(admission.open_streams(), 0);
  EXPECT_EQ(admission.streams_of("peer-a"), 0);
}

// One client (one key, or one IP address without keys) may hold at most
// max_streams_per_client streams however many connections it opens, so the
// server's other clients keep their share (issue 13: 20 idle streams of one
// read key over 3 connections locked every other client out).
TEST(AdmissionTest, StreamsAreBoundedPerClientAcrossItsConnections) {
  Admission admission({.max_inflight_requests = 8, .max_open_streams = 10,
                       .max_streams_per_connection = 2, .max_streams_per_client = 3});
  std::vector<Admission::Ticket> held;
  for (const char* connection : {"ipv4:10.0.0.7:1", "ipv4:10.0.0.7:1", "ipv4:10.0.0.7:2"}) {
    absl::StatusOr<Admission::Ticket> t =
        admission.Enter(connection, "robot-7", CallKind::kStream, "QueryPlaceStream");
    ASSERT_TRUE(t.ok()) << t.status();
    held.push_back(*std::move(t));
  }
  // A fresh connection of the same client: refused, naming the limit.
  absl::StatusOr<Admission::Ticket> fourth =
      admission.Enter("ipv4:10.0.0.7:3", "robot-7", CallKind::kStream, "QueryPlaceStream");
  ASSERT_FALSE(fourth.ok());
  EXPECT_EQ(fourth.status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(fourth.status().message().find("max_streams_per_client"), std::string::npos)
      << fourth.status();
  EXPECT_EQ(admission.streams_of("ipv4:10.0.0.7:3"), 0);  // the refusal left nothing behind
  // Another client is admitted.
  absl::StatusOr<Admission::Ticket> other =
      admission.Enter("ipv4:10.0.0.8:1", "robot-8", CallKind::kStream, "UploadSession");
  ASSERT_TRUE(other.ok()) << other.status();
  EXPECT_EQ(admission.streams_of_client("robot-7"), 3);
  EXPECT_EQ(admission.streams_of_client("robot-8"), 1);
  // Unary calls are not streams: they do not count against the quota.
  EXPECT_TRUE(admission.Enter("ipv4:10.0.0.7:3", "robot-7", CallKind::kUnary, "GetMap").ok());
  held.pop_back();
  EXPECT_EQ(admission.streams_of_client("robot-7"), 2);
  EXPECT_TRUE(
      admission.Enter("ipv4:10.0.0.7:3", "robot-7", CallKind::kStream, "QueryPlaceStream").ok());
}

}  // namespace
}  // namespace flatvpr::server
