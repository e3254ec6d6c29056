#include "server/pgo_convert.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "server/proto_convert.h"

namespace flatvpr::server {
namespace {

bool Finite(const v1::Pose2& pose) {
  return std::isfinite(pose.x_m()) && std::isfinite(pose.y_m()) && std::isfinite(pose.theta_rad());
}

absl::StatusOr<pgo::RobustKernel> KernelFromProto(const v1::RobustKernel& kernel,
                                                  const char* name) {
  pgo::RobustKernel out;
  switch (kernel.type()) {
    case v1::ROBUST_KERNEL_TYPE_UNSPECIFIED:
    case v1::ROBUST_KERNEL_TYPE_NONE:
      out.type = pgo::RobustKernelType::kNone;
      break;
    case v1::ROBUST_KERNEL_TYPE_HUBER:
      out.type = pgo::RobustKernelType::kHuber;
      break;
    case v1::ROBUST_KERNEL_TYPE_CAUCHY:
      out.type = pgo::RobustKernelType::kCauchy;
      break;
    default:
      return absl::InvalidArgumentError(absl::StrCat(name, ": unknown kernel type ",
                                                     static_cast<int>(kernel.type())));
  }
  if (kernel.has_delta()) out.delta = kernel.delta();
  if (absl::Status valid = out.Validate(); !valid.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(name, ": ", valid.message()));
  }
  return out;
}

absl::StatusOr<pgo::ResidualConvention> ConventionFromProto(v1::ResidualConvention convention) {
  switch (convention) {
    case v1::RESIDUAL_CONVENTION_UNSPECIFIED:
    case v1::RESIDUAL_CONVENTION_G2O:
      return pgo::ResidualConvention::kG2o;
    case v1::RESIDUAL_CONVENTION_PAPER:
      return pgo::ResidualConvention::kPaper;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("unknown convention ", static_cast<int>(convention)));
  }
}

// OK when Ω is finite, has a positive diagonal and is PSD (eigenvalues ≥
// −1e-9 of the largest).
absl::Status CheckInformation(const Eigen::Matrix3d& information) {
  if (!information.allFinite()) return absl::InvalidArgumentError("information is not finite");
  if ((information.diagonal().array() <= 0.0).any()) {
    return absl::InvalidArgumentError("information has a diagonal entry <= 0");
  }
  const Eigen::Vector3d eigenvalues =
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(information, Eigen::EigenvaluesOnly)
          .eigenvalues();
  if (eigenvalues.minCoeff() < -1e-9 * eigenvalues.cwiseAbs().maxCoeff()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "information is not positive semi-definite (eigenvalue ", eigenvalues.minCoeff(), ")"));
  }
  return absl::OkStatus();
}

v1::EdgeClass EdgeClassToProto(pgo::EdgeClass edge_class) {
  return edge_class == pgo::EdgeClass::kOdometry ? v1::EDGE_CLASS_ODOMETRY : v1::EDGE_CLASS_LOOP;
}

v1::PoseGraphTermination TerminationToProto(pgo::TerminationType type) {
  switch (type) {
    case pgo::TerminationType::kConvergence:
      return v1::POSE_GRAPH_TERMINATION_CONVERGENCE;
    case pgo::TerminationType::kMaxIterations:
      return v1::POSE_GRAPH_TERMINATION_MAX_ITERATIONS;
    case pgo::TerminationType::kDampingLimit:
      return v1::POSE_GRAPH_TERMINATION_DAMPING_LIMIT;
    case pgo::TerminationType::kLinearSolverFailure:
      return v1::POSE_GRAPH_TERMINATION_LINEAR_SOLVER_FAILURE;
  }
  return v1::POSE_GRAPH_TERMINATION_UNSPECIFIED;
}

}  // namespace

