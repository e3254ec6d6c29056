#include "core/nav/socp.h"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <limits>
#include <random>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace flatvpr::nav {
namespace {

using ::testing::HasSubstr;

// Dynamic-size vectors throughout: GCC 12 reports a false -Warray-bounds in its
// AVX-512 headers when small fixed-size Eigen vectors are assigned to dynamic ones.
Eigen::VectorXd Vec(std::initializer_list<double> values) {
  Eigen::VectorXd v(values.size());
  int i = 0;
  for (double value : values) v(i++) = value;
  return v;
}

// The smallest eigenvalue of u in K (min u_i on R₊, t − ‖u‖ per cone).
double MinEigenvalue(const SocpProblem& problem, const Eigen::VectorXd& u) {
  double value = std::numeric_limits<double>::infinity();
  for (int i = 0; i < problem.num_linear; ++i) value = std::min(value, u(i));
  int row = problem.num_linear;
  for (int size : problem.cone_sizes) {
    value = std::min(value, u(row) - u.segment(row + 1, size - 1).norm());
    row += size;
  }
  return value;
}

// The Euclidean projection onto K.
Eigen::VectorXd ProjectOntoCone(const SocpProblem& problem, Eigen::VectorXd u) {
  for (int i = 0; i < problem.num_linear; ++i) u(i) = std::max(u(i), 0.0);
  int row = problem.num_linear;
  for (int size : problem.cone_sizes) {
    const double t = u(row);
    const double norm = u.segment(row + 1, size - 1).norm();
    if (norm <= t) {
      // inside
    } else if (norm <= -t) {
      u.segment(row, size).setZero();
    } else {
      const double scale = 0.5 * (t + norm);
      u(row) = scale;
      u.segment(row + 1, size - 1) *= scale / norm;
    }
    row += size;
  }
  return u;
}

// An independent reference: scaled ADMM on min f(x) + I_K(s) s.t. Gx + s = h,
// Ax = b (x-update by a dense KKT solve, s-update by projection onto K).
// Slow but simple; many iterations make it accurate to ~1e-7 on these sizes.
struct AdmmResult {
  Eigen::VectorXd x;
  double objective = 0.0;
  double cone_residual = 0.0;  // ‖Gx + s − h‖ at the end
};

AdmmResult SolveByAdmm(const SocpProblem& problem, int iterations, double rho = 1.0) {
  const int n = static_cast<int>(problem.q.size());
  const int p = static_cast<int>(problem.A.rows());
  Eigen::MatrixXd kkt = Eigen::MatrixXd::Zero(n + p, n + p);
  kkt.topLeftCorner(n, n) = problem.P + rho * problem.G.transpose() * problem.G;
  if (p > 0) {
    kkt.topRightCorner(n, p) = problem.A.transpose();
    kkt.bottomLeftCorner(p, n) = problem.A;
  }
  const Eigen::PartialPivLU<Eigen::MatrixXd> lu(kkt);
  Eigen::VectorXd x = Eigen::VectorXd::Zero(n);
  Eigen::VectorXd s = ProjectOntoCone(problem, problem.h);
  Eigen::VectorXd u = Eigen::VectorXd::Zero(problem.h.size());
  Eigen::VectorXd rhs(n + p);
  for (int k = 0; k < iterations; ++k) {
    rhs.head(n) = -problem.q - rho * problem.G.transpose() * (s - problem.h + u);
    rhs.tail(p) = problem.b;
    x = lu.solve(rhs).head(n);
    s = ProjectOntoCone(problem, problem.h - problem.G * x - u);
    u += problem.G * x + s - problem.h;
  }
  AdmmResult result;
  result.x = x;
  result.objective = 0.5 * x.dot(problem.P * x) + problem.q.dot(x);
  result.cone_residual = (problem.G * x + s - problem.h).norm();
  return result;
}

// A point in int K with entries of order one.
Eigen::VectorXd RandomInteriorPoint(const SocpProblem& problem, std::mt19937_64& rng) {
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> margin(0.1, 1.0);
  Eigen::VectorXd u(problem.h.size());
  for (int i = 0; i < problem.num_linear; ++i) u(i) = margin(rng);
  int row = problem.num_linear;
  for (int size : problem.cone_sizes) {
    for (int i = 1; i < size; ++i) u(row + i) = normal(rng);
    u(row) = u.segment(row + 1, size - 1).norm() + margin(rng);
    row += size;
  }
  return u;
}

// A random instance with strictly feasible primal (x₀, s₀) and dual (y₀, z₀)
// points, so that an optimum exists and the duality gap closes; [P; A; G] has
// full column rank (a unique x and a regular KKT system).
SocpProblem RandomInstance(std::mt19937_64& rng) {
  std::uniform_int_distribution<int> num_vars(2, 6);
  std::uniform_int_distribution<int> small(0, 3);
  std::uniform_int_distribution<int> cone_size(1, 4);
  std::normal_distribution<double> normal(0.0, 1.0);
  auto random_matrix = [&](int rows, int cols) {
    Eigen::MatrixXd m(rows, cols);
    for (int i = 0; i < m.size(); ++i) m.data()[i] = normal(rng);
    return m;
  };
  auto random_vector = [&](int size) { return Eigen::VectorXd(random_matrix(size, 1)); };
  while (true) {
    SocpProblem problem;
    const int n = num_vars(rng);
    const int p = std::min(small(rng) % 2, n - 1);
    problem.num_linear = small(rng);
    const int num_cones = small(rng);
    for (int c = 0; c < num_cones; ++c) problem.cone_sizes.push_back(cone_size(rng));
    int m = problem.num_linear;
    for (int size : problem.cone_sizes) m += size;
    if (m == 0) continue;
    const int rank_p = std::uniform_int_distribution<int>(0, n)(rng);  // 0: an LP
    const Eigen::MatrixXd B = random_matrix(rank_p, n);
    problem.P = B.transpose() * B;
    problem.A = random_matrix(p, n);
    problem.G = random_matrix(m, n);
    Eigen::MatrixXd stacked(rank_p + p + m, n);
    stacked << B, problem.A, problem.G;
    if (Eigen::FullPivLU<Eigen::MatrixXd>(stacked).rank() < n) continue;
    problem.h = Eigen::VectorXd::Zero(m);  // sized for RandomInteriorPoint
    const Eigen::VectorXd x0 = random_vector(n);
    const Eigen::VectorXd s0 = RandomInteriorPoint(problem, rng);
    const Eigen::VectorXd y0 = random_vector(p);
    const Eigen::VectorXd z0 = RandomInteriorPoint(problem, rng);
    const Eigen::VectorXd x1 = random_vector(n);
    problem.h = problem.G * x0 + s0;
    problem.b = problem.A * x0;
    problem.q = -problem.P * x1 - problem.A.transpose() * y0 - problem.G.transpose() * z0;
    return problem;
  }
}

SocpProblem LinearProgram() {
  // max x + y s.t. x + 2y ≤ 4, 3x + y ≤ 6, x, y ≥ 0: the vertex (8/5, 6/5).
  SocpProblem problem;
  problem.P = Eigen::MatrixXd::Zero(2, 2);
  problem.q = Vec({-1.0, -1.0});
  problem.G.resize(4, 2);
  problem.G << 1, 2, 3, 1, -1, 0, 0, -1;
  problem.h = Vec({4.0, 6.0, 0.0, 0.0});
  problem.num_linear = 4;
  return problem;
}

TEST(SolveSocp, LinearProgramReachesItsVertexAndDuals) {
  const absl::StatusOr<SocpSolution> solution = SolveSocp(LinearProgram());
  ASSERT_TRUE(solution.ok()) << solution.status();
  EXPECT_EQ(solution->status, SocpStatus::kOptimal);
  EXPECT_NEAR(solution->x(0), 1.6, 1e-7);
  EXPECT_NEAR(solution->x(1), 1.2, 1e-7);
  EXPECT_NEAR(solution->objective, -2.8, 1e-7);
  // Duals from Gᵀz = −q on the two active rows: z = (2/5, 1/5, 0, 0).
  EXPECT_NEAR(solution->z(0), 0.4, 1e-7);
  EXPECT_NEAR(solution->z(1), 0.2, 1e-7);
  EXPECT_NEAR(solution->z(2), 0.0, 1e-7);
  EXPECT_NEAR(solution->z(3), 0.0, 1e-7);
  EXPECT_LE(solution->gap, 1e-7);
  EXPECT_LE(solution->primal_residual, 1e-8);
  EXPECT_LE(solution->dual_residual, 1e-8);
  EXPECT_GT(solution->iterations, 0);
  EXPECT_LE(solution->iterations, 20);
}

TEST(SolveSocp, BoxConstrainedQpIsTheClampedUnconstrainedOptimum) {
  // min ½ (x − c)ᵀD(x − c), lo ≤ x ≤ hi, D diagonal: x = clamp(c, lo, hi).
  const Eigen::VectorXd d = Vec({2.0, 1.0, 4.0});
  const Eigen::VectorXd c = Vec({1.5, -3.0, 0.2});
  const Eigen::VectorXd lo = Vec({-1.0, -1.0, -1.0});
  const Eigen::VectorXd hi = Vec({1.0, 2.0, 1.0});
  SocpProblem problem;
  problem.P = d.asDiagonal();
  problem.q = -(d.cwiseProduct(c));
  problem.G.resize(6, 3);
  problem.G << Eigen::MatrixXd::Identity(3, 3), -Eigen::MatrixXd::Identity(3, 3);
  problem.h.resize(6);
  problem.h << hi, -lo;
  problem.num_linear = 6;
  const absl::StatusOr<SocpSolution> solution = SolveSocp(problem);
  ASSERT_TRUE(solution.ok()) << solution.status();
  EXPECT_EQ(solution->status, SocpStatus::kOptimal);
  const Eigen::VectorXd expected = Vec({1.0, -1.0, 0.2});
  EXPECT_LE((solution->x - expected).norm(), 1e-7) << solution->x.transpose();
  // The multipliers of the active bounds: d_i |c_i − x_i|.
  EXPECT_NEAR(solution->z(0), 2.0 * 0.5, 1e-6);  // x₀ ≤ 1
  EXPECT_NEAR(solution->z(4), 1.0 * 2.0, 1e-6);  // x₁ ≥ −1
}

TEST(SolveSocp, SimplexProjectionWithEqualityMatchesClosedForm) {
  // min ½‖x − c‖² s.t. Σx = 1, x ≥ 0: x = max(c − θ, 0) with θ = 0.2 for
  // c = (0.8, 0.6, −0.3, 0.1) (0.8 − θ + 0.6 − θ = 1, 0.1 < θ).
  SocpProblem problem;
  const Eigen::VectorXd c = Vec({0.8, 0.6, -0.3, 0.1});
  problem.P = Eigen::MatrixXd::Identity(4, 4);
  problem.q = -c;
  problem.A = Eigen::MatrixXd::Ones(1, 4);
  problem.b = Eigen::VectorXd::Ones(1);
  problem.G = -Eigen::MatrixXd::Identity(4, 4);
  problem.h = Eigen::VectorXd::Zero(4);
  problem.num_linear = 4;
  const absl::StatusOr<SocpSolution> solution = SolveSocp(problem);
  ASSERT_TRUE(solution.ok()) << solution.status();
  EXPECT_EQ(solution->status, SocpStatus::kOptimal);
  EXPECT_LE((solution->x - Vec({0.6, 0.4, 0.0, 0.0})).norm(), 1e-7);
  // Stationarity on the free coordinates: x − c + y = 0 → y = θ = 0.2.
  EXPECT_NEAR(solution->y(0), 0.2, 1e-7);
}

TEST(SolveSocp, LinearObjectiveOverUnitBallIsMinusNormalisedCost) {
  // min cᵀx s.t. ‖x‖ ≤ 1: x = −c/‖c‖, objective −‖c‖, z = (‖c‖, c).
  const Eigen::VectorXd c = Vec({1.0, -2.0, 0.5});
  SocpProblem problem;
  problem.P = Eigen::MatrixXd::Zero(3, 3);
  problem.q = c;
  problem.G = Eigen::MatrixXd::Zero(4, 3);
  problem.G.bottomRows(3) = -Eigen::MatrixXd::Identity(3, 3);
  problem.h = Vec({1.0, 0.0, 0.0, 0.0});
  problem.cone_sizes = {4};
  const absl::StatusOr<SocpSolution> solution = SolveSocp(problem);
  ASSERT_TRUE(solution.ok()) << solution.status();
  EXPECT_EQ(solution->status, SocpStatus::kOptimal);
  EXPECT_LE((solution->x + c / c.norm()).norm(), 1e-7) << solution->x.transpose();
  EXPECT_NEAR(solution->objective, -c.norm(), 1e-7);
  EXPECT_NEAR(solution->z(0), c.norm(), 1e-6);
  EXPECT_LE((solution->z.tail(3) - c).norm(), 1e-6);
}

TEST(SolveSocp, NearestPointOfABallToAnOutsidePoint) {
  // min ½‖x − a‖² s.t. ‖x − o‖ ≤ r: x = o + r (a − o)/‖a − o‖.
  const Eigen::VectorXd a = Vec({3.0, 4.0});
  const Eigen::VectorXd o = Vec({0.5, -0.5});
  const double r = 1.5;
  SocpProblem problem;
  problem.P = Eigen::MatrixXd::Identity(2, 2);
  problem.q = -a;
  problem.G = Eigen::MatrixXd::Zero(3, 2);
  problem.G.bottomRows(2) = -Eigen::MatrixXd::Identity(2, 2);
  problem.h = Vec({r, -o.x(), -o.y()});
  problem.cone_sizes = {3};
  const absl::StatusOr<SocpSolution> solution = SolveSocp(problem);
  ASSERT_TRUE(solution.ok()) << solution.status();
  EXPECT_EQ(solution->status, SocpStatus::kOptimal);
  const Eigen::VectorXd expected = o + r * (a - o).normalized();
  EXPECT_LE((solution->x - expected).norm(), 1e-7) << solution->x.transpose();
}

TEST(SolveSocp, ConeOfSizeOneIsANonnegativity) {
  // min x s.t. x − 2 ≥ 0 written as the cone Q¹.
  SocpProblem problem;
  problem.P = Eigen::MatrixXd::Zero(1, 1);
  problem.q = Eigen::VectorXd::Ones(1);
  problem.G = -Eigen::MatrixXd::Ones(1, 1);
  problem.h = -2.0 * Eigen::VectorXd::Ones(1);
  problem.cone_sizes = {1};
  const absl::StatusOr<SocpSolution> solution = SolveSocp(problem);
  ASSERT_TRUE(solution.ok()) << solution.status();
  EXPECT_EQ(solution->status, SocpStatus::kOptimal);
  EXPECT_NEAR(solution->x(0), 2.0, 1e-7);
  EXPECT_NEAR(solution->z(0), 1.0, 1e-7);
}

TEST(SolveSocp, EqualityConstrainedQpWithoutConesIsTheMinimumNormPoint) {
  // min ½‖x‖² s.t. Ax = b: x = Aᵀ(AAᵀ)⁻¹b.
  SocpProblem problem;
  problem.P = Eigen::MatrixXd::Identity(3, 3);
  problem.q = Eigen::VectorXd::Zero(3);
  problem.A.resize(2, 3);
  problem.A << 1, 2, 0, 0, 1, -1;
  problem.b = Vec({1.0, 3.0});
  const absl::StatusOr<SocpSolution> solution = SolveSocp(problem);
  ASSERT_TRUE(solution.ok()) << solution.status();
  EXPECT_EQ(solution->status, SocpStatus::kOptimal);
  const Eigen::VectorXd expected =
      problem.A.transpose() * (problem.A * problem.A.transpose()).inverse() * problem.b;
  EXPECT_LE((solution->x - expected).norm(), 1e-10);
}

TEST(SolveSocp, RandomInstancesSatisfyKktAndBeatAdmm) {
  std::mt19937_64 rng(20240516);
  for (int instance = 0; instance < 20; ++instance) {
    SCOPED_TRACE(::testing::Message() << "instance " << instance);
    const SocpProblem problem = RandomInstance(rng);
    const absl::StatusOr<SocpSolution> solution = SolveSocp(problem);
    ASSERT_TRUE(solution.ok()) << solution.status();
    ASSERT_EQ(solution->status, SocpStatus::kOptimal) << SocpStatusName(solution->status);
    const SocpSolution& sol = *solution;
    // Stationarity, primal feasibility, cones, complementarity.
    const Eigen::VectorXd stationarity = problem.P * sol.x + problem.q +
                                         problem.A.transpose() * sol.y +
                                         problem.G.transpose() * sol.z;
    EXPECT_LE(stationarity.norm(), 1e-6);
    EXPECT_LE((problem.A * sol.x - problem.b).norm(), 1e-6);
    EXPECT_LE((problem.G * sol.x + sol.s - problem.h).norm(), 1e-6);
    EXPECT_GE(MinEigenvalue(problem, sol.s), -1e-9);
    EXPECT_GE(MinEigenvalue(problem, sol.z), -1e-9);
    EXPECT_LE(std::abs(sol.s.dot(sol.z)), 1e-6);
    EXPECT_NEAR(sol.objective, 0.5 * sol.x.dot(problem.P * sol.x) + problem.q.dot(sol.x), 1e-12);

    const AdmmResult admm = SolveByAdmm(problem, 20000);
    ASSERT_LE(admm.cone_residual, 1e-6) << "the reference did not converge";
    const double tolerance = 1e-6 * (1.0 + std::abs(admm.objective));
    EXPECT_LE(sol.objective, admm.objective + tolerance);
    // Both optima are unique: the two solvers must agree, not just bound.
    EXPECT_NEAR(sol.objective, admm.objective, 1e-5 * (1.0 + std::abs(admm.objective)));
  }
}

TEST(SolveSocp, ContradictoryBoundsArePrimalInfeasible) {
  // x ≤ −1 and x ≥ 1.
  SocpProblem problem;
  problem.P = Eigen::MatrixXd::Zero(1, 1);
  problem.q = Eigen::VectorXd::Ones(1);
  problem.G = Vec({1.0, -1.0});
  problem.h = Vec({-1.0, -1.0});
  problem.num_linear = 2;
  const absl::StatusOr<SocpSolution> solution = SolveSocp(problem);
  ASSERT_TRUE(solution.ok()) << solution.status();
  EXPECT_EQ(solution->status, SocpStatus::kPrimalInfeasible) << SocpStatusName(solution->status);
  // The certificate: z ≥ 0 with Gᵀz ≈ 0 and hᵀz < 0.
  const double hz = problem.h.dot(solution->z);
  EXPECT_LT(hz, 0.0);
  EXPECT_LE(std::abs((problem.G.transpose() * solution->z)(0)) / -hz, 1e-8);
}

TEST(SolveSocp, BallOutsideAHalfPlaneIsPrimalInfeasible) {
  // ‖x‖ ≤ 1 and x₀ ≥ 2, with a strictly convex objective.
  SocpProblem problem;
  problem.P = Eigen::MatrixXd::Identity(2, 2);
  problem.q = Vec({0.3, -0.2});
  problem.G = Eigen::MatrixXd::Zero(4, 2);
  problem.G(0, 0) = -1.0;                                      // −x₀ + s = −2
  problem.G.bottomRows(2) = -Eigen::MatrixXd::Identity(2, 2);  // (1, x) ∈ Q³
  problem.h = Vec({-2.0, 1.0, 0.0, 0.0});
  problem.num_linear = 1;
  problem.cone_sizes = {3};
  const absl::StatusOr<SocpSolution> solution = SolveSocp(problem);
  ASSERT_TRUE(solution.ok()) << solution.status();
  EXPECT_EQ(solution->status, SocpStatus::kPrimalInfeasible) << SocpStatusName(solution->status);
}

TEST(SolveSocp, UnboundedConeProgramIsDualInfeasible) {
  // min −t − u₀ s.t. ‖u‖ ≤ t: unbounded along t = ‖u‖ → ∞.
  SocpProblem problem;
  problem.P = Eigen::MatrixXd::Zero(3, 3);
  problem.q = Vec({-1.0, -1.0, 0.0});
  problem.G = -Eigen::MatrixXd::Identity(3, 3);
  problem.h = Eigen::VectorXd::Zero(3);
  problem.cone_sizes = {3};
  const absl::StatusOr<SocpSolution> solution = SolveSocp(problem);
  ASSERT_TRUE(solution.ok()) << solution.status();
  EXPECT_EQ(solution->status, SocpStatus::kDualInfeasible) << SocpStatusName(solution->status);
  EXPECT_LT(problem.q.dot(solution->x), 0.0);
}

TEST(SolveSocp, IterationLimitIsReportedNotAnOptimum) {
  SocpOptions options;
  options.max_iterations = 1;
  const absl::StatusOr<SocpSolution> solution = SolveSocp(LinearProgram(), options);
  ASSERT_TRUE(solution.ok()) << solution.status();
  EXPECT_EQ(solution->status, SocpStatus::kMaxIterations);
  EXPECT_EQ(solution->iterations, 1);
}

TEST(SolveSocp, BadProblemsAreInvalidArgument) {
  struct Case {
    const char* what;
    SocpProblem problem;
    const char* message;
  };
  std::vector<Case> cases;
  auto add = [&](const char* what, const char* message, auto mutate) {
    SocpProblem problem = LinearProgram();
    mutate(problem);
    cases.push_back({what, problem, message});
  };
  add("P of the wrong size", "P is", [](SocpProblem& p) { p.P = Eigen::MatrixXd::Zero(3, 3); });
  add("G of the wrong width", "G has", [](SocpProblem& p) { p.G = Eigen::MatrixXd::Zero(4, 3); });
  add("h of the wrong size", "h has", [](SocpProblem& p) { p.h = Eigen::VectorXd::Zero(3); });
  add("A of the wrong width", "A has", [](SocpProblem& p) {
    p.A = Eigen::MatrixXd::Ones(1, 3);
    p.b = Eigen::VectorXd::Ones(1);
  });
  add("b of the wrong size", "b has", [](SocpProblem& p) {
    p.A = Eigen::MatrixXd::Ones(1, 2);
    p.b = Eigen::VectorXd::Ones(2);
  });
  add("cones short of G's rows", "sum(cone_sizes)", [](SocpProblem& p) { p.num_linear = 3; });
  add("cones beyond G's rows", "sum(cone_sizes)", [](SocpProblem& p) { p.cone_sizes = {2}; });
  add("a cone of size 0", "cone_sizes[0]", [](SocpProblem& p) {
    p.num_linear = 4;
    p.cone_sizes = {0};
  });
  add("negative num_linear", "num_linear", [](SocpProblem& p) { p.num_linear = -1; });
  add("non-finite q", "q is not finite",
      [](SocpProblem& p) { p.q(1) = std::numeric_limits<double>::quiet_NaN(); });
  add("non-finite G", "G is not finite",
      [](SocpProblem& p) { p.G(0, 0) = std::numeric_limits<double>::infinity(); });
  add("non-finite h", "h is not finite",
      [](SocpProblem& p) { p.h(2) = std::numeric_limits<double>::infinity(); });
  add("asymmetric P", "not symmetric", [](SocpProblem& p) { p.P(0, 1) = 1.0; });
  add("indefinite P", "not positive semidefinite",
      [](SocpProblem& p) { p.P << 1.0, 0.0, 0.0, -1.0; });
  add("no variables", "no variables", [](SocpProblem& p) { p = SocpProblem(); });
  for (const Case& c : cases) {
    const absl::StatusOr<SocpSolution> solution = SolveSocp(c.problem);
    EXPECT_EQ(solution.status().code(), absl::StatusCode::kInvalidArgument) << c.what;
    EXPECT_THAT(std::string(solution.status().message()), HasSubstr(c.message)) << c.what;
  }
}

TEST(SolveSocp, BadOptionsAreInvalidArgumentNamingTheField) {
  struct Case {
    const char* field;
    SocpOptions options;
  };
  std::vector<Case> cases;
  SocpOptions options;
  options.max_iterations = 0;
  cases.push_back({"max_iterations", options});
  options = {};
  options.abs_gap_tolerance = 0.0;
  cases.push_back({"abs_gap_tolerance", options});
  options = {};
  options.rel_gap_tolerance = -1.0;
  cases.push_back({"rel_gap_tolerance", options});
  options = {};
  options.feasibility_tolerance = std::numeric_limits<double>::quiet_NaN();
  cases.push_back({"feasibility_tolerance", options});
  options = {};
  options.infeasibility_tolerance = std::numeric_limits<double>::infinity();
  cases.push_back({"infeasibility_tolerance", options});
  options = {};
  options.step_fraction = 1.0;
  cases.push_back({"step_fraction", options});
  for (const Case& c : cases) {
    EXPECT_EQ(c.options.Validate().code(), absl::StatusCode::kInvalidArgument) << c.field;
    const absl::StatusOr<SocpSolution> solution = SolveSocp(LinearProgram(), c.options);
    EXPECT_EQ(solution.status().code(), absl::StatusCode::kInvalidArgument) << c.field;
    EXPECT_THAT(std::string(solution.status().message()), HasSubstr(c.field));
  }
  EXPECT_TRUE(SocpOptions().Validate().ok());
}

TEST(SocpStatusName, NamesEveryStatus) {
  EXPECT_STREQ(SocpStatusName(SocpStatus::kOptimal), "optimal");
  EXPECT_STREQ(SocpStatusName(SocpStatus::kPrimalInfeasible), "primal infeasible");
  EXPECT_STREQ(SocpStatusName(SocpStatus::kDualInfeasible), "dual infeasible");
  EXPECT_STREQ(SocpStatusName(SocpStatus::kMaxIterations), "max iterations");
  EXPECT_STREQ(SocpStatusName(SocpStatus::kNumericalError), "numerical error");
}

}  // namespace
}  // namespace flatvpr::nav
