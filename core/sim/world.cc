#include "core/sim/world.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace flatvpr::sim {
namespace {

constexpr double kPi = std::numbers::pi;

// Tags that separate the random streams of the generator's parts.
enum StreamTag : uint64_t {
  kRouteStream = 1,
  kLandmarkStream = 2,
  kWorldSessionStream = 3,
  kSessionStream = 4,
  kFrameNoiseStream = 5,
  kOdometryStream = 6,
  kVehicleStream = 7,
};

// SplitMix64 finaliser (Steele, Lea, Flood, "Fast splittable pseudorandom
// number generators", OOPSLA 2014): a bijective 64-bit mixer.
uint64_t Mix64(uint64_t z) {
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

uint64_t StreamSeed(uint64_t seed, uint64_t tag, uint64_t a = 0, uint64_t b = 0) {
  uint64_t h = Mix64(seed ^ 0x9e3779b97f4a7c15ULL);
  h = Mix64(h ^ (tag * 0x9e3779b97f4a7c15ULL));
  h = Mix64(h ^ (a + 0x632be59bd9b4e019ULL));
  return Mix64(h ^ (b + 0x85157af5ULL));
}

// A small deterministic generator (SplitMix64 sequence). Uniform and normal
// variates are computed here rather than with <random> distributions, whose
// algorithms differ between standard libraries.
class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(seed) {}

  uint64_t Next() {
    state_ += 0x9e3779b97f4a7c15ULL;
    return Mix64(state_);
  }
  // Uniform in [0, 1).
  double Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  // Uniform integer in [lo, hi].
  int UniformInt(int lo, int hi) {
    return lo + static_cast<int>(Next() % static_cast<uint64_t>(hi - lo + 1));
  }
  // Standard normal (Box–Muller; the second variate is kept for the next call).
  double Normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    const double u1 = 1.0 - Uniform();  // (0, 1]
    const double u2 = Uniform();
    const double radius = std::sqrt(-2.0 * std::log(u1));
    spare_ = radius * std::sin(2.0 * kPi * u2);
    has_spare_ = true;
    return radius * std::cos(2.0 * kPi * u2);
  }

 private:
  uint64_t state_;
  bool has_spare_ = false;
  double spare_ = 0.0;
};

double WrapAngle(double angle_rad) {
  angle_rad = std::fmod(angle_rad + kPi, 2.0 * kPi);
  if (angle_rad < 0.0) angle_rad += 2.0 * kPi;
  return angle_rad - kPi;
}

double SmoothStep(double edge0, double edge1, double x) {
  const double t = std::clamp((x - edge0) / (edge1 - edge0), 0.0, 1.0);
  return t * t * (3.0 - 2.0 * t);
}

// 1 below 0.75 * limit, smoothly down to 0 at limit.
double Taper(double x, double limit) { return 1.0 - SmoothStep(0.75 * limit, limit, x); }

Eigen::VectorXf RandomUnitVector(int dim, Rng& rng) {
  Eigen::VectorXf v(dim);
  for (int j = 0; j < dim; ++j) v[j] = static_cast<float>(rng.Normal());
  return v.normalized();
}

// ---------------------------------------------------------------------------
// Dates.

// Days since 1970-01-01 of a proleptic Gregorian date (the era-based civil
// calendar computation).
int64_t DaysFromCivil(int year, int month, int day) {
  year -= month <= 2 ? 1 : 0;
  const int64_t era = (year >= 0 ? year : year - 399) / 400;
  const int64_t year_of_era = year - era * 400;
  const int64_t day_of_year = (153 * (month + (month > 2 ? -3 : 9)) + 2) / 5 + day - 1;
  const int64_t day_of_era = year_of_era * 365 + year_of_era / 4 - year_of_era / 100 + day_of_year;
  return era * 146097 + day_of_era - 719468;
}

struct CivilDate {
  int year;
  int month;
  int day;
};

CivilDate CivilFromDays(int64_t days) {
  days += 719468;
  const int64_t era = (days >= 0 ? days : days - 146096) / 146097;
  const int64_t day_of_era = days - era * 146097;
  const int64_t year_of_era =
      (day_of_era - day_of_era / 1460 + day_of_era / 36524 - day_of_era / 146096) / 365;
  const int64_t day_of_year =
      day_of_era - (365 * year_of_era + year_of_era / 4 - year_of_era / 100);
  const int64_t mp = (5 * day_of_year + 2) / 153;
  const int day = static_cast<int>(day_of_year - (153 * mp + 2) / 5 + 1);
  const int month = static_cast<int>(mp < 10 ? mp + 3 : mp - 9);
  const int year = static_cast<int>(year_of_era + era * 400 + (month <= 2 ? 1 : 0));
  return {year, month, day};
}

std::string SeasonOfMonth(int month) {
  if (month == 12 || month <= 2) return "winter";
  if (month <= 5) return "spring";
  if (month <= 8) return "summer";
  return "autumn";
}

// Leaves: out between 20 April and 30 May, falling between 7 October and
// 16 November (south-east Michigan, where NCLT was recorded).
double FoliageOfDay(int day_of_year) {
  const double d = day_of_year;
  return SmoothStep(110.0, 150.0, d) * (1.0 - SmoothStep(280.0, 320.0, d));
}

// ---------------------------------------------------------------------------
// Route.

struct Point2 {
  double x;
  double y;
};

// Appends samples of the segment from `a` to `b` (excluding `a`) to `route`.
void AppendStraight(Point2 a, Point2 b, double step_m, RouteCentreline* route) {
  const double length = std::hypot(b.x - a.x, b.y - a.y);
  if (length <= 0.0) return;
  const double heading = std::atan2(b.y - a.y, b.x - a.x);
  const int steps = std::max(1, static_cast<int>(std::ceil(length / step_m)));
  for (int k = 1; k <= steps; ++k) {
    const double t = static_cast<double>(k) / steps;
    route->points.push_back({a.x + t * (b.x - a.x), a.y + t * (b.y - a.y), heading});
  }
}

