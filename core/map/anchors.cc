#include "core/map/anchors.h"

#include <algorithm>
#include <cmath>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace flatvpr::map {
namespace {

absl::Status ValidateSpacing(double spacing_m) {
  if (!std::isfinite(spacing_m) || spacing_m <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("anchors: spacing_m must be finite and > 0, got ", spacing_m));
  }
  return absl::OkStatus();
}

absl::Status ValidateArcLengths(const std::vector<double>& arc_length_m) {
  if (arc_length_m.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("anchors: needs at least 2 frames, got ", arc_length_m.size()));
  }
  for (size_t i = 0; i < arc_length_m.size(); ++i) {
    if (!std::isfinite(arc_length_m[i])) {
      return absl::InvalidArgumentError(absl::StrCat("anchors: arc length ", i, " is not finite"));
    }
    if (i > 0 && arc_length_m[i] < arc_length_m[i - 1]) {
      return absl::InvalidArgumentError(absl::StrCat("anchors: arc length decreases at frame ", i));
    }
  }
  if (arc_length_m.back() <= arc_length_m.front()) {
    return absl::InvalidArgumentError("anchors: the route has zero length");
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status AnchorSelectorOptions::Validate() const { return ValidateSpacing(spacing_m); }

absl::StatusOr<std::vector<int>> SelectUniformAnchors(const std::vector<double>& arc_length_m,
                                                      double spacing_m) {
  FLATVPR_RETURN_IF_ERROR(ValidateSpacing(spacing_m));
  FLATVPR_RETURN_IF_ERROR(ValidateArcLengths(arc_length_m));
  const int n = static_cast<int>(arc_length_m.size());
  const double s0 = arc_length_m.front();
  std::vector<int> anchors = {0};
  double next_multiple = 1.0;  // in units of spacing_m
  for (int i = 1; i < n - 1; ++i) {
    const double travelled_m = arc_length_m[i] - s0;
    const double threshold_m = next_multiple * spacing_m;
    if (travelled_m < threshold_m - 1e-9 * std::max(1.0, threshold_m)) continue;
    if (arc_length_m[i] <= arc_length_m[anchors.back()]) continue;
    anchors.push_back(i);
    // A frame past several multiples (a gap in the frames) stands for all of them.
    next_multiple = std::max(next_multiple + 1.0, std::floor(travelled_m / spacing_m) + 1.0);
  }
  if (arc_length_m[n - 1] <= arc_length_m[anchors.back()]) anchors.pop_back();  // never frame 0
  anchors.push_back(n - 1);
  return anchors;
}

absl::StatusOr<AnchorSelection> SelectAnchors(const std::vector<double>& arc_length_m,
                                              const AnchorSelectorOptions& options) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  AnchorSelection selection;
  selection.strategy = options.strategy;
  switch (options.strategy) {
    case AnchorStrategy::kUniform: {
      FLATVPR_ASSIGN_OR_RETURN(selection.frame_indices,
                               SelectUniformAnchors(arc_length_m, options.spacing_m));
      break;
    }
  }
  return selection;
}

}  // namespace flatvpr::map
