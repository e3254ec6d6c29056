// The synthetic multi-season world (DESIGN.md §10): a campus-like route
// driven in several seasons, with ground-truth poses, noisy odometry and
// place descriptors that change smoothly but non-linearly along the route.
//
// It stands in for NCLT + DINOv2 descriptors, which do not ship with the
// machines here. Its parameters are fixed and justified in docs/WORLD.md and
// are not tuned to favour any method. Generation is deterministic: the same
// options give bit-identical output on the same build, independent of the
// number of OpenMP threads (each frame draws from its own counter-based
// random stream, seeded from (seed, session, frame)).
//
// Appearance model, per frame at position p with heading θ:
//
//   m   = Σ_l  s_l · w_dist(d_l) · w_view(β_l) · c_l(α_l)           (mixture)
//   x   = normalize(m/‖m‖ + a_season · g_season + o_occluder(t))  (illumination, occluders)
//   h_j = tanh(κ_season · √D · x_j)                                 (fixed nonlinearity)
//   f   = normalize(h/‖h‖ + σ_sensor · ε / √D),  ε ~ N(0, I_D)       (sensor noise)
//
// with d_l the distance to landmark l, β_l its bearing relative to θ, α_l the
// azimuth of the camera seen from the landmark relative to the landmark's
// facing direction, c_l(α) = cos²(α/2)·u_l + sin²(α/2)·v_l its appearance
// (front face u_l, back face v_l, both modified per season by class), and
//   w_dist(d) = taper(d; R) / (1 + (d/d₀)²),
//   w_view(β) = taper(|β|; β_max) · exp(−β² / (2σ_β²)).
// `taper(x; X)` is 1 below 0.75·X and falls smoothly (smoothstep) to 0 at X.
#ifndef FLATVPR_CORE_SIM_WORLD_H_
#define FLATVPR_CORE_SIM_WORLD_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"

namespace flatvpr::sim {

// Parameters of the world. Every default is the fixed value documented (with
// its reason) in docs/WORLD.md; change them only for tests of the generator
// itself or explicit sensitivity studies, never to make a method look better.
struct WorldOptions {
  // Seed of every random choice (route, landmarks, sessions, noise).
  uint64_t seed = 20120429;

  // --- Route: a random drive on a jittered street grid. ---
  // Arc length of the route centreline.
  double route_length_m = 5000.0;
  // Number of streets in each direction of the grid (grid_lines x grid_lines
  // intersections).
  int grid_lines = 5;
  // Distance between neighbouring parallel streets, drawn uniformly.
  double block_min_m = 120.0;
  double block_max_m = 260.0;
  // Radius of the circular arcs that round the turns at intersections.
  double turn_radius_m = 12.0;
  // Probability of driving straight through an intersection (the rest is
  // split evenly between left and right; U-turns never happen).
  double straight_probability = 0.5;

  // --- Sessions (traversals). ---
  int num_sessions = 11;
  // Frame spacing along the route: spacing_m(s) = mean ± variation, varying
  // smoothly with arc length (a sum of sinusoids), per session.
  double frame_spacing_mean_m = 1.0;
  double frame_spacing_variation_m = 0.3;
  // Time between frames (the camera rate); speed = spacing / period.
  double frame_period_s = 1.0;
  // Lateral offset from the centreline: a per-session constant drawn in
  // ±lateral_offset_mean_max_m plus a smooth variation of amplitude
  // lateral_offset_variation_m.
  double lateral_offset_mean_max_m = 1.0;
  double lateral_offset_variation_m = 1.0;
  // Wavelengths of the smooth speed and offset profiles, drawn uniformly.
  double profile_wavelength_min_m = 60.0;
  double profile_wavelength_max_m = 400.0;
  // Number of sessions (never session 0) that skip a stretch of the route,
  // and the length of the skipped stretch, drawn uniformly.
  int num_sessions_with_gap = 3;
  double gap_min_m = 200.0;
  double gap_max_m = 400.0;

  // --- Landmarks. ---
  // Spacing of landmarks along the route on each side, drawn uniformly.
  double landmark_spacing_min_m = 10.0;
  double landmark_spacing_max_m = 20.0;
  // Distance of (building, tree, pole) landmarks from the centreline.
  double landmark_offset_min_m = 5.0;
  double landmark_offset_max_m = 60.0;
  // Distance of near-road landmarks (ground texture, parked vehicles).
  double near_landmark_offset_min_m = 2.0;
  double near_landmark_offset_max_m = 10.0;
  // Class probabilities (the rest, 1 - sum, is ground texture).
  double building_probability = 0.35;
  double tree_probability = 0.30;
  double pole_probability = 0.10;
  double vehicle_probability = 0.10;
  // Part of a tree's appearance that survives when its foliage is gone.
  double bare_tree_keep = 0.4;
  // Probability that a parked vehicle is present in a given session.
  double vehicle_presence_probability = 0.5;

  // --- Observation model (see the formulas above). ---
  int descriptor_dim = 384;
  double view_range_m = 80.0;      // R
  double distance_scale_m = 15.0;  // d₀
  double view_sigma_deg = 40.0;    // σ_β
  double view_max_deg = 100.0;     // β_max
  double nonlinearity_gain = 1.0;  // κ (per session × (1 ± gain_jitter))
  double gain_jitter = 0.15;
  double sensor_noise = 0.10;     // σ_sensor
  double illumination_min = 0.2;  // a_season drawn in [min, max]
  double illumination_max = 0.5;
  // Snow cover of ground textures in winter sessions (Dec–Feb), drawn in
  // [snow_min, 1]; March sessions get up to snow_march_max.
  double snow_min = 0.5;
  double snow_march_max = 0.4;
  // Transient occluders (passing vehicles, pedestrians): expected fraction
  // of frames affected, event length in frames and peak blend weight.
  double occluder_frame_fraction = 0.03;
  int occluder_min_frames = 3;
  int occluder_max_frames = 15;
  double occluder_max_weight = 0.8;

