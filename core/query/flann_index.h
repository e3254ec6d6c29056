// Approximate k-nearest-neighbour search over float32 descriptors with FLANN
// (Muja & Lowe, "Scalable Nearest Neighbor Algorithms for High Dimensional
// Data", TPAMI 2014): a forest of randomised kd-trees or a hierarchical
// k-means tree, searched with a budget of `checks` leaf visits. Kept for
// comparison with HnswIndex (DESIGN.md section 4: HNSW measured far better on
// route descriptors).
//
// Distances are FLANN's L2<float>, the squared L2 distance
// sum_j (q_j - x_ij)^2, as in every index of this module.
//
// Ownership: the index keeps its own copy of the database (FLANN indexes
// point into it). Thread-safety: immutable after Build; searches may run
// concurrently. Build seeds the C library's global RNG (FLANN draws its
// random split dimensions and k-means centres from rand()), so do not build
// two FlannIndexes concurrently if reproducibility matters.
#ifndef FLATVPR_CORE_QUERY_FLANN_INDEX_H_
#define FLATVPR_CORE_QUERY_FLANN_INDEX_H_

#include <cstdint>
#include <memory>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "core/common/types.h"
#include "core/query/neighbor.h"

namespace flatvpr::query {

struct FlannIndexOptions {
  enum class Algorithm {
    kKdTreeForest,  // randomised kd-trees (FLANN KDTreeIndex)
    kKMeansTree,    // hierarchical k-means tree (FLANN KMeansIndex)
  };
  Algorithm algorithm = Algorithm::kKdTreeForest;
  // kd-tree forest: number of randomised trees.
  int trees = 4;
  // k-means tree: branching factor and Lloyd iterations per node
  // (-1 = iterate until convergence).
  int branching = 32;
  int kmeans_iterations = 11;
  // Default leaf-visit budget per query (-1 = unlimited: exact for kd-trees);
  // can be overridden per call.
  int checks = 128;
  // Seed for FLANN's random choices at build time.
  uint32_t seed = 1;

  absl::Status Validate() const;
};

class FlannIndex {
 public:
  // Builds the index over a copy of `database` (N x D, N >= 1, finite).
  // InvalidArgument for an empty or non-finite database or invalid options;
  // Internal if FLANN fails.
  static absl::StatusOr<FlannIndex> Build(const DescriptorMatrix& database,
                                          const FlannIndexOptions& options = {});

  FlannIndex(FlannIndex&&) noexcept;
  FlannIndex& operator=(FlannIndex&&) noexcept;
  ~FlannIndex();

  int size() const;
  int dim() const;
  const FlannIndexOptions& options() const { return options_; }

  // The (approximately) min(k, size()) nearest rows to `query`, ascending by
  // (distance_sq, id). `checks` == 0 means options().checks; -1 = unlimited.
  // InvalidArgument when query.size() != dim(), k <= 0, checks < -1 or the
  // query holds a NaN or infinity.
  absl::StatusOr<std::vector<Neighbor>> Search(absl::Span<const float> query, int k,
                                               int checks = 0) const;
  // Same, for a query of dim() floats starting at `query` (not checked).
  absl::StatusOr<std::vector<Neighbor>> Search(const float* query, int k, int checks = 0) const;

  // Search for every row of `queries` (M x D); result[m] belongs to row m.
  absl::StatusOr<std::vector<std::vector<Neighbor>>> SearchBatch(const DescriptorMatrix& queries,
                                                                 int k, int checks = 0) const;

 private:
  struct Impl;
  explicit FlannIndex(std::unique_ptr<Impl> impl, const FlannIndexOptions& options);

  std::unique_ptr<Impl> impl_;
  FlannIndexOptions options_;
};

}  // namespace flatvpr::query

#endif  // FLATVPR_CORE_QUERY_FLANN_INDEX_H_
