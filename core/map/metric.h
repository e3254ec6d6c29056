// How a map ranks places: by the squared L2 distance between descriptors, or
// by their cosine similarity (DESIGN.md §4). Foundation-model descriptors are
// L2-normalised and ranked by cosine in visual place recognition; a
// pseudo-descriptor interpolated between two unit anchors is shorter than
// both, so squared L2 on unnormalised pseudo-descriptors prefers segment
// middles. A cosine map renormalises its pseudo-descriptors and its queries.
// The metric is stored with the map (map_codec.h, format version 3).
//
// Thread-safety: pure functions.
#ifndef FLATVPR_CORE_MAP_METRIC_H_
#define FLATVPR_CORE_MAP_METRIC_H_

#include <cmath>
#include <cstdint>

#include "core/common/types.h"

namespace flatvpr::map {

enum class Metric : uint8_t {
  kL2 = 0,      // squared L2 distance (what maps of format versions 1 and 2 use)
  kCosine = 1,  // cosine similarity (ranked as the squared L2 distance of unit vectors)
};

inline const char* MetricName(Metric metric) {
  return metric == Metric::kCosine ? "cosine" : "l2";
}

// True when every row of `descriptors` has unit L2 norm within `tolerance`
// (what a model that L2-normalises its descriptors produces): the signal for
// choosing kCosine by default.
inline bool RowsAreUnitNorm(const DescriptorMatrix& descriptors, double tolerance = 1e-3) {
  if (descriptors.rows() == 0) return false;
  for (Eigen::Index i = 0; i < descriptors.rows(); ++i) {
    const double norm = descriptors.row(i).cast<double>().norm();
    if (!(std::abs(norm - 1.0) <= tolerance)) return false;
  }
  return true;
}

// `descriptors` with each row scaled to unit norm (a zero row stays zero).
inline DescriptorMatrix NormalizedRows(const DescriptorMatrix& descriptors) {
  DescriptorMatrix out = descriptors;
  for (Eigen::Index i = 0; i < out.rows(); ++i) {
    const float norm = out.row(i).norm();
    if (norm > 0.0f) out.row(i) /= norm;
  }
  return out;
}

}  // namespace flatvpr::map

#endif  // FLATVPR_CORE_MAP_METRIC_H_
