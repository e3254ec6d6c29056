#include "core/map/product_quantizer.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <utility>

#include "absl/strings/str_cat.h"

namespace flatvpr::map {
namespace {

using Block = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

// Index of the nearest centroid of `centroids` (K × d) to every row of
// `rows` (N × d): argmin ‖c‖² − 2 x·c, two GEMM-shaped products.
std::vector<int> NearestCentroids(const Block& rows, const Block& centroids) {
  const Eigen::VectorXf c_sq = centroids.rowwise().squaredNorm();
  std::vector<int> nearest(rows.rows(), 0);
  constexpr Eigen::Index kChunk = 4096;  // bounds the N × K scratch
  for (Eigen::Index start = 0; start < rows.rows(); start += kChunk) {
    const Eigen::Index n = std::min(kChunk, rows.rows() - start);
    Block scores = rows.middleRows(start, n) * centroids.transpose();  // n × K
    for (Eigen::Index i = 0; i < n; ++i) {
      Eigen::Index best = 0;
      (c_sq.transpose() - 2.0f * scores.row(i)).minCoeff(&best);
      nearest[start + i] = static_cast<int>(best);
    }
  }
  return nearest;
}

// k-means of `rows` into `k` centroids (see the header).
Block KMeans(const Block& rows, int k, int iterations, std::mt19937_64& rng) {
  const Eigen::Index n = rows.rows();
  std::vector<int> order(n);
  std::iota(order.begin(), order.end(), 0);
  std::shuffle(order.begin(), order.end(), rng);
  Block centroids(k, rows.cols());
  for (int j = 0; j < k; ++j) centroids.row(j) = rows.row(order[j]);
  std::vector<int> count(k, 0);
  for (int iteration = 0; iteration < iterations; ++iteration) {
    const std::vector<int> nearest = NearestCentroids(rows, centroids);
    Block sums = Block::Zero(k, rows.cols());
    std::fill(count.begin(), count.end(), 0);
    for (Eigen::Index i = 0; i < n; ++i) {
      sums.row(nearest[i]) += rows.row(i);
      ++count[nearest[i]];
    }
    for (int j = 0; j < k; ++j) {
      if (count[j] > 0) centroids.row(j) = sums.row(j) / static_cast<float>(count[j]);
    }
    for (int j = 0; j < k; ++j) {
      if (count[j] > 0) continue;
      const int largest =
          static_cast<int>(std::max_element(count.begin(), count.end()) - count.begin());
      centroids.row(j) = centroids.row(largest) * (1.0f + 1e-4f);
      centroids.row(largest) *= (1.0f - 1e-4f);
      count[j] = count[largest] / 2;
      count[largest] -= count[j];
    }
  }
  return centroids;
}

}  // namespace

absl::Status ProductQuantizerOptions::Validate(int dim) const {
  if (num_subspaces < 1 || dim % num_subspaces != 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "num_subspaces must be >= 1 and divide the dimension ", dim, ", got ", num_subspaces));
  }
  if (num_centroids < 2 || num_centroids > 256) {
    return absl::InvalidArgumentError(
        absl::StrCat("num_centroids must be in [2, 256], got ", num_centroids));
  }
  if (iterations < 1) {
    return absl::InvalidArgumentError(absl::StrCat("iterations must be >= 1, got ", iterations));
  }
  if (max_training_rows < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_training_rows must be >= 2, got ", max_training_rows));
  }
  return absl::OkStatus();
}

