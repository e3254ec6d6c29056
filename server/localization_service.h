// flatvpr.v1.LocalizationService on gRPC's callback API: Localize, a
// bidirectional stream that owns one particle filter (core/mcl) on a stored
// map. Each message — start, odometry increment, raw descriptor, heading —
// is answered by one response, in order; the filter is created by the start
// and destroyed with the stream. An update of 2,000 particles is a fraction
// of a millisecond (bench/mcl), so handlers run inline on gRPC's callback
// threads, like QueryPlaceStream.
//
// Thread-safety: streams run concurrently; each filter is touched by one
// reactor callback at a time (one message in flight per stream); the map's
// adapter and observation model are immutable and shared.
#ifndef FLATVPR_SERVER_LOCALIZATION_SERVICE_H_
#define FLATVPR_SERVER_LOCALIZATION_SERVICE_H_

#include "flatvpr/v1/localization.grpc.pb.h"
#include "server/server_state.h"

namespace flatvpr::server {

// Particles of one filter and Localize streams open at once are bounded by
// ServerLimits::max_localize_particles and max_localize_streams
// (RESOURCE_EXHAUSTED beyond).
class LocalizationServiceImpl final : public v1::LocalizationService::CallbackService {
 public:
  explicit LocalizationServiceImpl(ServerState* state) : state_(state) {}

  grpc::ServerBidiReactor<v1::LocalizeRequest, v1::LocalizeResponse>* Localize(
      grpc::CallbackServerContext* context) override;

 private:
  ServerState* state_;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_LOCALIZATION_SERVICE_H_
