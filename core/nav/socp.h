// A small dense primal–dual interior-point solver for convex quadratic programs
// with second-order-cone constraints (issue 16; DESIGN.md §8: the FlatVPR paper
// solved FlatQP with ECOS, which Debian does not package).
//
// Problem (P positive semidefinite):
//
//   minimise   ½ xᵀPx + qᵀx
//   subject to A x = b                 (p rows, p may be 0)
//              G x + s = h,  s ∈ K      (m rows)
//
//   K = R₊^l × Q^{m₁} × … × Q^{m_k},   Q^m = {(t, u) ∈ R × R^{m−1} : ‖u‖ ≤ t}
//
// (Q¹ = {t ≥ 0}). Its dual variables are y (for A x = b) and z ∈ K (for the
// cone rows); the optimality conditions are
//
//   P x + q + Aᵀy + Gᵀz = 0,  A x = b,  G x + s = h,  s ∈ K,  z ∈ K,  sᵀz = 0.
//
// Method: the infeasible-start primal–dual path-following method of CVXOPT's
// coneqp (L. Vandenberghe, "The CVXOPT linear and quadratic cone program
// solvers", 2010, §§3–4, 8), as also used by ECOS (Domahidi, Chu, Boyd, ECC 2013):
//   - Nesterov–Todd scaling W (block-diagonal, symmetric, recomputed from s and
//     z every iteration) with W z = W⁻¹ s = λ; on R₊ W = diag(√(s/z)), on a
//     cone Q^m W = β W̄ with β = (sᵀJs / zᵀJz)^¼ and W̄ the hyperbolic
//     reflection built from the normalised NT point w̄ (J = diag(1, −1, …, −1));
//   - each Newton system, with the cone rows eliminated,
//       [P + GᵀW⁻²G  Aᵀ] [Δx]   [−r_x − GᵀW⁻¹(W⁻¹r_z + λ⋄r_s)]
//       [A           0 ] [Δy] = [−r_y                         ],
//     is solved densely (partial-pivoting LU with a tiny static
//     regularisation, 1e-12 of the data's scale), then refined iteratively
//     against the unreduced scaled KKT system, which the reduction solves
//     poorly once W is ill-conditioned near the optimum; λ⋄ is the inverse
//     of the Jordan product with λ;
//   - Mehrotra's predictor–corrector: an affine step (r_s = −λ∘λ), the
//     centering σ = (gap after the affine step / gap)³, and the combined step
//     r_s = −λ∘λ − Δs̃_a∘Δz̃_a + σμe, μ = sᵀz / (l + k); steps of 0.99 of the
//     distance to the cone's boundary, at most 1.
// The iterates solve the problem with its objective scaled by
// 1 / max(1, max|q_i|, max|P_ij|) (a large q otherwise puts the start far
// outside the feasible set, from which the method crawls); everything
// reported (duals, residuals, objective) is the original problem's.
// The start point is CVXOPT's: the least-squares point of the system with
// W = I, s and z shifted into the cone's interior.
//
// Termination (residuals relative, as CVXOPT's):
//   primal_residual = max(‖Ax − b‖ / max(1, ‖b‖), ‖Gx + s − h‖ / max(1, ‖h‖)),
//   dual_residual   = ‖Px + q + Aᵀy + Gᵀz‖ / max(1, ‖q‖),
//   gap = sᵀz;  relative gap = gap / |primal objective| (or / dual objective)
// kOptimal when both residuals ≤ feasibility_tolerance and the gap ≤
// abs_gap_tolerance or the relative gap ≤ rel_gap_tolerance.
// Infeasibility is reported only on an explicit certificate found in the
// iterates (no homogeneous embedding):
//   kPrimalInfeasible: (ŷ, ẑ) = (y, z) / −(bᵀy + hᵀz), ẑ ∈ int K, with
//     ‖Aᵀŷ + Gᵀẑ‖ ≤ infeasibility_tolerance — then no feasible x has
//     ‖x‖ < 1 / ‖Aᵀŷ + Gᵀẑ‖ (Farkas);
//   kDualInfeasible: x̂ = x / −qᵀx, ŝ = s / −qᵀx with
//     max(‖Px̂‖, ‖Ax̂‖, ‖Gx̂ + ŝ‖) ≤ infeasibility_tolerance — a direction of
//     unbounded descent (up to that tolerance).
// Anything else that does not converge ends in kMaxIterations (the last
// iterate is returned, not claimed optimal), or in kNumericalError when the
// scaling or the linear solve breaks down. A needs full row rank and the
// problem should have a strictly feasible point for fast convergence.
//
// Dense throughout: meant for tens of variables and rows (FlatQP has 20
// variables, 60 cone rows). Thread-compatible: SolveSocp uses no shared state.
#ifndef FLATVPR_CORE_NAV_SOCP_H_
#define FLATVPR_CORE_NAV_SOCP_H_

