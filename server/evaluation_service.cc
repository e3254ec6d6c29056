#include "server/evaluation_service.h"

#include <chrono>
#include <functional>
#include <set>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/map/anchor_selection.h"
#include "core/map/route.h"
#include "core/query/evaluation.h"
#include "core/query/place_search.h"
#include "server/auth.h"
#include "server/proto_convert.h"
#include "server/query_service.h"
#include "server/stored_json.h"
#include "proto/status_mapping.h"

namespace flatvpr::server {
namespace {

// The baseline searcher, the strongest honest one (issue 14): the map's
// anchors with raw descriptors — the source session's anchor frames', or,
// when the map's own anchors are fitted, raw values fitted the same way —
// interpolated and ranked with the map's metric (dense mode, at the same
// places as the map's own dense searcher). nullopt when the source session
// is not in this database (an imported map).
absl::StatusOr<std::optional<query::PlaceSearcher>> BaselineSearcher(ServerState* state,
                                                                     const storage::MapInfo& info,
                                                                     const LoadedMap& loaded) {
  const map::SparseMap& adapted_map = loaded.sparse_map();
  if (!info.source_session_id.has_value()) return std::optional<query::PlaceSearcher>();
  absl::StatusOr<Session> source = state->repository->LoadSession(*info.source_session_id);
  if (absl::IsNotFound(source.status())) return std::optional<query::PlaceSearcher>();
  if (!source.ok()) return source.status();
  if (source->descriptor_dim() != adapted_map.descriptor_dim()) {
    return absl::FailedPreconditionError(absl::StrCat(
        "map ", info.id.value, " does not match its source session ", source->name));
  }
  v1::MapParameters parameters;
  FromStoredJson(info.params_json, &parameters);
  const std::vector<double> source_arc_m = map::ArcLengths(source->poses);
  DescriptorMatrix raw_anchors(adapted_map.num_anchors(), adapted_map.descriptor_dim());
  if (parameters.knots().spacing_m() > 0.0) {
    // A coded map: raw values least-squares fitted at its knots, unquantized
    // (what the map would be without its adapter and its codes).
    std::vector<double> knots_m;
    for (const map::Anchor& a : adapted_map.anchors()) knots_m.push_back(a.arc_length_m);
    FLATVPR_ASSIGN_OR_RETURN(raw_anchors,
                             map::FitKnotValues(source->descriptors, source_arc_m, knots_m));
  } else {
    std::vector<int> anchor_frames;
    for (int i = 0; i < adapted_map.num_anchors(); ++i) {
      const int frame = adapted_map.anchors()[i].frame_index;
      if (frame < 0 || frame >= source->num_frames()) {
        return absl::FailedPreconditionError(absl::StrCat(
            "map ", info.id.value, " does not match its source session ", source->name));
      }
      raw_anchors.row(i) = source->descriptors.row(frame);
      anchor_frames.push_back(frame);
    }
    if (UsesFittedAnchors(parameters)) {
      FLATVPR_ASSIGN_OR_RETURN(raw_anchors, map::FitAnchorDescriptors(source->descriptors,
                                                                      source_arc_m, anchor_frames));
    }
  }
  FLATVPR_ASSIGN_OR_RETURN(map::SparseMap raw_map,
                           map::SparseMap::Create(adapted_map.anchors(), std::move(raw_anchors),
                                                  adapted_map.polyline()));
  query::PlaceSearchOptions options;
  options.mode = query::SearchMode::kDense;
  options.step_m = LoadedMap::kDenseStepM;
  options.metric = loaded.metric();
  FLATVPR_ASSIGN_OR_RETURN(
      query::PlaceSearcher searcher,
      query::PlaceSearcher::Create(std::move(raw_map), options, loaded.dense_arc_lengths_m()));
  return std::optional<query::PlaceSearcher>(std::move(searcher));
}

bool ShouldStop(grpc::ServerContext& context) {
  return context.IsCancelled() || context.deadline() <= std::chrono::system_clock::now();
}

absl::Status StoppedStatus(const grpc::ServerContext& context) {
  if (context.deadline() <= std::chrono::system_clock::now()) {
    return absl::DeadlineExceededError("deadline exceeded during evaluation");
  }
  return absl::CancelledError("evaluation cancelled");
}

// Evaluation stopped by the call's deadline or cancellation is reported as
// such; any other error passes through.
absl::Status Stopped(const absl::Status& status, const grpc::ServerContext& context) {
  return absl::IsCancelled(status) ? StoppedStatus(context) : status;
}

absl::Status Evaluate(ServerState* state, grpc::ServerContext* context,
                      const v1::EvaluateMapRequest& request, v1::EvaluateMapResponse* response) {
  const auto start = std::chrono::steady_clock::now();
  if (request.query_session_ids().empty()) {
    return absl::InvalidArgumentError("query_session_ids is empty");
  }
  std::set<int64_t> distinct(request.query_session_ids().begin(),
                             request.query_session_ids().end());
  if (distinct.size() != static_cast<size_t>(request.query_session_ids_size())) {
    return absl::InvalidArgumentError("query_session_ids lists a session twice");
  }
  FLATVPR_ASSIGN_OR_RETURN(query::EvaluationOptions options, EvaluationOptionsFromProto(request));
  FLATVPR_ASSIGN_OR_RETURN(query::SearchMode mode, SearchModeFromProto(request.mode()));
  FLATVPR_ASSIGN_OR_RETURN(storage::MapInfo info,
                           state->repository->GetMapInfo(storage::MapId{request.map_id()}));
  if (info.state != storage::MapState::kReady) {
    return absl::FailedPreconditionError(absl::StrCat("map ", info.id.value, " is not ready: it is ",
                                                      storage::MapStateName(info.state)));
  }
  // Every query session must exist before any work starts.
  std::vector<storage::SessionInfo> sessions;
  for (int64_t id : request.query_session_ids()) {
    FLATVPR_ASSIGN_OR_RETURN(storage::SessionInfo s,
                             state->repository->GetSessionInfo(storage::SessionId{id}));
    if (s.descriptor_dim != info.descriptor_dim) {
      return absl::InvalidArgumentError(absl::StrCat("session ", id, " has descriptor dimension ",
                                                     s.descriptor_dim, ", the map ",
                                                     info.descriptor_dim));
    }
    sessions.push_back(std::move(s));
  }
  FLATVPR_ASSIGN_OR_RETURN(std::shared_ptr<const LoadedMap> loaded,
                           GetLoadedMap(state, request.map_id()));
  FLATVPR_ASSIGN_OR_RETURN(std::optional<query::PlaceSearcher> baseline,
                           BaselineSearcher(state, info, *loaded));
  const std::function<bool()> should_stop = [context] { return ShouldStop(*context); };

  std::vector<query::PairResult> pairs;
  for (const storage::SessionInfo& session_info : sessions) {
    if (ShouldStop(*context)) return StoppedStatus(*context);
    FLATVPR_ASSIGN_OR_RETURN(Session session, state->repository->LoadSession(session_info.id));
    std::vector<Eigen::Vector2d> truth;
    truth.reserve(session.poses.size());
    for (const Pose2& pose : session.poses) truth.emplace_back(pose.x_m, pose.y_m);
    query::PairResult pair;
    pair.db_session = info.name;
    pair.query_session = session.name;
    absl::StatusOr<query::RetrievalMetrics> adapted = query::EvaluateSearcher(
        loaded->searcher(mode), loaded->Rectify(session.descriptors), truth, options, should_stop);
    if (!adapted.ok()) return Stopped(adapted.status(), *context);
    pair.adapted = *adapted;
    if (baseline.has_value()) {
      absl::StatusOr<query::RetrievalMetrics> raw =
          query::EvaluateSearcher(*baseline, session.descriptors, truth, options, should_stop);
      if (!raw.ok()) return Stopped(raw.status(), *context);
      pair.baseline = *raw;
    }
    v1::EvaluationRow* row = response->add_rows();
    row->set_query_session_id(session_info.id.value);
    row->set_query_session_name(session.name);
    MetricsToProto(pair.adapted, row->mutable_flatvpr());
    if (baseline.has_value()) MetricsToProto(pair.baseline, row->mutable_baseline());
    pairs.push_back(std::move(pair));
  }
  FLATVPR_ASSIGN_OR_RETURN(query::PairSummary summary, query::SummarizePairs(pairs));
  PairSummaryToProto(summary, response);
  if (!baseline.has_value()) {
    response->clear_mean_baseline();
    response->clear_win_rate();
    response->clear_delta_mrr();
  }
  response->set_map_id(info.id.value);
  if (info.source_session_id.has_value()) {
    response->set_db_session_id(info.source_session_id->value);
    absl::StatusOr<storage::SessionInfo> db = state->repository->GetSessionInfo(*info.source_session_id);
    response->set_db_session_name(db.ok() ? db->name : info.name);
  }
  response->set_has_baseline(baseline.has_value());
  response->set_dense_at_source_frames(loaded->dense_arc_lengths_m().has_value());
  response->set_tau_m(options.tau_m);
  response->set_k_max(options.k_max);
  response->set_wall_s(
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  return absl::OkStatus();
}

}  // namespace

grpc::Status EvaluationServiceImpl::EvaluateMap(grpc::ServerContext* context,
                                                const v1::EvaluateMapRequest* request,
                                                v1::EvaluateMapResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "EvaluateMap", &ticket); !admit.ok()) {
    return admit;
  }
  return ToGrpcStatus(Evaluate(state_, context, *request, response));
}

}  // namespace flatvpr::server
