// flatvpr.v1.AdminService: online backups (storage/backup.h), streamed to
// the client. Admin role.
//
// Thread-safety: handlers run concurrently; each backup writes its own
// temporary file beside the database and removes it when done.
#ifndef FLATVPR_SERVER_ADMIN_SERVICE_H_
#define FLATVPR_SERVER_ADMIN_SERVICE_H_

#include "flatvpr/v1/admin.grpc.pb.h"
#include "server/server_state.h"

namespace flatvpr::server {

// Bytes per BackupChunk message.
inline constexpr int kBackupChunkBytes = 1 << 20;

class AdminServiceImpl final : public v1::AdminService::Service {
 public:
  explicit AdminServiceImpl(ServerState* state) : state_(state) {}

  grpc::Status Backup(grpc::ServerContext* context, const v1::BackupRequest* request,
                      grpc::ServerWriter<v1::BackupChunk>* writer) override;

 private:
  ServerState* state_;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_ADMIN_SERVICE_H_
