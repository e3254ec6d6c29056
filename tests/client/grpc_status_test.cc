#include "client/grpc_status.h"

#include <gtest/gtest.h>

#include <utility>
#include <vector>

namespace flatvpr::client {
namespace {

TEST(FromGrpcCode, MapsEveryCodeToTheAbslCodeOfTheSameMeaning) {
  const std::vector<std::pair<grpc::StatusCode, absl::StatusCode>> cases = {
      {grpc::StatusCode::OK, absl::StatusCode::kOk},
      {grpc::StatusCode::CANCELLED, absl::StatusCode::kCancelled},
      {grpc::StatusCode::UNKNOWN, absl::StatusCode::kUnknown},
      {grpc::StatusCode::INVALID_ARGUMENT, absl::StatusCode::kInvalidArgument},
      {grpc::StatusCode::DEADLINE_EXCEEDED, absl::StatusCode::kDeadlineExceeded},
      {grpc::StatusCode::NOT_FOUND, absl::StatusCode::kNotFound},
      {grpc::StatusCode::ALREADY_EXISTS, absl::StatusCode::kAlreadyExists},
      {grpc::StatusCode::PERMISSION_DENIED, absl::StatusCode::kPermissionDenied},
      {grpc::StatusCode::RESOURCE_EXHAUSTED, absl::StatusCode::kResourceExhausted},
      {grpc::StatusCode::FAILED_PRECONDITION, absl::StatusCode::kFailedPrecondition},
      {grpc::StatusCode::ABORTED, absl::StatusCode::kAborted},
      {grpc::StatusCode::OUT_OF_RANGE, absl::StatusCode::kOutOfRange},
      {grpc::StatusCode::UNIMPLEMENTED, absl::StatusCode::kUnimplemented},
      {grpc::StatusCode::INTERNAL, absl::StatusCode::kInternal},
      {grpc::StatusCode::UNAVAILABLE, absl::StatusCode::kUnavailable},
      {grpc::StatusCode::DATA_LOSS, absl::StatusCode::kDataLoss},
      {grpc::StatusCode::UNAUTHENTICATED, absl::StatusCode::kUnauthenticated},
  };
  for (const auto& [grpc_code, absl_code] : cases) {
    EXPECT_EQ(FromGrpcCode(grpc_code), absl_code) << static_cast<int>(grpc_code);
    // Both enums follow google.rpc.Code numerically.
    EXPECT_EQ(static_cast<int>(grpc_code), static_cast<int>(absl_code));
  }
}

TEST(FromGrpcCode, UnknownNumericCodeBecomesUnknown) {
  EXPECT_EQ(FromGrpcCode(static_cast<grpc::StatusCode>(42)), absl::StatusCode::kUnknown);
}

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