// Appends samples of the arc that starts at `start` with heading
// `heading_rad` and turns by `turn_rad` on a circle of radius `radius_m`.
void AppendArc(Point2 start, double heading_rad, double turn_rad, double radius_m, double step_m,
               RouteCentreline* route) {
  const double sign = turn_rad > 0.0 ? 1.0 : -1.0;
  const Point2 centre{start.x - sign * radius_m * std::sin(heading_rad),
                      start.y + sign * radius_m * std::cos(heading_rad)};
  const int steps =
      std::max(1, static_cast<int>(std::ceil(std::fabs(turn_rad) * radius_m / step_m)));
  for (int k = 1; k <= steps; ++k) {
    const double h = heading_rad + turn_rad * k / steps;
    route->points.push_back({centre.x + sign * radius_m * std::sin(h),
                             centre.y - sign * radius_m * std::cos(h), WrapAngle(h)});
  }
}

// Samples the polyline `nodes` with its corners rounded by arcs.
RouteCentreline RoundedPath(const std::vector<Point2>& nodes, double radius_m, double step_m) {
  RouteCentreline route;
  const double h0 = std::atan2(nodes[1].y - nodes[0].y, nodes[1].x - nodes[0].x);
  route.points.push_back({nodes[0].x, nodes[0].y, h0});
  Point2 cursor = nodes[0];
  for (size_t i = 1; i + 1 < nodes.size(); ++i) {
    const Point2 a = nodes[i - 1], b = nodes[i], c = nodes[i + 1];
    const double h_in = std::atan2(b.y - a.y, b.x - a.x);
    const double h_out = std::atan2(c.y - b.y, c.x - b.x);
    const double turn = WrapAngle(h_out - h_in);
    if (std::fabs(turn) < 1e-9) continue;  // straight through: no corner
    const double tangent = radius_m * std::tan(std::fabs(turn) / 2.0);
    const Point2 arc_start{b.x - tangent * std::cos(h_in), b.y - tangent * std::sin(h_in)};
    AppendStraight(cursor, arc_start, step_m, &route);
    AppendArc(arc_start, h_in, turn, radius_m, step_m, &route);
    cursor = {b.x + tangent * std::cos(h_out), b.y + tangent * std::sin(h_out)};
  }
  AppendStraight(cursor, nodes.back(), step_m, &route);
  route.s_m.resize(route.points.size());
  route.s_m[0] = 0.0;
  for (size_t k = 1; k < route.points.size(); ++k) {
    route.s_m[k] = route.s_m[k - 1] + std::hypot(route.points[k].x_m - route.points[k - 1].x_m,
                                                 route.points[k].y_m - route.points[k - 1].y_m);
  }
  return route;
}

// Cuts `route` at arc length `length_m` (which must not exceed its length).
void Truncate(double length_m, RouteCentreline* route) {
  const auto it = std::lower_bound(route->s_m.begin(), route->s_m.end(), length_m);
  const size_t k = static_cast<size_t>(it - route->s_m.begin());
  if (k >= route->s_m.size()) return;
  const Pose2 a = route->points[k - 1], b = route->points[k];
  const double t = (length_m - route->s_m[k - 1]) / (route->s_m[k] - route->s_m[k - 1]);
  route->points.resize(k);
  route->s_m.resize(k);
  route->points.push_back({a.x_m + t * (b.x_m - a.x_m), a.y_m + t * (b.y_m - a.y_m), b.theta_rad});
  route->s_m.push_back(length_m);
}

// A random drive on a jittered grid of streets, long enough for the route.
RouteCentreline GenerateRoute(const WorldOptions& options) {
  Rng rng(StreamSeed(options.seed, kRouteStream));
  const int n = options.grid_lines;
  std::vector<double> xs(n), ys(n);
  xs[0] = ys[0] = 0.0;
  for (int k = 1; k < n; ++k)
    xs[k] = xs[k - 1] + rng.Uniform(options.block_min_m, options.block_max_m);
  for (int k = 1; k < n; ++k)
    ys[k] = ys[k - 1] + rng.Uniform(options.block_min_m, options.block_max_m);

  constexpr std::array<std::array<int, 2>, 4> kDirections = {{{1, 0}, {0, 1}, {-1, 0}, {0, -1}}};
  auto inside = [n](int i, int j) { return i >= 0 && j >= 0 && i < n && j < n; };
  int i = rng.UniformInt(0, n - 1), j = rng.UniformInt(0, n - 1);
  int dir = rng.UniformInt(0, 3);
  while (!inside(i + kDirections[dir][0], j + kDirections[dir][1])) dir = (dir + 1) % 4;

  std::vector<Point2> nodes = {{xs[i], ys[j]}};
  // The rounded route is shorter than the polyline by 2T - rφ per corner.
  const double corner_loss = options.turn_radius_m * (2.0 - kPi / 2.0);
  double polyline_m = 0.0;
  int corners = 0;
  while (true) {
    i += kDirections[dir][0];
    j += kDirections[dir][1];
    polyline_m += std::hypot(xs[i] - nodes.back().x, ys[j] - nodes.back().y);
    nodes.push_back({xs[i], ys[j]});
    if (polyline_m - corners * corner_loss > options.route_length_m + 1.0) break;
    // Next direction: straight, left or right (never back), staying on the grid.
    const std::array<int, 3> choices = {dir, (dir + 1) % 4, (dir + 3) % 4};
    const std::array<double, 3> weights = {options.straight_probability,
                                           (1.0 - options.straight_probability) / 2.0,
                                           (1.0 - options.straight_probability) / 2.0};
    std::array<double, 3> valid_weights{};
    double total = 0.0;
    for (int c = 0; c < 3; ++c) {
      const int d = choices[c];
      if (inside(i + kDirections[d][0], j + kDirections[d][1])) valid_weights[c] = weights[c];
      total += valid_weights[c];
    }
    if (total <= 0.0) {  // only turns are possible but have zero weight
      for (int c = 1; c < 3; ++c) {
        const int d = choices[c];
        valid_weights[c] = inside(i + kDirections[d][0], j + kDirections[d][1]) ? 1.0 : 0.0;
        total += valid_weights[c];
      }
    }
    double pick = rng.Uniform() * total;
    int chosen = 0;
    for (int c = 0; c < 3; ++c) {
      if (valid_weights[c] <= 0.0) continue;
      chosen = c;
      if (pick < valid_weights[c]) break;
      pick -= valid_weights[c];
    }
    if (chosen != 0) ++corners;
    dir = choices[chosen];
  }
  RouteCentreline route = RoundedPath(nodes, options.turn_radius_m, /*step_m=*/0.25);
  Truncate(options.route_length_m, &route);
  return route;
}

