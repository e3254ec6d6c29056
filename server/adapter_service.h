// flatvpr.v1.AdapterService: starts adapter training jobs and manages stored
// adapters. TrainAdapter validates everything it can before the job is
// queued (sessions exist, one descriptor dimension, parameters), so a job
// fails only for reasons found while it runs.
//
// Thread-safety: handlers run concurrently; shared state is in ServerState.
#ifndef FLATVPR_SERVER_ADAPTER_SERVICE_H_
#define FLATVPR_SERVER_ADAPTER_SERVICE_H_

#include "flatvpr/v1/adapters.grpc.pb.h"
#include "server/server_state.h"

namespace flatvpr::server {

class AdapterServiceImpl final : public v1::AdapterService::Service {
 public:
  explicit AdapterServiceImpl(ServerState* state) : state_(state) {}

  grpc::Status TrainAdapter(grpc::ServerContext* context, const v1::TrainAdapterRequest* request,
                            v1::TrainAdapterResponse* response) override;
  grpc::Status ListAdapters(grpc::ServerContext* context, const v1::ListAdaptersRequest* request,
                            v1::ListAdaptersResponse* response) override;
  grpc::Status GetAdapter(grpc::ServerContext* context, const v1::GetAdapterRequest* request,
                          v1::AdapterInfo* response) override;
  grpc::Status DeleteAdapter(grpc::ServerContext* context,
                             const v1::DeleteAdapterRequest* request,
                             v1::DeleteAdapterResponse* response) override;

 private:
  // The API view of a stored adapter.
  void ToProto(const storage::AdapterInfo& info, v1::AdapterInfo* out) const;

  ServerState* state_;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_ADAPTER_SERVICE_H_