absl::StatusOr<pgo::PoseGraphSolverOptions> SolverOptionsFromProto(
    const v1::OptimizePoseGraphRequest& request) {
  pgo::PoseGraphSolverOptions options;
  FLATVPR_ASSIGN_OR_RETURN(options.convention, ConventionFromProto(request.convention()));
  if (request.has_feature_weight()) options.feature_weight = request.feature_weight();
  if (request.has_max_iterations()) options.max_iterations = request.max_iterations();
  if (request.has_function_tolerance()) options.function_tolerance = request.function_tolerance();
  FLATVPR_ASSIGN_OR_RETURN(options.odometry_kernel,
                           KernelFromProto(request.odometry_kernel(), "odometry_kernel"));
  FLATVPR_ASSIGN_OR_RETURN(options.loop_kernel,
                           KernelFromProto(request.loop_kernel(), "loop_kernel"));
  if (!(std::isfinite(options.function_tolerance) && options.function_tolerance > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat("function_tolerance must be finite and > 0, got ",
                                                   options.function_tolerance));
  }
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  return options;
}

absl::StatusOr<RequestGraph> PoseGraphFromProto(const v1::PoseGraphInput& input) {
  if (input.nodes().empty()) return absl::InvalidArgumentError("the graph has no nodes");
  RequestGraph out;
  pgo::PoseGraph& graph = out.graph;
  const int num_nodes = input.nodes_size();
  const bool has_truth = input.nodes(0).has_ground_truth();
  if (has_truth) out.ground_truth.emplace();
  graph.poses.reserve(num_nodes);
  graph.node_ids.reserve(num_nodes);
  for (int i = 0; i < num_nodes; ++i) {
    const v1::PoseGraphNode& node = input.nodes(i);
    if (i > 0 && node.id() <= graph.node_ids.back()) {
      return absl::InvalidArgumentError(absl::StrCat("node ", i, " (id ", node.id(),
                                                     "): ids must be strictly increasing"));
    }
    if (!Finite(node.initial_pose())) {
      return absl::InvalidArgumentError(
          absl::StrCat("node ", i, " (id ", node.id(), "): initial_pose is not finite"));
    }
    if (node.has_ground_truth() != has_truth) {
      return absl::InvalidArgumentError(absl::StrCat(
          "node ", i, " (id ", node.id(), "): ground_truth must be set on every node or none"));
    }
    if (has_truth) {
      if (!Finite(node.ground_truth())) {
        return absl::InvalidArgumentError(
            absl::StrCat("node ", i, " (id ", node.id(), "): ground_truth is not finite"));
      }
      out.ground_truth->push_back(PoseFromProto(node.ground_truth()));
    }
    graph.poses.push_back(PoseFromProto(node.initial_pose()));
    graph.node_ids.push_back(node.id());
    if (node.fixed() && i > 0) graph.fixed_nodes.push_back(i);
  }
  graph.poses_initialized = true;
  graph.edges.reserve(input.edges_size());
  for (int k = 0; k < input.edges_size(); ++k) {
    const v1::PoseGraphEdge& edge = input.edges(k);
    auto index_of = [&](int64_t id) {
      const auto it = std::lower_bound(graph.node_ids.begin(), graph.node_ids.end(), id);
      return (it == graph.node_ids.end() || *it != id) ? -1
                                                       : static_cast<int>(it - graph.node_ids.begin());
    };
    const int from = index_of(edge.from_id());
    const int to = index_of(edge.to_id());
    const std::string where =
        absl::StrCat("edge ", k, " (", edge.from_id(), " -> ", edge.to_id(), "): ");
    if (from < 0 || to < 0) {
      return absl::InvalidArgumentError(absl::StrCat(where, "names an unknown node id"));
    }
    if (from == to) return absl::InvalidArgumentError(absl::StrCat(where, "is a self-loop"));
    if (!Finite(edge.measurement())) {
      return absl::InvalidArgumentError(absl::StrCat(where, "measurement is not finite"));
    }
    const Eigen::Matrix3d information = edge.has_information()
                                            ? InformationFromProto(edge.information())
                                            : Eigen::Matrix3d::Identity();
    if (absl::Status valid = CheckInformation(information); !valid.ok()) {
      return absl::InvalidArgumentError(absl::StrCat(where, valid.message()));
    }
    pgo::EdgeClass edge_class;
    switch (edge.edge_class()) {
      case v1::EDGE_CLASS_UNSPECIFIED:
        edge_class = pgo::ClassifyEdge(from, to);
        break;
      case v1::EDGE_CLASS_ODOMETRY:
        edge_class = pgo::EdgeClass::kOdometry;
        break;
      case v1::EDGE_CLASS_LOOP:
        edge_class = pgo::EdgeClass::kLoop;
        break;
      default:
        return absl::InvalidArgumentError(absl::StrCat(where, "unknown edge_class"));
    }
    graph.edges.push_back(pgo::PoseGraphEdge{from, to, PoseFromProto(edge.measurement()),
                                             information, edge_class});
  }
  FLATVPR_RETURN_IF_ERROR(pgo::ValidatePoseGraph(graph));
  return out;
}

