#include "core/map/sparse_map.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace flatvpr::map {
namespace {

using ConstVectorMap = Eigen::Map<const Eigen::VectorXf>;
using VectorMap = Eigen::Map<Eigen::VectorXf>;

bool IsFinite(const Pose2& pose) {
  return std::isfinite(pose.x_m) && std::isfinite(pose.y_m) && std::isfinite(pose.theta_rad);
}

}  // namespace

absl::StatusOr<SparseMap> SparseMap::Create(std::vector<Anchor> anchors,
                                            DescriptorMatrix anchor_descriptors, Route polyline) {
  if (static_cast<int64_t>(anchors.size()) != anchor_descriptors.rows()) {
    return absl::InvalidArgumentError(absl::StrCat("sparse map: ", anchors.size(), " anchors but ",
                                                   anchor_descriptors.rows(), " descriptor rows"));
  }
  if (anchors.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("sparse map: needs at least 2 anchors, got ", anchors.size()));
  }
  if (anchor_descriptors.cols() == 0) {
    return absl::InvalidArgumentError("sparse map: descriptor dimension is 0");
  }
  if (!anchor_descriptors.allFinite()) {
    return absl::InvalidArgumentError("sparse map: an anchor descriptor is not finite");
  }
  for (size_t i = 0; i < anchors.size(); ++i) {
    if (!IsFinite(anchors[i].pose) || !std::isfinite(anchors[i].arc_length_m)) {
      return absl::InvalidArgumentError(absl::StrCat("sparse map: anchor ", i, " is not finite"));
    }
    if (i > 0 && anchors[i].arc_length_m <= anchors[i - 1].arc_length_m) {
      return absl::InvalidArgumentError(
          absl::StrCat("sparse map: anchor arc lengths must be strictly increasing; anchor ", i,
                       " has ", anchors[i].arc_length_m, " after ", anchors[i - 1].arc_length_m));
    }
  }
  return SparseMap(std::move(anchors), std::move(anchor_descriptors), std::move(polyline));
}

SparseMap::SparseMap(std::vector<Anchor> anchors, DescriptorMatrix anchor_descriptors,
                     Route polyline)
    : anchors_(std::move(anchors)),
      anchor_descriptors_(std::move(anchor_descriptors)),
      polyline_(std::move(polyline)) {
  anchor_arc_length_m_.reserve(anchors_.size());
  for (const Anchor& anchor : anchors_) anchor_arc_length_m_.push_back(anchor.arc_length_m);
  const int num_segments = static_cast<int>(anchors_.size()) - 1;
  segment_delta_ =
      anchor_descriptors_.bottomRows(num_segments) - anchor_descriptors_.topRows(num_segments);
  segment_delta_sq_norm_.resize(num_segments);
  for (int a = 0; a < num_segments; ++a) {
    segment_delta_sq_norm_[a] = segment_delta_.row(a).squaredNorm();
  }
}

SegmentCoordinate SparseMap::SegmentAt(double s_m) const {
  s_m = std::clamp(s_m, start_arc_length_m(), end_arc_length_m());
  const auto upper =
      std::upper_bound(anchor_arc_length_m_.begin(), anchor_arc_length_m_.end(), s_m);
  const int segment =
      std::clamp(static_cast<int>(upper - anchor_arc_length_m_.begin()) - 1, 0, num_segments() - 1);
  const double s_a = anchor_arc_length_m_[segment];
  const double s_b = anchor_arc_length_m_[segment + 1];
  return {segment, std::clamp((s_m - s_a) / (s_b - s_a), 0.0, 1.0)};
}

void SparseMap::InterpolateInto(const SegmentCoordinate& coordinate, float* out) const {
  const int dim = descriptor_dim();
  const float t = static_cast<float>(coordinate.t);
  const ConstVectorMap z_a(anchor_descriptors_.row(coordinate.segment).data(), dim);
  const ConstVectorMap z_b(anchor_descriptors_.row(coordinate.segment + 1).data(), dim);
  // (1 − t)·z_A + t·z_B rather than z_A + t·d: exact at both ends.
  VectorMap(out, dim) = (1.0f - t) * z_a + t * z_b;
}

Descriptor SparseMap::InterpolateAt(double s_m) const {
  Descriptor z(descriptor_dim());
  InterpolateInto(SegmentAt(s_m), z.data());
  return z;
}

DescriptorMatrix SparseMap::ReconstructAt(const std::vector<double>& s_m) const {
  DescriptorMatrix out(static_cast<Eigen::Index>(s_m.size()), descriptor_dim());
  // Sorted inputs walk the segments in order; a binary search only when s
  // leaves the current segment. Rows of one segment share z_A, z_B.
  int segment = 0;
  for (size_t i = 0; i < s_m.size(); ++i) {
    const double s = std::clamp(s_m[i], start_arc_length_m(), end_arc_length_m());
    SegmentCoordinate coordinate;
    const bool inside = s >= anchor_arc_length_m_[segment] &&
                        (s < anchor_arc_length_m_[segment + 1] || segment == num_segments() - 1);
    if (inside) {
      const double s_a = anchor_arc_length_m_[segment];
      const double s_b = anchor_arc_length_m_[segment + 1];
      coordinate = {segment, std::clamp((s - s_a) / (s_b - s_a), 0.0, 1.0)};
    } else {
      coordinate = SegmentAt(s);
      segment = coordinate.segment;
    }
    InterpolateInto(coordinate, out.row(static_cast<Eigen::Index>(i)).data());
  }
  return out;
}

