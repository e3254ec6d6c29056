#include "core/policy/dqn.h"

#include <gtest/gtest.h>

#include <vector>

#include "core/nav/baselines.h"
#include "tests/policy/tiny_route.h"

namespace flatvpr::policy {
namespace {

using testing::TinyRoute;

TEST(DqnPolicy, LearnsToStrideFromPoleToPole) {
  const TinyRoute route;
  nav::RouteEnvironment env = route.Environment();
  const nav::ObservationEncoder encoder = route.Encoder();
  absl::StatusOr<DescriptorMatrix> encoded = encoder.Encode(route.descriptors);
  ASSERT_TRUE(encoded.ok());
  DqnOptions options;
  options.episodes = 300;
  options.max_episode_steps = 50;
  options.hidden = 64;
  options.learning_rate = 1e-3;
  options.warmup_transitions = 500;
  options.target_update_steps = 200;
  DqnTrainingSummary summary;
  absl::StatusOr<DqnPolicy> policy = DqnPolicy::Train(env, encoder, *encoded, options, &summary);
  ASSERT_TRUE(policy.ok()) << policy.status();
  EXPECT_EQ(summary.episodes, 300);
  EXPECT_GT(summary.gradient_steps, 0);
  // Greedy from the start: the oracle lands on all 20 poles in 20 steps.
  absl::StatusOr<nav::EpisodeResult> episode =
      nav::RunEpisode(env, 0, nav::WithLandings([&](const std::vector<int>& landings) {
                        return policy->Act(*encoded, landings);
                      }));
  ASSERT_TRUE(episode.ok()) << episode.status();
  EXPECT_GE(episode->detected, 18) << episode->steps << " steps";
  EXPECT_LE(episode->steps, 40);
}

TEST(DqnPolicy, RejectsBadInput) {
  const TinyRoute route;
  nav::RouteEnvironment env = route.Environment();
  const nav::ObservationEncoder encoder = route.Encoder();
  DqnOptions options;
  options.gamma = 1.0;
  EXPECT_EQ(DqnPolicy::Train(env, encoder, route.descriptors, options).status().code(),
            absl::StatusCode::kInvalidArgument);
  options = {};
  EXPECT_EQ(DqnPolicy::Train(env, encoder, route.descriptors.topRows(10), options).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::policy
