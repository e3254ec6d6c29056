#include "core/query/exact_index.h"

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>

#include "absl/strings/str_cat.h"

namespace flatvpr::query {
namespace {

using ConstRowMap = Eigen::Map<const DescriptorMatrix>;

// Below this many multiply-adds a call runs on one thread: waking an OpenMP
// team costs more than it saves (and much more on a loaded machine).
constexpr int64_t kMinParallelWork = int64_t{1} << 22;

// Keeps the k smallest of `candidates` (by Neighbor::operator<, i.e. by the
// expanded distance), replaces their distances with the directly computed
// sum_j (q_j - x_ij)^2 and sorts them.
std::vector<Neighbor> Finalize(std::vector<Neighbor> candidates, int k, const float* query,
                               const ConstRowMap& database) {
  if (static_cast<int>(candidates.size()) > k) {
    std::nth_element(candidates.begin(), candidates.begin() + (k - 1), candidates.end());
    candidates.resize(k);
  }
  Eigen::Map<const Eigen::RowVectorXf> q(query, database.cols());
  for (Neighbor& n : candidates) {
    n.distance_sq = (database.row(n.id) - q).squaredNorm();
  }
  std::sort(candidates.begin(), candidates.end());
  return candidates;
}

}  // namespace

namespace internal {

absl::Status CheckQuery(absl::Span<const float> query, int dim, int k) {
  if (static_cast<int>(query.size()) != dim) {
    return absl::InvalidArgumentError(
        absl::StrCat("query dimension ", query.size(), " != index dimension ", dim));
  }
  if (k <= 0) return absl::InvalidArgumentError(absl::StrCat("k must be positive, got ", k));
  for (size_t j = 0; j < query.size(); ++j) {
    if (!std::isfinite(query[j])) {
      return absl::InvalidArgumentError(absl::StrCat("query element ", j, " is not finite"));
    }
  }
  return absl::OkStatus();
}

absl::Status CheckQueries(const DescriptorMatrix& queries, int dim, int k) {
  if (queries.cols() != dim) {
    return absl::InvalidArgumentError(
        absl::StrCat("query dimension ", queries.cols(), " != index dimension ", dim));
  }
  if (k <= 0) return absl::InvalidArgumentError(absl::StrCat("k must be positive, got ", k));
  for (Eigen::Index i = 0; i < queries.rows(); ++i) {
    if (!queries.row(i).allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat("query row ", i, " is not finite"));
    }
  }
  return absl::OkStatus();
}

absl::Status CheckDatabase(const DescriptorMatrix& database) {
  if (database.rows() == 0 || database.cols() == 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("database is empty (", database.rows(), " x ", database.cols(), ")"));
  }
  for (Eigen::Index i = 0; i < database.rows(); ++i) {
    if (!database.row(i).allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat("database row ", i, " is not finite"));
    }
  }
  return absl::OkStatus();
}

void PushBounded(const Neighbor& candidate, int k, std::vector<Neighbor>& heap) {
  if (static_cast<int>(heap.size()) < k) {
    heap.push_back(candidate);
    std::push_heap(heap.begin(), heap.end());
  } else if (candidate < heap.front()) {
    std::pop_heap(heap.begin(), heap.end());
    heap.back() = candidate;
    std::push_heap(heap.begin(), heap.end());
  }
}

}  // namespace internal

absl::Status ExactIndexOptions::Validate() const {
  if (block_rows <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("block_rows must be positive, got ", block_rows));
  }
  if (query_block <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("query_block must be positive, got ", query_block));
  }
  if (num_threads < 0) {
    return absl::InvalidArgumentError(absl::StrCat("num_threads must be >= 0, got ", num_threads));
  }
  return absl::OkStatus();
}

ExactIndex::ExactIndex(DescriptorMatrix owned, const float* data, int num_rows, int dim,
                       const ExactIndexOptions& options)
    : owned_(std::move(owned)), data_(data), num_rows_(num_rows), dim_(dim), options_(options) {
  if (owned_.size() > 0) data_ = owned_.data();
  row_norms_sq_ = ConstRowMap(data_, num_rows_, dim_).rowwise().squaredNorm();
}

absl::StatusOr<ExactIndex> ExactIndex::BuildImpl(DescriptorMatrix owned, const float* data,
                                                 int num_rows, int dim,
                                                 const ExactIndexOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  return ExactIndex(std::move(owned), data, num_rows, dim, options);
}

absl::StatusOr<ExactIndex> ExactIndex::Build(DescriptorMatrix database,
                                             const ExactIndexOptions& options) {
  if (absl::Status s = internal::CheckDatabase(database); !s.ok()) return s;
  const int rows = static_cast<int>(database.rows());
  const int cols = static_cast<int>(database.cols());
  return BuildImpl(std::move(database), nullptr, rows, cols, options);
}

absl::StatusOr<ExactIndex> ExactIndex::BuildView(const DescriptorMatrix& database,
                                                 const ExactIndexOptions& options) {
  if (absl::Status s = internal::CheckDatabase(database); !s.ok()) return s;
  return BuildImpl(DescriptorMatrix(), database.data(), static_cast<int>(database.rows()),
                   static_cast<int>(database.cols()), options);
}

int ExactIndex::NumThreads() const {
  return options_.num_threads > 0 ? options_.num_threads : omp_get_max_threads();
}

