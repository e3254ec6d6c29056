// One localizer of either kind behind one interface, for callers that let
// the user choose (the Localize stream): Monte Carlo localization
// (monte_carlo_localizer.h) or the route-grid Bayes filter
// (route_grid_filter.h). Each call forwards to the filter and reports the
// same figures for both (for the grid, its cells stand for particles: their
// count, N_eff = 1/Σp², never resampled).
#ifndef FLATVPR_CORE_MCL_LOCALIZER_H_
#define FLATVPR_CORE_MCL_LOCALIZER_H_

#include <Eigen/Core>
#include <memory>
#include <variant>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/mcl/localization_state.h"
#include "core/mcl/monte_carlo_localizer.h"
#include "core/mcl/route_grid_filter.h"

namespace flatvpr::mcl {

// What one call left the localizer as.
struct LocalizerStats {
  LocalizationEstimate estimate;
  double effective_sample_size = 0.0;
  int num_particles = 0;
  bool resampled = false;
  int num_injected = 0;
  double log_mean_likelihood = 0.0;  // observations only
};

class Localizer {
 public:
  explicit Localizer(MonteCarloLocalizer filter) : filter_(std::move(filter)) {}
  explicit Localizer(RouteGridFilter filter) : filter_(std::move(filter)) {}

  // MCL: InitializeGlobal(heading_rad); the grid ignores the heading.
  void InitializeGlobal(double heading_rad);
  absl::Status InitializeGaussian(const Pose2& mean, const Eigen::Matrix3d& covariance);
  absl::StatusOr<LocalizerStats> Predict(const Pose2& odometry_increment);
  absl::StatusOr<LocalizerStats> Correct(const Eigen::VectorXf& z_obs);
  // MCL's shared heading ψ; ignored by the grid and with estimated headings.
  void SetHeading(double heading_rad);

  LocalizerStats Current() const;
  // MCL's particles, or the grid's cells holding ≥ 1e-7 of the mass.
  std::vector<Particle> Particles() const;

 private:
  std::variant<MonteCarloLocalizer, RouteGridFilter> filter_;
};

}  // namespace flatvpr::mcl

#endif  // FLATVPR_CORE_MCL_LOCALIZER_H_
