// A route-constrained Bayes filter (issue 15): a histogram over the robot's
// arc length s along the map's route, at cell_m resolution, times the two
// directions it may drive in — the map-matching HMM of vehicle localization
// on road networks (Newson & Krumm 2009), exact where MCL samples, O(route
// length / cell_m) per update.
//
// State: p(i, r), cell i ∈ [0, N) at s_i^r = s_start + (i + δ_r)·cell_m and
// direction r ∈ {forward (+1, along increasing s), backward (−1)}; δ_r ∈ [0, 1)
// is the sub-cell offset each direction's grid has accumulated (every cell
// of a direction moves by the same odometry, so the fraction is kept exactly
// rather than smeared by interpolation).
//
// Motion (Predict), odometry (Δx, Δy, Δθ) in the robot frame, forward Δx:
//   s ← s + r·Δx: the integer part of r·Δx/cell_m shifts the cells (mass
//   leaving the route is dropped: the robot drove off the map), the fraction
//   moves δ_r; then, with the turn term (observation_likelihood.h; the
//   map's calibration), each cell's mass is weighted by exp(ℓ_θ(Δθ − Δτ)),
//   Δτ the route's turn between the cell it came from and the cell it is
//   in: the odometry's heading change locates the robot at the corners
//   that turn its way, which descriptors that change slowly along a street
//   cannot; then the noise N(0, σ_m² + (f·Δx)²) as repeated 3-tap
//   binomial passes (each of variance ≤ ½ cell²; the variance is exact);
//   then the mass of co-located cells is shared (junctions, below); then a
//   fraction reverse_probability of each direction's mass moves to the
//   other (the robot turned), and recovery_floor of the whole mass is spread
//   uniformly (a kidnapped robot's prior, AMCL's injection for grids).
//
// Junctions. A route may pass one place more than once: a street driven
// twice, either way. Cells of different passes at one place are one
// physical state, and a robot there may go on along either pass (the
// transitions at the intersections of a road network's HMM). At Create,
// each cell is paired with the nearest cell of every other pass within
// junction_radius_m whose tangent agrees within 45° (same direction:
// forward pairs with forward) or is opposite within 45° (forward pairs with
// backward), when the two are each other's nearest (mutual pairs, so that
// no chain smears the mass along an overlap); a "pass" is a run of arc
// length more than 4 junction radii from the cell. Tangents come from the
// cells' positions. Each motion update averages the mass of every pair;
// paired states are seen with one view (Observation, below), so the sharing drains
// neither. A step longer than the junction's extent (about
// 2·junction_radius_m) may cross it unshared; passes that cross at an angle
// (an intersection) are not joined.
//
// Observation (Correct): p(i, r) ← p(i, r)·exp(ω·ℓ_d(e(i, r))), ℓ_d and the
// observation weight ω of observation_likelihood.h (the robot is on the
// route: no corridor term), then normalisation. The map's views face its
// direction of travel: a forward cell is seen with its own, e = ‖q − ẑ(s_i)‖².
// A backward cell faces the other way; with heading_aware_views it takes
// the view of a pass that drove its way at its place (an opposite junction,
// above), and where there is none the map has no view of what it faces:
// e is the route's mean squared residual, an observation that tells it
// nothing. (MCL's particles are seen with the nearest segment's view,
// whatever their heading.)
//
// Estimate: modes along the route, O(cells + bins·log bins): the mass of
// both directions in bins of ~mode_cell_m of arc length; the bins of the
// highest-density region (the heaviest bins that together hold 1 − 10⁻³ of
// the mass, so that the thin uniform recovery mass is in no mode, as a
// particle cloud of ~1,000 particles resolves no mass below 10⁻³) and runs
// of them form one mode each (runs joined by a junction pair are one mode,
// their moments combined in the plane, the heavier run's heading), whose pose is the route's at the
// mode's mean arc length (heading the tangent, reversed when the backward direction holds most of
// it) and whose covariance is the along-route variance in the tangent's direction and the heading's
// circular variance (−2 ln |2f − 1|, f the forward share). The state follows localization_state.h.
// (The two ends of a closed route are separate modes.)
//
// Deterministic; a value owning its grid; not thread-safe; filters sharing a
// model may run on different threads.
#ifndef FLATVPR_CORE_MCL_ROUTE_GRID_FILTER_H_
#define FLATVPR_CORE_MCL_ROUTE_GRID_FILTER_H_

#include <Eigen/Core>
#include <limits>
#include <memory>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/mcl/localization_state.h"
#include "core/mcl/observation_likelihood.h"
#include "core/mcl/route_observation_model.h"

namespace flatvpr::mcl {

struct RouteGridOptions {
  double cell_m = 1.0;
  // Motion noise per update: σ_m plus a fraction f of the distance driven
  // (the travelled distance and the map's arc length differ by lateral
  // offsets and the polyline's simplification).
  double motion_noise_std_m = 0.10;
  double motion_noise_fraction = 0.05;
  // The odometry's heading noise per increment, radians (MclOptions'
  // heading_noise_std_rad): the turn term's σ is hypot(σ_θ, this), since
  // the map's σ_θ is measured on poses, not on odometry.
  double heading_noise_std_rad = 0.02;
  // Per update, the fraction of mass that switches direction.
  double reverse_probability = 1e-3;
  // Per update, the fraction of mass spread uniformly.
  double recovery_floor = 1e-4;
  // Cells of other passes this close share their mass (junctions); 0: none.
  double junction_radius_m = 5.0;
  // Backward cells (facing against the map's direction of travel) take the
  // view of an opposite pass at their place, or none (an uninformative
  // observation); false: every cell is seen with its own pass's view.
  bool heading_aware_views = true;
  // ℓ_d and the turn term ℓ_θ (the corridor fields are unused).
  LikelihoodParameters likelihood;
  // The calibration's residual_ratio_near, for the consistency check of the
  // state (0: no check).
  double residual_ratio_near = 0.0;
  StateOptions state;
  // Cells at most (the route length over cell_m).
  int max_cells = 1 << 22;

