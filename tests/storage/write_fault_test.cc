// Storage-level test of a database whose writes start failing while it is
// open (FlatVPR issue 7): the disk fills up, or the volume is turned
// read-only under the running server (an ext4 "errors=remount-ro", say).
// Linux refuses `mount -o remount,ro` with EBUSY while SQLite holds the
// file open for writing, so this is simulated with SQLite's own hook: a
// test VFS, registered as the default, that forwards every call to the
// platform VFS and, once switched on, fails every write, truncate and sync
// of every file (database, WAL, journal) as the kernel would:
//   kDiskFull       → SQLITE_FULL (what the unix VFS returns for ENOSPC)
//   kReadOnlyVolume → SQLITE_IOERR_WRITE with errno EROFS (what the unix
//                     VFS returns for a write to a read-only volume)
// Checked: the failing write returns a clear status (ResourceExhausted
// "... database or disk is full"; for the read-only volume Unavailable
// "... disk I/O error", or FailedPrecondition "... readonly database" when
// SQLite recorded the EROFS) with no file path, everything stored before reads back
// identically, reads keep working while the fault lasts, writes work again
// once it is lifted, and PRAGMA integrity_check is "ok".
#include <gtest/gtest.h>
#include <sqlite3.h>
#include <stdlib.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "storage/repository.h"
#include "tests/storage/test_session.h"

