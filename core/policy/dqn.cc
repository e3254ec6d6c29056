#include "core/policy/dqn.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/mcl/random.h"

namespace flatvpr::policy {
namespace {

struct QNetImpl : torch::nn::Module {
  QNetImpl(int input, int hidden, int actions)
      : l1(register_module("l1", torch::nn::Linear(input, hidden))),
        l2(register_module("l2", torch::nn::Linear(hidden, hidden))),
        l3(register_module("l3", torch::nn::Linear(hidden, actions))) {}
  torch::Tensor forward(torch::Tensor x) {
    return l3->forward(torch::relu(l2->forward(torch::relu(l1->forward(x)))));
  }
  torch::nn::Linear l1, l2, l3;
};
TORCH_MODULE(QNet);

void CopyParameters(const QNet& from, QNet& to) {
  torch::NoGradGuard no_grad;
  const std::vector<torch::Tensor> source = from->parameters();
  std::vector<torch::Tensor> target = to->parameters();
  for (size_t k = 0; k < source.size(); ++k) target[k].copy_(source[k]);
}

// The last K of `landings` as a fixed-size slot list (−1: empty, oldest first).
void LastFrames(const std::vector<int>& landings, int k, int* out) {
  const int have = std::min<int>(k, static_cast<int>(landings.size()));
  for (int j = 0; j < k - have; ++j) out[j] = -1;
  for (int j = 0; j < have; ++j) out[k - have + j] = landings[landings.size() - have + j];
}

// The observation of slot list `frames` (K entries, −1 empty) into out.
void Observe(const nav::ObservationEncoder& encoder, const DescriptorMatrix& encoded,
             const int* frames, float* out) {
  std::vector<int> landings;
  for (int j = 0; j < encoder.options().stack; ++j) {
    if (frames[j] >= 0) landings.push_back(frames[j]);
  }
  encoder.Stack(encoded, landings, out);
}

int Argmax(const torch::Tensor& q) { return static_cast<int>(q.argmax(1).item<int64_t>()); }

}  // namespace

absl::Status DqnOptions::Validate() const {
  const auto bad = [](const char* field, double value) {
    return absl::InvalidArgumentError(
        absl::StrCat("DQN options: ", field, " out of range: ", value));
  };
  if (episodes < 1) return bad("episodes", episodes);
  if (max_episode_steps < 1) return bad("max_episode_steps", max_episode_steps);
  if (replay_capacity < batch_size) return bad("replay_capacity", replay_capacity);
  if (batch_size < 1) return bad("batch_size", batch_size);
  if (hidden < 1) return bad("hidden", hidden);
  if (!(gamma >= 0.0 && gamma < 1.0)) return bad("gamma", gamma);
  if (!(learning_rate > 0.0 && std::isfinite(learning_rate))) {
    return bad("learning_rate", learning_rate);
  }
  if (target_update_steps < 1) return bad("target_update_steps", target_update_steps);
  if (!(epsilon_start >= 0.0 && epsilon_start <= 1.0)) return bad("epsilon_start", epsilon_start);
  if (!(epsilon_end >= 0.0 && epsilon_end <= 1.0)) return bad("epsilon_end", epsilon_end);
  if (!(epsilon_decay_fraction > 0.0 && epsilon_decay_fraction <= 1.0)) {
    return bad("epsilon_decay_fraction", epsilon_decay_fraction);
  }
  if (warmup_transitions < 0) return bad("warmup_transitions", warmup_transitions);
  if (!(reward_scale > 0.0 && std::isfinite(reward_scale)))
    return bad("reward_scale", reward_scale);
  if (threads < 1) return bad("threads", threads);
  return absl::OkStatus();
}

struct DqnPolicy::Impl {
  Impl(const nav::ObservationEncoder& e, int hidden, int actions)
      : encoder(e), network(e.observation_dim(), hidden, actions), num_actions(actions) {}
  nav::ObservationEncoder encoder;
  QNet network;
  int num_actions;
};

DqnPolicy::DqnPolicy(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
DqnPolicy::DqnPolicy(DqnPolicy&&) noexcept = default;
DqnPolicy& DqnPolicy::operator=(DqnPolicy&&) noexcept = default;
DqnPolicy::~DqnPolicy() = default;

int DqnPolicy::observation_dim() const { return impl_->encoder.observation_dim(); }
int DqnPolicy::num_actions() const { return impl_->num_actions; }

absl::StatusOr<DqnPolicy> DqnPolicy::Train(nav::RouteEnvironment& env,
                                           const nav::ObservationEncoder& encoder,
                                           const DescriptorMatrix& encoded,
                                           const DqnOptions& options, DqnTrainingSummary* summary) {
  if (absl::Status status = options.Validate(); !status.ok()) return status;
  if (encoded.rows() != env.num_frames() || encoded.cols() != encoder.frame_dim()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "DQN: ", encoded.rows(), " × ", encoded.cols(), " encoded frames for a route of ",
        env.num_frames(), " frames and an encoder of ", encoder.frame_dim(), " dimensions"));
  }
  const auto start_time = std::chrono::steady_clock::now();
  torch::manual_seed(options.seed);
  at::set_num_threads(options.threads);
  const int k = encoder.options().stack;
  const int dim = encoder.observation_dim();
  const int actions = env.num_actions();
  auto impl = std::make_unique<Impl>(encoder, options.hidden, actions);
  QNet& online = impl->network;
  QNet target(dim, options.hidden, actions);
  CopyParameters(online, target);
  torch::optim::Adam optimizer(online->parameters(),
                               torch::optim::AdamOptions(options.learning_rate));
  mcl::Rng rng(options.seed);

