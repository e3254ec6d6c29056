#include "core/nav/route_env.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <functional>
#include <limits>
#include <vector>

#include "core/nav/baselines.h"

namespace flatvpr::nav {
namespace {

// A straight route with a frame every metre, 0..length_m, and detections set by hand.
std::vector<Pose2> StraightRoute(int length_m) {
  std::vector<Pose2> poses;
  for (int f = 0; f <= length_m; ++f) poses.push_back({static_cast<double>(f), 0.0, 0.0});
  return poses;
}

// Pole p is seen with confidence 0.6 at frames [runs[p].first, runs[p].second].
SessionDetections RunsOf(int frames, const std::vector<std::pair<int, int>>& runs) {
  SessionDetections d;
  d.num_poles = static_cast<int>(runs.size());
  d.begin.push_back(0);
  for (int f = 0; f < frames; ++f) {
    for (int p = 0; p < d.num_poles; ++p) {
      if (f >= runs[p].first && f <= runs[p].second) d.detections.push_back({p, 0.6f});
    }
    d.begin.push_back(static_cast<int>(d.detections.size()));
  }
  return d;
}

RouteEnvironment MakeEnv(int length_m, const std::vector<std::pair<int, int>>& runs,
                         RouteEnvOptions options = {}) {
  absl::StatusOr<RouteEnvironment> env =
      RouteEnvironment::Create(StraightRoute(length_m), RunsOf(length_m + 1, runs), options);
  EXPECT_TRUE(env.ok()) << env.status();
  return *std::move(env);
}

TEST(RouteEnvironment, LandsOnTheNearestFrameAhead) {
  // Frames at 0, 1.0, 1.4, 4.0, 10.0 m.
  std::vector<Pose2> poses = {
      {0.0, 0.0, 0.0}, {1.0, 0.0, 0.0}, {1.4, 0.0, 0.0}, {4.0, 0.0, 0.0}, {10.0, 0.0, 0.0}};
  absl::StatusOr<RouteEnvironment> env =
      RouteEnvironment::Create(poses, RunsOf(5, {}), RouteEnvOptions{});
  ASSERT_TRUE(env.ok()) << env.status();
  EXPECT_EQ(env->Land(0, 0), 1);  // 1 m → frame 1 (1.0)
  EXPECT_EQ(env->Land(0, 1), 2);  // 2 m → 1.4 (0.6 away) rather than 4.0 (2.0 away)
  EXPECT_EQ(env->Land(0, 2), 3);  // 5 m → 4.0
  EXPECT_EQ(env->Land(0, 3), 4);  // 10 m → 10.0
  EXPECT_EQ(env->Land(0, 6), 4);  // 100 m → the last frame
  EXPECT_EQ(env->Land(1, 0), 2);  // 1 m from 1.0 → 2.0: 1.4 is nearer
  EXPECT_EQ(env->Land(2, 0), 3);  // 1 m from 1.4 → 2.4: 1.4 itself is nearer, but a step moves
  // A tie (1.25 m from the start: frames at 1.0 and 1.5 are 0.25 m away) goes to the later.
  RouteEnvOptions options;
  options.actions_m = {1.25};
  absl::StatusOr<RouteEnvironment> tie = RouteEnvironment::Create(
      {{0.0, 0.0, 0.0}, {1.0, 0.0, 0.0}, {1.5, 0.0, 0.0}, {3.0, 0.0, 0.0}}, RunsOf(4, {}), options);
  ASSERT_TRUE(tie.ok());
  EXPECT_EQ(tie->Land(0, 0), 2);
}

TEST(RouteEnvironment, DetectsOnLandingAndMissesWhatAJumpPasses) {
  // Poles seen at frames 3–4, 12–13 and 30.
  RouteEnvironment env = MakeEnv(40, {{3, 4}, {12, 13}, {30, 30}});
  env.Reset(0);
  EXPECT_EQ(env.DetectablePoles(0), 3);
  // 5 m: lands on 5 — pole 0 (3–4) passed inside the jump: missed.
  absl::StatusOr<EnvStep> step = env.Step(2);
  ASSERT_TRUE(step.ok());
  EXPECT_EQ(step->frame, 5);
  EXPECT_EQ(step->new_detections, 0);
  EXPECT_DOUBLE_EQ(step->reward, -1.0 - 0.05 * 5.0);
  EXPECT_FALSE(env.is_detected(0));
  // 5 m → 10, 2 m → 12: pole 1 detected, +100.
  ASSERT_TRUE(env.Step(2).ok());
  step = env.Step(1);
  ASSERT_TRUE(step.ok());
  EXPECT_EQ(step->frame, 12);
  EXPECT_EQ(step->new_detections, 1);
  EXPECT_DOUBLE_EQ(step->reward, 100.0 - 1.0 - 0.05 * 2.0);
  // 1 m → 13: pole 1 again, no reward for it.
  step = env.Step(0);
  ASSERT_TRUE(step.ok());
  EXPECT_EQ(step->new_detections, 0);
  // 100 m → the last frame, the episode ends.
  step = env.Step(6);
  ASSERT_TRUE(step.ok());
  EXPECT_EQ(step->frame, 40);
  EXPECT_TRUE(step->done);
  EXPECT_EQ(env.detected(), 1);
  EXPECT_EQ(env.steps(), 5);
  EXPECT_DOUBLE_EQ(env.distance_m(), 40.0);
  EXPECT_NEAR(env.episode_return(), 100.0 - 5.0 - 0.05 * 40.0, 1e-9);
  EXPECT_EQ(env.Step(0).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(RouteEnvironment, TheStartCountsAsALandingAndStepsAreBounded) {
  RouteEnvOptions options;
  options.max_steps = 3;
  RouteEnvironment env = MakeEnv(40, {{0, 2}, {20, 21}}, options);
  env.Reset(1);
  EXPECT_EQ(env.detected(), 1);  // pole 0 at the start, no reward
  EXPECT_DOUBLE_EQ(env.episode_return(), 0.0);
  EXPECT_EQ(env.DetectablePoles(1), 2);
  EXPECT_EQ(env.DetectablePoles(3), 1);
  for (int k = 0; k < 3; ++k) ASSERT_TRUE(env.Step(0).ok());
  EXPECT_TRUE(env.done());
  EXPECT_EQ(env.frame(), 4);
  EXPECT_EQ(env.Step(7).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(RouteEnvironment, RejectsBadInput) {
  EXPECT_EQ(RouteEnvironment::Create(StraightRoute(0), RunsOf(1, {})).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(RouteEnvironment::Create(StraightRoute(5), RunsOf(4, {})).status().code(),
            absl::StatusCode::kInvalidArgument);
  RouteEnvOptions options;
  options.threshold = 0.0;
  EXPECT_EQ(RouteEnvironment::Create(StraightRoute(5), RunsOf(6, {}), options).status().code(),
            absl::StatusCode::kInvalidArgument);
  options = {};
  options.actions_m = {1.0, -2.0};
  EXPECT_EQ(RouteEnvironment::Create(StraightRoute(5), RunsOf(6, {}), options).status().code(),
            absl::StatusCode::kInvalidArgument);
  RouteEnvironment env = MakeEnv(5, {});
  EXPECT_EQ(env.Step(7).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(env.Step(-1).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(Baselines, FixedStridesDetectWhatTheyLandOn) {
  // A pole every 10 m, seen over 2 frames (10k, 10k + 1).
  std::vector<std::pair<int, int>> runs;
  for (int p = 1; p <= 9; ++p) runs.push_back({10 * p, 10 * p + 1});
  RouteEnvironment env = MakeEnv(100, runs);
  absl::StatusOr<EpisodeResult> one = RunEpisode(env, 0, FixedStridePolicy(env.options(), 1.0));
  ASSERT_TRUE(one.ok());
  EXPECT_EQ(one->detected, 9);
  EXPECT_EQ(one->steps, 100);
  EXPECT_DOUBLE_EQ(one->recall(), 1.0);
  absl::StatusOr<EpisodeResult> five = RunEpisode(env, 0, FixedStridePolicy(env.options(), 5.0));
  ASSERT_TRUE(five.ok());
  EXPECT_EQ(five->detected, 9);  // lands on every 10 k
  EXPECT_EQ(five->steps, 20);
  absl::StatusOr<EpisodeResult> twenty = RunEpisode(env, 3, FixedStridePolicy(env.options(), 20.0));
  ASSERT_TRUE(twenty.ok());
  EXPECT_EQ(twenty->detected, 0);  // 3, 23, 43, …: never on a pole
  EXPECT_EQ(twenty->detectable, 9);
}

// Over every action sequence from `start` to the last frame (breadth-first
// over (frame, runs landed in): tiny routes only): the most runs ahead landed
// in, and the fewest steps that do so.
std::pair<int, int> BruteForceBest(const RouteEnvironment& env, int start,
                                   const std::vector<std::pair<int, int>>& runs) {
  const int n = env.num_frames();
  const int num_runs = static_cast<int>(runs.size());
  std::vector<std::vector<int>> dist(n, std::vector<int>(1 << num_runs, -1));
  const auto hits = [&](int frame) {
    int mask = 0;
    for (int r = 0; r < num_runs; ++r) {
      if (frame >= runs[r].first && frame <= runs[r].second) mask |= 1 << r;
    }
    return mask;
  };
  int relevant = 0;  // runs that end at or after the start
  for (int r = 0; r < num_runs; ++r) {
    if (runs[r].second >= start) relevant |= 1 << r;
  }
  std::vector<std::pair<int, int>> queue = {{start, hits(start)}};
  dist[start][hits(start)] = 0;
  std::pair<int, int> best = {-1, 0};  // (runs landed in, −steps)
  for (size_t q = 0; q < queue.size(); ++q) {
    const auto [frame, mask] = queue[q];
    if (frame == n - 1) {
      best = std::max(best, {__builtin_popcount(mask & relevant), -dist[frame][mask]});
      continue;
    }
    for (int a = 0; a < env.num_actions(); ++a) {
      const int j = env.Land(frame, a);
      const int m = mask | hits(j);
      if (dist[j][m] < 0) {
        dist[j][m] = dist[frame][mask] + 1;
        queue.push_back({j, m});
      }
    }
  }
  return {best.first, -best.second};
}

TEST(Baselines, TheOracleIsTheFewestStepsThatLandInEveryRun) {
  // Runs of 1–3 frames at irregular places, some overlapping, on a 160 m route.
  const std::vector<std::pair<int, int>> runs = {
      {4, 5}, {9, 9}, {11, 13}, {40, 41}, {41, 42}, {77, 77}, {100, 102}, {103, 103}, {150, 151}};
  RouteEnvironment env = MakeEnv(160, runs);
  for (const int start : {0, 10, 42, 120}) {
    absl::StatusOr<OracleResult> oracle = RunOracle(env, start);
    ASSERT_TRUE(oracle.ok()) << oracle.status();
    const auto [hit, steps] = BruteForceBest(env, start, runs);
    EXPECT_EQ(oracle->missed_runs, 0) << start;
    EXPECT_EQ(oracle->episode.steps, steps) << start;
    EXPECT_EQ(oracle->episode.detected, oracle->episode.detectable) << start;
    EXPECT_EQ(oracle->episode.detected, hit) << start;
    EXPECT_EQ(oracle->episode.frames.back(), 160);
    EXPECT_EQ(oracle->multi_run_poles, 0);
  }
  // No detectable pole: straight to the end, 100 m and then 100 m that stops at the last frame.
  RouteEnvironment empty = MakeEnv(160, {});
  absl::StatusOr<OracleResult> oracle = RunOracle(empty, 0);
  ASSERT_TRUE(oracle.ok());
  EXPECT_EQ(oracle->episode.steps, 2);
  EXPECT_EQ(oracle->episode.detected, 0);
}

TEST(Baselines, TheOracleMissesOnlyWhatNoPathCanLandOn) {
  // Frames every metre, but frames 20–23 crowd into 0.3 m where the robot crawled: from 19
  // every action lands beyond 23, and no jump lands inside 21–22.
  std::vector<Pose2> poses;
  double s = 0.0;
  for (int f = 0; f <= 60; ++f) {
    poses.push_back({s, 0.0, 0.0});
    s += (f >= 19 && f < 23) ? 0.1 : 1.0;
  }
  const std::vector<std::pair<int, int>> runs = {{5, 6}, {21, 22}, {30, 30}, {44, 45}};
  absl::StatusOr<RouteEnvironment> env = RouteEnvironment::Create(poses, RunsOf(61, runs));
  ASSERT_TRUE(env.ok());
  absl::StatusOr<OracleResult> oracle = RunOracle(*env, 0);
  ASSERT_TRUE(oracle.ok()) << oracle.status();
  const auto [hit, steps] = BruteForceBest(*env, 0, runs);
  EXPECT_EQ(hit, 3);
  EXPECT_EQ(oracle->missed_runs, 1);
  EXPECT_EQ(oracle->episode.detected, 3);
  EXPECT_EQ(oracle->episode.detectable, 4);
  EXPECT_EQ(oracle->episode.steps, steps);
}

TEST(Baselines, TheOracleCountsPolesSeenTwice) {
  // Pole 0 seen at 10–11 and again at 60–61 (a street driven twice).
  SessionDetections d;
  d.num_poles = 1;
  d.begin.push_back(0);
  for (int f = 0; f <= 80; ++f) {
    if ((f >= 10 && f <= 11) || (f >= 60 && f <= 61)) d.detections.push_back({0, 0.7f});
    d.begin.push_back(static_cast<int>(d.detections.size()));
  }
  absl::StatusOr<RouteEnvironment> env = RouteEnvironment::Create(StraightRoute(80), d);
  ASSERT_TRUE(env.ok());
  absl::StatusOr<OracleResult> oracle = RunOracle(*env, 0);
  ASSERT_TRUE(oracle.ok());
  EXPECT_EQ(oracle->multi_run_poles, 1);
  EXPECT_EQ(oracle->episode.detected, 1);
}

}  // namespace
}  // namespace flatvpr::nav
