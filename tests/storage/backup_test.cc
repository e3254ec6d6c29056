#include "storage/backup.h"

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

#include "storage/repository.h"

namespace flatvpr::storage {
namespace {

namespace fs = std::filesystem;

class BackupTest : public testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("flatvpr_backup_test_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }

  static Session MakeSession(int n, int dim) {
    Session session;
    session.name = "s";
    for (int i = 0; i < n; ++i) {
      session.timestamps_s.push_back(i);
      session.poses.push_back({1.0 * i, 0.5 * i, 0.01 * i});
    }
    session.descriptors = DescriptorMatrix::Random(n, dim);
    return session;
  }

  fs::path dir_;
};

TEST_F(BackupTest, BackupOfALiveDatabaseRestoresToTheSameContents) {
  absl::StatusOr<std::unique_ptr<Repository>> repo = Repository::Open(Path("live.db"));
  ASSERT_TRUE(repo.ok()) << repo.status();
  const Session session = MakeSession(50, 8);
  absl::StatusOr<SessionId> id = (*repo)->CreateSession({"s", "winter", 8, std::nullopt}, session);
  ASSERT_TRUE(id.ok()) << id.status();

  // The repository stays open (WAL, its own connection) during the backup.
  absl::StatusOr<BackupInfo> backup = BackupDatabase(Path("live.db"), Path("b.db"));
  ASSERT_TRUE(backup.ok()) << backup.status();
  EXPECT_EQ(backup->schema_version, kSchemaVersion);
  EXPECT_EQ(backup->bytes, static_cast<int64_t>(fs::file_size(Path("b.db"))));
  EXPECT_EQ(backup->sha256_hex, *FileSha256Hex(Path("b.db")));
  EXPECT_FALSE(fs::exists(Path("b.db.partial")));
  // A write after the backup is not in it.
  ASSERT_TRUE((*repo)->CreateSession({"t", "", 8, std::nullopt}, MakeSession(5, 8)).ok());

  absl::StatusOr<BackupInfo> restored = RestoreDatabase(Path("b.db"), Path("restored.db"));
  ASSERT_TRUE(restored.ok()) << restored.status();
  absl::StatusOr<std::unique_ptr<Repository>> copy = Repository::Open(Path("restored.db"));
  ASSERT_TRUE(copy.ok()) << copy.status();
  absl::StatusOr<std::vector<SessionInfo>> sessions = (*copy)->ListSessions();
  ASSERT_TRUE(sessions.ok());
  ASSERT_EQ(sessions->size(), 1u);
  absl::StatusOr<Session> frames = (*copy)->LoadSession(*id);
  ASSERT_TRUE(frames.ok()) << frames.status();
  EXPECT_TRUE(frames->descriptors == session.descriptors);
  EXPECT_EQ(frames->timestamps_s, session.timestamps_s);
}

TEST_F(BackupTest, RefusesWhatItCannotDoAndWritesNothing) {
  EXPECT_EQ(BackupDatabase(":memory:", Path("m.db")).status().code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(BackupDatabase(Path("absent.db"), Path("m.db")).status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_FALSE(fs::exists(Path("m.db")));

  // Not a database.
  std::ofstream(Path("junk.db")) << "this is not a SQLite file at all, just text";
  EXPECT_EQ(RestoreDatabase(Path("junk.db"), Path("r1.db")).status().code(),
            absl::StatusCode::kDataLoss);
  EXPECT_FALSE(fs::exists(Path("r1.db")));

  // A schema newer than this build's.
  {
    absl::StatusOr<std::unique_ptr<Repository>> repo = Repository::Open(Path("new.db"));
    ASSERT_TRUE(repo.ok());
  }
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(Path("new.db").c_str(), &db), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(db, "PRAGMA user_version = 99", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(db);
  const absl::Status newer = RestoreDatabase(Path("new.db"), Path("r2.db")).status();
  EXPECT_EQ(newer.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(newer.message().find("99"), std::string::npos) << newer;
  EXPECT_FALSE(fs::exists(Path("r2.db")));

  // Over an existing database: refused, the existing file untouched.
  std::ofstream(Path("existing.db")) << "keep me";
  ASSERT_TRUE(Repository::Open(Path("ok.db")).ok());
  EXPECT_EQ(RestoreDatabase(Path("ok.db"), Path("existing.db")).status().code(),
            absl::StatusCode::kAlreadyExists);
  std::ifstream kept(Path("existing.db"));
  std::string text;
  std::getline(kept, text);
  EXPECT_EQ(text, "keep me");
}

}  // namespace
}  // namespace flatvpr::storage
