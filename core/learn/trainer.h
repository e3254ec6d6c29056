// The M-step: trains a residual adapter on one or more sessions with the
// FlatVPR losses (paper §3, DESIGN.md §2–3) and Adam / AdamW.
//
// One epoch: the anchor segments (consecutive anchors A, B and the frames in
// between) of every session are shuffled with the seed and packed, whole,
// into minibatches of about `batch_frames` frames. Each minibatch is one
// forward pass, the losses of losses.h (keep pairs and triplets sampled from
// the minibatch's rows with the seeded RNG), one backward pass and one
// optimizer step. Every frame is forwarded once per epoch (an anchor shared
// by two segments that land in different minibatches is forwarded in each).
//
// Adam (Kingma & Ba 2015, Alg. 1) per scalar θ with gradient g, step k ≥ 1:
//   m ← β1 m + (1 − β1) g,   v ← β2 v + (1 − β2) g²
//   θ ← θ − lr · (m / (1 − β1^k)) / (sqrt(v / (1 − β2^k)) + ε)
// AdamW (Loshchilov & Hutter 2019) adds the decoupled decay θ ← θ − lr·λ·θ,
// applied to every tensor (as torch.optim.AdamW does by default).
//
// Determinism: for the same sessions, options (seed included) and thread
// count the trained weights are bit-identical; all reductions of our own are
// sequential and Eigen's GEMM partitions its output, not its sums, across
// threads.
//
// Thread-safety: TrainAdapter may run concurrently with other calls on
// distinct adapters, but it sets Eigen's global thread count for its
// duration (restored on return), so concurrent calls should agree on
// `num_threads`.
#ifndef FLATVPR_CORE_LEARN_TRAINER_H_
#define FLATVPR_CORE_LEARN_TRAINER_H_

#include <atomic>
#include <cstdint>
#include <functional>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/memory_estimate.h"
#include "core/common/types.h"
#include "core/learn/adapter.h"
#include "core/learn/losses.h"

namespace flatvpr::learn {

// One training traversal. Row i of `descriptors` is frame i.
struct TrainingSession {
  DescriptorMatrix descriptors;      // raw f, N × D, finite
  std::vector<double> arc_length_m;  // N, finite, non-decreasing
  std::vector<Pose2> poses;          // N, finite x_m/y_m (θ unused)
  // Anchor frame indices: strictly increasing, first 0, last N − 1, ≥ 2 of
  // them. A segment whose arc length is 0 (a stationary robot) places its
  // interior frames by frame index instead.
  std::vector<int> anchor_indices;

  int num_frames() const { return static_cast<int>(descriptors.rows()); }

  // OK, or InvalidArgument naming the field and index that is wrong.
  absl::Status Validate() const;
};

enum class Optimizer {
  kAdam,
  kAdamW,
};

struct TrainerOptions {
  int epochs = 500;             // full passes over the segments (≥ 0)
  double learning_rate = 1e-4;  // lr (> 0)
  Optimizer optimizer = Optimizer::kAdam;
  double adam_beta1 = 0.9;     // in [0, 1)
  double adam_beta2 = 0.999;   // in [0, 1)
  double adam_epsilon = 1e-8;  // > 0
  double weight_decay = 1e-2;  // λ, AdamW only (≥ 0)
  // Target frames per minibatch; segments are never split, so a batch holds
  // at least one segment and stops growing once it reaches this size. 1024
  // rows keep Eigen's GEMM at full speed (M ≫ its register/cache blocking)
  // and make the optimizer step (~0.7 M scalars at D = 384, H = 512) < 5% of
  // a batch's ~3 GFLOP, while a 5,000-frame session still gets ~5 Adam steps
  // per epoch (2,500 over the default 500 epochs) and every batch spans
  // ~10 segments of 100 m, enough places for L_var's statistics and for
  // triplet negatives beyond d_neg.
  int batch_frames = 1024;
  uint64_t seed = 1;    // shuffling and pair / triplet sampling
  int num_threads = 0;  // Eigen / OpenMP threads; 0 = all cores
  // At most this many (frame, positive) pairs — frames within
  // losses.positive_radius_m of each other, which triplets draw from — are
  // listed; more is ResourceExhausted naming positive_radius_m (their
  // number depends on the route, so it is counted, not estimated). 0: no bound.
  int64_t max_positive_pairs = 0;
  LossOptions losses;

  // OK, or InvalidArgument naming the bad field.
  absl::Status Validate() const;
};

enum class TrainingTermination {
  kCompleted,  // all epochs ran
  kCancelled,  // `cancel` was set; the adapter holds the last finished epoch
  kNonFinite,  // a loss or gradient became NaN/Inf; the adapter is restored
               // to the end of the last finite epoch
};

const char* TrainingTerminationName(TrainingTermination termination);

// Statistics of one finished epoch.
struct EpochStats {
  int epoch = 0;           // 1-based
  int epochs = 0;          // TrainerOptions::epochs
  LossTerms losses;        // mean over the epoch's minibatches, weighted by rows,
                           // each evaluated before that minibatch's step
  double elapsed_s = 0.0;  // since TrainAdapter started
};

using ProgressCallback = std::function<void(const EpochStats&)>;

struct [[nodiscard]] TrainingSummary {
  TrainingTermination termination = TrainingTermination::kCompleted;
  int epochs_run = 0;
  // Losses of the initial and of the returned adapter on one fixed
  // evaluation layout (segments in order, pairs/triplets from the seed), so
  // the two are directly comparable.
  LossTerms initial_losses;
  LossTerms final_losses;
  std::vector<EpochStats> history;  // one per finished epoch
  int num_frames = 0;               // over all sessions
  int batches_per_epoch = 0;        // of the last epoch
  double wall_s = 0.0;
  // Dense-layer multiply-adds of the forward and backward passes
  // (≈ 6·rows·(DH + HH + HD) flops per epoch) over the training wall time.
  double gflops_per_s = 0.0;
};

// Trains `adapter` in place: on entry it is the initial (warm start) adapter,
// on return the trained one. It must not be the identity and its descriptor
// dimension must match every session's. The callback (if not empty) is
// called after every epoch; `cancel` (if not null) is checked before each
// epoch — cancellation is a normal termination, not an error.
// Errors: InvalidArgument for bad options, sessions or a mismatched adapter.
absl::StatusOr<TrainingSummary> TrainAdapter(const std::vector<TrainingSession>& sessions,
                                             const TrainerOptions& options, Adapter* adapter,
                                             const ProgressCallback& on_epoch = {},
                                             const std::atomic<bool>* cancel = nullptr);

// The losses of `adapter` on the evaluation layout TrainAdapter reports
// (initial / final losses). Same errors as TrainAdapter.
absl::StatusOr<LossTerms> EvaluateLosses(const std::vector<TrainingSession>& sessions,
                                         const TrainerOptions& options, const Adapter& adapter);

// Memory TrainAdapter (and the job that loads its sessions) needs for an
// adapter of `config` trained with `options` on `num_frames` frames in all,
// by parameter: the weights with their gradients, Adam moments and saved
// copies (hidden_dim), one minibatch's activations (batch_frames ×
// hidden_dim), the sampled keep pairs and triplets, and the frames
// themselves (the loaded sessions and their training copy). The positive
// pairs, which depend on the route, are bounded separately
// (TrainerOptions::max_positive_pairs).
MemoryEstimate EstimateTrainingMemory(const AdapterConfig& config, const TrainerOptions& options,
                                      int64_t num_frames);

}  // namespace flatvpr::learn

#endif  // FLATVPR_CORE_LEARN_TRAINER_H_
