#include "core/io/nclt.h"

#include <cmath>
#include <filesystem>
#include <string>

#include "gtest/gtest.h"

namespace flatvpr::io {
namespace {

TEST(NcltGroundTruth, ParsesHeaderlessRowsSkippingLeadingNaNRows) {
  const std::string text =
      "1326030975726043,nan,nan,nan,nan,nan,nan\n"
      "1326030975826043,nan,nan,nan,nan,nan,nan\n"
      "1326030975926043,-0.5,1.25,0.1,0.01,0.02,-1.5\n"
      "1326030976026043,-0.4,1.3,0.1,0.01,0.02,-1.4\n";
  absl::StatusOr<NcltTrack> track = ParseNcltGroundTruthCsv(text, "groundtruth.csv");
  ASSERT_TRUE(track.ok()) << track.status();
  EXPECT_EQ(track->skipped_nan_rows, 2);
  ASSERT_EQ(track->poses.size(), 2u);
  EXPECT_DOUBLE_EQ(track->timestamps_s[0], 1326030975.926043);
  EXPECT_EQ(track->poses[0].x_m, -0.5);
  EXPECT_EQ(track->poses[0].y_m, 1.25);
  EXPECT_EQ(track->poses[0].theta_rad, -1.5);  // yaw, not z/roll/pitch
  EXPECT_EQ(track->poses[1].theta_rad, -1.4);
}

TEST(NcltGroundTruth, AcceptsAHeaderRow) {
  absl::StatusOr<NcltTrack> track =
      ParseNcltGroundTruthCsv("utime,x,y,z,roll,pitch,yaw\n1000000,1,2,3,4,5,6\n", "gt.csv");
  ASSERT_TRUE(track.ok()) << track.status();
  ASSERT_EQ(track->poses.size(), 1u);
  EXPECT_EQ(track->timestamps_s[0], 1.0);
  EXPECT_EQ(track->poses[0].theta_rad, 6.0);
  EXPECT_EQ(track->skipped_nan_rows, 0);
}

TEST(NcltGroundTruth, MalformedRowsAreInvalidArgumentNamingTheLine) {
  const absl::Status columns = ParseNcltGroundTruthCsv("1,2,3,4,5,6,7\n2,2,3\n", "gt.csv").status();
  EXPECT_EQ(columns.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(columns.message().find("gt.csv' line 2"), absl::string_view::npos) << columns;
  EXPECT_EQ(ParseNcltGroundTruthCsv("1,2,3,4,5,6,7\n2,2,x,4,5,6,7\n", "gt.csv").status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ParseNcltGroundTruthCsv("1,2,3,4,5,6,7\n1,2,3,4,5,6,7\n", "gt.csv").status().code(),
            absl::StatusCode::kInvalidArgument);  // duplicate utime
  EXPECT_EQ(ParseNcltGroundTruthCsv("1,inf,3,4,5,6,7\n", "gt.csv").status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(NcltGroundTruth, OnlyNaNRowsIsInvalidArgument) {
  EXPECT_EQ(ParseNcltGroundTruthCsv("1,nan,nan,nan,nan,nan,nan\n", "gt.csv").status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(NcltGroundTruth, MissingFileIsNotFound) {
  EXPECT_EQ(ReadNcltGroundTruthCsv("/nonexistent/groundtruth.csv").status().code(),
            absl::StatusCode::kNotFound);
}

TEST(Nclt1Hz, FindsColumnsByNameAndSkipsRowsWithNaNPoses) {
  const std::string text =
      "gps_x,t_s,gt_yaw_rad,gt_y_east_m,gt_x_north_m\n"
      "nan,1,0.5,20,10\n"
      "3,2,nan,21,11\n"
      "nan,3,0.7,22,12\n";
  absl::StatusOr<NcltTrack> track = ParseNclt1HzCsv(text, "1hz.csv");
  ASSERT_TRUE(track.ok()) << track.status();
  EXPECT_EQ(track->skipped_nan_rows, 1);
  ASSERT_EQ(track->poses.size(), 2u);
  EXPECT_EQ(track->timestamps_s[1], 3.0);
  EXPECT_EQ(track->poses[1].x_m, 12.0);
  EXPECT_EQ(track->poses[1].y_m, 22.0);
  EXPECT_EQ(track->poses[1].theta_rad, 0.7);
}

TEST(Nclt1Hz, WheelSpeedsOnRequestCountAsUsedFields) {
  const std::string text =
      "t_s,wheel_v_left_mps,gt_x_north_m,gt_y_east_m,gt_yaw_rad,wheel_v_right_mps\n"
      "1,0.5,10,20,0.1,0.6\n"
      "2,nan,11,21,0.2,0.7\n"
      "3,0.8,12,22,0.3,0.9\n";
  // Without the option the NaN wheel speed is not a used field: three rows.
  absl::StatusOr<NcltTrack> poses_only = ParseNclt1HzCsv(text, "1hz.csv");
  ASSERT_TRUE(poses_only.ok()) << poses_only.status();
  EXPECT_EQ(poses_only->poses.size(), 3u);
  EXPECT_TRUE(poses_only->wheel_left_mps.empty());
  absl::StatusOr<NcltTrack> track =
      ParseNclt1HzCsv(text, "1hz.csv", Nclt1HzOptions{.wheel_speeds = true});
  ASSERT_TRUE(track.ok()) << track.status();
  EXPECT_EQ(track->skipped_nan_rows, 1);
  ASSERT_EQ(track->poses.size(), 2u);
  EXPECT_EQ(track->wheel_left_mps, (std::vector<double>{0.5, 0.8}));
  EXPECT_EQ(track->wheel_right_mps, (std::vector<double>{0.6, 0.9}));
  EXPECT_EQ(track->poses[1].x_m, 12.0);
  const absl::Status missing = ParseNclt1HzCsv("t_s,gt_x_north_m,gt_y_east_m,gt_yaw_rad\n1,2,3,4\n",
                                               "1hz.csv", Nclt1HzOptions{.wheel_speeds = true})
                                   .status();
  EXPECT_EQ(missing.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(missing.message().find("wheel_v_left_mps"), absl::string_view::npos) << missing;
}

TEST(Nclt1Hz, MissingColumnIsInvalidArgument) {
  const absl::Status status =
      ParseNclt1HzCsv("t_s,gt_x_north_m,gt_y_east_m\n1,2,3\n", "1hz.csv").status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("gt_yaw_rad"), absl::string_view::npos) << status;
}

TEST(Nclt1Hz, WrongColumnCountAndUnsortedTimesAreInvalidArgument) {
  const std::string header = "t_s,gt_x_north_m,gt_y_east_m,gt_yaw_rad\n";
  EXPECT_EQ(ParseNclt1HzCsv(header + "1,2,3\n", "1hz.csv").status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ParseNclt1HzCsv(header + "2,2,3,4\n1,2,3,4\n", "1hz.csv").status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(Nclt1Hz, ReadsTheShared20130110Session) {
  const std::filesystem::path path =
      std::filesystem::path(FLATVPR_SHARED_DIR) / "data" / "nclt_1hz" / "nclt_2013-01-10_1hz.csv";
  if (!std::filesystem::exists(path)) GTEST_SKIP() << "no shared data at " << path;
  absl::StatusOr<NcltTrack> track = ReadNclt1HzCsv(path.string());
  ASSERT_TRUE(track.ok()) << track.status();
  // 1025 data rows (shared/data/SOURCES.md), one per second.
  EXPECT_EQ(track->poses.size() + track->skipped_nan_rows, 1025u);
  EXPECT_EQ(track->skipped_nan_rows, 0);
  EXPECT_EQ(track->timestamps_s.front(), 1.0);
  EXPECT_EQ(track->timestamps_s[1] - track->timestamps_s[0], 1.0);
  // First row of the file.
  EXPECT_EQ(track->poses[0].x_m, 75.828636);
  EXPECT_EQ(track->poses[0].y_m, 107.724783);
  EXPECT_EQ(track->poses[0].theta_rad, -0.147634391);
  // A Segway at walking pace: no step between seconds beyond a few metres.
  for (size_t i = 1; i < track->poses.size(); ++i) {
    const double step = std::hypot(track->poses[i].x_m - track->poses[i - 1].x_m,
                                   track->poses[i].y_m - track->poses[i - 1].y_m);
    ASSERT_LT(step, 5.0) << "row " << i;
  }
}

}  // namespace
}  // namespace flatvpr::io
