#include "core/io/world_folder.h"

#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <string>

#include "core/io/binary_file.h"
#include "core/io/csv.h"
#include "core/io/npy.h"
#include "core/sim/world.h"
#include "gtest/gtest.h"

namespace flatvpr::io {
namespace {

namespace fs = std::filesystem;

// A fresh empty directory under the test temp dir, removed at the end.
class WorldFolderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) /
           ("world_folder_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  std::string Path(const std::string& relative) const { return (dir_ / relative).string(); }

  fs::path dir_;
};

Session SmallSession(const std::string& name, int frames, int dim, bool with_odometry = true) {
  Session session;
  session.name = name;
  session.descriptors.resize(frames, dim);
  for (int f = 0; f < frames; ++f) {
    session.timestamps_s.push_back(100.0 + 0.5 * f);
    session.poses.push_back({1.0 * f, -0.5 * f, 0.01 * f});
    if (with_odometry) session.odometry.push_back(f == 0 ? Pose2{} : Pose2{1.0, 0.0, 0.01});
    for (int j = 0; j < dim; ++j) session.descriptors(f, j) = 0.1f * f - 0.01f * j;
  }
  return session;
}

void ExpectSameSession(const Session& a, const Session& b) {
  EXPECT_EQ(a.name, b.name);
  ASSERT_EQ(a.num_frames(), b.num_frames());
  EXPECT_EQ(a.timestamps_s, b.timestamps_s);
  ASSERT_EQ(a.descriptors.size(), b.descriptors.size());
  EXPECT_EQ(
      std::memcmp(a.descriptors.data(), b.descriptors.data(), sizeof(float) * a.descriptors.size()),
      0);
  ASSERT_EQ(a.odometry.size(), b.odometry.size());
  for (int f = 0; f < a.num_frames(); ++f) {
    EXPECT_EQ(a.poses[f].x_m, b.poses[f].x_m);
    EXPECT_EQ(a.poses[f].y_m, b.poses[f].y_m);
    EXPECT_EQ(a.poses[f].theta_rad, b.poses[f].theta_rad);
    if (!a.odometry.empty()) {
      EXPECT_EQ(a.odometry[f].x_m, b.odometry[f].x_m);
      EXPECT_EQ(a.odometry[f].theta_rad, b.odometry[f].theta_rad);
    }
  }
}

TEST_F(WorldFolderTest, GeneratedWorldRoundTripsBitExactlyWithLabels) {
  sim::WorldOptions options;
  options.route_length_m = 300.0;
  options.num_sessions = 3;
  options.descriptor_dim = 16;
  options.num_sessions_with_gap = 1;
  options.gap_min_m = 50.0;
  options.gap_max_m = 80.0;
  absl::StatusOr<sim::World> world = sim::GenerateWorld(options);
  ASSERT_TRUE(world.ok()) << world.status();
  ASSERT_TRUE(WriteWorldFolder(dir_.string(), world->sessions, world->season_labels).ok());

  absl::StatusOr<std::vector<Session>> read = ReadWorldFolder(dir_.string());
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_EQ(read->size(), 3u);
  // Date names sort chronologically, so the order is the generator's.
  for (size_t k = 0; k < 3; ++k) ExpectSameSession(world->sessions[k], (*read)[k]);

  absl::StatusOr<std::map<std::string, std::string>> labels = ReadWorldLabels(dir_.string());
  ASSERT_TRUE(labels.ok()) << labels.status();
  ASSERT_EQ(labels->size(), 3u);
  EXPECT_EQ(labels->at(world->sessions[0].name), world->season_labels[0]);
}

TEST_F(WorldFolderTest, SessionsAreSortedByNameAndOdometryIsOptional) {
  ASSERT_TRUE(
      WriteWorldFolder(dir_.string(), {SmallSession("b", 4, 3), SmallSession("a", 2, 3, false)})
          .ok());
  absl::StatusOr<std::vector<Session>> read = ReadWorldFolder(dir_.string());
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_EQ(read->size(), 2u);
  EXPECT_EQ((*read)[0].name, "a");
  EXPECT_TRUE((*read)[0].odometry.empty());
  ExpectSameSession((*read)[1], SmallSession("b", 4, 3));
  absl::StatusOr<std::map<std::string, std::string>> labels = ReadWorldLabels(dir_.string());
  ASSERT_TRUE(labels.ok());
  EXPECT_TRUE(labels->empty());  // no labels.csv written
}

TEST_F(WorldFolderTest, RewritingWithoutOdometryRemovesTheStaleFile) {
  ASSERT_TRUE(WriteSessionFolder(Path("s"), SmallSession("s", 3, 2)).ok());
  ASSERT_TRUE(fs::exists(Path("s/odometry.csv")));
  ASSERT_TRUE(WriteSessionFolder(Path("s"), SmallSession("s", 3, 2, false)).ok());
  EXPECT_FALSE(fs::exists(Path("s/odometry.csv")));
}

TEST_F(WorldFolderTest, MissingFolderIsNotFound) {
  EXPECT_EQ(ReadWorldFolder(Path("absent")).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(ReadSessionFolder(Path("absent")).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(WorldFolderTest, EmptyFolderIsInvalidArgument) {
  ASSERT_TRUE(WriteFileBytesAtomic(Path("README"), "not a session").ok());
  const absl::Status status = ReadWorldFolder(dir_.string()).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("no session"), absl::string_view::npos) << status;
}

TEST_F(WorldFolderTest, MissingDescriptorsIsNotFound) {
  ASSERT_TRUE(WriteSessionFolder(Path("s"), SmallSession("s", 3, 2)).ok());
  fs::remove(Path("s/descriptors.npy"));
  EXPECT_EQ(ReadWorldFolder(dir_.string()).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(WorldFolderTest, DescriptorRowCountMismatchIsInvalidArgument) {
  ASSERT_TRUE(WriteSessionFolder(Path("s"), SmallSession("s", 3, 2)).ok());
  ASSERT_TRUE(WriteNpyMatrix(Path("s/descriptors.npy"), DescriptorMatrix::Zero(4, 2)).ok());
  const absl::Status status = ReadSessionFolder(Path("s")).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("4 rows"), absl::string_view::npos) << status;
}

TEST_F(WorldFolderTest, OdometryRowOrTimestampMismatchIsInvalidArgument) {
  ASSERT_TRUE(WriteSessionFolder(Path("s"), SmallSession("s", 3, 2)).ok());
  ASSERT_TRUE(WriteOdometryCsv(Path("s/odometry.csv"), {100.0, 100.5}, {Pose2{}, Pose2{}}).ok());
  EXPECT_EQ(ReadSessionFolder(Path("s")).status().code(), absl::StatusCode::kInvalidArgument);
  ASSERT_TRUE(
      WriteOdometryCsv(Path("s/odometry.csv"), {100.0, 100.5, 999.0}, {Pose2{}, Pose2{}, Pose2{}})
          .ok());
  EXPECT_EQ(ReadSessionFolder(Path("s")).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(WorldFolderTest, DimensionMismatchAcrossSessionsIsInvalidArgument) {
  ASSERT_TRUE(
      WriteWorldFolder(dir_.string(), {SmallSession("a", 2, 3), SmallSession("b", 2, 4)}).ok());
  const absl::Status status = ReadWorldFolder(dir_.string()).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("dimension"), absl::string_view::npos) << status;
}

TEST_F(WorldFolderTest, SessionWithoutFramesIsInvalidArgument) {
  ASSERT_TRUE(WriteSessionFolder(Path("s"), SmallSession("s", 0, 2, false)).ok());
  EXPECT_EQ(ReadSessionFolder(Path("s")).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(WorldFolderTest, CorruptFilesReportTheReaderErrors) {
  ASSERT_TRUE(WriteSessionFolder(Path("s"), SmallSession("s", 3, 2)).ok());
  ASSERT_TRUE(WriteFileBytesAtomic(Path("s/descriptors.npy"), "garbage").ok());
  EXPECT_EQ(ReadSessionFolder(Path("s")).status().code(), absl::StatusCode::kDataLoss);
  ASSERT_TRUE(WriteFileBytesAtomic(Path("s/poses.csv"), "timestamp,x,y,theta\n0,1,2\n").ok());
  const absl::Status status = ReadSessionFolder(Path("s")).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("poses.csv' line 2"), absl::string_view::npos) << status;
}

TEST_F(WorldFolderTest, WriteRejectsBadNamesLabelsAndInconsistentSessions) {
  EXPECT_EQ(WriteWorldFolder(dir_.string(), {SmallSession("../x", 1, 2)}).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(WriteWorldFolder(dir_.string(), {SmallSession("", 1, 2)}).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(
      WriteWorldFolder(dir_.string(), {SmallSession("a", 1, 2), SmallSession("a", 1, 2)}).code(),
      absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(WriteWorldFolder(dir_.string(), {SmallSession("a", 1, 2)}, {"x", "y"}).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(WriteWorldFolder(dir_.string(), {SmallSession("a", 1, 2)}, {"x,y"}).code(),
            absl::StatusCode::kInvalidArgument);
  Session broken = SmallSession("a", 3, 2);
  broken.timestamps_s.pop_back();
  EXPECT_EQ(WriteSessionFolder(Path("a"), broken).code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(WorldFolderTest, AtomicWriteReplacesContentAndLeavesNoTemporaryFile) {
  ASSERT_TRUE(WriteFileBytesAtomic(Path("f.bin"), std::string("old\0bytes", 9)).ok());
  ASSERT_TRUE(WriteFileBytesAtomic(Path("f.bin"), "new").ok());
  absl::StatusOr<std::string> bytes = ReadFileBytes(Path("f.bin"));
  ASSERT_TRUE(bytes.ok());
  EXPECT_EQ(*bytes, "new");
  int entries = 0;
  for ([[maybe_unused]] const auto& entry : fs::directory_iterator(dir_)) ++entries;
  EXPECT_EQ(entries, 1);
  EXPECT_EQ(WriteFileBytesAtomic(Path("no/such/dir/f.bin"), "x").code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(ReadFileBytes(Path("missing.bin")).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(ReadFileBytes(dir_.string()).status().code(), absl::StatusCode::kFailedPrecondition);
}

}  // namespace
}  // namespace flatvpr::io
