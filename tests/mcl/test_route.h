// A small hand-made route for the MCL tests: three legs
// (0, 0) → (200, 0) → (200, 150) → (50, 150), 550 m, with anchors every
// `anchor_spacing_m` and seeded random unit descriptors (distinct places).
#ifndef FLATVPR_TESTS_MCL_TEST_ROUTE_H_
#define FLATVPR_TESTS_MCL_TEST_ROUTE_H_

#include <gtest/gtest.h>

#include <Eigen/Core>
#include <cmath>
#include <random>
#include <utility>
#include <vector>

#include "core/map/route.h"
#include "core/map/sparse_map.h"

namespace flatvpr::mcl::testing {

// The polyline's vertices; `arc_scale` > 1 stretches the vertices' arc
// lengths (as on a simplified polyline, whose vertices keep the longer
// original arc lengths).
inline map::Route MakeThreeLegRoute(double arc_scale = 1.0) {
  std::vector<Pose2> vertices = {{0, 0, 0}, {200, 0, M_PI / 2}, {200, 150, M_PI}, {50, 150, M_PI}};
  std::vector<double> s = map::ArcLengths(vertices);
  for (double& value : s) value *= arc_scale;
  absl::StatusOr<map::Route> route = map::Route::Create(vertices, s);
  EXPECT_TRUE(route.ok()) << route.status();
  return *std::move(route);
}

inline map::SparseMap MakeThreeLegMap(int dim, uint32_t seed, double anchor_spacing_m = 20.0,
                                      double arc_scale = 1.0) {
  map::Route route = MakeThreeLegRoute(arc_scale);
  std::vector<map::Anchor> anchors;
  const double length = route.end_arc_length_m();
  const int count = static_cast<int>(std::ceil(length / anchor_spacing_m - 1e-9));
  for (int k = 0; k <= count; ++k) {
    const double s = std::min(length, k * anchor_spacing_m);
    anchors.push_back({k, route.PoseAtArcLength(s), s});
  }
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal;
  DescriptorMatrix z(static_cast<Eigen::Index>(anchors.size()), dim);
  for (Eigen::Index i = 0; i < z.size(); ++i) z.data()[i] = normal(rng);
  z.rowwise().normalize();
  absl::StatusOr<map::SparseMap> map = map::SparseMap::Create(anchors, z, route);
  EXPECT_TRUE(map.ok()) << map.status();
  return *std::move(map);
}

// A map along the polyline through `vertices`: anchors every
// `anchor_spacing_m` (and at the end), seeded random unit descriptors of
// `dim`, which `edit` may change before the map is made (e.g. to give two
// passes of one place the same appearance).
inline map::SparseMap MakeMapAlong(const std::vector<Pose2>& vertices, double anchor_spacing_m,
                                   int dim, uint32_t seed,
                                   void (*edit)(DescriptorMatrix*) = nullptr) {
  absl::StatusOr<map::Route> route = map::Route::Create(vertices, map::ArcLengths(vertices));
  EXPECT_TRUE(route.ok()) << route.status();
  std::vector<map::Anchor> anchors;
  const double length = route->end_arc_length_m();
  const int count = static_cast<int>(std::ceil(length / anchor_spacing_m - 1e-9));
  for (int k = 0; k <= count; ++k) {
    const double s = std::min(length, k * anchor_spacing_m);
    anchors.push_back({k, route->PoseAtArcLength(s), s});
  }
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal;
  DescriptorMatrix z(static_cast<Eigen::Index>(anchors.size()), dim);
  for (Eigen::Index i = 0; i < z.size(); ++i) z.data()[i] = normal(rng);
  z.rowwise().normalize();
  if (edit != nullptr) edit(&z);
  absl::StatusOr<map::SparseMap> map = map::SparseMap::Create(anchors, z, *std::move(route));
  EXPECT_TRUE(map.ok()) << map.status();
  return *std::move(map);
}

// A drive along the map's route every `step_m`: true poses (heading along
// the next step), exact odometry in the previous frame, and observations
// ẑ(s) + N(0, noise²) per dimension.
struct Drive {
  std::vector<Pose2> poses;
  std::vector<Pose2> odometry;  // odometry[k]: from poses[k − 1] to poses[k]; [0] identity
  std::vector<Eigen::VectorXf> observations;
};

inline Drive MakeDrive(const map::SparseMap& map, double start_m, double end_m, double step_m,
                double noise, uint32_t seed) {
  Drive drive;
  std::vector<double> s;
  for (double value = start_m; value <= end_m + 1e-9; value += step_m) s.push_back(value);
  for (size_t k = 0; k < s.size(); ++k) {
    const Pose2 here = map.PoseAt(s[k]);
    const Pose2 next = map.PoseAt(k + 1 < s.size() ? s[k + 1] : s[k] + step_m);
    const Pose2 previous = k > 0 ? drive.poses.back() : here;
    Pose2 pose = here;
    if (k + 1 < s.size())
      pose.theta_rad = std::atan2(next.y_m - here.y_m, next.x_m - here.x_m);
    else
      pose.theta_rad = previous.theta_rad;
    drive.poses.push_back(pose);
  }
  for (size_t k = 0; k < drive.poses.size(); ++k) {
    if (k == 0) {
      drive.odometry.push_back({0, 0, 0});
      continue;
    }
    const Pose2& a = drive.poses[k - 1];
    const Pose2& b = drive.poses[k];
    const double c = std::cos(a.theta_rad), sn = std::sin(a.theta_rad);
    const double dx = b.x_m - a.x_m, dy = b.y_m - a.y_m;
    drive.odometry.push_back(
        {c * dx + sn * dy, -sn * dx + c * dy, map::NormalizeAngle(b.theta_rad - a.theta_rad)});
  }
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal(0.0f, static_cast<float>(noise));
  for (const double value : s) {
    Eigen::VectorXf z = map.InterpolateAt(value);
    for (int j = 0; j < z.size(); ++j) z[j] += normal(rng);
    drive.observations.push_back(z);
  }
  return drive;
}

// The drive's observations as the rows of one matrix (a calibration traversal).
inline DescriptorMatrix ObservationRows(const Drive& drive) {
  DescriptorMatrix rows(static_cast<Eigen::Index>(drive.observations.size()),
                        drive.observations.empty() ? 0 : drive.observations.front().size());
  for (size_t k = 0; k < drive.observations.size(); ++k) {
    rows.row(static_cast<Eigen::Index>(k)) = drive.observations[k].transpose();
  }
  return rows;
}

}  // namespace flatvpr::mcl::testing

#endif  // FLATVPR_TESTS_MCL_TEST_ROUTE_H_