absl::StatusOr<pgo::PoseGraph> OdometryGraphFromSession(const Session& session,
                                                        const v1::StoredSessionGraph& params) {
  const double sigma_t = params.has_odometry_translation_sigma_per_sqrt_m()
                             ? params.odometry_translation_sigma_per_sqrt_m()
                             : 0.02;
  const double sigma_theta = params.has_odometry_heading_sigma_rad_per_sqrt_m()
                                 ? params.odometry_heading_sigma_rad_per_sqrt_m()
                                 : 0.5 * M_PI / 180.0;
  if (!(std::isfinite(sigma_t) && sigma_t > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "odometry_translation_sigma_per_sqrt_m must be finite and > 0, got ", sigma_t));
  }
  if (!(std::isfinite(sigma_theta) && sigma_theta > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "odometry_heading_sigma_rad_per_sqrt_m must be finite and > 0, got ", sigma_theta));
  }
  if (session.num_frames() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("session ", session.name, " has fewer than 2 frames"));
  }
  if (static_cast<int>(session.odometry.size()) != session.num_frames()) {
    return absl::FailedPreconditionError(
        absl::StrCat("session ", session.name, " has no odometry on every frame"));
  }
  pgo::PoseGraph graph;
  graph.poses.assign(session.num_frames(), Pose2{});
  graph.poses[0] = session.poses[0];
  graph.node_ids.resize(session.num_frames());
  for (int k = 0; k < session.num_frames(); ++k) graph.node_ids[k] = k;
  graph.edges.reserve(session.num_frames() - 1);
  for (int k = 1; k < session.num_frames(); ++k) {
    const Pose2& odometry = session.odometry[k];
    const double distance_m = std::max(std::hypot(odometry.x_m, odometry.y_m), 0.01);
    const Eigen::Matrix3d information =
        Eigen::Vector3d(1.0 / (sigma_t * sigma_t * distance_m),
                        1.0 / (sigma_t * sigma_t * distance_m),
                        1.0 / (sigma_theta * sigma_theta * distance_m))
            .asDiagonal();
    graph.edges.push_back(
        pgo::PoseGraphEdge{k - 1, k, odometry, information, pgo::EdgeClass::kOdometry});
  }
  FLATVPR_RETURN_IF_ERROR(pgo::InitializeFromOdometry(&graph));
  return graph;
}

absl::StatusOr<pgo::LoopProposalOptions> LoopProposalOptionsFromProto(
    const v1::LoopProposalParameters& params, pgo::ResidualConvention convention) {
  pgo::LoopProposalOptions options;
  options.gate.convention = convention;
  if (params.has_places_per_query()) {
    if (params.places_per_query() > 1000) {
      return absl::InvalidArgumentError(absl::StrCat(
          "loop_proposals.places_per_query must be <= 1000, got ", params.places_per_query()));
    }
    options.places_per_query = params.places_per_query();
  }
  if (params.has_query_stride()) options.query_stride = params.query_stride();
  if (params.has_min_frame_separation()) {
    options.min_frame_separation = params.min_frame_separation();
  }
  if (params.has_min_arc_separation_m()) {
    options.min_arc_separation_m = params.min_arc_separation_m();
  }
  if (params.has_max_distance_ratio()) options.max_distance_ratio = params.max_distance_ratio();
  if (params.has_sigma_along_m()) options.sigma_along_m = params.sigma_along_m();
  if (params.has_sigma_lateral_m()) options.sigma_lateral_m = params.sigma_lateral_m();
  if (params.has_sigma_theta_rad()) options.sigma_theta_rad = params.sigma_theta_rad();
  if (params.has_gate_chi2_threshold()) options.gate.chi2_threshold = params.gate_chi2_threshold();
  if (params.has_gate_position_drift_fraction()) {
    options.gate_position_drift_fraction = params.gate_position_drift_fraction();
  }
  if (params.has_gate_heading_drift_rad_per_sqrt_m()) {
    options.gate_heading_drift_rad_per_sqrt_m = params.gate_heading_drift_rad_per_sqrt_m();
  }
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  return options;
}