  // The replay buffer, a ring of frame indices.
  const int capacity = options.replay_capacity;
  std::vector<int> state_frames(static_cast<size_t>(capacity) * k);
  std::vector<int> next_frames(static_cast<size_t>(capacity) * k);
  std::vector<int64_t> buffer_action(capacity);
  std::vector<float> buffer_reward(capacity), buffer_end(capacity);
  int stored = 0, next_slot = 0;

  std::vector<float> observation(dim);
  std::vector<float> batch_states(static_cast<size_t>(options.batch_size) * dim);
  std::vector<float> batch_next(static_cast<size_t>(options.batch_size) * dim);
  std::vector<int64_t> batch_action(options.batch_size);
  std::vector<float> batch_reward(options.batch_size), batch_end(options.batch_size);
  std::vector<double> episode_loss, episode_return;
  int environment_steps = 0, gradient_steps = 0;
  double epsilon = options.epsilon_start;
  const int decay_episodes =
      std::max(1, static_cast<int>(std::lround(options.epsilon_decay_fraction * options.episodes)));

  for (int episode = 0; episode < options.episodes; ++episode) {
    epsilon =
        options.epsilon_start + (options.epsilon_end - options.epsilon_start) *
                                    std::min(1.0, static_cast<double>(episode) / decay_episodes);
    const int start = static_cast<int>(rng.Uniform() * (env.num_frames() - 1));
    env.Reset(start);
    std::vector<int> landings = {start};
    double loss_sum = 0.0;
    int loss_count = 0;
    for (int t = 0; t < options.max_episode_steps && !env.done(); ++t) {
      int action;
      if (rng.Uniform() < epsilon) {
        action = std::min(actions - 1, static_cast<int>(rng.Uniform() * actions));
      } else {
        encoder.Stack(encoded, landings, observation.data());
        torch::NoGradGuard no_grad;
        action = Argmax(online->forward(torch::from_blob(observation.data(), {1, dim})));
      }
      int before[64];
      LastFrames(landings, k, before);
      FLATVPR_ASSIGN_OR_RETURN(const nav::EnvStep step, env.Step(action));
      ++environment_steps;
      landings.push_back(step.frame);
      const int slot = next_slot;
      std::copy(before, before + k, state_frames.begin() + static_cast<size_t>(slot) * k);
      LastFrames(landings, k, next_frames.data() + static_cast<size_t>(slot) * k);
      buffer_action[slot] = action;
      buffer_reward[slot] = static_cast<float>(step.reward * options.reward_scale);
      // The route's end is terminal; a cut sub-episode is not.
      buffer_end[slot] = step.frame == env.num_frames() - 1 ? 1.0f : 0.0f;
      next_slot = (next_slot + 1) % capacity;
      stored = std::min(stored + 1, capacity);
      if (stored < std::max(options.batch_size, options.warmup_transitions)) continue;

      for (int b = 0; b < options.batch_size; ++b) {
        const int i = std::min(stored - 1, static_cast<int>(rng.Uniform() * stored));
        Observe(encoder, encoded, state_frames.data() + static_cast<size_t>(i) * k,
                batch_states.data() + static_cast<size_t>(b) * dim);
        Observe(encoder, encoded, next_frames.data() + static_cast<size_t>(i) * k,
                batch_next.data() + static_cast<size_t>(b) * dim);
        batch_action[b] = buffer_action[i];
        batch_reward[b] = buffer_reward[i];
        batch_end[b] = buffer_end[i];
      }
      const torch::Tensor states = torch::from_blob(batch_states.data(), {options.batch_size, dim});
      const torch::Tensor next = torch::from_blob(batch_next.data(), {options.batch_size, dim});
      const torch::Tensor taken =
          torch::from_blob(batch_action.data(), {options.batch_size, 1}, torch::kInt64);
      const torch::Tensor reward = torch::from_blob(batch_reward.data(), {options.batch_size});
      const torch::Tensor end = torch::from_blob(batch_end.data(), {options.batch_size});
      torch::Tensor y;
      {
        torch::NoGradGuard no_grad;
        const torch::Tensor best_next = std::get<0>(target->forward(next).max(1));
        y = reward + static_cast<float>(options.gamma) * (1.0f - end) * best_next;
      }
      const torch::Tensor q = online->forward(states).gather(1, taken).squeeze(1);
      const torch::Tensor loss = torch::smooth_l1_loss(q, y);
      optimizer.zero_grad();
      loss.backward();
      optimizer.step();
      ++gradient_steps;
      loss_sum += loss.item<float>();
      ++loss_count;
      if (gradient_steps % options.target_update_steps == 0) CopyParameters(online, target);
    }
    episode_loss.push_back(loss_count > 0 ? loss_sum / loss_count : 0.0);
    episode_return.push_back(env.episode_return());
  }
  if (summary != nullptr) {
    summary->episodes = options.episodes;
    summary->environment_steps = environment_steps;
    summary->gradient_steps = gradient_steps;
    summary->final_epsilon = epsilon;
    const size_t tail = std::max<size_t>(1, episode_loss.size() / 10);
    double loss = 0.0, ret = 0.0;
    for (size_t e = episode_loss.size() - tail; e < episode_loss.size(); ++e) {
      loss += episode_loss[e];
      ret += episode_return[e];
    }
    summary->mean_loss_last_episodes = loss / tail;
    summary->mean_return_last_episodes = ret / tail;
    summary->wall_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
  }
  return DqnPolicy(std::move(impl));
}

