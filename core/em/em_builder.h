// Self-organizing map construction: the EM-style alternation of the paper's
// Supplementary A (DESIGN.md §3) between training the adapter (M-step,
// core/learn/trainer.h) and re-selecting the anchors (E-step,
// core/map/anchor_selection.h), with validation and rollback.
//
//   iteration 0:  S_0 = uniform anchors every anchor_spacing_m;
//                 M-step: train the initial adapter on S_0 (initial_training)
//   iteration k:  E-step: S_k from the adapter of k − 1 (keep_ratio of S_k−1,
//                 the budget |S_0| unless set otherwise);
//                 M-step: warm-started from k − 1, epochs_per_iteration epochs
//   after each:   validate (adapter_k, S_k) and record L_flat, J(S_k, S_k−1),
//                 the validation MRR, the anchor count and the map's bytes
//   finally:      roll back to the best validated iteration. The identity
//                 adapter (raw features) on S_0 is always a candidate too: a
//                 build never ships an adapter that validates worse than none.
//
// Validation uses held-out frames of the training traversals only (every
// validation_stride-th frame, never an anchor and never trained on), never
// an evaluation season: each traversal's held-out frames are queried
// against the map of the first traversal (dense mode at its training
// frames' arc lengths) and scored within τ of their true positions; the
// validation MRR is the mean over traversals.
//
// Traversals after the first train the adapter too (on their own uniform
// anchors) and feed the robustness criterion: each is aligned to the first
// by position (its nearest frame to each of the first's frames).
//
// Thread-safety: RunEm may run concurrently with other calls; see
// learn::TrainAdapter for the thread-count caveat.
#ifndef FLATVPR_CORE_EM_EM_BUILDER_H_
#define FLATVPR_CORE_EM_EM_BUILDER_H_

#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/learn/adapter.h"
#include "core/learn/trainer.h"
#include "core/map/anchor_selection.h"
#include "core/map/metric.h"
#include "core/query/evaluation.h"

namespace flatvpr::em {

struct EmOptions {
  int iterations = 5;               // K rounds after iteration 0 (≥ 0)
  double anchor_spacing_m = 100.0;  // S_0's uniform spacing, metres (> 0)
  // Anchors of every S_k (first and last included); 0: |S_0|, the count the
  // uniform spacing gives (the fair comparison with uniform anchors).
  int anchor_budget = 0;
  // > 0: the E-step stops adding anchors once the mean interpolation
  // residual reaches it (the budget still caps the count).
  double target_mean_residual = 0.0;
  // Criteria weights, keep_ratio (default 0.4), separation, curvature
  // window; its budget and target fields are set from the two above.
  map::EStepOptions e_step;
  learn::TrainerOptions initial_training;  // iteration 0's M-step
  int epochs_per_iteration = 100;          // the warm-started M-steps (≥ 1)
  int validation_stride = 10;              // every stride-th frame held out (≥ 2)
  query::EvaluationOptions validation;     // τ and k_max of the validation MRR
  map::Metric validation_metric = map::Metric::kL2;  // how the validation ranks (the map's)
  double polyline_tolerance_m = 0.25;      // of the maps whose bytes are reported

  absl::Status Validate() const;
};

// One row of the per-iteration table (the paper's Supplementary A).
struct EmIteration {
  int iteration = 0;            // kIdentityIteration for the identity adapter
  double flat_loss = 0.0;       // L_flat after the M-step (NaN for the identity)
  double mean_residual = 0.0;   // mean ‖z_i − ẑ_i‖² over the training frames
  double jaccard = 1.0;         // J(S_k, S_k−1); 1 for iterations 0 and identity
  double validation_mrr = 0.0;
  double validation_recall_at_1 = 0.0;
  int num_anchors = 0;
  int64_t storage_bytes = 0;    // the first traversal's map (SparseMap::StorageBytes)
  double wall_s = 0.0;          // since RunEm started
};

inline constexpr int kIdentityIteration = -1;

enum class EmTermination {
  kCompleted,  // every iteration ran
  kCancelled,  // `cancel` was set; the best of the iterations so far is returned
};

struct [[nodiscard]] EmSummary {
  std::vector<EmIteration> iterations;  // the identity row, then 0, 1, ...
  int best_iteration = 0;               // kIdentityIteration when it fell back
  bool fell_back_to_identity = false;
  EmTermination termination = EmTermination::kCompleted;
  int num_validation_frames = 0;        // over all traversals
};

struct EmResult {
  EmSummary summary;
  learn::Adapter adapter;    // the best iteration's (the identity when it fell back)
  std::vector<int> anchors;  // its anchors: frame indices of traversals[0]
};

struct EmCallbacks {
  // After every epoch of every M-step, with the iteration it belongs to.
  std::function<void(int iteration, const learn::EpochStats&)> on_epoch;
  // After every validated iteration (and the identity row, first).
  std::function<void(const EmIteration&)> on_iteration;
};

// Runs the loop on `traversals` (the first is the map's) from `initial`, an
// initialised (non-identity) adapter of their descriptor dimension.
// InvalidArgument for invalid options, fewer than 2 + 2·stride frames in a
// traversal, mismatched dimensions, or as TrainAdapter.
absl::StatusOr<EmResult> RunEm(const std::vector<Session>& traversals, const EmOptions& options,
                               learn::Adapter initial, const EmCallbacks& callbacks = {},
                               const std::atomic<bool>* cancel = nullptr);

// One E-step on a traversal that was not part of training (a map of another
// season built with a trained adapter): `rectified` are its adapted
// descriptors; the previous anchors are its uniform ones at
// options.anchor_spacing_m and the budget is their count unless
// options.anchor_budget says otherwise. Errors as map::SelectAnchorsEStep.
absl::StatusOr<std::vector<int>> SelectAnchorsForMap(const DescriptorMatrix& rectified,
                                                     const std::vector<double>& arc_length_m,
                                                     const EmOptions& options);

// Memory RunEm needs on traversals of `num_frames` frames in all for an
// adapter of `config`: its M-steps' (learn::EstimateTrainingMemory with
// options.initial_training, which bounds the warm-started ones too), plus
// the adapted descriptors, interpolation residuals and validation searchers
// of every frame, and the best iteration's copy.
MemoryEstimate EstimateEmMemory(const learn::AdapterConfig& config, const EmOptions& options,
                                int64_t num_frames);

}  // namespace flatvpr::em

#endif  // FLATVPR_CORE_EM_EM_BUILDER_H_
