# The tests use the SQLite C API directly (to damage or inspect a database as
# another program would), hence the explicit SQLite::SQLite3.
find_package(SQLite3 REQUIRED)
flatvpr_optional_test(NAME storage_repository_test SOURCES repository_test.cc
  LIBS flatvpr::storage flatvpr::learn SQLite::SQLite3 LABEL medium)
flatvpr_optional_test(NAME storage_sqlite_util_test SOURCES sqlite_util_test.cc
  LIBS flatvpr::storage SQLite::SQLite3 LABEL small)
flatvpr_optional_test(NAME storage_backup_test SOURCES backup_test.cc
  LIBS flatvpr::storage SQLite::SQLite3 LABEL small)
# Disk full / volume turned read-only while the database is open, through a
# fault-injecting SQLite VFS (FlatVPR issue 7).
flatvpr_optional_test(NAME storage_write_fault_test SOURCES write_fault_test.cc
  LIBS flatvpr::storage SQLite::SQLite3 LABEL small)
flatvpr_optional_test(NAME storage_database_lock_test SOURCES database_lock_test.cc
  LIBS flatvpr::storage LABEL small)
