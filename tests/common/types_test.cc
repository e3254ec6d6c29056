#include "core/common/types.h"

#include <gtest/gtest.h>

#include "core/common/status_macros.h"

namespace flatvpr {
namespace {

absl::StatusOr<int> Half(int x) {
  if (x % 2 != 0) return absl::InvalidArgumentError("odd");
  return x / 2;
}

absl::StatusOr<int> Quarter(int x) {
  FLATVPR_ASSIGN_OR_RETURN(int half, Half(x));
  FLATVPR_ASSIGN_OR_RETURN(int quarter, Half(half));
  return quarter;
}

TEST(StatusMacros, AssignOrReturnPropagatesTheFirstError) {
  EXPECT_EQ(*Quarter(8), 2);
  EXPECT_EQ(Quarter(6).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(Session, DescriptorRowsAreContiguous) {
  Session s;
  s.descriptors = DescriptorMatrix::Zero(3, 4);
  s.descriptors(1, 2) = 5.0f;
  EXPECT_EQ(s.descriptors.data()[1 * 4 + 2], 5.0f);
  EXPECT_EQ(s.descriptor_dim(), 4);
}

}  // namespace
}  // namespace flatvpr
