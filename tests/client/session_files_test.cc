#include "client/session_files.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "core/io/npy.h"

namespace flatvpr::client {
namespace {

namespace fs = std::filesystem;

class SessionFilesTest : public testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("flatvpr_session_files_" +
            std::to_string(::testing::UnitTest::GetInstance()->random_seed()) + "_" +
            testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  static Session MakeSession(const std::string& name, int frames, int dim) {
    Session session;
    session.name = name;
    session.descriptors.resize(frames, dim);
    for (int i = 0; i < frames; ++i) {
      session.timestamps_s.push_back(100.0 + i);
      session.poses.push_back({1.0 * i, 2.0 * i, 0.1 * i});
      for (int j = 0; j < dim; ++j) session.descriptors(i, j) = static_cast<float>(i * dim + j);
    }
    return session;
  }

  void WriteText(const fs::path& path, const std::string& text) {
    std::ofstream out(path);
    out << text;
  }

  fs::path dir_;
};

TEST_F(SessionFilesTest, WorldUploadCarriesLabelsByName) {
  ASSERT_TRUE(io::WriteWorldFolder(dir_.string(), {MakeSession("a", 3, 4), MakeSession("b", 2, 4)},
                                   {"winter", "summer"})
                  .ok());
  absl::StatusOr<std::vector<LabeledSession>> world = ReadWorldForUpload(dir_.string());
  ASSERT_TRUE(world.ok()) << world.status();
  ASSERT_EQ(world->size(), 2u);
  EXPECT_EQ((*world)[0].session.name, "a");
  EXPECT_EQ((*world)[0].label, "winter");
  EXPECT_EQ((*world)[0].session.num_frames(), 3);
  EXPECT_EQ((*world)[1].session.name, "b");
  EXPECT_EQ((*world)[1].label, "summer");
  EXPECT_FLOAT_EQ((*world)[1].session.descriptors(1, 3), 7.0f);
}

TEST_F(SessionFilesTest, SessionFolderTakesItsLabelFromTheParentUnlessGiven) {
  ASSERT_TRUE(io::WriteWorldFolder(dir_.string(), {MakeSession("a", 3, 4)}, {"winter"}).ok());
  absl::StatusOr<LabeledSession> from_parent =
      ReadSessionFolderForUpload((dir_ / "a").string(), "");
  ASSERT_TRUE(from_parent.ok()) << from_parent.status();
  EXPECT_EQ(from_parent->label, "winter");
  absl::StatusOr<LabeledSession> explicit_label =
      ReadSessionFolderForUpload((dir_ / "a").string(), "snow");
  ASSERT_TRUE(explicit_label.ok());
  EXPECT_EQ(explicit_label->label, "snow");
}

TEST_F(SessionFilesTest, NcltGroundTruthPairsRowsWithDescriptors) {
  // Official format: utime (us), x, y, z, roll, pitch, yaw; a leading NaN row is skipped.
  WriteText(dir_ / "gt.csv",
            "nan,nan,nan,nan,nan,nan,nan\n"
            "1000000,1.5,2.5,0,0,0,0.25\n"
            "2000000,3.5,4.5,0,0,0,0.5\n");
  DescriptorMatrix descriptors(2, 3);
  descriptors << 1, 2, 3, 4, 5, 6;
  ASSERT_TRUE(io::WriteNpyMatrix((dir_ / "d.npy").string(), descriptors).ok());
  absl::StatusOr<LabeledSession> read = ReadNcltForUpload(
      (dir_ / "gt.csv").string(), (dir_ / "d.npy").string(), "2012-01-08", "winter");
  ASSERT_TRUE(read.ok()) << read.status();
  EXPECT_EQ(read->session.name, "2012-01-08");
  EXPECT_EQ(read->label, "winter");
  ASSERT_EQ(read->session.num_frames(), 2);
  EXPECT_DOUBLE_EQ(read->session.timestamps_s[1], 2.0);
  EXPECT_DOUBLE_EQ(read->session.poses[0].x_m, 1.5);
  EXPECT_DOUBLE_EQ(read->session.poses[1].theta_rad, 0.5);
  EXPECT_FLOAT_EQ(read->session.descriptors(1, 2), 6.0f);
}

TEST_F(SessionFilesTest, NcltRowCountMismatchIsInvalidArgument) {
  WriteText(dir_ / "gt.csv", "1000000,1,2,0,0,0,0\n2000000,3,4,0,0,0,0\n");
  ASSERT_TRUE(io::WriteNpyMatrix((dir_ / "d.npy").string(), DescriptorMatrix::Ones(3, 2)).ok());
  absl::StatusOr<LabeledSession> read =
      ReadNcltForUpload((dir_ / "gt.csv").string(), (dir_ / "d.npy").string(), "s", "");
  EXPECT_EQ(read.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(read.status().message().find("3 rows"), std::string::npos) << read.status();
}

TEST_F(SessionFilesTest, NcltNeedsAName) {
  EXPECT_EQ(ReadNcltForUpload("x.csv", "x.npy", "", "").status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST_F(SessionFilesTest, MissingWorldIsNotFound) {
  EXPECT_EQ(ReadWorldForUpload((dir_ / "none").string()).status().code(),
            absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace flatvpr::client
