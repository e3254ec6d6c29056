#include "core/pgo/pose_graph_solver.h"

#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <utility>
#ifdef FLATVPR_PGO_HAVE_CHOLMOD
#include <Eigen/CholmodSupport>
#endif

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/status_macros.h"
#include "core/map/route.h"

namespace flatvpr::pgo {
namespace {

using SparseMatrix = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;
using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// The per-edge pieces of the normal equations: the 6×6 block
// [H_aa H_ab; H_abᵀ H_bb] and the gradient [g_a; g_b].
struct EdgeLinearization {
  Eigen::Matrix3d H_aa;
  Eigen::Matrix3d H_ab;
  Eigen::Matrix3d H_bb;
  Eigen::Vector3d g_a;
  Eigen::Vector3d g_b;
};

// A sparse Cholesky factorization of the damped system, symbolic analysis
// done once (the pattern of H does not change between iterations).
class LinearSolver {
 public:
  explicit LinearSolver(LinearSolverType type) : type_(type) {
#ifdef FLATVPR_PGO_HAVE_CHOLMOD
    if (type_ == LinearSolverType::kCholmod) {
      cholmod_ = std::make_unique<CholmodSolver>();
      // Not-positive-definite is handled by the caller (a shift); keep
      // CHOLMOD's own warning printer quiet.
      cholmod_->cholmod().print = 0;
    }
#endif
  }

  // Factorizes `matrix` (upper triangle); false when it is not positive
  // definite.
  bool Factorize(const SparseMatrix& matrix) {
#ifdef FLATVPR_PGO_HAVE_CHOLMOD
    if (type_ == LinearSolverType::kCholmod) {
      if (!analyzed_) cholmod_->analyzePattern(matrix);
      analyzed_ = true;
      cholmod_->factorize(matrix);
      return cholmod_->info() == Eigen::Success;
    }
#endif
    if (!analyzed_) ldlt_.analyzePattern(matrix);
    analyzed_ = true;
    ldlt_.factorize(matrix);
    // LDLᵀ factors some indefinite matrices too: positive definite iff D > 0.
    return ldlt_.info() == Eigen::Success && ldlt_.vectorD().minCoeff() > 0.0;
  }

  Eigen::VectorXd Solve(const Eigen::VectorXd& rhs) {
#ifdef FLATVPR_PGO_HAVE_CHOLMOD
    if (type_ == LinearSolverType::kCholmod) return cholmod_->solve(rhs);
#endif
    return ldlt_.solve(rhs);
  }

 private:
  LinearSolverType type_;
  bool analyzed_ = false;
  Eigen::SimplicialLDLT<SparseMatrix, Eigen::Upper> ldlt_;
#ifdef FLATVPR_PGO_HAVE_CHOLMOD
  // Simplicial: the supernodal variant measured 2–5× slower here (see
  // DefaultLinearSolver).
  using CholmodSolver = Eigen::CholmodSimplicialLLT<SparseMatrix, Eigen::Upper>;
  std::unique_ptr<CholmodSolver> cholmod_;
#endif
};

// λ_LM and its growth factor ν (Madsen–Nielsen–Tingleff).
struct TrustRegion {
  double damping = 0.0;
  double damping_growth = 2.0;
};

class PoseGraphSolver {
 public:
  PoseGraphSolver(const PoseGraphSolverOptions& options, const PoseGraph& graph,
                  std::vector<FeatureEdgeStats> feature_stats)
      : options_(options),
        graph_(graph),
        feature_stats_(std::move(feature_stats)),
        num_variables_(3 * graph.num_nodes()),
        linearization_(graph.edges.size()),
        gradient_(num_variables_),
        linear_solver_(options.linear_solver) {
    anchored_nodes_ = graph.fixed_nodes;
    anchored_nodes_.push_back(0);
    std::sort(anchored_nodes_.begin(), anchored_nodes_.end());
    anchored_nodes_.erase(std::unique(anchored_nodes_.begin(), anchored_nodes_.end()),
                          anchored_nodes_.end());
    for (int node : anchored_nodes_) anchor_poses_.emplace_back(graph.poses[node]);
    measurements_.reserve(graph.edges.size());
    for (const PoseGraphEdge& edge : graph.edges) measurements_.emplace_back(edge.measurement);
  }