// Position and heading of the centreline at arc length `s_m` (clamped).
Pose2 RouteAt(const RouteCentreline& route, double s_m) {
  s_m = std::clamp(s_m, 0.0, route.length_m());
  const auto it = std::upper_bound(route.s_m.begin(), route.s_m.end(), s_m);
  const size_t k =
      std::clamp<size_t>(static_cast<size_t>(it - route.s_m.begin()), 1, route.s_m.size() - 1);
  const double span = route.s_m[k] - route.s_m[k - 1];
  const double t = span > 0.0 ? (s_m - route.s_m[k - 1]) / span : 0.0;
  const Pose2 a = route.points[k - 1], b = route.points[k];
  return {a.x_m + t * (b.x_m - a.x_m), a.y_m + t * (b.y_m - a.y_m),
          WrapAngle(a.theta_rad + t * WrapAngle(b.theta_rad - a.theta_rad))};
}

// Uniform grid of item indices over the plane, for radius look-ups.
class SpatialGrid {
 public:
  SpatialGrid(const std::vector<Point2>& points, double cell_m) : cell_m_(cell_m) {
    min_x_ = min_y_ = 1e300;
    double max_x = -1e300, max_y = -1e300;
    for (const Point2& p : points) {
      min_x_ = std::min(min_x_, p.x);
      min_y_ = std::min(min_y_, p.y);
      max_x = std::max(max_x, p.x);
      max_y = std::max(max_y, p.y);
    }
    if (points.empty()) min_x_ = min_y_ = max_x = max_y = 0.0;
    cols_ = static_cast<int>((max_x - min_x_) / cell_m_) + 1;
    rows_ = static_cast<int>((max_y - min_y_) / cell_m_) + 1;
    cells_.resize(static_cast<size_t>(cols_) * rows_);
    for (size_t k = 0; k < points.size(); ++k) {
      cells_[CellIndex(CellOf(points[k].x, min_x_), CellOf(points[k].y, min_y_))].push_back(
          static_cast<int>(k));
    }
  }

  // Calls visit(index) for every item in the cells overlapping the square of
  // half-side `radius_m` around (x, y); the caller checks the exact distance.
  template <typename Visit>
  void ForEachNear(double x, double y, double radius_m, Visit&& visit) const {
    const int c0 = std::max(0, CellOf(x - radius_m, min_x_));
    const int c1 = std::min(cols_ - 1, CellOf(x + radius_m, min_x_));
    const int r0 = std::max(0, CellOf(y - radius_m, min_y_));
    const int r1 = std::min(rows_ - 1, CellOf(y + radius_m, min_y_));
    for (int r = r0; r <= r1; ++r) {
      for (int c = c0; c <= c1; ++c) {
        for (const int index : cells_[CellIndex(c, r)]) visit(index);
      }
    }
  }

 private:
  int CellOf(double v, double origin) const {
    return static_cast<int>(std::floor((v - origin) / cell_m_));
  }
  size_t CellIndex(int c, int r) const { return static_cast<size_t>(r) * cols_ + c; }

  double cell_m_;
  double min_x_, min_y_;
  int cols_ = 1, rows_ = 1;
  std::vector<std::vector<int>> cells_;
};

// ---------------------------------------------------------------------------
// Landmarks.

struct LandmarkModel {
  Landmark truth;
  double strength = 1.0;
  double facing_rad = 0.0;
  Eigen::VectorXf front;       // u_l
  Eigen::VectorXf back;        // v_l
  Eigen::VectorXf bare_front;  // trees without leaves
  Eigen::VectorXf bare_back;
};

