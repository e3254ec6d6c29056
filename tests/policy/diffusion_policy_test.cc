#include "core/policy/diffusion_policy.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "core/mcl/random.h"
#include "core/nav/baselines.h"
#include "tests/policy/tiny_route.h"

namespace flatvpr::policy {
namespace {

TEST(ActionDiffusion, FourDdimStepsRecoverAKnownDistribution) {
  // u ∈ {−0.8, 0.1, 0.9} with probabilities 0.3, 0.5, 0.2, no condition.
  const std::vector<float> values = {-0.8f, 0.1f, 0.9f};
  const std::vector<double> weights = {0.3, 0.5, 0.2};
  mcl::Rng rng(3);
  std::vector<float> actions;
  for (int i = 0; i < 3000; ++i) {
    const double r = rng.Uniform();
    actions.push_back(r < 0.3 ? values[0] : r < 0.8 ? values[1] : values[2]);
  }
  DiffusionOptions options;
  options.hidden = 64;
  options.gradient_steps = 10000;
  absl::StatusOr<ActionDiffusion> model = ActionDiffusion::Train(
      0, [](int, float*) {}, actions, options);
  ASSERT_TRUE(model.ok()) << model.status();
  std::vector<int> nearest(3, 0);
  int close = 0;
  const int samples = 2000;
  for (int s = 0; s < samples; ++s) {
    absl::StatusOr<float> u = model->Sample(nullptr, 0);
    ASSERT_TRUE(u.ok());
    int best = 0;
    for (int v = 1; v < 3; ++v) {
      if (std::abs(*u - values[v]) < std::abs(*u - values[best])) best = v;
    }
    ++nearest[best];
    close += std::abs(*u - values[best]) < 0.15f;
  }
  // The modes' weights come back (the nearest mode of each sample), within 0.1:
  // 4 steps measured 0.26 / 0.58 / 0.16 for 0.3 / 0.5 / 0.2 when this test was
  // written; 10 steps came within 0.07.
  for (int v = 0; v < 3; ++v) {
    EXPECT_NEAR(static_cast<double>(nearest[v]) / samples, weights[v], 0.1) << values[v];
  }
  // Four deterministic DDIM steps leave some samples between the modes: 75 %
  // were within 0.15 of one when this test was written.
  EXPECT_GT(close, 0.7 * samples);
}

TEST(FlatDmPolicy, ActionsMapToTheUnitScaleAndBack) {
  const std::vector<double> actions = {1, 2, 5, 10, 20, 50, 100};
  EXPECT_FLOAT_EQ(FlatDmPolicy::ActionToUnit(actions, 0), -1.0f);
  EXPECT_FLOAT_EQ(FlatDmPolicy::ActionToUnit(actions, 6), 1.0f);
  EXPECT_NEAR(FlatDmPolicy::ActionToUnit(actions, 3), 0.0, 1e-6);  // 10 m: the log midpoint
  for (int k = 0; k < 7; ++k) {
    EXPECT_EQ(FlatDmPolicy::UnitToAction(actions, FlatDmPolicy::ActionToUnit(actions, k)), k);
  }
  EXPECT_EQ(FlatDmPolicy::UnitToAction(actions, 0.97f), 6);
}

using testing::TinyRoute;

TEST(FlatDmPolicy, LearnsTheOraclesStridesOnATinyRoute) {
  const TinyRoute route;
  nav::RouteEnvironment env = route.Environment();
  const nav::ObservationEncoder encoder = route.Encoder();
  absl::StatusOr<DescriptorMatrix> encoded = encoder.Encode(route.descriptors);
  ASSERT_TRUE(encoded.ok());
  FlatDmOptions options;
  options.episodes = 100;
  options.max_episode_steps = 30;
  options.diffusion.hidden = 64;
  options.diffusion.gradient_steps = 2000;
  DiffusionTrainingSummary summary;
  absl::StatusOr<FlatDmPolicy> policy =
      FlatDmPolicy::Train(env, encoder, *encoded, options, &summary);
  ASSERT_TRUE(policy.ok()) << policy.status();
  EXPECT_GT(summary.examples, 100);
  absl::StatusOr<nav::EpisodeResult> episode =
      nav::RunEpisode(env, 0, nav::WithLandings([&](const std::vector<int>& landings) {
                        return policy->Act(*encoded, landings);
                      }));
  ASSERT_TRUE(episode.ok()) << episode.status();
  EXPECT_GE(episode->detected, 18) << episode->steps << " steps";
  EXPECT_LE(episode->steps, 40);
}

TEST(FlatDmPolicy, RejectsBadInput) {
  DiffusionOptions options;
  options.sampling_steps = 30;
  EXPECT_EQ(ActionDiffusion::Train(
                0, [](int, float*) {}, {0.0f}, options)
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ActionDiffusion::Train(0, [](int, float*) {}, {1.5f}, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(ActionDiffusion::Train(0, [](int, float*) {}, {}, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::policy
