// Whole-file byte I/O: read a file into memory, write one atomically.
//
// These are the only functions of flatvpr::io that touch the file system
// directly; the format readers (npy, csv, nclt, world_folder) are built on
// them. All functions are thread-compatible (no shared state).
#ifndef FLATVPR_CORE_IO_BINARY_FILE_H_
#define FLATVPR_CORE_IO_BINARY_FILE_H_

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace flatvpr::io {

// Returns the whole content of `path`.
// Errors: NotFound (no such file), PermissionDenied, FailedPrecondition (path
// is a directory), Internal (any other read failure). Messages name the path.
absl::StatusOr<std::string> ReadFileBytes(const std::string& path);

// Replaces `path` with `bytes` atomically: the bytes go to a temporary file in
// the same directory, which is fsync'ed and then renamed over `path`, so a
// reader sees either the old or the new content, never a partial file.
// Errors: NotFound (the directory does not exist), PermissionDenied,
// ResourceExhausted (disk full), Internal (other failures). On error the
// temporary file is removed and `path` is untouched.
absl::Status WriteFileBytesAtomic(const std::string& path, absl::string_view bytes);

// Maps an errno value of a failed file operation on `path` to a Status code
// (ENOENT/ENOTDIR -> NotFound, EACCES/EPERM -> PermissionDenied,
// ENOSPC/EDQUOT -> ResourceExhausted, EISDIR -> FailedPrecondition,
// otherwise Internal), with `what` and strerror in the message.
absl::Status ErrnoToStatus(int errno_value, absl::string_view what, const std::string& path);

}  // namespace flatvpr::io

#endif  // FLATVPR_CORE_IO_BINARY_FILE_H_
