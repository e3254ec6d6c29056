// Exact k-nearest-neighbour search over float32 descriptors (squared L2).
//
// ExactIndex keeps an N x D row-major database (owned, or a view of the
// caller's matrix) with its precomputed row norms and answers top-k queries by
// brute force, using the expansion
//
//   ||q - x_i||^2 = ||x_i||^2 - 2 q.x_i + ||q||^2
//
// so that the inner products come from one matrix-vector product per block
// of database rows (single query, GEMV) or one matrix-matrix product per
// (query block x database block) tile (batch, GEMM), as Faiss's IndexFlatL2
// does. Each block feeds a bounded max-heap per query; the per-thread heaps
// are merged at the end. The selected neighbours' distances are then
// recomputed directly as sum_j (q_j - x_ij)^2, so the reported distance_sq is
// free of the cancellation error of the expansion and the same in Search and
// SearchBatch. (Which rows are selected can differ between the two only where
// candidates tie at rank k within the float rounding of the expansion.)
//
// Determinism: block boundaries are fixed by the options, and the merge keeps
// the k smallest (expanded distance, id) pairs, a set that does not depend on
// how blocks were spread over threads; results are reproducible run to run
// for given options.
//
// Thread-safety: an ExactIndex is immutable after Build; Search and
// SearchBatch may be called concurrently. A call uses options.num_threads
// OpenMP threads (parallel over database blocks) once its work, rows x dim
// (x queries), reaches 2^22 multiply-adds; smaller calls run on the caller's
// thread.
#ifndef FLATVPR_CORE_QUERY_EXACT_INDEX_H_
#define FLATVPR_CORE_QUERY_EXACT_INDEX_H_

#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "core/common/types.h"
#include "core/query/neighbor.h"

namespace flatvpr::query {

struct ExactIndexOptions {
  // Database rows per GEMV/GEMM block: bounds the scratch memory of a batch
  // to query_block x block_rows floats per thread.
  int block_rows = 2048;
  // Queries per GEMM tile in SearchBatch.
  int query_block = 256;
  // OpenMP threads per call; 0 = the OpenMP default (omp_get_max_threads()).
  int num_threads = 0;

  absl::Status Validate() const;
};

class ExactIndex {
 public:
  // Owns `database` (N x D, N >= 1, D >= 1, all entries finite; move it in
  // to avoid a copy). InvalidArgument for an empty or non-finite
  // database or invalid options.
  static absl::StatusOr<ExactIndex> Build(DescriptorMatrix database,
                                          const ExactIndexOptions& options = {});

  // Like Build, but views `database` without copying: the caller keeps it
  // alive and unchanged for the lifetime of the index.
  static absl::StatusOr<ExactIndex> BuildView(const DescriptorMatrix& database,
                                              const ExactIndexOptions& options = {});

  ExactIndex(ExactIndex&&) = default;
  ExactIndex& operator=(ExactIndex&&) = default;
  ExactIndex(const ExactIndex&) = delete;
  ExactIndex& operator=(const ExactIndex&) = delete;

  int size() const { return num_rows_; }
  int dim() const { return dim_; }
  const ExactIndexOptions& options() const { return options_; }

  // The min(k, size()) nearest database rows to `query`, ascending by
  // (distance_sq, id). InvalidArgument when query.size() != dim(), k <= 0 or
  // the query holds a NaN or infinity.
  absl::StatusOr<std::vector<Neighbor>> Search(absl::Span<const float> query, int k) const;
  // Same, for a query of dim() floats starting at `query` (not checked).
  absl::StatusOr<std::vector<Neighbor>> Search(const float* query, int k) const;

  // Search for every row of `queries` (M x D); result[m] belongs to row m.
  // InvalidArgument when queries.cols() != dim(), k <= 0 or a query holds a
  // NaN or infinity (the message names the row).
  absl::StatusOr<std::vector<std::vector<Neighbor>>> SearchBatch(const DescriptorMatrix& queries,
                                                                 int k) const;

 private:
  ExactIndex(DescriptorMatrix owned, const float* data, int num_rows, int dim,
             const ExactIndexOptions& options);
  static absl::StatusOr<ExactIndex> BuildImpl(DescriptorMatrix owned, const float* data,
                                              int num_rows, int dim,
                                              const ExactIndexOptions& options);

  int NumThreads() const;
  // Search after the argument checks: GEMV per block, bounded heaps, merge.
  std::vector<Neighbor> SearchUnchecked(const float* query, int k) const;

  DescriptorMatrix owned_;       // empty for a view; its heap buffer is stable under moves
  const float* data_ = nullptr;  // N x D row-major: owned_.data() or the caller's matrix
  int num_rows_ = 0;
  int dim_ = 0;
  Eigen::VectorXf row_norms_sq_;  // ||x_i||^2
  ExactIndexOptions options_;
};

namespace internal {

// Shared argument checks of the descriptor indexes (exact, HNSW, FLANN):
// OK, or InvalidArgument naming the problem.
absl::Status CheckQuery(absl::Span<const float> query, int dim, int k);
absl::Status CheckQueries(const DescriptorMatrix& queries, int dim, int k);
absl::Status CheckDatabase(const DescriptorMatrix& database);

// Pushes `candidate` into the bounded max-heap `heap` (ordered by
// Neighbor::operator<) holding at most `k` elements.
void PushBounded(const Neighbor& candidate, int k, std::vector<Neighbor>& heap);

}  // namespace internal
}  // namespace flatvpr::query

#endif  // FLATVPR_CORE_QUERY_EXACT_INDEX_H_
