// The landmark layer of active navigation (DESIGN.md §8, issue 16): pole-like
// landmarks along a route and the confidence a pole detector gives them from
// each frame, per season. Its parameters are fixed in docs/WORLD.md ("Pole
// detector"), chosen before any policy ran.
//
// A pole l at q_l seen from a camera at p with heading θ, in a session whose
// snow cover is σ ∈ [0, 1], foliage φ ∈ [0, 1] and illumination shift a:
//
//   c(l, p) = ρ_l · v_l · exp(−d² / (2 σ_d²)) · w_fov(β)
//   v_l     = (1 − λ_snow · σ) · (1 − λ_foliage · φ · h_l) · (1 − λ_light · (a − a₀))
//
// d = ‖q_l − p‖, β the pole's bearing relative to θ; w_fov(β) = 1 for
// |β| ≤ β_full, falling smoothly (smoothstep) to 0 at β_max (a forward camera
// sees a pole ahead and loses it as it passes). ρ_l ∈ [ρ_min, 1] is the pole's
// own detectability (size, contrast) and h_l ∈ [0, 1] how much foliage can hide
// it (trees next to it); both are drawn once per pole from `seed`, so every
// session sees the same poles. Snow, foliage and light lower the confidence;
// the confidence falls with the distance from the pole.
//
// Placement (PlacePoles): along a route's centreline (the synthetic world's,
// or the concatenated trajectories of real routes such as NCLT's, where the
// poles are synthetic too), one candidate every U[spacing_min, spacing_max]
// metres of arc length, on a random side at a lateral offset U[offset_min,
// offset_max] (street lights and sign poles at the roadside). No pole is
// placed where the route revisits a street (sim::RevisitedSamples, 5 m and
// 50 m: the world's rule for its landmarks), nor within spacing_min / 2 of a
// pole already placed, so a street driven twice gets its poles once. The poles are
// a layer of their own: they do not enter the appearance model, so the
// descriptors do not show them; a policy learns where they are along the
// route from the places it recognises.
#ifndef FLATVPR_CORE_NAV_LANDMARK_LAYER_H_
#define FLATVPR_CORE_NAV_LANDMARK_LAYER_H_

#include <cstdint>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/sim/world.h"

namespace flatvpr::nav {

struct LandmarkLayerOptions {
  // Placement (header comment).
  double pole_spacing_min_m = 30.0;
  double pole_spacing_max_m = 90.0;
  double pole_offset_min_m = 2.0;
  double pole_offset_max_m = 6.0;
  // σ_d: the confidence is e^(−1/2) of its peak at this distance.
  double range_sigma_m = 8.0;
  // β_full, β_max: the field of view's full-weight and zero half-angles.
  double fov_full_deg = 50.0;
  double fov_max_deg = 70.0;
  // ρ_min: the least detectable pole (ρ_l uniform in [ρ_min, 1]).
  double detectability_min = 0.7;
  // λ_snow, λ_foliage, λ_light and a₀ of v_l.
  double snow_loss = 0.35;
  double foliage_loss = 0.5;
  double light_loss = 1.0;
  double light_reference = 0.2;
  // Detections below this confidence are not kept (below every threshold used).
  double min_confidence = 0.05;
  // Seed of the placement and of the poles' ρ_l and h_l.
  uint64_t seed = 20120429;

  // InvalidArgument naming the first field out of range.
  absl::Status Validate() const;
};

// One pole with its drawn attributes.
struct Pole {
  double x_m = 0.0;
  double y_m = 0.0;
  double detectability = 1.0;  // ρ_l
  double foliage_cover = 0.0;  // h_l
};

// A session's conditions (sim::SessionInfo's snow, foliage, illumination).
struct SeasonConditions {
  double snow = 0.0;
  double foliage = 0.0;
  double illumination = 0.2;
};
SeasonConditions ConditionsOf(const sim::SessionInfo& info);

// The poles placed along `route` (header comment), in order of arc length,
// with ρ_l and h_l, all drawn from options.seed: the same poles for the same
// route and options. InvalidArgument for invalid options.
absl::StatusOr<std::vector<Pole>> PlacePoles(const sim::RouteCentreline& route,
                                             const LandmarkLayerOptions& options = {});

// c(l, p) of the header comment.
double PoleConfidence(const Pole& pole, const Pose2& camera, const SeasonConditions& conditions,
                      const LandmarkLayerOptions& options = {});

// One detection: a pole seen from a frame with a confidence.
struct PoleDetection {
  int pole = 0;
  float confidence = 0.0f;
};

// Every frame's detections of at least min_confidence, in compressed rows:
// frame f's are detections[begin[f] .. begin[f + 1]), by pole index.
struct SessionDetections {
  int num_poles = 0;
  std::vector<int> begin;  // num_frames + 1 entries
  std::vector<PoleDetection> detections;

  int num_frames() const { return begin.empty() ? 0 : static_cast<int>(begin.size()) - 1; }
  // The confidence of `pole` at `frame`, 0 when below min_confidence.
  float Confidence(int frame, int pole) const;
};

// The detections of a session driven along `poses` (its frames in driving
// order). InvalidArgument for invalid options, a non-finite pose or pole, or
// conditions outside [0, 1] (snow, foliage) / non-finite.
absl::StatusOr<SessionDetections> DetectPoles(const std::vector<Pose2>& poses,
                                              const std::vector<Pole>& poles,
                                              const SeasonConditions& conditions,
                                              const LandmarkLayerOptions& options = {});

}  // namespace flatvpr::nav

#endif  // FLATVPR_CORE_NAV_LANDMARK_LAYER_H_