std::vector<LandmarkModel> GenerateLandmarks(const WorldOptions& options,
                                             const RouteCentreline& route,
                                             const std::vector<uint8_t>& revisited) {
  Rng rng(StreamSeed(options.seed, kLandmarkStream));
  const int dim = options.descriptor_dim;
  std::vector<LandmarkModel> landmarks;
  for (const double side : {1.0, -1.0}) {
    double s = rng.Uniform(0.0, options.landmark_spacing_max_m);
    while (s < route.length_m()) {
      const double spacing =
          rng.Uniform(options.landmark_spacing_min_m, options.landmark_spacing_max_m);
      // Every draw happens whether or not the landmark is kept, so that the
      // stream stays aligned.
      const double class_draw = rng.Uniform();
      const double offset_draw = rng.Uniform();
      const double along_m = rng.Uniform(-3.0, 3.0);
      const double strength_jitter = std::exp(0.3 * rng.Normal());
      const double facing_jitter = rng.Uniform(-0.3, 0.3);
      const double random_facing = rng.Uniform(-kPi, kPi);
      LandmarkModel lm;
      lm.front = RandomUnitVector(dim, rng);
      lm.back = RandomUnitVector(dim, rng);
      const Eigen::VectorXf r1 = RandomUnitVector(dim, rng);
      const Eigen::VectorXf r2 = RandomUnitVector(dim, rng);

      const size_t sample = static_cast<size_t>(
          std::lower_bound(route.s_m.begin(), route.s_m.end(), s) - route.s_m.begin());
      const bool on_revisit = sample < revisited.size() && revisited[sample];
      if (!on_revisit) {
        double p = class_draw;
        LandmarkClass cls = LandmarkClass::kGround;
        if ((p -= options.building_probability) < 0.0) {
          cls = LandmarkClass::kBuilding;
        } else if ((p -= options.tree_probability) < 0.0) {
          cls = LandmarkClass::kTree;
        } else if ((p -= options.pole_probability) < 0.0) {
          cls = LandmarkClass::kPole;
        } else if ((p -= options.vehicle_probability) < 0.0) {
          cls = LandmarkClass::kVehicle;
        }
        const bool near_road = cls == LandmarkClass::kGround || cls == LandmarkClass::kVehicle;
        const double offset_m =
            near_road
                ? options.near_landmark_offset_min_m +
                      offset_draw *
                          (options.near_landmark_offset_max_m - options.near_landmark_offset_min_m)
                : options.landmark_offset_min_m +
                      offset_draw * (options.landmark_offset_max_m - options.landmark_offset_min_m);
        const Pose2 c = RouteAt(route, s);
        const double nx = -std::sin(c.theta_rad), ny = std::cos(c.theta_rad);
        lm.truth.x_m = c.x_m + side * offset_m * nx + along_m * std::cos(c.theta_rad);
        lm.truth.y_m = c.y_m + side * offset_m * ny + along_m * std::sin(c.theta_rad);
        lm.truth.landmark_class = cls;
        static constexpr std::array<double, 5> kStrength = {1.5, 1.0, 0.5, 0.8, 0.6};
        lm.strength = kStrength[static_cast<int>(cls)] * strength_jitter;
        // Buildings face the road; other landmarks face anywhere.
        lm.facing_rad = cls == LandmarkClass::kBuilding
                            ? WrapAngle(std::atan2(-side * ny, -side * nx) + facing_jitter)
                            : random_facing;
        if (cls == LandmarkClass::kGround) lm.back = lm.front;  // no sides
        if (cls == LandmarkClass::kTree) {
          const float keep = static_cast<float>(options.bare_tree_keep);
          const float fresh = std::sqrt(1.0f - keep * keep);
          lm.bare_front = (keep * lm.front + fresh * r1).normalized();
          lm.bare_back = (keep * lm.back + fresh * r2).normalized();
        }
        landmarks.push_back(std::move(lm));
      }
      s += spacing;
    }
  }
  return landmarks;
}

// Season-dependent appearance of every landmark for one session.
struct SessionAppearance {
  DescriptorMatrix front;  // L x D
  DescriptorMatrix back;   // L x D
  std::vector<float> strength;
};

SessionAppearance AppearanceForSession(const WorldOptions& options,
                                       const std::vector<LandmarkModel>& landmarks,
                                       const SessionInfo& info, int session_index,
                                       const Eigen::VectorXf& snow_direction) {
  const int dim = options.descriptor_dim;
  const int count = static_cast<int>(landmarks.size());
  SessionAppearance out;
  out.front.resize(count, dim);
  out.back.resize(count, dim);
  out.strength.resize(count);
  const float foliage = static_cast<float>(info.foliage);
  const float snow = static_cast<float>(info.snow);
  for (int l = 0; l < count; ++l) {
    const LandmarkModel& lm = landmarks[l];
    Eigen::VectorXf front = lm.front, back = lm.back;
    float strength = static_cast<float>(lm.strength);
    switch (lm.truth.landmark_class) {
      case LandmarkClass::kTree:
        front = (foliage * lm.front + (1.0f - foliage) * lm.bare_front).normalized();
        back = (foliage * lm.back + (1.0f - foliage) * lm.bare_back).normalized();
        strength *= 0.5f + 0.5f * foliage;  // bare trees occupy less of the view
        break;
      case LandmarkClass::kGround:
        front = ((1.0f - snow) * lm.front + snow * snow_direction).normalized();
        back = front;
        break;
      case LandmarkClass::kVehicle: {
        Rng rng(StreamSeed(options.seed, kVehicleStream, session_index, l));
        if (rng.Uniform() < options.vehicle_presence_probability) {
          front = RandomUnitVector(dim, rng);  // a different vehicle each time
          back = RandomUnitVector(dim, rng);
        } else {
          strength = 0.0f;
        }
        break;
      }
      case LandmarkClass::kBuilding:
      case LandmarkClass::kPole:
        break;
    }
    out.front.row(l) = front.transpose();
    out.back.row(l) = back.transpose();
    out.strength[l] = strength;
  }
  return out;
}

// ---------------------------------------------------------------------------
// The season's conditions of a session dated (year, month, day_of_year),
// drawn from its own stream `rng` in a fixed order (snow, illumination
// strength and direction, gain) that GenerateWorld and
// RenderAlongTrajectories share; the stream goes on with the caller's draws.
struct SeasonConditions {
  Eigen::VectorXf illumination;  // a_season · g_season
  double gain = 0.0;             // κ_season
};

SeasonConditions DrawSeasonConditions(const WorldOptions& options, int month, int day_of_year,
                                      Rng& rng, SessionInfo* info) {
  info->season = SeasonOfMonth(month);
  info->day_of_year = day_of_year;
  info->foliage = FoliageOfDay(info->day_of_year);
  const double snow_draw = rng.Uniform();
  if (info->season == "winter") {
    info->snow = options.snow_min + (1.0 - options.snow_min) * snow_draw;
  } else if (month == 3) {
    info->snow = options.snow_march_max * snow_draw;
  }
  info->illumination = rng.Uniform(options.illumination_min, options.illumination_max);
  SeasonConditions conditions;
  conditions.illumination =
      static_cast<float>(info->illumination) * RandomUnitVector(options.descriptor_dim, rng);
  conditions.gain =
      options.nonlinearity_gain * (1.0 + options.gain_jitter * rng.Uniform(-1.0, 1.0));
  return conditions;
}