  // --- Odometry noise (relative motion per frame). ---
  // Standard deviation of the translation error, relative to the distance.
  double odometry_translation_noise = 0.02;
  // Standard deviation of the heading error per metre travelled.
  double odometry_heading_noise_deg_per_m = 0.5;

  // InvalidArgument naming the first field out of range.
  absl::Status Validate() const;
};

// Landmark classes; each changes differently with the seasons.
enum class LandmarkClass : uint8_t {
  kBuilding = 0,  // static
  kTree = 1,      // foliage: partially replaced when leaves are gone
  kPole = 2,      // signs and poles: static
  kVehicle = 3,   // parked vehicles: present or not, per session
  kGround = 4,    // ground texture: covered by snow in winter
};

// Ground-truth metadata of a landmark (its appearance vectors stay internal).
struct Landmark {
  double x_m = 0.0;
  double y_m = 0.0;
  LandmarkClass landmark_class = LandmarkClass::kBuilding;
};

// The route centreline, sampled densely (every ~0.25 m).
struct RouteCentreline {
  std::vector<Pose2> points;  // position and heading of the centreline
  std::vector<double> s_m;    // arc length of each point, s_m[0] = 0
  double length_m() const { return s_m.empty() ? 0.0 : s_m.back(); }
};

// Ground truth and conditions of one generated session.
struct SessionInfo {
  std::string season;             // "winter", "spring", "summer", "autumn"
  int day_of_year = 0;            // 0-based day of the session's date
  double foliage = 0.0;           // 0 (bare trees) .. 1 (full leaves)
  double snow = 0.0;              // 0 .. 1 snow cover of ground textures
  double illumination = 0.0;      // a_season
  double gap_start_m = -1.0;      // skipped stretch [start, end) of arc length,
  double gap_end_m = -1.0;        // or -1 when the session drives all of it
  std::vector<double> route_s_m;  // arc length of each frame's route point
  std::vector<double> lateral_m;  // offset of each frame from the centreline
  std::vector<uint8_t> occluded;  // 1 where a transient occluder is visible
};

// The generated world. sessions[i], season_labels[i] and info[i] belong
// together; session names are dates ("2012-04-29"), labels are
// "<date> <season>".
struct World {
  WorldOptions options;
  std::vector<Session> sessions;
  std::vector<std::string> season_labels;
  std::vector<SessionInfo> info;
  RouteCentreline route;
  std::vector<Landmark> landmarks;
  // Fraction of the route's arc length that passes within 5 m of an earlier
  // part of the route (more than 50 m of arc length before): loop closures.
  double revisited_fraction = 0.0;
};

// For each sample of `route`: 1 when it lies within `radius_m` of a sample
// more than `min_gap_m` of arc length earlier (a revisit; GenerateWorld and
// RenderAlongTrajectories place no landmark there, with 5 m and 50 m).
std::vector<uint8_t> RevisitedSamples(const RouteCentreline& route, double radius_m,
                                      double min_gap_m);

// Generates the world described by `options`. Errors: InvalidArgument from
// options.Validate(). Runs on the OpenMP threads available.
absl::StatusOr<World> GenerateWorld(const WorldOptions& options);

// A traversal to render along a given trajectory (e.g. real NCLT ground
// truth): its date, which sets the season's foliage and snow as in
// GenerateWorld, and its poses (map frame, metres and radians).
struct TrajectorySpec {
  int year = 2012;
  int month = 1;  // 1..12
  int day = 1;    // 1..31
  std::vector<Pose2> poses;
};

// Descriptors rendered by the appearance model along given trajectories.
// descriptors[i] (poses.size() × descriptor_dim) and info[i] belong to
// trajectories[i]; info[i] holds the season, day_of_year, foliage, snow and
// illumination (route_s_m, lateral_m stay empty, occluded all 0).
struct RenderedTrajectories {
  std::vector<DescriptorMatrix> descriptors;
  std::vector<SessionInfo> info;
  // The trajectories concatenated in order: the centreline the landmarks
  // were placed along.
  RouteCentreline route;
  std::vector<Landmark> landmarks;
};

// The appearance model of GenerateWorld (the formulas above, the landmark,
// season and sensor-noise parameters of `options`) on trajectories that it
// did not generate. Landmarks are placed as GenerateWorld places them along
// its route, here along the concatenation of all trajectories, so a street
// driven by several trajectories gets its landmarks once (the revisit rule)
// and every trajectory sees the same landmarks there. Trajectory i draws its
// illumination, gain and noise from the streams of session i. Differences
// from GenerateWorld: no transient occluders; the route options are unused.
// Deterministic for any OpenMP thread count. Errors: InvalidArgument from
// options.Validate(), no trajectory, an empty trajectory, a non-finite pose,
// a date out of range, or a concatenated route shorter than 1 m.
absl::StatusOr<RenderedTrajectories> RenderAlongTrajectories(
    const WorldOptions& options, const std::vector<TrajectorySpec>& trajectories);

}  // namespace flatvpr::sim

#endif  // FLATVPR_CORE_SIM_WORLD_H_
