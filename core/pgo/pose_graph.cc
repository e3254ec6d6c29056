#include "core/pgo/pose_graph.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/pgo/se2.h"

namespace flatvpr::pgo {
namespace {

bool IsFinite(const Pose2& pose) {
  return std::isfinite(pose.x_m) && std::isfinite(pose.y_m) && std::isfinite(pose.theta_rad);
}

}  // namespace

EdgeClass ClassifyEdge(int from, int to) {
  return std::abs(to - from) == 1 ? EdgeClass::kOdometry : EdgeClass::kLoop;
}

absl::Status ValidatePoseGraph(const PoseGraph& graph) {
  const int num_nodes = graph.num_nodes();
  if (num_nodes == 0) return absl::InvalidArgumentError("pose graph: no nodes");
  if (!graph.node_ids.empty() && static_cast<int>(graph.node_ids.size()) != num_nodes) {
    return absl::InvalidArgumentError(
        absl::StrCat("pose graph: ", graph.node_ids.size(), " node ids for ", num_nodes, " nodes"));
  }
  for (int i = 0; i < num_nodes; ++i) {
    if (!IsFinite(graph.poses[i])) {
      return absl::InvalidArgumentError(absl::StrCat("pose graph: node ", i, " is not finite"));
    }
  }
  for (int k = 0; k < graph.num_edges(); ++k) {
    const PoseGraphEdge& edge = graph.edges[k];
    if (edge.from < 0 || edge.from >= num_nodes || edge.to < 0 || edge.to >= num_nodes) {
      return absl::InvalidArgumentError(absl::StrCat("pose graph: edge ", k, " (", edge.from,
                                                     " -> ", edge.to, ") outside 0..",
                                                     num_nodes - 1));
    }
    if (edge.from == edge.to) {
      return absl::InvalidArgumentError(
          absl::StrCat("pose graph: edge ", k, " joins node ", edge.from, " to itself"));
    }
    if (!IsFinite(edge.measurement) || !edge.information.allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat("pose graph: edge ", k, " is not finite"));
    }
    const double asymmetry =
        (edge.information - edge.information.transpose()).cwiseAbs().maxCoeff();
    if (asymmetry > 1e-9 * (1.0 + edge.information.cwiseAbs().maxCoeff())) {
      return absl::InvalidArgumentError(
          absl::StrCat("pose graph: edge ", k, " has a non-symmetric information matrix"));
    }
  }
  for (int node : graph.fixed_nodes) {
    if (node < 0 || node >= num_nodes) {
      return absl::InvalidArgumentError(
          absl::StrCat("pose graph: fixed node ", node, " outside 0..", num_nodes - 1));
    }
  }
  return absl::OkStatus();
}

absl::Status InitializeFromOdometry(PoseGraph* graph) {
  FLATVPR_RETURN_IF_ERROR(ValidatePoseGraph(*graph));
  const int num_nodes = graph->num_nodes();
  // odometry[i]: Z_{i,i+1}, taken from the first edge joining i and i+1.
  std::vector<SE2> odometry(num_nodes > 0 ? num_nodes - 1 : 0);
  std::vector<bool> found(odometry.size(), false);
  for (const PoseGraphEdge& edge : graph->edges) {
    const int low = std::min(edge.from, edge.to);
    if (std::abs(edge.to - edge.from) != 1 || found[low]) continue;
    const SE2 measurement(edge.measurement);
    odometry[low] = edge.from == low ? measurement : measurement.Inverse();
    found[low] = true;
  }
  for (size_t i = 0; i < found.size(); ++i) {
    if (!found[i]) {
      return absl::InvalidArgumentError(absl::StrCat(
          "pose graph: cannot chain odometry, no edge between nodes ", i, " and ", i + 1));
    }
  }
  SE2 pose = graph->poses_initialized ? SE2(graph->poses[0]) : SE2();
  graph->poses[0] = pose.ToPose2();
  for (int i = 0; i + 1 < num_nodes; ++i) {
    pose = pose.Compose(odometry[i]);
    graph->poses[i + 1] = pose.ToPose2();
  }
  graph->poses_initialized = true;
  return absl::OkStatus();
}

}  // namespace flatvpr::pgo
