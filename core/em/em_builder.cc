#include "core/em/em_builder.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <optional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/map/anchors.h"
#include "core/map/route.h"
#include "core/map/sparse_map.h"
#include "core/query/place_search.h"
#include "core/query/spatial_index.h"

namespace flatvpr::em {
namespace {

// One traversal split into training frames and held-out validation frames.
struct SplitTraversal {
  learn::TrainingSession train;         // training frames; anchors filled per M-step
  std::vector<int> train_to_full;       // training frame j is frame train_to_full[j]
  DescriptorMatrix held_descriptors;    // raw
  std::vector<Eigen::Vector2d> held_truth;
};

absl::StatusOr<SplitTraversal> Split(const Session& session, int stride, double spacing_m) {
  const int n = session.num_frames();
  if (n < 2 + 2 * stride) {
    return absl::InvalidArgumentError(absl::StrCat("EM: session ", session.name, " has ", n,
                                                   " frames, fewer than 2 + 2 x stride"));
  }
  SplitTraversal split;
  std::vector<int> held;
  for (int i = 0; i < n; ++i) {
    const bool held_out = i % stride == stride / 2 && i != 0 && i != n - 1;
    (held_out ? held : split.train_to_full).push_back(i);
  }
  const int m = static_cast<int>(split.train_to_full.size());
  split.train.descriptors.resize(m, session.descriptor_dim());
  for (int j = 0; j < m; ++j) {
    const int i = split.train_to_full[j];
    split.train.descriptors.row(j) = session.descriptors.row(i);
    split.train.poses.push_back(session.poses[i]);
  }
  // Along the training frames' own polyline, as BuildSparseMap measures it.
  split.train.arc_length_m = map::ArcLengths(split.train.poses);
  FLATVPR_ASSIGN_OR_RETURN(split.train.anchor_indices,
                           map::SelectUniformAnchors(split.train.arc_length_m, spacing_m));
  split.held_descriptors.resize(static_cast<Eigen::Index>(held.size()), session.descriptor_dim());
  for (size_t k = 0; k < held.size(); ++k) {
    split.held_descriptors.row(static_cast<Eigen::Index>(k)) = session.descriptors.row(held[k]);
    split.held_truth.emplace_back(session.poses[held[k]].x_m, session.poses[held[k]].y_m);
  }
  return split;
}

// For every training frame of `primary`, the nearest training frame of `other`.
absl::StatusOr<std::vector<int>> AlignByPosition(const SplitTraversal& primary,
                                                 const SplitTraversal& other) {
  FLATVPR_ASSIGN_OR_RETURN(query::SpatialIndex index,
                           query::SpatialIndex::BuildFromPoses(other.train.poses));
  std::vector<int> nearest;
  nearest.reserve(primary.train.poses.size());
  for (const Pose2& pose : primary.train.poses) {
    FLATVPR_ASSIGN_OR_RETURN(auto hits, index.Nearest(pose.x_m, pose.y_m, 1));
    nearest.push_back(hits.front().id);
  }
  return nearest;
}

// A candidate (adapter, anchors of the primary's training frames) scored.
struct Scored {
  double mrr = 0.0;
  double recall_at_1 = 0.0;
  double mean_residual = 0.0;
  int64_t storage_bytes = 0;
  DescriptorMatrix rectified_primary;  // the adapter applied to the primary's training frames
};

absl::StatusOr<Scored> Validate(const learn::Adapter& adapter, const std::vector<int>& anchors,
                                const std::vector<SplitTraversal>& splits,
                                const EmOptions& options) {
  const SplitTraversal& primary = splits.front();
  Scored scored;
  scored.rectified_primary = adapter.Forward(primary.train.descriptors);
  FLATVPR_ASSIGN_OR_RETURN(
      std::vector<double> residuals,
      map::InterpolationResiduals(scored.rectified_primary, primary.train.arc_length_m, anchors));
  for (double r : residuals) scored.mean_residual += r / static_cast<double>(residuals.size());
  FLATVPR_ASSIGN_OR_RETURN(map::SparseMap sparse,
                           map::BuildSparseMap(primary.train.poses, scored.rectified_primary,
                                               anchors, options.polyline_tolerance_m));
  scored.storage_bytes = sparse.StorageBytes();
  query::PlaceSearchOptions search;
  search.mode = query::SearchMode::kDense;
  search.metric = options.validation_metric;
  FLATVPR_ASSIGN_OR_RETURN(
      query::PlaceSearcher searcher,
      query::PlaceSearcher::Create(std::move(sparse), search, primary.train.arc_length_m));
  for (const SplitTraversal& split : splits) {
    FLATVPR_ASSIGN_OR_RETURN(
        query::RetrievalMetrics metrics,
        query::EvaluateSearcher(searcher, adapter.Forward(split.held_descriptors),
                                split.held_truth, options.validation));
    scored.mrr += metrics.mrr / static_cast<double>(splits.size());
    scored.recall_at_1 += metrics.recall_at_1 / static_cast<double>(splits.size());
  }
  return scored;
}

// The E-step's robustness scores: the spread, at each primary training
// frame, of every traversal's rectified descriptor there.
absl::StatusOr<std::vector<double>> Robustness(const learn::Adapter& adapter,
                                               const std::vector<SplitTraversal>& splits,
                                               const std::vector<std::vector<int>>& alignment,
                                               const DescriptorMatrix& rectified_primary) {
  std::vector<DescriptorMatrix> aligned;
  for (size_t t = 1; t < splits.size(); ++t) {
    const DescriptorMatrix rectified = adapter.Forward(splits[t].train.descriptors);
    DescriptorMatrix rows(rectified_primary.rows(), rectified_primary.cols());
    for (Eigen::Index j = 0; j < rows.rows(); ++j) rows.row(j) = rectified.row(alignment[t][j]);
    aligned.push_back(std::move(rows));
  }
  return map::AcrossTraversalVariance(rectified_primary, aligned);
}

// The E-step options of `options` for a traversal whose uniform anchors
// number `uniform_count`: the budget (|S_0| unless set) and the target.
map::EStepOptions EStepFor(const EmOptions& options, int uniform_count) {
  map::EStepOptions e_step = options.e_step;
  e_step.anchor_budget = options.anchor_budget > 0 ? options.anchor_budget : uniform_count;
  e_step.target_mean_residual = options.target_mean_residual;
  return e_step;
}

}  // namespace

absl::Status EmOptions::Validate() const {
  if (iterations < 0) return absl::InvalidArgumentError("EM: iterations must be ≥ 0");
  if (!std::isfinite(anchor_spacing_m) || anchor_spacing_m <= 0.0) {
    return absl::InvalidArgumentError("EM: anchor_spacing_m must be finite and > 0");
  }
  if (anchor_budget != 0 && anchor_budget < 2) {
    return absl::InvalidArgumentError("EM: anchor_budget must be 0 (uniform count) or ≥ 2");
  }
  if (epochs_per_iteration < 1) {
    return absl::InvalidArgumentError("EM: epochs_per_iteration must be ≥ 1");
  }
  if (validation_stride < 2) return absl::InvalidArgumentError("EM: validation_stride must be ≥ 2");
  if (!std::isfinite(polyline_tolerance_m) || polyline_tolerance_m < 0.0) {
    return absl::InvalidArgumentError("EM: polyline_tolerance_m must be finite and ≥ 0");
  }
  map::EStepOptions e = e_step;
  e.anchor_budget = 2;  // checked for real once |S_0| is known
  e.target_mean_residual = target_mean_residual;
  FLATVPR_RETURN_IF_ERROR(e.Validate());
  FLATVPR_RETURN_IF_ERROR(initial_training.Validate());
  return validation.Validate();
}

absl::StatusOr<EmResult> RunEm(const std::vector<Session>& traversals, const EmOptions& options,
                               learn::Adapter initial, const EmCallbacks& callbacks,
                               const std::atomic<bool>* cancel) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  if (traversals.empty()) return absl::InvalidArgumentError("EM: no traversals");
  const auto start = std::chrono::steady_clock::now();
  const auto elapsed_s = [&start] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  };
  const auto cancelled = [cancel] { return cancel != nullptr && cancel->load(); };

  std::vector<SplitTraversal> splits;
  for (const Session& traversal : traversals) {
    if (traversal.descriptor_dim() != initial.descriptor_dim()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "EM: session ", traversal.name, " has descriptor dimension ",
          traversal.descriptor_dim(), ", the adapter ", initial.descriptor_dim()));
    }
    FLATVPR_ASSIGN_OR_RETURN(SplitTraversal split,
                             Split(traversal, options.validation_stride, options.anchor_spacing_m));
    splits.push_back(std::move(split));
  }
  std::vector<std::vector<int>> alignment(splits.size());
  for (size_t t = 1; t < splits.size(); ++t) {
    FLATVPR_ASSIGN_OR_RETURN(alignment[t], AlignByPosition(splits[0], splits[t]));
  }
  std::vector<learn::TrainingSession> sessions;
  for (const SplitTraversal& split : splits) sessions.push_back(split.train);

  EmResult result;
  for (const SplitTraversal& split : splits) {
    result.summary.num_validation_frames += static_cast<int>(split.held_truth.size());
  }
  const std::vector<int> uniform = splits[0].train.anchor_indices;
  const map::EStepOptions e_step = EStepFor(options, static_cast<int>(uniform.size()));
  FLATVPR_RETURN_IF_ERROR(e_step.Validate());

  // Candidates: (adapter, anchors) of every validated row.
  struct Candidate {
    int iteration;
    double mrr;
    learn::Adapter adapter;
    std::vector<int> anchors;
  };
  std::vector<Candidate> candidates;
  auto record = [&](EmIteration row, learn::Adapter adapter, std::vector<int> anchors) {
    row.wall_s = elapsed_s();
    if (callbacks.on_iteration) callbacks.on_iteration(row);
    result.summary.iterations.push_back(row);
    candidates.push_back({row.iteration, row.validation_mrr, std::move(adapter), std::move(anchors)});
  };

  // The identity adapter on S_0.
  const learn::Adapter identity = learn::Adapter::Identity(initial.descriptor_dim());
  {
    FLATVPR_ASSIGN_OR_RETURN(Scored scored, Validate(identity, uniform, splits, options));
    EmIteration row;
    row.iteration = kIdentityIteration;
    row.flat_loss = std::numeric_limits<double>::quiet_NaN();
    row.mean_residual = scored.mean_residual;
    row.validation_mrr = scored.mrr;
    row.validation_recall_at_1 = scored.recall_at_1;
    row.num_anchors = static_cast<int>(uniform.size());
    row.storage_bytes = scored.storage_bytes;
    record(row, identity, uniform);
  }

  learn::Adapter adapter = std::move(initial);
  std::vector<int> anchors = uniform;
  std::vector<int> previous = uniform;
  DescriptorMatrix rectified;  // `adapter` applied to the primary's training frames
  for (int k = 0; k <= options.iterations; ++k) {
    if (cancelled()) {
      result.summary.termination = EmTermination::kCancelled;
      break;
    }
    if (k > 0) {
      // E-step with the adapter of iteration k − 1 (rectified by its validation).
      std::vector<double> variance;
      if (splits.size() > 1 && e_step.robustness_weight > 0.0) {
        FLATVPR_ASSIGN_OR_RETURN(variance, Robustness(adapter, splits, alignment, rectified));
      }
      FLATVPR_ASSIGN_OR_RETURN(anchors,
                               map::SelectAnchorsEStep(rectified, splits[0].train.arc_length_m,
                                                       previous, variance, e_step));
    }
    sessions[0].anchor_indices = anchors;
    learn::TrainerOptions trainer = options.initial_training;
    if (k > 0) {
      trainer.epochs = options.epochs_per_iteration;
      trainer.seed = options.initial_training.seed + static_cast<uint64_t>(k);
    }
    const auto on_epoch = [&callbacks, k](const learn::EpochStats& stats) {
      if (callbacks.on_epoch) callbacks.on_epoch(k, stats);
    };
    FLATVPR_ASSIGN_OR_RETURN(learn::TrainingSummary training,
                             learn::TrainAdapter(sessions, trainer, &adapter, on_epoch, cancel));
    if (training.termination == learn::TrainingTermination::kCancelled) {
      result.summary.termination = EmTermination::kCancelled;
      break;
    }
    FLATVPR_ASSIGN_OR_RETURN(Scored scored, Validate(adapter, anchors, splits, options));
    EmIteration row;
    row.iteration = k;
    row.flat_loss = training.final_losses.flat;
    row.mean_residual = scored.mean_residual;
    row.jaccard = k == 0 ? 1.0 : map::Jaccard(anchors, previous);
    row.validation_mrr = scored.mrr;
    row.validation_recall_at_1 = scored.recall_at_1;
    row.num_anchors = static_cast<int>(anchors.size());
    row.storage_bytes = scored.storage_bytes;
    record(row, adapter, anchors);
    previous = anchors;
    rectified = std::move(scored.rectified_primary);
  }

  // Rollback: the best validation MRR; ties go to the earlier candidate
  // (the identity first: no adapter unless it helps).
  size_t best = 0;
  for (size_t c = 1; c < candidates.size(); ++c) {
    if (candidates[c].mrr > candidates[best].mrr) best = c;
  }
  result.summary.best_iteration = candidates[best].iteration;
  result.summary.fell_back_to_identity = candidates[best].iteration == kIdentityIteration;
  result.adapter = std::move(candidates[best].adapter);
  for (int j : candidates[best].anchors) result.anchors.push_back(splits[0].train_to_full[j]);
  return result;
}

