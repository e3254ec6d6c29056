// flatvpr.v1.PoseGraphService (pgo.proto): OptimizePoseGraph over a graph
// sent with the request or built from a stored session (odometry edges and
// loop closures proposed by place queries against its own map), solved by
// the core's sparse LM (core/pgo).
//
// The solve is CPU-bound and may take seconds, so the service uses gRPC's
// synchronous API (its own thread pool, like EvaluationService). The core
// solver has no cancellation hook: the call's deadline / cancellation is
// checked before each phase (loading, proposals, solve), and the work of a
// phase is bounded by the limits below.
//
// Thread-safety: handlers run concurrently; they share only ServerState
// (thread-safe) and immutable loaded maps.
#ifndef FLATVPR_SERVER_PGO_SERVICE_H_
#define FLATVPR_SERVER_PGO_SERVICE_H_

#include "flatvpr/v1/pgo.grpc.pb.h"
#include "server/server_state.h"

namespace flatvpr::server {

// A graph's nodes, edges and iterations are bounded by ServerLimits
// (max_pose_graph_nodes/edges/iterations), RESOURCE_EXHAUSTED beyond them: a
// 5,000-node graph with the feature term takes ~0.5 s for 15 iterations, so
// the defaults bound a call to roughly a minute of one core.

class PoseGraphServiceImpl final : public v1::PoseGraphService::Service {
 public:
  explicit PoseGraphServiceImpl(ServerState* state) : state_(state) {}

  grpc::Status OptimizePoseGraph(grpc::ServerContext* context,
                                 const v1::OptimizePoseGraphRequest* request,
                                 v1::OptimizePoseGraphResponse* response) override;

 private:
  ServerState* state_;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_PGO_SERVICE_H_