// Sessions.

// A smooth function of arc length with values in [-1, 1]: a normalised sum of
// four sinusoids of random amplitude, wavelength and phase.
class SmoothProfile {
 public:
  SmoothProfile(const WorldOptions& options, Rng& rng) {
    for (Wave& wave : waves_) {
      wave.amplitude = rng.Uniform(0.5, 1.0);
      wave.wavenumber =
          2.0 * kPi /
          rng.Uniform(options.profile_wavelength_min_m, options.profile_wavelength_max_m);
      wave.phase = rng.Uniform(0.0, 2.0 * kPi);
      total_ += wave.amplitude;
    }
  }
  double Value(double s_m) const {
    double v = 0.0;
    for (const Wave& wave : waves_)
      v += wave.amplitude * std::sin(wave.wavenumber * s_m + wave.phase);
    return v / total_;
  }
  double Derivative(double s_m) const {
    double v = 0.0;
    for (const Wave& wave : waves_) {
      v += wave.amplitude * wave.wavenumber * std::cos(wave.wavenumber * s_m + wave.phase);
    }
    return v / total_;
  }

 private:
  struct Wave {
    double amplitude, wavenumber, phase;
  };
  std::array<Wave, 4> waves_;
  double total_ = 0.0;
};

struct OccluderEvent {
  int first_frame;
  int num_frames;
  double peak_weight;
  Eigen::VectorXf direction;
};

// The raw descriptor of one frame (see the formulas in world.h).
void RenderDescriptor(const WorldOptions& options, const std::vector<LandmarkModel>& landmarks,
                      const SpatialGrid& grid, const SessionAppearance& appearance,
                      const Pose2& pose, const Eigen::VectorXf& illumination, double gain,
                      const Eigen::VectorXf& occluder, uint64_t noise_seed,
                      Eigen::Ref<Eigen::RowVectorXf> out) {
  const int dim = options.descriptor_dim;
  const double view_max_rad = options.view_max_deg * kPi / 180.0;
  const double view_sigma_rad = options.view_sigma_deg * kPi / 180.0;
  Eigen::VectorXf mixture = Eigen::VectorXf::Zero(dim);
  grid.ForEachNear(pose.x_m, pose.y_m, options.view_range_m, [&](int l) {
    const float strength = appearance.strength[l];
    if (strength <= 0.0f) return;
    const double dx = landmarks[l].truth.x_m - pose.x_m;
    const double dy = landmarks[l].truth.y_m - pose.y_m;
    const double distance = std::hypot(dx, dy);
    if (distance >= options.view_range_m) return;
    const double bearing = WrapAngle(std::atan2(dy, dx) - pose.theta_rad);
    if (std::fabs(bearing) >= view_max_rad) return;
    const double ratio = distance / options.distance_scale_m;
    const double w_dist = Taper(distance, options.view_range_m) / (1.0 + ratio * ratio);
    const double w_view = Taper(std::fabs(bearing), view_max_rad) *
                          std::exp(-0.5 * bearing * bearing / (view_sigma_rad * view_sigma_rad));
    // Azimuth of the camera seen from the landmark, relative to its facing.
    const double aspect = WrapAngle(std::atan2(-dy, -dx) - landmarks[l].facing_rad);
    const double front_share = std::cos(0.5 * aspect) * std::cos(0.5 * aspect);
    const double weight = strength * w_dist * w_view;
    mixture += static_cast<float>(weight * front_share) * appearance.front.row(l).transpose();
    mixture +=
        static_cast<float>(weight * (1.0 - front_share)) * appearance.back.row(l).transpose();
  });
  const float mixture_norm = mixture.norm();
  Eigen::VectorXf x = illumination + occluder;
  if (mixture_norm > 1e-12f) x += mixture / mixture_norm;
  x.normalize();
  const float scale = static_cast<float>(gain * std::sqrt(static_cast<double>(dim)));
  Eigen::VectorXf h = (scale * x).array().tanh().matrix();
  h.normalize();
  Rng noise(noise_seed);
  const float noise_scale =
      static_cast<float>(options.sensor_noise / std::sqrt(static_cast<double>(dim)));
  for (int j = 0; j < dim; ++j) h[j] += noise_scale * static_cast<float>(noise.Normal());
  out = h.normalized().transpose();
}

std::string FormatDate(const CivilDate& date) {
  return absl::StrCat(absl::Dec(date.year, absl::kZeroPad4), "-",
                      absl::Dec(date.month, absl::kZeroPad2), "-",
                      absl::Dec(date.day, absl::kZeroPad2));
}

}  // namespace

std::vector<uint8_t> RevisitedSamples(const RouteCentreline& route, double radius_m,
                                      double min_gap_m) {
  std::vector<Point2> points;
  points.reserve(route.points.size());
  for (const Pose2& p : route.points) points.push_back({p.x_m, p.y_m});
  const SpatialGrid grid(points, 10.0);
  std::vector<uint8_t> revisited(points.size(), 0);
  for (size_t k = 0; k < points.size(); ++k) {
    grid.ForEachNear(points[k].x, points[k].y, radius_m, [&](int other) {
      if (route.s_m[other] < route.s_m[k] - min_gap_m &&
          std::hypot(points[other].x - points[k].x, points[other].y - points[k].y) <= radius_m) {
        revisited[k] = 1;
      }
    });
  }
  return revisited;
}