absl::StatusOr<ProductQuantizer> ProductQuantizer::Train(const DescriptorMatrix& data,
                                                         const ProductQuantizerOptions& options) {
  const int dim = static_cast<int>(data.cols());
  if (dim < 1) return absl::InvalidArgumentError("product quantizer: no dimensions");
  if (absl::Status valid = options.Validate(dim); !valid.ok()) return valid;
  if (data.rows() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("product quantizer: need at least 2 training rows, got ", data.rows()));
  }
  if (!data.allFinite()) {
    return absl::InvalidArgumentError("product quantizer: a training value is not finite");
  }
  std::mt19937_64 rng(options.seed);
  Block rows = data;
  if (rows.rows() > options.max_training_rows) {
    std::vector<int> order(rows.rows());
    std::iota(order.begin(), order.end(), 0);
    std::shuffle(order.begin(), order.end(), rng);
    order.resize(options.max_training_rows);
    std::sort(order.begin(), order.end());
    Block sample(options.max_training_rows, dim);
    for (int i = 0; i < options.max_training_rows; ++i) sample.row(i) = data.row(order[i]);
    rows = std::move(sample);
  }
  const int k = static_cast<int>(std::min<Eigen::Index>(options.num_centroids, rows.rows()));
  const int m = options.num_subspaces;
  const int d = dim / m;
  std::vector<float> centroids(static_cast<size_t>(m) * k * d);
  for (int s = 0; s < m; ++s) {
    const Block sub = rows.middleCols(static_cast<Eigen::Index>(s) * d, d);
    const Block c = KMeans(sub, k, options.iterations, rng);
    std::copy(c.data(), c.data() + c.size(), centroids.begin() + static_cast<size_t>(s) * k * d);
  }
  return ProductQuantizer(dim, m, k, std::move(centroids));
}

absl::StatusOr<ProductQuantizer> ProductQuantizer::FromCentroids(int dim, int num_subspaces,
                                                                 int num_centroids,
                                                                 std::vector<float> values) {
  ProductQuantizerOptions options;
  options.num_subspaces = num_subspaces;
  options.num_centroids = num_centroids;
  if (dim < 1) return absl::InvalidArgumentError("product quantizer: no dimensions");
  if (absl::Status valid = options.Validate(dim); !valid.ok()) return valid;
  const size_t expected = static_cast<size_t>(num_centroids) * dim;
  if (values.size() != expected) {
    return absl::InvalidArgumentError(absl::StrCat("product quantizer: ", values.size(),
                                                   " centroid values, expected ", expected));
  }
  for (size_t i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat("product quantizer: centroid value ", i, " is not finite"));
    }
  }
  return ProductQuantizer(dim, num_subspaces, num_centroids, std::move(values));
}

absl::StatusOr<std::vector<uint8_t>> ProductQuantizer::Encode(const DescriptorMatrix& rows) const {
  if (rows.cols() != dim_) {
    return absl::InvalidArgumentError(
        absl::StrCat("product quantizer: rows of ", rows.cols(), " values, expected ", dim_));
  }
  const int d = subspace_dim();
  std::vector<uint8_t> codes(static_cast<size_t>(rows.rows()) * num_subspaces_);
  for (int s = 0; s < num_subspaces_; ++s) {
    const Eigen::Map<const Block> c(Centroid(s, 0), num_centroids_, d);
    const std::vector<int> nearest =
        NearestCentroids(rows.middleCols(static_cast<Eigen::Index>(s) * d, d), c);
    for (Eigen::Index i = 0; i < rows.rows(); ++i) {
      codes[static_cast<size_t>(i) * num_subspaces_ + s] = static_cast<uint8_t>(nearest[i]);
    }
  }
  return codes;
}

absl::StatusOr<DescriptorMatrix> ProductQuantizer::Decode(absl::Span<const uint8_t> codes) const {
  if (codes.size() % num_subspaces_ != 0) {
    return absl::InvalidArgumentError(absl::StrCat("product quantizer: ", codes.size(),
                                                   " code bytes are not a multiple of ",
                                                   num_subspaces_));
  }
  const Eigen::Index rows = static_cast<Eigen::Index>(codes.size() / num_subspaces_);
  const int d = subspace_dim();
  DescriptorMatrix out(rows, dim_);
  for (Eigen::Index i = 0; i < rows; ++i) {
    for (int s = 0; s < num_subspaces_; ++s) {
      const int k = codes[static_cast<size_t>(i) * num_subspaces_ + s];
      if (k >= num_centroids_) {
        return absl::InvalidArgumentError(absl::StrCat("product quantizer: code ", k, " of row ",
                                                       i, " is beyond the ", num_centroids_,
                                                       " centroids"));
      }
      std::copy(Centroid(s, k), Centroid(s, k) + d, out.row(i).data() + static_cast<size_t>(s) * d);
    }
  }
  return out;
}

}  // namespace flatvpr::map
