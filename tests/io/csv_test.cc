#include "core/io/csv.h"

#include <unistd.h>

#include <filesystem>
#include <string>

#include "gtest/gtest.h"

namespace flatvpr::io {
namespace {

std::string TempPath(const std::string& name) {
  return (std::filesystem::path(::testing::TempDir()) / (name + "_" + std::to_string(::getpid())))
      .string();
}

absl::StatusCode PosesCode(const std::string& text) {
  return ParsePoseCsv(text, kPosesCsvHeader, "poses.csv").status().code();
}

TEST(PosesCsv, WriteThenReadRoundTripsBitExactly) {
  const std::string path = TempPath("poses.csv");
  const std::vector<double> t = {1325980800.123456789, 1325980801.5, 1325980802.0};
  const std::vector<Pose2> poses = {
      {0.1, -2.0 / 3.0, 3.14159}, {1e-12, 12345.678, -0.5}, {-7.0, 0.0, 1.0 / 7.0}};
  ASSERT_TRUE(WritePosesCsv(path, t, poses).ok());
  absl::StatusOr<TimedPoses> read = ReadPosesCsv(path);
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_EQ(read->poses.size(), 3u);
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(read->timestamps_s[i], t[i]);
    EXPECT_EQ(read->poses[i].x_m, poses[i].x_m);
    EXPECT_EQ(read->poses[i].y_m, poses[i].y_m);
    EXPECT_EQ(read->poses[i].theta_rad, poses[i].theta_rad);
  }
  std::filesystem::remove(path);
}

TEST(OdometryCsv, WriteThenReadRoundTripsAndUsesItsHeader) {
  const std::string path = TempPath("odometry.csv");
  ASSERT_TRUE(WriteOdometryCsv(path, {0.0, 1.0}, {{0, 0, 0}, {1.01, -0.02, 0.003}}).ok());
  absl::StatusOr<TimedPoses> read = ReadOdometryCsv(path);
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_EQ(read->poses[1].x_m, 1.01);
  EXPECT_EQ(read->poses[1].theta_rad, 0.003);
  // An odometry file is not a poses file.
  EXPECT_EQ(ReadPosesCsv(path).status().code(), absl::StatusCode::kInvalidArgument);
  std::filesystem::remove(path);
}

TEST(PosesCsv, AcceptsCrLfBlankLinesAndBlanksAroundNumbers) {
  absl::StatusOr<TimedPoses> read = ParsePoseCsv(
      "timestamp,x,y,theta\r\n0, 1.5 ,2,3\r\n\r\n1,4,5,-6e-1\r\n", kPosesCsvHeader, "p.csv");
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_EQ(read->poses.size(), 2u);
  EXPECT_EQ(read->poses[0].x_m, 1.5);
  EXPECT_EQ(read->poses[1].theta_rad, -0.6);
}

TEST(PosesCsv, HeaderOnlyGivesNoRows) {
  absl::StatusOr<TimedPoses> read = ParsePoseCsv("timestamp,x,y,theta\n", kPosesCsvHeader, "p.csv");
  ASSERT_TRUE(read.ok());
  EXPECT_TRUE(read->poses.empty());
}

TEST(PosesCsv, MissingFileIsNotFound) {
  EXPECT_EQ(ReadPosesCsv("/nonexistent/poses.csv").status().code(), absl::StatusCode::kNotFound);
}

TEST(PosesCsv, BadHeaderIsInvalidArgumentOnLine1) {
  const absl::Status status =
      ParsePoseCsv("t,x,y,yaw\n0,1,2,3\n", kPosesCsvHeader, "p.csv").status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("p.csv' line 1"), absl::string_view::npos) << status;
  EXPECT_EQ(PosesCode(""), absl::StatusCode::kInvalidArgument);
}

TEST(PosesCsv, WrongColumnCountIsInvalidArgumentNamingTheLine) {
  const absl::Status status =
      ParsePoseCsv("timestamp,x,y,theta\n0,1,2,3\n1,2,3\n", kPosesCsvHeader, "p.csv").status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("line 3"), absl::string_view::npos) << status;
  EXPECT_EQ(PosesCode("timestamp,x,y,theta\n0,1,2,3,4\n"), absl::StatusCode::kInvalidArgument);
}

TEST(PosesCsv, NonNumericFieldIsInvalidArgument) {
  const absl::Status status =
      ParsePoseCsv("timestamp,x,y,theta\n0,1,abc,3\n", kPosesCsvHeader, "p.csv").status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("line 2 column 3"), absl::string_view::npos) << status;
  EXPECT_EQ(PosesCode("timestamp,x,y,theta\n0,1,2.5.1,3\n"), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(PosesCode("timestamp,x,y,theta\n0,1,,3\n"), absl::StatusCode::kInvalidArgument);
}

TEST(PosesCsv, NaNAndInfAreInvalidArgument) {
  const absl::Status status =
      ParsePoseCsv("timestamp,x,y,theta\n0,1,2,3\n1,nan,2,3\n", kPosesCsvHeader, "p.csv").status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("line 3"), absl::string_view::npos) << status;
  EXPECT_NE(status.message().find("not finite"), absl::string_view::npos) << status;
  EXPECT_EQ(PosesCode("timestamp,x,y,theta\n0,1,2,inf\n"), absl::StatusCode::kInvalidArgument);
}

TEST(PosesCsv, UnsortedOrDuplicateTimestampsAreInvalidArgument) {
  const absl::Status duplicate =
      ParsePoseCsv("timestamp,x,y,theta\n0,1,2,3\n0,1,2,3\n", kPosesCsvHeader, "p.csv").status();
  EXPECT_EQ(duplicate.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(duplicate.message().find("duplicates"), absl::string_view::npos) << duplicate;
  const absl::Status unsorted =
      ParsePoseCsv("timestamp,x,y,theta\n5,1,2,3\n4,1,2,3\n", kPosesCsvHeader, "p.csv").status();
  EXPECT_EQ(unsorted.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(unsorted.message().find("line 3"), absl::string_view::npos) << unsorted;
}

TEST(PosesCsv, WriteWithMismatchedLengthsIsInvalidArgument) {
  EXPECT_EQ(WritePosesCsv(TempPath("bad.csv"), {0.0, 1.0}, {Pose2{}}).code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::io