  // InvalidArgument naming the first field out of range.
  absl::Status Validate() const;
};

// What one Predict or Correct did.
struct [[nodiscard]] RouteGridUpdateStats {
  // log Σ p(i, r)·exp(ℓ_d) (Correct only).
  double log_mean_likelihood = 0.0;
  double dropped_mass = 0.0;  // Predict: mass that left the route
  LocalizationEstimate estimate;
};

class RouteGridFilter {
 public:
  // A filter on `model` (not null), initialised by InitializeGlobal.
  // InvalidArgument from options.Validate(), a null model, or a route of
  // more than max_cells cells.
  static absl::StatusOr<RouteGridFilter> Create(std::shared_ptr<const RouteObservationModel> model,
                                                const RouteGridOptions& options = {});

  // Uniform over every cell and both directions.
  void InitializeGlobal();
  // Around a prior: a Gaussian in s about the projection of mean onto the
  // route, of std sqrt of the position covariance's trace (at least one
  // cell), the directions weighted by the agreement of mean.theta_rad with
  // the route's tangent (von Mises, concentration 1/θ variance; equal when
  // that variance is ≥ π²). InvalidArgument for non-finite values or a
  // covariance with a negative diagonal.
  absl::Status InitializeGaussian(const Pose2& mean, const Eigen::Matrix3d& covariance);

  // The motion update. InvalidArgument (nothing changed) for a non-finite value.
  absl::StatusOr<RouteGridUpdateStats> Predict(const Pose2& odometry_increment);
  // The observation update with an adapted descriptor. InvalidArgument
  // (nothing changed) for a wrong dimension or a non-finite value.
  absl::StatusOr<RouteGridUpdateStats> Correct(const Eigen::VectorXf& z_obs);
  // Predict then Correct; both inputs are checked before anything changes.
  absl::StatusOr<RouteGridUpdateStats> Update(const Pose2& odometry_increment,
                                              const Eigen::VectorXf& z_obs);

  LocalizationEstimate Estimate() const;

  int num_cells() const { return num_cells_; }
  // p(i, r) for direction r = +1 (forward) or −1, and its cell's arc length.
  double probability(int cell, int direction) const;
  double arc_length_m(int cell, int direction) const;
  // Every cell with p ≥ min_weight as a weighted pose.
  std::vector<Particle> Cells(double min_weight = 0.0) const;
  const RouteGridOptions& options() const { return options_; }
  // The junction pairs (cell i, cell j, same direction), i < j.
  struct Junction {
    int i = 0;
    int j = 0;
    bool same_direction = true;
  };
  const std::vector<Junction>& junctions() const { return junctions_; }

 private:
  RouteGridFilter(std::shared_ptr<const RouteObservationModel> model,
                  const RouteGridOptions& options, int num_cells);

  // Predict's motion (the increment is finite); returns the mass dropped.
  double Move(const Pose2& odometry_increment);
  // Moves direction r's grid by `cells` (signed, fractional); returns the
  // mass dropped off the ends, and in *whole_cells the whole cells the mass
  // moved by (clamped to ±num_cells).
  double Shift(int r, double cells, int* whole_cells);
  void Blur(int r, double variance_cells);
  void Normalize();
  void BuildJunctions();
  // Averages the mass of every junction pair.
  void ShareAtJunctions();
  // The modes of `runs` (one per run of bins, in bin order), runs linked by
  // a junction pair joined; run_of_bin: each bin's run, −1 outside the region.
  std::vector<PoseMode> JoinAtJunctions(const std::vector<PoseMode>& runs,
                                        const std::vector<int>& run_of_bin, int bin_cells) const;

  std::shared_ptr<const RouteObservationModel> model_;
  RouteGridOptions options_;
  ObservationLikelihood likelihood_;
  ConsistencyMonitor consistency_;
  double start_m_ = 0.0;
  double end_m_ = 0.0;
  int num_cells_ = 0;
  std::vector<double> anchor_s_m_;
  std::vector<Junction> junctions_;
  std::vector<double> turn_tangent_;  // τ of each cell (with the turn term)
  // MatchTurns: per direction, Δτ of every cell for a shift of
  // turn_shift_ cells (kept while the shift repeats), and the factors of
  // one step.
  std::vector<double> route_turn_[2];
  int turn_shift_[2] = {0, 0};
  Eigen::ArrayXd turn_factor_;
  void BuildTurnTangents();
  void MatchTurns(int r, int shift_cells, double turn_rad);
  // p[0] forward, p[1] backward; offset_[r] is δ_r.
  std::vector<double> p_[2];
  double offset_[2] = {0.0, 0.0};
  // Distance driven since the previous observation (∞ before the first).
  double travelled_m_ = std::numeric_limits<double>::infinity();
  std::vector<double> scratch_;
  Eigen::ArrayXd log_likelihood_;  // Correct: e, then ℓ_d, of every cell of both directions
};

}  // namespace flatvpr::mcl

#endif  // FLATVPR_CORE_MCL_ROUTE_GRID_FILTER_H_
