// Residuals of one pose-graph edge (a → b) with measurement Z_ab, and their
// analytic Jacobians with respect to the (x, y, θ) coordinates of X_a and X_b
// (the solver's additive chart, see se2.h). Jacobians are optional.
//
// Geometric residual, two conventions (DESIGN.md §7), with
// X_a⁻¹∘X_b = (t_ab, θ_ab), t_ab = R_aᵀ (t_b − t_a), θ_ab = θ_b − θ_a:
//
//   kG2o    e = coords(Z_ab⁻¹ ∘ X_a⁻¹ ∘ X_b)
//             = ( R(θ_z)ᵀ (t_ab − t_z),  NormalizeAngle(θ_ab − θ_z) )
//           g2o's EdgeSE2 error (the translation error rotated into the
//           measured frame); the convention of every public benchmark and of
//           ../shared/data/pgo_2d/reference_results.csv.
//   kPaper  r_geo = ( t_ab − t_z,  NormalizeAngle(θ_ab − θ_z) )
//           the FlatVPR paper's form (translation error in a's frame).
//
// L1 = ½ eᵀ Ω e. Since e_g2o = blockdiag(R_zᵀ, 1)·r_geo, the two objectives
// coincide when Ω_paper = R̃ Ω_g2o R̃ᵀ with R̃ = blockdiag(R(θ_z), 1)
// (ConvertInformation); with the same Ω they differ whenever Ω's position
// block is anisotropic (CSAIL: χ² 40.56 vs 61.14 at the respective minima).
//
// Feature residual (the paper's L2, DESIGN.md §7, Supplementary C), with
// u = f(x_a), v = f(x_b) − f(x_a), W = Ω's 2×2 position block:
//
//   d²    = t_abᵀ W t_ab                         (position of b in a's frame)
//   t_raw = (λ uᵀv + d²) / (λ vᵀv + d² + ε)
//   t*    = 1 / (1 + exp(−3 (t_raw − ½)))
//   L2    = ½ ‖f(x_b) − (f(x_a) + t* v)‖² + ½ r_θ²
//
// Decision: f(x_a), f(x_b) are the given descriptors of the nodes' raw frames
// (adapted once, before optimization) and are constant with respect to the
// poses; the poses enter L2 only through d² (hence t*) and through
// r_θ = NormalizeAngle(θ_ab − θ_z), the angular part of the geometric
// residual. Because f(x_b) − (f(x_a) + t* v) = (1 − t*) v and t* ∈ (0, 1),
//
//   L2 = ½ ‖r_f‖²,   r_f = ( (1 − t*) ‖v‖,  r_θ )
//
// is exactly a sum of squares; the solver uses r_f's analytic 2×6 Jacobian
// and the Gauss–Newton block J_fᵀ J_f (PSD), weighted by λ. Only uᵀv and vᵀv
// are needed per edge (FeatureEdgeStats), so the descriptor dimension does
// not enter the iterations.
#ifndef FLATVPR_CORE_PGO_RESIDUALS_H_
#define FLATVPR_CORE_PGO_RESIDUALS_H_

#include <Eigen/Core>

#include "core/pgo/se2.h"

namespace flatvpr::pgo {

enum class ResidualConvention {
  kG2o,    // e = coords(Z_ab⁻¹ X_a⁻¹ X_b): the default for g2o input
  kPaper,  // r_geo: translation error unrotated, in a's frame
};

// The geometric residual of edge (a → b) in `convention` (header comment);
// J_a = ∂e/∂X_a, J_b = ∂e/∂X_b.
Eigen::Vector3d GeometricResidual(ResidualConvention convention, const SE2& X_a, const SE2& X_b,
                                  const SE2& Z_ab, Eigen::Matrix3d* J_a = nullptr,
                                  Eigen::Matrix3d* J_b = nullptr);

// The information matrix that gives, in convention `to`, the same χ² as
// `information` does in convention `from`, for an edge whose measured angle is
// `measured_theta_rad` (header comment). Identity map when from == to.
Eigen::Matrix3d ConvertInformation(const Eigen::Matrix3d& information, double measured_theta_rad,
                                   ResidualConvention from, ResidualConvention to);

// The pose-independent part of the feature residual of one edge.
struct FeatureEdgeStats {
  double u_dot_v = 0.0;  // f(x_a)ᵀ (f(x_b) − f(x_a))
  double v_dot_v = 0.0;  // ‖f(x_b) − f(x_a)‖²
};

// uᵀv and vᵀv for descriptors f_a = f(x_a), f_b = f(x_b) of equal length.
FeatureEdgeStats ComputeFeatureEdgeStats(const Eigen::Ref<const Eigen::VectorXd>& f_a,
                                         const Eigen::Ref<const Eigen::VectorXd>& f_b);

struct FeatureResidualParams {
  double lambda = 1.0;    // λ inside t_raw (the objective's feature weight)
  double epsilon = 1e-9;  // ε in t_raw's denominator, > 0
};

// r_f = ((1 − t*) ‖v‖, r_θ) of edge (a → b) (header comment), so that
// L2 = ½ ‖r_f‖². `position_information` is W (2×2, PSD). J_a = ∂r_f/∂X_a,
// J_b = ∂r_f/∂X_b (2×3). `t_star` (optional) receives t*.
Eigen::Vector2d FeatureResidual(const SE2& X_a, const SE2& X_b, const SE2& Z_ab,
                                const Eigen::Matrix2d& position_information,
                                const FeatureEdgeStats& stats, const FeatureResidualParams& params,
                                Eigen::Matrix<double, 2, 3>* J_a = nullptr,
                                Eigen::Matrix<double, 2, 3>* J_b = nullptr,
                                double* t_star = nullptr);

}  // namespace flatvpr::pgo

#endif  // FLATVPR_CORE_PGO_RESIDUALS_H_
