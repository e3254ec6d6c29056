// Robust kernels on an edge's squared Mahalanobis norm s = eᵀ Ω e.
//
//   none    ρ(s) = s
//   Huber   ρ(s) = s                 for s ≤ δ²
//                = 2 δ √s − δ²       otherwise
//   Cauchy  ρ(s) = δ² log(1 + s/δ²)
//
// The edge contributes ½ ρ(s) to the cost. The solver linearizes it by
// iteratively reweighted least squares: the edge's Gauss–Newton block and
// gradient are scaled by w = ρ'(s) (Triggs et al., "Bundle Adjustment — a
// Modern Synthesis", §6.8; the first-order form g2o uses). δ is in units of
// the residual's standard deviation (√s). Value type; thread-compatible.
#ifndef FLATVPR_CORE_PGO_ROBUST_KERNEL_H_
#define FLATVPR_CORE_PGO_ROBUST_KERNEL_H_

#include "absl/status/status.h"

namespace flatvpr::pgo {

enum class RobustKernelType { kNone, kHuber, kCauchy };

struct KernelEvaluation {
  double rho = 0.0;     // ρ(s)
  double weight = 1.0;  // ρ'(s), the IRLS weight, in (0, 1]
};

struct RobustKernel {
  RobustKernelType type = RobustKernelType::kNone;
  // δ (> 0, finite); unused by kNone.
  double delta = 1.0;

  // InvalidArgument when δ is not a finite positive number.
  absl::Status Validate() const;
  // ρ(s) and ρ'(s) for s ≥ 0.
  KernelEvaluation Evaluate(double squared_norm) const;
};

}  // namespace flatvpr::pgo

#endif  // FLATVPR_CORE_PGO_ROBUST_KERNEL_H_
