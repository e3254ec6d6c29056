// FlatQP: the next-best-view trajectory planner of the FlatVPR paper
// (Supplementary D; DESIGN.md §8, issue 16), a second-order-cone QP solved by
// SolveSocp (socp.h; the paper used ECOS).
//
// Differential flatness: the planar robot's flat output is its position
// z(t) = (x, y); heading and inputs follow from z and its derivatives, so the
// planner works on a double integrator in the plane. Over N steps of Δt,
// k = 0 … N−1:
//
//   p_{k+1} = p_k + v_k Δt + ½ a_k Δt²,   v_{k+1} = v_k + a_k Δt,
//
// from the start (p_0, v_0). The decision variables are the accelerations
// a_0 … a_{N−1} (2N values); p and v are affine in them. The plan solves
//
//   minimise   w_track ‖p_N − z_target‖² + w_smooth Σ_{k<N} ‖a_k‖²
//   subject to ‖v_k‖ ≤ v_max,  k = 1 … N      (N cones Q³)
//              ‖a_k‖ ≤ a_max,  k = 0 … N−1    (N cones Q³)
//
// A target out of reach is not an error: the limits clamp the plan, which
// ends as close as w_track / w_smooth and the limits allow. With w_smooth > 0
// the plan also trades terminal error for smoothness: without active limits
// the terminal error is d / (1 + (w_track / w_smooth)‖c‖²), d = z_target −
// p_0 − NΔt v_0, c_k = Δt²(N − k − ½) (≈ 16 % of d with the defaults).
//
// Defaults: N = 10, Δt = 0.2 s, v_max = 1.5 m/s, a_max = 1.0 m/s² (the
// paper's), w_track = 1, w_smooth = 0.1 (issue 16's). One plan takes ~0.15 ms
// (bench/nav); the cost grows about cubically with N (~8 ms at N = 50).
// Thread-compatible: PlanFlatTrajectory uses no shared state.
#ifndef FLATVPR_CORE_NAV_FLAT_QP_H_
#define FLATVPR_CORE_NAV_FLAT_QP_H_

#include <Eigen/Core>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/nav/socp.h"

namespace flatvpr::nav {

struct FlatQpOptions {
  // N: steps of the horizon, in [1, 200].
  int horizon_steps = 10;
  // Δt: seconds per step, finite and > 0.
  double dt_s = 0.2;
  // v_max: the speed limit on v_1 … v_N, m/s, finite and > 0.
  double max_speed_mps = 1.5;
  // a_max: the acceleration limit on a_0 … a_{N−1}, m/s², finite and > 0.
  double max_accel_mps2 = 1.0;
  // Weight of the terminal error ‖p_N − z_target‖² (1/m²), finite and ≥ 0.
  double w_track = 1.0;
  // Weight of Σ‖a_k‖² (s⁴/m²), finite and ≥ 0; not both weights 0.
  double w_smooth = 0.1;
  // The interior-point solver's options.
  SocpOptions solver;

  // InvalidArgument naming the first field out of range.
  absl::Status Validate() const;
};

struct [[nodiscard]] FlatQpPlan {
  // p_0 … p_N (positions[0] is the start), metres, in the input's frame.
  std::vector<Eigen::Vector2d> positions;
  // v_0 … v_N (velocities[0] is the start), m/s.
  std::vector<Eigen::Vector2d> velocities;
  // a_0 … a_{N−1}, m/s²; positions and velocities are their exact roll-out.
  std::vector<Eigen::Vector2d> accelerations;
  // The solver's outcome; the plan is the optimum only for kOptimal (else the
  // solver's last iterate, rolled out: check before driving it).
  SocpStatus status = SocpStatus::kMaxIterations;
  int iterations = 0;                // interior-point iterations (0: no free step)
  double cost = 0.0;                 // the objective above at the plan
  double terminal_distance_m = 0.0;  // ‖p_N − z_target‖
};

// Plans from `position` (m) and `velocity` (m/s) toward `target` (m).
// Errors: InvalidArgument for bad options, a non-finite input (named), or a
// start speed ‖v_0‖ > v_max + a_max·Δt (beyond a relative 1e-12 of
// round-off), which no acceleration within a_max brings within v_max in one
// step (the problem would be infeasible). Within a relative 1e-9 of that
// limit the first step is fixed to a_0 = −a_max v̂_0 (the only feasible one at
// the limit; an interior-point method cannot enter a feasible set that thin)
// and the remaining N − 1 steps are optimised.
absl::StatusOr<FlatQpPlan> PlanFlatTrajectory(const Eigen::Vector2d& position,
                                              const Eigen::Vector2d& velocity,
                                              const Eigen::Vector2d& target,
                                              const FlatQpOptions& options = {});

}  // namespace flatvpr::nav

#endif  // FLATVPR_CORE_NAV_FLAT_QP_H_
