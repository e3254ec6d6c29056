// Initial estimates for pose graphs that plain Levenberg–Marquardt cannot
// repair from their own initial guess.
//
// Rotation-first (chordal) initialization, two linear least-squares problems
// (Carlone, Tron, Daniilidis, Dellaert, "Initialization techniques for 3D
// SLAM: a survey on rotation estimation and its use in pose graph
// optimization", ICRA 2015, for the chordal relaxation; Carlone et al.,
// "A fast and accurate approximation for planar pose graph optimization",
// IJRR 2014, for orientations first, then positions):
//
//  1. Orientations. Relax R(θ_i) to r_i = (cos θ_i, sin θ_i) ∈ R² with no
//     unit-norm constraint; R(θ_b) = R(θ_a) R(θ_z) becomes linear:
//       min_r Σ w_ab ‖r_b − R(θ_z) r_a‖²,   r_0 fixed,   θ_i = atan2(r_i),
//     w_ab = 1 / (Ω⁻¹)_θθ (the orientation's marginal information). No 2π
//     ambiguity to resolve (an earlier version unwrapped the angles along a
//     spanning tree instead; on M3500b it stopped at χ² 3906, not 2055).
//  2. Positions, with the orientations fixed, the residual's translation part
//     is linear in t:  e_t = A_ab (t_b − t_a) − c_ab with
//       kG2o:   A = (R(θ_a) R(θ_z))ᵀ,  c = R(θ_z)ᵀ t_z
//       kPaper: A = R(θ_a)ᵀ,           c = t_z
//     and  min_t Σ e_tᵀ W_ab e_t,  t_0 fixed,  W_ab = ((Ω⁻¹)_tt)⁻¹.
//
// Both are sparse SPD systems (graph Laplacians) solved by sparse Cholesky.
// The result is a starting point for SolvePoseGraph, not an optimum.
#ifndef FLATVPR_CORE_PGO_INITIALIZATION_H_
#define FLATVPR_CORE_PGO_INITIALIZATION_H_

#include "absl/status/status.h"
#include "core/pgo/pose_graph.h"
#include "core/pgo/residuals.h"

namespace flatvpr::pgo {

// Replaces graph->poses (all but node 0, which keeps its pose, or the
// identity when !poses_initialized) by the rotation-first estimate and sets
// poses_initialized. Errors: InvalidArgument for an invalid graph or one that
// is not connected (naming an unreachable node); Internal if a linear system
// cannot be factorized (an edge without positive information).
absl::Status InitializeRotationFirst(ResidualConvention convention, PoseGraph* graph);

}  // namespace flatvpr::pgo

#endif  // FLATVPR_CORE_PGO_INITIALIZATION_H_
