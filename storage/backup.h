// Online backup and offline restore of the service's SQLite database, with
// SQLite's backup API (https://sqlite.org/backup.html).
//
// BackupDatabase opens its own read-only connection to the live database
// and copies every page in one sqlite3_backup_step(-1), i.e. inside one read
// transaction: the copy is a consistent snapshot of the last committed
// state, and — the database being in WAL mode — the server's writers are not
// blocked while it runs. The copy is written to `<dest>.partial`, checked
// with PRAGMA integrity_check, synced and renamed onto `dest`, so a crash
// never leaves a half-written file under the final name. Its SHA-256 is
// returned to be checked after transfer.
//
// RestoreDatabase does the reverse for a server that is NOT running on
// `db_path`: it takes the database's lock (database_lock.h: refused while a
// server holds it), checks the backup (integrity_check, a schema this build
// knows) and copies it into a new `db_path`, refusing to overwrite an
// existing database.
//
// Thread-safety: free functions; safe to call while other connections
// (another thread or process) use the database.
#ifndef FLATVPR_STORAGE_BACKUP_H_
#define FLATVPR_STORAGE_BACKUP_H_

#include <cstdint>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace flatvpr::storage {

struct BackupInfo {
  int64_t bytes = 0;
  int pages = 0;
  int schema_version = 0;
  std::string sha256_hex;  // of the backup file's bytes
};

// Backs up the database file `db_path` into `dest_path`. FailedPrecondition
// for an in-memory database; NotFound when `db_path` does not exist;
// DataLoss when the copy fails its integrity check; Unavailable when the
// database stays locked; Internal for file errors (naming the file).
absl::StatusOr<BackupInfo> BackupDatabase(const std::string& db_path,
                                          const std::string& dest_path);

// Restores `backup_path` into the new database file `db_path`.
// FailedPrecondition naming the holder's pid while another process holds
// `db_path`'s lock; AlreadyExists when `db_path` exists; DataLoss when the backup is not a
// SQLite database or fails its integrity check; FailedPrecondition when its
// schema is newer than this build's (kSchemaVersion).
absl::StatusOr<BackupInfo> RestoreDatabase(const std::string& backup_path,
                                           const std::string& db_path);

// Where the server puts the snapshot of one Backup call before streaming it:
// "<db_path>.backup-<pid>-<n>" (and its "<…>.partial" while being written).
std::string BackupCopyPath(const std::string& db_path, long pid, int n);

// What RemoveStaleBackupCopies removed.
struct RemovedCopies {
  int files = 0;
  int64_t bytes = 0;
};

// Removes every BackupCopyPath(db_path, *, *) file (and its .partial) left
// by a server that died during a Backup (SIGKILL gives no chance to remove
// it). Call only while holding the database's lock (database_lock.h), so
// that no live server's copy is removed. Files that cannot be removed are
// skipped.
RemovedCopies RemoveStaleBackupCopies(const std::string& db_path);

// SHA-256 of a file's bytes, 64 lowercase hex digits. Internal when it
// cannot be read.
absl::StatusOr<std::string> FileSha256Hex(const std::string& path);

}  // namespace flatvpr::storage

#endif  // FLATVPR_STORAGE_BACKUP_H_
