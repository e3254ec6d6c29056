#include "storage/backup.h"

#include <openssl/evp.h>
#include <sqlite3.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string_view>
#include <thread>
#include <vector>

#include <fcntl.h>
#include <unistd.h>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "storage/database_lock.h"
#include "storage/repository.h"
#include "storage/sqlite_util.h"

namespace flatvpr::storage {
namespace {

struct CloseDb {
  void operator()(sqlite3* db) const { sqlite3_close(db); }
};
using DbHandle = std::unique_ptr<sqlite3, CloseDb>;

absl::StatusOr<DbHandle> OpenDb(const std::string& path, int flags, const char* what) {
  sqlite3* raw = nullptr;
  const int rc = sqlite3_open_v2(path.c_str(), &raw, flags, nullptr);
  DbHandle db(raw);
  if (rc != SQLITE_OK) return internal::SqliteStatus(rc, what);
  sqlite3_extended_result_codes(db.get(), 1);
  sqlite3_busy_timeout(db.get(), 5000);
  return db;
}

absl::StatusOr<int> IntPragma(sqlite3* db, const char* sql, const char* what) {
  sqlite3_stmt* statement = nullptr;
  int rc = sqlite3_prepare_v2(db, sql, -1, &statement, nullptr);
  if (rc != SQLITE_OK) return internal::SqliteStatus(rc, what);
  rc = sqlite3_step(statement);
  const int value = rc == SQLITE_ROW ? sqlite3_column_int(statement, 0) : 0;
  sqlite3_finalize(statement);
  if (rc != SQLITE_ROW) return internal::SqliteStatus(rc, what);
  return value;
}

// "ok", or the first problem PRAGMA integrity_check reports.
absl::Status IntegrityCheck(sqlite3* db, const std::string& name) {
  sqlite3_stmt* statement = nullptr;
  int rc = sqlite3_prepare_v2(db, "PRAGMA integrity_check(1)", -1, &statement, nullptr);
  if (rc != SQLITE_OK) {
    return absl::DataLossError(absl::StrCat(name, " is not a readable SQLite database"));
  }
  rc = sqlite3_step(statement);
  std::string result =
      rc == SQLITE_ROW ? reinterpret_cast<const char*>(sqlite3_column_text(statement, 0)) : "";
  sqlite3_finalize(statement);
  if (result != "ok") {
    return absl::DataLossError(absl::StrCat(
        name, " fails its integrity check", result.empty() ? "" : ": ", result.substr(0, 200)));
  }
  return absl::OkStatus();
}

// Copies every page of `source` into `dest` in one step (one read
// transaction on the source: a consistent snapshot), retrying while the
// source is locked, for at most ~10 s.
absl::StatusOr<int> CopyPages(sqlite3* source, sqlite3* dest) {
  sqlite3_backup* backup = sqlite3_backup_init(dest, "main", source, "main");
  if (backup == nullptr) {
    return internal::SqliteStatus(sqlite3_extended_errcode(dest), "starting the backup");
  }
  int rc = SQLITE_OK;
  for (int attempt = 0; attempt < 200; ++attempt) {
    rc = sqlite3_backup_step(backup, -1);
    if (rc != SQLITE_BUSY && rc != SQLITE_LOCKED) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  const int pages = sqlite3_backup_pagecount(backup);
  const int finished = sqlite3_backup_finish(backup);
  if (rc != SQLITE_DONE) return internal::SqliteStatus(rc, "copying the database");
  if (finished != SQLITE_OK) return internal::SqliteStatus(finished, "finishing the backup");
  return pages;
}

absl::Status SyncFile(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY);
  if (fd < 0 || ::fsync(fd) != 0) {
    if (fd >= 0) ::close(fd);
    return absl::InternalError(absl::StrCat("cannot sync ", path));
  }
  ::close(fd);
  return absl::OkStatus();
}

// Copies `source` into a new file `dest_path` via `<dest_path>.partial`:
// integrity-checked, synced, renamed.
absl::StatusOr<BackupInfo> CopyInto(sqlite3* source, const std::string& dest_path) {
  const std::string partial = dest_path + ".partial";
  std::error_code ignored;
  std::filesystem::remove(partial, ignored);
  BackupInfo info;
  {
    FLATVPR_ASSIGN_OR_RETURN(
        DbHandle dest,
        OpenDb(partial, SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, "creating the backup file"));
    absl::StatusOr<int> pages = CopyPages(source, dest.get());
    absl::Status checked = pages.ok() ? IntegrityCheck(dest.get(), "the copy") : pages.status();
    if (checked.ok()) {
      absl::StatusOr<int> version = IntPragma(dest.get(), "PRAGMA user_version", "reading the schema");
      checked = version.status();
      if (version.ok()) info.schema_version = *version;
    }
    if (!checked.ok()) {
      dest.reset();
      std::filesystem::remove(partial, ignored);
      return checked;
    }
    info.pages = *pages;
  }
  FLATVPR_RETURN_IF_ERROR(SyncFile(partial));
  std::filesystem::rename(partial, dest_path, ignored);
  if (ignored) {
    std::filesystem::remove(partial, ignored);
    return absl::InternalError(absl::StrCat("cannot rename the backup onto ", dest_path));
  }
  info.bytes = static_cast<int64_t>(std::filesystem::file_size(dest_path, ignored));
  FLATVPR_ASSIGN_OR_RETURN(info.sha256_hex, FileSha256Hex(dest_path));
  return info;
}

}  // namespace

std::string BackupCopyPath(const std::string& db_path, long pid, int n) {
  return absl::StrCat(db_path, ".backup-", pid, "-", n);
}

RemovedCopies RemoveStaleBackupCopies(const std::string& db_path) {
  RemovedCopies removed;
  if (db_path.empty() || db_path == ":memory:") return removed;
  const std::filesystem::path database(db_path);
  const std::string prefix = database.filename().string() + ".backup-";
  std::error_code error;
  const std::filesystem::path directory =
      database.has_parent_path() ? database.parent_path() : std::filesystem::path(".");
  for (std::filesystem::directory_iterator it(directory, error), end; !error && it != end;
       it.increment(error)) {
    std::string name = it->path().filename().string();
    if (name.compare(0, prefix.size(), prefix) != 0) continue;
    std::string_view rest = std::string_view(name).substr(prefix.size());
    if (rest.size() > 8 && rest.substr(rest.size() - 8) == ".partial") {
      rest.remove_suffix(8);
    }
    // <pid>-<n>: digits, one dash, digits; anything else is not ours.
    const size_t dash = rest.find('-');
    const auto digits = [](std::string_view text) {
      return !text.empty() && text.find_first_not_of("0123456789") == std::string_view::npos;
    };
    if (dash == std::string_view::npos || !digits(rest.substr(0, dash)) ||
        !digits(rest.substr(dash + 1))) {
      continue;
    }
    std::error_code ignored;
    const std::uintmax_t bytes = std::filesystem::file_size(it->path(), ignored);
    if (std::filesystem::remove(it->path(), ignored)) {
      ++removed.files;
      if (bytes != static_cast<std::uintmax_t>(-1)) removed.bytes += static_cast<int64_t>(bytes);
    }
  }
  return removed;
}

absl::StatusOr<std::string> FileSha256Hex(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::InternalError(absl::StrCat("cannot read ", path));
  std::unique_ptr<EVP_MD_CTX, decltype(&EVP_MD_CTX_free)> context(EVP_MD_CTX_new(),
                                                                  &EVP_MD_CTX_free);
  EVP_DigestInit_ex(context.get(), EVP_sha256(), nullptr);
  std::vector<char> buffer(1 << 20);
  while (in) {
    in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
    if (in.gcount() > 0) EVP_DigestUpdate(context.get(), buffer.data(), in.gcount());
  }
  if (in.bad()) return absl::InternalError(absl::StrCat("cannot read ", path));
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int length = 0;
  EVP_DigestFinal_ex(context.get(), digest, &length);
  return absl::BytesToHexString(absl::string_view(reinterpret_cast<char*>(digest), length));
}

absl::StatusOr<BackupInfo> BackupDatabase(const std::string& db_path,
                                          const std::string& dest_path) {
  if (db_path.empty() || db_path == ":memory:") {
    return absl::FailedPreconditionError("an in-memory database cannot be backed up");
  }
  std::error_code ignored;
  if (!std::filesystem::exists(db_path, ignored)) {
    return absl::NotFoundError(absl::StrCat("no database at ", db_path));
  }
  FLATVPR_ASSIGN_OR_RETURN(DbHandle source,
                           OpenDb(db_path, SQLITE_OPEN_READONLY, "opening the database to back up"));
  return CopyInto(source.get(), dest_path);
}

absl::StatusOr<BackupInfo> RestoreDatabase(const std::string& backup_path,
                                           const std::string& db_path) {
  // Held until the copy is in place: no server starts on a half-restored file.
  FLATVPR_ASSIGN_OR_RETURN(const DatabaseLock lock, DatabaseLock::Acquire(db_path));
  std::error_code ignored;
  if (std::filesystem::exists(db_path, ignored)) {
    return absl::AlreadyExistsError(absl::StrCat(
        db_path, " exists; restore into a new path (or move the old database away first)"));
  }
  if (!std::filesystem::exists(backup_path, ignored)) {
    return absl::NotFoundError(absl::StrCat("no backup at ", backup_path));
  }
  absl::StatusOr<DbHandle> source = OpenDb(backup_path, SQLITE_OPEN_READONLY, "opening the backup");
  if (!source.ok()) return absl::DataLossError("the backup is not a SQLite database");
  FLATVPR_RETURN_IF_ERROR(IntegrityCheck(source->get(), "the backup"));
  absl::StatusOr<int> version =
      IntPragma(source->get(), "PRAGMA user_version", "reading the backup's schema");
  if (!version.ok()) return absl::DataLossError("the backup is not a SQLite database");
  if (*version > kSchemaVersion) {
    return absl::FailedPreconditionError(absl::StrCat(
        "the backup has schema version ", *version, ", newer than this build's ", kSchemaVersion));
  }
  return CopyInto(source->get(), db_path);
}

}  // namespace flatvpr::storage
