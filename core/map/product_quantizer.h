// Product quantization (Jégou, Douze & Schmid, "Product Quantization for
// Nearest Neighbor Search", TPAMI 2011): a D-dimensional vector is cut into
// M sub-vectors of D/M values, and each is replaced by the index (one byte)
// of its nearest centroid among K ≤ 256 learned by k-means on that subspace:
//
//   code(x) = (argmin_k ‖x_m − c_{m,k}‖²)_{m = 1..M},   x̂ = (c_{1,code_1}, …, c_{M,code_M}).
//
// A coded map stores M bytes per vector (coded_map.h); the codebooks are
// trained once, on the training session, and shared like the adapter.
//
// Training: Lloyd's k-means per subspace, initialised from K distinct
// training rows drawn with a seeded std::mt19937_64, an empty cluster
// re-seeded by splitting the largest one (a copy of its centroid nudged by
// ±1e-4 relative, the two halves separating in the next iteration).
//
// Thread-safety: an immutable value after Train / FromCentroids; const
// methods are safe to call concurrently.
#ifndef FLATVPR_CORE_MAP_PRODUCT_QUANTIZER_H_
#define FLATVPR_CORE_MAP_PRODUCT_QUANTIZER_H_

#include <cstdint>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "core/common/types.h"

namespace flatvpr::map {

struct ProductQuantizerOptions {
  int num_subspaces = 16;   // M: code bytes per vector; must divide D
  int num_centroids = 256;  // K per subspace, 2..256 (lowered to the training rows)
  int iterations = 25;      // Lloyd iterations (≥ 1)
  // Training rows beyond this are subsampled (k-means cost is linear in them).
  int max_training_rows = 65536;
  uint64_t seed = 1;

  // InvalidArgument naming the first field out of range (M must divide `dim`).
  absl::Status Validate(int dim) const;
};

class ProductQuantizer {
 public:
  // Learns the codebooks from the rows of `data` (at least 2, finite).
  static absl::StatusOr<ProductQuantizer> Train(const DescriptorMatrix& data,
                                                const ProductQuantizerOptions& options);
  // Codebooks given as M blocks of K × D/M values, subspace-major (what
  // centroid_values() returns). InvalidArgument for inconsistent sizes or a
  // non-finite value.
  static absl::StatusOr<ProductQuantizer> FromCentroids(int dim, int num_subspaces,
                                                        int num_centroids,
                                                        std::vector<float> centroid_values);

  int dim() const { return dim_; }
  int num_subspaces() const { return num_subspaces_; }
  int num_centroids() const { return num_centroids_; }
  int subspace_dim() const { return dim_ / num_subspaces_; }
  // Bytes of one code (= M).
  int code_bytes() const { return num_subspaces_; }
  const std::vector<float>& centroid_values() const { return centroids_; }

  // Row-major codes, rows × M bytes. InvalidArgument for a wrong width.
  absl::StatusOr<std::vector<uint8_t>> Encode(const DescriptorMatrix& rows) const;
  // The reconstructions x̂ of `codes` (a multiple of M bytes). InvalidArgument
  // for a ragged length or a code ≥ K.
  absl::StatusOr<DescriptorMatrix> Decode(absl::Span<const uint8_t> codes) const;

 private:
  ProductQuantizer(int dim, int num_subspaces, int num_centroids, std::vector<float> centroids)
      : dim_(dim),
        num_subspaces_(num_subspaces),
        num_centroids_(num_centroids),
        centroids_(std::move(centroids)) {}

  const float* Centroid(int subspace, int k) const {
    return centroids_.data() +
           (static_cast<size_t>(subspace) * num_centroids_ + k) * static_cast<size_t>(subspace_dim());
  }

  int dim_ = 0;
  int num_subspaces_ = 0;
  int num_centroids_ = 0;
  std::vector<float> centroids_;  // M × K × D/M
};

}  // namespace flatvpr::map

#endif  // FLATVPR_CORE_MAP_PRODUCT_QUANTIZER_H_
