// Geometric verification of loop-closure candidates before they join a pose
// graph (DESIGN.md §7, "beyond the paper").
//
// A candidate (a → b) with measurement Z_ab and information Ω is consistent
// with the current estimate when its χ² gate holds:
//
//   s = eᵀ Ω e ≤ chi2_threshold,   e = GeometricResidual(convention, X_a, X_b, Z_ab)
//
// (default threshold: the 99% quantile of χ² with 3 degrees of freedom,
// 11.345). The candidate's own Ω is used, so the gate is only as wide as the
// measurement is uncertain; callers that expect drift should pass a
// correspondingly weaker Ω or a larger threshold. Where the candidates come
// from (place queries of a session against its own map) is the caller's
// business. Thread-compatible.
#ifndef FLATVPR_CORE_PGO_LOOP_CLOSURE_H_
#define FLATVPR_CORE_PGO_LOOP_CLOSURE_H_

#include <Eigen/Core>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/pgo/pose_graph.h"
#include "core/pgo/residuals.h"

namespace flatvpr::pgo {

struct LoopClosureCandidate {
  int from = 0;       // node index a
  int to = 0;         // node index b
  Pose2 measurement;  // Z_ab
  Eigen::Matrix3d information = Eigen::Matrix3d::Identity();
};

struct LoopClosureGateOptions {
  ResidualConvention convention = ResidualConvention::kG2o;
  // Accept when eᵀΩe ≤ this (> 0).
  double chi2_threshold = 11.345;
  // Reject candidates whose endpoints are fewer than this many indices apart
  // (≥ 1; temporal neighbours are odometry, not loops).
  int min_index_separation = 1;

  absl::Status Validate() const;
};

struct [[nodiscard]] LoopClosureVerification {
  std::vector<double> chi2;    // per candidate, eᵀΩe at the current estimate
  std::vector<bool> accepted;  // per candidate
  int num_added = 0;
};

// Gates every candidate against graph->poses and appends the accepted ones to
// graph->edges as EdgeClass::kLoop, in candidate order. Errors: InvalidArgument
// for bad options, an invalid graph, uninitialized poses, or a candidate with
// endpoints out of range / equal, non-finite values or a non-symmetric Ω
// (naming the candidate); nothing is added then.
absl::StatusOr<LoopClosureVerification> VerifyAndAddLoopClosures(
    const std::vector<LoopClosureCandidate>& candidates, const LoopClosureGateOptions& options,
    PoseGraph* graph);

}  // namespace flatvpr::pgo

#endif  // FLATVPR_CORE_PGO_LOOP_CLOSURE_H_
