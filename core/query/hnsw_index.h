// Approximate k-nearest-neighbour search over float32 descriptors with an
// HNSW graph (hnswlib's HierarchicalNSW<float> on L2Space).
//
// Malkov & Yashunin, "Efficient and robust approximate nearest neighbor search
// using Hierarchical Navigable Small World graphs", TPAMI 2018: a greedy
// descent through the upper layers followed by a best-first search of width
// ef on layer 0. hnswlib's L2Space returns the squared L2 distance
// sum_j (q_j - x_ij)^2 (no square root), which is what Neighbor::distance_sq
// holds; distances are exact for the neighbours returned, only the set is
// approximate.
//
// Ownership: the index stores its own copy of the vectors inside the graph.
// Thread-safety: immutable after Build; Search and SearchBatch may be called
// concurrently (ef is passed per call, never stored in the graph).
// Determinism: with build_threads == 1 the graph, and therefore every result,
// is a function of (database, options). With build_threads > 1 points are
// inserted concurrently and the graph (hence approximate results) may vary
// from run to run.
#ifndef FLATVPR_CORE_QUERY_HNSW_INDEX_H_
#define FLATVPR_CORE_QUERY_HNSW_INDEX_H_

#include <cstdint>
#include <memory>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "core/common/types.h"
#include "core/query/neighbor.h"

namespace hnswlib {
template <typename dist_t>
class HierarchicalNSW;
class L2Space;
}  // namespace hnswlib

namespace flatvpr::query {

struct HnswIndexOptions {
  // Graph degree: links per node on the upper layers (2 M on layer 0).
  int M = 16;
  // Candidate-list width while inserting; larger = better graph, slower build.
  int ef_construction = 200;
  // Default candidate-list width while searching (raised to k when smaller);
  // can be overridden per call.
  int ef_search = 64;
  // Seed of the level generator.
  uint64_t seed = 100;
  // Threads for Build; 1 keeps the graph deterministic (see class comment).
  int build_threads = 1;

  absl::Status Validate() const;
};

class HnswIndex {
 public:
  // Builds the graph over the rows of `database` (N x D, N >= 1, finite).
  // InvalidArgument for an empty or non-finite database or invalid options;
  // Internal if hnswlib fails (e.g. out of memory).
  static absl::StatusOr<HnswIndex> Build(const DescriptorMatrix& database,
                                         const HnswIndexOptions& options = {});

  HnswIndex(HnswIndex&&) noexcept;
  HnswIndex& operator=(HnswIndex&&) noexcept;
  ~HnswIndex();

  int size() const { return num_rows_; }
  int dim() const { return dim_; }
  const HnswIndexOptions& options() const { return options_; }

  // The (approximately) min(k, size()) nearest rows to `query`, ascending by
  // (distance_sq, id). `ef_search` <= 0 means options().ef_search. May return
  // fewer than min(k, size()) only if the graph is disconnected.
  // InvalidArgument when query.size() != dim(), k <= 0 or the query holds a
  // NaN or infinity.
  absl::StatusOr<std::vector<Neighbor>> Search(absl::Span<const float> query, int k,
                                               int ef_search = 0) const;
  // Same, for a query of dim() floats starting at `query` (not checked).
  absl::StatusOr<std::vector<Neighbor>> Search(const float* query, int k, int ef_search = 0) const;

  // Search for every row of `queries` (M x D), parallel over queries with
  // OpenMP; result[m] belongs to row m.
  absl::StatusOr<std::vector<std::vector<Neighbor>>> SearchBatch(const DescriptorMatrix& queries,
                                                                 int k, int ef_search = 0) const;

 private:
  HnswIndex(int num_rows, int dim, const HnswIndexOptions& options);

  // Unchecked search: greedy descent to layer 0, then a width-ef search.
  std::vector<Neighbor> SearchUnchecked(const float* query, int k, int ef_search) const;

  int num_rows_ = 0;
  int dim_ = 0;
  HnswIndexOptions options_;
  std::unique_ptr<hnswlib::L2Space> space_;  // must outlive graph_
  std::unique_ptr<hnswlib::HierarchicalNSW<float>> graph_;
};

}  // namespace flatvpr::query

#endif  // FLATVPR_CORE_QUERY_HNSW_INDEX_H_