  PoseGraphCost Evaluate(const std::vector<SE2>& poses) const;
  PoseGraphSummary Solve(std::vector<SE2>* poses);

 private:
  // ½ K Σ_anchored ‖x_n ⊟ x_n⁰‖² (the gauge prior) and its gradient.
  double GaugeCost(const std::vector<SE2>& poses) const;
  Eigen::Vector3d GaugeResidual(const std::vector<SE2>& poses, int node) const;

  const RobustKernel& KernelOf(const PoseGraphEdge& edge) const {
    return edge.edge_class == EdgeClass::kLoop ? options_.loop_kernel : options_.odometry_kernel;
  }
  bool UsesFeatures() const { return options_.feature_weight > 0.0; }

  // Per-edge Jacobians and 6×6 blocks at `poses`.
  void Linearize(const std::vector<SE2>& poses);
  // H (upper triangle, gauge included) and g from the per-edge blocks.
  void BuildNormalEquations(const std::vector<SE2>& poses);
  // h solving (H + D + μI) h = −g; false when no shift made it positive
  // definite. `shift` receives μ.
  bool SolveDamped(double damping, Eigen::VectorXd* step, double* shift);
  // Predicted decrease −gᵀh − ½ hᵀHh of the quadratic model.
  double PredictedDecrease(const Eigen::VectorXd& step) const;
  // Evaluates x ⊞ h into `trial`; on a positive gain ratio swaps it into
  // `poses`, updates `current` and `relative_change`, shrinks λ_LM, and
  // returns true; otherwise grows λ_LM and returns false. Fills the step's
  // trial cost and gain ratio in `stats`.
  bool AcceptOrReject(const Eigen::VectorXd& step, std::vector<SE2>* poses, std::vector<SE2>* trial,
                      PoseGraphCost* current, TrustRegion* trust_region, IterationStats* stats,
                      double* relative_change) const;

  // Calls visit(row, col, value) for every upper-triangle entry that the
  // edges and the diagonal contribute, always in the same order.
  template <typename Visit>
  void ForEachEntry(Visit&& visit) const;

  const PoseGraphSolverOptions& options_;
  const PoseGraph& graph_;
  const std::vector<FeatureEdgeStats> feature_stats_;
  const int num_variables_;
  std::vector<int> anchored_nodes_;
  std::vector<SE2> anchor_poses_;  // x_n⁰ of anchored_nodes_
  std::vector<SE2> measurements_;  // Z_ab per edge

