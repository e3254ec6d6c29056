// The observation likelihood of localization on a route map (issue 15), shared
// by MonteCarloLocalizer and RouteGridFilter, and its calibration from data.
//
// A robot at x observes an adapted descriptor q. Two terms, in log space:
//
//   descriptor  e = ‖q − ẑ(x)‖² (route_observation_model.h). Modelled as a
//               scaled χ² with k degrees of freedom, e = σ²·χ²_k: the residual
//               lives in k effective dimensions with variance σ² in each
//               (k = D for independent per-value noise; far fewer for the
//               correlated residuals of real descriptors). Robust form, a
//               Student-t with ν degrees of freedom in those k dimensions:
//
//                 ℓ_d(e) = −((ν + k)/2) · log(1 + e / (ν σ²)),
//
//               whose ν → ∞ limit (ν = 0 here) is the Gaussian −e / (2σ²).
//               One frame whose e is large everywhere (an occlusion) moves
//               the log weights by ~((ν + k)/2)·Δe/e, not Δe/(2σ²).
//   corridor    d⊥ = distance from x to the route polyline, a mixture of a
//               half-normal of spread σ_c (a robot on the route) and, with
//               weight ε, a uniform over [0, w] (a robot that has left it for
//               a parallel path or a detour, which the data show):
//                 ℓ_c(d⊥) = log((1 − ε)·h(d⊥) + ε/w) − log((1 − ε)·h(0) + ε/w)
//                           − (d⊥ > w ? kOffMapLogPenalty : 0),
//               h(d) = 2·exp(−d²/(2σ_c²)) / (σ_c·√(2π)); ε = 0 is the Gaussian
//               −d⊥²/(2σ_c²). w is the half-width: a particle beyond it is
//               off the map (AMCL's likelihood field treats unknown space so).
//               σ_c = 0 turns the corridor off.
//   turn        (the route grid's motion; MCL's particles carry their own
//               headings) the odometry's heading change Δθ over a step that
//               moved the robot from s to s' against the route's turn
//               Δτ = τ(s') − τ(s), τ the tangent of the chord from s − W to
//               s + W (W = kTurnWindowM: a turn spread over a robot's own
//               turning, not a polyline vertex's kink): u = |Δθ − Δτ| is a
//               mixture of a half-normal of spread σ_θ (a robot following
//               the route) and, with weight ε_θ, a uniform over [0, π] (one
//               that cuts a corner or leaves the route),
//                 ℓ_θ(u) = log((1 − ε_θ)·h_θ(u) + ε_θ/π) − log((1 − ε_θ)·h_θ(0) + ε_θ/π).
//               σ_θ = 0 turns it off.
//
// Calibration (CalibrateObservations), per map at build time, from the
// adapted frames of traversals of the route (the source session; several
// traversals when a build has them): each frame's e at its own place (its
// projection onto the polyline), and its ratio to the mean of e over the
// whole route (RouteObservationModel::MeanSquaredResidual) — how much better
// the true place explains a frame than the route does on average, a number
// that does not grow with the appearance change between seasons the way e
// itself does. Moments of e at the true place give the scaled χ²:
//
//   k = 2·mean(e)² / var(e),   σ² = var(e) / (2·mean(e))
//
// (exact for e = σ²·χ²_k: mean kσ², variance 2kσ⁴). σ_c and ε are the
// maximum-likelihood fit (EM) of the corridor mixture to the frames' d⊥ (at
// most w), σ_c at least corridor_floor_m; σ_θ and ε_θ the same fit (a
// uniform over [0, π]) to u of consecutive frames, σ_θ at least
// turn_floor_rad (pairs whose projections moved along the route by more
// than max_lateral_m beyond the distance between them, a jump between
// passes, are not used).
//
// Correlated observations. Frames a metre apart see nearly the same residual
// (a season's appearance change persists along the route), so treating each
// as independent evidence makes a filter over-confident: it locks onto a
// wrong place that matches better over a stretch. Each observation's ℓ_d and
// ℓ_c are therefore weighted by min(1, Δs / L_c), Δs the distance driven
// since the previous observation and L_c the residual's correlation length
// along the route: the lag at which the normalised autocorrelation of the
// residual vectors q_i − ẑ(s_i) along a traversal falls below 1/e
// (CalibrateObservations). A robot that re-observes without moving gains no
// new evidence; the first observation counts fully. L_c = 0 counts every
// observation fully.
#ifndef FLATVPR_CORE_MCL_OBSERVATION_LIKELIHOOD_H_
#define FLATVPR_CORE_MCL_OBSERVATION_LIKELIHOOD_H_

#include <cstdint>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/mcl/route_observation_model.h"

namespace flatvpr::mcl {

// Log-likelihood subtracted from a particle beyond the corridor half-width.
inline constexpr double kOffMapLogPenalty = 50.0;

// W of the turn term, metres.
inline constexpr double kTurnWindowM = 5.0;

// τ(s): the direction of the chord of `route` from s − W to s + W (clamped
// to the route's ends).
double TurnTangent(const map::Route& route, double s_m);

struct LikelihoodParameters {
  double sigma_obs = 0.20;  // σ
  // k; 0 means the descriptor dimension D.
  double dof = 0.0;
  // ν of the Student-t; 0 is the Gaussian −e / (2σ²).
  double student_t_nu = 5.0;
  // σ_c, metres; 0 turns the corridor term off.
  double corridor_sigma_m = 2.0;
  // ε in [0, 1): the weight of the corridor's uniform component; 0 is the
  // Gaussian corridor.
  double corridor_outlier_fraction = 0.0;
  // w, metres (with a corridor).
  double corridor_half_width_m = 25.0;
  // σ_θ, radians; 0 turns the turn term off. ε_θ in [0, 1).
  double turn_sigma_rad = 0.0;
  double turn_outlier_fraction = 0.0;
  // L_c, metres; 0: every observation counts fully.
  double correlation_length_m = 0.0;

