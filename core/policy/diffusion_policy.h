// FlatDM (the paper's Supplementary D; DESIGN.md §8, issue 16): a conditional
// action-diffusion policy for the route POMDP, on libtorch (CPU).
//
// ActionDiffusion: a denoising diffusion model (Ho et al. 2020) of a scalar
// action u ∈ [−1, 1] given a condition vector c. Forward process over T
// steps with the cosine schedule (Nichol & Dhariwal 2021),
//   ᾱ_t = cos²(π/2 · (t/T + s)/(1 + s)) / cos²(π/2 · s/(1 + s)),  s = 0.008,
//   u_t = √ᾱ_t u_0 + √(1 − ᾱ_t) ε,  ε ~ N(0, 1),  t = 1 … T,
// a denoiser MLP û_0(c, u_t, t) (c, u_t and a sinusoidal embedding of t; two
// hidden ReLU layers) trained on ‖û_0 − u_0‖² over uniform t (Adam,
// batches). It predicts the clean action, not the noise: at t = T, ᾱ_T ≈ 6·10⁻⁶
// here, and a noise prediction's u_0 = (u_t − √(1 − ᾱ_t) ε̂)/√ᾱ_t multiplies
// its error by ~400 (a test of a known distribution failed so with 4 steps).
// Sampling: DDIM (Song et al. 2021, η = 0 by default) over S of the T steps,
// the DDIM paper's "linear" sub-sequence t = 1 + i·⌊T/S⌋, i = S−1 … 0 (T = 20,
// S = 4: 16, 11, 6, 1), from u ~ N(0, 1):
//   û_0 = clamp(û_0(c, u_t, t), −1, 1),  ε̂ = (u_t − √ᾱ_t û_0) / √(1 − ᾱ_t),
//   u_t' = √ᾱ_t' û_0 + √(1 − ᾱ_t' − σ²) ε̂ + σ z,
//   σ² = η² (1 − ᾱ_t')/(1 − ᾱ_t) (1 − ᾱ_t/ᾱ_t'),  z ~ N(0, 1)
// (ᾱ_0 = 1: the last step gives û_0). The paper: T = 20, S = 4. Starting at
// t = T instead, where ᾱ_T ≈ 6·10⁻⁶, the first step's û_0 is the mean of
// the actions and the samples lose their spread (a test's three modes came
// back with weights 0.65 and 0.11 for 0.5 and 0.2).
//
// FlatDmPolicy: the condition is the stacked observation (core/nav/
// observation.h); the action a_k ∈ A is u = the position of log a_k in
// [log min A, log max A], mapped to [−1, 1], and a sample is decoded to the
// nearest action in that scale. Trained on logged trajectories: the
// oracle's (core/nav/baselines.h) on the training session, from start frames
// drawn uniformly, each cut at max_episode_steps; each landing's observation
// and the action the oracle took there (the smallest action that lands on
// the oracle's next frame) are one example.
//
// Deterministic for a seed and a thread count (torch::manual_seed,
// at::set_num_threads; mcl::Rng for the data order, the training noise and
// the sampling noise). Not thread-safe.
#ifndef FLATVPR_CORE_POLICY_DIFFUSION_POLICY_H_
#define FLATVPR_CORE_POLICY_DIFFUSION_POLICY_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/nav/observation.h"
#include "core/nav/route_env.h"

namespace flatvpr::policy {

struct DiffusionOptions {
  int diffusion_steps = 20;  // T
  int sampling_steps = 4;    // S (DDIM)
  // DDIM's η: 0 deterministic, 1 the DDPM posterior's noise at each step.
  double eta = 0.0;
  int hidden = 256;
  int time_embedding = 32;  // sinusoidal features of t
  int batch_size = 256;
  int gradient_steps = 20000;
  double learning_rate = 1e-3;
  uint64_t seed = 1;
  int threads = 1;  // torch's intra-op threads

  // InvalidArgument naming the first field out of range.
  absl::Status Validate() const;
};

struct [[nodiscard]] DiffusionTrainingSummary {
  int examples = 0;
  int gradient_steps = 0;
  double mean_loss_last_steps = 0.0;  // over the last 10 % of the steps
  double wall_s = 0.0;
};

// The model of u given c (header comment).
class ActionDiffusion {
 public:
  ActionDiffusion(ActionDiffusion&&) noexcept;
  ActionDiffusion& operator=(ActionDiffusion&&) noexcept;
  ~ActionDiffusion();

  // Fits the denoiser to (condition of example i, actions[i]), actions in
  // [−1, 1]; condition_of(i, out) writes example i's condition_dim values.
  // InvalidArgument for invalid options, no example, condition_dim < 0, or
  // an action outside [−1, 1] or not finite.
  static absl::StatusOr<ActionDiffusion> Train(
      int condition_dim, const std::function<void(int example, float* out)>& condition_of,
      const std::vector<float>& actions, const DiffusionOptions& options,
      DiffusionTrainingSummary* summary = nullptr);

  // One DDIM sample of u for `condition` (condition_dim() values) from the
  // model's own noise stream. InvalidArgument for a wrong size.
  absl::StatusOr<float> Sample(const float* condition, int size);

  int condition_dim() const;

 private:
  struct Impl;
  explicit ActionDiffusion(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

struct FlatDmOptions {
  DiffusionOptions diffusion;
  // Logged oracle episodes and their length.
  int episodes = 500;
  int max_episode_steps = 100;

  absl::Status Validate() const;
};

class FlatDmPolicy {
 public:
  // Trains on the oracle's trajectories in `env` (the training session),
  // observations by `encoder` from `encoded` (one row per frame).
  // InvalidArgument for invalid options or a row count that is not the
  // route's frames.
  static absl::StatusOr<FlatDmPolicy> Train(nav::RouteEnvironment& env,
                                            const nav::ObservationEncoder& encoder,
                                            const DescriptorMatrix& encoded,
                                            const FlatDmOptions& options,
                                            DiffusionTrainingSummary* summary = nullptr);

  // The sampled action for the landings of an episode (frames, rows of
  // `encoded`, the current one last). InvalidArgument for no landing or a
  // frame out of range.
  absl::StatusOr<int> Act(const DescriptorMatrix& encoded, const std::vector<int>& landings);

  // The scale of the actions: u of action k, and the action nearest to u.
  static float ActionToUnit(const std::vector<double>& actions_m, int action);
  static int UnitToAction(const std::vector<double>& actions_m, float u);

 private:
  FlatDmPolicy(ActionDiffusion model, const nav::ObservationEncoder& encoder,
               std::vector<double> actions_m);

  ActionDiffusion model_;
  nav::ObservationEncoder encoder_;
  std::vector<double> actions_m_;
  std::vector<float> observation_;
};

}  // namespace flatvpr::policy

#endif  // FLATVPR_CORE_POLICY_DIFFUSION_POLICY_H_