absl::StatusOr<DescriptorMatrix> SparseMap::ReconstructEvery(double step_m,
                                                             std::vector<double>* s_out) const {
  if (!std::isfinite(step_m) || step_m <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("reconstruct: step_m must be finite and > 0, got ", step_m));
  }
  const double length_m = end_arc_length_m() - start_arc_length_m();
  const double num_samples = std::floor(length_m / step_m + 1e-9) + 1.0;
  if (num_samples * descriptor_dim() > static_cast<double>(int64_t{1} << 31)) {
    return absl::ResourceExhaustedError(absl::StrCat("reconstruct: ", num_samples,
                                                     " samples of dimension ", descriptor_dim(),
                                                     " exceed the limit"));
  }
  std::vector<double> s_m(static_cast<size_t>(num_samples));
  for (size_t k = 0; k < s_m.size(); ++k) {
    s_m[k] = std::min(start_arc_length_m() + static_cast<double>(k) * step_m, end_arc_length_m());
  }
  DescriptorMatrix out = ReconstructAt(s_m);
  if (s_out != nullptr) *s_out = std::move(s_m);
  return out;
}

SegmentPoint SparseMap::NearestOnSegment(int segment, const float* q) const {
  const int dim = descriptor_dim();
  const ConstVectorMap query(q, dim);
  const ConstVectorMap z_a(anchor_descriptors_.row(segment).data(), dim);
  const ConstVectorMap delta(segment_delta_.row(segment).data(), dim);
  const float delta_sq_norm = segment_delta_sq_norm_[segment];
  float t = 0.0f;
  if (delta_sq_norm > 0.0f) {
    t = std::clamp((query - z_a).dot(delta) / delta_sq_norm, 0.0f, 1.0f);
  }
  SegmentPoint point;
  point.segment = segment;
  point.t = t;
  // The residual itself rather than ‖q − z_A‖² − 2t·a + t²‖d‖², which cancels
  // badly in float when q lies close to the segment.
  point.squared_distance = (query - z_a - t * delta).squaredNorm();
  const double s_a = anchor_arc_length_m_[segment];
  point.arc_length_m = s_a + point.t * (anchor_arc_length_m_[segment + 1] - s_a);
  return point;
}

int64_t SparseMap::StorageBytes() const {
  constexpr int64_t kPoseBytes = 3 * sizeof(double);
  constexpr int64_t kArcLengthBytes = sizeof(double);
  constexpr int64_t kFrameIndexBytes = sizeof(int32_t);
  const int64_t anchor_bytes = static_cast<int64_t>(descriptor_dim()) * sizeof(float) +
                               kFrameIndexBytes + kPoseBytes + kArcLengthBytes;
  const int64_t vertex_bytes = kPoseBytes + kArcLengthBytes;
  return num_anchors() * anchor_bytes + polyline_.num_vertices() * vertex_bytes;
}

int64_t SparseMap::DenseStorageBytes(int64_t num_frames, int descriptor_dim) {
  constexpr int64_t kPoseBytes = 3 * sizeof(double);
  return num_frames * (static_cast<int64_t>(descriptor_dim) * sizeof(float) + kPoseBytes);
}

absl::StatusOr<SparseMap> BuildSparseMap(const std::vector<Pose2>& poses,
                                         const DescriptorMatrix& descriptors,
                                         const std::vector<int>& anchor_frame_indices,
                                         double polyline_tolerance_m) {
  if (static_cast<int64_t>(poses.size()) != descriptors.rows()) {
    return absl::InvalidArgumentError(absl::StrCat("build map: ", poses.size(), " poses but ",
                                                   descriptors.rows(), " descriptor rows"));
  }
  const int num_frames = static_cast<int>(poses.size());
  for (size_t i = 0; i < anchor_frame_indices.size(); ++i) {
    const int frame = anchor_frame_indices[i];
    if (frame < 0 || frame >= num_frames) {
      return absl::InvalidArgumentError(
          absl::StrCat("build map: anchor frame ", frame, " outside [0, ", num_frames, ")"));
    }
    if (i > 0 && frame <= anchor_frame_indices[i - 1]) {
      return absl::InvalidArgumentError(
          absl::StrCat("build map: anchor frames must be strictly increasing at position ", i));
    }
  }
  FLATVPR_ASSIGN_OR_RETURN(Route route, Route::Create(poses));
  FLATVPR_ASSIGN_OR_RETURN(Route polyline, route.SimplifiedPolyline(polyline_tolerance_m));
  std::vector<Anchor> anchors;
  anchors.reserve(anchor_frame_indices.size());
  DescriptorMatrix anchor_descriptors(static_cast<Eigen::Index>(anchor_frame_indices.size()),
                                      descriptors.cols());
  for (size_t i = 0; i < anchor_frame_indices.size(); ++i) {
    const int frame = anchor_frame_indices[i];
    anchors.push_back({frame, poses[frame], route.arc_lengths_m()[frame]});
    anchor_descriptors.row(static_cast<Eigen::Index>(i)) = descriptors.row(frame);
  }
  return SparseMap::Create(std::move(anchors), std::move(anchor_descriptors), std::move(polyline));
}

}  // namespace flatvpr::map
