#include "storage/database_lock.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <string>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"

namespace flatvpr::storage {
namespace {

// The pid the holder wrote, or "unknown".
std::string HolderOf(int fd) {
  char text[32] = {};
  const ssize_t n = pread(fd, text, sizeof(text) - 1, 0);
  int64_t pid = 0;
  if (n > 0 && absl::SimpleAtoi(absl::StripAsciiWhitespace(absl::string_view(text, n)), &pid) &&
      pid > 0) {
    return absl::StrCat(pid);
  }
  return "unknown";
}

}  // namespace

std::string DatabaseLock::LockPathFor(const std::string& database_path) {
  return database_path + ".lock";
}

absl::StatusOr<DatabaseLock> DatabaseLock::Acquire(const std::string& database_path) {
  if (database_path.empty() || database_path == ":memory:") return DatabaseLock();
  const std::string lock_path = LockPathFor(database_path);
  int fd = open(lock_path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  bool writable = true;
  if (fd < 0 && (errno == EROFS || errno == EACCES)) {
    // A read-only volume: an existing lock file can still be locked.
    writable = false;
    fd = open(lock_path.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) return DatabaseLock();  // nothing can write this database: no lock to take
  }
  if (fd < 0) {
    return absl::UnavailableError(absl::StrCat("cannot open the lock file of database ",
                                               database_path, ": ", std::strerror(errno)));
  }
  if (flock(fd, LOCK_EX | LOCK_NB) != 0) {
    const int error = errno;
    const std::string holder = HolderOf(fd);
    close(fd);
    if (error == EWOULDBLOCK) {
      return absl::FailedPreconditionError(absl::StrCat(
          "database ", database_path, " is in use by process ", holder,
          " (another flatvpr-server, or a restore); stop it first or use another --db"));
    }
    return absl::UnavailableError(
        absl::StrCat("cannot lock database ", database_path, ": ", std::strerror(error)));
  }
  if (writable) {
    const std::string pid = absl::StrCat(getpid(), "\n");
    if (ftruncate(fd, 0) != 0 || pwrite(fd, pid.data(), pid.size(), 0) < 0) {
      // The lock holds regardless; only the pid in error messages is lost.
    }
  }
  return DatabaseLock(fd);
}

DatabaseLock::DatabaseLock(DatabaseLock&& other) noexcept : fd_(std::exchange(other.fd_, -1)) {}

DatabaseLock& DatabaseLock::operator=(DatabaseLock&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) close(fd_);
    fd_ = std::exchange(other.fd_, -1);
  }
  return *this;
}

DatabaseLock::~DatabaseLock() {
  if (fd_ >= 0) close(fd_);  // closing the descriptor releases the flock
}

}  // namespace flatvpr::storage
