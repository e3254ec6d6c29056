// Absolute trajectory error (ATE) of a planar trajectory against ground truth
// (DESIGN.md §7: "evaluate with ATE mean (and max)").
//
// With an alignment T = (R(φ), t) applied to the estimate,
//
//   e_i = ‖R(φ) p̂_i + t − p_i‖   (positions only, metres)
//   ATE mean = (1/N) Σ e_i,  RMSE = √((1/N) Σ e_i²),  max = max_i e_i.
//
// kRigid chooses T minimising Σ e_i² in closed form (Horn / Umeyama without
// scale, in 2-D): with centred positions p̂'_i, p'_i,
//   φ = atan2(Σ (p̂'_x p'_y − p̂'_y p'_x), Σ (p̂'_x p'_x + p̂'_y p'_y)),
//   t = p̄ − R(φ) p̂̄.
// kNone uses T = identity (both trajectories already share a frame, e.g.
// when the first pose is pinned at the ground truth's). Thread-compatible.
#ifndef FLATVPR_CORE_PGO_TRAJECTORY_ERROR_H_
#define FLATVPR_CORE_PGO_TRAJECTORY_ERROR_H_

#include <vector>

#include "absl/status/statusor.h"
#include "core/common/types.h"

namespace flatvpr::pgo {

enum class TrajectoryAlignment { kNone, kRigid };

struct [[nodiscard]] TrajectoryError {
  double mean_m = 0.0;
  double rmse_m = 0.0;
  double max_m = 0.0;
  Pose2 alignment;  // T applied to the estimate (identity for kNone)
};

// ATE of `estimate` against `truth` (same length, pose i ↔ pose i).
// Errors: InvalidArgument when the lengths differ, are zero, or a value is
// not finite.
absl::StatusOr<TrajectoryError> AbsoluteTrajectoryError(const std::vector<Pose2>& estimate,
                                                        const std::vector<Pose2>& truth,
                                                        TrajectoryAlignment alignment);

}  // namespace flatvpr::pgo

#endif  // FLATVPR_CORE_PGO_TRAJECTORY_ERROR_H_
