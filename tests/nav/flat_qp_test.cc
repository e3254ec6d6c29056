#include "core/nav/flat_qp.h"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace flatvpr::nav {
namespace {

using ::testing::HasSubstr;

constexpr double kLimitSlack = 1e-6;

double MaxSpeedAfterStart(const FlatQpPlan& plan) {
  double speed = 0.0;
  for (size_t k = 1; k < plan.velocities.size(); ++k) {
    speed = std::max(speed, plan.velocities[k].norm());
  }
  return speed;
}

double MaxAccel(const FlatQpPlan& plan) {
  double accel = 0.0;
  for (const Eigen::Vector2d& a : plan.accelerations) accel = std::max(accel, a.norm());
  return accel;
}

// The test's own double integrator: the state after each step of `accels`.
struct RollOut {
  std::vector<Eigen::Vector2d> positions, velocities;
};

RollOut Simulate(const Eigen::Vector2d& p0, const Eigen::Vector2d& v0,
                 const Eigen::VectorXd& accels, double dt) {
  RollOut out{{p0}, {v0}};
  for (int k = 0; k < accels.size() / 2; ++k) {
    const Eigen::Vector2d a = accels.segment<2>(2 * k);
    out.positions.push_back(out.positions.back() + out.velocities.back() * dt + 0.5 * a * dt * dt);
    out.velocities.push_back(out.velocities.back() + a * dt);
  }
  return out;
}

// An independent reference for FlatQP: the affine maps a ↦ p_N, v_k taken
// from Simulate with unit accelerations, then scaled ADMM with projections
// onto the speed and acceleration balls. Many iterations, no interior point.
struct Reference {
  Eigen::VectorXd accels;
  double cost = 0.0;
  double terminal_distance_m = 0.0;
};

Eigen::Vector2d ProjectOntoBall(const Eigen::Vector2d& u, double radius) {
  const double norm = u.norm();
  return norm <= radius ? u : Eigen::Vector2d(u * (radius / norm));
}

Reference SolveByAdmm(const Eigen::Vector2d& p0, const Eigen::Vector2d& v0,
                      const Eigen::Vector2d& target, const FlatQpOptions& options,
                      int iterations = 60000, double rho = 1.0) {
  const int steps = options.horizon_steps;
  const int n = 2 * steps;
  const double dt = options.dt_s;
  // Free response and the columns of the linear maps.
  const RollOut free = Simulate(p0, v0, Eigen::VectorXd::Zero(n), dt);
  Eigen::MatrixXd T(2, n);                                  // a ↦ p_N − p_N(free)
  Eigen::MatrixXd E = Eigen::MatrixXd::Zero(4 * steps, n);  // a ↦ (v_1 … v_N, a_0 … a_{N−1})
  Eigen::VectorXd e = Eigen::VectorXd::Zero(4 * steps);     // their free parts
  for (int i = 0; i < n; ++i) {
    const RollOut unit =
        Simulate(Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero(), Eigen::VectorXd::Unit(n, i), dt);
    T.col(i) = unit.positions.back();
    for (int k = 1; k <= steps; ++k) E.block<2, 1>(2 * (k - 1), i) = unit.velocities[k];
  }
  E.bottomRows(n).setIdentity();
  for (int k = 1; k <= steps; ++k) e.segment<2>(2 * (k - 1)) = free.velocities[k];
  const Eigen::Vector2d miss = free.positions.back() - target;
  const Eigen::MatrixXd H = 2.0 * (options.w_track * T.transpose() * T +
                                   options.w_smooth * Eigen::MatrixXd::Identity(n, n));
  const Eigen::VectorXd g = 2.0 * options.w_track * T.transpose() * miss;
  const Eigen::PartialPivLU<Eigen::MatrixXd> lu(H + rho * E.transpose() * E);
  Eigen::VectorXd zeta = e;
  Eigen::VectorXd u = Eigen::VectorXd::Zero(4 * steps);
  Eigen::VectorXd a(n);
  for (int it = 0; it < iterations; ++it) {
    a = lu.solve(-g - rho * E.transpose() * (e - zeta + u));
    const Eigen::VectorXd image = E * a + e + u;
    for (int j = 0; j < 2 * steps; ++j) {
      const double radius = j < steps ? options.max_speed_mps : options.max_accel_mps2;
      zeta.segment<2>(2 * j) = ProjectOntoBall(image.segment<2>(2 * j), radius);
    }
    u = image - zeta;
  }
  Reference ref;
  ref.accels = a;
  const RollOut out = Simulate(p0, v0, a, dt);
  ref.terminal_distance_m = (out.positions.back() - target).norm();
  ref.cost = options.w_track * ref.terminal_distance_m * ref.terminal_distance_m +
             options.w_smooth * a.squaredNorm();
  return ref;
}

void ExpectDynamicsHold(const FlatQpPlan& plan, const Eigen::Vector2d& p0,
                        const Eigen::Vector2d& v0, const FlatQpOptions& options) {
  const int steps = options.horizon_steps;
  const double dt = options.dt_s;
  ASSERT_EQ(plan.positions.size(), static_cast<size_t>(steps + 1));
  ASSERT_EQ(plan.velocities.size(), static_cast<size_t>(steps + 1));
  ASSERT_EQ(plan.accelerations.size(), static_cast<size_t>(steps));
  EXPECT_EQ(plan.positions[0], p0);
  EXPECT_EQ(plan.velocities[0], v0);
  for (int k = 0; k < steps; ++k) {
    const Eigen::Vector2d& a = plan.accelerations[k];
    EXPECT_LE(
        (plan.positions[k + 1] - (plan.positions[k] + plan.velocities[k] * dt + 0.5 * a * dt * dt))
            .norm(),
        1e-12)
        << "step " << k;
    EXPECT_LE((plan.velocities[k + 1] - (plan.velocities[k] + a * dt)).norm(), 1e-12)
        << "step " << k;
  }
}

TEST(PlanFlatTrajectory, DefaultsMatchTheClosedFormWhenNoLimitIsActive) {
  // Without active limits the optimum is a_k = (w_track / w_smooth) c_k e with
  // e = d / (1 + (w_track / w_smooth)‖c‖²) the terminal error, c_k = Δt²(N − k − ½),
  // d = target − p_0 − NΔt v_0 (flat_qp.h).
  const FlatQpOptions options;
  const Eigen::Vector2d p0(2.0, -1.0);
  const Eigen::Vector2d v0(0.1, 0.2);
  const Eigen::Vector2d target(2.6, -0.3);
  const absl::StatusOr<FlatQpPlan> plan = PlanFlatTrajectory(p0, v0, target);
  ASSERT_TRUE(plan.ok()) << plan.status();
  ASSERT_EQ(plan->status, SocpStatus::kOptimal);
  const int steps = options.horizon_steps;
  const double dt = options.dt_s;
  const double ratio = options.w_track / options.w_smooth;
  double c_sq = 0.0;
  for (int k = 0; k < steps; ++k) c_sq += std::pow(dt * dt * (steps - k - 0.5), 2);
  const Eigen::Vector2d d = target - p0 - steps * dt * v0;
  const Eigen::Vector2d error = d / (1.0 + ratio * c_sq);
  EXPECT_NEAR(plan->terminal_distance_m, error.norm(), 1e-7);
  EXPECT_LE((plan->positions.back() - (target - error)).norm(), 1e-7);
  for (int k = 0; k < steps; ++k) {
    const Eigen::Vector2d expected = ratio * dt * dt * (steps - k - 0.5) * error;
    EXPECT_LE((plan->accelerations[k] - expected).norm(), 1e-6) << "step " << k;
  }
  EXPECT_NEAR(plan->cost,
              options.w_track * error.squaredNorm() +
                  options.w_smooth * ratio * ratio * c_sq * error.squaredNorm(),
              1e-7);
  // The limits were indeed inactive.
  EXPECT_LT(MaxSpeedAfterStart(*plan), 0.9 * options.max_speed_mps);
  EXPECT_LT(MaxAccel(*plan), 0.9 * options.max_accel_mps2);
  EXPECT_GT(plan->iterations, 0);
  EXPECT_LE(plan->iterations, 20);
}

TEST(PlanFlatTrajectory, ReachableTargetIsReachedWithLightSmoothing) {
  // With the default w_smooth = 0.1 the plan stops ~16 % short by design
  // (above); a light smoothing weight makes tracking dominate.
  FlatQpOptions options;
  options.w_smooth = 1e-4;
  const Eigen::Vector2d p0(0.0, 0.0);
  const Eigen::Vector2d v0(0.3, -0.2);
  const Eigen::Vector2d target(1.2, 0.5);
  const absl::StatusOr<FlatQpPlan> plan = PlanFlatTrajectory(p0, v0, target, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  ASSERT_EQ(plan->status, SocpStatus::kOptimal);
  EXPECT_LT(plan->terminal_distance_m, 0.01);
  EXPECT_LE(MaxSpeedAfterStart(*plan), options.max_speed_mps + kLimitSlack);
  EXPECT_LE(MaxAccel(*plan), options.max_accel_mps2 + kLimitSlack);
  ExpectDynamicsHold(*plan, p0, v0, options);
}

TEST(PlanFlatTrajectory, PureTrackingWithoutSmoothingReachesTheTarget) {
  // w_smooth = 0: P is singular (rank 2), the accelerations are not unique;
  // the interior point still lands on the target within the limits.
  FlatQpOptions options;
  options.w_smooth = 0.0;
  const Eigen::Vector2d target(-1.0, 1.5);
  const absl::StatusOr<FlatQpPlan> plan =
      PlanFlatTrajectory(Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero(), target, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  ASSERT_EQ(plan->status, SocpStatus::kOptimal);
  EXPECT_LT(plan->terminal_distance_m, 1e-4);
  EXPECT_LE(MaxSpeedAfterStart(*plan), options.max_speed_mps + kLimitSlack);
  EXPECT_LE(MaxAccel(*plan), options.max_accel_mps2 + kLimitSlack);
}

struct FarCase {
  const char* name;
  Eigen::Vector2d velocity;
};

class FarTarget : public ::testing::TestWithParam<FarCase> {};

TEST_P(FarTarget, IsClampedByTheLimitsAndMatchesAnIndependentSolve) {
  const FlatQpOptions options;
  const Eigen::Vector2d p0(1.0, 2.0);
  const Eigen::Vector2d v0 = GetParam().velocity;
  const Eigen::Vector2d direction = Eigen::Vector2d(3.0, 4.0).normalized();
  const Eigen::Vector2d target = p0 + 30.0 * direction;
  const absl::StatusOr<FlatQpPlan> plan = PlanFlatTrajectory(p0, v0, target);
  ASSERT_TRUE(plan.ok()) << plan.status();
  ASSERT_EQ(plan->status, SocpStatus::kOptimal);
  for (size_t k = 1; k < plan->velocities.size(); ++k) {
    EXPECT_LE(plan->velocities[k].norm(), options.max_speed_mps + kLimitSlack) << "v_" << k;
  }
  for (size_t k = 0; k < plan->accelerations.size(); ++k) {
    EXPECT_LE(plan->accelerations[k].norm(), options.max_accel_mps2 + kLimitSlack) << "a_" << k;
  }
  // The far target pulls at full acceleration from the first step, and every
  // step gains speed toward it.
  EXPECT_NEAR(plan->accelerations[0].norm(), options.max_accel_mps2, 1e-6);
  for (size_t k = 1; k < plan->velocities.size(); ++k) {
    EXPECT_GE(plan->velocities[k].dot(direction), plan->velocities[k - 1].dot(direction) - 1e-9)
        << k;
  }
  // It ends nearer to the target than drifting at v_0 would.
  const Eigen::Vector2d drift_end = p0 + options.horizon_steps * options.dt_s * v0;
  EXPECT_LT(plan->terminal_distance_m, (drift_end - target).norm() - 1.0);
  ExpectDynamicsHold(*plan, p0, v0, options);

  const Reference ref = SolveByAdmm(p0, v0, target, options);
  EXPECT_NEAR(plan->terminal_distance_m, ref.terminal_distance_m, 1e-4);
  // The interior point's cost is no worse than the reference's (the ADMM
  // iterate may violate the limits by its residual, hence the slack).
  EXPECT_LE(plan->cost, ref.cost + 1e-5 * ref.cost);
  EXPECT_NEAR(plan->cost, ref.cost, 1e-4 * ref.cost);
  for (int k = 0; k < options.horizon_steps; ++k) {
    EXPECT_LE((plan->accelerations[k] - ref.accels.segment<2>(2 * k)).norm(), 1e-3) << "a_" << k;
  }
}

INSTANTIATE_TEST_SUITE_P(StartVelocities, FarTarget,
                         ::testing::Values(FarCase{"AtRest", Eigen::Vector2d(0.0, 0.0)},
                                           FarCase{"MovingAway", Eigen::Vector2d(-0.6, -0.8)},
                                           FarCase{"MovingSideways", Eigen::Vector2d(1.2, -0.9)}),
                         [](const ::testing::TestParamInfo<FarCase>& info) {
                           return std::string(info.param.name);
                         });

TEST(PlanFlatTrajectory, FarTargetFromRestProgressesMonotonically) {
  const Eigen::Vector2d target(30.0, 0.0);
  const absl::StatusOr<FlatQpPlan> plan =
      PlanFlatTrajectory(Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero(), target);
  ASSERT_TRUE(plan.ok()) << plan.status();
  ASSERT_EQ(plan->status, SocpStatus::kOptimal);
  for (size_t k = 1; k < plan->positions.size(); ++k) {
    EXPECT_GT(plan->positions[k].x(), plan->positions[k - 1].x()) << "p_" << k;
    EXPECT_NEAR(plan->positions[k].y(), 0.0, 1e-9) << "p_" << k;
  }
  // No plan goes farther than the greedy one, a_k = min(a_max, (v_max − v_k)/Δt)
  // (p_N = Σ ½(v_k + v_{k+1})Δt grows with every v_k, and greedy maximises each).
  const FlatQpOptions options;
  Eigen::VectorXd greedy(2 * options.horizon_steps);
  double speed = 0.0;
  for (int k = 0; k < options.horizon_steps; ++k) {
    const double a =
        std::min(options.max_accel_mps2, (options.max_speed_mps - speed) / options.dt_s);
    greedy.segment<2>(2 * k) = Eigen::Vector2d(a, 0.0);
    speed += a * options.dt_s;
  }
  const double farthest_m =
      Simulate(Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero(), greedy, options.dt_s)
          .positions.back()
          .x();
  EXPECT_LE(plan->positions.back().x(), farthest_m + 1e-6);
  EXPECT_NEAR(plan->velocities.back().norm(), options.max_speed_mps, 1e-6);
  EXPECT_GT(plan->positions.back().x(), 0.9 * farthest_m);
  EXPECT_NEAR(plan->terminal_distance_m, 30.0 - plan->positions.back().x(), 1e-12);
}

TEST(PlanFlatTrajectory, StartAtTheSpeedLimitKeepsTheLimit) {
  const FlatQpOptions options;
  const Eigen::Vector2d v0 = options.max_speed_mps * Eigen::Vector2d(0.6, 0.8);
  // A target behind the robot: it must brake and turn.
  const Eigen::Vector2d target(-2.0, 0.0);
  const absl::StatusOr<FlatQpPlan> plan =
      PlanFlatTrajectory(Eigen::Vector2d::Zero(), v0, target, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  ASSERT_EQ(plan->status, SocpStatus::kOptimal);
  EXPECT_LE(MaxSpeedAfterStart(*plan), options.max_speed_mps + kLimitSlack);
  EXPECT_LE(MaxAccel(*plan), options.max_accel_mps2 + kLimitSlack);
  EXPECT_LT(plan->velocities[1].dot(v0), v0.squaredNorm());  // braking
  ExpectDynamicsHold(*plan, Eigen::Vector2d::Zero(), v0, options);
}

TEST(PlanFlatTrajectory, StartAtTheReachableSpeedBrakesAtFullAcceleration) {
  // ‖v_0‖ = v_max + a_max·Δt (1.7 m/s, up to an ulp): the only feasible a_0 is
  // −a_max v̂_0, the remaining steps are optimised from there.
  const FlatQpOptions options;
  const Eigen::Vector2d heading(0.8, -0.6);
  const Eigen::Vector2d v0 =
      (options.max_speed_mps + options.max_accel_mps2 * options.dt_s) * heading;
  const Eigen::Vector2d target(5.0, 5.0);
  const absl::StatusOr<FlatQpPlan> plan =
      PlanFlatTrajectory(Eigen::Vector2d::Zero(), v0, target, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  ASSERT_EQ(plan->status, SocpStatus::kOptimal);
  EXPECT_LE((plan->accelerations[0] + options.max_accel_mps2 * heading).norm(), 1e-12);
  EXPECT_LE(MaxSpeedAfterStart(*plan), options.max_speed_mps + kLimitSlack);
  EXPECT_LE(MaxAccel(*plan), options.max_accel_mps2 + kLimitSlack);
  ExpectDynamicsHold(*plan, Eigen::Vector2d::Zero(), v0, options);
  // The remaining steps are the plan from (p_1, v_1) over N − 1 steps.
  FlatQpOptions rest = options;
  rest.horizon_steps = options.horizon_steps - 1;
  const absl::StatusOr<FlatQpPlan> tail =
      PlanFlatTrajectory(plan->positions[1], plan->velocities[1], target, rest);
  ASSERT_TRUE(tail.ok()) << tail.status();
  EXPECT_NEAR(plan->terminal_distance_m, tail->terminal_distance_m, 1e-9);
}

TEST(PlanFlatTrajectory, StartJustBelowTheReachableSpeedIsSolvedByTheInteriorPoint) {
  // 1e-6 below the limit the feasible a_0 form a thin lens (width ~ 4e-3 m/s²):
  // the interior point resolves it (in more iterations than usual).
  const FlatQpOptions options;
  const Eigen::Vector2d heading(0.8, -0.6);
  const double reach = options.max_speed_mps + options.max_accel_mps2 * options.dt_s;
  const Eigen::Vector2d v0 = reach * (1.0 - 1e-6) * heading;
  const Eigen::Vector2d target(5.0, 5.0);
  const absl::StatusOr<FlatQpPlan> plan =
      PlanFlatTrajectory(Eigen::Vector2d::Zero(), v0, target, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  ASSERT_EQ(plan->status, SocpStatus::kOptimal);
  EXPECT_LE((plan->accelerations[0] + options.max_accel_mps2 * heading).norm(), 1e-2);
  EXPECT_LE(MaxSpeedAfterStart(*plan), options.max_speed_mps + kLimitSlack);
  EXPECT_LE(MaxAccel(*plan), options.max_accel_mps2 + kLimitSlack);
  // Not worse than the feasible plan that brakes fully first (ADMM, the other
  // reference, converges too slowly on a lens this thin to be one).
  const Eigen::Vector2d a0 = -options.max_accel_mps2 * heading;
  const Eigen::Vector2d p1 = v0 * options.dt_s + 0.5 * a0 * options.dt_s * options.dt_s;
  const Eigen::Vector2d v1 = v0 + a0 * options.dt_s;
  ASSERT_LE(v1.norm(), options.max_speed_mps);
  FlatQpOptions rest = options;
  rest.horizon_steps = options.horizon_steps - 1;
  const absl::StatusOr<FlatQpPlan> braking = PlanFlatTrajectory(p1, v1, target, rest);
  ASSERT_TRUE(braking.ok()) << braking.status();
  ASSERT_EQ(braking->status, SocpStatus::kOptimal);
  const double braking_cost = braking->cost + options.w_smooth * a0.squaredNorm();
  EXPECT_LE(plan->cost, braking_cost + 1e-9);
}

TEST(PlanFlatTrajectory, StartFasterThanReachableIsInvalidArgument) {
  const FlatQpOptions options;
  const Eigen::Vector2d v0(options.max_speed_mps + options.max_accel_mps2 * options.dt_s + 1e-3,
                           0.0);
  const absl::StatusOr<FlatQpPlan> plan =
      PlanFlatTrajectory(Eigen::Vector2d::Zero(), v0, Eigen::Vector2d(1.0, 0.0), options);
  EXPECT_EQ(plan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(plan.status().message()), HasSubstr("start speed"));
  EXPECT_THAT(std::string(plan.status().message()), HasSubstr("max_speed_mps"));
}

TEST(PlanFlatTrajectory, TargetAtTheStartFromRestStaysPut) {
  const Eigen::Vector2d p0(4.0, -7.0);
  const absl::StatusOr<FlatQpPlan> plan = PlanFlatTrajectory(p0, Eigen::Vector2d::Zero(), p0);
  ASSERT_TRUE(plan.ok()) << plan.status();
  ASSERT_EQ(plan->status, SocpStatus::kOptimal);
  EXPECT_LE(MaxAccel(*plan), 1e-8);
  EXPECT_LE(plan->terminal_distance_m, 1e-9);
  EXPECT_LE(plan->cost, 1e-12);
}

TEST(PlanFlatTrajectory, SingleStepHorizonMatchesTheClosedForm) {
  // N = 1: p_1 = p_0 + v_0Δt + ½a_0Δt²; min w_t‖½Δt²a − d‖² + w_s‖a‖²:
  // a = w_t ½Δt² d / (w_t ¼Δt⁴ + w_s), d = target − p_0 − v_0Δt, when ‖a‖ ≤ a_max.
  FlatQpOptions options;
  options.horizon_steps = 1;
  options.dt_s = 1.0;
  options.max_accel_mps2 = 10.0;
  const Eigen::Vector2d target(0.5, 0.25);
  const absl::StatusOr<FlatQpPlan> plan =
      PlanFlatTrajectory(Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero(), target, options);
  ASSERT_TRUE(plan.ok()) << plan.status();
  ASSERT_EQ(plan->status, SocpStatus::kOptimal);
  const Eigen::Vector2d expected = 0.5 * target / (0.25 + options.w_smooth);
  EXPECT_LE((plan->accelerations[0] - expected).norm(), 1e-7);
}

TEST(PlanFlatTrajectory, BadOptionsAreInvalidArgumentNamingTheField) {
  struct Case {
    const char* field;
    FlatQpOptions options;
  };
  std::vector<Case> cases;
  auto add = [&](const char* field, auto mutate) {
    FlatQpOptions options;
    mutate(options);
    cases.push_back({field, options});
  };
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  add("horizon_steps", [](FlatQpOptions& o) { o.horizon_steps = 0; });
  add("horizon_steps", [](FlatQpOptions& o) { o.horizon_steps = 201; });
  add("dt_s", [](FlatQpOptions& o) { o.dt_s = 0.0; });
  add("dt_s", [&](FlatQpOptions& o) { o.dt_s = inf; });
  add("max_speed_mps", [](FlatQpOptions& o) { o.max_speed_mps = 0.0; });
  add("max_speed_mps", [&](FlatQpOptions& o) { o.max_speed_mps = nan; });
  add("max_accel_mps2", [](FlatQpOptions& o) { o.max_accel_mps2 = -1.0; });
  add("w_track", [](FlatQpOptions& o) { o.w_track = -0.1; });
  add("w_smooth", [&](FlatQpOptions& o) { o.w_smooth = nan; });
  add("both 0", [](FlatQpOptions& o) {
    o.w_track = 0.0;
    o.w_smooth = 0.0;
  });
  add("max_iterations", [](FlatQpOptions& o) { o.solver.max_iterations = 0; });
  for (const Case& c : cases) {
    EXPECT_EQ(c.options.Validate().code(), absl::StatusCode::kInvalidArgument) << c.field;
    const absl::StatusOr<FlatQpPlan> plan = PlanFlatTrajectory(
        Eigen::Vector2d::Zero(), Eigen::Vector2d::Zero(), Eigen::Vector2d(1.0, 0.0), c.options);
    EXPECT_EQ(plan.status().code(), absl::StatusCode::kInvalidArgument) << c.field;
    EXPECT_THAT(std::string(plan.status().message()), HasSubstr(c.field));
  }
  EXPECT_TRUE(FlatQpOptions().Validate().ok());
}

TEST(PlanFlatTrajectory, NonFiniteInputsAreInvalidArgumentNamingTheInput) {
  const Eigen::Vector2d ok(0.0, 0.0);
  const Eigen::Vector2d bad(std::numeric_limits<double>::quiet_NaN(), 0.0);
  const struct {
    const char* name;
    Eigen::Vector2d position, velocity, target;
  } cases[] = {{"position", bad, ok, ok}, {"velocity", ok, bad, ok}, {"target", ok, ok, bad}};
  for (const auto& c : cases) {
    const absl::StatusOr<FlatQpPlan> plan = PlanFlatTrajectory(c.position, c.velocity, c.target);
    EXPECT_EQ(plan.status().code(), absl::StatusCode::kInvalidArgument) << c.name;
    EXPECT_THAT(std::string(plan.status().message()), HasSubstr(c.name));
  }
}

}  // namespace
}  // namespace flatvpr::nav
