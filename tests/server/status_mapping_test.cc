#include "proto/status_mapping.h"

#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

namespace flatvpr {
namespace {

// Every code of google.rpc.Code, as absl and gRPC spell it.
const std::vector<std::pair<absl::StatusCode, grpc::StatusCode>>& AllCodes() {
  static const auto* codes = new std::vector<std::pair<absl::StatusCode, grpc::StatusCode>>{
      {absl::StatusCode::kOk, grpc::StatusCode::OK},
      {absl::StatusCode::kCancelled, grpc::StatusCode::CANCELLED},
      {absl::StatusCode::kUnknown, grpc::StatusCode::UNKNOWN},
      {absl::StatusCode::kInvalidArgument, grpc::StatusCode::INVALID_ARGUMENT},
      {absl::StatusCode::kDeadlineExceeded, grpc::StatusCode::DEADLINE_EXCEEDED},
      {absl::StatusCode::kNotFound, grpc::StatusCode::NOT_FOUND},
      {absl::StatusCode::kAlreadyExists, grpc::StatusCode::ALREADY_EXISTS},
      {absl::StatusCode::kPermissionDenied, grpc::StatusCode::PERMISSION_DENIED},
      {absl::StatusCode::kResourceExhausted, grpc::StatusCode::RESOURCE_EXHAUSTED},
      {absl::StatusCode::kFailedPrecondition, grpc::StatusCode::FAILED_PRECONDITION},
      {absl::StatusCode::kAborted, grpc::StatusCode::ABORTED},
      {absl::StatusCode::kOutOfRange, grpc::StatusCode::OUT_OF_RANGE},
      {absl::StatusCode::kUnimplemented, grpc::StatusCode::UNIMPLEMENTED},
      {absl::StatusCode::kInternal, grpc::StatusCode::INTERNAL},
      {absl::StatusCode::kUnavailable, grpc::StatusCode::UNAVAILABLE},
      {absl::StatusCode::kDataLoss, grpc::StatusCode::DATA_LOSS},
      {absl::StatusCode::kUnauthenticated, grpc::StatusCode::UNAUTHENTICATED},
  };
  return *codes;
}

TEST(StatusMappingTest, CoversAllSeventeenCodes) { EXPECT_EQ(AllCodes().size(), 17u); }

TEST(StatusMappingTest, MapsEveryAbslCodeToItsGrpcCode) {
  for (const auto& [absl_code, grpc_code] : AllCodes()) {
    EXPECT_EQ(ToGrpcCode(absl_code), grpc_code) << absl::StatusCodeToString(absl_code);
  }
}

TEST(StatusMappingTest, MapsEveryGrpcCodeToItsAbslCode) {
  for (const auto& [absl_code, grpc_code] : AllCodes()) {
    EXPECT_EQ(FromGrpcCode(grpc_code), absl_code) << static_cast<int>(grpc_code);
  }
}

TEST(StatusMappingTest, CarriesTheMessageOverForEveryErrorCode) {
  for (const auto& [absl_code, grpc_code] : AllCodes()) {
    if (absl_code == absl::StatusCode::kOk) continue;
    const std::string message = "frame 7: descriptor value 3 is not finite";
    const grpc::Status grpc_status = ToGrpcStatus(absl::Status(absl_code, message));
    EXPECT_EQ(grpc_status.error_code(), grpc_code);
    EXPECT_EQ(grpc_status.error_message(), message);

    const absl::Status back = FromGrpcStatus(grpc_status);
    EXPECT_EQ(back.code(), absl_code);
    EXPECT_EQ(back.message(), message);
  }
}

TEST(StatusMappingTest, OkMapsToOkBothWays) {
  EXPECT_TRUE(ToGrpcStatus(absl::OkStatus()).ok());
  EXPECT_TRUE(FromGrpcStatus(grpc::Status::OK).ok());
}

TEST(StatusMappingTest, CodesOutsideTheKnownSetMapToUnknown) {
  EXPECT_EQ(ToGrpcCode(static_cast<absl::StatusCode>(42)), grpc::StatusCode::UNKNOWN);
  EXPECT_EQ(FromGrpcCode(static_cast<grpc::StatusCode>(42)), absl::StatusCode::kUnknown);
  const grpc::Status status = ToGrpcStatus(absl::Status(static_cast<absl::StatusCode>(42), "odd"));
  EXPECT_EQ(status.error_code(), grpc::StatusCode::UNKNOWN);
  EXPECT_EQ(status.error_message(), "odd");
}

}  // namespace
}  // namespace flatvpr
