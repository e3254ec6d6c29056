#include "core/nav/socp.h"

#include <Eigen/Eigenvalues>
#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "absl/strings/str_cat.h"

namespace flatvpr::nav {
namespace {

constexpr double kInfinity = std::numeric_limits<double>::infinity();

// Iterative refinement steps after each regularised solve.
constexpr int kRefinementSteps = 3;
// Static regularisation δ of the reduced KKT matrix, relative to the data's
// scale max(1, max|P_ij|, max|A_ij|², max|G_ij|²): a guard against exact
// singularity, removed again by the refinement. Not relative to the reduced
// matrix itself, whose entries grow like 1/μ near the optimum: δ that large
// would stall the refinement.
constexpr double kRelativeRegularization = 1e-12;
// Round-off allowed in the symmetry and semidefiniteness checks of P,
// relative to max(1, max |P_ij|).
constexpr double kSymmetryTolerance = 1e-10;
constexpr double kSemidefiniteTolerance = 1e-9;

// Where the cone's blocks lie in s and z: num_linear rows, then the
// second-order cones.
struct ConeLayout {
  int num_linear = 0;
  std::vector<int> offsets;  // first row of each second-order cone
  std::vector<int> sizes;
  int rows = 0;
  int degree = 0;  // l + k: the barrier parameter of K
};

ConeLayout MakeLayout(const SocpProblem& problem) {
  ConeLayout layout;
  layout.num_linear = problem.num_linear;
  int row = problem.num_linear;
  for (int size : problem.cone_sizes) {
    layout.offsets.push_back(row);
    layout.sizes.push_back(size);
    row += size;
  }
  layout.rows = row;
  layout.degree = problem.num_linear + static_cast<int>(problem.cone_sizes.size());
  return layout;
}

// e, the identity of the Jordan algebra: 1 on R₊, (1, 0, …, 0) on each Q^m.
Eigen::VectorXd ConeIdentity(const ConeLayout& layout) {
  Eigen::VectorXd e = Eigen::VectorXd::Zero(layout.rows);
  e.head(layout.num_linear).setOnes();
  for (int offset : layout.offsets) e(offset) = 1.0;
  return e;
}

// The smallest eigenvalue of u: min u_i on R₊, u₀ − ‖u₁‖ on Q^m (+∞ for m = 0).
double MinEigenvalue(const ConeLayout& layout, const Eigen::VectorXd& u) {
  double value = kInfinity;
  if (layout.num_linear > 0) value = u.head(layout.num_linear).minCoeff();
  for (size_t c = 0; c < layout.sizes.size(); ++c) {
    const int offset = layout.offsets[c];
    const int size = layout.sizes[c];
    value = std::min(value, u(offset) - u.segment(offset + 1, size - 1).norm());
  }
  return value;
}

// u∘v: u_i v_i on R₊, (uᵀv, u₀v₁ + v₀u₁) on Q^m.
Eigen::VectorXd JordanProduct(const ConeLayout& layout, const Eigen::VectorXd& u,
                              const Eigen::VectorXd& v) {
  Eigen::VectorXd out(layout.rows);
  out.head(layout.num_linear) = u.head(layout.num_linear).cwiseProduct(v.head(layout.num_linear));
  for (size_t c = 0; c < layout.sizes.size(); ++c) {
    const int offset = layout.offsets[c];
    const int size = layout.sizes[c];
    out(offset) = u.segment(offset, size).dot(v.segment(offset, size));
    out.segment(offset + 1, size - 1) =
        u(offset) * v.segment(offset + 1, size - 1) + v(offset) * u.segment(offset + 1, size - 1);
  }
  return out;
}

// λ⋄w: the u with λ∘u = w, for λ ∈ int K. On Q^m:
//   u₀ = (λ₀w₀ − λ₁ᵀw₁) / (λ₀² − ‖λ₁‖²),  u₁ = (w₁ − u₀λ₁) / λ₀.
Eigen::VectorXd JordanDivide(const ConeLayout& layout, const Eigen::VectorXd& lambda,
                             const Eigen::VectorXd& w) {
  Eigen::VectorXd out(layout.rows);
  out.head(layout.num_linear) =
      w.head(layout.num_linear).cwiseQuotient(lambda.head(layout.num_linear));
  for (size_t c = 0; c < layout.sizes.size(); ++c) {
    const int offset = layout.offsets[c];
    const int tail = layout.sizes[c] - 1;
    const double l0 = lambda(offset);
    const auto l1 = lambda.segment(offset + 1, tail);
    const double l1_norm = l1.norm();
    const double det = (l0 - l1_norm) * (l0 + l1_norm);
    const double u0 = (l0 * w(offset) - l1.dot(w.segment(offset + 1, tail))) / det;
    out(offset) = u0;
    out.segment(offset + 1, tail) = (w.segment(offset + 1, tail) - u0 * l1) / l0;
  }
  return out;
}

// The largest α ≥ 0 with u + α du ∈ K, for u ∈ int K (+∞ when the whole ray
// stays in K). On Q^m the boundary is the smallest positive root of
//   f(α) = (u₀ + αd₀)² − ‖u₁ + αd₁‖² = aα² + 2bα + c,  c = f(0) > 0
// (the ray can leave Q only through f = 0).
double MaxStep(const ConeLayout& layout, const Eigen::VectorXd& u, const Eigen::VectorXd& du) {
  double alpha = kInfinity;
  for (int i = 0; i < layout.num_linear; ++i) {
    if (du(i) < 0.0) alpha = std::min(alpha, -u(i) / du(i));
  }
  for (size_t c = 0; c < layout.sizes.size(); ++c) {
    const int offset = layout.offsets[c];
    const int tail = layout.sizes[c] - 1;
    const double u0 = u(offset);
    const double d0 = du(offset);
    if (tail == 0) {  // Q¹ = {t ≥ 0}: f has a double root, take it directly
      if (d0 < 0.0) alpha = std::min(alpha, -u0 / d0);
      continue;
    }
    const auto u1 = u.segment(offset + 1, tail);
    const auto d1 = du.segment(offset + 1, tail);
    const double u1_norm = u1.norm();
    const double quad = d0 * d0 - d1.squaredNorm();
    const double half_linear = u0 * d0 - u1.dot(d1);
    const double constant = (u0 - u1_norm) * (u0 + u1_norm);
    double discriminant = half_linear * half_linear - quad * constant;
    // A ray tangent to the boundary has a double root that round-off may push
    // to a slightly negative discriminant; keep the root (the shorter step).
    if (discriminant < 0.0 && discriminant >= -1e-12 * half_linear * half_linear) {
      discriminant = 0.0;
    }
    double root = kInfinity;
    if (quad == 0.0) {
      if (half_linear < 0.0) root = -constant / (2.0 * half_linear);
    } else if (discriminant >= 0.0) {
      // The two roots without cancellation: q/a and c/q.
      const double q = -(half_linear + std::copysign(std::sqrt(discriminant), half_linear));
      const double roots[2] = {q / quad, q != 0.0 ? constant / q : kInfinity};
      for (double r : roots) {
        if (r > 0.0) root = std::min(root, r);
      }
    }
    alpha = std::min(alpha, root);
  }
  return alpha;
}

// The Nesterov–Todd scaling at (s, z): W z = W⁻¹ s = λ, W symmetric,
// block-diagonal. On R₊ W = diag(√(s_i/z_i)). On Q^m W = β W̄,
//   W̄ = [w̄₀  w̄₁ᵀ; w̄₁  I + w̄₁w̄₁ᵀ/(1 + w̄₀)],  W̄⁻¹ = J W̄ J,
// with s̄ = s/√(sᵀJs), z̄ = z/√(zᵀJz), γ = √((1 + s̄ᵀz̄)/2),
// w̄ = (s̄ + J z̄)/(2γ) (so w̄ᵀJw̄ = 1) and β = (sᵀJs / zᵀJz)^¼
// (Vandenberghe 2010, §4.3; ECOS's scaling).
struct NtScaling {
  Eigen::VectorXd linear;              // √(s_i / z_i)
  std::vector<double> beta;            // per second-order cone
  std::vector<Eigen::VectorXd> w_bar;  // per second-order cone
  Eigen::VectorXd lambda;              // W z
};

// rows ← W·rows (inverse = false) or W⁻¹·rows, columnwise.
void ApplyScaling(const ConeLayout& layout, const NtScaling& scaling, bool inverse,
                  Eigen::Ref<Eigen::MatrixXd> rows) {
  if (inverse) {
    rows.topRows(layout.num_linear).array().colwise() /= scaling.linear.array();
  } else {
    rows.topRows(layout.num_linear).array().colwise() *= scaling.linear.array();
  }
  for (size_t c = 0; c < layout.sizes.size(); ++c) {
    const int offset = layout.offsets[c];
    const int tail = layout.sizes[c] - 1;
    const Eigen::VectorXd& w_bar = scaling.w_bar[c];
    const double w0 = w_bar(0);
    // W̄⁻¹ is W̄ with w̄₁ negated.
    const Eigen::VectorXd w1 =
        inverse ? Eigen::VectorXd(-w_bar.tail(tail)) : Eigen::VectorXd(w_bar.tail(tail));
    const double scale = inverse ? 1.0 / scaling.beta[c] : scaling.beta[c];
    auto t = rows.row(offset);
    auto u = rows.middleRows(offset + 1, tail);
    const Eigen::RowVectorXd w1_u = w1.transpose() * u;
    const Eigen::RowVectorXd t_old = t;
    t = scale * (w0 * t_old + w1_u);
    u = scale * (u + w1 * (t_old + w1_u / (1.0 + w0)));
  }
}

// False when s or z is not in int K (the iterate has broken down).
bool ComputeScaling(const ConeLayout& layout, const Eigen::VectorXd& s, const Eigen::VectorXd& z,
                    NtScaling* scaling) {
  const auto s_linear = s.head(layout.num_linear);
  const auto z_linear = z.head(layout.num_linear);
  if (layout.num_linear > 0 && (s_linear.minCoeff() <= 0.0 || z_linear.minCoeff() <= 0.0)) {
    return false;
  }
  scaling->linear = s_linear.cwiseQuotient(z_linear).cwiseSqrt();
  scaling->beta.resize(layout.sizes.size());
  scaling->w_bar.resize(layout.sizes.size());
  for (size_t c = 0; c < layout.sizes.size(); ++c) {
    const int offset = layout.offsets[c];
    const int size = layout.sizes[c];
    const auto s_block = s.segment(offset, size);
    const auto z_block = z.segment(offset, size);
    const double s1_norm = s_block.tail(size - 1).norm();
    const double z1_norm = z_block.tail(size - 1).norm();
    const double s_gap = s_block(0) - s1_norm;
    const double z_gap = z_block(0) - z1_norm;
    if (!(s_gap > 0.0 && z_gap > 0.0)) return false;
    const double s_det = s_gap * (s_block(0) + s1_norm);  // sᵀJs
    const double z_det = z_gap * (z_block(0) + z1_norm);  // zᵀJz
    const Eigen::VectorXd s_bar = s_block / std::sqrt(s_det);
    const Eigen::VectorXd z_bar = z_block / std::sqrt(z_det);
    const double gamma = std::sqrt(0.5 * (1.0 + s_bar.dot(z_bar)));
    Eigen::VectorXd& w_bar = scaling->w_bar[c];
    w_bar.resize(size);
    w_bar(0) = (s_bar(0) + z_bar(0)) / (2.0 * gamma);
    w_bar.tail(size - 1) = (s_bar.tail(size - 1) - z_bar.tail(size - 1)) / (2.0 * gamma);
    scaling->beta[c] = std::sqrt(std::sqrt(s_det / z_det));
  }
  scaling->lambda = z;
  ApplyScaling(layout, *scaling, /*inverse=*/false, scaling->lambda);
  return scaling->lambda.allFinite();
}

// The scaled KKT system of a Newton step, in (Δx, Δy, Δz̃), G̃ = W⁻¹G:
//
//   [P  Aᵀ  G̃ᵀ] [Δx]   [b_x]
//   [A  0   0 ] [Δy] = [b_y]
//   [G̃  0  −I ] [Δz̃]   [b_z]
//
// solved through its reduction Δz̃ = G̃Δx − b_z,
// [P + G̃ᵀG̃  Aᵀ; A  0][Δx; Δy] = [b_x + G̃ᵀb_z; b_y], whose matrix is factored
// (partial-pivoting LU) with a round-off sized regularisation diag(δI, −δI).
// The reduction loses accuracy as W grows ill-conditioned near the optimum,
// so each solve is refined against the full system above, with the reduced
// factorization as the preconditioner.
class KktSolver {
 public:
  // δ of the factorization (see kRelativeRegularization).
  explicit KktSolver(double regularization) : regularization_(regularization) {}

