// Sparse Levenberg–Marquardt for planar pose graphs (DESIGN.md §7; the FlatVPR
// paper, Supplementary C).
//
// Objective over the poses X = (X_0 … X_{N−1}):
//
//   F(X) = Σ_edges ½ ρ_c(e_kᵀ Ω_k e_k)  +  λ Σ_edges ½ ‖r_f,k‖²
//
// with e_k the geometric residual in the chosen convention and r_f,k the
// feature residual (residuals.h), ρ_c the robust kernel of the edge's class
// (robust_kernel.h); λ = feature_weight (the feature term needs one
// descriptor row per node). χ² = Σ eᵀ Ω e (not halved, no kernel).
//
// One iteration reads Linearize → BuildNormalEquations → SolveDamped →
// AcceptOrReject:
//   - Linearize: per edge the 3×3 Jacobians (IRLS-weighted for kernels)
//     and, when λ > 0, the feature residual's 2×3 Jacobians, whose
//     Gauss–Newton block λ J_fᵀ J_f is added to the same 6×6 block (W of the
//     feature term = Ω's position block, in the chosen convention);
//   - BuildNormalEquations: H = Σ JᵀΩJ, g = Σ JᵀΩe from per-edge 6×6 blocks,
//     assembled as Triplets → Eigen::SparseMatrix (upper triangle); the
//     gauge is fixed by a prior ½ K ‖x_0 ⊟ x_0⁰‖² on node 0 (and on any fixed
//     node) at its initial value, K = gauge_stiffness: K on the 3×3 diagonal
//     block, K (x_0 ⊟ x_0⁰) in the gradient, the prior's value in F (so that
//     the anchored node returns to x_0⁰ instead of drifting by −g_0/K per
//     iteration);
//   - SolveDamped: (H + D) h = −g, D = diag(λ_LM·|H_ii| + 1e-5), by sparse
//     Cholesky (SimplicialLDLT, or CHOLMOD when built with it). When the
//     factorization reports the matrix not positive definite, a shift μI
//     (μ = 1e-8·max H_ii outside the gauge blocks, ×100 per retry) is
//     added: the sparse counterpart of the paper's spectral shift, without
//     any eigen-decomposition;
//   - AcceptOrReject: gain ratio ϱ = (F(x) − F(x ⊞ h)) / (−gᵀh − ½ hᵀHh);
//     ϱ > 0 accepts and sets λ_LM ← λ_LM·max(1/3, 1 − (2ϱ − 1)³), ν ← 2;
//     otherwise λ_LM ← λ_LM·ν, ν ← 2ν (Madsen, Nielsen, Tingleff, "Methods
//     for Non-Linear Least Squares Problems", 2004, §3.2, eq. 3.13).
// Stops when an accepted step changes F by less than function_tolerance
// relative, when the step is negligible (parameter_tolerance), after
// max_iterations iterations (accepted or not), or when λ_LM exceeds
// max_damping.
//
// F as reported includes the gauge prior (0 at the start, ~0 at the end).
// Thread-compatible: SolvePoseGraph uses no shared state.
#ifndef FLATVPR_CORE_PGO_POSE_GRAPH_SOLVER_H_
#define FLATVPR_CORE_PGO_POSE_GRAPH_SOLVER_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/pgo/pose_graph.h"
#include "core/pgo/residuals.h"
#include "core/pgo/robust_kernel.h"

