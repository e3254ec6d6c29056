// flatvpr.v1.QueryService on gRPC's callback API (the lowest p99 for short
// handlers on this machine, issue 3): QueryPlace (unary, batch),
// QueryPlaceStream (bidirectional, one response per request, in order),
// QueryPlaceSequence (and its stream) and Reconstruct. Handlers run inline on gRPC's callback threads; a query is a
// few hundred microseconds of memory-bound search on a cached LoadedMap.
//
// Thread-safety: handlers run concurrently; loaded maps are immutable and
// shared through ServerState::maps.
#ifndef FLATVPR_SERVER_QUERY_SERVICE_H_
#define FLATVPR_SERVER_QUERY_SERVICE_H_

#include <memory>

#include "absl/status/statusor.h"
#include "flatvpr/v1/queries.grpc.pb.h"
#include "server/loaded_map.h"
#include "server/server_state.h"

namespace flatvpr::server {

// A QueryPlace batch and a Reconstruct request are bounded by ServerLimits
// (max_queries_per_request, max_reconstruct_points; RESOURCE_EXHAUSTED beyond).
// A batch is searched kQueryBlockRows queries at a time, and the call's
// deadline or cancellation is checked between blocks.
inline constexpr int kQueryBlockRows = 256;

// The map ready for queries, from the cache or loaded from storage.
// NotFound for an unknown map; DataLoss for a damaged one.
absl::StatusOr<std::shared_ptr<const LoadedMap>> GetLoadedMap(ServerState* state, int64_t map_id);

// One QueryPlace request answered (validate → rectify → search → convert).
// DeadlineExceeded or Cancelled when `context`'s call ends while it runs.
absl::Status AnswerPlaceQuery(ServerState* state, const grpc::ServerContextBase& context,
                              const v1::QueryPlaceRequest& request,
                              v1::QueryPlaceResponse* response);

// One QueryPlaceSequence request answered (validate → rectify → match the
// sequence over the dense pseudo-descriptors → convert).
absl::Status AnswerPlaceSequenceQuery(ServerState* state,
                                      const v1::QueryPlaceSequenceRequest& request,
                                      v1::QueryPlaceSequenceResponse* response);

class QueryServiceImpl final : public v1::QueryService::CallbackService {
 public:
  explicit QueryServiceImpl(ServerState* state) : state_(state) {}

  grpc::ServerUnaryReactor* QueryPlace(grpc::CallbackServerContext* context,
                                       const v1::QueryPlaceRequest* request,
                                       v1::QueryPlaceResponse* response) override;
  grpc::ServerBidiReactor<v1::QueryPlaceRequest, v1::QueryPlaceResponse>* QueryPlaceStream(
      grpc::CallbackServerContext* context) override;
  grpc::ServerUnaryReactor* QueryPlaceSequence(grpc::CallbackServerContext* context,
                                               const v1::QueryPlaceSequenceRequest* request,
                                               v1::QueryPlaceSequenceResponse* response) override;
  grpc::ServerBidiReactor<v1::QueryPlaceSequenceRequest, v1::QueryPlaceSequenceResponse>*
  QueryPlaceSequenceStream(grpc::CallbackServerContext* context) override;
  grpc::ServerUnaryReactor* Reconstruct(grpc::CallbackServerContext* context,
                                        const v1::ReconstructRequest* request,
                                        v1::ReconstructResponse* response) override;

 private:
  ServerState* state_;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_QUERY_SERVICE_H_