absl::StatusOr<std::vector<Neighbor>> ExactIndex::Search(absl::Span<const float> query,
                                                         int k) const {
  if (absl::Status s = internal::CheckQuery(query, dim_, k); !s.ok()) return s;
  return SearchUnchecked(query.data(), k);
}

absl::StatusOr<std::vector<Neighbor>> ExactIndex::Search(const float* query, int k) const {
  return Search(absl::MakeConstSpan(query, dim_), k);
}

std::vector<Neighbor> ExactIndex::SearchUnchecked(const float* query, int k) const {
  k = std::min(k, num_rows_);
  const ConstRowMap database(data_, num_rows_, dim_);
  const Eigen::Map<const Eigen::VectorXf> q(query, dim_);
  const float q_norm_sq = q.squaredNorm();
  const int block_rows = options_.block_rows;
  const int num_blocks = (num_rows_ + block_rows - 1) / block_rows;

  std::vector<Neighbor> candidates;
  const bool parallel =
      num_blocks > 1 && static_cast<int64_t>(num_rows_) * dim_ >= kMinParallelWork;
#pragma omp parallel num_threads(NumThreads()) if (parallel)
  {
    std::vector<Neighbor> heap;
    heap.reserve(k);
    Eigen::VectorXf scores(std::min(block_rows, num_rows_));
#pragma omp for schedule(static)
    for (int b = 0; b < num_blocks; ++b) {
      const int begin = b * block_rows;
      const int rows = std::min(block_rows, num_rows_ - begin);
      // GEMV: inner products of the block's rows with the query.
      scores.head(rows).noalias() = database.middleRows(begin, rows) * q;
      for (int i = 0; i < rows; ++i) {
        const float d = row_norms_sq_[begin + i] - 2.f * scores[i] + q_norm_sq;
        if (static_cast<int>(heap.size()) == k && d > heap.front().distance_sq) continue;
        internal::PushBounded({begin + i, d}, k, heap);
      }
    }
#pragma omp critical(flatvpr_exact_index_merge)
    candidates.insert(candidates.end(), heap.begin(), heap.end());
  }
  return Finalize(std::move(candidates), k, query, database);
}

absl::StatusOr<std::vector<std::vector<Neighbor>>> ExactIndex::SearchBatch(
    const DescriptorMatrix& queries, int k) const {
  if (absl::Status s = internal::CheckQueries(queries, dim_, k); !s.ok()) return s;
  k = std::min(k, num_rows_);
  const ConstRowMap database(data_, num_rows_, dim_);
  const int num_queries = static_cast<int>(queries.rows());
  const int block_rows = options_.block_rows;
  const int num_blocks = (num_rows_ + block_rows - 1) / block_rows;
  const int num_threads = NumThreads();
  std::vector<std::vector<Neighbor>> results(num_queries);

  for (int q_begin = 0; q_begin < num_queries; q_begin += options_.query_block) {
    const int q_rows = std::min(options_.query_block, num_queries - q_begin);
    const auto q_block = queries.middleRows(q_begin, q_rows);
    const Eigen::VectorXf q_norms_sq = q_block.rowwise().squaredNorm();
    // candidates[j] gathers query j's per-thread heaps.
    std::vector<std::vector<Neighbor>> candidates(q_rows);

    const bool parallel =
        num_blocks > 1 && static_cast<int64_t>(q_rows) * num_rows_ * dim_ >= kMinParallelWork;
#pragma omp parallel num_threads(num_threads) if (parallel)
    {
      std::vector<std::vector<Neighbor>> heaps(q_rows);
      for (auto& heap : heaps) heap.reserve(k);
      DescriptorMatrix scores(q_rows, std::min(block_rows, num_rows_));
#pragma omp for schedule(static)
      for (int b = 0; b < num_blocks; ++b) {
        const int begin = b * block_rows;
        const int rows = std::min(block_rows, num_rows_ - begin);
        // GEMM tile: scores(j, i) = q_j . x_(begin + i).
        scores.leftCols(rows).noalias() = q_block * database.middleRows(begin, rows).transpose();
        for (int j = 0; j < q_rows; ++j) {
          std::vector<Neighbor>& heap = heaps[j];
          const float* row = scores.row(j).data();
          const float q_norm_sq = q_norms_sq[j];
          for (int i = 0; i < rows; ++i) {
            const float d = row_norms_sq_[begin + i] - 2.f * row[i] + q_norm_sq;
            if (static_cast<int>(heap.size()) == k && d > heap.front().distance_sq) continue;
            internal::PushBounded({begin + i, d}, k, heap);
          }
        }
      }
#pragma omp critical(flatvpr_exact_index_merge)
      for (int j = 0; j < q_rows; ++j) {
        candidates[j].insert(candidates[j].end(), heaps[j].begin(), heaps[j].end());
      }
    }

#pragma omp parallel for num_threads(num_threads) \
    schedule(static) if (static_cast <int64_t>(q_rows) * k * dim_ >= kMinParallelWork)
    for (int j = 0; j < q_rows; ++j) {
      results[q_begin + j] =
          Finalize(std::move(candidates[j]), k, queries.row(q_begin + j).data(), database);
    }
  }
  return results;
}

}  // namespace flatvpr::query