absl::Status WorldOptions::Validate() const {
  auto fail = [](absl::string_view what) {
    return absl::InvalidArgumentError(absl::StrCat("WorldOptions: ", what));
  };
  auto in_unit = [](double v) { return v >= 0.0 && v <= 1.0; };
  if (!(route_length_m >= 50.0)) return fail("route_length_m must be >= 50");
  if (grid_lines < 2) return fail("grid_lines must be >= 2");
  if (!(block_min_m > 0.0 && block_min_m <= block_max_m))
    return fail("need 0 < block_min_m <= block_max_m");
  if (!(turn_radius_m > 0.0 && 2.0 * turn_radius_m < block_min_m)) {
    return fail("need 0 < turn_radius_m < block_min_m / 2");
  }
  if (!in_unit(straight_probability)) return fail("straight_probability must be in [0, 1]");
  if (num_sessions < 1 || num_sessions > 1000) return fail("num_sessions must be in [1, 1000]");
  if (!(frame_spacing_mean_m > 0.0)) return fail("frame_spacing_mean_m must be > 0");
  if (!(frame_spacing_variation_m >= 0.0 && frame_spacing_variation_m < frame_spacing_mean_m)) {
    return fail("need 0 <= frame_spacing_variation_m < frame_spacing_mean_m");
  }
  if (!(frame_period_s > 0.0)) return fail("frame_period_s must be > 0");
  if (!(lateral_offset_mean_max_m >= 0.0 && lateral_offset_variation_m >= 0.0)) {
    return fail("lateral offsets must be >= 0");
  }
  if (!(profile_wavelength_min_m > 0.0 && profile_wavelength_min_m <= profile_wavelength_max_m)) {
    return fail("need 0 < profile_wavelength_min_m <= profile_wavelength_max_m");
  }
  if (num_sessions_with_gap < 0 || num_sessions_with_gap > num_sessions - 1) {
    return fail("num_sessions_with_gap must be in [0, num_sessions - 1]");
  }
  if (num_sessions_with_gap > 0 &&
      !(gap_min_m > 0.0 && gap_min_m <= gap_max_m && gap_max_m <= 0.5 * route_length_m)) {
    return fail("need 0 < gap_min_m <= gap_max_m <= route_length_m / 2");
  }
  if (!(landmark_spacing_min_m > 0.0 && landmark_spacing_min_m <= landmark_spacing_max_m)) {
    return fail("need 0 < landmark_spacing_min_m <= landmark_spacing_max_m");
  }
  if (!(landmark_offset_min_m >= 0.0 && landmark_offset_min_m <= landmark_offset_max_m)) {
    return fail("need 0 <= landmark_offset_min_m <= landmark_offset_max_m");
  }
  if (!(near_landmark_offset_min_m >= 0.0 &&
        near_landmark_offset_min_m <= near_landmark_offset_max_m)) {
    return fail("need 0 <= near_landmark_offset_min_m <= near_landmark_offset_max_m");
  }
  if (!in_unit(building_probability) || !in_unit(tree_probability) || !in_unit(pole_probability) ||
      !in_unit(vehicle_probability) ||
      building_probability + tree_probability + pole_probability + vehicle_probability > 1.0) {
    return fail("class probabilities must be in [0, 1] and sum to at most 1");
  }
  if (!in_unit(bare_tree_keep)) return fail("bare_tree_keep must be in [0, 1]");
  if (!in_unit(vehicle_presence_probability))
    return fail("vehicle_presence_probability must be in [0, 1]");
  if (descriptor_dim < 2 || descriptor_dim > 65536)
    return fail("descriptor_dim must be in [2, 65536]");
  if (!(view_range_m > 0.0)) return fail("view_range_m must be > 0");
  if (!(distance_scale_m > 0.0)) return fail("distance_scale_m must be > 0");
  if (!(view_sigma_deg > 0.0)) return fail("view_sigma_deg must be > 0");
  if (!(view_max_deg > 0.0 && view_max_deg <= 180.0))
    return fail("view_max_deg must be in (0, 180]");
  if (!(nonlinearity_gain > 0.0)) return fail("nonlinearity_gain must be > 0");
  if (!(gain_jitter >= 0.0 && gain_jitter < 1.0)) return fail("gain_jitter must be in [0, 1)");
  if (!(sensor_noise >= 0.0)) return fail("sensor_noise must be >= 0");
  if (!(illumination_min >= 0.0 && illumination_min <= illumination_max)) {
    return fail("need 0 <= illumination_min <= illumination_max");
  }
  if (!in_unit(snow_min) || !in_unit(snow_march_max)) return fail("snow levels must be in [0, 1]");
  if (!(occluder_frame_fraction >= 0.0 && occluder_frame_fraction < 1.0)) {
    return fail("occluder_frame_fraction must be in [0, 1)");
  }
  if (occluder_min_frames < 1 || occluder_min_frames > occluder_max_frames) {
    return fail("need 1 <= occluder_min_frames <= occluder_max_frames");
  }
  if (!(occluder_max_weight >= 0.0)) return fail("occluder_max_weight must be >= 0");
  if (!(odometry_translation_noise >= 0.0 && odometry_heading_noise_deg_per_m >= 0.0)) {
    return fail("odometry noise must be >= 0");
  }
  return absl::OkStatus();
}