absl::StatusOr<std::vector<int>> SelectAnchorsForMap(const DescriptorMatrix& rectified,
                                                     const std::vector<double>& arc_length_m,
                                                     const EmOptions& options) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  FLATVPR_ASSIGN_OR_RETURN(std::vector<int> uniform,
                           map::SelectUniformAnchors(arc_length_m, options.anchor_spacing_m));
  return map::SelectAnchorsEStep(rectified, arc_length_m, uniform, {},
                                 EStepFor(options, static_cast<int>(uniform.size())));
}

MemoryEstimate EstimateEmMemory(const learn::AdapterConfig& config, const EmOptions& options,
                                int64_t num_frames) {
  MemoryEstimate estimate =
      learn::EstimateTrainingMemory(config, options.initial_training, num_frames);
  const double n = static_cast<double>(std::max<int64_t>(num_frames, 1));
  const double d = std::max(config.descriptor_dim, 1);
  // Adapted descriptors, their reconstruction, the E-step's per-frame
  // criteria and the validation's dense searchers: ~4 N × D floats.
  estimate.Add(absl::StrCat(num_frames, " frames of descriptor_dim ", config.descriptor_dim,
                            " (EM's adapted descriptors and validation)"),
               4.0 * n * d * sizeof(float) + 64.0 * n);
  return estimate;
}

}  // namespace flatvpr::em
