#include "core/nav/flat_qp.h"

#include <cmath>
#include <vector>

#include "absl/strings/str_cat.h"

namespace flatvpr::nav {
namespace {

constexpr int kMaxHorizonSteps = 200;
// A start speed at the reachable limit computed in floating point (e.g.
// 1.7 · a unit vector) may exceed it by an ulp; that much is accepted.
constexpr double kSpeedRoundOff = 1e-12;
// Within this relative distance of the reachable limit the first step is
// forced (the feasible set of a_0 is a lens this thin, which the interior
// point cannot resolve; at the limit it is a single point).
constexpr double kForcedFirstStep = 1e-9;

absl::Status OutOfRange(const char* field, double value, const char* range) {
  return absl::InvalidArgumentError(
      absl::StrCat("flat qp options: ", field, " must be finite and ", range, ", got ", value));
}

absl::Status CheckFinite(const char* name, const Eigen::Vector2d& value) {
  if (value.allFinite()) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat("flat qp: ", name, " (", value.x(), ", ", value.y(), ") is not finite"));
}

// The SOCP in the accelerations a = (a_0, …, a_{N−1}) ∈ R^{2N}. With
// p_N = p_0 + NΔt v_0 + C a, C = [c_0 I₂ … c_{N−1} I₂], c_k = Δt²(N − k − ½),
// and d = z_target − p_0 − NΔt v_0 the objective is
//   ½ aᵀPa + qᵀa + w_track‖d‖²,  P = 2(w_track CᵀC + w_smooth I),  q = −2 w_track Cᵀd.
// Cone rows (s = h − G a): for k = 1 … N, (v_max, v_k) with
// v_k = v_0 + Δt Σ_{j<k} a_j; then for k = 0 … N−1, (a_max, a_k).
SocpProblem BuildProblem(int steps, const Eigen::Vector2d& velocity, const Eigen::Vector2d& offset,
                         const FlatQpOptions& options) {
  const int num_vars = 2 * steps;
  const double dt = options.dt_s;
  Eigen::VectorXd c(steps);
  for (int k = 0; k < steps; ++k) c(k) = dt * dt * (steps - k - 0.5);
  SocpProblem problem;
  // CᵀC has the blocks c_j c_k I₂ (written out: no general matrix product).
  problem.P = Eigen::MatrixXd::Zero(num_vars, num_vars);
  problem.q.resize(num_vars);
  for (int j = 0; j < steps; ++j) {
    for (int k = 0; k < steps; ++k) {
      const double value = 2.0 * options.w_track * c(j) * c(k);
      problem.P(2 * j, 2 * k) = value;
      problem.P(2 * j + 1, 2 * k + 1) = value;
    }
    problem.q.segment<2>(2 * j) = -2.0 * options.w_track * c(j) * offset;
  }
  problem.P.diagonal().array() += 2.0 * options.w_smooth;

  problem.G = Eigen::MatrixXd::Zero(6 * steps, num_vars);
  problem.h = Eigen::VectorXd::Zero(6 * steps);
  problem.cone_sizes.assign(2 * steps, 3);
  for (int k = 1; k <= steps; ++k) {
    const int row = 3 * (k - 1);
    problem.h(row) = options.max_speed_mps;
    problem.h.segment<2>(row + 1) = velocity;
    for (int j = 0; j < k; ++j) {
      problem.G.block<2, 2>(row + 1, 2 * j) = -dt * Eigen::Matrix2d::Identity();
    }
  }
  for (int k = 0; k < steps; ++k) {
    const int row = 3 * steps + 3 * k;
    problem.h(row) = options.max_accel_mps2;
    problem.G.block<2, 2>(row + 1, 2 * k) = -Eigen::Matrix2d::Identity();
  }
  return problem;
}

}  // namespace

