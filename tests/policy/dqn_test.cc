#include "core/policy/dqn.h"

#include <gtest/gtest.h>

#include <vector>

#include "core/nav/baselines.h"
#include "core/nav/observation.h"
#include "core/nav/route_env.h"

namespace flatvpr::policy {
namespace {

// A 400 m route, a frame every metre, and a pole seen only at every 20th
// frame; a frame's descriptor is its phase between poles (one-hot of
// f mod 20). The best policy closes in on the next multiple of 20, then
// strides 20 m.
struct TinyRoute {
  std::vector<Pose2> poses;
  DescriptorMatrix descriptors;
  nav::SessionDetections detections;

  TinyRoute() {
    const int frames = 401;
    descriptors = DescriptorMatrix::Zero(frames, 20);
    detections.num_poles = 20;
    detections.begin.push_back(0);
    for (int f = 0; f < frames; ++f) {
      poses.push_back({static_cast<double>(f), 0.0, 0.0});
      descriptors(f, f % 20) = 1.0f;
      if (f > 0 && f % 20 == 0) detections.detections.push_back({f / 20 - 1, 0.9f});
      detections.begin.push_back(static_cast<int>(detections.detections.size()));
    }
  }
};

TEST(DqnPolicy, LearnsToStrideFromPoleToPole) {
  const TinyRoute route;
  absl::StatusOr<nav::RouteEnvironment> env =
      nav::RouteEnvironment::Create(route.poses, route.detections);
  ASSERT_TRUE(env.ok()) << env.status();
  nav::ObservationOptions observation;
  observation.pca_dim = 0;
  absl::StatusOr<nav::ObservationEncoder> encoder =
      nav::ObservationEncoder::Fit(route.descriptors, observation);
  ASSERT_TRUE(encoder.ok());
  absl::StatusOr<DescriptorMatrix> encoded = encoder->Encode(route.descriptors);
  ASSERT_TRUE(encoded.ok());
  DqnOptions options;
  options.episodes = 300;
  options.max_episode_steps = 50;
  options.hidden = 64;
  options.learning_rate = 1e-3;
  options.warmup_transitions = 500;
  options.target_update_steps = 200;
  DqnTrainingSummary summary;
  absl::StatusOr<DqnPolicy> policy = DqnPolicy::Train(*env, *encoder, *encoded, options, &summary);
  ASSERT_TRUE(policy.ok()) << policy.status();
  EXPECT_EQ(summary.episodes, 300);
  EXPECT_GT(summary.gradient_steps, 0);
  // Greedy from the start: the oracle lands on all 20 poles in 20 steps.
  std::vector<int> landings;
  absl::StatusOr<nav::EpisodeResult> episode =
      nav::RunEpisode(*env, 0, [&](const nav::RouteEnvironment& e) -> absl::StatusOr<int> {
        if (e.steps() == 0) landings.clear();
        landings.push_back(e.frame());
        return policy->Act(*encoded, landings);
      });
  ASSERT_TRUE(episode.ok()) << episode.status();
  EXPECT_GE(episode->detected, 18) << episode->steps << " steps";
  EXPECT_LE(episode->steps, 40);
}

TEST(DqnPolicy, RejectsBadInput) {
  const TinyRoute route;
  absl::StatusOr<nav::RouteEnvironment> env =
      nav::RouteEnvironment::Create(route.poses, route.detections);
  ASSERT_TRUE(env.ok());
  nav::ObservationOptions observation;
  observation.pca_dim = 0;
  absl::StatusOr<nav::ObservationEncoder> encoder =
      nav::ObservationEncoder::Fit(route.descriptors, observation);
  ASSERT_TRUE(encoder.ok());
  DqnOptions options;
  options.gamma = 1.0;
  EXPECT_EQ(DqnPolicy::Train(*env, *encoder, route.descriptors, options).status().code(),
            absl::StatusCode::kInvalidArgument);
  options = {};
  EXPECT_EQ(
      DqnPolicy::Train(*env, *encoder, route.descriptors.topRows(10), options).status().code(),
      absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::policy
