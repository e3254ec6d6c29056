// The E-step of FlatVPR's self-organizing map construction (DESIGN.md §3,
// the paper's Supplementary A): per-frame criteria computed on the rectified
// descriptors z of one traversal, a greedy re-selection of the anchors under
// a fixed budget (or a target interpolation error), and least-squares
// ("fitted") anchor values as an option beyond the paper.
//
// Criteria, for frames i with arc lengths s_i:
//   linearity   R_i = ‖z_i − ẑ(s_i)‖², ẑ the piecewise-linear interpolation
//               between the current anchors (0 at anchors);
//   curvature   C_i = ‖z(s_i + h) − z(s_i − h)‖ / (s⁺ − s⁻), the frames
//               nearest s_i ± h standing for z(s_i ± h) (one-sided at the ends):
//               a finite-difference ‖∇_s z‖ over a window that averages out
//               per-frame noise;
//   robustness  V_i = (1/K) Σ_k ‖z_i^(k) − z̄_i‖², the spread of the rectified
//               descriptors of K aligned traversals at frame i's place
//               (alignment by position is the caller's: see core/em).
//
// Selection (SelectAnchorsEStep):
//   1. keep the first and last frames, and the round(keep_ratio·m) of the m
//      previous interior anchors whose removal would cost most
//      (Σ R over the merged segment minus Σ R over its two halves);
//   2. add frames greedily, one at a time, by the score
//        w_lin·R_i/R̄ + w_curv·(C_i/C̄)·min(1, g_i/Δ̄) − w_rob·V_i/V̄,
//      where R̄, C̄, V̄ are the criteria's means at the start of the step,
//      g_i the arc-length gap from frame i to its nearest anchor and
//      Δ̄ = route length / (budget − 1) (so curvature asks for anchors where
//      z bends AND none is near), among frames at least min_separation_m
//      from every anchor; after each addition R is recomputed on the two
//      new segments only;
//   3. stop at the budget, or when the mean R over all frames reaches the
//      target (when one is set), or when no frame is eligible.
//
// Fitted anchors: Z* = argmin_Z Σ_i ‖z_i − (1 − t_i)·Z_A(i) − t_i·Z_B(i)‖², a
// banded (tridiagonal) normal system over the anchors, solved column-wise by
// the Thomas algorithm in double precision.
//
// Thread-safety: all functions are pure.
#ifndef FLATVPR_CORE_MAP_ANCHOR_SELECTION_H_
#define FLATVPR_CORE_MAP_ANCHOR_SELECTION_H_

#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/float16.h"
#include "core/common/types.h"
#include "core/map/sparse_map.h"

namespace flatvpr::map {

struct EStepOptions {
  // Weights of the criteria (each ≥ 0, at least one of linearity/curvature
  // > 0). Robustness needs aligned traversals; with none it is ignored.
  double linearity_weight = 1.0;
  double curvature_weight = 0.0;
  double robustness_weight = 0.0;
  // Total anchors wanted, first and last included (≥ 2). 0: no budget, the
  // target error alone decides (then target_mean_residual must be > 0).
  int anchor_budget = 0;
  // > 0: stop adding once the mean R over all frames is at most this.
  double target_mean_residual = 0.0;
  // Fraction of the previous interior anchors kept, in [0, 1] (paper: 0.3-0.5).
  double keep_ratio = 0.4;
  // No new anchor closer than this to another, metres of arc length (≥ 0).
  double min_separation_m = 10.0;
  // Half-window h of the curvature finite difference, metres (> 0).
  double curvature_window_m = 10.0;

  absl::Status Validate() const;
};

// R_i for every frame under `anchors` (strictly increasing frame indices,
// first 0 and last N − 1). InvalidArgument for mismatched sizes or bad anchors.
absl::StatusOr<std::vector<double>> InterpolationResiduals(
    const DescriptorMatrix& z, const std::vector<double>& arc_length_m,
    const std::vector<int>& anchors);

// C_i for every frame (see the header). InvalidArgument for mismatched
// sizes, fewer than 2 frames or window_m ≤ 0.
absl::StatusOr<std::vector<double>> CurvatureScores(const DescriptorMatrix& z,
                                                    const std::vector<double>& arc_length_m,
                                                    double window_m);

// V_i for every frame: `aligned[k]` row i is traversal k's rectified
// descriptor at frame i's place; z itself counts as one of the traversals.
// InvalidArgument when a matrix's shape differs from z's.
absl::StatusOr<std::vector<double>> AcrossTraversalVariance(
    const DescriptorMatrix& z, const std::vector<DescriptorMatrix>& aligned);

// One E-step (see the header): the new anchors, sorted, first and last frame
// included. `previous_anchors` as for InterpolationResiduals;
// `variance` is empty or one V_i per frame. InvalidArgument for invalid
// options, sizes or anchors.
absl::StatusOr<std::vector<int>> SelectAnchorsEStep(const DescriptorMatrix& z,
                                                    const std::vector<double>& arc_length_m,
                                                    const std::vector<int>& previous_anchors,
                                                    const std::vector<double>& variance,
                                                    const EStepOptions& options);

// |A ∩ B| / |A ∪ B| of two anchor sets (1 when both are empty).
double Jaccard(const std::vector<int>& a, const std::vector<int>& b);

// The least-squares anchor values (see the header), one row per anchor.
// InvalidArgument as InterpolationResiduals.
absl::StatusOr<DescriptorMatrix> FitAnchorDescriptors(const DescriptorMatrix& z,
                                                      const std::vector<double>& arc_length_m,
                                                      const std::vector<int>& anchors);

// Least-squares values g_k at knots (strictly increasing arc lengths, not
// necessarily frames) so that the linear interpolation between knots best
// reproduces every frame (frames beyond the knots are clamped to the end
// knots), plus smoothness · Σ‖g_{k+1} − g_k‖² so that a knot with no frame
// nearby takes its neighbours' values:
//   min Σ_i ‖z_i − ĝ(s_i)‖² + λ Σ_k ‖g_{k+1} − g_k‖².
// InvalidArgument for mismatched sizes, fewer than 2 knots, knots not
// increasing or smoothness ≤ 0.
absl::StatusOr<DescriptorMatrix> FitKnotValues(const DescriptorMatrix& z,
                                               const std::vector<double>& arc_length_m,
                                               const std::vector<double>& knots_m,
                                               double smoothness = 1e-3);

// The anchor map a build stores: BuildSparseMap of `descriptors` (one per
// pose, at `arc_length_m`) at `anchors`, its values least-squares fitted
// (FitAnchorDescriptors) when `fitted`, and rounded through float16 when
// `storage` is kFloat16 (what the map file gives back, so that metrics and
// searches see the stored values). Errors as those two functions.
absl::StatusOr<SparseMap> BuildAnchorMap(const std::vector<Pose2>& poses,
                                         const DescriptorMatrix& descriptors,
                                         const std::vector<double>& arc_length_m,
                                         const std::vector<int>& anchors,
                                         double polyline_tolerance_m, bool fitted,
                                         FloatStorage storage);

}  // namespace flatvpr::map

#endif  // FLATVPR_CORE_MAP_ANCHOR_SELECTION_H_
