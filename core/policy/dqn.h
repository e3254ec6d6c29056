// FlatDQN (the paper's Supplementary D; DESIGN.md §8, issue 16): a deep
// Q-network policy for the route POMDP (core/nav/route_env.h), trained on
// short sub-episodes over pre-computed observations. libtorch (CPU) is the
// autograd; this module is the only place in core that links it.
//
// Network: Q(o, ·) = MLP(o) ∈ R^A, o the stacked observation
// (core/nav/observation.h), two hidden ReLU layers of `hidden` units.
// Training (Mnih et al. 2015): per episode a start frame drawn uniformly, at
// most max_episode_steps steps; ε-greedy actions, ε falling linearly from
// epsilon_start to epsilon_end over the first epsilon_decay_fraction of the
// episodes; each transition (the last K landing frames before and after,
// the action, the reward × reward_scale, whether the route ended) goes into
// a replay buffer of replay_capacity transitions (frame indices, not
// observations: observations are rebuilt from the encoded frames); after
// warmup_transitions, one Adam step per environment step on a uniform batch
// of the Huber loss between Q(o, a) and the target
//   y = r + γ · (1 − end) · max_a' Q_target(o', a'),
// Q_target a copy of the network refreshed every target_update_steps steps.
// An episode cut at max_episode_steps is not an end: its target bootstraps.
// Scaling the rewards does not change the optimal policy.
//
// Deterministic for a seed and a thread count (torch::manual_seed,
// at::set_num_threads, and mcl::Rng for the episodes, ε and the batches).
// A DqnPolicy is not thread-safe.
#ifndef FLATVPR_CORE_POLICY_DQN_H_
#define FLATVPR_CORE_POLICY_DQN_H_

#include <cstdint>
#include <memory>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/nav/observation.h"
#include "core/nav/route_env.h"

namespace flatvpr::policy {

struct DqnOptions {
  int episodes = 500;
  int max_episode_steps = 100;
  int replay_capacity = 100000;
  int batch_size = 64;
  int hidden = 256;
  double gamma = 0.99;
  double learning_rate = 5e-4;
  int target_update_steps = 500;
  double epsilon_start = 1.0;
  double epsilon_end = 0.05;
  double epsilon_decay_fraction = 0.5;
  int warmup_transitions = 1000;
  // Rewards are multiplied by this in the targets (+100 per pole → +1).
  double reward_scale = 0.01;
  uint64_t seed = 1;
  // torch's intra-op threads (the result depends on it).
  int threads = 1;

  // InvalidArgument naming the first field out of range.
  absl::Status Validate() const;
};

struct [[nodiscard]] DqnTrainingSummary {
  int episodes = 0;
  int environment_steps = 0;
  int gradient_steps = 0;
  double final_epsilon = 0.0;
  double mean_loss_last_episodes = 0.0;    // over the last 10 % of the episodes
  double mean_return_last_episodes = 0.0;  // likewise (unscaled rewards)
  double wall_s = 0.0;
};

class DqnPolicy {
 public:
  DqnPolicy(DqnPolicy&&) noexcept;
  DqnPolicy& operator=(DqnPolicy&&) noexcept;
  ~DqnPolicy();

  // Trains a network on `env` (the training session's route), the frames'
  // observations built by `encoder` from `encoded` (encoder.Encode of the
  // session's adapted descriptors, one row per frame). InvalidArgument for
  // invalid options or a row count that is not the route's frames.
  static absl::StatusOr<DqnPolicy> Train(nav::RouteEnvironment& env,
                                         const nav::ObservationEncoder& encoder,
                                         const DescriptorMatrix& encoded, const DqnOptions& options,
                                         DqnTrainingSummary* summary = nullptr);

  // The greedy action for the last landings of an episode (frames, rows of
  // `encoded`, the current one last). InvalidArgument for no landing or a
  // frame out of range.
  absl::StatusOr<int> Act(const DescriptorMatrix& encoded, const std::vector<int>& landings) const;
  // Q of every action for the same input.
  absl::StatusOr<std::vector<float>> QValues(const DescriptorMatrix& encoded,
                                             const std::vector<int>& landings) const;

  int observation_dim() const;
  int num_actions() const;

 private:
  struct Impl;
  explicit DqnPolicy(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace flatvpr::policy

#endif  // FLATVPR_CORE_POLICY_DQN_H_