absl::StatusOr<std::vector<float>> DqnPolicy::QValues(const DescriptorMatrix& encoded,
                                                      const std::vector<int>& landings) const {
  if (landings.empty()) return absl::InvalidArgumentError("DQN: no landing to act on");
  if (encoded.cols() != impl_->encoder.frame_dim()) {
    return absl::InvalidArgumentError(absl::StrCat("DQN: encoded frames of dimension ",
                                                   encoded.cols(), ", expected ",
                                                   impl_->encoder.frame_dim()));
  }
  for (const int frame : landings) {
    if (frame < 0 || frame >= encoded.rows()) {
      return absl::InvalidArgumentError(absl::StrCat("DQN: frame ", frame, " out of range"));
    }
  }
  std::vector<float> observation(impl_->encoder.observation_dim());
  impl_->encoder.Stack(encoded, landings, observation.data());
  torch::NoGradGuard no_grad;
  const torch::Tensor q = impl_->network->forward(
      torch::from_blob(observation.data(), {1, static_cast<int64_t>(observation.size())}));
  std::vector<float> values(impl_->num_actions);
  const torch::Tensor flat = q.contiguous().view({-1});
  std::copy(flat.data_ptr<float>(), flat.data_ptr<float>() + impl_->num_actions, values.begin());
  return values;
}

absl::StatusOr<int> DqnPolicy::Act(const DescriptorMatrix& encoded,
                                   const std::vector<int>& landings) const {
  FLATVPR_ASSIGN_OR_RETURN(const std::vector<float> q, QValues(encoded, landings));
  return static_cast<int>(std::max_element(q.begin(), q.end()) - q.begin());
}

}  // namespace flatvpr::policy