  // InvalidArgument naming the first field out of range.
  absl::Status Validate() const;
};

// ℓ_d and ℓ_c of one map (descriptor dimension D for dof = 0), with the
// derivatives the Langevin score needs.
class ObservationLikelihood {
 public:
  ObservationLikelihood(const LikelihoodParameters& parameters, int descriptor_dim);

  // ℓ_d(e), and dℓ_d/de into *slope when not null.
  double Descriptor(double residual_sq, double* slope = nullptr) const;
  // dℓ_d/de alone (no logarithm: the Langevin score needs only the slope).
  double DescriptorSlope(double residual_sq) const;
  // ℓ_d of every value of `residual_sq`, in place, vectorised (the route
  // grid evaluates ~10⁴ cells per update); equal to Descriptor to rounding.
  void DescriptorInPlace(Eigen::Ref<Eigen::ArrayXd> residual_sq) const;
  // ℓ_c(d⊥) from d⊥², and dℓ_c/d(d⊥²) into *slope when not null (0 without
  // a corridor).
  double Corridor(double lateral_sq_m2, double* slope = nullptr) const;
  // dℓ_c/d(d⊥²) alone (no logarithm, for the Langevin score).
  double CorridorSlope(double lateral_sq_m2) const;
  // exp(ℓ_θ(Δθ − Δτ)), the factor of a step's turn mismatch (1 without the term).
  double TurnFactor(double mismatch_rad) const;
  // TurnFactor of every value of `mismatch_rad` (each within [−π, π]), in
  // place, vectorised (the route grid weighs ~10⁴ cells per update); equal
  // to TurnFactor to rounding.
  void TurnFactorInPlace(Eigen::Ref<Eigen::ArrayXd> mismatch_rad) const;
  bool has_turn() const { return turn_core_ > 0.0; }

  // The weight of an observation made `travelled_m` after the previous one
  // (infinity for the first): min(1, travelled / L_c), 1 without L_c.
  double ObservationWeight(double travelled_m) const;

  bool has_corridor() const { return inv_two_corridor_sq_ > 0.0; }
  double dof() const { return dof_; }
  const LikelihoodParameters& parameters() const { return parameters_; }

 private:
  LikelihoodParameters parameters_;
  double dof_ = 0.0;
  double inv_two_sigma_sq_ = 0.0;   // 1/(2σ²), the Gaussian case
  double t_scale_ = 0.0;            // (ν + k)/2
  double inv_nu_sigma_sq_ = 0.0;    // 1/(νσ²)
  double inv_two_corridor_sq_ = 0.0;  // 1/(2σ_c²), 0 without a corridor
  double half_width_sq_ = 0.0;
  // With ε > 0: ℓ_c = log(core·exp(−d²/(2σ_c²)) + outlier) − log_at_zero.
  double corridor_core_ = 1.0;     // (1 − ε)·2/(σ_c·√(2π))
  double corridor_outlier_ = 0.0;  // ε / w
  double corridor_log_at_zero_ = 0.0;
  // ℓ_θ: factor = (turn_core·exp(−u²/(2σ_θ²)) + turn_outlier) / turn_at_zero.
  double turn_core_ = 0.0;
  double turn_outlier_ = 0.0;
  double turn_at_zero_ = 1.0;
  double inv_two_turn_sq_ = 0.0;
};

// What a map's data says about its observations (see the header comment).
struct ObservationCalibration {
  double sigma_obs = 0.0;         // σ
  double dof = 0.0;               // k
  double corridor_sigma_m = 0.0;  // σ_c (with the floor)
  double corridor_outlier_fraction = 0.0;  // ε
  double turn_sigma_rad = 0.0;             // σ_θ (0: too few pairs to fit)
  double turn_outlier_fraction = 0.0;      // ε_θ
  double residual_sq_near = 0.0;  // mean e at the frames' own places
  // Mean of e at the frame's place over e's mean along the route.
  double residual_ratio_near = 0.0;
  double correlation_length_m = 0.0;  // L_c
  int num_frames = 0;
};

// One traversal of the route: poses and adapted descriptors, one row each.
struct CalibrationTraversal {
  const std::vector<Pose2>* poses = nullptr;
  const DescriptorMatrix* descriptors = nullptr;
};

struct CalibrationOptions {
  double corridor_floor_m = 2.0;
  // σ_θ at least this: a heading's precision over a step.
  double turn_floor_rad = 0.02;
  // Frames used per traversal at most (evenly spaced).
  int max_frames_per_traversal = 4000;
  // Frames farther from the route are off the map (another traversal may
  // leave it) and not used; the likelihood's corridor half-width.
  double max_lateral_m = 25.0;
  // L_c is searched up to this lag, metres (and reported as it when the
  // autocorrelation stays above 1/e).
  double max_correlation_length_m = 200.0;
};

// InvalidArgument for no traversal, a null or mismatched one, a dimension
// that is not the model's, or fewer than 8 frames on the map in all;
// FailedPrecondition when the residuals do not vary.
absl::StatusOr<ObservationCalibration> CalibrateObservations(
    const RouteObservationModel& model, const std::vector<CalibrationTraversal>& traversals,
    const CalibrationOptions& options = {});

// `parameters` with σ, k, σ_c, ε, σ_θ, ε_θ and L_c of `calibration` (ν, w
// unchanged).
LikelihoodParameters Calibrated(LikelihoodParameters parameters,
                                const ObservationCalibration& calibration);

}  // namespace flatvpr::mcl

#endif  // FLATVPR_CORE_MCL_OBSERVATION_LIKELIHOOD_H_
