#include "server/admin_service.h"

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "proto/status_mapping.h"
#include "storage/backup.h"

namespace flatvpr::server {
namespace {

// Removes the temporary backup file however the handler ends.
class TemporaryFile {
 public:
  explicit TemporaryFile(std::string path) : path_(std::move(path)) {}
  ~TemporaryFile() {
    std::error_code ignored;
    std::filesystem::remove(path_, ignored);
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

std::atomic<int> backup_counter{0};

}  // namespace

grpc::Status AdminServiceImpl::Backup(grpc::ServerContext* context, const v1::BackupRequest*,
                                      grpc::ServerWriter<v1::BackupChunk>* writer) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "Backup", &ticket); !admit.ok()) {
    return admit;
  }
  // Beside the database, so that the copy stays on its file system.
  const TemporaryFile copy(storage::BackupCopyPath(state_->config.database_path, ::getpid(),
                                                   backup_counter.fetch_add(1)));
  absl::StatusOr<storage::BackupInfo> info =
      storage::BackupDatabase(state_->config.database_path, copy.path());
  if (!info.ok()) {
    // The details name server paths: they go to the log, not to the client.
    spdlog::error("backup failed: {}", info.status().ToString());
    return grpc::Status(ToGrpcStatus(info.status()).error_code(),
                        "the backup failed on the server (see its log)");
  }
  std::ifstream in(copy.path(), std::ios::binary);
  if (!in) return grpc::Status(grpc::StatusCode::INTERNAL, "cannot read the backup copy");
  // Chunks of 1 MiB, or half the message limit when that is smaller.
  std::vector<char> buffer(std::min(kBackupChunkBytes, state_->config.max_message_bytes / 2));
  v1::BackupChunk chunk;
  int64_t sent = 0;
  while (in) {
    in.read(buffer.data(), static_cast<std::streamsize>(buffer.size()));
    const std::streamsize n = in.gcount();
    if (n <= 0) break;
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
    chunk.Clear();
    chunk.set_data(buffer.data(), static_cast<size_t>(n));
    sent += n;
    if (!writer->Write(chunk)) {
      return grpc::Status(grpc::StatusCode::CANCELLED, "client went away");
    }
  }
  if (sent != info->bytes) {
    return grpc::Status(grpc::StatusCode::INTERNAL, "the backup copy changed while being sent");
  }
  chunk.Clear();
  chunk.set_last(true);
  chunk.set_total_bytes(info->bytes);
  chunk.set_sha256(info->sha256_hex);
  chunk.set_schema_version(info->schema_version);
  if (!writer->Write(chunk)) return grpc::Status(grpc::StatusCode::CANCELLED, "client went away");
  spdlog::info("backup: {} bytes, {} pages, sha256 {}", info->bytes, info->pages, info->sha256_hex);
  return grpc::Status::OK;
}

}  // namespace flatvpr::server