void InformationToProto(const Eigen::Matrix3d& information, v1::Information3* out) {
  out->set_xx(information(0, 0));
  out->set_xy(information(0, 1));
  out->set_xt(information(0, 2));
  out->set_yy(information(1, 1));
  out->set_yt(information(1, 2));
  out->set_tt(information(2, 2));
}

Eigen::Matrix3d InformationFromProto(const v1::Information3& information) {
  Eigen::Matrix3d out;
  out << information.xx(), information.xy(), information.xt(),  //
      information.xy(), information.yy(), information.yt(),     //
      information.xt(), information.yt(), information.tt();
  return out;
}

void PoseGraphSummaryToProto(const pgo::PoseGraphSummary& summary, v1::PoseGraphSummary* out) {
  out->set_termination(TerminationToProto(summary.termination));
  out->set_message(summary.message);
  out->set_linear_solver(summary.linear_solver == pgo::LinearSolverType::kCholmod
                             ? "CHOLMOD"
                             : "SimplicialLDLT");
  out->set_initial_cost(summary.initial_cost);
  out->set_final_cost(summary.final_cost);
  out->set_initial_chi2(summary.initial_chi2);
  out->set_final_chi2(summary.final_chi2);
  out->set_num_iterations(summary.num_iterations);
  out->set_num_accepted_steps(summary.num_accepted_steps);
  out->set_total_time_s(summary.total_time_s);
  for (const pgo::IterationStats& stats : summary.iterations) {
    v1::PoseGraphIteration* iteration = out->add_iterations();
    iteration->set_iteration(stats.iteration);
    iteration->set_cost(stats.cost);
    iteration->set_chi2(stats.chi2);
    iteration->set_trial_cost(stats.trial_cost);
    iteration->set_step_norm(stats.step_norm);
    iteration->set_damping(stats.damping);
    iteration->set_shift(stats.shift);
    iteration->set_gain_ratio(stats.gain_ratio);
    iteration->set_step_accepted(stats.step_accepted);
    iteration->set_time_s(stats.time_s);
  }
}

void TrajectoryErrorToProto(const pgo::TrajectoryError& error, v1::TrajectoryError* out) {
  out->set_mean_m(error.mean_m);
  out->set_rmse_m(error.rmse_m);
  out->set_max_m(error.max_m);
}

void LoopProposalsToProto(const pgo::LoopProposalVerification& result,
                          v1::LoopClosureReport* out) {
  out->set_num_queries(result.proposals.num_queries);
  out->set_num_proposed(static_cast<int32_t>(result.proposals.proposals.size()));
  out->set_num_accepted(result.verification.num_added);
  out->set_num_temporal_rejected(result.proposals.num_temporal_rejected);
  out->set_num_indistinct_rejected(result.proposals.num_indistinct_rejected);
}

void OptimizedGraphToProto(const pgo::PoseGraph& graph, bool with_edges,
                           v1::OptimizePoseGraphResponse* out) {
  auto id_of = [&](int index) {
    return graph.node_ids.empty() ? static_cast<int64_t>(index) : graph.node_ids[index];
  };
  for (int i = 0; i < graph.num_nodes(); ++i) {
    out->add_node_ids(id_of(i));
    PoseToProto(graph.poses[i], out->add_poses());
  }
  out->set_num_nodes(graph.num_nodes());
  out->set_num_edges(graph.num_edges());
  if (!with_edges) return;
  for (const pgo::PoseGraphEdge& edge : graph.edges) {
    v1::OptimizedEdge* e = out->add_edges();
    e->set_from_id(id_of(edge.from));
    e->set_to_id(id_of(edge.to));
    PoseToProto(edge.measurement, e->mutable_measurement());
    InformationToProto(edge.information, e->mutable_information());
    e->set_edge_class(EdgeClassToProto(edge.edge_class));
  }
}

}  // namespace flatvpr::server
