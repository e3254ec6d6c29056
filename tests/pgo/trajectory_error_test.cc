#include "core/pgo/trajectory_error.h"

#include <cmath>
#include <limits>

#include "core/pgo/se2.h"
#include "gtest/gtest.h"

namespace flatvpr::pgo {
namespace {

std::vector<Pose2> Square() {
  return {Pose2{0.0, 0.0, 0.0}, Pose2{4.0, 0.0, 0.0}, Pose2{4.0, 4.0, 0.0}, Pose2{0.0, 4.0, 0.0}};
}

TEST(AbsoluteTrajectoryError, WithoutAlignmentIsThePlainPositionError) {
  std::vector<Pose2> estimate = Square();
  estimate[1].x_m += 3.0;  // 3 m off
  estimate[2].y_m += 4.0;  // 4 m off
  absl::StatusOr<TrajectoryError> error =
      AbsoluteTrajectoryError(estimate, Square(), TrajectoryAlignment::kNone);
  ASSERT_TRUE(error.ok()) << error.status();
  EXPECT_DOUBLE_EQ(error->mean_m, 7.0 / 4.0);
  EXPECT_DOUBLE_EQ(error->rmse_m, std::sqrt(25.0 / 4.0));
  EXPECT_DOUBLE_EQ(error->max_m, 4.0);
}

TEST(AbsoluteTrajectoryError, RigidAlignmentRemovesARigidMotionExactly) {
  const SE2 motion(10.0, -3.0, 2.5);
  std::vector<Pose2> estimate;
  for (const Pose2& pose : Square()) estimate.push_back(motion.Compose(SE2(pose)).ToPose2());
  absl::StatusOr<TrajectoryError> error =
      AbsoluteTrajectoryError(estimate, Square(), TrajectoryAlignment::kRigid);
  ASSERT_TRUE(error.ok()) << error.status();
  EXPECT_LT(error->max_m, 1e-12);
  // The alignment is the inverse motion.
  const SE2 inverse = motion.Inverse();
  EXPECT_NEAR(error->alignment.x_m, inverse.x_m(), 1e-12);
  EXPECT_NEAR(error->alignment.y_m, inverse.y_m(), 1e-12);
  EXPECT_NEAR(error->alignment.theta_rad, inverse.theta_rad(), 1e-12);
  const absl::StatusOr<TrajectoryError> unaligned =
      AbsoluteTrajectoryError(estimate, Square(), TrajectoryAlignment::kNone);
  ASSERT_TRUE(unaligned.ok());
  EXPECT_GT(unaligned->mean_m, 1.0);
}

TEST(AbsoluteTrajectoryError, RigidAlignmentOfASymmetricErrorKeepsItsSize) {
  // Each corner pushed 1 m outward along the diagonal: no rigid motion helps,
  // the optimum is the identity and every error is 1 m.
  std::vector<Pose2> estimate = Square();
  const double step = std::sqrt(0.5);
  estimate[0].x_m -= step, estimate[0].y_m -= step;
  estimate[1].x_m += step, estimate[1].y_m -= step;
  estimate[2].x_m += step, estimate[2].y_m += step;
  estimate[3].x_m -= step, estimate[3].y_m += step;
  absl::StatusOr<TrajectoryError> error =
      AbsoluteTrajectoryError(estimate, Square(), TrajectoryAlignment::kRigid);
  ASSERT_TRUE(error.ok());
  EXPECT_NEAR(error->mean_m, 1.0, 1e-12);
  EXPECT_NEAR(error->max_m, 1.0, 1e-12);
}

TEST(AbsoluteTrajectoryError, MismatchedOrEmptyInputIsInvalidArgument) {
  EXPECT_EQ(AbsoluteTrajectoryError({}, {}, TrajectoryAlignment::kNone).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(
      AbsoluteTrajectoryError(Square(), {Pose2{}}, TrajectoryAlignment::kRigid).status().code(),
      absl::StatusCode::kInvalidArgument);
  std::vector<Pose2> bad = Square();
  bad[2].y_m = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(AbsoluteTrajectoryError(bad, Square(), TrajectoryAlignment::kRigid).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::pgo