namespace flatvpr::storage {
namespace {

enum class Fault { kNone, kDiskFull, kReadOnlyVolume };

// The fault VFS. Global because SQLite's VFS callbacks carry no context but
// the sqlite3_vfs itself.
std::atomic<Fault> g_fault{Fault::kNone};
sqlite3_vfs* g_base = nullptr;

// Our file object, with the platform VFS's file right behind it.
struct FaultFile {
  sqlite3_file base;
  sqlite3_file* real() { return reinterpret_cast<sqlite3_file*>(this + 1); }
};
FaultFile* AsFault(sqlite3_file* file) { return reinterpret_cast<FaultFile*>(file); }
sqlite3_file* Real(sqlite3_file* file) { return AsFault(file)->real(); }

// The error a write returns under the current fault, SQLITE_OK without one.
int InjectedError(int io_error) {
  switch (g_fault.load()) {
    case Fault::kNone:
      return SQLITE_OK;
    case Fault::kDiskFull:
      errno = ENOSPC;
      return SQLITE_FULL;
    case Fault::kReadOnlyVolume:
      errno = EROFS;
      return io_error;
  }
  return SQLITE_OK;
}

int FaultClose(sqlite3_file* f) {
  const int rc = Real(f)->pMethods->xClose(Real(f));
  f->pMethods = nullptr;
  return rc;
}
int FaultRead(sqlite3_file* f, void* buffer, int amount, sqlite3_int64 offset) {
  return Real(f)->pMethods->xRead(Real(f), buffer, amount, offset);
}
int FaultWrite(sqlite3_file* f, const void* buffer, int amount, sqlite3_int64 offset) {
  if (const int rc = InjectedError(SQLITE_IOERR_WRITE); rc != SQLITE_OK) return rc;
  return Real(f)->pMethods->xWrite(Real(f), buffer, amount, offset);
}
int FaultTruncate(sqlite3_file* f, sqlite3_int64 size) {
  if (const int rc = InjectedError(SQLITE_IOERR_TRUNCATE); rc != SQLITE_OK) return rc;
  return Real(f)->pMethods->xTruncate(Real(f), size);
}
int FaultSync(sqlite3_file* f, int flags) {
  if (const int rc = InjectedError(SQLITE_IOERR_FSYNC); rc != SQLITE_OK) return rc;
  return Real(f)->pMethods->xSync(Real(f), flags);
}
int FaultFileSize(sqlite3_file* f, sqlite3_int64* size) {
  return Real(f)->pMethods->xFileSize(Real(f), size);
}
int FaultLock(sqlite3_file* f, int level) { return Real(f)->pMethods->xLock(Real(f), level); }
int FaultUnlock(sqlite3_file* f, int level) { return Real(f)->pMethods->xUnlock(Real(f), level); }
int FaultCheckReservedLock(sqlite3_file* f, int* out) {
  return Real(f)->pMethods->xCheckReservedLock(Real(f), out);
}
int FaultFileControl(sqlite3_file* f, int op, void* arg) {
  return Real(f)->pMethods->xFileControl(Real(f), op, arg);
}
int FaultSectorSize(sqlite3_file* f) { return Real(f)->pMethods->xSectorSize(Real(f)); }
int FaultDeviceCharacteristics(sqlite3_file* f) {
  return Real(f)->pMethods->xDeviceCharacteristics(Real(f));
}
int FaultShmMap(sqlite3_file* f, int region, int size, int extend, void volatile** out) {
  return Real(f)->pMethods->xShmMap(Real(f), region, size, extend, out);
}
int FaultShmLock(sqlite3_file* f, int offset, int n, int flags) {
  return Real(f)->pMethods->xShmLock(Real(f), offset, n, flags);
}
void FaultShmBarrier(sqlite3_file* f) { Real(f)->pMethods->xShmBarrier(Real(f)); }
int FaultShmUnmap(sqlite3_file* f, int delete_flag) {
  return Real(f)->pMethods->xShmUnmap(Real(f), delete_flag);
}
int FaultFetch(sqlite3_file* f, sqlite3_int64 offset, int amount, void** out) {
  return Real(f)->pMethods->xFetch(Real(f), offset, amount, out);
}
int FaultUnfetch(sqlite3_file* f, sqlite3_int64 offset, void* page) {
  return Real(f)->pMethods->xUnfetch(Real(f), offset, page);
}

const sqlite3_io_methods kFaultMethods = {
    3,           FaultClose,       FaultRead,        FaultWrite,
    FaultTruncate, FaultSync,      FaultFileSize,    FaultLock,
    FaultUnlock, FaultCheckReservedLock, FaultFileControl, FaultSectorSize,
    FaultDeviceCharacteristics, FaultShmMap, FaultShmLock, FaultShmBarrier,
    FaultShmUnmap, FaultFetch,     FaultUnfetch,
};

int FaultOpen(sqlite3_vfs*, sqlite3_filename name, sqlite3_file* f, int flags, int* out_flags) {
  FaultFile* file = AsFault(f);
  const int rc = g_base->xOpen(g_base, name, file->real(), flags, out_flags);
  // The platform VFS's methods are version 3 on unix; ours forward them all.
  file->base.pMethods = file->real()->pMethods != nullptr ? &kFaultMethods : nullptr;
  return rc;
}
int FaultDelete(sqlite3_vfs*, const char* name, int sync_dir) {
  if (const int rc = InjectedError(SQLITE_IOERR_DELETE); rc != SQLITE_OK) return rc;
  return g_base->xDelete(g_base, name, sync_dir);
}
int FaultAccess(sqlite3_vfs*, const char* name, int flags, int* out) {
  return g_base->xAccess(g_base, name, flags, out);
}
int FaultFullPathname(sqlite3_vfs*, const char* name, int size, char* out) {
  return g_base->xFullPathname(g_base, name, size, out);
}
void* FaultDlOpen(sqlite3_vfs*, const char* name) { return g_base->xDlOpen(g_base, name); }
void FaultDlError(sqlite3_vfs*, int size, char* out) { g_base->xDlError(g_base, size, out); }
void (*FaultDlSym(sqlite3_vfs*, void* handle, const char* symbol))(void) {
  return g_base->xDlSym(g_base, handle, symbol);
}
void FaultDlClose(sqlite3_vfs*, void* handle) { g_base->xDlClose(g_base, handle); }
int FaultRandomness(sqlite3_vfs*, int size, char* out) {
  return g_base->xRandomness(g_base, size, out);
}
int FaultSleep(sqlite3_vfs*, int us) { return g_base->xSleep(g_base, us); }
int FaultCurrentTime(sqlite3_vfs*, double* out) { return g_base->xCurrentTime(g_base, out); }
// What sqlite3_system_errno reports after an I/O error.
int FaultGetLastError(sqlite3_vfs*, int size, char* out) {
  if (g_fault.load() == Fault::kReadOnlyVolume) return EROFS;
  return g_base->xGetLastError != nullptr ? g_base->xGetLastError(g_base, size, out) : 0;
}
int FaultCurrentTimeInt64(sqlite3_vfs*, sqlite3_int64* out) {
  return g_base->xCurrentTimeInt64(g_base, out);
}

// Registers the fault VFS as SQLite's default (once per process).
void RegisterFaultVfs() {
  static sqlite3_vfs vfs = [] {
    g_base = sqlite3_vfs_find(nullptr);
    sqlite3_vfs v{};
    v.iVersion = 2;
    v.szOsFile = static_cast<int>(sizeof(FaultFile)) + g_base->szOsFile;
    v.mxPathname = g_base->mxPathname;
    v.zName = "flatvpr-write-fault";
    v.xOpen = FaultOpen;
    v.xDelete = FaultDelete;
    v.xAccess = FaultAccess;
    v.xFullPathname = FaultFullPathname;
    v.xDlOpen = FaultDlOpen;
    v.xDlError = FaultDlError;
    v.xDlSym = FaultDlSym;
    v.xDlClose = FaultDlClose;
    v.xRandomness = FaultRandomness;
    v.xSleep = FaultSleep;
    v.xCurrentTime = FaultCurrentTime;
    v.xGetLastError = FaultGetLastError;
    v.xCurrentTimeInt64 = FaultCurrentTimeInt64;
    return v;
  }();
  static const int registered = sqlite3_vfs_register(&vfs, /*makeDflt=*/1);
  ASSERT_EQ(registered, SQLITE_OK);
  ASSERT_EQ(sqlite3_vfs_find(nullptr), &vfs);
}

bool SameSession(const Session& a, const Session& b) {
  if (a.num_frames() != b.num_frames() || a.descriptor_dim() != b.descriptor_dim()) return false;
  if (a.timestamps_s != b.timestamps_s || a.odometry.size() != b.odometry.size()) return false;
  for (int i = 0; i < a.num_frames(); ++i) {
    if (a.poses[i].x_m != b.poses[i].x_m || a.poses[i].y_m != b.poses[i].y_m ||
        a.poses[i].theta_rad != b.poses[i].theta_rad) {
      return false;
    }
  }
  return std::memcmp(a.descriptors.data(), b.descriptors.data(),
                     sizeof(float) * a.descriptors.size()) == 0;
}

std::string IntegrityCheck(const std::string& path) {
  sqlite3* db = nullptr;
  std::string result = "cannot open";
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) == SQLITE_OK) {
    sqlite3_stmt* stmt = nullptr;
    if (sqlite3_prepare_v2(db, "PRAGMA integrity_check", -1, &stmt, nullptr) == SQLITE_OK &&
        sqlite3_step(stmt) == SQLITE_ROW) {
      result = reinterpret_cast<const char*>(sqlite3_column_text(stmt, 0));
    }
    sqlite3_finalize(stmt);
  }
  sqlite3_close(db);
  return result;
}

