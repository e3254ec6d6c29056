#include "core/map/sparse_map.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

namespace flatvpr::map {
namespace {

// A straight route along x, a vertex every metre, anchors at the given arc
// lengths with seeded random descriptors of dimension `dim`.
SparseMap MakeMap(const std::vector<double>& anchor_s, int dim, uint32_t seed) {
  std::vector<Pose2> route_poses;
  for (int i = 0; i <= static_cast<int>(anchor_s.back()); ++i)
    route_poses.push_back({1.0 * i, 0, 0});
  absl::StatusOr<Route> route = Route::Create(route_poses);
  EXPECT_TRUE(route.ok());
  std::vector<Anchor> anchors;
  for (size_t i = 0; i < anchor_s.size(); ++i) {
    anchors.push_back({static_cast<int>(i), {anchor_s[i], 0, 0}, anchor_s[i]});
  }
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal;
  DescriptorMatrix z(static_cast<Eigen::Index>(anchor_s.size()), dim);
  for (Eigen::Index i = 0; i < z.size(); ++i) z.data()[i] = normal(rng);
  absl::StatusOr<SparseMap> map = SparseMap::Create(anchors, z, *route);
  EXPECT_TRUE(map.ok()) << map.status();
  return *std::move(map);
}

TEST(SparseMap, InterpolationAtAnAnchorReturnsItsDescriptorExactly) {
  const SparseMap map = MakeMap({0.0, 100.0, 250.0, 300.0}, 16, 1);
  for (int a = 0; a < map.num_anchors(); ++a) {
    const Descriptor z = map.InterpolateAt(map.anchors()[a].arc_length_m);
    for (int j = 0; j < map.descriptor_dim(); ++j) {
      EXPECT_EQ(z[j], map.anchor_descriptors()(a, j)) << "anchor " << a << " dim " << j;
    }
  }
}

TEST(SparseMap, InterpolationFollowsTheFormulaBetweenAnchors) {
  const SparseMap map = MakeMap({0.0, 100.0, 250.0}, 8, 2);
  const DescriptorMatrix& z = map.anchor_descriptors();
  // Midpoint of segment 1 averages anchors 1 and 2.
  Descriptor mid = map.InterpolateAt(175.0);
  Descriptor quarter = map.InterpolateAt(25.0);
  for (int j = 0; j < 8; ++j) {
    EXPECT_NEAR(mid[j], 0.5f * (z(1, j) + z(2, j)), 1e-6f);
    EXPECT_NEAR(quarter[j], 0.75f * z(0, j) + 0.25f * z(1, j), 1e-6f);
  }
  const SegmentCoordinate c = map.SegmentAt(175.0);
  EXPECT_EQ(c.segment, 1);
  EXPECT_DOUBLE_EQ(c.t, 0.5);
}

TEST(SparseMap, ArcLengthsOutsideTheAnchorsClampToTheEnds) {
  const SparseMap map = MakeMap({0.0, 100.0, 200.0}, 8, 3);
  EXPECT_EQ(map.InterpolateAt(-50.0), map.anchor_descriptors().row(0).transpose());
  EXPECT_EQ(map.InterpolateAt(1e9), map.anchor_descriptors().row(2).transpose());
  SegmentCoordinate c = map.SegmentAt(-1.0);
  EXPECT_EQ(c.segment, 0);
  EXPECT_EQ(c.t, 0.0);
  c = map.SegmentAt(200.0);
  EXPECT_EQ(c.segment, 1);
  EXPECT_EQ(c.t, 1.0);
  c = map.SegmentAt(100.0);  // an interior anchor starts the later segment
  EXPECT_EQ(c.segment, 1);
  EXPECT_EQ(c.t, 0.0);
}

TEST(SparseMap, ReconstructAtEqualsInterpolateAtRowByRow) {
  const SparseMap map = MakeMap({0.0, 80.0, 100.0, 230.0, 300.0}, 32, 4);
  std::vector<double> s;
  for (double x = -10.0; x <= 310.0; x += 0.7) s.push_back(x);
  for (double x : {100.0, 5.0, 299.0, 80.0, -3.0, 230.0, 150.0}) s.push_back(x);  // unsorted tail
  const DescriptorMatrix rows = map.ReconstructAt(s);
  ASSERT_EQ(rows.rows(), static_cast<Eigen::Index>(s.size()));
  ASSERT_EQ(rows.cols(), 32);
  for (size_t i = 0; i < s.size(); ++i) {
    EXPECT_EQ(rows.row(static_cast<Eigen::Index>(i)).transpose(), map.InterpolateAt(s[i]))
        << "s = " << s[i];
  }
}

TEST(SparseMap, ReconstructEverySamplesFromStartToEnd) {
  const SparseMap map = MakeMap({0.0, 100.0, 200.0}, 4, 5);
  std::vector<double> s;
  absl::StatusOr<DescriptorMatrix> rows = map.ReconstructEvery(1.0, &s);
  ASSERT_TRUE(rows.ok()) << rows.status();
  ASSERT_EQ(s.size(), 201u);
  EXPECT_EQ(rows->rows(), 201);
  EXPECT_DOUBLE_EQ(s.front(), 0.0);
  EXPECT_DOUBLE_EQ(s.back(), 200.0);
  EXPECT_EQ(rows->row(137).transpose(), map.InterpolateAt(137.0));
  rows = map.ReconstructEvery(30.0, &s);
  ASSERT_TRUE(rows.ok());
  EXPECT_EQ(s, (std::vector<double>{0, 30, 60, 90, 120, 150, 180}));
  EXPECT_EQ(map.ReconstructEvery(0.0, nullptr).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(map.ReconstructEvery(1e-12, nullptr).status().code(),
            absl::StatusCode::kResourceExhausted);
}

TEST(SparseMap, NearestOnSegmentMatchesDenseSamplingOfT) {
  const int dim = 24;
  const SparseMap map = MakeMap({0.0, 100.0, 250.0}, dim, 6);
  std::mt19937 rng(11);
  std::normal_distribution<float> normal;
  for (int trial = 0; trial < 20; ++trial) {
    const int segment = trial % 2;
    Eigen::VectorXf q(dim);
    for (int j = 0; j < dim; ++j) q[j] = normal(rng);
    const SegmentPoint point = map.NearestOnSegment(segment, q.data());
    const Eigen::VectorXf z_a = map.anchor_descriptors().row(segment).transpose();
    const Eigen::VectorXf z_b = map.anchor_descriptors().row(segment + 1).transpose();
    double best_d2 = 1e300, best_t = -1.0;
    for (int k = 0; k <= 100000; ++k) {
      const double t = k / 100000.0;
      const double d2 = (q.cast<double>() - ((1 - t) * z_a.cast<double>() + t * z_b.cast<double>()))
                            .squaredNorm();
      if (d2 < best_d2) best_d2 = d2, best_t = t;
    }
    EXPECT_EQ(point.segment, segment);
    EXPECT_NEAR(point.t, best_t, 2e-5) << "trial " << trial;
    EXPECT_NEAR(point.squared_distance, best_d2, 1e-4 * best_d2) << "trial " << trial;
    const double s_a = map.anchors()[segment].arc_length_m;
    const double s_b = map.anchors()[segment + 1].arc_length_m;
    EXPECT_NEAR(point.arc_length_m, s_a + point.t * (s_b - s_a), 1e-9);
  }
}

TEST(SparseMap, NearestOnSegmentClampsBeyondTheEnds) {
  const SparseMap map = MakeMap({0.0, 100.0}, 8, 7);
  const Eigen::VectorXf z_a = map.anchor_descriptors().row(0).transpose();
  const Eigen::VectorXf z_b = map.anchor_descriptors().row(1).transpose();
  const Eigen::VectorXf d = z_b - z_a;
  const Eigen::VectorXf before = z_a - 0.5f * d;  // projects to t = −0.5
  const Eigen::VectorXf after = z_b + 2.0f * d;   // projects to t = 3
  SegmentPoint p = map.NearestOnSegment(0, before.data());
  EXPECT_EQ(p.t, 0.0);
  EXPECT_DOUBLE_EQ(p.arc_length_m, 0.0);
  EXPECT_NEAR(p.squared_distance, 0.25 * d.squaredNorm(), 1e-4 * d.squaredNorm());
  p = map.NearestOnSegment(0, after.data());
  EXPECT_EQ(p.t, 1.0);
  EXPECT_DOUBLE_EQ(p.arc_length_m, 100.0);
  EXPECT_NEAR(p.squared_distance, 4.0 * d.squaredNorm(), 1e-4 * d.squaredNorm());
  const Eigen::VectorXf mid = 0.5f * (z_a + z_b);
  p = map.NearestOnSegment(0, mid.data());
  EXPECT_NEAR(p.t, 0.5, 1e-6);
  EXPECT_NEAR(p.squared_distance, 0.0, 1e-5);
}

TEST(SparseMap, NearestOnADegenerateSegmentIsItsStart) {
  std::vector<Anchor> anchors = {{0, {0, 0, 0}, 0.0}, {10, {10, 0, 0}, 10.0}};
  DescriptorMatrix z(2, 3);
  z << 1, 2, 3, 1, 2, 3;
  absl::StatusOr<Route> route = Route::Create({{0, 0, 0}, {10, 0, 0}});
  ASSERT_TRUE(route.ok());
  absl::StatusOr<SparseMap> map = SparseMap::Create(anchors, z, *route);
  ASSERT_TRUE(map.ok());
  const float q[3] = {2, 2, 3};
  const SegmentPoint p = map->NearestOnSegment(0, q);
  EXPECT_EQ(p.t, 0.0);
  EXPECT_FLOAT_EQ(p.squared_distance, 1.0);
}

TEST(SparseMap, PoseAtFollowsThePolyline) {
  const SparseMap map = MakeMap({0.0, 100.0}, 4, 8);
  const Pose2 pose = map.PoseAt(42.5);
  EXPECT_DOUBLE_EQ(pose.x_m, 42.5);
  EXPECT_DOUBLE_EQ(pose.y_m, 0.0);
}

TEST(SparseMap, StorageBytesCountAnchorsAndPolylineVertices) {
  const SparseMap map = MakeMap({0.0, 100.0, 200.0}, 384, 9);
  // 3 anchors × (384·4 + 4 + 24 + 8) + 201 vertices × 32.
  EXPECT_EQ(map.StorageBytes(), 3 * (384 * 4 + 36) + 201 * 32);
  EXPECT_EQ(SparseMap::DenseStorageBytes(201, 384), 201 * (384 * 4 + 24));
}

TEST(SparseMap, CreateRejectsInvalidInput) {
  absl::StatusOr<Route> route = Route::Create({{0, 0, 0}, {10, 0, 0}});
  ASSERT_TRUE(route.ok());
  const std::vector<Anchor> two = {{0, {0, 0, 0}, 0.0}, {1, {10, 0, 0}, 10.0}};
  const DescriptorMatrix z2 = DescriptorMatrix::Ones(2, 4);
  EXPECT_TRUE(SparseMap::Create(two, z2, *route).ok());
  // Counts disagree.
  EXPECT_EQ(SparseMap::Create(two, DescriptorMatrix::Ones(3, 4), *route).status().code(),
            absl::StatusCode::kInvalidArgument);
  // Fewer than 2 anchors.
  EXPECT_EQ(SparseMap::Create({two[0]}, DescriptorMatrix::Ones(1, 4), *route).status().code(),
            absl::StatusCode::kInvalidArgument);
  // Zero dimension.
  EXPECT_EQ(SparseMap::Create(two, DescriptorMatrix(2, 0), *route).status().code(),
            absl::StatusCode::kInvalidArgument);
  // Non-finite descriptor.
  DescriptorMatrix bad = z2;
  bad(1, 2) = NAN;
  EXPECT_EQ(SparseMap::Create(two, bad, *route).status().code(),
            absl::StatusCode::kInvalidArgument);
  // Not strictly increasing arc lengths.
  std::vector<Anchor> tied = two;
  tied[1].arc_length_m = 0.0;
  EXPECT_EQ(SparseMap::Create(tied, z2, *route).status().code(),
            absl::StatusCode::kInvalidArgument);
  // Non-finite pose.
  std::vector<Anchor> nan_pose = two;
  nan_pose[0].pose.theta_rad = INFINITY;
  EXPECT_EQ(SparseMap::Create(nan_pose, z2, *route).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(BuildSparseMap, TakesAnchorsFromTheSessionFrames) {
  std::vector<Pose2> poses;
  DescriptorMatrix descriptors(301, 2);
  for (int i = 0; i <= 300; ++i) {
    poses.push_back({1.0 * i, 0.0, 0.0});
    descriptors.row(i) << static_cast<float>(i), 1.0f;
  }
  absl::StatusOr<SparseMap> map = BuildSparseMap(poses, descriptors, {0, 100, 200, 300}, 0.5);
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_EQ(map->num_anchors(), 4);
  EXPECT_EQ(map->anchors()[2].frame_index, 200);
  EXPECT_DOUBLE_EQ(map->anchors()[2].arc_length_m, 200.0);
  EXPECT_EQ(map->polyline().num_vertices(), 2);  // a straight route simplifies to its ends
  // Linear descriptors reconstruct exactly.
  EXPECT_NEAR(map->InterpolateAt(150.5)[0], 150.5f, 1e-4f);
  EXPECT_EQ(BuildSparseMap(poses, descriptors, {0, 400}, 0.5).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(BuildSparseMap(poses, descriptors, {100, 0}, 0.5).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(BuildSparseMap(poses, descriptors.topRows(10), {0, 5}, 0.5).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::map
