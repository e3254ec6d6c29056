// A planar pose graph: nodes with an estimate, edges with a measured relative
// pose and a 3×3 information matrix (DESIGN.md §7).
//
// Node i's pose X_i maps points of the robot frame at node i into the world
// frame. An edge (a → b) measures Z_ab ≈ X_a⁻¹∘X_b, with information Ω (the
// inverse covariance of the residual, ordered x, y, θ). Which residual Ω
// weights (g2o's or the paper's) is chosen by the solver, see residuals.h.
//
// A plain value type, filled by the file readers of core/io or by the caller;
// thread-compatible.
#ifndef FLATVPR_CORE_PGO_POSE_GRAPH_H_
#define FLATVPR_CORE_PGO_POSE_GRAPH_H_

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "absl/status/status.h"
#include "core/common/types.h"

namespace flatvpr::pgo {

// Edge classes carry their own robust kernel in the solver.
enum class EdgeClass {
  kOdometry,  // consecutive nodes (dead reckoning)
  kLoop,      // any other pair (loop closures)
};

struct PoseGraphEdge {
  int from = 0;                                               // node index a (not the file id)
  int to = 0;                                                 // node index b
  Pose2 measurement;                                          // Z_ab: pose of b in a's frame
  Eigen::Matrix3d information = Eigen::Matrix3d::Identity();  // Ω, symmetric PSD
  EdgeClass edge_class = EdgeClass::kOdometry;
};

struct PoseGraph {
  // Node i's estimate X_i (indices 0..N−1).
  std::vector<Pose2> poses;
  // The file's id of node i (ascending; equal to i for graphs built in code
  // when left empty).
  std::vector<int64_t> node_ids;
  // False when the source had no vertices: `poses` are then placeholders
  // until InitializeFromOdometry() fills them.
  bool poses_initialized = true;
  std::vector<PoseGraphEdge> edges;
  // Node indices held fixed (g2o FIX lines); node 0 is always gauge-fixed.
  std::vector<int> fixed_nodes;

  int num_nodes() const { return static_cast<int>(poses.size()); }
  int num_edges() const { return static_cast<int>(edges.size()); }
};

// The class an edge gets from its endpoints: kOdometry when |to − from| = 1
// (consecutive node indices), kLoop otherwise.
EdgeClass ClassifyEdge(int from, int to);

// Checks the graph's invariants: at least one node, node_ids empty or one per
// node, endpoints in range and distinct, fixed nodes in range, all values
// finite, information symmetric (up to 1e-9 relative). InvalidArgument names
// the offending edge or node.
absl::Status ValidatePoseGraph(const PoseGraph& graph);

// The initial estimate by chaining odometry: X_0 = identity (or the current
// poses[0] when poses_initialized), X_{i+1} = X_i∘Z_{i,i+1}, using the first
// edge between i and i+1 in either direction (inverted when it is stored as
// i+1 → i). Sets poses_initialized. InvalidArgument when some consecutive pair
// has no edge (naming the pair) or the graph is invalid.
absl::Status InitializeFromOdometry(PoseGraph* graph);

}  // namespace flatvpr::pgo

#endif  // FLATVPR_CORE_PGO_POSE_GRAPH_H_
