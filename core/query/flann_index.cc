#include "core/query/flann_index.h"

#include <omp.h>

#include <algorithm>
#include <exception>
#include <flann/flann.hpp>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/query/exact_index.h"

namespace flatvpr::query {

struct FlannIndex::Impl {
  DescriptorMatrix database;  // FLANN's index points into this buffer
  std::unique_ptr<flann::Index<flann::L2<float>>> index;
};

absl::Status FlannIndexOptions::Validate() const {
  if (algorithm != Algorithm::kKdTreeForest && algorithm != Algorithm::kKMeansTree) {
    return absl::InvalidArgumentError("unknown FLANN algorithm");
  }
  if (trees <= 0)
    return absl::InvalidArgumentError(absl::StrCat("trees must be positive, got ", trees));
  if (branching < 2) {
    return absl::InvalidArgumentError(absl::StrCat("branching must be >= 2, got ", branching));
  }
  if (kmeans_iterations == 0 || kmeans_iterations < -1) {
    return absl::InvalidArgumentError(
        absl::StrCat("kmeans_iterations must be positive or -1, got ", kmeans_iterations));
  }
  if (checks == 0 || checks < -1) {
    return absl::InvalidArgumentError(
        absl::StrCat("checks must be positive or -1 (unlimited), got ", checks));
  }
  return absl::OkStatus();
}

FlannIndex::FlannIndex(std::unique_ptr<Impl> impl, const FlannIndexOptions& options)
    : impl_(std::move(impl)), options_(options) {}
FlannIndex::FlannIndex(FlannIndex&&) noexcept = default;
FlannIndex& FlannIndex::operator=(FlannIndex&&) noexcept = default;
FlannIndex::~FlannIndex() = default;

int FlannIndex::size() const { return static_cast<int>(impl_->database.rows()); }
int FlannIndex::dim() const { return static_cast<int>(impl_->database.cols()); }

absl::StatusOr<FlannIndex> FlannIndex::Build(const DescriptorMatrix& database,
                                             const FlannIndexOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (absl::Status s = internal::CheckDatabase(database); !s.ok()) return s;
  auto impl = std::make_unique<Impl>();
  impl->database = database;
  flann::Matrix<float> data(impl->database.data(), impl->database.rows(), impl->database.cols());
  flann::IndexParams params;
  if (options.algorithm == FlannIndexOptions::Algorithm::kKdTreeForest) {
    params = flann::KDTreeIndexParams(options.trees);
  } else {
    params = flann::KMeansIndexParams(options.branching, options.kmeans_iterations);
  }
  // FLANN reports failures by exceptions; none may cross this boundary.
  try {
    flann::seed_random(options.seed);
    impl->index = std::make_unique<flann::Index<flann::L2<float>>>(data, params);
    impl->index->buildIndex();
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("FLANN: ", e.what()));
  }
  return FlannIndex(std::move(impl), options);
}

absl::StatusOr<std::vector<Neighbor>> FlannIndex::Search(absl::Span<const float> query, int k,
                                                         int checks) const {
  if (absl::Status s = internal::CheckQuery(query, dim(), k); !s.ok()) return s;
  DescriptorMatrix one = Eigen::Map<const DescriptorMatrix>(query.data(), 1, dim());
  absl::StatusOr<std::vector<std::vector<Neighbor>>> batch = SearchBatch(one, k, checks);
  if (!batch.ok()) return batch.status();
  return std::move((*batch)[0]);
}

absl::StatusOr<std::vector<Neighbor>> FlannIndex::Search(const float* query, int k,
                                                         int checks) const {
  return Search(absl::MakeConstSpan(query, dim()), k, checks);
}

absl::StatusOr<std::vector<std::vector<Neighbor>>> FlannIndex::SearchBatch(
    const DescriptorMatrix& queries, int k, int checks) const {
  if (absl::Status s = internal::CheckQueries(queries, dim(), k); !s.ok()) return s;
  if (checks < -1) {
    return absl::InvalidArgumentError(
        absl::StrCat("checks must be positive, -1 (unlimited) or 0 (default), got ", checks));
  }
  k = std::min(k, size());
  const int num_queries = static_cast<int>(queries.rows());
  std::vector<std::vector<Neighbor>> results(num_queries);
  if (num_queries == 0) return results;

  flann::Matrix<float> query_matrix(const_cast<float*>(queries.data()), queries.rows(),
                                    queries.cols());
  std::vector<size_t> ids(static_cast<size_t>(num_queries) * k);
  std::vector<float> dists(static_cast<size_t>(num_queries) * k);
  flann::Matrix<size_t> id_matrix(ids.data(), num_queries, k);
  flann::Matrix<float> dist_matrix(dists.data(), num_queries, k);
  flann::SearchParams params(checks == 0 ? options_.checks : checks);
  params.cores = num_queries > 1 ? 0 : 1;  // 0 = all OpenMP threads
  try {
    impl_->index->knnSearch(query_matrix, id_matrix, dist_matrix, k, params);
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("FLANN: ", e.what()));
  }
  for (int m = 0; m < num_queries; ++m) {
    std::vector<Neighbor>& out = results[m];
    out.reserve(k);
    for (int j = 0; j < k; ++j) {
      const size_t id = id_matrix[m][j];
      // FLANN pads with invalid ids when it found fewer than k points.
      if (id >= static_cast<size_t>(size())) continue;
      out.push_back({static_cast<int>(id), dist_matrix[m][j]});
    }
    std::sort(out.begin(), out.end());
  }
  return results;
}

}  // namespace flatvpr::query
