#include "core/nav/baselines.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace flatvpr::nav {

absl::StatusOr<EpisodeResult> RunEpisode(RouteEnvironment& env, int start_frame,
                                         const Policy& policy) {
  env.Reset(start_frame);
  EpisodeResult result;
  result.detectable = env.DetectablePoles(env.start_frame());
  result.frames.push_back(env.frame());
  while (!env.done()) {
    FLATVPR_ASSIGN_OR_RETURN(const int action, policy(env));
    FLATVPR_ASSIGN_OR_RETURN(const EnvStep step, env.Step(action));
    result.frames.push_back(step.frame);
  }
  result.detected = env.detected();
  result.steps = env.steps();
  result.distance_m = env.distance_m();
  result.episode_return = env.episode_return();
  return result;
}

Policy WithLandings(LandingsPolicy act) {
  auto landings = std::make_shared<std::vector<int>>();
  return [act = std::move(act), landings](const RouteEnvironment& env) -> absl::StatusOr<int> {
    if (env.steps() == 0) landings->clear();
    landings->push_back(env.frame());
    return act(*landings);
  };
}

Policy FixedStridePolicy(const RouteEnvOptions& options, double stride_m) {
  int best = 0;
  for (int k = 1; k < static_cast<int>(options.actions_m.size()); ++k) {
    if (std::abs(options.actions_m[k] - stride_m) < std::abs(options.actions_m[best] - stride_m)) {
      best = k;
    }
  }
  return [best](const RouteEnvironment&) -> absl::StatusOr<int> { return best; };
}

absl::StatusOr<OracleResult> RunOracle(RouteEnvironment& env, int start_frame) {
  const int n = env.num_frames();
  const int start = std::clamp(start_frame, 0, n - 1);
  const SessionDetections& d = env.detections();
  const double threshold = env.options().threshold;
  // The runs of every pole over frames ≥ start, as (first, last) frames.
  std::vector<std::pair<int, int>> runs;
  std::vector<int> open_since(d.num_poles, -1);
  std::vector<int> last_seen(d.num_poles, -2);
  std::vector<int> runs_of(d.num_poles, 0);
  const auto close = [&](int pole) {
    runs.emplace_back(open_since[pole], last_seen[pole]);
    ++runs_of[pole];
    open_since[pole] = -1;
  };
  for (int f = start; f < n; ++f) {
    for (int k = d.begin[f]; k < d.begin[f + 1]; ++k) {
      if (d.detections[k].confidence < threshold) continue;
      const int pole = d.detections[k].pole;
      if (open_since[pole] >= 0 && last_seen[pole] != f - 1) close(pole);
      if (open_since[pole] < 0) open_since[pole] = f;
      last_seen[pole] = f;
    }
  }
  OracleResult result;
  for (int pole = 0; pole < d.num_poles; ++pole) {
    if (open_since[pole] >= 0) close(pole);
    if (runs_of[pole] > 1) ++result.multi_run_poles;
  }
  std::sort(runs.begin(), runs.end());
  // The runs a jump i → j passes: first frame after i, last frame before j.
  const auto missed = [&](int i, int j) {
    int count = 0;
    auto it = std::upper_bound(runs.begin(), runs.end(), std::make_pair(i, n));
    for (; it != runs.end() && it->first < j; ++it) count += it->second < j;
    return count;
  };
  // (missed runs, steps) to land on each frame, lexicographic; the landing
  // frames increase, so one forward pass.
  constexpr int kNone = std::numeric_limits<int>::max();
  std::vector<std::pair<int, int>> cost(n, {kNone, kNone});
  std::vector<int> parent(n, -1), parent_action(n, -1);
  cost[start] = {0, 0};
  for (int i = start; i < n - 1; ++i) {
    if (cost[i].first == kNone) continue;
    for (int a = 0; a < env.num_actions(); ++a) {
      const int j = env.Land(i, a);
      const std::pair<int, int> via = {cost[i].first + missed(i, j), cost[i].second + 1};
      if (via < cost[j]) {
        cost[j] = via;
        parent[j] = i;
        parent_action[j] = a;
      }
    }
  }
  result.missed_runs = cost[n - 1].first;
  std::vector<int> actions;
  for (int j = n - 1; j != start; j = parent[j]) actions.push_back(parent_action[j]);
  std::reverse(actions.begin(), actions.end());
  size_t next = 0;
  FLATVPR_ASSIGN_OR_RETURN(
      result.episode, RunEpisode(env, start, [&](const RouteEnvironment&) -> absl::StatusOr<int> {
        if (next >= actions.size()) return absl::InternalError("route oracle: the path ran out");
        return actions[next++];
      }));
  return result;
}

}  // namespace flatvpr::nav