absl::StatusOr<World> GenerateWorld(const WorldOptions& options) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  World world;
  world.options = options;
  world.route = GenerateRoute(options);
  const RouteCentreline& route = world.route;
  const double length_m = route.length_m();

  const std::vector<uint8_t> revisited =
      RevisitedSamples(route, /*radius_m=*/5.0, /*min_gap_m=*/50.0);
  double revisited_m = 0.0;
  for (size_t k = 1; k < revisited.size(); ++k) {
    if (revisited[k]) revisited_m += route.s_m[k] - route.s_m[k - 1];
  }
  world.revisited_fraction = revisited_m / length_m;

  const std::vector<LandmarkModel> landmarks = GenerateLandmarks(options, route, revisited);
  std::vector<Point2> landmark_points;
  for (const LandmarkModel& lm : landmarks) {
    world.landmarks.push_back(lm.truth);
    landmark_points.push_back({lm.truth.x_m, lm.truth.y_m});
  }
  const SpatialGrid grid(landmark_points, 20.0);

  // World-level draws: the snow direction and which sessions skip a stretch
  // (never session 0, which always drives the whole route).
  Rng world_rng(StreamSeed(options.seed, kWorldSessionStream));
  const Eigen::VectorXf snow_direction = RandomUnitVector(options.descriptor_dim, world_rng);
  std::vector<int> candidates;
  for (int k = 1; k < options.num_sessions; ++k) candidates.push_back(k);
  std::vector<uint8_t> has_gap(options.num_sessions, 0);
  for (int g = 0; g < options.num_sessions_with_gap; ++g) {
    const int pick = world_rng.UniformInt(g, static_cast<int>(candidates.size()) - 1);
    std::swap(candidates[g], candidates[pick]);
    has_gap[candidates[g]] = 1;
  }

  // Session dates: evenly spread over 450 days from 2012-01-08, the span of
  // NCLT's 2012-01-08 .. 2013-04-05 recordings.
  const int64_t first_day = DaysFromCivil(2012, 1, 8);
  const double step_days = options.num_sessions > 1 ? 450.0 / (options.num_sessions - 1) : 0.0;

  for (int k = 0; k < options.num_sessions; ++k) {
    Rng rng(StreamSeed(options.seed, kSessionStream, k));
    const int64_t day = first_day + static_cast<int64_t>(std::lround(k * step_days));
    const CivilDate date = CivilFromDays(day);
    SessionInfo info;
    const SeasonConditions conditions = DrawSeasonConditions(
        options, date.month, static_cast<int>(day - DaysFromCivil(date.year, 1, 1)), rng, &info);
    const Eigen::VectorXf& illumination = conditions.illumination;
    const double gain = conditions.gain;
    const SmoothProfile speed_profile(options, rng);
    const SmoothProfile offset_profile(options, rng);
    const double mean_offset_m =
        rng.Uniform(-options.lateral_offset_mean_max_m, options.lateral_offset_mean_max_m);
    const double gap_length_m = rng.Uniform(options.gap_min_m, options.gap_max_m);
    const double gap_start_draw = rng.Uniform();
    if (has_gap[k]) {
      const double lo = 0.15 * length_m;
      const double hi = std::max(lo, 0.85 * length_m - gap_length_m);
      info.gap_start_m = lo + (hi - lo) * gap_start_draw;
      info.gap_end_m = info.gap_start_m + gap_length_m;
    }
    const double start_time_s =
        static_cast<double>(day) * 86400.0 + 14.0 * 3600.0 + rng.Uniform(0.0, 7200.0);

    // Frames: spacing varies smoothly with arc length; a gap is jumped over
    // (the robot drove elsewhere for the time it takes to cover it).
    Session session;
    session.name = FormatDate(date);
    auto spacing_at = [&](double s) {
      return options.frame_spacing_mean_m +
             options.frame_spacing_variation_m * speed_profile.Value(s);
    };
    double s = rng.Uniform() * spacing_at(0.0);
    double t = start_time_s;
    while (s <= length_m) {
      if (has_gap[k] && s >= info.gap_start_m && s < info.gap_end_m) {
        t += (info.gap_end_m - s) / options.frame_spacing_mean_m * options.frame_period_s;
        s = info.gap_end_m;
        if (s > length_m) break;
      }
      const Pose2 c = RouteAt(route, s);
      const double offset =
          mean_offset_m + options.lateral_offset_variation_m * offset_profile.Value(s);
      const double offset_slope = options.lateral_offset_variation_m * offset_profile.Derivative(s);
      session.poses.push_back({c.x_m - offset * std::sin(c.theta_rad),
                               c.y_m + offset * std::cos(c.theta_rad),
                               WrapAngle(c.theta_rad + std::atan(offset_slope))});
      session.timestamps_s.push_back(t);
      info.route_s_m.push_back(s);
      info.lateral_m.push_back(offset);
      s += spacing_at(s);
      t += options.frame_period_s;
    }
    const int num_frames = session.num_frames();

    // Transient occluders: a fixed number of events covering about
    // occluder_frame_fraction of the frames, each fading in and out.
    std::vector<OccluderEvent> events;
    const double mean_event_frames =
        0.5 * (options.occluder_min_frames + options.occluder_max_frames);
    const int num_events = static_cast<int>(
        std::lround(options.occluder_frame_fraction * num_frames / mean_event_frames));
    for (int e = 0; e < num_events; ++e) {
      OccluderEvent event;
      event.num_frames = rng.UniformInt(options.occluder_min_frames, options.occluder_max_frames);
      event.first_frame = rng.UniformInt(0, std::max(0, num_frames - event.num_frames));
      event.peak_weight = rng.Uniform(0.3, 1.0) * options.occluder_max_weight;
      event.direction = RandomUnitVector(options.descriptor_dim, rng);
      events.push_back(std::move(event));
    }
    info.occluded.assign(num_frames, 0);
    std::vector<Eigen::VectorXf> occluder(num_frames,
                                          Eigen::VectorXf::Zero(options.descriptor_dim));
    for (const OccluderEvent& event : events) {
      for (int f = 0; f < event.num_frames && event.first_frame + f < num_frames; ++f) {
        const double w = event.peak_weight * std::sin(kPi * (f + 0.5) / event.num_frames);
        occluder[event.first_frame + f] += static_cast<float>(w) * event.direction;
        info.occluded[event.first_frame + f] = 1;
      }
    }

    const SessionAppearance appearance =
        AppearanceForSession(options, landmarks, info, k, snow_direction);
    session.descriptors.resize(num_frames, options.descriptor_dim);
#pragma omp parallel for schedule(static)
    for (int f = 0; f < num_frames; ++f) {
      RenderDescriptor(options, landmarks, grid, appearance, session.poses[f], illumination, gain,
                       occluder[f], StreamSeed(options.seed, kFrameNoiseStream, k, f),
                       session.descriptors.row(f));
    }

    // Odometry: the true relative motion plus noise whose variance grows
    // linearly with the distance travelled (a per-metre random walk).
    session.odometry.resize(num_frames);
    session.odometry[0] = Pose2{};
    const double heading_noise_rad = options.odometry_heading_noise_deg_per_m * kPi / 180.0;
    for (int f = 1; f < num_frames; ++f) {
      const Pose2& a = session.poses[f - 1];
      const Pose2& b = session.poses[f];
      const double dx = b.x_m - a.x_m, dy = b.y_m - a.y_m;
      const double cos_a = std::cos(a.theta_rad), sin_a = std::sin(a.theta_rad);
      const double distance = std::hypot(dx, dy);
      const double sqrt_distance = std::sqrt(distance);  // sqrt(metres)
      Rng odo(StreamSeed(options.seed, kOdometryStream, k, f));
      const double translation_sigma = options.odometry_translation_noise * sqrt_distance;
      session.odometry[f] = Pose2{
          cos_a * dx + sin_a * dy + translation_sigma * odo.Normal(),
          -sin_a * dx + cos_a * dy + translation_sigma * odo.Normal(),
          WrapAngle(b.theta_rad - a.theta_rad + heading_noise_rad * sqrt_distance * odo.Normal())};
    }

    world.season_labels.push_back(absl::StrCat(session.name, " ", info.season));
    world.sessions.push_back(std::move(session));
    world.info.push_back(std::move(info));
  }
  return world;
}