  std::vector<EdgeLinearization> linearization_;
  SparseMatrix hessian_;            // upper triangle of H, gauge included
  SparseMatrix damped_;             // same pattern as hessian_
  std::vector<int> entry_slot_;     // ForEachEntry order → index in valuePtr()
  std::vector<int> diagonal_slot_;  // variable → index of its diagonal entry
  Eigen::VectorXd gradient_;
  LinearSolver linear_solver_;
};

Eigen::Vector3d PoseGraphSolver::GaugeResidual(const std::vector<SE2>& poses, int k) const {
  const SE2& pose = poses[anchored_nodes_[k]];
  const SE2& anchor = anchor_poses_[k];
  return Eigen::Vector3d(pose.x_m() - anchor.x_m(), pose.y_m() - anchor.y_m(),
                         map::NormalizeAngle(pose.theta_rad() - anchor.theta_rad()));
}

double PoseGraphSolver::GaugeCost(const std::vector<SE2>& poses) const {
  double cost = 0.0;
  for (size_t k = 0; k < anchored_nodes_.size(); ++k) {
    cost += 0.5 * options_.gauge_stiffness * GaugeResidual(poses, k).squaredNorm();
  }
  return cost;
}

PoseGraphCost PoseGraphSolver::Evaluate(const std::vector<SE2>& poses) const {
  PoseGraphCost total;
  total.cost = GaugeCost(poses);
  const FeatureResidualParams feature_params{options_.feature_weight, options_.feature_epsilon};
  for (size_t k = 0; k < graph_.edges.size(); ++k) {
    const PoseGraphEdge& edge = graph_.edges[k];
    const SE2& X_a = poses[edge.from];
    const SE2& X_b = poses[edge.to];
    const SE2& Z_ab = measurements_[k];
    const Eigen::Vector3d e = GeometricResidual(options_.convention, X_a, X_b, Z_ab);
    const double squared_norm = e.dot(edge.information * e);
    total.chi2 += squared_norm;
    total.cost += 0.5 * KernelOf(edge).Evaluate(squared_norm).rho;
    if (UsesFeatures()) {
      const Eigen::Vector2d r_f =
          FeatureResidual(X_a, X_b, Z_ab, edge.information.topLeftCorner<2, 2>(), feature_stats_[k],
                          feature_params);
      total.cost += options_.feature_weight * 0.5 * r_f.squaredNorm();
    }
  }
  return total;
}

void PoseGraphSolver::Linearize(const std::vector<SE2>& poses) {
  const FeatureResidualParams feature_params{options_.feature_weight, options_.feature_epsilon};
  for (size_t k = 0; k < graph_.edges.size(); ++k) {
    const PoseGraphEdge& edge = graph_.edges[k];
    const SE2& X_a = poses[edge.from];
    const SE2& X_b = poses[edge.to];
    const SE2& Z_ab = measurements_[k];
    Eigen::Matrix3d J_a;
    Eigen::Matrix3d J_b;
    const Eigen::Vector3d e = GeometricResidual(options_.convention, X_a, X_b, Z_ab, &J_a, &J_b);
    const Eigen::Vector3d weighted_e = edge.information * e;
    const double weight = KernelOf(edge).Evaluate(e.dot(weighted_e)).weight;
    // IRLS: w JᵀΩJ and w JᵀΩe.
    const Eigen::Matrix3d JaT_omega = weight * J_a.transpose() * edge.information;
    const Eigen::Matrix3d JbT_omega = weight * J_b.transpose() * edge.information;
    EdgeLinearization& block = linearization_[k];
    block.H_aa.noalias() = JaT_omega * J_a;
    block.H_ab.noalias() = JaT_omega * J_b;
    block.H_bb.noalias() = JbT_omega * J_b;
    block.g_a.noalias() = weight * J_a.transpose() * weighted_e;
    block.g_b.noalias() = weight * J_b.transpose() * weighted_e;
    if (UsesFeatures()) {
      Eigen::Matrix<double, 2, 3> F_a;
      Eigen::Matrix<double, 2, 3> F_b;
      const Eigen::Vector2d r_f =
          FeatureResidual(X_a, X_b, Z_ab, edge.information.topLeftCorner<2, 2>(), feature_stats_[k],
                          feature_params, &F_a, &F_b);
      const double lambda = options_.feature_weight;
      block.H_aa.noalias() += lambda * F_a.transpose() * F_a;
      block.H_ab.noalias() += lambda * F_a.transpose() * F_b;
      block.H_bb.noalias() += lambda * F_b.transpose() * F_b;
      block.g_a.noalias() += lambda * F_a.transpose() * r_f;
      block.g_b.noalias() += lambda * F_b.transpose() * r_f;
    }
  }
}

template <typename Visit>
void PoseGraphSolver::ForEachEntry(Visit&& visit) const {
  for (size_t k = 0; k < graph_.edges.size(); ++k) {
    const PoseGraphEdge& edge = graph_.edges[k];
    const EdgeLinearization& block = linearization_[k];
    const int a = 3 * edge.from;
    const int b = 3 * edge.to;
    for (int col = 0; col < 3; ++col) {
      for (int row = 0; row <= col; ++row) {
        visit(a + row, a + col, block.H_aa(row, col));
        visit(b + row, b + col, block.H_bb(row, col));
      }
    }
    // The off-diagonal block lives above the diagonal: (a, b) if a < b.
    for (int col = 0; col < 3; ++col) {
      for (int row = 0; row < 3; ++row) {
        if (a < b) {
          visit(a + row, b + col, block.H_ab(row, col));
        } else {
          visit(b + row, a + col, block.H_ab(col, row));
        }
      }
    }
  }
  // Every diagonal entry exists (damping and gauge go there).
  for (int i = 0; i < num_variables_; ++i) visit(i, i, 0.0);
}

void PoseGraphSolver::BuildNormalEquations(const std::vector<SE2>& poses) {
  if (entry_slot_.empty()) {
    // First call: Triplets → SparseMatrix fixes the pattern; remember where
    // each triplet landed so later calls scatter straight into the values.
    std::vector<Eigen::Triplet<double, int>> triplets;
    triplets.reserve(21 * graph_.edges.size() + num_variables_);
    ForEachEntry([&](int row, int col, double value) { triplets.emplace_back(row, col, value); });
    hessian_.resize(num_variables_, num_variables_);
    hessian_.setFromTriplets(triplets.begin(), triplets.end());
    hessian_.makeCompressed();
    entry_slot_.reserve(triplets.size());
    const int* outer = hessian_.outerIndexPtr();
    const int* inner = hessian_.innerIndexPtr();
    for (const auto& triplet : triplets) {
      const int* begin = inner + outer[triplet.col()];
      const int* end = inner + outer[triplet.col() + 1];
      entry_slot_.push_back(static_cast<int>(std::lower_bound(begin, end, triplet.row()) - inner));
    }
    diagonal_slot_.resize(num_variables_);
    for (int i = 0; i < num_variables_; ++i) diagonal_slot_[i] = outer[i + 1] - 1;
  } else {
    double* values = hessian_.valuePtr();
    std::fill(values, values + hessian_.nonZeros(), 0.0);
    size_t next = 0;
    ForEachEntry([&](int, int, double value) { values[entry_slot_[next++]] += value; });
  }
  for (int node : anchored_nodes_) {
    for (int i = 0; i < 3; ++i)
      hessian_.valuePtr()[diagonal_slot_[3 * node + i]] += options_.gauge_stiffness;
  }
  gradient_.setZero();
  for (size_t k = 0; k < graph_.edges.size(); ++k) {
    gradient_.segment<3>(3 * graph_.edges[k].from) += linearization_[k].g_a;
    gradient_.segment<3>(3 * graph_.edges[k].to) += linearization_[k].g_b;
  }
  for (size_t k = 0; k < anchored_nodes_.size(); ++k) {
    gradient_.segment<3>(3 * anchored_nodes_[k]) +=
        options_.gauge_stiffness * GaugeResidual(poses, k);
  }
}

bool PoseGraphSolver::SolveDamped(double damping, Eigen::VectorXd* step, double* shift) {
  const double* values = hessian_.valuePtr();
  // The shift's scale: the largest diagonal entry outside the gauge blocks.
  double max_diagonal = 0.0;
  for (int i = 0; i < num_variables_; ++i) {
    if (!std::binary_search(anchored_nodes_.begin(), anchored_nodes_.end(), i / 3)) {
      max_diagonal = std::max(max_diagonal, std::abs(values[diagonal_slot_[i]]));
    }
  }
  *shift = 0.0;
  for (int attempt = 0; attempt <= options_.max_shift_attempts; ++attempt) {
    // Same pattern every time: copy the values only, no reallocation.
    if (damped_.nonZeros() != hessian_.nonZeros()) damped_ = hessian_;
    double* damped_values = damped_.valuePtr();
    std::copy(values, values + hessian_.nonZeros(), damped_values);
    for (int i = 0; i < num_variables_; ++i) {
      const int slot = diagonal_slot_[i];
      damped_values[slot] += damping * std::abs(values[slot]) + options_.diagonal_floor + *shift;
    }
    if (linear_solver_.Factorize(damped_)) {
      *step = linear_solver_.Solve(-gradient_);
      if (step->allFinite()) return true;
    }
    *shift = *shift == 0.0 ? 1e-8 * std::max(max_diagonal, 1.0) : 100.0 * *shift;
  }
  return false;
}

double PoseGraphSolver::PredictedDecrease(const Eigen::VectorXd& step) const {
  const Eigen::VectorXd H_step = hessian_.selfadjointView<Eigen::Upper>() * step;
  return -gradient_.dot(step) - 0.5 * step.dot(H_step);
}

bool PoseGraphSolver::AcceptOrReject(const Eigen::VectorXd& step, std::vector<SE2>* poses,
                                     std::vector<SE2>* trial, PoseGraphCost* current,
                                     TrustRegion* trust_region, IterationStats* stats,
                                     double* relative_change) const {
  for (size_t i = 0; i < trial->size(); ++i) {
    (*trial)[i] = (*poses)[i].Retract(step.segment<3>(3 * i));
  }
  const PoseGraphCost candidate = Evaluate(*trial);
  const double predicted = PredictedDecrease(step);
  const double actual = current->cost - candidate.cost;
  stats->trial_cost = candidate.cost;
  stats->gain_ratio = predicted > 0.0 ? actual / predicted : -1.0;
  if (stats->gain_ratio > 0.0 && actual > 0.0) {
    stats->step_accepted = true;
    *relative_change = actual / current->cost;
    poses->swap(*trial);
    *current = candidate;
    const double shrink = 1.0 - std::pow(2.0 * stats->gain_ratio - 1.0, 3);
    trust_region->damping *= std::max(1.0 / 3.0, shrink);
    trust_region->damping_growth = 2.0;
    return true;
  }
  trust_region->damping *= trust_region->damping_growth;
  trust_region->damping_growth *= 2.0;
  return false;
}

PoseGraphSummary PoseGraphSolver::Solve(std::vector<SE2>* poses) {
  const Clock::time_point start = Clock::now();
  PoseGraphSummary summary;
  summary.linear_solver = options_.linear_solver;
  PoseGraphCost current = Evaluate(*poses);
  summary.initial_cost = current.cost;
  summary.initial_chi2 = current.chi2;
  IterationStats initial;
  initial.cost = current.cost;
  initial.chi2 = current.chi2;
  initial.trial_cost = current.cost;
  initial.time_s = SecondsSince(start);
  summary.iterations.push_back(initial);

  TrustRegion trust_region{options_.initial_damping, 2.0};
  bool linearized = false;
  std::vector<SE2> trial(poses->size());
  Eigen::VectorXd step;
  summary.termination = TerminationType::kMaxIterations;
  if (current.cost == 0.0) {
    summary.termination = TerminationType::kConvergence;
    summary.message = "initial cost is zero";
  }
  while (summary.termination == TerminationType::kMaxIterations &&
         summary.num_iterations < options_.max_iterations) {
    const Clock::time_point iteration_start = Clock::now();
    if (!linearized) {
      Linearize(*poses);
      BuildNormalEquations(*poses);
      linearized = true;
    }
    IterationStats stats;
    stats.iteration = ++summary.num_iterations;
    stats.damping = trust_region.damping;
    if (!SolveDamped(trust_region.damping, &step, &stats.shift)) {
      summary.termination = TerminationType::kLinearSolverFailure;
      summary.message = "damped system not positive definite after all shifts";
      stats.cost = current.cost;
      stats.chi2 = current.chi2;
      stats.time_s = SecondsSince(iteration_start);
      summary.iterations.push_back(stats);
      break;
    }
    stats.step_norm = step.norm();
    double state_norm = 0.0;
    for (const SE2& pose : *poses) state_norm += pose.ToVector().squaredNorm();
    if (stats.step_norm <=
        options_.parameter_tolerance * (std::sqrt(state_norm) + options_.parameter_tolerance)) {
      summary.termination = TerminationType::kConvergence;
      summary.message =
          absl::StrFormat("step norm %.3g below parameter_tolerance", stats.step_norm);
      stats.cost = current.cost;
      stats.chi2 = current.chi2;
      stats.trial_cost = current.cost;
      stats.time_s = SecondsSince(iteration_start);
      summary.iterations.push_back(stats);
      break;
    }
    double relative_change = 0.0;
    if (AcceptOrReject(step, poses, &trial, &current, &trust_region, &stats, &relative_change)) {
      ++summary.num_accepted_steps;
      linearized = false;
      if (relative_change < options_.function_tolerance) {
        summary.termination = TerminationType::kConvergence;
        summary.message = absl::StrFormat("relative cost change %.3g < %.3g", relative_change,
                                          options_.function_tolerance);
      }
    } else if (trust_region.damping > options_.max_damping) {
      summary.termination = TerminationType::kDampingLimit;
      summary.message = absl::StrFormat("damping %.3g > %.3g: no step reduces the cost",
                                        trust_region.damping, options_.max_damping);
    }
    stats.cost = current.cost;
    stats.chi2 = current.chi2;
    stats.time_s = SecondsSince(iteration_start);
    summary.iterations.push_back(stats);
  }
  if (summary.termination == TerminationType::kMaxIterations) {
    summary.message = absl::StrCat("reached max_iterations = ", options_.max_iterations);
  }
  summary.final_cost = current.cost;
  summary.final_chi2 = current.chi2;
  summary.total_time_s = SecondsSince(start);
  return summary;
}

absl::Status ValidateInputs(const PoseGraphSolverOptions& options, const PoseGraph& graph,
                            const DescriptorMatrixD* node_descriptors) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  FLATVPR_RETURN_IF_ERROR(ValidatePoseGraph(graph));
  if (!graph.poses_initialized) {
    return absl::InvalidArgumentError(
        "pose graph: poses are not initialized (call InitializeFromOdometry)");
  }
  if (options.feature_weight > 0.0) {
    if (node_descriptors == nullptr) {
      return absl::InvalidArgumentError("pose graph: feature_weight > 0 needs node descriptors");
    }
    if (node_descriptors->rows() != graph.num_nodes() || node_descriptors->cols() == 0) {
      return absl::InvalidArgumentError(absl::StrCat(
          "pose graph: descriptors are ", node_descriptors->rows(), " x ", node_descriptors->cols(),
          ", expected one non-empty row per node (", graph.num_nodes(), ")"));
    }
    if (!node_descriptors->allFinite()) {
      return absl::InvalidArgumentError("pose graph: descriptors are not finite");
    }
  }
  return absl::OkStatus();
}

std::vector<FeatureEdgeStats> ComputeAllFeatureStats(const PoseGraphSolverOptions& options,
                                                     const PoseGraph& graph,
                                                     const DescriptorMatrixD* node_descriptors) {
  std::vector<FeatureEdgeStats> stats;
  if (options.feature_weight <= 0.0) return stats;
  stats.reserve(graph.edges.size());
  for (const PoseGraphEdge& edge : graph.edges) {
    stats.push_back(ComputeFeatureEdgeStats(node_descriptors->row(edge.from).transpose(),
                                            node_descriptors->row(edge.to).transpose()));
  }
  return stats;
}

std::vector<SE2> ToSE2(const std::vector<Pose2>& poses) {
  std::vector<SE2> out;
  out.reserve(poses.size());
  for (const Pose2& pose : poses) out.emplace_back(pose);
  return out;
}

}  // namespace

