// A sparse FlatVPR map: anchors with rectified descriptors, reconstructed in
// between by linear interpolation along the arc length (paper §3, DESIGN.md §1, §4):
//
//   ẑ(s) = (1 − t)·z_A + t·z_B,   t = (s − s_A) / (s_B − s_A)
//
// with A, B the consecutive anchors bracketing s (s clamped to [s_first, s_last]).
//
// Segment mode (DESIGN.md §4, beyond the paper): the point of segment (A, B)
// nearest to a query q has the closed form
//
//   t* = clamp(((q − z_A)·d) / ‖d‖², 0, 1),   d = z_B − z_A   (t* = 0 when d = 0)
//
// Storage accounting (StorageBytes, DenseStorageBytes), what a stored map keeps:
//   anchor:           D·4 (float32 descriptor) + 4 (int32 frame index)
//                     + 3·8 (float64 pose x, y, θ) + 8 (float64 arc length) = 4D + 36 bytes
//   polyline vertex:  3·8 (float64 pose x, y, θ) + 8 (float64 arc length) = 32 bytes
//   dense frame:      D·4 (float32 descriptor) + 3·8 (float64 pose) = 4D + 24 bytes
// The adapter, build parameters and provenance are not counted here (the
// adapter is shared between maps and reported separately, DESIGN.md §4).
//
// SparseMap is an immutable value; const methods are safe to call concurrently.
#ifndef FLATVPR_CORE_MAP_SPARSE_MAP_H_
#define FLATVPR_CORE_MAP_SPARSE_MAP_H_

#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/map/route.h"

namespace flatvpr::map {

// One anchor: the frame of the source session it came from, its pose and arc length.
struct Anchor {
  int frame_index = 0;
  Pose2 pose;
  double arc_length_m = 0.0;
};

// Where an arc length falls: segment `segment` runs from anchor `segment` to
// anchor `segment + 1`; t ∈ [0, 1] is the relative position along it.
struct SegmentCoordinate {
  int segment = 0;
  double t = 0.0;
};

// The point of a segment nearest to a query descriptor.
struct SegmentPoint {
  int segment = 0;
  double t = 0.0;                 // t* ∈ [0, 1]
  double squared_distance = 0.0;  // ‖q − ẑ(t*)‖²
  double arc_length_m = 0.0;      // s_A + t*·(s_B − s_A)
};

class SparseMap {
 public:
  // `anchor_descriptors` row i belongs to anchors[i]. InvalidArgument when
  // the counts differ, there are fewer than 2 anchors, the descriptor
  // dimension is 0, a value is not finite, or the anchors' arc lengths are
  // not strictly increasing.
  static absl::StatusOr<SparseMap> Create(std::vector<Anchor> anchors,
                                          DescriptorMatrix anchor_descriptors, Route polyline);

  int num_anchors() const { return static_cast<int>(anchors_.size()); }
  int num_segments() const { return num_anchors() - 1; }
  int descriptor_dim() const { return static_cast<int>(anchor_descriptors_.cols()); }
  const std::vector<Anchor>& anchors() const { return anchors_; }
  const DescriptorMatrix& anchor_descriptors() const { return anchor_descriptors_; }
  const Route& polyline() const { return polyline_; }
  double start_arc_length_m() const { return anchors_.front().arc_length_m; }
  double end_arc_length_m() const { return anchors_.back().arc_length_m; }

  // The segment and t of arc length `s_m`, clamped to the anchors' extent.
  // At an interior anchor the later segment is returned (t = 0); at the last
  // anchor the last segment with t = 1. O(log N_a).
  SegmentCoordinate SegmentAt(double s_m) const;

  // ẑ(s) at one arc length. Exactly z_A at each anchor's own arc length.
  Descriptor InterpolateAt(double s_m) const;

  // ẑ at each of `s_m` (any order; fastest when sorted): row i is
  // InterpolateAt(s_m[i]) bit for bit.
  DescriptorMatrix ReconstructAt(const std::vector<double>& s_m) const;

  // ẑ at s_first + k·step_m for k = 0, 1, … while ≤ s_last (a sample landing
  // within 1e-9·step of s_last counts). The arc lengths go to *s_out when it
  // is not null. InvalidArgument when step_m is not finite and > 0;
  // ResourceExhausted when the result would exceed 2^31 floats.
  absl::StatusOr<DescriptorMatrix> ReconstructEvery(double step_m,
                                                    std::vector<double>* s_out) const;

  // The pose at arc length `s_m` on the polyline.
  Pose2 PoseAt(double s_m) const { return polyline_.PoseAtArcLength(s_m); }

  // Nearest point of segment `segment` (0 ≤ segment < num_segments()) to the
  // query `q` (descriptor_dim() floats), by the closed form above.
  SegmentPoint NearestOnSegment(int segment, const float* q) const;

  // Bytes this map keeps when stored (see the header comment).
  int64_t StorageBytes() const;
  // Bytes of a dense map of `num_frames` frames at `descriptor_dim`.
  static int64_t DenseStorageBytes(int64_t num_frames, int descriptor_dim);

 private:
  SparseMap(std::vector<Anchor> anchors, DescriptorMatrix anchor_descriptors, Route polyline);

  // Writes ẑ at the coordinate into `out` (descriptor_dim() floats).
  void InterpolateInto(const SegmentCoordinate& coordinate, float* out) const;

  std::vector<Anchor> anchors_;
  std::vector<double> anchor_arc_length_m_;   // anchors_[i].arc_length_m, for binary search
  DescriptorMatrix anchor_descriptors_;       // N_a × D
  DescriptorMatrix segment_delta_;            // (N_a − 1) × D: z_B − z_A
  std::vector<float> segment_delta_sq_norm_;  // ‖z_B − z_A‖²
  Route polyline_;
};

// Builds a sparse map from a session's poses and (rectified) descriptors:
// anchors at `anchor_frame_indices` (strictly increasing), arc lengths from
// ArcLengths(poses), polyline = the route simplified with
// `polyline_tolerance_m`. InvalidArgument when the sizes disagree, an index is
// out of range or not increasing, or as Route::Create / SparseMap::Create.
absl::StatusOr<SparseMap> BuildSparseMap(const std::vector<Pose2>& poses,
                                         const DescriptorMatrix& descriptors,
                                         const std::vector<int>& anchor_frame_indices,
                                         double polyline_tolerance_m);

}  // namespace flatvpr::map

#endif  // FLATVPR_CORE_MAP_SPARSE_MAP_H_
