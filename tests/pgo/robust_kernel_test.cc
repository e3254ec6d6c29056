#include "core/pgo/robust_kernel.h"

#include <cmath>
#include <limits>

#include "gtest/gtest.h"

namespace flatvpr::pgo {
namespace {

TEST(RobustKernel, NoneIsTheIdentity) {
  const RobustKernel kernel;
  const KernelEvaluation evaluation = kernel.Evaluate(7.5);
  EXPECT_EQ(evaluation.rho, 7.5);
  EXPECT_EQ(evaluation.weight, 1.0);
}

TEST(RobustKernel, HuberIsQuadraticInsideAndLinearInTheNormOutside) {
  const RobustKernel kernel{RobustKernelType::kHuber, 2.0};
  EXPECT_EQ(kernel.Evaluate(3.0).rho, 3.0);  // s ≤ δ² = 4
  EXPECT_EQ(kernel.Evaluate(3.0).weight, 1.0);
  // s = 16: √s = 4, ρ = 2·2·4 − 4 = 12, ρ' = δ/√s = 0.5.
  EXPECT_DOUBLE_EQ(kernel.Evaluate(16.0).rho, 12.0);
  EXPECT_DOUBLE_EQ(kernel.Evaluate(16.0).weight, 0.5);
  // Continuous at s = δ².
  EXPECT_NEAR(kernel.Evaluate(4.0 + 1e-12).rho, 4.0, 1e-9);
}

TEST(RobustKernel, CauchyMatchesItsFormula) {
  const RobustKernel kernel{RobustKernelType::kCauchy, 2.0};
  EXPECT_DOUBLE_EQ(kernel.Evaluate(4.0).rho, 4.0 * std::log(2.0));
  EXPECT_DOUBLE_EQ(kernel.Evaluate(4.0).weight, 0.5);
  EXPECT_NEAR(kernel.Evaluate(1e-10).rho, 1e-10, 1e-18);  // ≈ s near 0
}

TEST(RobustKernel, WeightIsTheDerivativeOfRho) {
  for (const RobustKernelType type :
       {RobustKernelType::kNone, RobustKernelType::kHuber, RobustKernelType::kCauchy}) {
    const RobustKernel kernel{type, 1.5};
    for (const double s : {0.3, 1.0, 2.0, 5.0, 40.0}) {
      const double h = 1e-6;
      const double numeric = (kernel.Evaluate(s + h).rho - kernel.Evaluate(s - h).rho) / (2.0 * h);
      EXPECT_NEAR(kernel.Evaluate(s).weight, numeric, 1e-8) << static_cast<int>(type) << " s=" << s;
    }
  }
}

TEST(RobustKernel, ValidateRejectsNonPositiveDelta) {
  EXPECT_TRUE((RobustKernel{RobustKernelType::kHuber, 1.0}).Validate().ok());
  EXPECT_EQ((RobustKernel{RobustKernelType::kHuber, 0.0}).Validate().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ((RobustKernel{RobustKernelType::kCauchy, -1.0}).Validate().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ((RobustKernel{RobustKernelType::kCauchy, std::numeric_limits<double>::infinity()})
                .Validate()
                .code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE((RobustKernel{RobustKernelType::kNone, 0.0}).Validate().ok());  // δ unused
}

}  // namespace
}  // namespace flatvpr::pgo
