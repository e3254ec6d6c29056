// flatvpr.v1.SessionService: upload (client stream, atomic), list, get,
// download (GetSessionFrames, server stream) and delete stored sessions. Thin: validate (proto_convert's SessionAssembler)
// → storage → proto, one status mapping.
//
// Thread-safety: handlers run concurrently on gRPC's threads; all shared
// state is in ServerState.
#ifndef FLATVPR_SERVER_SESSION_SERVICE_H_
#define FLATVPR_SERVER_SESSION_SERVICE_H_

#include "flatvpr/v1/sessions.grpc.pb.h"
#include "server/server_state.h"

namespace flatvpr::server {

// Largest session accepted by UploadSession, in descriptor bytes (4·D·N):
// larger uploads are refused with RESOURCE_EXHAUSTED before they are stored.
inline constexpr int64_t kMaxSessionDescriptorBytes = int64_t{2} << 30;
// Frames per GetSessionFrames message: the default and the largest allowed.
inline constexpr int kDefaultChunkFrames = 1000;
inline constexpr int kMaxChunkFrames = 10000;

class SessionServiceImpl final : public v1::SessionService::Service {
 public:
  explicit SessionServiceImpl(ServerState* state) : state_(state) {}

  grpc::Status UploadSession(grpc::ServerContext* context,
                             grpc::ServerReader<v1::UploadSessionRequest>* reader,
                             v1::UploadSessionResponse* response) override;
  grpc::Status ListSessions(grpc::ServerContext* context, const v1::ListSessionsRequest* request,
                            v1::ListSessionsResponse* response) override;
  grpc::Status GetSession(grpc::ServerContext* context, const v1::GetSessionRequest* request,
                          v1::SessionInfo* response) override;
  grpc::Status DeleteSession(grpc::ServerContext* context,
                             const v1::DeleteSessionRequest* request,
                             v1::DeleteSessionResponse* response) override;
  grpc::Status GetSessionFrames(grpc::ServerContext* context,
                                const v1::GetSessionFramesRequest* request,
                                grpc::ServerWriter<v1::FrameChunk>* writer) override;

 private:
  ServerState* state_;
};

// A stored session's metadata as the API reports it.
void SessionInfoToProto(const storage::SessionInfo& info, v1::SessionInfo* out);

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_SESSION_SERVICE_H_