#include <Eigen/Core>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace flatvpr::nav {

// The data of one problem; n = q.size() variables, p = A.rows(), m = G.rows().
struct SocpProblem {
  Eigen::MatrixXd P;  // n×n, symmetric positive semidefinite
  Eigen::VectorXd q;  // n
  Eigen::MatrixXd A;  // p×n (p = 0: no equality constraints; 0×0 accepted)
  Eigen::VectorXd b;  // p
  Eigen::MatrixXd G;  // m×n (m = 0: no cone constraints; 0×0 accepted)
  Eigen::VectorXd h;  // m
  // l: the first num_linear rows of G, h are the cone R₊^l (componentwise s ≥ 0).
  int num_linear = 0;
  // m₁ … m_k: the rows after them, in order, form second-order cones of these
  // sizes (each ≥ 1; row 0 of a cone is t). l + Σ m_i = m.
  std::vector<int> cone_sizes;
};

struct SocpOptions {
  // Newton steps at most, ≥ 1.
  int max_iterations = 50;
  // Stop when the gap sᵀz is at most this (and the residuals are small), > 0.
  double abs_gap_tolerance = 1e-8;
  // … or when the gap relative to the objective is at most this, > 0.
  double rel_gap_tolerance = 1e-8;
  // Relative primal and dual residuals at the optimum at most this, > 0.
  double feasibility_tolerance = 1e-8;
  // Residual of an infeasibility certificate at most this, > 0 (see above).
  double infeasibility_tolerance = 1e-8;
  // Fraction of the distance to the cone's boundary that a step takes, in (0, 1).
  double step_fraction = 0.99;

  // InvalidArgument naming the first field out of range.
  absl::Status Validate() const;
};

enum class SocpStatus {
  kOptimal,           // the termination test above holds
  kPrimalInfeasible,  // a Farkas certificate (ŷ, ẑ) was found
  kDualInfeasible,    // a direction of unbounded descent was found
  kMaxIterations,     // max_iterations steps without either
  kNumericalError,    // the scaling or the Newton system broke down
};

const char* SocpStatusName(SocpStatus status);

struct [[nodiscard]] SocpSolution {
  SocpStatus status = SocpStatus::kMaxIterations;
  // The last iterate (for kPrimalInfeasible: y, z are the iterate's, not the
  // normalised certificate). s, z ∈ int K for every status but
  // kNumericalError.
  Eigen::VectorXd x;             // n
  Eigen::VectorXd y;             // p, equality duals
  Eigen::VectorXd z;             // m, cone duals
  Eigen::VectorXd s;             // m, cone slacks
  int iterations = 0;            // Newton steps taken
  double primal_residual = 0.0;  // relative, see the termination test
  double dual_residual = 0.0;    // relative
  double gap = 0.0;              // sᵀz
  double objective = 0.0;        // ½ xᵀPx + qᵀx at x
};

// Solves `problem`. A solver outcome (infeasible, not converged) is the
// solution's status, not an error. Errors: InvalidArgument for inconsistent
// dimensions, non-finite data, P not symmetric or not positive semidefinite
// (to round-off), a cone size < 1 or cone sizes that do not add up to G's
// rows, a problem without variables, or bad options.
absl::StatusOr<SocpSolution> SolveSocp(const SocpProblem& problem, const SocpOptions& options = {});

}  // namespace flatvpr::nav

#endif  // FLATVPR_CORE_NAV_SOCP_H_
