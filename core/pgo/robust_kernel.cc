#include "core/pgo/robust_kernel.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace flatvpr::pgo {

absl::Status RobustKernel::Validate() const {
  if (type != RobustKernelType::kNone && !(std::isfinite(delta) && delta > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("robust kernel: delta must be finite and > 0, got ", delta));
  }
  return absl::OkStatus();
}

KernelEvaluation RobustKernel::Evaluate(double squared_norm) const {
  switch (type) {
    case RobustKernelType::kNone:
      return {squared_norm, 1.0};
    case RobustKernelType::kHuber: {
      const double delta2 = delta * delta;
      if (squared_norm <= delta2) return {squared_norm, 1.0};
      const double norm = std::sqrt(squared_norm);
      return {2.0 * delta * norm - delta2, delta / norm};
    }
    case RobustKernelType::kCauchy: {
      const double delta2 = delta * delta;
      const double ratio = squared_norm / delta2;
      return {delta2 * std::log1p(ratio), 1.0 / (1.0 + ratio)};
    }
  }
  return {squared_norm, 1.0};
}

}  // namespace flatvpr::pgo
