#include "client/pose_graph_files.h"

#include <vector>

#include "absl/strings/str_cat.h"

namespace flatvpr::client {
namespace {

void SetPose(const Pose2& pose, v1::Pose2* out) {
  out->set_x_m(pose.x_m);
  out->set_y_m(pose.y_m);
  out->set_theta_rad(pose.theta_rad);
}

}  // namespace

v1::PoseGraphInput PoseGraphToProto(const pgo::PoseGraph& graph) {
  v1::PoseGraphInput out;
  auto id_of = [&](int index) {
    return graph.node_ids.empty() ? static_cast<int64_t>(index) : graph.node_ids[index];
  };
  std::vector<bool> fixed(graph.poses.size(), false);
  for (int index : graph.fixed_nodes) {
    if (index >= 0 && index < graph.num_nodes()) fixed[index] = true;
  }
  for (int i = 0; i < graph.num_nodes(); ++i) {
    v1::PoseGraphNode* node = out.add_nodes();
    node->set_id(id_of(i));
    SetPose(graph.poses[i], node->mutable_initial_pose());
    node->set_fixed(fixed[i]);
  }
  for (const pgo::PoseGraphEdge& edge : graph.edges) {
    v1::PoseGraphEdge* e = out.add_edges();
    e->set_from_id(id_of(edge.from));
    e->set_to_id(id_of(edge.to));
    SetPose(edge.measurement, e->mutable_measurement());
    v1::Information3* information = e->mutable_information();
    information->set_xx(edge.information(0, 0));
    information->set_xy(edge.information(0, 1));
    information->set_xt(edge.information(0, 2));
    information->set_yy(edge.information(1, 1));
    information->set_yt(edge.information(1, 2));
    information->set_tt(edge.information(2, 2));
    e->set_edge_class(edge.edge_class == pgo::EdgeClass::kOdometry ? v1::EDGE_CLASS_ODOMETRY
                                                                    : v1::EDGE_CLASS_LOOP);
  }
  return out;
}

absl::Status ApplyOptimizedPoses(const v1::OptimizePoseGraphResponse& response,
                                 pgo::PoseGraph* graph) {
  if (response.poses_size() != graph->num_nodes() ||
      response.node_ids_size() != graph->num_nodes()) {
    return absl::InvalidArgumentError(absl::StrCat("the answer has ", response.poses_size(),
                                                   " poses for ", graph->num_nodes(), " nodes"));
  }
  for (int i = 0; i < graph->num_nodes(); ++i) {
    const int64_t id = graph->node_ids.empty() ? i : graph->node_ids[i];
    if (response.node_ids(i) != id) {
      return absl::InvalidArgumentError(absl::StrCat("the answer's node ", i, " has id ",
                                                     response.node_ids(i), ", expected ", id));
    }
    const v1::Pose2& pose = response.poses(i);
    graph->poses[i] = Pose2{pose.x_m(), pose.y_m(), pose.theta_rad()};
  }
  graph->poses_initialized = true;
  return absl::OkStatus();
}

}  // namespace flatvpr::client