constexpr int kDim = 16;
constexpr int kFrames = 300;

class WriteFaultTest : public testing::TestWithParam<Fault> {
 protected:
  void SetUp() override {
    ASSERT_NO_FATAL_FAILURE(RegisterFaultVfs());
    g_fault = Fault::kNone;
    char pattern[] = "/tmp/flatvpr_write_fault_XXXXXX";
    ASSERT_NE(mkdtemp(pattern), nullptr);
    dir_ = pattern;
    path_ = dir_ + "/flatvpr.db";
  }
  void TearDown() override {
    g_fault = Fault::kNone;
    std::error_code ignored;
    std::filesystem::remove_all(dir_, ignored);
  }

  // The status code and message words a write under the fault must carry.
  void ExpectClearStatus(const absl::Status& status, const char* what) {
    if (GetParam() == Fault::kDiskFull) {
      EXPECT_TRUE(absl::IsResourceExhausted(status)) << what << ": " << status;
      EXPECT_TRUE(absl::StrContains(status.message(), "database or disk is full"))
          << what << ": " << status;
    } else {
      // SQLite records the OS error number (sqlite3_system_errno) only for
      // some failures; when it does, EROFS reads "readonly database"
      // (FailedPrecondition, see RefinedErrorCode), otherwise the write is
      // the generic SQLITE_IOERR: Unavailable "disk I/O error".
      EXPECT_TRUE(absl::IsFailedPrecondition(status) || absl::IsUnavailable(status))
          << what << ": " << status;
      EXPECT_TRUE(absl::StrContains(status.message(), "readonly database") ||
                  absl::StrContains(status.message(), "disk I/O error"))
          << what << ": " << status;
      std::printf("[write-fault] %s on a volume turned read-only: %s\n", what,
                  status.ToString().c_str());
    }
    EXPECT_FALSE(absl::StrContains(status.message(), dir_)) << what << ": " << status;
  }

  std::string dir_;
  std::string path_;
};

