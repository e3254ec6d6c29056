#include "core/nav/landmark_layer.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/map/route.h"
#include "core/mcl/plane_cells.h"
#include "core/mcl/random.h"

namespace flatvpr::nav {
namespace {

absl::Status OutOfRange(const char* field, double value, const char* range) {
  return absl::InvalidArgumentError(
      absl::StrCat("landmark layer options: ", field, " must be ", range, ", got ", value));
}

bool InUnit(double v) { return v >= 0.0 && v <= 1.0; }

// 1 below `full`, smoothstep down to 0 at `zero` (full < zero).
double Falloff(double x, double full, double zero) {
  if (x <= full) return 1.0;
  if (x >= zero) return 0.0;
  const double t = (x - full) / (zero - full);
  return 1.0 - t * t * (3.0 - 2.0 * t);
}

}  // namespace

absl::Status LandmarkLayerOptions::Validate() const {
  if (!(std::isfinite(pole_spacing_min_m) && pole_spacing_min_m > 0.0 &&
        pole_spacing_max_m >= pole_spacing_min_m && std::isfinite(pole_spacing_max_m))) {
    return absl::InvalidArgumentError(absl::StrCat(
        "landmark layer options: need 0 < pole_spacing_min_m <= pole_spacing_max_m, got ",
        pole_spacing_min_m, " and ", pole_spacing_max_m));
  }
  if (!(std::isfinite(pole_offset_min_m) && pole_offset_min_m >= 0.0 &&
        pole_offset_max_m >= pole_offset_min_m && std::isfinite(pole_offset_max_m))) {
    return absl::InvalidArgumentError(absl::StrCat(
        "landmark layer options: need 0 <= pole_offset_min_m <= pole_offset_max_m, got ",
        pole_offset_min_m, " and ", pole_offset_max_m));
  }
  if (!(std::isfinite(range_sigma_m) && range_sigma_m > 0.0)) {
    return OutOfRange("range_sigma_m", range_sigma_m, "finite and > 0");
  }
  if (!(fov_full_deg >= 0.0 && fov_full_deg < fov_max_deg && fov_max_deg <= 180.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("landmark layer options: need 0 <= fov_full_deg < fov_max_deg <= 180, got ",
                     fov_full_deg, " and ", fov_max_deg));
  }
  if (!InUnit(detectability_min)) {
    return OutOfRange("detectability_min", detectability_min, "in [0, 1]");
  }
  if (!InUnit(snow_loss)) return OutOfRange("snow_loss", snow_loss, "in [0, 1]");
  if (!InUnit(foliage_loss)) return OutOfRange("foliage_loss", foliage_loss, "in [0, 1]");
  if (!(std::isfinite(light_loss) && light_loss >= 0.0)) {
    return OutOfRange("light_loss", light_loss, "finite and >= 0");
  }
  if (!std::isfinite(light_reference)) {
    return OutOfRange("light_reference", light_reference, "finite");
  }
  if (!(min_confidence > 0.0 && min_confidence < 1.0)) {
    return OutOfRange("min_confidence", min_confidence, "in (0, 1)");
  }
  return absl::OkStatus();
}

SeasonConditions ConditionsOf(const sim::SessionInfo& info) {
  return {info.snow, info.foliage, info.illumination};
}

absl::StatusOr<std::vector<Pole>> PlacePoles(const sim::RouteCentreline& route,
                                             const LandmarkLayerOptions& options) {
  if (absl::Status status = options.Validate(); !status.ok()) return status;
  mcl::Rng rng(options.seed);
  std::vector<Pole> poles;
  // Placed poles by square of edge spacing_min / 2 (the revisit rule's radius).
  const double radius = 0.5 * options.pole_spacing_min_m;
  const double inv_cell = 1.0 / radius;
  std::vector<std::pair<uint64_t, int>> placed;  // kept sorted
  const auto near_placed = [&](double x, double y) {
    const uint64_t own = mcl::CellKeyOf(x, y, inv_cell);
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        const uint64_t key = mcl::CellKey(mcl::CellX(own) + dx, mcl::CellY(own) + dy);
        auto it = std::lower_bound(placed.begin(), placed.end(), std::make_pair(key, -1));
        for (; it != placed.end() && it->first == key; ++it) {
          const Pole& p = poles[it->second];
          if (std::hypot(p.x_m - x, p.y_m - y) < radius) return true;
        }
      }
    }
    return false;
  };
  // The world's revisit rule: no pole where the route passes within 5 m of a
  // part driven more than 50 m earlier.
  const std::vector<uint8_t> revisited = sim::RevisitedSamples(route, 5.0, 50.0);
  size_t k = 0;
  for (double s = rng.Uniform(0.0, options.pole_spacing_max_m); s <= route.length_m();
       s += rng.Uniform(options.pole_spacing_min_m, options.pole_spacing_max_m)) {
    while (k + 1 < route.s_m.size() && route.s_m[k + 1] <= s) ++k;
    const Pose2& at = route.points[k];
    const double side = rng.Uniform() < 0.5 ? 1.0 : -1.0;
    const double offset = rng.Uniform(options.pole_offset_min_m, options.pole_offset_max_m);
    Pole pole;
    pole.x_m = at.x_m - side * offset * std::sin(at.theta_rad);
    pole.y_m = at.y_m + side * offset * std::cos(at.theta_rad);
    pole.detectability = rng.Uniform(options.detectability_min, 1.0);
    pole.foliage_cover = rng.Uniform();
    if (revisited[k] || near_placed(pole.x_m, pole.y_m)) continue;
    const auto entry = std::make_pair(mcl::CellKeyOf(pole.x_m, pole.y_m, inv_cell),
                                      static_cast<int>(poles.size()));
    placed.insert(std::upper_bound(placed.begin(), placed.end(), entry), entry);
    poles.push_back(pole);
  }
  return poles;
}

