// Anchor selection: which frames of a session a sparse map keeps (DESIGN.md §3,
// the E-step). Only the uniform criterion exists so far:
//
//   anchors = {0, n − 1} ∪ { min{ i : s_i − s_0 ≥ k·Δ } : k = 1, 2, … }
//
// i.e. one anchor at the first frame at or after each multiple of the spacing
// Δ along the arc length, plus the first and last frames. The residual,
// curvature and robustness criteria of the EM loop will add strategies to
// AnchorStrategy and fields to AnchorSelection.
#ifndef FLATVPR_CORE_MAP_ANCHORS_H_
#define FLATVPR_CORE_MAP_ANCHORS_H_

#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace flatvpr::map {

enum class AnchorStrategy {
  kUniform,  // one anchor every `spacing_m` metres of arc length
};

struct AnchorSelectorOptions {
  AnchorStrategy strategy = AnchorStrategy::kUniform;
  // kUniform: arc length between anchors, metres (paper: 100 m).
  double spacing_m = 100.0;

  // InvalidArgument when spacing_m is not finite and > 0.
  absl::Status Validate() const;
};

// The outcome of one selection: anchor frame indices, sorted and unique.
struct [[nodiscard]] AnchorSelection {
  std::vector<int> frame_indices;
  AnchorStrategy strategy = AnchorStrategy::kUniform;
};

// The uniform anchors of a session with per-frame arc lengths `arc_length_m`
// (see the header comment). Sorted, unique, first and last frame included, and
// strictly increasing in arc length: among frames sharing an arc length (a
// stationary robot) at most one is chosen, and the last frame replaces an
// anchor it ties with. A frame counts as reaching a multiple k·Δ when it is
// within 1e-9·max(1, k·Δ) metres below it, so rounding in accumulated arc
// lengths does not push an anchor one frame later.
// InvalidArgument when spacing_m is not finite and > 0, there are fewer than
// 2 frames, an arc length is not finite or decreases, or the route has zero
// length.
absl::StatusOr<std::vector<int>> SelectUniformAnchors(const std::vector<double>& arc_length_m,
                                                      double spacing_m);

// Dispatches on options.strategy. Errors as SelectUniformAnchors and
// AnchorSelectorOptions::Validate.
absl::StatusOr<AnchorSelection> SelectAnchors(const std::vector<double>& arc_length_m,
                                              const AnchorSelectorOptions& options);

}  // namespace flatvpr::map

#endif  // FLATVPR_CORE_MAP_ANCHORS_H_
