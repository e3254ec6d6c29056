// What a localizer may honestly say about itself (issue 15): the modes of its
// belief, whether the observations agree with the map, and from both a state.
//
// Modes. Weighted poses (particles, or the cells of a grid filter) are binned
// on a square grid of mode_cell_m; occupied cells that touch (8-neighbours)
// form one mode. A mode reports its weight, its weighted mean pose (circular
// mean heading) and covariance.
//
// Consistency. For each observation, ρ = e(estimate) / mean of e along the
// route (how much better the estimate explains it than the route does on
// average; 1 for a place no better than any other) is averaged
// (exponentially, over ~window observations) and compared with the map's
// calibration ρ_near (observation_likelihood.h): consistent while
//   ρ̄ ≤ ½ (ρ_near + 1),
// the midpoint between a frame at its own place and no match at all.
// Without a calibration (ρ_near = 0) every observation counts as consistent.
//
// State.
//   kLocalized  the heaviest mode holds ≥ min_mode_weight of the weight, its
//               position std (sqrt of the trace) is ≤ converged_std_m, its
//               mean is within converged_std_m of the route, and the
//               observations are consistent. The default 10 m puts
//               the mode's 2σ within 20 m (about 95 % along a route,
//               where the spread is along it): a claim of "within 20 m"
//               that the belief itself supports, not one σ of it. The
//               route distance: a route map's observations depend on the
//               place's projection onto the route alone, so they cannot
//               tell an estimate d⊥ to one side from its mirror image d⊥ to
//               the other, 2·d⊥ away; only the motion and the corridor
//               prior pick the side. Within converged_std_m both lie in the
//               claim's 20 m;
//   kAmbiguous  otherwise, when two or more modes hold ≥ 5 % each;
//   kLost       otherwise (a spread or a single inconsistent belief).
#ifndef FLATVPR_CORE_MCL_LOCALIZATION_STATE_H_
#define FLATVPR_CORE_MCL_LOCALIZATION_STATE_H_

#include <Eigen/Core>
#include <vector>

#include "absl/status/status.h"
#include "absl/types/span.h"
#include "core/common/types.h"

namespace flatvpr::mcl {

// One weighted pose (a particle; a grid cell).
struct Particle {
  Pose2 pose;
  double weight = 0.0;  // normalised
};

struct PoseMode {
  Pose2 pose;  // weighted mean (circular for the heading)
  double weight = 0.0;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();  // over (x_m, y_m, θ_rad)
  double position_std_m() const;
};

enum class LocalizationState { kLocalized, kAmbiguous, kLost };

// "localized", "ambiguous", "lost".
const char* LocalizationStateName(LocalizationState state);

struct StateOptions {
  double converged_std_m = 10.0;
  // Localized also needs the estimate within converged_std_m of the route
  // (the mirror ambiguity above); false: the cloud's std alone (the paper's
  // MCL, MclOptions::Paper).
  bool check_route_distance = true;
  double min_mode_weight = 0.9;
  double mode_cell_m = 20.0;
  int max_modes = 5;  // modes reported
  // Observations the consistency average spans (its time constant).
  int consistency_window = 10;

  // InvalidArgument naming the first field out of range.
  absl::Status Validate() const;
};

// The headings' cosines and sines of a set of points, one per point, when
// their owner already has them (MCL keeps them with its particles); empty:
// computed here.
struct HeadingVectors {
  absl::Span<const double> cos_theta;
  absl::Span<const double> sin_theta;
};

// The modes of `points`, heaviest first (all of them; weights need not sum
// to 1). `has_heading`: headings enter the means and covariances (else their
// θ terms are 0 and the heading is the first point's).
std::vector<PoseMode> FindModes(const std::vector<Particle>& points, double mode_cell_m,
                                bool has_heading, const HeadingVectors& headings = {});

class ConsistencyMonitor {
 public:
  ConsistencyMonitor() = default;
  ConsistencyMonitor(double residual_ratio_near, int window);
  void Observe(double residual_sq_at_estimate, double mean_residual_sq_along_route);
  void Reset() { average_ = 0.0, observed_ = 0; }
  bool consistent() const;
  double average() const { return average_; }

 private:
  double threshold_ = 0.0;  // 0: no calibration
  double rate_ = 0.1;
  double average_ = 0.0;
  int observed_ = 0;
};

// A localizer's belief: the heaviest mode's mean and covariance (over
// (x_m, y_m, θ_rad); for MCL without estimate_heading θ is the shared ψ and
// its row and column are 0), the heaviest modes, and the state.
struct LocalizationEstimate {
  Pose2 pose;
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  LocalizationState state = LocalizationState::kLost;
  bool converged = false;       // state == kLocalized
  std::vector<PoseMode> modes;  // heaviest first, at most StateOptions::max_modes
  int num_modes = 0;            // before truncation
  double cloud_std_m = 0.0;     // position std of the whole belief
  double route_distance_m = 0.0;  // the estimate's distance from the route (SetRouteDistance)
  bool observations_consistent = true;
  double mean_residual_ratio = 0.0;  // the consistency average ρ̄
};

// The estimate of weighted poses `points` (weights summing to 1):
// FindModes, the heaviest mode, AssessState.
LocalizationEstimate EstimateFromPoints(const std::vector<Particle>& points, bool has_heading,
                                        const ConsistencyMonitor& consistency,
                                        const StateOptions& options,
                                        const HeadingVectors& headings = {});

// Fills *estimate from `modes` (heaviest first, weights summing to 1 over
// the whole belief): the count, the heaviest max_modes, the top mode's pose
// and covariance, the consistency and the state.
void SetModesAndState(std::vector<PoseMode> modes, const ConsistencyMonitor& consistency,
                      const StateOptions& options, LocalizationEstimate* estimate);

// Judges one observation at the estimate it led to: `residual_sq_at_estimate`
// and the route's mean residual go into *consistency, and *estimate's
// consistency, state and converged flag are brought up to date.
void ObserveAtEstimate(double residual_sq_at_estimate, double mean_residual_sq_along_route,
                       const StateOptions& options, ConsistencyMonitor* consistency,
                       LocalizationEstimate* estimate);

// Sets the estimate's distance from the route and brings its state and
// converged flag up to date.
void SetRouteDistance(double route_distance_m, const StateOptions& options,
                      LocalizationEstimate* estimate);

// The state of a belief whose weights sum to 1, from its heaviest modes
// (FindModes, possibly truncated) and the top mode's distance from the route.
LocalizationState AssessState(const std::vector<PoseMode>& modes, bool consistent,
                              double route_distance_m, const StateOptions& options);

}  // namespace flatvpr::mcl

#endif  // FLATVPR_CORE_MCL_LOCALIZATION_STATE_H_
