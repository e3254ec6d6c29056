#include "core/map/product_quantizer.h"

#include <cmath>
#include <random>

#include <gtest/gtest.h>

namespace flatvpr::map {
namespace {

DescriptorMatrix Gaussian(int rows, int dim, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> normal;
  DescriptorMatrix x(rows, dim);
  for (int i = 0; i < rows; ++i) {
    for (int d = 0; d < dim; ++d) x(i, d) = normal(rng);
  }
  return x;
}

double MeanSquaredError(const DescriptorMatrix& a, const DescriptorMatrix& b) {
  return (a - b).rowwise().squaredNorm().mean();
}

TEST(ProductQuantizer, CodesAreMBytesAndDecodeToTheNearestCentroids) {
  const DescriptorMatrix x = Gaussian(2000, 32, 1);
  ProductQuantizerOptions options;
  options.num_subspaces = 8;
  auto pq = ProductQuantizer::Train(x, options);
  ASSERT_TRUE(pq.ok()) << pq.status();
  EXPECT_EQ(pq->code_bytes(), 8);
  EXPECT_EQ(pq->subspace_dim(), 4);
  auto codes = pq->Encode(x);
  ASSERT_TRUE(codes.ok());
  ASSERT_EQ(codes->size(), 2000u * 8u);
  auto decoded = pq->Decode(*codes);
  ASSERT_TRUE(decoded.ok());
  // Every sub-vector decodes to the centroid nearest to it (a brute-force check).
  const std::vector<float>& c = pq->centroid_values();
  for (int i = 0; i < 50; ++i) {
    for (int s = 0; s < 8; ++s) {
      double best = 1e30;
      for (int k = 0; k < pq->num_centroids(); ++k) {
        double d2 = 0.0;
        for (int j = 0; j < 4; ++j) {
          const double diff = x(i, s * 4 + j) - c[(static_cast<size_t>(s) * 256 + k) * 4 + j];
          d2 += diff * diff;
        }
        best = std::min(best, d2);
      }
      const double got = (x.row(i).segment(s * 4, 4) - decoded->row(i).segment(s * 4, 4))
                             .squaredNorm();
      EXPECT_NEAR(got, best, 1e-4);
    }
  }
}

TEST(ProductQuantizer, ErrorFallsWithMoreBytesAndIsFarBelowTheVariance) {
  const DescriptorMatrix train = Gaussian(4000, 64, 2);
  const DescriptorMatrix test = Gaussian(1000, 64, 3);
  double previous = MeanSquaredError(test, DescriptorMatrix::Zero(1000, 64));  // = variance · D
  for (int m : {4, 8, 16, 32}) {
    ProductQuantizerOptions options;
    options.num_subspaces = m;
    auto pq = ProductQuantizer::Train(train, options);
    ASSERT_TRUE(pq.ok());
    const double error = MeanSquaredError(test, *pq->Decode(*pq->Encode(test)));
    EXPECT_LT(error, 0.9 * previous) << "M = " << m;
    previous = error;
  }
  // 32 sub-vectors of 2 Gaussian dimensions with 256 centroids each: the
  // 2-D quantizer's distortion of 256 cells is ≈ 0.012 per dimension
  // (high-rate theory: ≈ 2πe/12 · 2^(−2·8/2) · σ² per dimension).
  EXPECT_LT(previous / 64.0, 0.03);
}

TEST(ProductQuantizer, FromCentroidsRoundTripsAndRejectsBadInput) {
  const DescriptorMatrix x = Gaussian(300, 12, 4);
  ProductQuantizerOptions options;
  options.num_subspaces = 3;
  options.num_centroids = 16;
  auto pq = ProductQuantizer::Train(x, options);
  ASSERT_TRUE(pq.ok());
  auto copy = ProductQuantizer::FromCentroids(12, 3, 16, pq->centroid_values());
  ASSERT_TRUE(copy.ok()) << copy.status();
  EXPECT_EQ(*copy->Encode(x), *pq->Encode(x));

  EXPECT_FALSE(ProductQuantizer::FromCentroids(12, 5, 16, pq->centroid_values()).ok());
  EXPECT_FALSE(ProductQuantizer::FromCentroids(12, 3, 8, pq->centroid_values()).ok());
  std::vector<float> nan = pq->centroid_values();
  nan[7] = std::nanf("");
  EXPECT_FALSE(ProductQuantizer::FromCentroids(12, 3, 16, nan).ok());
  const std::vector<uint8_t> too_big = {0, 1, 16};
  EXPECT_EQ(pq->Decode(too_big).status().code(), absl::StatusCode::kInvalidArgument);
  const std::vector<uint8_t> ragged = {0, 1};
  EXPECT_EQ(pq->Decode(ragged).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(pq->Encode(Gaussian(2, 11, 5)).status().code(), absl::StatusCode::kInvalidArgument);
  options.num_subspaces = 5;  // does not divide 12
  EXPECT_EQ(ProductQuantizer::Train(x, options).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ProductQuantizer, FewTrainingRowsLowerTheCentroidCount) {
  const DescriptorMatrix x = Gaussian(40, 8, 6);
  ProductQuantizerOptions options;
  options.num_subspaces = 2;
  auto pq = ProductQuantizer::Train(x, options);
  ASSERT_TRUE(pq.ok());
  EXPECT_EQ(pq->num_centroids(), 40);
  // With as many centroids as rows, every training row is reproduced.
  EXPECT_LT(MeanSquaredError(x, *pq->Decode(*pq->Encode(x))), 1e-10);
}

TEST(ProductQuantizer, TrainingIsDeterministicForASeed) {
  const DescriptorMatrix x = Gaussian(1000, 16, 7);
  ProductQuantizerOptions options;
  options.num_subspaces = 4;
  auto a = ProductQuantizer::Train(x, options);
  auto b = ProductQuantizer::Train(x, options);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->centroid_values(), b->centroid_values());
}

}  // namespace
}  // namespace flatvpr::map
