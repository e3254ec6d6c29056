#include "server/query_service.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/learn/adapter_codec.h"
#include "core/map/route.h"
#include "core/mcl/observation_likelihood.h"
#include "server/auth.h"
#include "server/localization_convert.h"
#include "server/proto_convert.h"
#include "server/request_response_reactor.h"
#include "server/stored_json.h"
#include "proto/status_mapping.h"

namespace flatvpr::server {
namespace {

// Arc length of the point of `polyline` nearest to (x, y): the closest point
// of each segment, p = p_i + u·(p_{i+1} − p_i), u = clamp(((q − p_i)·d)/‖d‖², 0, 1),
// and s = s_i + u·(s_{i+1} − s_i) of the nearest.
double NearestArcLength(const map::Route& polyline, double x_m, double y_m) {
  const auto& v = polyline.vertices();
  const auto& s = polyline.arc_lengths_m();
  double best_distance_sq = std::numeric_limits<double>::infinity();
  double best_s = s.front();
  for (size_t i = 0; i + 1 < v.size(); ++i) {
    const double dx = v[i + 1].x_m - v[i].x_m, dy = v[i + 1].y_m - v[i].y_m;
    const double length_sq = dx * dx + dy * dy;
    double u = 0.0;
    if (length_sq > 0.0) {
      u = std::clamp(((x_m - v[i].x_m) * dx + (y_m - v[i].y_m) * dy) / length_sq, 0.0, 1.0);
    }
    const double px = v[i].x_m + u * dx - x_m, py = v[i].y_m + u * dy - y_m;
    const double distance_sq = px * px + py * py;
    if (distance_sq < best_distance_sq) {
      best_distance_sq = distance_sq;
      best_s = s[i] + u * (s[i + 1] - s[i]);
    }
  }
  return best_s;
}

absl::Status AnswerReconstruct(ServerState* state, const v1::ReconstructRequest& request,
                               v1::ReconstructResponse* response) {
  const bool by_arc = request.arc_lengths_m_size() > 0;
  const bool by_position = request.positions_size() > 0;
  if (by_arc == by_position) {
    return absl::InvalidArgumentError("give exactly one of arc_lengths_m and positions");
  }
  const int count = by_arc ? request.arc_lengths_m_size() : request.positions_size();
  const int64_t max_points = state->config.limits.max_reconstruct_points;
  if (count > max_points) {
    return absl::ResourceExhaustedError(
        absl::StrCat(count, " points exceed max_reconstruct_points ", max_points));
  }
  FLATVPR_ASSIGN_OR_RETURN(std::shared_ptr<const LoadedMap> loaded,
                           GetLoadedMap(state, request.map_id()));
  // The descriptors alone take 4·D bytes a point: refuse before computing
  // an answer that could not be sent.
  const int64_t descriptor_bytes = int64_t{count} * loaded->descriptor_dim() * 4;
  if (descriptor_bytes > state->config.max_message_bytes) {
    return absl::ResourceExhaustedError(absl::StrCat(
        count, " points of ", loaded->descriptor_dim(), " floats would be ", descriptor_bytes,
        " bytes, more than the server's message limit of ", state->config.max_message_bytes,
        " bytes (max_message_bytes): ask for at most ",
        state->config.max_message_bytes / (4 * int64_t{loaded->descriptor_dim()} + 64),
        " points per call"));
  }
  const map::SparseMap& sparse = loaded->sparse_map();
  std::vector<double> arc_length_m;
  arc_length_m.reserve(count);
  for (int i = 0; i < count; ++i) {
    if (by_arc) {
      const double s = request.arc_lengths_m(i);
      if (!std::isfinite(s) || s < sparse.start_arc_length_m() || s > sparse.end_arc_length_m()) {
        return absl::InvalidArgumentError(absl::StrCat(
            "arc_lengths_m[", i, "] = ", s, " is outside the map's [",
            sparse.start_arc_length_m(), ", ", sparse.end_arc_length_m(), "] m"));
      }
      arc_length_m.push_back(s);
    } else {
      const v1::Point2& p = request.positions(i);
      if (!std::isfinite(p.x_m()) || !std::isfinite(p.y_m())) {
        return absl::InvalidArgumentError(absl::StrCat("positions[", i, "] is not finite"));
      }
      const double s = NearestArcLength(sparse.polyline(), p.x_m(), p.y_m());
      arc_length_m.push_back(
          std::clamp(s, sparse.start_arc_length_m(), sparse.end_arc_length_m()));
    }
  }
  response->set_descriptor_dim(sparse.descriptor_dim());
  response->set_descriptors_f32(DescriptorsToBytes(sparse.ReconstructAt(arc_length_m)));
  for (double s : arc_length_m) {
    response->add_arc_lengths_m(s);
    PoseToProto(sparse.PoseAt(s), response->add_poses());
  }
  return CheckAnswerSize(*response, state->config.max_message_bytes, "ask for fewer points");
}

// One QueryPlaceStream: each request answered as QueryPlace would.
class QueryStreamReactor final
    : public RequestResponseReactor<v1::QueryPlaceRequest, v1::QueryPlaceResponse> {
 public:
  QueryStreamReactor(ServerState* state, grpc::CallbackServerContext* context)
      : state_(state), context_(context) {
    if (grpc::Status admit = state_->Admit(*context, "QueryPlaceStream", &ticket_); !admit.ok()) {
      Finish(admit);
      return;
    }
    Begin(state_->streams.Register(context));
  }

 private:
  absl::Status Answer(const v1::QueryPlaceRequest& request,
                      v1::QueryPlaceResponse* response) override {
    return AnswerPlaceQuery(state_, *context_, request, response);
  }

  ServerState* state_;
  const grpc::CallbackServerContext* context_;
  Admission::Ticket ticket_;
};

// One QueryPlaceSequenceStream: each request answered as QueryPlaceSequence would.
class SequenceStreamReactor final
    : public RequestResponseReactor<v1::QueryPlaceSequenceRequest,
                                    v1::QueryPlaceSequenceResponse> {
 public:
  SequenceStreamReactor(ServerState* state, grpc::CallbackServerContext* context)
      : state_(state) {
    if (grpc::Status admit = state_->Admit(*context, "QueryPlaceSequenceStream", &ticket_);
        !admit.ok()) {
      Finish(admit);
      return;
    }
    Begin(state_->streams.Register(context));
  }

 private:
  absl::Status Answer(const v1::QueryPlaceSequenceRequest& request,
                      v1::QueryPlaceSequenceResponse* response) override {
    return AnswerPlaceSequenceQuery(state_, request, response);
  }

  ServerState* state_;
  Admission::Ticket ticket_;
};

// The arc lengths of the frames of a map's source session (where the
// paper reconstructs its dense pseudo-descriptors), or nullopt when the map
// has no source session in this database (an imported map).
absl::StatusOr<std::optional<std::vector<double>>> SourceFrameArcLengths(ServerState* state,
                                                                        int64_t map_id) {
  FLATVPR_ASSIGN_OR_RETURN(storage::MapInfo info,
                           state->repository->GetMapInfo(storage::MapId{map_id}));
  if (!info.source_session_id.has_value()) return std::optional<std::vector<double>>();
  absl::StatusOr<Session> source = state->repository->LoadSessionPoses(*info.source_session_id);
  if (absl::IsNotFound(source.status())) return std::optional<std::vector<double>>();
  if (!source.ok()) return source.status();
  return std::optional<std::vector<double>>(map::ArcLengths(source->poses));
}

}  // namespace

absl::StatusOr<std::shared_ptr<const LoadedMap>> GetLoadedMap(ServerState* state, int64_t map_id) {
  return state->maps.GetOrLoad(map_id, [&]() -> absl::StatusOr<std::shared_ptr<const LoadedMap>> {
    FLATVPR_ASSIGN_OR_RETURN(map::MapFileContents contents,
                             state->repository->LoadMap(storage::MapId{map_id}));
    absl::StatusOr<learn::DecodedAdapter> adapter =
        learn::DecodeAdapter(contents.adapter_bytes, contents.sparse_map.descriptor_dim());
    if (!adapter.ok()) {
      return absl::DataLossError(
          absl::StrCat("map ", map_id, ": its adapter is damaged: ", adapter.status().message()));
    }
    FLATVPR_ASSIGN_OR_RETURN(std::optional<std::vector<double>> source_arc_lengths_m,
                             SourceFrameArcLengths(state, map_id));
    v1::MapParameters parameters;
    std::optional<mcl::ObservationCalibration> calibration;
    if (FromStoredJson(contents.build_parameters_json, &parameters)) {
      calibration = CalibrationFromProto(parameters.localization());
    }
    return LoadedMap::Create(map_id, std::move(adapter->adapter), std::move(contents.sparse_map),
                             std::move(source_arc_lengths_m), contents.metric,
                             std::move(calibration));
  });
}

absl::Status AnswerPlaceQuery(ServerState* state, const grpc::ServerContextBase& context,
                              const v1::QueryPlaceRequest& request,
                              v1::QueryPlaceResponse* response) {
  FLATVPR_ASSIGN_OR_RETURN(std::shared_ptr<const LoadedMap> loaded,
                           GetLoadedMap(state, request.map_id()));
  const int max_queries = static_cast<int>(std::min<int64_t>(
      state->config.limits.max_queries_per_request, std::numeric_limits<int>::max()));
  FLATVPR_ASSIGN_OR_RETURN(PlaceQuery query,
                           PlaceQueryFromProto(request, loaded->descriptor_dim(), max_queries));
  const DescriptorMatrix rectified = loaded->Rectify(query.descriptors);
  const query::PlaceSearcher& searcher = loaded->searcher(query.mode);
  if (query.prior.has_value()) {
    // The map's calibrated observation model, as Localize applies it.
    mcl::LikelihoodParameters parameters;
    if (loaded->calibration().has_value()) {
      parameters = mcl::Calibrated(parameters, *loaded->calibration());
    }
    query.prior->descriptor_log_likelihood =
        [likelihood = mcl::ObservationLikelihood(parameters, loaded->descriptor_dim())](
            double residual_sq) { return likelihood.Descriptor(residual_sq); };
  }
  std::vector<std::vector<query::Place>> places;
  places.reserve(rectified.rows());
  for (Eigen::Index first = 0; first < rectified.rows(); first += kQueryBlockRows) {
    FLATVPR_RETURN_IF_ERROR(CallOver(
        context,
        absl::StrCat("deadline exceeded after ", first, " of ", rectified.rows(), " queries"),
        "query cancelled"));
    const Eigen::Index rows = std::min<Eigen::Index>(kQueryBlockRows, rectified.rows() - first);
    const DescriptorMatrix block = rectified.middleRows(first, rows);
    FLATVPR_ASSIGN_OR_RETURN(auto found, query.prior.has_value()
                                             ? searcher.SearchBatchNear(block, query.k, *query.prior)
                                             : searcher.SearchBatch(block, query.k));
    for (auto& one : found) places.push_back(std::move(one));
  }
  PlacesToProto(places, request.request_tag(), response);
  return CheckAnswerSize(*response, state->config.max_message_bytes,
                         "send fewer queries per request or ask for a smaller k");
}

absl::Status AnswerPlaceSequenceQuery(ServerState* state,
                                      const v1::QueryPlaceSequenceRequest& request,
                                      v1::QueryPlaceSequenceResponse* response) {
  FLATVPR_ASSIGN_OR_RETURN(std::shared_ptr<const LoadedMap> loaded,
                           GetLoadedMap(state, request.map_id()));
  const int max_frames = static_cast<int>(std::min<int64_t>(
      state->config.limits.max_queries_per_request, std::numeric_limits<int>::max()));
  FLATVPR_ASSIGN_OR_RETURN(
      PlaceSequenceQuery query,
      PlaceSequenceQueryFromProto(request, loaded->descriptor_dim(), max_frames));
  FLATVPR_ASSIGN_OR_RETURN(
      std::vector<query::Place> places,
      loaded->searcher(query::SearchMode::kDense)
          .SearchSequence(loaded->Rectify(query.descriptors), query.step_m, query.k,
                          query.options));
  v1::QueryPlaceResponse one;
  PlacesToProto({std::move(places)}, request.request_tag(), &one);
  response->mutable_places()->Swap(one.mutable_results(0));
  response->set_request_tag(request.request_tag());
  return absl::OkStatus();
}

grpc::ServerUnaryReactor* QueryServiceImpl::QueryPlace(grpc::CallbackServerContext* context,
                                                       const v1::QueryPlaceRequest* request,
                                                       v1::QueryPlaceResponse* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  Admission::Ticket ticket;
  grpc::Status status = state_->Admit(*context, "QueryPlace", &ticket);
  if (status.ok()) {
    status = ToGrpcStatus(Guarded("QueryPlace", [&] {
      return AnswerPlaceQuery(state_, *context, *request, response);
    }));
  }
  reactor->Finish(status);
  return reactor;
}

grpc::ServerBidiReactor<v1::QueryPlaceRequest, v1::QueryPlaceResponse>*
QueryServiceImpl::QueryPlaceStream(grpc::CallbackServerContext* context) {
  return new QueryStreamReactor(state_, context);
}

grpc::ServerUnaryReactor* QueryServiceImpl::QueryPlaceSequence(
    grpc::CallbackServerContext* context, const v1::QueryPlaceSequenceRequest* request,
    v1::QueryPlaceSequenceResponse* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  Admission::Ticket ticket;
  grpc::Status status = state_->Admit(*context, "QueryPlaceSequence", &ticket);
  if (status.ok()) {
    status = ToGrpcStatus(Guarded("QueryPlaceSequence", [&] {
      return AnswerPlaceSequenceQuery(state_, *request, response);
    }));
  }
  reactor->Finish(status);
  return reactor;
}

grpc::ServerBidiReactor<v1::QueryPlaceSequenceRequest, v1::QueryPlaceSequenceResponse>*
QueryServiceImpl::QueryPlaceSequenceStream(grpc::CallbackServerContext* context) {
  return new SequenceStreamReactor(state_, context);
}

grpc::ServerUnaryReactor* QueryServiceImpl::Reconstruct(grpc::CallbackServerContext* context,
                                                        const v1::ReconstructRequest* request,
                                                        v1::ReconstructResponse* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  Admission::Ticket ticket;
  grpc::Status status = state_->Admit(*context, "Reconstruct", &ticket);
  if (status.ok()) {
    status = ToGrpcStatus(
        Guarded("Reconstruct", [&] { return AnswerReconstruct(state_, *request, response); }));
  }
  reactor->Finish(status);
  return reactor;
}

}  // namespace flatvpr::server
