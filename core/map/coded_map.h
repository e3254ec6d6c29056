// Coded knots (issue 14): a map between sparse and dense. Besides its route
// polyline and (optionally) a coarse sparse map, a coded map keeps a knot
// every `spacing_m` of arc length whose value is stored as one product-
// quantizer code (product_quantizer.h, M bytes) of its residual against the
// coarse interpolation — the interpolation plays the coarse quantizer's role,
// as the coarse centroid does in IVFADC (Jégou et al. 2011):
//
//   s_k = s_start + k·Δ  (k = 0 … n − 2),  s_{n−1} = s_end
//   g_k = ẑ_coarse(s_k) + PQ⁻¹(code_k)        (ẑ_coarse ≡ 0 without a coarse map)
//
// and the map's descriptor between knots is the linear interpolation of the
// g_k, as between anchors: the decoded map is a SparseMap whose anchors are
// the knots, so every search mode (dense, segment, anchors) runs on it
// unchanged, and segment mode costs O(knots), not O(frames).
//
// The knot values a map codes are least-squares fits to the source frames
// (FitKnotValues), so a knot averages the frames around it.
//
// Thread-safety: pure functions and plain values.
#ifndef FLATVPR_CORE_MAP_CODED_MAP_H_
#define FLATVPR_CORE_MAP_CODED_MAP_H_

#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/map/product_quantizer.h"
#include "core/map/route.h"
#include "core/map/sparse_map.h"

namespace flatvpr::map {

// s_k = start + k·spacing while < end − spacing/2, then end: at least 2
// knots, every interval in [spacing/2, 1.5·spacing). InvalidArgument when
// spacing is not > 0 or end ≤ start.
absl::StatusOr<std::vector<double>> KnotArcLengths(double start_m, double end_m,
                                                   double spacing_m);

struct CodedKnots {
  double spacing_m = 0.0;
  std::vector<uint8_t> codes;  // one code of code_bytes per knot, knot after knot
};

// The knot values of a session's frames at `knots_m` (FitKnotValues) minus
// the coarse interpolation there (`coarse` may be null): what EncodeKnots
// codes, and what a residual codebook is trained on.
absl::StatusOr<DescriptorMatrix> KnotResiduals(const DescriptorMatrix& frames,
                                               const std::vector<double>& frame_arc_length_m,
                                               const std::vector<double>& knots_m,
                                               const SparseMap* coarse);

// Codes `residuals` (one row per knot of KnotArcLengths over the polyline
// with `spacing_m`) with `pq`. InvalidArgument for mismatched sizes.
absl::StatusOr<CodedKnots> EncodeKnots(const DescriptorMatrix& residuals, double spacing_m,
                                       const ProductQuantizer& pq);

// The decoded map: anchors at the knots (poses on `polyline`, frame index
// −1) with values g_k. `coarse` (may be null) must be the one the codes were
// made against. InvalidArgument when the codes do not match the knots, the
// quantizer or the coarse map's dimension.
absl::StatusOr<SparseMap> DecodeKnots(const Route& polyline, const SparseMap* coarse,
                                      const CodedKnots& knots, const ProductQuantizer& pq);

// One session a knot codebook learns from: its (adapted) frames, their arc
// lengths, and the coarse map its residuals are taken against (may be null).
struct KnotTrainingSession {
  const DescriptorMatrix* frames = nullptr;
  const std::vector<double>* frame_arc_length_m = nullptr;
  const SparseMap* coarse = nullptr;
};

// Learns the codebook of knots every `spacing_m` from the sessions' knot
// residuals (KnotResiduals) at P = clamp(round(spacing_m), 1, 8) phases of
// the knot grid (offsets spacing_m·p/P: more rows of the same distribution).
// InvalidArgument for no session, mismatched sizes, or as
// ProductQuantizer::Train.
absl::StatusOr<ProductQuantizer> TrainKnotCodebook(const std::vector<KnotTrainingSession>& sessions,
                                                   double spacing_m,
                                                   const ProductQuantizerOptions& options);

// Bytes the knots add to a stored map: the codes plus the spacing (float64).
int64_t CodedKnotsBytes(const CodedKnots& knots);

}  // namespace flatvpr::map

#endif  // FLATVPR_CORE_MAP_CODED_MAP_H_
