// flatvpr.v1.EvaluationService: the paper's retrieval protocol (DESIGN.md §5)
// on the server — a stored map against stored query sessions, FlatVPR (the
// map with its adapter) next to the baseline (the same anchors with the
// source session's raw descriptors interpolated, identity adapter).
//
// The call's deadline and cancellation are checked between query sessions
// (DEADLINE_EXCEEDED / CANCELLED). The baseline needs the map's source
// session; for an imported map (no source session) its metrics are empty
// (num_queries = 0).
//
// Thread-safety: handlers run concurrently; shared state is in ServerState.
#ifndef FLATVPR_SERVER_EVALUATION_SERVICE_H_
#define FLATVPR_SERVER_EVALUATION_SERVICE_H_

#include "flatvpr/v1/evaluation.grpc.pb.h"
#include "server/server_state.h"

namespace flatvpr::server {

class EvaluationServiceImpl final : public v1::EvaluationService::Service {
 public:
  explicit EvaluationServiceImpl(ServerState* state) : state_(state) {}

  grpc::Status EvaluateMap(grpc::ServerContext* context, const v1::EvaluateMapRequest* request,
                           v1::EvaluateMapResponse* response) override;

 private:
  ServerState* state_;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_EVALUATION_SERVICE_H_
