#include "storage/database_lock.h"

#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "storage/backup.h"

namespace flatvpr::storage {
namespace {

std::string TempPath(const std::string& name) {
  return ::testing::TempDir() + "flatvpr_lock_" + std::to_string(::getpid()) + "_" + name;
}

TEST(DatabaseLockTest, OneHolderAtATimeNamedByItsPid) {
  const std::string db = TempPath("a.db");
  absl::StatusOr<DatabaseLock> first = DatabaseLock::Acquire(db);
  ASSERT_TRUE(first.ok()) << first.status();
  EXPECT_TRUE(first->held());
  // Another open file description (another server) cannot take it.
  absl::StatusOr<DatabaseLock> second = DatabaseLock::Acquire(db);
  ASSERT_FALSE(second.ok());
  EXPECT_EQ(second.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_NE(second.status().message().find(db), std::string::npos) << second.status();
  EXPECT_NE(second.status().message().find(absl::StrCat("process ", ::getpid())),
            std::string::npos)
      << second.status();
  // Released with its holder; the file left behind blocks no one.
  *first = DatabaseLock();
  EXPECT_TRUE(DatabaseLock::Acquire(db).ok());
  EXPECT_TRUE(std::filesystem::exists(DatabaseLock::LockPathFor(db)));
  std::filesystem::remove(DatabaseLock::LockPathFor(db));
  EXPECT_FALSE(DatabaseLock::Acquire(":memory:")->held());
}

TEST(DatabaseLockTest, RestoreIsRefusedWhileTheDatabaseIsHeld) {
  const std::string db = TempPath("held.db");
  absl::StatusOr<DatabaseLock> server = DatabaseLock::Acquire(db);
  ASSERT_TRUE(server.ok());
  absl::StatusOr<BackupInfo> restored = RestoreDatabase(TempPath("missing.backup"), db);
  ASSERT_FALSE(restored.ok());
  EXPECT_EQ(restored.status().code(), absl::StatusCode::kFailedPrecondition) << restored.status();
  EXPECT_FALSE(std::filesystem::exists(db));
  std::filesystem::remove(DatabaseLock::LockPathFor(db));
}

// A server SIGKILLed during a Backup leaves its copy (hundreds of MB)
// beside the database; the next start removes it, and only it.
TEST(BackupCopiesTest, StaleCopiesAreRemovedAndOtherFilesKept) {
  const std::string dir = TempPath("dir");
  std::filesystem::create_directories(dir);
  const std::string db = dir + "/flatvpr.db";
  const auto touch = [](const std::string& path, size_t bytes) {
    std::ofstream(path) << std::string(bytes, 'x');
  };
  touch(BackupCopyPath(db, 4242, 0), 1000);
  touch(BackupCopyPath(db, 4242, 1) + ".partial", 500);
  touch(db + ".backup-mine", 10);          // a user's file: not ours
  touch(db + ".backup-12-x", 10);          // not <pid>-<n>
  touch(dir + "/other.db.backup-1-2", 10);  // another database's
  const RemovedCopies removed = RemoveStaleBackupCopies(db);
  EXPECT_EQ(removed.files, 2);
  EXPECT_EQ(removed.bytes, 1500);
  EXPECT_FALSE(std::filesystem::exists(BackupCopyPath(db, 4242, 0)));
  EXPECT_TRUE(std::filesystem::exists(db + ".backup-mine"));
  EXPECT_TRUE(std::filesystem::exists(db + ".backup-12-x"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/other.db.backup-1-2"));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace flatvpr::storage
