#include "core/nav/flat_qp_policy.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "core/common/float16.h"
#include "core/map/anchor_selection.h"
#include "core/map/anchors.h"
#include "core/map/route.h"
#include "core/nav/baselines.h"

namespace flatvpr::nav {
namespace {

constexpr int kDim = 32;

// A straight 300 m route, a frame every metre, a random unit descriptor per
// frame, and a map whose anchors are every frame (it reproduces them), so
// that a place query of a frame finds the frame itself.
struct Fixture {
  std::vector<Pose2> poses;
  DescriptorMatrix descriptors;
  std::vector<Pole> poles;
  SessionDetections detections;

  Fixture() {
    std::mt19937 rng(7);
    std::normal_distribution<float> normal;
    for (int f = 0; f <= 300; ++f) poses.push_back({static_cast<double>(f), 0.0, 0.0});
    descriptors.resize(static_cast<Eigen::Index>(poses.size()), kDim);
    for (Eigen::Index f = 0; f < descriptors.rows(); ++f) {
      for (int j = 0; j < kDim; ++j) descriptors(f, j) = normal(rng);
      descriptors.row(f).normalize();
    }
    for (const double x : {37.0, 90.0, 151.0, 230.0, 268.0}) poles.push_back({x, 3.0, 0.95, 0.0});
    detections = *DetectPoles(poses, poles, {0.0, 0.0, 0.2});
  }

  query::PlaceSearcher Searcher() const {
    const std::vector<double> arc = map::ArcLengths(poses);
    std::vector<int> anchors(poses.size());
    for (size_t f = 0; f < poses.size(); ++f) anchors[f] = static_cast<int>(f);
    absl::StatusOr<map::SparseMap> sparse = map::BuildAnchorMap(
        poses, descriptors, arc, anchors, 0.0, /*fitted=*/false, FloatStorage::kFloat32);
    EXPECT_TRUE(sparse.ok()) << sparse.status();
    query::PlaceSearchOptions options;
    options.metric = map::Metric::kCosine;
    absl::StatusOr<query::PlaceSearcher> searcher =
        query::PlaceSearcher::Create(*std::move(sparse), options, arc);
    EXPECT_TRUE(searcher.ok()) << searcher.status();
    return *std::move(searcher);
  }
};

TEST(MapLandmarkViews, EachPoleAtItsMostConfidentFrame) {
  const Fixture fx;
  absl::StatusOr<std::vector<LandmarkView>> views = MapLandmarkViews(fx.poses, fx.detections, 0.05);
  ASSERT_TRUE(views.ok()) << views.status();
  ASSERT_EQ(views->size(), fx.poles.size());
  for (size_t v = 0; v < views->size(); ++v) {
    const LandmarkView& view = (*views)[v];
    // The most confident frame, by brute force over every frame.
    int best = 0;
    for (int f = 0; f < fx.detections.num_frames(); ++f) {
      if (fx.detections.Confidence(f, view.pole) > fx.detections.Confidence(best, view.pole)) {
        best = f;
      }
    }
    EXPECT_EQ(view.arc_length_m, static_cast<double>(best));
    EXPECT_EQ(view.position.x(), fx.poses[best].x_m);
    // Ahead of the pole (the camera faces forward), within a few metres.
    EXPECT_LT(view.position.x(), fx.poles[view.pole].x_m);
    EXPECT_GT(view.position.x(), fx.poles[view.pole].x_m - 8.0);
    if (v > 0) {
      EXPECT_GE(view.arc_length_m, (*views)[v - 1].arc_length_m);
    }
  }
  EXPECT_EQ(MapLandmarkViews({{0, 0, 0}}, fx.detections, 0.05).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(FlatQpPolicy, WithAnExactMapItDetectsEveryPoleInFewSteps) {
  const Fixture fx;
  const query::PlaceSearcher searcher = fx.Searcher();
  absl::StatusOr<std::vector<LandmarkView>> views = MapLandmarkViews(fx.poses, fx.detections, 0.05);
  ASSERT_TRUE(views.ok());
  absl::StatusOr<RouteEnvironment> env = RouteEnvironment::Create(fx.poses, fx.detections);
  ASSERT_TRUE(env.ok());
  FlatQpPolicy policy(&searcher, *views, &fx.descriptors, &fx.poses);
  absl::StatusOr<EpisodeResult> episode =
      RunEpisode(*env, 0, [&](const RouteEnvironment& e) { return policy.Act(e); });
  ASSERT_TRUE(episode.ok()) << episode.status();
  EXPECT_EQ(episode->detectable, 5);
  EXPECT_EQ(episode->detected, 5);
  absl::StatusOr<EpisodeResult> stride =
      RunEpisode(*env, 0, FixedStridePolicy(env->options(), 1.0));
  ASSERT_TRUE(stride.ok());
  EXPECT_LT(episode->steps, stride->steps / 4);
  // Every query found its own frame first; every plan was solved.
  absl::StatusOr<query::RetrievalMetrics> metrics = DecisionMetrics(policy.decisions(), 5);
  ASSERT_TRUE(metrics.ok());
  EXPECT_EQ(metrics->recall_at_1, 1.0);
  for (const FlatQpDecision& d : policy.decisions()) {
    EXPECT_LT(d.localization_error_m, 1.0);
    if (d.nbv_distance_m > 0.0) {
      EXPECT_EQ(d.plan_status, SocpStatus::kOptimal);
    }
  }
  EXPECT_EQ(policy.decisions().size(), static_cast<size_t>(episode->steps));
}

TEST(FlatQpPolicy, ClosesInOnTheViewWithoutPassingIt) {
  const Fixture fx;
  const query::PlaceSearcher searcher = fx.Searcher();
  const std::vector<LandmarkView> views = {{0, 37.0, Eigen::Vector2d(37.0, 0.0)}};
  absl::StatusOr<RouteEnvironment> env = RouteEnvironment::Create(fx.poses, fx.detections);
  ASSERT_TRUE(env.ok());
  FlatQpPolicy policy(&searcher, views, &fx.descriptors, &fx.poses);
  env->Reset(0);
  // 37 m ahead: 20, then 17 → 10, 7 → 5, 2 → 2: lands on 37; then no view ahead: 100 m.
  std::vector<int> landed;
  for (int k = 0; k < 5; ++k) {
    absl::StatusOr<int> action = policy.Act(*env);
    ASSERT_TRUE(action.ok()) << action.status();
    absl::StatusOr<EnvStep> step = env->Step(*action);
    ASSERT_TRUE(step.ok());
    landed.push_back(step->frame);
  }
  EXPECT_EQ(landed, (std::vector<int>{20, 30, 35, 37, 137}));
}

}  // namespace
}  // namespace flatvpr::nav
