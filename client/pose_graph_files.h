// Pose graphs from a user's files (g2o / TORO read by core/io) to and from
// the API's OptimizePoseGraph messages.
//
// Only the core/io readers' data types are used (the client never links the
// numerical core). Functions are pure.
#ifndef FLATVPR_CLIENT_POSE_GRAPH_FILES_H_
#define FLATVPR_CLIENT_POSE_GRAPH_FILES_H_

#include "absl/status/status.h"
#include "core/io/pose_graph_io.h"
#include "flatvpr/v1/pgo.pb.h"

namespace flatvpr::client {

// `graph` (e.g. read from a g2o file by core/io) as a request graph: node i
// with id node_ids[i] (or i), its pose as the initial estimate, `fixed` for
// graph.fixed_nodes; every edge with its full information and class.
// Precondition: graph.poses_initialized.
v1::PoseGraphInput PoseGraphToProto(const pgo::PoseGraph& graph);
// The graph of `graph` with the poses replaced by an answer's optimized
// ones (same node order). InvalidArgument when the answer's node ids differ
// from the graph's.
absl::Status ApplyOptimizedPoses(const v1::OptimizePoseGraphResponse& response,
                                 pgo::PoseGraph* graph);

}  // namespace flatvpr::client

#endif  // FLATVPR_CLIENT_POSE_GRAPH_FILES_H_
