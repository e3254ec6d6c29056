#include "core/policy/diffusion_policy.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numbers>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/mcl/random.h"
#include "core/nav/baselines.h"

namespace flatvpr::policy {
namespace {

struct DenoiserImpl : torch::nn::Module {
  DenoiserImpl(int input, int hidden)
      : l1(register_module("l1", torch::nn::Linear(input, hidden))),
        l2(register_module("l2", torch::nn::Linear(hidden, hidden))),
        l3(register_module("l3", torch::nn::Linear(hidden, 1))) {}
  torch::Tensor forward(torch::Tensor x) {
    return l3->forward(torch::relu(l2->forward(torch::relu(l1->forward(x)))));
  }
  torch::nn::Linear l1, l2, l3;
};
TORCH_MODULE(Denoiser);

// ᾱ_0 … ᾱ_T of the cosine schedule, each β_t at most 0.999.
std::vector<double> CosineAlphaBar(int steps) {
  constexpr double kOffset = 0.008;
  const auto f = [&](double t) {
    const double c = std::cos(0.5 * std::numbers::pi * (t / steps + kOffset) / (1.0 + kOffset));
    return c * c;
  };
  std::vector<double> alpha_bar(steps + 1, 1.0);
  for (int t = 1; t <= steps; ++t) {
    const double beta = std::min(0.999, 1.0 - f(t) / f(t - 1));
    alpha_bar[t] = alpha_bar[t - 1] * (1.0 - beta);
  }
  return alpha_bar;
}

// The sinusoidal features of step t into out[0 .. size).
void TimeEmbedding(int t, int size, float* out) {
  const int half = size / 2;
  for (int j = 0; j < half; ++j) {
    const double frequency = std::pow(1000.0, -static_cast<double>(j) / std::max(1, half));
    out[j] = static_cast<float>(std::sin(t * frequency));
    out[half + j] = static_cast<float>(std::cos(t * frequency));
  }
  if (size % 2 == 1) out[size - 1] = 0.0f;
}

}  // namespace

absl::Status DiffusionOptions::Validate() const {
  const auto bad = [](const char* field, double value) {
    return absl::InvalidArgumentError(
        absl::StrCat("diffusion options: ", field, " out of range: ", value));
  };
  if (diffusion_steps < 2 || diffusion_steps > 1000) return bad("diffusion_steps", diffusion_steps);
  if (sampling_steps < 1 || sampling_steps > diffusion_steps) {
    return bad("sampling_steps", sampling_steps);
  }
  if (hidden < 1) return bad("hidden", hidden);
  if (time_embedding < 0) return bad("time_embedding", time_embedding);
  if (batch_size < 1) return bad("batch_size", batch_size);
  if (gradient_steps < 1) return bad("gradient_steps", gradient_steps);
  if (!(learning_rate > 0.0 && std::isfinite(learning_rate))) {
    return bad("learning_rate", learning_rate);
  }
  if (threads < 1) return bad("threads", threads);
  return absl::OkStatus();
}

absl::Status FlatDmOptions::Validate() const {
  if (absl::Status status = diffusion.Validate(); !status.ok()) return status;
  if (episodes < 1 || max_episode_steps < 1) {
    return absl::InvalidArgumentError(absl::StrCat("FlatDM options: episodes (", episodes,
                                                   ") and max_episode_steps (", max_episode_steps,
                                                   ") must be >= 1"));
  }
  return absl::OkStatus();
}

struct ActionDiffusion::Impl {
  Impl(const DiffusionOptions& o, int dim)
      : options(o),
        condition_dim(dim),
        denoiser(dim + 1 + o.time_embedding, o.hidden),
        alpha_bar(CosineAlphaBar(o.diffusion_steps)),
        rng(o.seed ^ 0x5DEECE66DULL) {}
  DiffusionOptions options;
  int condition_dim;
  Denoiser denoiser;
  std::vector<double> alpha_bar;
  mcl::Rng rng;  // sampling noise
  std::vector<float> input;
};

ActionDiffusion::ActionDiffusion(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
ActionDiffusion::ActionDiffusion(ActionDiffusion&&) noexcept = default;
ActionDiffusion& ActionDiffusion::operator=(ActionDiffusion&&) noexcept = default;
ActionDiffusion::~ActionDiffusion() = default;

int ActionDiffusion::condition_dim() const { return impl_->condition_dim; }

absl::StatusOr<ActionDiffusion> ActionDiffusion::Train(
    int condition_dim, const std::function<void(int example, float* out)>& condition_of,
    const std::vector<float>& actions, const DiffusionOptions& options,
    DiffusionTrainingSummary* summary) {
  if (absl::Status status = options.Validate(); !status.ok()) return status;
  if (actions.empty() || condition_dim < 0) {
    return absl::InvalidArgumentError("action diffusion: no example to train on");
  }
  for (size_t i = 0; i < actions.size(); ++i) {
    if (!(actions[i] >= -1.0f && actions[i] <= 1.0f)) {
      return absl::InvalidArgumentError(
          absl::StrCat("action diffusion: action ", i, " is ", actions[i], ", not in [-1, 1]"));
    }
  }
  const auto start_time = std::chrono::steady_clock::now();
  torch::manual_seed(options.seed);
  at::set_num_threads(options.threads);
  auto impl = std::make_unique<Impl>(options, condition_dim);
  const int width = condition_dim + 1 + options.time_embedding;
  const int batch = options.batch_size;
  torch::optim::Adam optimizer(impl->denoiser->parameters(),
                               torch::optim::AdamOptions(options.learning_rate));
  mcl::Rng rng(options.seed);
  std::vector<float> input(static_cast<size_t>(batch) * width);
  std::vector<float> target_u(batch);
  const int examples = static_cast<int>(actions.size());
  std::vector<double> losses;
  losses.reserve(options.gradient_steps);
  for (int step = 0; step < options.gradient_steps; ++step) {
    for (int b = 0; b < batch; ++b) {
      const int i = std::min(examples - 1, static_cast<int>(rng.Uniform() * examples));
      const int t = 1 + std::min(options.diffusion_steps - 1,
                                 static_cast<int>(rng.Uniform() * options.diffusion_steps));
      const double eps = rng.Normal();
      float* row = input.data() + static_cast<size_t>(b) * width;
      condition_of(i, row);
      const double a = impl->alpha_bar[t];
      row[condition_dim] = static_cast<float>(std::sqrt(a) * actions[i] + std::sqrt(1.0 - a) * eps);
      TimeEmbedding(t, options.time_embedding, row + condition_dim + 1);
      target_u[b] = actions[i];
    }
    const torch::Tensor x = torch::from_blob(input.data(), {batch, width});
    const torch::Tensor target = torch::from_blob(target_u.data(), {batch, 1});
    const torch::Tensor loss = torch::mse_loss(impl->denoiser->forward(x), target);
    optimizer.zero_grad();
    loss.backward();
    optimizer.step();
    losses.push_back(loss.item<float>());
  }
  if (summary != nullptr) {
    summary->examples = examples;
    summary->gradient_steps = options.gradient_steps;
    const size_t tail = std::max<size_t>(1, losses.size() / 10);
    double sum = 0.0;
    for (size_t k = losses.size() - tail; k < losses.size(); ++k) sum += losses[k];
    summary->mean_loss_last_steps = sum / tail;
    summary->wall_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
  }
  return ActionDiffusion(std::move(impl));
}

absl::StatusOr<float> ActionDiffusion::Sample(const float* condition, int size) {
  Impl& m = *impl_;
  if (size != m.condition_dim) {
    return absl::InvalidArgumentError(absl::StrCat("action diffusion: a condition of ", size,
                                                   " values, expected ", m.condition_dim));
  }
  const int width = m.condition_dim + 1 + m.options.time_embedding;
  m.input.resize(width);
  std::copy(condition, condition + size, m.input.begin());
  const int steps = m.options.diffusion_steps;
  const int samples = m.options.sampling_steps;
  double u = m.rng.Normal();
  torch::NoGradGuard no_grad;
  // The DDIM paper's "linear" sub-sequence: τ_i = c·i (0-based steps), c = T / S.
  std::vector<int> schedule;
  for (int k = samples - 1; k >= 0; --k) schedule.push_back(1 + k * (steps / samples));
  for (size_t k = 0; k < schedule.size(); ++k) {
    const int t = schedule[k];
    const int next = k + 1 < schedule.size() ? schedule[k + 1] : 0;
    m.input[m.condition_dim] = static_cast<float>(u);
    TimeEmbedding(t, m.options.time_embedding, m.input.data() + m.condition_dim + 1);
    const double a = m.alpha_bar[t];
    const double u0 = std::clamp(
        static_cast<double>(
            m.denoiser->forward(torch::from_blob(m.input.data(), {1, width})).item<float>()),
        -1.0, 1.0);
    const double eps = (u - std::sqrt(a) * u0) / std::sqrt(1.0 - a);
    if (next == 0) return static_cast<float>(u0);
    const double a_next = m.alpha_bar[next];
    const double eta = m.options.eta;
    const double sigma_sq = eta * eta * (1.0 - a_next) / (1.0 - a) * (1.0 - a / a_next);
    u = std::sqrt(a_next) * u0 + std::sqrt(std::max(0.0, 1.0 - a_next - sigma_sq)) * eps +
        std::sqrt(sigma_sq) * m.rng.Normal();
  }
  return static_cast<float>(u);
}

float FlatDmPolicy::ActionToUnit(const std::vector<double>& actions_m, int action) {
  const auto [lo, hi] = std::minmax_element(actions_m.begin(), actions_m.end());
  if (*hi <= *lo) return 0.0f;
  const double x = (std::log(actions_m[action]) - std::log(*lo)) / (std::log(*hi) - std::log(*lo));
  return static_cast<float>(2.0 * x - 1.0);
}

int FlatDmPolicy::UnitToAction(const std::vector<double>& actions_m, float u) {
  int best = 0;
  for (int k = 1; k < static_cast<int>(actions_m.size()); ++k) {
    if (std::abs(ActionToUnit(actions_m, k) - u) < std::abs(ActionToUnit(actions_m, best) - u)) {
      best = k;
    }
  }
  return best;
}

FlatDmPolicy::FlatDmPolicy(ActionDiffusion model, const nav::ObservationEncoder& encoder,
                           std::vector<double> actions_m)
    : model_(std::move(model)),
      encoder_(encoder),
      actions_m_(std::move(actions_m)),
      observation_(encoder.observation_dim()) {}

absl::StatusOr<FlatDmPolicy> FlatDmPolicy::Train(nav::RouteEnvironment& env,
                                                 const nav::ObservationEncoder& encoder,
                                                 const DescriptorMatrix& encoded,
                                                 const FlatDmOptions& options,
                                                 DiffusionTrainingSummary* summary) {
  if (absl::Status status = options.Validate(); !status.ok()) return status;
  if (encoded.rows() != env.num_frames() || encoded.cols() != encoder.frame_dim()) {
    return absl::InvalidArgumentError(absl::StrCat(
        "FlatDM: ", encoded.rows(), " × ", encoded.cols(), " encoded frames for a route of ",
        env.num_frames(), " frames and an encoder of ", encoder.frame_dim(), " dimensions"));
  }
  // The oracle's landings from random starts: each decision's history and action.
  const int k = encoder.options().stack;
  std::vector<int> history;  // k frames per example (−1: none)
  std::vector<float> actions;
  mcl::Rng rng(options.diffusion.seed);
  const std::vector<double>& actions_m = env.options().actions_m;
  for (int episode = 0; episode < options.episodes; ++episode) {
    const int start = static_cast<int>(rng.Uniform() * (env.num_frames() - 1));
    FLATVPR_ASSIGN_OR_RETURN(const nav::OracleResult oracle, nav::RunOracle(env, start));
    const std::vector<int>& frames = oracle.episode.frames;
    const int decisions = std::min<int>(options.max_episode_steps, frames.size() - 1);
    for (int d = 0; d < decisions; ++d) {
      int action = -1;
      for (int a = 0; a < env.num_actions() && action < 0; ++a) {
        if (env.Land(frames[d], a) == frames[d + 1]) action = a;
      }
      if (action < 0) return absl::InternalError("FlatDM: an oracle step no action makes");
      for (int j = k - 1; j >= 0; --j) history.push_back(d - j >= 0 ? frames[d - j] : -1);
      actions.push_back(ActionToUnit(actions_m, action));
    }
  }
  const auto condition_of = [&](int example, float* out) {
    std::vector<int> landings;
    for (int j = 0; j < k; ++j) {
      const int f = history[static_cast<size_t>(example) * k + j];
      if (f >= 0) landings.push_back(f);
    }
    encoder.Stack(encoded, landings, out);
  };
  FLATVPR_ASSIGN_OR_RETURN(ActionDiffusion model,
                           ActionDiffusion::Train(encoder.observation_dim(), condition_of, actions,
                                                  options.diffusion, summary));
  return FlatDmPolicy(std::move(model), encoder, actions_m);
}

absl::StatusOr<int> FlatDmPolicy::Act(const DescriptorMatrix& encoded,
                                      const std::vector<int>& landings) {
  if (landings.empty()) return absl::InvalidArgumentError("FlatDM: no landing to act on");
  if (encoded.cols() != encoder_.frame_dim()) {
    return absl::InvalidArgumentError(absl::StrCat("FlatDM: encoded frames of dimension ",
                                                   encoded.cols(), ", expected ",
                                                   encoder_.frame_dim()));
  }
  for (const int frame : landings) {
    if (frame < 0 || frame >= encoded.rows()) {
      return absl::InvalidArgumentError(absl::StrCat("FlatDM: frame ", frame, " out of range"));
    }
  }
  encoder_.Stack(encoded, landings, observation_.data());
  FLATVPR_ASSIGN_OR_RETURN(
      const float u, model_.Sample(observation_.data(), static_cast<int>(observation_.size())));
  return UnitToAction(actions_m_, u);
}

}  // namespace flatvpr::policy