absl::Status FlatQpOptions::Validate() const {
  if (horizon_steps < 1 || horizon_steps > kMaxHorizonSteps) {
    return absl::InvalidArgumentError(absl::StrCat("flat qp options: horizon_steps must be in [1, ",
                                                   kMaxHorizonSteps, "], got ", horizon_steps));
  }
  if (!(std::isfinite(dt_s) && dt_s > 0.0)) return OutOfRange("dt_s", dt_s, "> 0");
  if (!(std::isfinite(max_speed_mps) && max_speed_mps > 0.0)) {
    return OutOfRange("max_speed_mps", max_speed_mps, "> 0");
  }
  if (!(std::isfinite(max_accel_mps2) && max_accel_mps2 > 0.0)) {
    return OutOfRange("max_accel_mps2", max_accel_mps2, "> 0");
  }
  if (!(std::isfinite(w_track) && w_track >= 0.0)) return OutOfRange("w_track", w_track, ">= 0");
  if (!(std::isfinite(w_smooth) && w_smooth >= 0.0)) {
    return OutOfRange("w_smooth", w_smooth, ">= 0");
  }
  if (w_track == 0.0 && w_smooth == 0.0) {
    return absl::InvalidArgumentError(
        "flat qp options: w_track and w_smooth are both 0 (the objective would be empty)");
  }
  return solver.Validate();
}

absl::StatusOr<FlatQpPlan> PlanFlatTrajectory(const Eigen::Vector2d& position,
                                              const Eigen::Vector2d& velocity,
                                              const Eigen::Vector2d& target,
                                              const FlatQpOptions& options) {
  if (absl::Status status = options.Validate(); !status.ok()) return status;
  if (absl::Status status = CheckFinite("position", position); !status.ok()) return status;
  if (absl::Status status = CheckFinite("velocity", velocity); !status.ok()) return status;
  if (absl::Status status = CheckFinite("target", target); !status.ok()) return status;
  const double reachable_speed = options.max_speed_mps + options.max_accel_mps2 * options.dt_s;
  if (velocity.norm() > reachable_speed * (1.0 + kSpeedRoundOff)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "flat qp: the start speed |velocity| = ", velocity.norm(),
        " m/s exceeds max_speed_mps + max_accel_mps2 * dt_s = ", reachable_speed,
        " m/s: no acceleration within max_accel_mps2 brings it within max_speed_mps in one step"));
  }

  const int steps = options.horizon_steps;
  const double dt = options.dt_s;
  FlatQpPlan plan;
  plan.positions.reserve(steps + 1);
  plan.velocities.reserve(steps + 1);
  plan.accelerations.reserve(steps);
  plan.positions.push_back(position);
  plan.velocities.push_back(velocity);
  auto step = [&](const Eigen::Vector2d& a) {
    const Eigen::Vector2d p = plan.positions.back();
    const Eigen::Vector2d v = plan.velocities.back();
    plan.accelerations.push_back(a);
    plan.positions.push_back(p + v * dt + 0.5 * a * dt * dt);
    plan.velocities.push_back(v + a * dt);
  };

  if (velocity.norm() >= reachable_speed * (1.0 - kForcedFirstStep)) {
    // Full braking is the only (near-)feasible first step.
    step(-options.max_accel_mps2 * velocity.normalized());
  }
  plan.status = SocpStatus::kOptimal;
  const int free_steps = steps - static_cast<int>(plan.accelerations.size());
  if (free_steps > 0) {
    const Eigen::Vector2d p_start = plan.positions.back();
    const Eigen::Vector2d v_start = plan.velocities.back();
    const Eigen::Vector2d offset = target - p_start - free_steps * dt * v_start;
    const SocpProblem problem = BuildProblem(free_steps, v_start, offset, options);
    absl::StatusOr<SocpSolution> solution = SolveSocp(problem, options.solver);
    if (!solution.ok()) return solution.status();
    plan.status = solution->status;
    plan.iterations = solution->iterations;
    // Roll the accelerations out through the exact dynamics.
    for (int k = 0; k < free_steps; ++k) step(solution->x.segment<2>(2 * k));
  }
  double accel_sq_sum = 0.0;
  for (const Eigen::Vector2d& a : plan.accelerations) accel_sq_sum += a.squaredNorm();
  plan.terminal_distance_m = (plan.positions.back() - target).norm();
  plan.cost = options.w_track * plan.terminal_distance_m * plan.terminal_distance_m +
              options.w_smooth * accel_sq_sum;
  return plan;
}

}  // namespace flatvpr::nav
