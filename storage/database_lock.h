// One process owns a database: an exclusive advisory lock (flock) on the
// file "<database>.lock" beside it, taken before the database is opened and
// held for the owner's life. A second flatvpr-server on the same database,
// or a restore into it, fails at once with a message naming the database
// and the pid of the holder (which the holder writes into the lock file).
//
// The lock file is left in place when the owner exits: the lock itself is
// the kernel's and ends with the process (also on SIGKILL), so a stale file
// never blocks anyone. flock locks are independent of the POSIX record locks
// SQLite takes on the database file.
//
// Thread-safety: a DatabaseLock is a move-only value; Acquire may be called
// from any thread.
#ifndef FLATVPR_STORAGE_DATABASE_LOCK_H_
#define FLATVPR_STORAGE_DATABASE_LOCK_H_

#include <string>

#include "absl/status/statusor.h"

namespace flatvpr::storage {

class DatabaseLock {
 public:
  // Locks `database_path` for this process. ":memory:" needs no lock (an
  // empty, released DatabaseLock). FailedPrecondition "database … is in use
  // by process <pid> …" when another process holds it. On a read-only
  // volume where no lock file exists and none can be created, no lock is
  // taken (held() is false): nothing can write that database anyway.
  // Unavailable when the lock file cannot be opened for another reason.
  static absl::StatusOr<DatabaseLock> Acquire(const std::string& database_path);

  DatabaseLock() = default;
  DatabaseLock(DatabaseLock&& other) noexcept;
  DatabaseLock& operator=(DatabaseLock&& other) noexcept;
  DatabaseLock(const DatabaseLock&) = delete;
  DatabaseLock& operator=(const DatabaseLock&) = delete;
  ~DatabaseLock();  // releases

  // True while this process holds the lock.
  bool held() const { return fd_ >= 0; }
  // "<database>.lock".
  static std::string LockPathFor(const std::string& database_path);

 private:
  explicit DatabaseLock(int fd) : fd_(fd) {}
  int fd_ = -1;
};

}  // namespace flatvpr::storage

#endif  // FLATVPR_STORAGE_DATABASE_LOCK_H_
