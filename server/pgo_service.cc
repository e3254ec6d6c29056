#include "server/pgo_service.h"

#include <optional>
#include <vector>

#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/pgo/loop_proposals.h"
#include "core/pgo/pose_graph_solver.h"
#include "core/pgo/trajectory_error.h"
#include "proto/status_mapping.h"
#include "server/auth.h"
#include "server/pgo_convert.h"
#include "server/proto_convert.h"
#include "server/query_service.h"

namespace flatvpr::server {
namespace {

// A graph ready for the solver, with what the request knows besides.
struct PreparedGraph {
  pgo::PoseGraph graph;
  std::optional<std::vector<Pose2>> ground_truth;
  std::optional<DescriptorMatrixD> node_descriptors;  // f(x_i), when given
};

absl::Status CheckStopped(const grpc::ServerContext& context) {
  return CallOver(context, "deadline exceeded before the pose-graph solve finished",
                  "pose-graph optimization cancelled");
}

absl::Status CheckSize(const ServerLimits& limits, int64_t num_nodes, int64_t num_edges) {
  if (num_nodes > limits.max_pose_graph_nodes) {
    return absl::ResourceExhaustedError(
        absl::StrCat("the graph has ", num_nodes, " nodes, more than max_pose_graph_nodes ",
                     limits.max_pose_graph_nodes));
  }
  if (num_edges > limits.max_pose_graph_edges) {
    return absl::ResourceExhaustedError(
        absl::StrCat("the graph has ", num_edges, " edges, more than max_pose_graph_edges ",
                     limits.max_pose_graph_edges));
  }
  return absl::OkStatus();
}

absl::StatusOr<PreparedGraph> FromRequestGraph(ServerState* state,
                                               const v1::PoseGraphInput& input) {
  FLATVPR_RETURN_IF_ERROR(CheckSize(state->config.limits, input.nodes_size(), input.edges_size()));
  FLATVPR_ASSIGN_OR_RETURN(RequestGraph converted, PoseGraphFromProto(input));
  PreparedGraph out{std::move(converted.graph), std::move(converted.ground_truth), std::nullopt};
  if (input.node_descriptors_f32().empty()) return out;
  if (input.map_id() == 0) {
    return absl::InvalidArgumentError("node_descriptors_f32 needs the map_id of their adapter");
  }
  FLATVPR_ASSIGN_OR_RETURN(std::shared_ptr<const LoadedMap> loaded,
                           GetLoadedMap(state, input.map_id()));
  FLATVPR_ASSIGN_OR_RETURN(
      DescriptorMatrix raw,
      DescriptorsFromBytes(input.node_descriptors_f32(), loaded->descriptor_dim(), "node"));
  if (raw.rows() != out.graph.num_nodes()) {
    return absl::InvalidArgumentError(absl::StrCat("node_descriptors_f32 holds ", raw.rows(),
                                                   " descriptors for ", out.graph.num_nodes(),
                                                   " nodes"));
  }
  out.node_descriptors = loaded->Rectify(raw).cast<double>();
  return out;
}

absl::StatusOr<PreparedGraph> FromStoredSession(ServerState* state,
                                                const grpc::ServerContext& context,
                                                const v1::StoredSessionGraph& params,
                                                pgo::ResidualConvention convention,
                                                bool want_descriptors,
                                                v1::LoopClosureReport* report) {
  const bool propose = params.loop_proposals().enabled();
  std::optional<pgo::LoopProposalOptions> proposal_options;
  if (propose) {
    FLATVPR_ASSIGN_OR_RETURN(
        proposal_options, LoopProposalOptionsFromProto(params.loop_proposals(), convention));
  }
  FLATVPR_ASSIGN_OR_RETURN(storage::SessionInfo info, state->repository->GetSessionInfo(
                                                          storage::SessionId{params.session_id()}));
  FLATVPR_RETURN_IF_ERROR(CheckSize(state->config.limits, info.num_frames, info.num_frames - 1));
  if (!info.has_odometry) {
    return absl::FailedPreconditionError(
        absl::StrCat("session ", params.session_id(), " has no odometry"));
  }
  FLATVPR_ASSIGN_OR_RETURN(storage::MapInfo map_info,
                           state->repository->GetMapInfo(storage::MapId{params.map_id()}));
  if (!map_info.source_session_id.has_value() ||
      map_info.source_session_id->value != params.session_id()) {
    return absl::FailedPreconditionError(absl::StrCat(
        "map ", params.map_id(), " was not built from session ", params.session_id()));
  }
  FLATVPR_ASSIGN_OR_RETURN(std::shared_ptr<const LoadedMap> loaded,
                           GetLoadedMap(state, params.map_id()));
  FLATVPR_ASSIGN_OR_RETURN(Session session,
                           state->repository->LoadSession(storage::SessionId{params.session_id()}));
  FLATVPR_ASSIGN_OR_RETURN(pgo::PoseGraph graph, OdometryGraphFromSession(session, params));
  const int num_frames = session.num_frames();
  PreparedGraph out{std::move(graph), std::move(session.poses), std::nullopt};
  if (!propose && !want_descriptors) return out;

  const DescriptorMatrix rectified = loaded->Rectify(session.descriptors);
  if (want_descriptors) out.node_descriptors = rectified.cast<double>();
  if (propose) {
    FLATVPR_RETURN_IF_ERROR(CheckStopped(context));
    // Frame k's place along the route: its odometry arc length (the stored
    // poses are the ground truth and stay out of the proposals).
    std::vector<double> arc_length_m(num_frames, 0.0);
    for (int k = 1; k < num_frames; ++k) {
      arc_length_m[k] = arc_length_m[k - 1] +
                        std::hypot(session.odometry[k].x_m, session.odometry[k].y_m);
    }
    FLATVPR_ASSIGN_OR_RETURN(query::SearchMode mode,
                             params.loop_proposals().mode() == v1::SEARCH_MODE_UNSPECIFIED
                                 ? absl::StatusOr<query::SearchMode>(query::SearchMode::kSegment)
                                 : SearchModeFromProto(params.loop_proposals().mode()));
    FLATVPR_ASSIGN_OR_RETURN(
        pgo::LoopProposalVerification verified,
        pgo::ProposeAndVerifyLoopClosures(loaded->searcher(mode), rectified, arc_length_m,
                                          *proposal_options, &out.graph));
    LoopProposalsToProto(verified, report);
  }
  return out;
}

absl::Status Optimize(ServerState* state, const grpc::ServerContext& context,
                      const v1::OptimizePoseGraphRequest& request,
                      v1::OptimizePoseGraphResponse* response) {
  const int64_t max_iterations = state->config.limits.max_pose_graph_iterations;
  if (request.has_max_iterations() && request.max_iterations() > max_iterations) {
    return absl::ResourceExhaustedError(absl::StrCat("max_iterations ", request.max_iterations(),
                                                     " exceeds max_pose_graph_iterations ",
                                                     max_iterations));
  }
  FLATVPR_ASSIGN_OR_RETURN(pgo::PoseGraphSolverOptions options, SolverOptionsFromProto(request));
  const bool want_descriptors = options.feature_weight > 0.0;
  absl::StatusOr<PreparedGraph> prepared;
  v1::LoopClosureReport loop_report;
  switch (request.source_case()) {
    case v1::OptimizePoseGraphRequest::kGraph:
      prepared = FromRequestGraph(state, request.graph());
      break;
    case v1::OptimizePoseGraphRequest::kSession:
      prepared = FromStoredSession(state, context, request.session(), options.convention,
                                   want_descriptors, &loop_report);
      if (request.session().loop_proposals().enabled()) {
        *response->mutable_loop_closures() = loop_report;
      }
      break;
    default:
      return absl::InvalidArgumentError("give a graph or a stored session");
  }
  if (!prepared.ok()) return prepared.status();
  if (want_descriptors && !prepared->node_descriptors.has_value()) {
    return absl::InvalidArgumentError("feature_weight > 0 needs node descriptors");
  }
  FLATVPR_RETURN_IF_ERROR(CheckSize(state->config.limits, prepared->graph.num_nodes(),
                                    prepared->graph.num_edges()));
  FLATVPR_RETURN_IF_ERROR(CheckStopped(context));

  const std::vector<Pose2> initial_poses = prepared->graph.poses;
  FLATVPR_ASSIGN_OR_RETURN(
      pgo::PoseGraphSummary summary,
      pgo::SolvePoseGraph(options, &prepared->graph,
                          want_descriptors ? &*prepared->node_descriptors : nullptr));
  spdlog::debug("OptimizePoseGraph: {}", summary.BriefReport());
  if (prepared->ground_truth.has_value()) {
    FLATVPR_ASSIGN_OR_RETURN(pgo::TrajectoryError before,
                             pgo::AbsoluteTrajectoryError(initial_poses, *prepared->ground_truth,
                                                          pgo::TrajectoryAlignment::kRigid));
    FLATVPR_ASSIGN_OR_RETURN(pgo::TrajectoryError after,
                             pgo::AbsoluteTrajectoryError(prepared->graph.poses,
                                                          *prepared->ground_truth,
                                                          pgo::TrajectoryAlignment::kRigid));
    TrajectoryErrorToProto(before, response->mutable_initial_ate());
    TrajectoryErrorToProto(after, response->mutable_final_ate());
  }
  PoseGraphSummaryToProto(summary, response->mutable_summary());
  OptimizedGraphToProto(prepared->graph, request.return_edges(), response);
  return absl::OkStatus();
}

}  // namespace

grpc::Status PoseGraphServiceImpl::OptimizePoseGraph(grpc::ServerContext* context,
                                                     const v1::OptimizePoseGraphRequest* request,
                                                     v1::OptimizePoseGraphResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "OptimizePoseGraph", &ticket); !admit.ok()) {
    return admit;
  }
  return ToGrpcStatus(Optimize(state_, *context, *request, response));
}

}  // namespace flatvpr::server
