#include "core/mcl/observation_likelihood.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "absl/strings/str_cat.h"

namespace flatvpr::mcl {
namespace {

absl::Status OutOfRange(const char* field, double value, const char* range) {
  return absl::InvalidArgumentError(
      absl::StrCat("likelihood parameters: ", field, " must be finite and ", range, ", got ", value));
}

// The mixture (1 − ε)·half-normal(σ) + ε·uniform[0, w] fitted to values
// d ≥ 0 (the corridor's d⊥, the turn term's u) by EM, σ held at least
// `floor`: the E-step gives each value the half-normal's share r of its
// density, the M-step σ² = Σ r·d² / Σ r and ε = 1 − mean r; ε is 0 when it
// amounts to less than one value.
struct MixtureFit {
  double sigma = 0.0;
  double outlier_fraction = 0.0;
};

MixtureFit FitHalfNormalAndUniform(const std::vector<double>& values, double width, double floor) {
  constexpr int kIterations = 200;
  constexpr double kTolerance = 1e-9;
  double sum_sq = 0.0;
  for (const double d : values) sum_sq += d * d;
  MixtureFit fit;
  fit.sigma = std::max(floor, std::sqrt(sum_sq / values.size()));
  fit.outlier_fraction = 0.1;
  const double uniform_density = 1.0 / width;
  const double half_normal = 2.0 / std::sqrt(2.0 * std::numbers::pi);
  for (int iteration = 0; iteration < kIterations; ++iteration) {
    double sum_r = 0.0, sum_r_sq = 0.0;
    for (const double d : values) {
      const double z = d / fit.sigma;
      const double core =
          (1.0 - fit.outlier_fraction) * half_normal / fit.sigma * std::exp(-0.5 * z * z);
      const double r = core / (core + fit.outlier_fraction * uniform_density);
      sum_r += r;
      sum_r_sq += r * d * d;
    }
    const MixtureFit previous = fit;
    fit.outlier_fraction = std::min(1.0 - 1e-6, 1.0 - sum_r / values.size());
    fit.sigma = sum_r > 0.0 ? std::max(floor, std::sqrt(sum_r_sq / sum_r)) : previous.sigma;
    if (std::abs(fit.sigma - previous.sigma) < kTolerance &&
        std::abs(fit.outlier_fraction - previous.outlier_fraction) < kTolerance) {
      break;
    }
  }
  // Less than one frame's worth of detours is no evidence of any: the
  // Gaussian corridor (EM only approaches the boundary ε = 0).
  if (fit.outlier_fraction * values.size() < 1.0) fit.outlier_fraction = 0.0;
  return fit;
}

}  // namespace

absl::Status LikelihoodParameters::Validate() const {
  if (!(std::isfinite(sigma_obs) && sigma_obs > 0.0)) {
    return OutOfRange("sigma_obs", sigma_obs, "> 0");
  }
  if (!(std::isfinite(dof) && dof >= 0.0)) return OutOfRange("dof", dof, ">= 0");
  if (!(std::isfinite(student_t_nu) && student_t_nu >= 0.0)) {
    return OutOfRange("student_t_nu", student_t_nu, ">= 0");
  }
  if (!(std::isfinite(corridor_sigma_m) && corridor_sigma_m >= 0.0)) {
    return OutOfRange("corridor_sigma_m", corridor_sigma_m, ">= 0");
  }
  if (!(std::isfinite(corridor_outlier_fraction) && corridor_outlier_fraction >= 0.0 &&
        corridor_outlier_fraction < 1.0)) {
    return OutOfRange("corridor_outlier_fraction", corridor_outlier_fraction, "in [0, 1)");
  }
  if (!(std::isfinite(turn_sigma_rad) && turn_sigma_rad >= 0.0)) {
    return OutOfRange("turn_sigma_rad", turn_sigma_rad, ">= 0");
  }
  if (!(std::isfinite(turn_outlier_fraction) && turn_outlier_fraction >= 0.0 &&
        turn_outlier_fraction < 1.0)) {
    return OutOfRange("turn_outlier_fraction", turn_outlier_fraction, "in [0, 1)");
  }
  if (!(std::isfinite(corridor_half_width_m) && corridor_half_width_m > 0.0)) {
    return OutOfRange("corridor_half_width_m", corridor_half_width_m, "> 0");
  }
  if (!(std::isfinite(correlation_length_m) && correlation_length_m >= 0.0)) {
    return OutOfRange("correlation_length_m", correlation_length_m, ">= 0");
  }
  return absl::OkStatus();
}

ObservationLikelihood::ObservationLikelihood(const LikelihoodParameters& parameters,
                                             int descriptor_dim)
    : parameters_(parameters) {
  dof_ = parameters.dof > 0.0 ? parameters.dof : static_cast<double>(descriptor_dim);
  const double sigma_sq = parameters.sigma_obs * parameters.sigma_obs;
  inv_two_sigma_sq_ = 1.0 / (2.0 * sigma_sq);
  if (parameters.student_t_nu > 0.0) {
    t_scale_ = 0.5 * (parameters.student_t_nu + dof_);
    inv_nu_sigma_sq_ = 1.0 / (parameters.student_t_nu * sigma_sq);
  }
  if (parameters.corridor_sigma_m > 0.0) {
    inv_two_corridor_sq_ =
        1.0 / (2.0 * parameters.corridor_sigma_m * parameters.corridor_sigma_m);
  }
  half_width_sq_ = parameters.corridor_half_width_m * parameters.corridor_half_width_m;
  if (parameters.corridor_sigma_m > 0.0 && parameters.corridor_outlier_fraction > 0.0) {
    const double epsilon = parameters.corridor_outlier_fraction;
    corridor_core_ =
        (1.0 - epsilon) * 2.0 / (parameters.corridor_sigma_m * std::sqrt(2.0 * std::numbers::pi));
    corridor_outlier_ = epsilon / parameters.corridor_half_width_m;
    corridor_log_at_zero_ = std::log(corridor_core_ + corridor_outlier_);
  }
  if (parameters.turn_sigma_rad > 0.0) {
    const double epsilon = parameters.turn_outlier_fraction;
    turn_core_ =
        (1.0 - epsilon) * 2.0 / (parameters.turn_sigma_rad * std::sqrt(2.0 * std::numbers::pi));
    turn_outlier_ = epsilon / std::numbers::pi;
    turn_at_zero_ = turn_core_ + turn_outlier_;
    inv_two_turn_sq_ = 1.0 / (2.0 * parameters.turn_sigma_rad * parameters.turn_sigma_rad);
  }
}

double TurnTangent(const map::Route& route, double s_m) {
  const Pose2 a = route.PoseAtArcLength(std::max(route.start_arc_length_m(), s_m - kTurnWindowM));
  const Pose2 b = route.PoseAtArcLength(std::min(route.end_arc_length_m(), s_m + kTurnWindowM));
  return std::atan2(b.y_m - a.y_m, b.x_m - a.x_m);
}

double ObservationLikelihood::TurnFactor(double mismatch_rad) const {
  if (turn_core_ == 0.0) return 1.0;
  const double u = map::NormalizeAngle(mismatch_rad);
  return (turn_core_ * std::exp(-u * u * inv_two_turn_sq_) + turn_outlier_) / turn_at_zero_;
}

void ObservationLikelihood::TurnFactorInPlace(Eigen::Ref<Eigen::ArrayXd> mismatch_rad) const {
  if (turn_core_ == 0.0) {
    mismatch_rad.setOnes();
    return;
  }
  mismatch_rad = ((-inv_two_turn_sq_ * mismatch_rad.square()).exp() * turn_core_ + turn_outlier_) /
                 turn_at_zero_;
}

double ObservationLikelihood::Descriptor(double residual_sq, double* slope) const {
  if (t_scale_ == 0.0) {
    if (slope != nullptr) *slope = -inv_two_sigma_sq_;
    return -residual_sq * inv_two_sigma_sq_;
  }
  const double x = residual_sq * inv_nu_sigma_sq_;
  if (slope != nullptr) *slope = -t_scale_ * inv_nu_sigma_sq_ / (1.0 + x);
  return -t_scale_ * std::log1p(x);
}

double ObservationLikelihood::DescriptorSlope(double residual_sq) const {
  if (t_scale_ == 0.0) return -inv_two_sigma_sq_;
  return -t_scale_ * inv_nu_sigma_sq_ / (1.0 + residual_sq * inv_nu_sigma_sq_);
}

void ObservationLikelihood::DescriptorInPlace(Eigen::Ref<Eigen::ArrayXd> residual_sq) const {
  if (t_scale_ == 0.0) {
    residual_sq *= -inv_two_sigma_sq_;
    return;
  }
  residual_sq = -t_scale_ * (residual_sq * inv_nu_sigma_sq_).log1p();
}

double ObservationLikelihood::ObservationWeight(double travelled_m) const {
  const double length = parameters_.correlation_length_m;
  if (!(length > 0.0)) return 1.0;
  return std::clamp(travelled_m / length, 0.0, 1.0);
}

double ObservationLikelihood::Corridor(double lateral_sq_m2, double* slope) const {
  const double penalty = lateral_sq_m2 > half_width_sq_ ? kOffMapLogPenalty : 0.0;
  if (corridor_outlier_ == 0.0) {
    if (slope != nullptr) *slope = -inv_two_corridor_sq_;
    if (inv_two_corridor_sq_ == 0.0) return 0.0;
    return -lateral_sq_m2 * inv_two_corridor_sq_ - penalty;
  }
  const double core = corridor_core_ * std::exp(-lateral_sq_m2 * inv_two_corridor_sq_);
  const double mixture = core + corridor_outlier_;
  // d/d(d²) of log(core·exp(−d²/(2σ²)) + outlier): the core's share of the slope.
  if (slope != nullptr) *slope = -inv_two_corridor_sq_ * core / mixture;
  return std::log(mixture) - corridor_log_at_zero_ - penalty;
}

double ObservationLikelihood::CorridorSlope(double lateral_sq_m2) const {
  if (corridor_outlier_ == 0.0) return -inv_two_corridor_sq_;
  // The core's share core·e^(−x) / (core·e^(−x) + outlier) = 1 / (1 + (outlier/core)·e^x).
  // In single precision (a third of the update's cost otherwise; the slope
  // only steers the Langevin steps); e^x overflows to infinity, slope 0, far
  // from the route, where the mixture is flat.
  const float x = static_cast<float>(lateral_sq_m2 * inv_two_corridor_sq_);
  return -inv_two_corridor_sq_ /
         (1.0 + corridor_outlier_ / corridor_core_ * static_cast<double>(std::exp(x)));
}

absl::StatusOr<ObservationCalibration> CalibrateObservations(
    const RouteObservationModel& model, const std::vector<CalibrationTraversal>& traversals,
    const CalibrationOptions& options) {
  if (traversals.empty()) return absl::InvalidArgumentError("calibration needs a traversal");
  if (!(options.corridor_floor_m >= 0.0) || options.max_frames_per_traversal < 1 ||
      !(options.max_lateral_m > 0.0)) {
    return absl::InvalidArgumentError(
        "calibration options: need corridor_floor_m >= 0, max_frames_per_traversal >= 1, "
        "max_lateral_m > 0");
  }
  if (!(options.max_correlation_length_m > 0.0)) {
    return absl::InvalidArgumentError("calibration options: max_correlation_length_m must be > 0");
  }
  double sum_e = 0.0, sum_e_sq = 0.0, sum_ratio = 0.0;
  std::vector<double> lateral_m;          // the frames' d⊥
  std::vector<double> turn_mismatch_rad;  // u of consecutive frames (the turn term)
  int count = 0;
  // Autocorrelation of the residual vectors by lag in frames, summed over
  // the traversals, and the distance those lags span.
  std::vector<double> lag_dot;
  double residual_energy = 0.0;
  double spacing_sum_m = 0.0;
  int spacing_count = 0;
  for (size_t t = 0; t < traversals.size(); ++t) {
    const CalibrationTraversal& traversal = traversals[t];
    if (traversal.poses == nullptr || traversal.descriptors == nullptr ||
        static_cast<Eigen::Index>(traversal.poses->size()) != traversal.descriptors->rows()) {
      return absl::InvalidArgumentError(
          absl::StrCat("calibration traversal ", t, " is null or has mismatched sizes"));
    }
    if (traversal.descriptors->cols() != model.descriptor_dim()) {
      return absl::InvalidArgumentError(
          absl::StrCat("calibration traversal ", t, " has dimension ",
                       traversal.descriptors->cols(), ", the map ", model.descriptor_dim()));
    }
    const int frames = static_cast<int>(traversal.poses->size());
    const int sampled = std::min(frames, options.max_frames_per_traversal);
    // The sampled frames on the map (within max_lateral_m of the route):
    // their rows and arc lengths.
    std::vector<int> rows;
    std::vector<double> frame_s;
    std::vector<double> frame_tangent;  // τ(s) of each, for the turn term
    for (int k = 0; k < sampled; ++k) {
      const int i = static_cast<int>(static_cast<int64_t>(k) * frames / sampled);
      const Pose2& pose = (*traversal.poses)[i];
      const RouteProjection projection = model.Project(Eigen::Vector2d(pose.x_m, pose.y_m));
      if (projection.distance_m > options.max_lateral_m) continue;
      absl::StatusOr<ObservationTerms> terms =
          model.PrepareObservation(traversal.descriptors->row(i).transpose());
      if (!terms.ok()) return terms.status();
      rows.push_back(i);
      frame_s.push_back(projection.arc_length_m);
      frame_tangent.push_back(TurnTangent(model.map().polyline(), projection.arc_length_m));
      const double e = model.SquaredResidualAtArcLength(*terms, projection.arc_length_m);
      const double route_mean = model.MeanSquaredResidual(*terms);
      sum_e += e;
      sum_e_sq += e * e;
      sum_ratio += route_mean > 0.0 ? e / route_mean : 1.0;
      lateral_m.push_back(projection.distance_m);
      ++count;
    }
    const int used = static_cast<int>(rows.size());
    // The turn term's u of consecutive frames on the map.
    for (int k = 1; k < used; ++k) {
      const Pose2& from = (*traversal.poses)[rows[k - 1]];
      const Pose2& to = (*traversal.poses)[rows[k]];
      const double driven = std::hypot(to.x_m - from.x_m, to.y_m - from.y_m);
      if (std::abs(std::abs(frame_s[k] - frame_s[k - 1]) - driven) > options.max_lateral_m) {
        continue;  // the projections jumped between passes
      }
      const double route_turn = map::NormalizeAngle(frame_tangent[k] - frame_tangent[k - 1]);
      const double robot_turn = map::NormalizeAngle(to.theta_rad - from.theta_rad);
      turn_mismatch_rad.push_back(std::abs(map::NormalizeAngle(robot_turn - route_turn)));
    }
    if (used < 2) continue;
    DescriptorMatrix residual(used, model.descriptor_dim());
    const DescriptorMatrix predicted = model.map().ReconstructAt(frame_s);
    for (int k = 0; k < used; ++k) {
      residual.row(k) = traversal.descriptors->row(rows[k]) - predicted.row(k);
    }
    const double spacing = std::abs(frame_s.back() - frame_s.front()) / (used - 1);
    spacing_sum_m += spacing * (used - 1);
    spacing_count += used - 1;
    const int max_lag = std::min(
        used - 1, static_cast<int>(std::ceil(options.max_correlation_length_m /
                                             std::max(spacing, 1e-6))));
    if (static_cast<int>(lag_dot.size()) < max_lag + 1) lag_dot.resize(max_lag + 1, 0.0);
    residual_energy += residual.cast<double>().squaredNorm() / used;
    for (int lag = 1; lag <= max_lag; ++lag) {
      const double dot =
          (residual.topRows(used - lag).cast<double>().array() *
           residual.bottomRows(used - lag).cast<double>().array())
              .sum();
      lag_dot[lag] += dot / (used - lag);
    }
  }
  if (count < 8) {
    return absl::InvalidArgumentError(
        absl::StrCat("calibration needs at least 8 frames on the map (within ",
                     options.max_lateral_m, " m of the route), got ", count));
  }
  const double mean = sum_e / count;
  const double variance = std::max(0.0, sum_e_sq / count - mean * mean);
  if (!(mean > 0.0) || !(variance > 0.0)) {
    return absl::FailedPreconditionError(
        "calibration: the residuals at the frames' places do not vary (mean or variance 0)");
  }
  ObservationCalibration calibration;
  calibration.dof = 2.0 * mean * mean / variance;
  calibration.sigma_obs = std::sqrt(variance / (2.0 * mean));
  const MixtureFit corridor =
      FitHalfNormalAndUniform(lateral_m, options.max_lateral_m, options.corridor_floor_m);
  calibration.corridor_sigma_m = corridor.sigma;
  calibration.corridor_outlier_fraction = corridor.outlier_fraction;
  if (turn_mismatch_rad.size() >= 8) {
    const MixtureFit turn =
        FitHalfNormalAndUniform(turn_mismatch_rad, std::numbers::pi, options.turn_floor_rad);
    calibration.turn_sigma_rad = turn.sigma;
    calibration.turn_outlier_fraction = turn.outlier_fraction;
  }
  calibration.residual_sq_near = mean;
  calibration.residual_ratio_near = sum_ratio / count;
  // L_c: the first lag whose autocorrelation is below 1/e.
  const double mean_spacing_m = spacing_count > 0 ? spacing_sum_m / spacing_count : 0.0;
  calibration.correlation_length_m = options.max_correlation_length_m;
  for (size_t lag = 1; lag < lag_dot.size(); ++lag) {
    if (residual_energy > 0.0 && lag_dot[lag] / residual_energy < std::exp(-1.0)) {
      calibration.correlation_length_m =
          std::min(options.max_correlation_length_m, static_cast<double>(lag) * mean_spacing_m);
      break;
    }
  }
  calibration.num_frames = count;
  return calibration;
}

LikelihoodParameters Calibrated(LikelihoodParameters parameters,
                                const ObservationCalibration& calibration) {
  parameters.sigma_obs = calibration.sigma_obs;
  parameters.dof = calibration.dof;
  parameters.corridor_sigma_m = calibration.corridor_sigma_m;
  parameters.corridor_outlier_fraction = calibration.corridor_outlier_fraction;
  parameters.turn_sigma_rad = calibration.turn_sigma_rad;
  parameters.turn_outlier_fraction = calibration.turn_outlier_fraction;
  parameters.correlation_length_m = calibration.correlation_length_m;
  return parameters;
}

}  // namespace flatvpr::mcl