double PoleConfidence(const Pole& pole, const Pose2& camera, const SeasonConditions& conditions,
                      const LandmarkLayerOptions& options) {
  const double dx = pole.x_m - camera.x_m;
  const double dy = pole.y_m - camera.y_m;
  const double distance_sq = dx * dx + dy * dy;
  const double bearing_deg = std::abs(map::NormalizeAngle(std::atan2(dy, dx) - camera.theta_rad)) *
                             180.0 / std::numbers::pi;
  const double fov = Falloff(bearing_deg, options.fov_full_deg, options.fov_max_deg);
  if (fov == 0.0) return 0.0;
  const double visibility =
      (1.0 - options.snow_loss * conditions.snow) *
      (1.0 - options.foliage_loss * conditions.foliage * pole.foliage_cover) *
      std::clamp(1.0 - options.light_loss * (conditions.illumination - options.light_reference),
                 0.0, 1.0);
  const double range =
      std::exp(-distance_sq / (2.0 * options.range_sigma_m * options.range_sigma_m));
  return pole.detectability * visibility * range * fov;
}

float SessionDetections::Confidence(int frame, int pole) const {
  const auto first = detections.begin() + begin[frame];
  const auto last = detections.begin() + begin[frame + 1];
  const auto it =
      std::lower_bound(first, last, pole, [](const PoleDetection& d, int p) { return d.pole < p; });
  return it != last && it->pole == pole ? it->confidence : 0.0f;
}

absl::StatusOr<SessionDetections> DetectPoles(const std::vector<Pose2>& poses,
                                              const std::vector<Pole>& poles,
                                              const SeasonConditions& conditions,
                                              const LandmarkLayerOptions& options) {
  if (absl::Status status = options.Validate(); !status.ok()) return status;
  if (!InUnit(conditions.snow) || !InUnit(conditions.foliage) ||
      !std::isfinite(conditions.illumination)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "pole detector: season conditions out of range (snow ", conditions.snow, ", foliage ",
        conditions.foliage, " must be in [0, 1]; illumination ", conditions.illumination, ")"));
  }
  for (size_t f = 0; f < poses.size(); ++f) {
    if (!std::isfinite(poses[f].x_m) || !std::isfinite(poses[f].y_m) ||
        !std::isfinite(poses[f].theta_rad)) {
      return absl::InvalidArgumentError(absl::StrCat("pole detector: pose ", f, " is not finite"));
    }
  }
  for (size_t l = 0; l < poles.size(); ++l) {
    if (!std::isfinite(poles[l].x_m) || !std::isfinite(poles[l].y_m)) {
      return absl::InvalidArgumentError(absl::StrCat("pole detector: pole ", l, " is not finite"));
    }
  }
  // No pole beyond this distance reaches min_confidence (ρ, v, w_fov ≤ 1).
  const double reach_m = options.range_sigma_m * std::sqrt(-2.0 * std::log(options.min_confidence));
  const double inv_cell = 1.0 / reach_m;
  std::vector<std::pair<uint64_t, int>> keyed(poles.size());
  for (size_t l = 0; l < poles.size(); ++l) {
    keyed[l] = {mcl::CellKeyOf(poles[l].x_m, poles[l].y_m, inv_cell), static_cast<int>(l)};
  }
  std::sort(keyed.begin(), keyed.end());
  SessionDetections out;
  out.num_poles = static_cast<int>(poles.size());
  out.begin.reserve(poses.size() + 1);
  out.begin.push_back(0);
  std::vector<PoleDetection> frame_detections;
  for (const Pose2& pose : poses) {
    frame_detections.clear();
    const uint64_t own = mcl::CellKeyOf(pose.x_m, pose.y_m, inv_cell);
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        const uint64_t key = mcl::CellKey(mcl::CellX(own) + dx, mcl::CellY(own) + dy);
        auto it = std::lower_bound(keyed.begin(), keyed.end(), std::make_pair(key, -1));
        for (; it != keyed.end() && it->first == key; ++it) {
          const double c = PoleConfidence(poles[it->second], pose, conditions, options);
          if (c >= options.min_confidence) {
            frame_detections.push_back({it->second, static_cast<float>(c)});
          }
        }
      }
    }
    std::sort(frame_detections.begin(), frame_detections.end(),
              [](const PoleDetection& a, const PoleDetection& b) { return a.pole < b.pole; });
    out.detections.insert(out.detections.end(), frame_detections.begin(), frame_detections.end());
    out.begin.push_back(static_cast<int>(out.detections.size()));
  }
  return out;
}

}  // namespace flatvpr::nav