  // Keeps references to P, A and G_scaled, which must outlive the solves.
  // False when the matrix is not finite.
  bool Factor(const Eigen::MatrixXd& P, const Eigen::MatrixXd& A, const Eigen::MatrixXd& G_scaled) {
    P_ = &P;
    A_ = &A;
    G_ = &G_scaled;
    num_x_ = static_cast<int>(P.rows());
    num_y_ = static_cast<int>(A.rows());
    // P + G̃ᵀG̃ by a symmetric rank update: half the work of a product, and
    // not handed to OpenMP threads as Eigen's general products above ~10⁵
    // flops are (which on a loaded machine costs far more than it saves).
    Eigen::MatrixXd normal = P;
    if (G_scaled.rows() > 0) {
      normal.selfadjointView<Eigen::Lower>().rankUpdate(G_scaled.transpose());
    }
    Eigen::MatrixXd reduced = Eigen::MatrixXd::Zero(num_x_ + num_y_, num_x_ + num_y_);
    reduced.topLeftCorner(num_x_, num_x_) = normal.selfadjointView<Eigen::Lower>();
    if (num_y_ > 0) {
      reduced.bottomLeftCorner(num_y_, num_x_) = A;
      reduced.topRightCorner(num_x_, num_y_) = A.transpose();
    }
    if (!reduced.allFinite()) return false;
    reduced.diagonal().head(num_x_).array() += regularization_;
    reduced.diagonal().tail(num_y_).array() -= regularization_;
    lu_.compute(reduced);
    return true;
  }

