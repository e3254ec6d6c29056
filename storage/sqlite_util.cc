#include "storage/sqlite_util.h"

#include <sqlite3.h>

#include <cerrno>
#include <utility>

#include "absl/strings/str_cat.h"

namespace flatvpr::storage::internal {

absl::Status SqliteStatus(int rc, absl::string_view context) {
  if (rc == SQLITE_OK || rc == SQLITE_ROW || rc == SQLITE_DONE) return absl::OkStatus();
  const std::string message = absl::StrCat(context, ": ", sqlite3_errstr(rc));
  switch (rc & 0xFF) {
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
      return absl::UnavailableError(message);
    case SQLITE_CONSTRAINT:
      if (rc == SQLITE_CONSTRAINT_UNIQUE || rc == SQLITE_CONSTRAINT_PRIMARYKEY) {
        return absl::AlreadyExistsError(message);
      }
      if (rc == SQLITE_CONSTRAINT_FOREIGNKEY) return absl::FailedPreconditionError(message);
      return absl::InvalidArgumentError(message);
    case SQLITE_CORRUPT:
    case SQLITE_NOTADB:
      return absl::DataLossError(message);
    case SQLITE_FULL:
      return absl::ResourceExhaustedError(message);
    case SQLITE_READONLY:
      return absl::FailedPreconditionError(message);
    case SQLITE_PERM:
    case SQLITE_AUTH:
      return absl::PermissionDeniedError(message);
    case SQLITE_CANTOPEN:
    case SQLITE_IOERR:
      return absl::UnavailableError(message);
    default:
      return absl::InternalError(message);
  }
}

int RefinedErrorCode(sqlite3* db, int rc) {
  if ((rc & 0xFF) != SQLITE_IOERR || db == nullptr) return rc;
  switch (sqlite3_system_errno(db)) {
    case EROFS:
      return SQLITE_READONLY;
    case ENOSPC:
    case EDQUOT:
      return SQLITE_FULL;
    default:
      return rc;
  }
}

absl::StatusOr<Statement> Statement::Prepare(sqlite3* db, const char* sql) {
  sqlite3_stmt* stmt = nullptr;
  const int rc = sqlite3_prepare_v2(db, sql, -1, &stmt, nullptr);
  if (rc != SQLITE_OK) {
    sqlite3_finalize(stmt);
    // BUSY/LOCKED can happen while preparing (schema read); keep their code.
    if ((rc & 0xFF) == SQLITE_BUSY || (rc & 0xFF) == SQLITE_LOCKED ||
        (rc & 0xFF) == SQLITE_CORRUPT || (rc & 0xFF) == SQLITE_NOTADB) {
      return SqliteStatus(rc, "preparing a database statement");
    }
    return absl::InternalError(
        absl::StrCat("preparing a database statement: ", sqlite3_errstr(rc)));
  }
  return Statement(db, stmt);
}

Statement::Statement(Statement&& other) noexcept
    : db_(other.db_), stmt_(std::exchange(other.stmt_, nullptr)), bind_rc_(other.bind_rc_) {}

Statement& Statement::operator=(Statement&& other) noexcept {
  if (this != &other) {
    sqlite3_finalize(stmt_);
    db_ = other.db_;
    stmt_ = std::exchange(other.stmt_, nullptr);
    bind_rc_ = other.bind_rc_;
  }
  return *this;
}

Statement::~Statement() { sqlite3_finalize(stmt_); }

namespace {
void KeepFirst(int* first, int rc) {
  if (*first == SQLITE_OK && rc != SQLITE_OK) *first = rc;
}
}  // namespace

void Statement::BindInt64(int index, int64_t value) {
  KeepFirst(&bind_rc_, sqlite3_bind_int64(stmt_, index, value));
}
void Statement::BindDouble(int index, double value) {
  KeepFirst(&bind_rc_, sqlite3_bind_double(stmt_, index, value));
}
void Statement::BindText(int index, std::string_view value) {
  KeepFirst(&bind_rc_, sqlite3_bind_text64(stmt_, index, value.data(), value.size(),
                                           SQLITE_TRANSIENT, SQLITE_UTF8));
}
void Statement::BindBlob(int index, const void* data, size_t size) {
  // A zero-length blob must still be a blob, not NULL: pass a valid pointer.
  static const char kEmpty = 0;
  KeepFirst(&bind_rc_,
            sqlite3_bind_blob64(stmt_, index, size == 0 ? &kEmpty : data, size, SQLITE_STATIC));
}
void Statement::BindNull(int index) { KeepFirst(&bind_rc_, sqlite3_bind_null(stmt_, index)); }
void Statement::BindOptionalInt64(int index, std::optional<int64_t> value) {
  if (value.has_value()) {
    BindInt64(index, *value);
  } else {
    BindNull(index);
  }
}

absl::StatusOr<bool> Statement::Step(absl::string_view context) {
  if (bind_rc_ != SQLITE_OK) return SqliteStatus(bind_rc_, context);
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  return SqliteStatus(RefinedErrorCode(db_, sqlite3_extended_errcode(db_) != SQLITE_OK
                                                ? sqlite3_extended_errcode(db_)
                                                : rc),
                      context);
}

absl::Status Statement::Run(absl::string_view context) {
  absl::StatusOr<bool> row = Step(context);
  if (!row.ok()) return row.status();
  return absl::OkStatus();
}

void Statement::Reset() {
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
  bind_rc_ = SQLITE_OK;
}

int64_t Statement::ColumnInt64(int column) const { return sqlite3_column_int64(stmt_, column); }
double Statement::ColumnDouble(int column) const { return sqlite3_column_double(stmt_, column); }
bool Statement::ColumnIsNull(int column) const {
  return sqlite3_column_type(stmt_, column) == SQLITE_NULL;
}
std::optional<int64_t> Statement::ColumnOptionalInt64(int column) const {
  if (ColumnIsNull(column)) return std::nullopt;
  return ColumnInt64(column);
}
std::string Statement::ColumnText(int column) const {
  const unsigned char* text = sqlite3_column_text(stmt_, column);
  if (text == nullptr) return std::string();
  return std::string(reinterpret_cast<const char*>(text),
                     static_cast<size_t>(sqlite3_column_bytes(stmt_, column)));
}
std::string_view Statement::ColumnBlob(int column) const {
  const void* data = sqlite3_column_blob(stmt_, column);
  const int size = sqlite3_column_bytes(stmt_, column);
  if (data == nullptr || size <= 0) return std::string_view();
  return std::string_view(static_cast<const char*>(data), static_cast<size_t>(size));
}

absl::Status Execute(sqlite3* db, const char* sql, absl::string_view context) {
  const int rc = sqlite3_exec(db, sql, nullptr, nullptr, nullptr);
  if (rc == SQLITE_OK) return absl::OkStatus();
  return SqliteStatus(RefinedErrorCode(db, sqlite3_extended_errcode(db)), context);
}

Transaction::~Transaction() {
  if (active_) sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
}

absl::Status Transaction::Begin(Mode mode, absl::string_view context) {
  const char* sql = mode == Mode::kWrite ? "BEGIN IMMEDIATE" : "BEGIN DEFERRED";
  absl::Status status = Execute(db_, sql, context);
  if (status.ok()) active_ = true;
  return status;
}

absl::Status Transaction::Commit(absl::string_view context) {
  absl::Status status = Execute(db_, "COMMIT", context);
  // A failed COMMIT (e.g. BUSY) leaves the transaction open; the destructor
  // rolls it back.
  if (status.ok()) active_ = false;
  return status;
}

}  // namespace flatvpr::storage::internal
