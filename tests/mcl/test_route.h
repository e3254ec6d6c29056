// A small hand-made route for the MCL tests: three legs
// (0, 0) → (200, 0) → (200, 150) → (50, 150), 550 m, with anchors every
// `anchor_spacing_m` and seeded random unit descriptors (distinct places).
#ifndef FLATVPR_TESTS_MCL_TEST_ROUTE_H_
#define FLATVPR_TESTS_MCL_TEST_ROUTE_H_

#include <gtest/gtest.h>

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

}  // namespace flatvpr::mcl::testing

#endif  // FLATVPR_TESTS_MCL_TEST_ROUTE_H_
