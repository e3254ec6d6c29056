// The body shared by g2o_fuzz.cc and toro_fuzz.cc: parses the input with
// `parse` (io::ParseG2o or io::ParseToro, core/io/pose_graph_io.h) and checks
// the invariants of an accepted graph:
//   * pgo::ValidatePoseGraph accepts it, node ids are strictly ascending and
//     each edge's class is pgo::ClassifyEdge of its endpoints;
//   * `format` (FormatG2o / FormatToro) of it parses back to the same graph,
//     bit for bit;
//   * pgo::InitializeFromOdometry on it returns (any status) without a crash.
#ifndef FLATVPR_FUZZ_POSE_GRAPH_FUZZ_H_
#define FLATVPR_FUZZ_POSE_GRAPH_FUZZ_H_

#include <cstddef>
#include <cstdint>
#include <string>

#include "core/io/pose_graph_io.h"
#include "core/pgo/pose_graph.h"
#include "fuzz/fuzz_util.h"

namespace flatvpr::fuzz {

inline bool SamePose(const Pose2& a, const Pose2& b) {
  return SameBits(a.x_m, b.x_m) && SameBits(a.y_m, b.y_m) && SameBits(a.theta_rad, b.theta_rad);
}

inline bool SameGraph(const pgo::PoseGraph& a, const pgo::PoseGraph& b) {
  if (a.poses_initialized != b.poses_initialized || a.node_ids != b.node_ids ||
      a.fixed_nodes != b.fixed_nodes || a.poses.size() != b.poses.size() ||
      a.edges.size() != b.edges.size()) {
    return false;
  }
  for (size_t i = 0; i < a.poses.size(); ++i) {
    if (!SamePose(a.poses[i], b.poses[i])) return false;
  }
  for (size_t k = 0; k < a.edges.size(); ++k) {
    const pgo::PoseGraphEdge& ea = a.edges[k];
    const pgo::PoseGraphEdge& eb = b.edges[k];
    if (ea.from != eb.from || ea.to != eb.to || ea.edge_class != eb.edge_class ||
        !SamePose(ea.measurement, eb.measurement)) {
      return false;
    }
    for (int i = 0; i < 9; ++i) {
      if (!SameBits(ea.information.data()[i], eb.information.data()[i])) return false;
    }
  }
  return true;
}

template <typename Parse, typename Format>
void FuzzPoseGraphText(const uint8_t* data, size_t size, Parse parse, Format format) {
  const absl::StatusOr<pgo::PoseGraph> graph = parse(AsText(data, size), "fuzz.graph");
  if (!graph.ok()) return;
  FLATVPR_FUZZ_CHECK(pgo::ValidatePoseGraph(*graph).ok());
  FLATVPR_FUZZ_CHECK(graph->node_ids.size() == graph->poses.size());
  for (size_t i = 1; i < graph->node_ids.size(); ++i) {
    FLATVPR_FUZZ_CHECK(graph->node_ids[i] > graph->node_ids[i - 1]);
  }
  for (const pgo::PoseGraphEdge& edge : graph->edges) {
    FLATVPR_FUZZ_CHECK(edge.edge_class == pgo::ClassifyEdge(edge.from, edge.to));
  }
  const std::string text = format(*graph);
  const absl::StatusOr<pgo::PoseGraph> again = parse(text, "again.graph");
  FLATVPR_FUZZ_CHECK(again.ok());
  FLATVPR_FUZZ_CHECK(SameGraph(*graph, *again));
  pgo::PoseGraph initialized = *graph;
  (void)pgo::InitializeFromOdometry(&initialized);
}

}  // namespace flatvpr::fuzz

#endif  // FLATVPR_FUZZ_POSE_GRAPH_FUZZ_H_