  // Solves the system above; false when the result is not finite.
  bool Solve(const Eigen::VectorXd& b_x, const Eigen::VectorXd& b_y, const Eigen::VectorXd& b_z,
             Eigen::VectorXd* dx, Eigen::VectorXd* dy, Eigen::VectorXd* dz) const {
    SolveReduced(b_x, b_y, b_z, dx, dy, dz);
    Eigen::VectorXd r_x, r_y, r_z, cx, cy, cz;
    for (int step = 0; step < kRefinementSteps; ++step) {
      // The residual of the full system.
      r_x = b_x - *P_ * *dx;
      r_y = b_y;
      r_z = b_z + *dz;
      if (num_y_ > 0) {
        r_x.noalias() -= A_->transpose() * *dy;
        r_y.noalias() -= *A_ * *dx;
      }
      if (G_->rows() > 0) {
        r_x.noalias() -= G_->transpose() * *dz;
        r_z.noalias() -= *G_ * *dx;
      }
      SolveReduced(r_x, r_y, r_z, &cx, &cy, &cz);
      *dx += cx;
      *dy += cy;
      *dz += cz;
    }
    return dx->allFinite() && dy->allFinite() && dz->allFinite();
  }

 private:
  void SolveReduced(const Eigen::VectorXd& b_x, const Eigen::VectorXd& b_y,
                    const Eigen::VectorXd& b_z, Eigen::VectorXd* dx, Eigen::VectorXd* dy,
                    Eigen::VectorXd* dz) const {
    Eigen::VectorXd rhs(num_x_ + num_y_);
    rhs.head(num_x_) = b_x;
    if (G_->rows() > 0) rhs.head(num_x_).noalias() += G_->transpose() * b_z;
    rhs.tail(num_y_) = b_y;
    const Eigen::VectorXd solution = lu_.solve(rhs);
    *dx = solution.head(num_x_);
    *dy = solution.tail(num_y_);
    *dz = -b_z;
    if (G_->rows() > 0) dz->noalias() += *G_ * *dx;
  }

