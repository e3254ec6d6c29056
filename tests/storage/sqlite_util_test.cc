#include "storage/sqlite_util.h"

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <string>

namespace flatvpr::storage::internal {
namespace {

TEST(SqliteStatus, TranslatesEachCodeFamily) {
  struct Case {
    int rc;
    absl::StatusCode code;
  };
  const Case cases[] = {
      {SQLITE_OK, absl::StatusCode::kOk},
      {SQLITE_DONE, absl::StatusCode::kOk},
      {SQLITE_BUSY, absl::StatusCode::kUnavailable},
      {SQLITE_BUSY_SNAPSHOT, absl::StatusCode::kUnavailable},
      {SQLITE_LOCKED, absl::StatusCode::kUnavailable},
      {SQLITE_CONSTRAINT_UNIQUE, absl::StatusCode::kAlreadyExists},
      {SQLITE_CONSTRAINT_PRIMARYKEY, absl::StatusCode::kAlreadyExists},
      {SQLITE_CONSTRAINT_FOREIGNKEY, absl::StatusCode::kFailedPrecondition},
      {SQLITE_CONSTRAINT_CHECK, absl::StatusCode::kInvalidArgument},
      {SQLITE_CORRUPT, absl::StatusCode::kDataLoss},
      {SQLITE_NOTADB, absl::StatusCode::kDataLoss},
      {SQLITE_FULL, absl::StatusCode::kResourceExhausted},
      {SQLITE_READONLY, absl::StatusCode::kFailedPrecondition},
      {SQLITE_PERM, absl::StatusCode::kPermissionDenied},
      {SQLITE_CANTOPEN, absl::StatusCode::kUnavailable},
      {SQLITE_IOERR_WRITE, absl::StatusCode::kUnavailable},
      {SQLITE_MISUSE, absl::StatusCode::kInternal},
  };
  for (const Case& c : cases) {
    EXPECT_EQ(SqliteStatus(c.rc, "storing session 7").code(), c.code) << "rc " << c.rc;
  }
}

TEST(SqliteStatus, MessageNamesTheContextAndCarriesNoSql) {
  const absl::Status status = SqliteStatus(SQLITE_BUSY, "storing session 7");
  EXPECT_EQ(status.message(), "storing session 7: database is locked");
}

class SqliteUtilTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_EQ(sqlite3_open(":memory:", &db_), SQLITE_OK);
    sqlite3_extended_result_codes(db_, 1);
    ASSERT_TRUE(Execute(db_,
                        "PRAGMA foreign_keys = ON;"
                        "CREATE TABLE parent (id INTEGER PRIMARY KEY, name TEXT UNIQUE);"
                        "CREATE TABLE child (parent_id INTEGER REFERENCES parent(id), b BLOB);",
                        "setup")
                    .ok());
  }
  void TearDown() override { sqlite3_close(db_); }
  int64_t Count(const char* table) {
    absl::StatusOr<Statement> s =
        Statement::Prepare(db_, (std::string("SELECT count(*) FROM ") + table).c_str());
    EXPECT_TRUE(s.ok());
    EXPECT_TRUE(*s->Step("count"));
    return s->ColumnInt64(0);
  }
  sqlite3* db_ = nullptr;
};

TEST_F(SqliteUtilTest, ConstraintViolationsAreTranslated) {
  absl::StatusOr<Statement> insert =
      Statement::Prepare(db_, "INSERT INTO parent (name) VALUES (?)");
  ASSERT_TRUE(insert.ok());
  insert->BindText(1, "a");
  ASSERT_TRUE(insert->Run("adding parent").ok());
  insert->Reset();
  insert->BindText(1, "a");
  const absl::Status duplicate = insert->Run("adding parent");
  EXPECT_EQ(duplicate.code(), absl::StatusCode::kAlreadyExists);
  EXPECT_EQ(duplicate.message().find("INSERT"), std::string::npos) << duplicate;

  absl::StatusOr<Statement> orphan =
      Statement::Prepare(db_, "INSERT INTO child (parent_id, b) VALUES (?, ?)");
  ASSERT_TRUE(orphan.ok());
  orphan->BindInt64(1, 99);
  orphan->BindBlob(2, "xyz", 3);
  EXPECT_EQ(orphan->Run("adding child").code(), absl::StatusCode::kFailedPrecondition);
}

TEST_F(SqliteUtilTest, TransactionRollsBackUnlessCommitted) {
  {
    Transaction txn(db_);
    ASSERT_TRUE(txn.Begin(Transaction::Mode::kWrite, "t").ok());
    ASSERT_TRUE(Execute(db_, "INSERT INTO parent (name) VALUES ('x')", "t").ok());
  }
  EXPECT_EQ(Count("parent"), 0);
  {
    Transaction txn(db_);
    ASSERT_TRUE(txn.Begin(Transaction::Mode::kWrite, "t").ok());
    ASSERT_TRUE(Execute(db_, "INSERT INTO parent (name) VALUES ('x')", "t").ok());
    ASSERT_TRUE(txn.Commit("t").ok());
  }
  EXPECT_EQ(Count("parent"), 1);
}

TEST_F(SqliteUtilTest, BlobsAndNullsRoundTrip) {
  ASSERT_TRUE(Execute(db_, "INSERT INTO parent (id, name) VALUES (1, 'p')", "t").ok());
  absl::StatusOr<Statement> insert =
      Statement::Prepare(db_, "INSERT INTO child (parent_id, b) VALUES (?, ?)");
  ASSERT_TRUE(insert.ok());
  const std::string bytes("a\0b\xff", 4);
  insert->BindOptionalInt64(1, std::nullopt);
  insert->BindBlob(2, bytes.data(), bytes.size());
  ASSERT_TRUE(insert->Run("t").ok());
  absl::StatusOr<Statement> select = Statement::Prepare(db_, "SELECT parent_id, b FROM child");
  ASSERT_TRUE(select.ok());
  ASSERT_TRUE(*select->Step("t"));
  EXPECT_FALSE(select->ColumnOptionalInt64(0).has_value());
  EXPECT_EQ(select->ColumnBlob(1), bytes);
  EXPECT_FALSE(*select->Step("t"));
}

TEST_F(SqliteUtilTest, BadSqlOfOurOwnIsInternal) {
  EXPECT_EQ(Statement::Prepare(db_, "SELEKT 1").status().code(), absl::StatusCode::kInternal);
}

}  // namespace
}  // namespace flatvpr::storage::internal