namespace flatvpr::pgo {

enum class LinearSolverType {
  kSimplicialLdlt,  // Eigen's SimplicialLDLT (AMD ordering)
  kCholmod,         // SuiteSparse CHOLMOD (simplicial LLᵀ) via Eigen's CholmodSupport
};

// Whether this build links CHOLMOD (FLATVPR_PGO_USE_CHOLMOD at configure time).
bool CholmodAvailable();
// The linear solver that measured faster in bench/pgo: SimplicialLDLT (see
// the .cc for the numbers).
LinearSolverType DefaultLinearSolver();

struct PoseGraphSolverOptions {
  // Which geometric residual Ω weights (residuals.h).
  ResidualConvention convention = ResidualConvention::kG2o;
  // Iterations (linear solves, accepted or rejected), ≥ 1.
  int max_iterations = 15;
  // Stop when an accepted step reduces F by less than this fraction of F.
  double function_tolerance = 1e-6;
  // Also stop when the step is negligible: ‖h‖ ≤ tol·(‖x‖ + tol), ≥ 0
  // (reached only at a numerically exact optimum).
  double parameter_tolerance = 1e-10;
  // λ_LM of the first iteration, > 0.
  double initial_damping = 1e-4;
  // The constant added to every damped diagonal entry (the "+ 1e-5"), ≥ 0.
  double diagonal_floor = 1e-5;
  // Stop (kDampingLimit) when λ_LM grows beyond this.
  double max_damping = 1e16;
  // K: added to the diagonal of node 0's (and fixed nodes') block, > 0.
  double gauge_stiffness = 1e8;
  // Kernels per edge class.
  RobustKernel odometry_kernel;
  RobustKernel loop_kernel;
  // λ: weight of the feature residual, ≥ 0; > 0 requires node descriptors.
  double feature_weight = 0.0;
  // ε in the feature residual's t_raw, > 0.
  double feature_epsilon = 1e-9;
  // Shift retries when the damped system is not positive definite, ≥ 0.
  int max_shift_attempts = 8;
  LinearSolverType linear_solver = DefaultLinearSolver();

  // InvalidArgument naming the first bad field; also when CHOLMOD is asked
  // for but not built in.
  absl::Status Validate() const;
};

enum class TerminationType {
  kConvergence,          // relative cost change < function_tolerance, or a
                         // negligible step (parameter_tolerance)
  kMaxIterations,        // max_iterations reached
  kDampingLimit,         // λ_LM > max_damping: no step reduces F
  kLinearSolverFailure,  // not positive definite even after all shifts
};

const char* TerminationTypeName(TerminationType type);

// One LM iteration (iteration 0 is the initial state, no step).
struct IterationStats {
  int iteration = 0;
  double cost = 0.0;        // F after the iteration (the accepted state)
  double chi2 = 0.0;        // χ² of the accepted state
  double trial_cost = 0.0;  // F at x ⊞ h (whether accepted or not)
  double step_norm = 0.0;   // ‖h‖₂ (metres and radians mixed)
  double damping = 0.0;     // λ_LM used for this step
  double shift = 0.0;       // μ added for positive definiteness (0 = none)
  double gain_ratio = 0.0;  // ϱ
  bool step_accepted = false;
  double time_s = 0.0;  // wall time of this iteration
};

struct [[nodiscard]] PoseGraphSummary {
  TerminationType termination = TerminationType::kMaxIterations;
  std::string message;
  LinearSolverType linear_solver = LinearSolverType::kSimplicialLdlt;
  double initial_cost = 0.0;
  double final_cost = 0.0;
  double initial_chi2 = 0.0;
  double final_chi2 = 0.0;
  int num_iterations = 0;  // LM iterations run (accepted + rejected)
  int num_accepted_steps = 0;
  double total_time_s = 0.0;
  std::vector<IterationStats> iterations;  // [0] = initial state

  // One line: termination, iterations, cost and χ² initial → final, time.
  std::string BriefReport() const;
};

// F and χ² of `graph`'s current poses under `options` (kernels, λ).
struct PoseGraphCost {
  double cost = 0.0;  // F
  double chi2 = 0.0;  // Σ eᵀΩe
};

// Evaluates the objective without changing anything. Errors: those of
// SolvePoseGraph's validation.
absl::StatusOr<PoseGraphCost> EvaluatePoseGraph(
    const PoseGraphSolverOptions& options, const PoseGraph& graph,
    const DescriptorMatrixD* node_descriptors = nullptr);

// Minimizes F over graph->poses in place, starting from them (call
// InitializeFromOdometry first when !poses_initialized). `node_descriptors`:
// row i = f(x_i), needed iff feature_weight > 0. A poor numerical outcome is
// reported in the Summary, not as an error. Errors: InvalidArgument for bad
// options, an invalid graph (ValidatePoseGraph), uninitialized poses, or
// missing / mis-sized / non-finite descriptors.
absl::StatusOr<PoseGraphSummary> SolvePoseGraph(
    const PoseGraphSolverOptions& options, PoseGraph* graph,
    const DescriptorMatrixD* node_descriptors = nullptr);

}  // namespace flatvpr::pgo

#endif  // FLATVPR_CORE_PGO_POSE_GRAPH_SOLVER_H_
