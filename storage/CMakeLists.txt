# SQLite persistence of sessions, adapters, maps and jobs (DESIGN.md §9).
# Storage knows core types and SQLite only: never gRPC or protobuf.
find_package(SQLite3 REQUIRED)
find_package(OpenSSL REQUIRED)  # SHA-256 of backups
flatvpr_library(NAME storage
  SOURCES sqlite_util.cc repository.cc backup.cc database_lock.cc
  PUBLIC_DEPS flatvpr::map
  PRIVATE_DEPS SQLite::SQLite3 flatvpr::learn OpenSSL::Crypto)