absl::StatusOr<RenderedTrajectories> RenderAlongTrajectories(
    const WorldOptions& options, const std::vector<TrajectorySpec>& trajectories) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  if (trajectories.empty()) return absl::InvalidArgumentError("no trajectory to render");
  RenderedTrajectories out;
  RouteCentreline& route = out.route;
  for (size_t i = 0; i < trajectories.size(); ++i) {
    const TrajectorySpec& spec = trajectories[i];
    if (spec.poses.empty()) {
      return absl::InvalidArgumentError(absl::StrCat("trajectory ", i, " has no pose"));
    }
    if (spec.month < 1 || spec.month > 12 || spec.day < 1 || spec.day > 31) {
      return absl::InvalidArgumentError(absl::StrCat("trajectory ", i, ": date out of range"));
    }
    for (size_t f = 0; f < spec.poses.size(); ++f) {
      const Pose2& p = spec.poses[f];
      if (!std::isfinite(p.x_m) || !std::isfinite(p.y_m) || !std::isfinite(p.theta_rad)) {
        return absl::InvalidArgumentError(
            absl::StrCat("trajectory ", i, " pose ", f, " is not finite"));
      }
      const double s_m = route.points.empty()
                             ? 0.0
                             : route.s_m.back() + std::hypot(p.x_m - route.points.back().x_m,
                                                             p.y_m - route.points.back().y_m);
      route.points.push_back(p);
      route.s_m.push_back(s_m);
    }
  }
  if (!(route.length_m() >= 1.0)) {
    return absl::InvalidArgumentError("the trajectories cover less than 1 m");
  }

  const std::vector<uint8_t> revisited =
      RevisitedSamples(route, /*radius_m=*/5.0, /*min_gap_m=*/50.0);
  const std::vector<LandmarkModel> landmarks = GenerateLandmarks(options, route, revisited);
  std::vector<Point2> landmark_points;
  for (const LandmarkModel& lm : landmarks) {
    out.landmarks.push_back(lm.truth);
    landmark_points.push_back({lm.truth.x_m, lm.truth.y_m});
  }
  const SpatialGrid grid(landmark_points, 20.0);
  Rng world_rng(StreamSeed(options.seed, kWorldSessionStream));
  const Eigen::VectorXf snow_direction = RandomUnitVector(options.descriptor_dim, world_rng);
  const Eigen::VectorXf no_occluder = Eigen::VectorXf::Zero(options.descriptor_dim);

  for (size_t i = 0; i < trajectories.size(); ++i) {
    const TrajectorySpec& spec = trajectories[i];
    const int k = static_cast<int>(i);
    // The season's conditions, drawn in GenerateWorld's order.
    Rng rng(StreamSeed(options.seed, kSessionStream, k));
    SessionInfo info;
    const SeasonConditions conditions = DrawSeasonConditions(
        options, spec.month,
        static_cast<int>(DaysFromCivil(spec.year, spec.month, spec.day) -
                         DaysFromCivil(spec.year, 1, 1)),
        rng, &info);
    const Eigen::VectorXf& illumination = conditions.illumination;
    const double gain = conditions.gain;
    const int num_frames = static_cast<int>(spec.poses.size());
    info.occluded.assign(num_frames, 0);

    const SessionAppearance appearance =
        AppearanceForSession(options, landmarks, info, k, snow_direction);
    DescriptorMatrix descriptors(num_frames, options.descriptor_dim);
#pragma omp parallel for schedule(static)
    for (int f = 0; f < num_frames; ++f) {
      RenderDescriptor(options, landmarks, grid, appearance, spec.poses[f], illumination, gain,
                       no_occluder, StreamSeed(options.seed, kFrameNoiseStream, k, f),
                       descriptors.row(f));
    }
    out.descriptors.push_back(std::move(descriptors));
    out.info.push_back(std::move(info));
  }
  return out;
}

}  // namespace flatvpr::sim
