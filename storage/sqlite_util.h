// Thin RAII wrappers over the SQLite C API used by Repository, and the one
// place where SQLite result codes become absl::Status (STYLE.md: each layer
// translates foreign codes at its own edge).
//
// Thread-safety: none of these types are thread-safe; Repository serialises
// every use of its connection with its mutex.
#ifndef FLATVPR_STORAGE_SQLITE_UTIL_H_
#define FLATVPR_STORAGE_SQLITE_UTIL_H_

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

struct sqlite3;
struct sqlite3_stmt;

namespace flatvpr::storage::internal {

// Translates a SQLite result code (extended codes understood) into a Status
// whose message is "<context>: <SQLite's generic description of the code>" —
// never the SQL text or a file path:
//   SQLITE_BUSY, SQLITE_LOCKED                 → Unavailable
//   SQLITE_CONSTRAINT_UNIQUE / _PRIMARYKEY     → AlreadyExists
//   SQLITE_CONSTRAINT_FOREIGNKEY               → FailedPrecondition
//   other SQLITE_CONSTRAINT                    → InvalidArgument
//   SQLITE_CORRUPT, SQLITE_NOTADB              → DataLoss
//   SQLITE_FULL                                → ResourceExhausted
//   SQLITE_READONLY                            → FailedPrecondition
//   SQLITE_PERM, SQLITE_AUTH                   → PermissionDenied
//   SQLITE_CANTOPEN, SQLITE_IOERR              → Unavailable
//   anything else that is not OK/ROW/DONE      → Internal
// A read-only database is FailedPrecondition, not Unavailable: retrying the
// call cannot help until an operator makes the volume writable again (gRPC's
// status guide), and not PermissionDenied, which a client reads as "your
// credentials lack the right".
absl::Status SqliteStatus(int rc, absl::string_view context);

// The result code of `db`'s last failure, with an I/O error refined by the
// operating system's error number (sqlite3_system_errno): EROFS (the volume
// was turned read-only under the open database) becomes SQLITE_READONLY,
// ENOSPC and EDQUOT become SQLITE_FULL. Other codes are returned unchanged.
int RefinedErrorCode(sqlite3* db, int rc);

// A prepared statement. Move-only; finalised on destruction.
class Statement {
 public:
  // Prepares `sql` (a literal of our own: a failure is Internal).
  static absl::StatusOr<Statement> Prepare(sqlite3* db, const char* sql);

  Statement(Statement&& other) noexcept;
  Statement& operator=(Statement&& other) noexcept;
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  ~Statement();

  // Parameters are 1-based, as in SQLite. Text is copied; a blob must stay
  // alive until the statement is stepped or reset. A bind failure is
  // reported by the next Step/Run.
  void BindInt64(int index, int64_t value);
  void BindDouble(int index, double value);
  void BindText(int index, std::string_view value);
  void BindBlob(int index, const void* data, size_t size);
  void BindNull(int index);
  void BindOptionalInt64(int index, std::optional<int64_t> value);

  // Steps once: true when a row is available, false when done. Errors are
  // translated with SqliteStatus(rc, context).
  absl::StatusOr<bool> Step(absl::string_view context);
  // Steps a statement that returns no rows.
  absl::Status Run(absl::string_view context);
  // Resets for re-execution with new bindings (bindings are cleared).
  void Reset();

  int64_t ColumnInt64(int column) const;
  double ColumnDouble(int column) const;
  bool ColumnIsNull(int column) const;
  std::optional<int64_t> ColumnOptionalInt64(int column) const;
  std::string ColumnText(int column) const;
  // Valid until the next Step/Reset.
  std::string_view ColumnBlob(int column) const;

 private:
  Statement(sqlite3* db, sqlite3_stmt* stmt) : db_(db), stmt_(stmt) {}

  sqlite3* db_ = nullptr;
  sqlite3_stmt* stmt_ = nullptr;
  int bind_rc_ = 0;  // first failed bind, SQLITE_OK when none
};

// Runs statements without results (schema, pragmas).
absl::Status Execute(sqlite3* db, const char* sql, absl::string_view context);

// RAII transaction: rolled back on destruction unless committed, so that
// every early return leaves the database unchanged.
class Transaction {
 public:
  enum class Mode {
    kRead,   // BEGIN DEFERRED: a consistent snapshot for multi-statement reads
    kWrite,  // BEGIN IMMEDIATE: takes the write lock up front (no upgrade deadlock)
  };
  explicit Transaction(sqlite3* db) : db_(db) {}
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;
  ~Transaction();

  absl::Status Begin(Mode mode, absl::string_view context);
  absl::Status Commit(absl::string_view context);

 private:
  sqlite3* db_;
  bool active_ = false;
};

}  // namespace flatvpr::storage::internal

#endif  // FLATVPR_STORAGE_SQLITE_UTIL_H_
