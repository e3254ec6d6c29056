#include "client/grpc_status.h"

#include <gtest/gtest.h>

#include <utility>
#include <vector>

namespace flatvpr::client {
namespace {

// The code-by-code mapping itself is tested with the shared unit
// (tests/server/status_mapping_test.cc); here, only what the client adds.
TEST(FromGrpcStatus, KeepsCodeAndMessageOfServerErrors) {
  const absl::Status status =
      FromGrpcStatus(grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, "frame 3: NaN"), "h:1");
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(status.message(), "frame 3: NaN");
}

TEST(FromGrpcStatus, OkStaysOk) { EXPECT_TRUE(FromGrpcStatus(grpc::Status::OK, "h:1").ok()); }

TEST(FromGrpcStatus, ConnectionFailureNamesTheTarget) {
  const absl::Status status = FromGrpcStatus(
      grpc::Status(grpc::StatusCode::UNAVAILABLE, "failed to connect to all addresses"),
      "127.0.0.1:50051");
  EXPECT_EQ(status.code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(status.message(),
            "cannot reach flatvpr-server at 127.0.0.1:50051: failed to connect to all addresses");
}

TEST(FromGrpcStatus, ServerSideUnavailableIsNotRewordedAsConnectionFailure) {
  const absl::Status status =
      FromGrpcStatus(grpc::Status(grpc::StatusCode::UNAVAILABLE, "database busy"), "h:1");
  EXPECT_EQ(status.code(), absl::StatusCode::kUnavailable);
  EXPECT_EQ(status.message(), "database busy");
}

}  // namespace
}  // namespace flatvpr::client