TEST_P(WriteFaultTest, FailingWriteIsClearKeepsEarlierDataAndReadsContinue) {
  absl::StatusOr<std::unique_ptr<Repository>> opened = Repository::Open(path_);
  ASSERT_TRUE(opened.ok()) << opened.status();
  Repository& repository = **opened;
  std::vector<Session> stored;
  std::vector<SessionId> ids;
  for (int i = 0; i < 3; ++i) {
    stored.push_back(MakeSession(kFrames, kDim, 10 + i));
    absl::StatusOr<SessionId> id = repository.CreateSession(
        SessionMetadata{"before-" + std::to_string(i), "s", kDim, std::nullopt}, stored.back());
    ASSERT_TRUE(id.ok()) << id.status();
    ids.push_back(*id);
  }

  g_fault = GetParam();
  const Session refused = MakeSession(kFrames, kDim, 99);
  absl::StatusOr<SessionId> failed =
      repository.CreateSession(SessionMetadata{"during", "s", kDim, std::nullopt}, refused);
  ASSERT_FALSE(failed.ok());
  ExpectClearStatus(failed.status(), "CreateSession");
  ExpectClearStatus(repository.DeleteSession(ids[0]), "DeleteSession");
  ExpectClearStatus(repository.CreateJob("build_map", "{}").status(), "CreateJob");

  // Reads while the fault lasts: everything stored before, nothing else.
  absl::StatusOr<std::vector<SessionInfo>> listed = repository.ListSessions();
  ASSERT_TRUE(listed.ok()) << listed.status();
  ASSERT_EQ(listed->size(), stored.size());
  for (size_t i = 0; i < ids.size(); ++i) {
    EXPECT_EQ((*listed)[i].id, ids[i]);
    EXPECT_EQ((*listed)[i].num_frames, kFrames);
    absl::StatusOr<Session> loaded = repository.LoadSession(ids[i]);
    ASSERT_TRUE(loaded.ok()) << loaded.status();
    EXPECT_TRUE(SameSession(*loaded, stored[i])) << "session " << i;
  }

  // The fault lifted: writes work again on the same connection.
  g_fault = Fault::kNone;
  absl::StatusOr<SessionId> after =
      repository.CreateSession(SessionMetadata{"after", "s", kDim, std::nullopt}, refused);
  ASSERT_TRUE(after.ok()) << after.status();
  EXPECT_TRUE(repository.DeleteSession(ids[0]).ok());
  listed = repository.ListSessions();
  ASSERT_TRUE(listed.ok()) << listed.status();
  EXPECT_EQ(listed->size(), stored.size());
  absl::StatusOr<Session> loaded = repository.LoadSession(*after);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_TRUE(SameSession(*loaded, refused));
  opened->reset();
  EXPECT_EQ(IntegrityCheck(path_), "ok");
}

// A fault that lasts until the server is restarted: the database reopens
// with everything acknowledged, and nothing of the refused write.
TEST_P(WriteFaultTest, ReopenAfterTheFaultFindsOnlyAcknowledgedData) {
  const Session kept = MakeSession(kFrames, kDim, 1);
  SessionId kept_id;
  {
    absl::StatusOr<std::unique_ptr<Repository>> opened = Repository::Open(path_);
    ASSERT_TRUE(opened.ok()) << opened.status();
    absl::StatusOr<SessionId> id =
        (*opened)->CreateSession(SessionMetadata{"kept", "s", kDim, std::nullopt}, kept);
    ASSERT_TRUE(id.ok()) << id.status();
    kept_id = *id;
    g_fault = GetParam();
    absl::StatusOr<SessionId> failed = (*opened)->CreateSession(
        SessionMetadata{"refused", "s", kDim, std::nullopt}, MakeSession(kFrames, kDim, 2));
    ASSERT_FALSE(failed.ok());
    ExpectClearStatus(failed.status(), "CreateSession");
  }  // closed while the fault lasts (its checkpoint fails too)
  g_fault = Fault::kNone;
  EXPECT_EQ(IntegrityCheck(path_), "ok");
  absl::StatusOr<std::unique_ptr<Repository>> reopened = Repository::Open(path_);
  ASSERT_TRUE(reopened.ok()) << reopened.status();
  absl::StatusOr<std::vector<SessionInfo>> listed = (*reopened)->ListSessions();
  ASSERT_TRUE(listed.ok()) << listed.status();
  ASSERT_EQ(listed->size(), 1u);
  EXPECT_EQ((*listed)[0].name, "kept");
  absl::StatusOr<Session> loaded = (*reopened)->LoadSession(kept_id);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_TRUE(SameSession(*loaded, kept));
}

INSTANTIATE_TEST_SUITE_P(Faults, WriteFaultTest,
                         testing::Values(Fault::kDiskFull, Fault::kReadOnlyVolume),
                         [](const testing::TestParamInfo<Fault>& info) {
                           return info.param == Fault::kDiskFull ? "DiskFull" : "ReadOnlyVolume";
                         });

}  // namespace
}  // namespace flatvpr::storage