  double regularization_ = 0.0;
  const Eigen::MatrixXd* P_ = nullptr;
  const Eigen::MatrixXd* A_ = nullptr;
  const Eigen::MatrixXd* G_ = nullptr;
  int num_x_ = 0;
  int num_y_ = 0;
  Eigen::PartialPivLU<Eigen::MatrixXd> lu_;
};

// max(1, max|P_ij|, max|A_ij|², max|G_ij|²).
double DataScale(const SocpProblem& problem) {
  double scale = std::max(1.0, problem.P.cwiseAbs().maxCoeff());
  if (problem.A.size() > 0) scale = std::max(scale, std::pow(problem.A.cwiseAbs().maxCoeff(), 2));
  if (problem.G.size() > 0) scale = std::max(scale, std::pow(problem.G.cwiseAbs().maxCoeff(), 2));
  return scale;
}

// The iterate.
struct Iterate {
  Eigen::VectorXd x, y, z, s;
};

// The residuals and the quantities of the termination test at an iterate.
struct Residuals {
  Eigen::VectorXd r_x;  // Px + q + Aᵀy + Gᵀz
  Eigen::VectorXd r_y;  // Ax − b
  Eigen::VectorXd r_z;  // Gx + s − h
  double primal = 0.0;  // relative
  double dual = 0.0;    // relative
  double gap = 0.0;     // sᵀz
  double primal_objective = 0.0;
  double dual_objective = 0.0;
  double relative_gap = kInfinity;
};

// max(1, ‖b‖), max(1, ‖h‖), max(1, ‖q‖): the residuals' scales.
struct ResidualScales {
  double y = 1.0;
  double z = 1.0;
  double x = 1.0;
};

Residuals ComputeResiduals(const SocpProblem& problem, const ResidualScales& scales,
                           const Iterate& it) {
  Residuals r;
  const Eigen::VectorXd Px = problem.P * it.x;
  r.r_x = Px + problem.q;
  if (problem.A.rows() > 0) r.r_x.noalias() += problem.A.transpose() * it.y;
  if (problem.G.rows() > 0) r.r_x.noalias() += problem.G.transpose() * it.z;
  r.r_y = problem.b;
  if (problem.A.rows() > 0) r.r_y = problem.A * it.x - problem.b;
  r.r_z = it.s - problem.h;
  if (problem.G.rows() > 0) r.r_z.noalias() += problem.G * it.x;
  r.primal = std::max(r.r_y.norm() / scales.y, r.r_z.norm() / scales.z);
  r.dual = r.r_x.norm() / scales.x;
  r.gap = it.s.dot(it.z);
  r.primal_objective = 0.5 * it.x.dot(Px) + problem.q.dot(it.x);
  // The Lagrangian at (x, y, z): the dual objective when r_x = 0.
  r.dual_objective = r.primal_objective + it.y.dot(r.r_y) + it.z.dot(r.r_z) - r.gap;
  if (r.primal_objective < 0.0) {
    r.relative_gap = r.gap / -r.primal_objective;
  } else if (r.dual_objective > 0.0) {
    r.relative_gap = r.gap / r.dual_objective;
  }
  return r;
}

bool Converged(const Residuals& r, const SocpOptions& options) {
  return r.primal <= options.feasibility_tolerance && r.dual <= options.feasibility_tolerance &&
         (r.gap <= options.abs_gap_tolerance || r.relative_gap <= options.rel_gap_tolerance);
}

// A Farkas certificate in the iterate: (y, z)/−(bᵀy + hᵀz) with ‖Aᵀŷ + Gᵀẑ‖ ≤ tol.
bool PrimalInfeasible(const SocpProblem& problem, const Iterate& it, const SocpOptions& options) {
  const double by_hz = problem.b.dot(it.y) + problem.h.dot(it.z);
  if (!(by_hz < 0.0)) return false;
  Eigen::VectorXd dual_ray = Eigen::VectorXd::Zero(problem.q.size());
  if (problem.A.rows() > 0) dual_ray.noalias() += problem.A.transpose() * it.y;
  if (problem.G.rows() > 0) dual_ray.noalias() += problem.G.transpose() * it.z;
  return dual_ray.norm() / -by_hz <= options.infeasibility_tolerance;
}

// A direction of unbounded descent in the iterate: x/−qᵀx with Px, Ax and
// Gx + s small relative to −qᵀx.
bool DualInfeasible(const SocpProblem& problem, const Iterate& it, const SocpOptions& options) {
  const double qx = problem.q.dot(it.x);
  if (!(qx < 0.0)) return false;
  double residual = (problem.P * it.x).norm();
  if (problem.A.rows() > 0) residual = std::max(residual, (problem.A * it.x).norm());
  if (problem.G.rows() > 0) residual = std::max(residual, (problem.G * it.x + it.s).norm());
  return residual / -qx <= options.infeasibility_tolerance;
}

// CVXOPT's start: with W = I, the system of KktSolver with right-hand side
// (−q, b, h), i.e. the least-squares point of Gx ≈ h; s = h − Gx (= −z of the
// solve), z = −s, each shifted by (1 + t)e into int K when its smallest
// eigenvalue −t is not positive.
bool InitialPoint(const SocpProblem& problem, const ConeLayout& layout, double regularization,
                  Iterate* it) {
  KktSolver kkt(regularization);
  if (!kkt.Factor(problem.P, problem.A, problem.G)) return false;
  Eigen::VectorXd minus_s;
  if (!kkt.Solve(-problem.q, problem.b, problem.h, &it->x, &it->y, &minus_s)) return false;
  it->s = -minus_s;
  it->z = -it->s;
  const Eigen::VectorXd e = ConeIdentity(layout);
  for (Eigen::VectorXd* v : {&it->s, &it->z}) {
    const double shift = -MinEigenvalue(layout, *v);
    if (layout.rows > 0 && shift >= -1e-8 * std::max(1.0, v->norm())) *v += (1.0 + shift) * e;
  }
  return true;
}

// A search direction: Δx, Δy and the scaled Δs̃ = W⁻¹Δs, Δz̃ = WΔz.
struct Direction {
  Eigen::VectorXd dx, dy, ds_scaled, dz_scaled;
};

// One Newton system: P Δx + AᵀΔy + GᵀΔz = −r_x, AΔx = −r_y,
// GΔx + Δs = −r_z, λ∘(Δz̃ + Δs̃) = r_s. With v = W⁻¹r_z + λ⋄r_s and
// Δs̃ = λ⋄r_s − Δz̃ this is KktSolver's system with right-hand side
// (−r_x, −r_y, −v).
bool SolveNewton(const KktSolver& kkt, const Eigen::VectorXd& r_x, const Eigen::VectorXd& r_y,
                 const Eigen::VectorXd& scaled_r_z, const ConeLayout& layout,
                 const Eigen::VectorXd& lambda, const Eigen::VectorXd& r_s, Direction* d) {
  const Eigen::VectorXd lambda_r_s = JordanDivide(layout, lambda, r_s);
  if (!kkt.Solve(-r_x, -r_y, -(scaled_r_z + lambda_r_s), &d->dx, &d->dy, &d->dz_scaled)) {
    return false;
  }
  d->ds_scaled = lambda_r_s - d->dz_scaled;
  return true;
}

double StepToBoundary(const ConeLayout& layout, const Eigen::VectorXd& lambda, const Direction& d) {
  return std::min(MaxStep(layout, lambda, d.ds_scaled), MaxStep(layout, lambda, d.dz_scaled));
}

absl::Status ValidateProblem(const SocpProblem& problem) {
  const Eigen::Index n = problem.q.size();
  if (n == 0) return absl::InvalidArgumentError("socp: the problem has no variables (q is empty)");
  if (problem.P.rows() != n || problem.P.cols() != n) {
    return absl::InvalidArgumentError(absl::StrCat("socp: P is ", problem.P.rows(), "x",
                                                   problem.P.cols(), ", expected ", n, "x", n,
                                                   " (n = q.size())"));
  }
  const Eigen::Index p = problem.A.rows();
  if (p > 0 && problem.A.cols() != n) {
    return absl::InvalidArgumentError(absl::StrCat("socp: A has ", problem.A.cols(),
                                                   " columns, expected ", n, " (n = q.size())"));
  }
  if (problem.b.size() != p) {
    return absl::InvalidArgumentError(
        absl::StrCat("socp: b has ", problem.b.size(), " entries, expected ", p, " (A's rows)"));
  }
  const Eigen::Index m = problem.G.rows();
  if (m > 0 && problem.G.cols() != n) {
    return absl::InvalidArgumentError(absl::StrCat("socp: G has ", problem.G.cols(),
                                                   " columns, expected ", n, " (n = q.size())"));
  }
  if (problem.h.size() != m) {
    return absl::InvalidArgumentError(
        absl::StrCat("socp: h has ", problem.h.size(), " entries, expected ", m, " (G's rows)"));
  }
  if (problem.num_linear < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("socp: num_linear must be >= 0, got ", problem.num_linear));
  }
  Eigen::Index cone_rows = problem.num_linear;
  for (size_t c = 0; c < problem.cone_sizes.size(); ++c) {
    if (problem.cone_sizes[c] < 1) {
      return absl::InvalidArgumentError(
          absl::StrCat("socp: cone_sizes[", c, "] is ", problem.cone_sizes[c], ", must be >= 1"));
    }
    cone_rows += problem.cone_sizes[c];
  }
  if (cone_rows != m) {
    return absl::InvalidArgumentError(absl::StrCat(
        "socp: num_linear + sum(cone_sizes) = ", cone_rows, " but G has ", m, " rows"));
  }
  const struct {
    const char* name;
    bool finite;
  } finite_checks[] = {{"P", problem.P.allFinite()}, {"q", problem.q.allFinite()},
                       {"A", problem.A.allFinite()}, {"b", problem.b.allFinite()},
                       {"G", problem.G.allFinite()}, {"h", problem.h.allFinite()}};
  for (const auto& check : finite_checks) {
    if (!check.finite) {
      return absl::InvalidArgumentError(absl::StrCat("socp: ", check.name, " is not finite"));
    }
  }
  const double scale = std::max(1.0, problem.P.cwiseAbs().maxCoeff());
  const double asymmetry = (problem.P - problem.P.transpose()).cwiseAbs().maxCoeff();
  if (asymmetry > kSymmetryTolerance * scale) {
    return absl::InvalidArgumentError(
        absl::StrCat("socp: P is not symmetric (max |P - P^T| = ", asymmetry, ")"));
  }
  const double min_eigenvalue =
      Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd>(problem.P, Eigen::EigenvaluesOnly)
          .eigenvalues()
          .minCoeff();
  if (min_eigenvalue < -kSemidefiniteTolerance * scale) {
    return absl::InvalidArgumentError(absl::StrCat(
        "socp: P is not positive semidefinite (smallest eigenvalue ", min_eigenvalue, ")"));
  }
  return absl::OkStatus();
}

void Record(const Iterate& it, const Residuals& r, int iterations, SocpSolution* solution) {
  solution->x = it.x;
  solution->y = it.y;
  solution->z = it.z;
  solution->s = it.s;
  solution->iterations = iterations;
  solution->primal_residual = r.primal;
  solution->dual_residual = r.dual;
  solution->gap = r.gap;
  solution->objective = r.primal_objective;
}

}  // namespace

