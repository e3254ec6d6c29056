// Conversions between flatvpr.v1 pose-graph messages (pgo.proto) and the
// core's pose-graph types (core/pgo), in one place, with the validation of
// what a request may contain. Limits (graph size) are the service's.
//
// Thread-safety: pure functions.
#ifndef FLATVPR_SERVER_PGO_CONVERT_H_
#define FLATVPR_SERVER_PGO_CONVERT_H_

#include <optional>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/pgo/loop_proposals.h"
#include "core/pgo/pose_graph.h"
#include "core/pgo/pose_graph_solver.h"
#include "core/pgo/trajectory_error.h"
#include "flatvpr/v1/pgo.pb.h"

namespace flatvpr::server {

// The solver options of a request (convention, λ, kernels, iterations,
// tolerance). InvalidArgument naming the bad field (the core's Validate).
absl::StatusOr<pgo::PoseGraphSolverOptions> SolverOptionsFromProto(
    const v1::OptimizePoseGraphRequest& request);

// A request graph in core form, with the ground truth when every node has it.
struct RequestGraph {
  pgo::PoseGraph graph;
  std::optional<std::vector<Pose2>> ground_truth;
};

// The graph of `input` (node i = the request's i-th node). InvalidArgument
// naming the node or edge: ids not strictly increasing, an edge naming an
// unknown id or a self-loop, non-finite values, an information matrix that
// is not symmetric positive semi-definite with a positive diagonal, ground
// truth on some nodes only.
absl::StatusOr<RequestGraph> PoseGraphFromProto(const v1::PoseGraphInput& input);

// The odometry graph of a stored session: node k = frame k (id k), edges
// k−1 → k with the frame's odometry and
// Ω = diag(1/(σ_t² d), 1/(σ_t² d), 1/(σ_θ² d)), d = max(‖Δt‖, 0.01 m), the
// poses chained from poses[0]. InvalidArgument for bad sigmas or a session
// without one odometry entry per frame (or fewer than 2 frames).
absl::StatusOr<pgo::PoseGraph> OdometryGraphFromSession(const Session& session,
                                                        const v1::StoredSessionGraph& params);

// The loop-proposal options of `params` (unset fields: the core's
// defaults), gating in `convention`. InvalidArgument for bad values.
absl::StatusOr<pgo::LoopProposalOptions> LoopProposalOptionsFromProto(
    const v1::LoopProposalParameters& params, pgo::ResidualConvention convention);

// Ω as the upper triangle, and back (unset: identity).
void InformationToProto(const Eigen::Matrix3d& information, v1::Information3* out);
Eigen::Matrix3d InformationFromProto(const v1::Information3& information);

void PoseGraphSummaryToProto(const pgo::PoseGraphSummary& summary, v1::PoseGraphSummary* out);
void TrajectoryErrorToProto(const pgo::TrajectoryError& error, v1::TrajectoryError* out);
void LoopProposalsToProto(const pgo::LoopProposalVerification& result,
                          v1::LoopClosureReport* out);
// The optimized poses (and edges when `with_edges`) of `graph`.
void OptimizedGraphToProto(const pgo::PoseGraph& graph, bool with_edges,
                           v1::OptimizePoseGraphResponse* out);

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_PGO_CONVERT_H_
