#include "core/mcl/localizer.h"

#include <utility>

namespace flatvpr::mcl {
namespace {

constexpr double kGridParticleMinWeight = 1e-7;

LocalizerStats FromMcl(const MclUpdateStats& stats) {
  return {stats.estimate, stats.effective_sample_size, stats.num_particles,
          stats.resampled, stats.num_injected, stats.log_mean_likelihood};
}

LocalizerStats FromGrid(const RouteGridFilter& grid, const RouteGridUpdateStats& stats) {
  double sum_sq = 0.0;
  for (int r : {1, -1}) {
    for (int i = 0; i < grid.num_cells(); ++i) sum_sq += grid.probability(i, r) * grid.probability(i, r);
  }
  LocalizerStats out;
  out.estimate = stats.estimate;
  out.effective_sample_size = sum_sq > 0.0 ? 1.0 / sum_sq : 0.0;
  out.num_particles = 2 * grid.num_cells();
  out.log_mean_likelihood = stats.log_mean_likelihood;
  return out;
}

}  // namespace

void Localizer::InitializeGlobal(double heading_rad) {
  if (auto* mcl = std::get_if<MonteCarloLocalizer>(&filter_)) {
    mcl->InitializeGlobal(heading_rad);
  } else {
    std::get<RouteGridFilter>(filter_).InitializeGlobal();
  }
}

absl::Status Localizer::InitializeGaussian(const Pose2& mean, const Eigen::Matrix3d& covariance) {
  return std::visit([&](auto& f) { return f.InitializeGaussian(mean, covariance); }, filter_);
}

absl::StatusOr<LocalizerStats> Localizer::Predict(const Pose2& odometry_increment) {
  if (auto* mcl = std::get_if<MonteCarloLocalizer>(&filter_)) {
    absl::StatusOr<MclUpdateStats> stats = mcl->Predict(odometry_increment);
    if (!stats.ok()) return stats.status();
    return FromMcl(*stats);
  }
  RouteGridFilter& grid = std::get<RouteGridFilter>(filter_);
  absl::StatusOr<RouteGridUpdateStats> stats = grid.Predict(odometry_increment);
  if (!stats.ok()) return stats.status();
  return FromGrid(grid, *stats);
}

absl::StatusOr<LocalizerStats> Localizer::Correct(const Eigen::VectorXf& z_obs) {
  if (auto* mcl = std::get_if<MonteCarloLocalizer>(&filter_)) {
    absl::StatusOr<MclUpdateStats> stats = mcl->Correct(z_obs);
    if (!stats.ok()) return stats.status();
    return FromMcl(*stats);
  }
  RouteGridFilter& grid = std::get<RouteGridFilter>(filter_);
  absl::StatusOr<RouteGridUpdateStats> stats = grid.Correct(z_obs);
  if (!stats.ok()) return stats.status();
  return FromGrid(grid, *stats);
}

void Localizer::SetHeading(double heading_rad) {
  if (auto* mcl = std::get_if<MonteCarloLocalizer>(&filter_)) mcl->SetHeading(heading_rad);
}

LocalizerStats Localizer::Current() const {
  if (const auto* mcl = std::get_if<MonteCarloLocalizer>(&filter_)) {
    MclUpdateStats stats;
    stats.num_particles = mcl->num_particles();
    double sum_sq = 0.0;
    for (const Particle& p : mcl->Particles()) sum_sq += p.weight * p.weight;
    stats.effective_sample_size = sum_sq > 0.0 ? 1.0 / sum_sq : 0.0;
    stats.estimate = mcl->Estimate();
    return FromMcl(stats);
  }
  const RouteGridFilter& grid = std::get<RouteGridFilter>(filter_);
  RouteGridUpdateStats stats;
  stats.estimate = grid.Estimate();
  return FromGrid(grid, stats);
}

std::vector<Particle> Localizer::Particles() const {
  if (const auto* mcl = std::get_if<MonteCarloLocalizer>(&filter_)) return mcl->Particles();
  return std::get<RouteGridFilter>(filter_).Cells(kGridParticleMinWeight);
}

}  // namespace flatvpr::mcl