absl::Status SocpOptions::Validate() const {
  if (max_iterations < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("socp options: max_iterations must be >= 1, got ", max_iterations));
  }
  const struct {
    const char* name;
    double value;
  } tolerances[] = {{"abs_gap_tolerance", abs_gap_tolerance},
                    {"rel_gap_tolerance", rel_gap_tolerance},
                    {"feasibility_tolerance", feasibility_tolerance},
                    {"infeasibility_tolerance", infeasibility_tolerance}};
  for (const auto& tolerance : tolerances) {
    if (!(std::isfinite(tolerance.value) && tolerance.value > 0.0)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "socp options: ", tolerance.name, " must be finite and > 0, got ", tolerance.value));
    }
  }
  if (!(step_fraction > 0.0 && step_fraction < 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("socp options: step_fraction must be in (0, 1), got ", step_fraction));
  }
  return absl::OkStatus();
}

const char* SocpStatusName(SocpStatus status) {
  switch (status) {
    case SocpStatus::kOptimal:
      return "optimal";
    case SocpStatus::kPrimalInfeasible:
      return "primal infeasible";
    case SocpStatus::kDualInfeasible:
      return "dual infeasible";
    case SocpStatus::kMaxIterations:
      return "max iterations";
    case SocpStatus::kNumericalError:
      return "numerical error";
  }
  return "unknown";
}

