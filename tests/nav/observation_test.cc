#include "core/nav/observation.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

namespace flatvpr::nav {
namespace {

DescriptorMatrix RandomRows(int rows, int dim, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal;
  DescriptorMatrix m(rows, dim);
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < dim; ++c) m(r, c) = normal(rng);
  }
  return m;
}

TEST(ObservationEncoder, PcaKeepsTheDirectionsOfLargestVariance) {
  // Rows with variance 9 along e0, 4 along e1, 0.01 along the rest.
  DescriptorMatrix rows = RandomRows(2000, 6, 3);
  rows.col(0) *= 3.0f;
  rows.col(1) *= 2.0f;
  for (int c = 2; c < 6; ++c) rows.col(c) *= 0.1f;
  rows.rowwise() += Eigen::RowVectorXf::Constant(6, 5.0f);  // a mean to remove
  ObservationOptions options;
  options.pca_dim = 2;
  options.stack = 1;
  absl::StatusOr<ObservationEncoder> encoder = ObservationEncoder::Fit(rows, options);
  ASSERT_TRUE(encoder.ok()) << encoder.status();
  EXPECT_EQ(encoder->frame_dim(), 2);
  // The mean plus 1 along e0 maps to (1, 0) after normalisation; along e1 to (0, 1).
  DescriptorMatrix probe(2, 6);
  probe.setConstant(5.0f);
  probe(0, 0) += 1.0f;
  probe(1, 1) += 1.0f;
  absl::StatusOr<DescriptorMatrix> encoded = encoder->Encode(probe);
  ASSERT_TRUE(encoded.ok());
  EXPECT_NEAR(std::abs((*encoded)(0, 0)), 1.0, 0.02);
  EXPECT_NEAR(std::abs((*encoded)(1, 1)), 1.0, 0.02);
  EXPECT_NEAR((*encoded).row(0).norm(), 1.0, 1e-5);
  EXPECT_EQ(encoder->Encode(RandomRows(1, 5, 1)).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ObservationEncoder, StacksTheLastLandingsOldestFirstWithZerosBefore) {
  ObservationOptions options;
  options.pca_dim = 0;
  options.stack = 3;
  const DescriptorMatrix rows = RandomRows(10, 4, 5);
  absl::StatusOr<ObservationEncoder> encoder = ObservationEncoder::Fit(rows, options);
  ASSERT_TRUE(encoder.ok());
  ASSERT_EQ(encoder->observation_dim(), 12);
  absl::StatusOr<DescriptorMatrix> encoded = encoder->Encode(rows);
  ASSERT_TRUE(encoded.ok());
  std::vector<float> out(12, 7.0f);
  encoder->Stack(*encoded, {4}, out.data());
  for (int j = 0; j < 8; ++j) EXPECT_EQ(out[j], 0.0f);
  for (int j = 0; j < 4; ++j) EXPECT_EQ(out[8 + j], (*encoded)(4, j));
  encoder->Stack(*encoded, {1, 2, 5, 9}, out.data());
  for (int j = 0; j < 4; ++j) {
    EXPECT_EQ(out[j], (*encoded)(2, j));
    EXPECT_EQ(out[4 + j], (*encoded)(5, j));
    EXPECT_EQ(out[8 + j], (*encoded)(9, j));
  }
  options.pca_dim = 5;
  EXPECT_EQ(ObservationEncoder::Fit(rows, options).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::nav