bool CholmodAvailable() {
#ifdef FLATVPR_PGO_HAVE_CHOLMOD
  return true;
#else
  return false;
#endif
}

LinearSolverType DefaultLinearSolver() {
  // bench/pgo (2-core VM, shared): SimplicialLDLT and CHOLMOD's simplicial
  // LLᵀ are within ±10% of each other on every file (LDLT 3–7% faster on
  // M3500, M3500a, manhattan; CHOLMOD ~10% faster on the 5,000-node feature
  // graph); CHOLMOD's supernodal LLᵀ was 2–5× slower with the reference BLAS.
  // SimplicialLDLT needs no external library, so it is the default.
  return LinearSolverType::kSimplicialLdlt;
}

const char* TerminationTypeName(TerminationType type) {
  switch (type) {
    case TerminationType::kConvergence:
      return "CONVERGENCE";
    case TerminationType::kMaxIterations:
      return "MAX_ITERATIONS";
    case TerminationType::kDampingLimit:
      return "DAMPING_LIMIT";
    case TerminationType::kLinearSolverFailure:
      return "LINEAR_SOLVER_FAILURE";
  }
  return "UNKNOWN";
}

absl::Status PoseGraphSolverOptions::Validate() const {
  auto positive = [](double value) { return std::isfinite(value) && value > 0.0; };
  if (max_iterations < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("pgo options: max_iterations must be >= 1, got ", max_iterations));
  }
  if (!(std::isfinite(function_tolerance) && function_tolerance >= 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "pgo options: function_tolerance must be finite and >= 0, got ", function_tolerance));
  }
  if (!positive(initial_damping)) {
    return absl::InvalidArgumentError(
        absl::StrCat("pgo options: initial_damping must be finite and > 0, got ", initial_damping));
  }
  if (!(std::isfinite(diagonal_floor) && diagonal_floor >= 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("pgo options: diagonal_floor must be finite and >= 0, got ", diagonal_floor));
  }
  if (!(max_damping > initial_damping)) {
    return absl::InvalidArgumentError(
        absl::StrCat("pgo options: max_damping (", max_damping, ") must exceed initial_damping"));
  }
  if (!positive(gauge_stiffness)) {
    return absl::InvalidArgumentError(
        absl::StrCat("pgo options: gauge_stiffness must be finite and > 0, got ", gauge_stiffness));
  }
  FLATVPR_RETURN_IF_ERROR(odometry_kernel.Validate());
  FLATVPR_RETURN_IF_ERROR(loop_kernel.Validate());
  if (!(std::isfinite(feature_weight) && feature_weight >= 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("pgo options: feature_weight must be finite and >= 0, got ", feature_weight));
  }
  if (!positive(feature_epsilon)) {
    return absl::InvalidArgumentError(
        absl::StrCat("pgo options: feature_epsilon must be finite and > 0, got ", feature_epsilon));
  }
  if (!(std::isfinite(parameter_tolerance) && parameter_tolerance >= 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "pgo options: parameter_tolerance must be finite and >= 0, got ", parameter_tolerance));
  }
  if (max_shift_attempts < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("pgo options: max_shift_attempts must be >= 0, got ", max_shift_attempts));
  }
  if (linear_solver == LinearSolverType::kCholmod && !CholmodAvailable()) {
    return absl::InvalidArgumentError("pgo options: CHOLMOD requested but not built in");
  }
  return absl::OkStatus();
}