absl::StatusOr<SocpSolution> SolveSocp(const SocpProblem& problem, const SocpOptions& options) {
  if (absl::Status status = options.Validate(); !status.ok()) return status;
  if (absl::Status status = ValidateProblem(problem); !status.ok()) return status;
  const ConeLayout layout = MakeLayout(problem);
  const ResidualScales scales{std::max(1.0, problem.b.norm()), std::max(1.0, problem.h.norm()),
                              std::max(1.0, problem.q.norm())};
  const Eigen::VectorXd e = ConeIdentity(layout);
  // The iterates solve the problem with its objective scaled by c ≤ 1 (their
  // duals are c·y, c·z): a large q otherwise puts the start point far outside
  // the feasible set, from which the method crawls. Residuals and tests are
  // those of the original problem.
  const double objective_scale =
      1.0 / std::max({1.0, problem.q.cwiseAbs().maxCoeff(), problem.P.cwiseAbs().maxCoeff()});
  SocpProblem scaled = problem;
  scaled.P *= objective_scale;
  scaled.q *= objective_scale;
  const double regularization = kRelativeRegularization * DataScale(scaled);

  SocpSolution solution;
  Iterate it;
  if (!InitialPoint(scaled, layout, regularization, &it)) {
    solution.status = SocpStatus::kNumericalError;
    return solution;
  }
  NtScaling scaling;
  KktSolver kkt(regularization);
  Eigen::MatrixXd G_scaled;
  Iterate original;
  for (int iteration = 0;; ++iteration) {
    original = it;
    original.y /= objective_scale;
    original.z /= objective_scale;
    const Residuals r = ComputeResiduals(problem, scales, original);
    Record(original, r, iteration, &solution);
    if (Converged(r, options)) {
      solution.status = SocpStatus::kOptimal;
      return solution;
    }
    if (PrimalInfeasible(problem, original, options)) {
      solution.status = SocpStatus::kPrimalInfeasible;
      return solution;
    }
    if (DualInfeasible(problem, original, options)) {
      solution.status = SocpStatus::kDualInfeasible;
      return solution;
    }
    if (iteration == options.max_iterations) {
      solution.status = SocpStatus::kMaxIterations;
      return solution;
    }

    // Linearize at the NT scaling point (of the scaled problem).
    const Eigen::VectorXd r_x = objective_scale * r.r_x;
    G_scaled = problem.G;
    bool ok = ComputeScaling(layout, it.s, it.z, &scaling);
    if (ok) ApplyScaling(layout, scaling, /*inverse=*/true, G_scaled);
    ok = ok && kkt.Factor(scaled.P, scaled.A, G_scaled);
    Eigen::VectorXd scaled_r_z = r.r_z;
    if (ok) ApplyScaling(layout, scaling, /*inverse=*/true, scaled_r_z);
    const Eigen::VectorXd& lambda = scaling.lambda;

    // Predictor: the affine-scaling direction, r_s = −λ∘λ.
    Direction affine;
    const Eigen::VectorXd lambda_sq = ok ? JordanProduct(layout, lambda, lambda) : e;
    ok = ok && SolveNewton(kkt, r_x, r.r_y, scaled_r_z, layout, lambda, -lambda_sq, &affine);
    if (!ok) {
      solution.status = SocpStatus::kNumericalError;
      return solution;
    }
    const double lambda_gap = lambda.squaredNorm();  // = sᵀz
    double sigma = 0.0;
    double mu = 0.0;
    if (layout.degree > 0 && lambda_gap > 0.0) {
      const double alpha = std::min(1.0, StepToBoundary(layout, lambda, affine));
      // The gap after the affine step, relative: 1 − α + α² Δs̃ᵀΔz̃ / λᵀλ.
      const double ratio =
          1.0 - alpha + alpha * alpha * affine.ds_scaled.dot(affine.dz_scaled) / lambda_gap;
      sigma = std::pow(std::clamp(ratio, 0.0, 1.0), 3);
      mu = lambda_gap / layout.degree;
    }

    // Corrector: r_s = −λ∘λ − Δs̃_a∘Δz̃_a + σμe.
    const Eigen::VectorXd r_s =
        -lambda_sq - JordanProduct(layout, affine.ds_scaled, affine.dz_scaled) + sigma * mu * e;
    Direction d;
    if (!SolveNewton(kkt, r_x, r.r_y, scaled_r_z, layout, lambda, r_s, &d)) {
      solution.status = SocpStatus::kNumericalError;
      return solution;
    }
    const double alpha = std::min(1.0, options.step_fraction * StepToBoundary(layout, lambda, d));

    // Step: Δs = WΔs̃, Δz = W⁻¹Δz̃.
    ApplyScaling(layout, scaling, /*inverse=*/false, d.ds_scaled);
    ApplyScaling(layout, scaling, /*inverse=*/true, d.dz_scaled);
    it.x += alpha * d.dx;
    it.y += alpha * d.dy;
    it.s += alpha * d.ds_scaled;
    it.z += alpha * d.dz_scaled;
    if (!(it.x.allFinite() && it.y.allFinite() && it.s.allFinite() && it.z.allFinite())) {
      solution.iterations = iteration + 1;
      solution.status = SocpStatus::kNumericalError;
      return solution;
    }
  }
}

}  // namespace flatvpr::nav
