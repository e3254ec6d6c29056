#include "core/query/hnsw_index.h"

#include <hnswlib/hnswlib.h>

#include <algorithm>
#include <atomic>
#include <exception>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/query/exact_index.h"

namespace flatvpr::query {

absl::Status HnswIndexOptions::Validate() const {
  if (M < 2) return absl::InvalidArgumentError(absl::StrCat("M must be >= 2, got ", M));
  if (ef_construction <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("ef_construction must be positive, got ", ef_construction));
  }
  if (ef_search <= 0) {
    return absl::InvalidArgumentError(absl::StrCat("ef_search must be positive, got ", ef_search));
  }
  if (build_threads <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("build_threads must be positive, got ", build_threads));
  }
  return absl::OkStatus();
}

HnswIndex::HnswIndex(int num_rows, int dim, const HnswIndexOptions& options)
    : num_rows_(num_rows), dim_(dim), options_(options) {}
HnswIndex::HnswIndex(HnswIndex&&) noexcept = default;
HnswIndex& HnswIndex::operator=(HnswIndex&&) noexcept = default;
HnswIndex::~HnswIndex() = default;

absl::StatusOr<HnswIndex> HnswIndex::Build(const DescriptorMatrix& database,
                                           const HnswIndexOptions& options) {
  if (absl::Status s = options.Validate(); !s.ok()) return s;
  if (absl::Status s = internal::CheckDatabase(database); !s.ok()) return s;
  const int num_rows = static_cast<int>(database.rows());
  HnswIndex index(num_rows, static_cast<int>(database.cols()), options);
  // hnswlib reports failures by exceptions; none may cross this boundary.
  try {
    index.space_ = std::make_unique<hnswlib::L2Space>(database.cols());
    index.graph_ = std::make_unique<hnswlib::HierarchicalNSW<float>>(
        index.space_.get(), num_rows, options.M, options.ef_construction, options.seed);
    index.graph_->addPoint(database.row(0).data(), 0);
    if (options.build_threads == 1) {
      for (int i = 1; i < num_rows; ++i) index.graph_->addPoint(database.row(i).data(), i);
    } else {
      std::atomic<bool> failed{false};
      std::string error;
#pragma omp parallel for num_threads(options.build_threads) schedule(dynamic, 64)
      for (int i = 1; i < num_rows; ++i) {
        if (failed.load(std::memory_order_relaxed)) continue;
        try {
          index.graph_->addPoint(database.row(i).data(), i);
        } catch (const std::exception& e) {
#pragma omp critical(flatvpr_hnsw_build_error)
          error = e.what();
          failed.store(true);
        }
      }
      if (failed.load()) return absl::InternalError(absl::StrCat("hnswlib: ", error));
    }
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("hnswlib: ", e.what()));
  }
  return index;
}

std::vector<Neighbor> HnswIndex::SearchUnchecked(const float* query, int k, int ef_search) const {
  k = std::min(k, num_rows_);
  const size_t ef =
      static_cast<size_t>(std::max(ef_search > 0 ? ef_search : options_.ef_search, k));
  const hnswlib::HierarchicalNSW<float>& g = *graph_;
  // Greedy descent through the upper layers (as in hnswlib's searchKnn), but
  // with ef passed to the layer-0 search instead of read from the graph, so
  // concurrent calls with different ef do not race.
  hnswlib::tableint current = g.enterpoint_node_;
  float current_dist = g.fstdistfunc_(query, g.getDataByInternalId(current), g.dist_func_param_);
  for (int level = g.maxlevel_; level > 0; --level) {
    bool changed = true;
    while (changed) {
      changed = false;
      const unsigned int* links = g.get_linklist(current, level);
      const int count = g.getListCount(const_cast<unsigned int*>(links));
      const hnswlib::tableint* neighbours = reinterpret_cast<const hnswlib::tableint*>(links + 1);
      for (int i = 0; i < count; ++i) {
        const float d =
            g.fstdistfunc_(query, g.getDataByInternalId(neighbours[i]), g.dist_func_param_);
        if (d < current_dist) {
          current_dist = d;
          current = neighbours[i];
          changed = true;
        }
      }
    }
  }
  auto top = g.searchBaseLayerST<false, false>(current, query, ef);
  std::vector<Neighbor> result;
  result.reserve(top.size());
  while (!top.empty()) {
    result.push_back({static_cast<int>(g.getExternalLabel(top.top().second)), top.top().first});
    top.pop();
  }
  std::sort(result.begin(), result.end());
  if (static_cast<int>(result.size()) > k) result.resize(k);
  return result;
}

absl::StatusOr<std::vector<Neighbor>> HnswIndex::Search(absl::Span<const float> query, int k,
                                                        int ef_search) const {
  if (absl::Status s = internal::CheckQuery(query, dim_, k); !s.ok()) return s;
  return SearchUnchecked(query.data(), k, ef_search);
}

absl::StatusOr<std::vector<Neighbor>> HnswIndex::Search(const float* query, int k,
                                                        int ef_search) const {
  return Search(absl::MakeConstSpan(query, dim_), k, ef_search);
}

absl::StatusOr<std::vector<std::vector<Neighbor>>> HnswIndex::SearchBatch(
    const DescriptorMatrix& queries, int k, int ef_search) const {
  if (absl::Status s = internal::CheckQueries(queries, dim_, k); !s.ok()) return s;
  const int num_queries = static_cast<int>(queries.rows());
  std::vector<std::vector<Neighbor>> results(num_queries);
#pragma omp parallel for schedule(dynamic, 16)
  for (int m = 0; m < num_queries; ++m) {
    results[m] = SearchUnchecked(queries.row(m).data(), k, ef_search);
  }
  return results;
}

}  // namespace flatvpr::query