std::string PoseGraphSummary::BriefReport() const {
  return absl::StrFormat(
      "%s after %d iterations (%d accepted): cost %.6g -> %.6g, chi2 %.6g -> %.6g, %.3f s (%s)",
      TerminationTypeName(termination), num_iterations, num_accepted_steps, initial_cost,
      final_cost, initial_chi2, final_chi2, total_time_s,
      linear_solver == LinearSolverType::kCholmod ? "CHOLMOD" : "SimplicialLDLT");
}

absl::StatusOr<PoseGraphCost> EvaluatePoseGraph(const PoseGraphSolverOptions& options,
                                                const PoseGraph& graph,
                                                const DescriptorMatrixD* node_descriptors) {
  FLATVPR_RETURN_IF_ERROR(ValidateInputs(options, graph, node_descriptors));
  const PoseGraphSolver solver(options, graph,
                               ComputeAllFeatureStats(options, graph, node_descriptors));
  return solver.Evaluate(ToSE2(graph.poses));
}

absl::StatusOr<PoseGraphSummary> SolvePoseGraph(const PoseGraphSolverOptions& options,
                                                PoseGraph* graph,
                                                const DescriptorMatrixD* node_descriptors) {
  FLATVPR_RETURN_IF_ERROR(ValidateInputs(options, *graph, node_descriptors));
  std::vector<SE2> poses = ToSE2(graph->poses);
  PoseGraphSolver solver(options, *graph,
                         ComputeAllFeatureStats(options, *graph, node_descriptors));
  PoseGraphSummary summary = solver.Solve(&poses);
  for (size_t i = 0; i < poses.size(); ++i) graph->poses[i] = poses[i].ToPose2();
  return summary;
}

}  // namespace flatvpr::pgo
