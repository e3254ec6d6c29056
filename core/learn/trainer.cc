#include "core/learn/trainer.h"

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <numeric>
#include <random>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace flatvpr::learn {
namespace {

using Clock = std::chrono::steady_clock;

double SecondsSince(Clock::time_point start) {
  return std::chrono::duration<double>(Clock::now() - start).count();
}

// A contiguous tensor of a parameter set, as visited by ForEach.
struct TensorView {
  float* data;
  int64_t size;
};

std::vector<TensorView> Views(AdapterParamsT<float>* params) {
  std::vector<TensorView> views;
  params->ForEach([&views](const char*, float* data, int64_t size) {
    views.push_back({data, size});
  });
  return views;
}

// Sets Eigen's and OpenMP's thread counts for a scope, restoring them after.
class ThreadCountScope {
 public:
  explicit ThreadCountScope(int num_threads)
      : saved_eigen_(Eigen::nbThreads()), saved_omp_(omp_get_max_threads()) {
    const int threads = num_threads > 0 ? num_threads : omp_get_num_procs();
    Eigen::setNbThreads(threads);
    omp_set_num_threads(threads);
  }
  ~ThreadCountScope() {
    Eigen::setNbThreads(saved_eigen_);
    omp_set_num_threads(saved_omp_);
  }
  ThreadCountScope(const ThreadCountScope&) = delete;
  ThreadCountScope& operator=(const ThreadCountScope&) = delete;

 private:
  int saved_eigen_;
  int saved_omp_;
};

// Uniform integer in [0, n), n ≥ 1. The modulo bias (n / 2^64) is far below
// anything a sampled loss could notice; unlike std::uniform_int_distribution
// the sequence is the same on every standard library.
int UniformIndex(std::mt19937_64& rng, int n) {
  return static_cast<int>(rng() % static_cast<uint64_t>(n));
}

void Shuffle(std::mt19937_64& rng, std::vector<int>* values) {
  for (int i = static_cast<int>(values->size()) - 1; i > 0; --i) {
    std::swap((*values)[i], (*values)[UniformIndex(rng, i + 1)]);
  }
}

// A segment between consecutive anchors, in global frame numbers.
struct Segment {
  int anchor_a = 0;
  int anchor_b = 0;
};

// All sessions' frames numbered globally (session by session), with what the
// batches need about each frame.
struct TrainingData {
  int descriptor_dim = 0;
  std::vector<const float*> descriptor;  // row pointer of each frame
  std::vector<double> arc_length_m;
  std::vector<Eigen::Vector2d> position_m;
  std::vector<Segment> segments;
  // Frames within d_pos (x, y) of frame g, excluding g itself:
  // positives[positive_begin[g] .. positive_begin[g + 1]).
  std::vector<int> positive_begin;
  std::vector<int> positives;

  int num_frames() const { return static_cast<int>(descriptor.size()); }
};

// ResourceExhausted once more than `max_pairs` (> 0) pairs are found.
absl::Status FindPositives(double radius_m, int64_t max_pairs, TrainingData* data) {
  const int n = data->num_frames();
  std::vector<int> by_x(n);
  std::iota(by_x.begin(), by_x.end(), 0);
  std::stable_sort(by_x.begin(), by_x.end(), [data](int a, int b) {
    return data->position_m[a].x() < data->position_m[b].x();
  });
  std::vector<std::vector<int>> neighbours(n);
  const double radius_sq = radius_m * radius_m;
  int64_t pairs = 0;
  for (int i = 0; i < n; ++i) {
    const int a = by_x[i];
    for (int k = i + 1; k < n; ++k) {
      const int b = by_x[k];
      if (data->position_m[b].x() - data->position_m[a].x() > radius_m) break;
      if ((data->position_m[b] - data->position_m[a]).squaredNorm() <= radius_sq) {
        pairs += 2;
        if (max_pairs > 0 && pairs > max_pairs) {
          return absl::ResourceExhaustedError(absl::StrCat(
              "losses.positive_radius_m ", radius_m, " m makes more than ", max_pairs,
              " (frame, positive) pairs on these sessions, beyond the job's memory bound; "
              "lower it (the default is 10 m)"));
        }
        neighbours[a].push_back(b);
        neighbours[b].push_back(a);
      }
    }
  }
  data->positive_begin.assign(n + 1, 0);
  data->positives.clear();
  for (int g = 0; g < n; ++g) {
    std::sort(neighbours[g].begin(), neighbours[g].end());
    data->positives.insert(data->positives.end(), neighbours[g].begin(), neighbours[g].end());
    data->positive_begin[g + 1] = static_cast<int>(data->positives.size());
  }
  return absl::OkStatus();
}

absl::StatusOr<TrainingData> BuildTrainingData(const std::vector<TrainingSession>& sessions,
                                               const TrainerOptions& options) {
  const LossOptions& loss_options = options.losses;
  TrainingData data;
  data.descriptor_dim = static_cast<int>(sessions.front().descriptors.cols());
  for (const TrainingSession& session : sessions) {
    const int offset = data.num_frames();
    for (int i = 0; i < session.num_frames(); ++i) {
      data.descriptor.push_back(session.descriptors.row(i).data());
      data.arc_length_m.push_back(session.arc_length_m[i]);
      data.position_m.emplace_back(session.poses[i].x_m, session.poses[i].y_m);
    }
    for (size_t k = 0; k + 1 < session.anchor_indices.size(); ++k) {
      data.segments.push_back(
          {offset + session.anchor_indices[k], offset + session.anchor_indices[k + 1]});
    }
  }
  FLATVPR_RETURN_IF_ERROR(
      FindPositives(loss_options.positive_radius_m, options.max_positive_pairs, &data));
  return data;
}

// The rows of one minibatch and their loss structure.
struct Batch {
  std::vector<int> frames;  // global frame of each row
  LossBatch loss;
  DescriptorMatrix f;  // rows × D
};

// Fills `batch` with the segments order[begin, end): every segment's frames
// (an anchor shared by two of them once), its flatness targets, and keep
// pairs and triplets sampled from its rows. `row_of_frame` is all −1 on
// entry and on return.
void BuildBatch(const TrainingData& data, const std::vector<int>& order, size_t begin, size_t end,
                const LossOptions& options, std::mt19937_64& rng, std::vector<int>* row_of_frame,
                std::vector<int>* scratch, Batch* batch) {
  batch->frames.clear();
  batch->loss.flatness_targets.clear();
  batch->loss.keep_pairs.clear();
  batch->loss.triplets.clear();
  auto row_of = [&](int frame) {
    int& row = (*row_of_frame)[frame];
    if (row < 0) {
      row = static_cast<int>(batch->frames.size());
      batch->frames.push_back(frame);
    }
    return row;
  };
  for (size_t k = begin; k < end; ++k) {
    const Segment& segment = data.segments[order[k]];
    const int a_row = row_of(segment.anchor_a);
    const int b_row = row_of(segment.anchor_b);
    const double s_a = data.arc_length_m[segment.anchor_a];
    const double span_m = data.arc_length_m[segment.anchor_b] - s_a;
    const int span_frames = segment.anchor_b - segment.anchor_a;
    for (int t = segment.anchor_a + 1; t < segment.anchor_b; ++t) {
      const double alpha = span_m > 0.0 ? (data.arc_length_m[t] - s_a) / span_m
                                        : static_cast<double>(t - segment.anchor_a) / span_frames;
      batch->loss.flatness_targets.push_back({row_of(t), a_row, b_row, alpha});
    }
  }
  const int rows = static_cast<int>(batch->frames.size());

  if (rows >= 2) {
    for (int k = 0; k < options.keep_pairs_per_batch; ++k) {
      const int i = UniformIndex(rng, rows);
      int j = UniformIndex(rng, rows - 1);
      if (j >= i) ++j;
      batch->loss.keep_pairs.push_back({i, j});
    }
  }

  // Triplets: a random anchor row with a positive in the batch, a random
  // positive among those, a random row beyond d_neg. A bounded number of
  // attempts, so a batch without valid triplets just gets fewer.
  constexpr int kAttemptsPerTriplet = 8;
  const double neg_sq = options.negative_radius_m * options.negative_radius_m;
  for (int k = 0; k < options.triplets_per_batch && rows >= 3; ++k) {
    for (int attempt = 0; attempt < kAttemptsPerTriplet; ++attempt) {
      const int a_row = UniformIndex(rng, rows);
      const int a = batch->frames[a_row];
      scratch->clear();
      for (int q = data.positive_begin[a]; q < data.positive_begin[a + 1]; ++q) {
        const int row = (*row_of_frame)[data.positives[q]];
        if (row >= 0) scratch->push_back(row);
      }
      if (scratch->empty()) continue;
      const int p_row = (*scratch)[UniformIndex(rng, static_cast<int>(scratch->size()))];
      int n_row = -1;
      for (int tries = 0; tries < kAttemptsPerTriplet && n_row < 0; ++tries) {
        const int candidate = UniformIndex(rng, rows);
        if ((data.position_m[batch->frames[candidate]] - data.position_m[a]).squaredNorm() >
            neg_sq) {
          n_row = candidate;
        }
      }
      if (n_row < 0) continue;
      batch->loss.triplets.push_back({a_row, p_row, n_row});
      break;
    }
  }

  batch->f.resize(rows, data.descriptor_dim);
  for (int r = 0; r < rows; ++r) {
    batch->f.row(r) = Eigen::Map<const Eigen::RowVectorXf>(data.descriptor[batch->frames[r]],
                                                           data.descriptor_dim);
    (*row_of_frame)[batch->frames[r]] = -1;
  }
}

// Packs order[0, n) greedily into runs of whole segments of ≥ batch_frames
// frames (the last run may be smaller); returns the run boundaries.
std::vector<size_t> PackSegments(const TrainingData& data, const std::vector<int>& order,
                                 int batch_frames) {
  std::vector<size_t> bounds = {0};
  int frames = 0;
  for (size_t k = 0; k < order.size(); ++k) {
    const Segment& segment = data.segments[order[k]];
    frames += segment.anchor_b - segment.anchor_a + 1;
    if (frames >= batch_frames || k + 1 == order.size()) {
      bounds.push_back(k + 1);
      frames = 0;
    }
  }
  return bounds;
}

void Accumulate(const LossTerms& terms, double weight, LossTerms* sum) {
  sum->flat += weight * terms.flat;
  sum->var += weight * terms.var;
  sum->keep += weight * terms.keep;
  sum->tri += weight * terms.tri;
  sum->total += weight * terms.total;
}

LossTerms Scaled(const LossTerms& terms, double scale) {
  LossTerms out;
  Accumulate(terms, scale, &out);
  return out;
}

constexpr uint64_t kEvaluationSeedSalt = 0x9E3779B97F4A7C15ULL;

// Losses of `adapter` with the segments in order and pairs/triplets from a
// seed derived from the training seed; the mean over batches weighted by rows.
LossTerms EvaluateOnData(const TrainingData& data, const TrainerOptions& options,
                         const Adapter& adapter) {
  std::vector<int> order(data.segments.size());
  std::iota(order.begin(), order.end(), 0);
  const std::vector<size_t> bounds = PackSegments(data, order, options.batch_frames);
  std::mt19937_64 rng(options.seed ^ kEvaluationSeedSalt);
  std::vector<int> row_of_frame(data.num_frames(), -1);
  std::vector<int> scratch;
  Batch batch;
  LossTerms sum;
  double rows = 0.0;
  for (size_t b = 0; b + 1 < bounds.size(); ++b) {
    BuildBatch(data, order, bounds[b], bounds[b + 1], options.losses, rng, &row_of_frame, &scratch,
               &batch);
    const DescriptorMatrix z = adapter.Forward(batch.f);
    const LossTerms terms = ComputeLosses<float>(z, batch.f, batch.loss, options.losses, nullptr);
    Accumulate(terms, static_cast<double>(batch.f.rows()), &sum);
    rows += static_cast<double>(batch.f.rows());
  }
  return Scaled(sum, 1.0 / rows);
}

// Adam / AdamW state and step over the adapter's tensors.
class AdamOptimizer {
 public:
  AdamOptimizer(const TrainerOptions& options, Adapter* adapter, Adapter::Gradients* grads)
      : options_(options),
        first_moment_(Adapter::Params::Zero(adapter->config())),
        second_moment_(Adapter::Params::Zero(adapter->config())),
        params_(Views(&adapter->mutable_params())),
        grads_(Views(grads)),
        m_(Views(&first_moment_)),
        v_(Views(&second_moment_)) {}

  void Step() {
    ++step_;
    const double k = static_cast<double>(step_);
    const float b1 = static_cast<float>(options_.adam_beta1);
    const float b2 = static_cast<float>(options_.adam_beta2);
    const float inv_bias1 = static_cast<float>(1.0 / (1.0 - std::pow(options_.adam_beta1, k)));
    const float inv_bias2 = static_cast<float>(1.0 / (1.0 - std::pow(options_.adam_beta2, k)));
    const float lr = static_cast<float>(options_.learning_rate);
    const float eps = static_cast<float>(options_.adam_epsilon);
    const float decay =
        options_.optimizer == Optimizer::kAdamW
            ? static_cast<float>(1.0 - options_.learning_rate * options_.weight_decay)
            : 1.0f;
    for (size_t t = 0; t < params_.size(); ++t) {
      Eigen::Map<Eigen::ArrayXf> theta(params_[t].data, params_[t].size);
      Eigen::Map<const Eigen::ArrayXf> g(grads_[t].data, grads_[t].size);
      Eigen::Map<Eigen::ArrayXf> m(m_[t].data, m_[t].size);
      Eigen::Map<Eigen::ArrayXf> v(v_[t].data, v_[t].size);
      m = b1 * m + (1.0f - b1) * g;
      v = b2 * v + (1.0f - b2) * g.square();
      if (decay != 1.0f) theta *= decay;
      theta -= lr * (m * inv_bias1) / ((v * inv_bias2).sqrt() + eps);
    }
  }

 private:
  const TrainerOptions& options_;
  int64_t step_ = 0;
  Adapter::Params first_moment_;
  Adapter::Params second_moment_;
  std::vector<TensorView> params_, grads_, m_, v_;
};

bool AllFinite(const std::vector<TensorView>& tensors) {
  for (const TensorView& t : tensors) {
    if (!Eigen::Map<const Eigen::ArrayXf>(t.data, t.size).allFinite()) return false;
  }
  return true;
}

// Multiply-add flops per row of one forward + backward pass: the forward and
// weight-gradient GEMMs of the three Linears, and the input-gradient GEMMs of
// the last two (the first layer's dL/df is not needed).
double FlopsPerRow(const AdapterConfig& config) {
  const double d = config.descriptor_dim;
  const double h = config.hidden_dim;
  const double layers = d * h + h * h + h * d;
  return 2.0 * (2.0 * layers + (h * d + h * h));
}

absl::Status ValidateInputs(const std::vector<TrainingSession>& sessions,
                            const TrainerOptions& options, const Adapter& adapter) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  if (adapter.is_identity()) {
    return absl::InvalidArgumentError(
        "adapter is the identity map, which has no parameters to train; Initialize() one");
  }
  if (sessions.empty()) return absl::InvalidArgumentError("sessions is empty");
  for (size_t s = 0; s < sessions.size(); ++s) {
    const absl::Status status = sessions[s].Validate();
    if (!status.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("sessions[", s, "].", status.message()));
    }
    if (sessions[s].descriptors.cols() != adapter.descriptor_dim()) {
      return absl::InvalidArgumentError(
          absl::StrCat("sessions[", s, "].descriptors has ", sessions[s].descriptors.cols(),
                       " columns but the adapter's descriptor_dim is ", adapter.descriptor_dim()));
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status TrainingSession::Validate() const {
  const int n = num_frames();
  if (n < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("descriptors has ", n, " rows; a session needs at least 2 frames"));
  }
  if (descriptors.cols() == 0) return absl::InvalidArgumentError("descriptors has 0 columns");
  for (int i = 0; i < n; ++i) {
    if (!descriptors.row(i).allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat("descriptors row ", i, " is not finite"));
    }
  }
  if (static_cast<int>(arc_length_m.size()) != n) {
    return absl::InvalidArgumentError(absl::StrCat("arc_length_m has ", arc_length_m.size(),
                                                   " entries, expected ", n, " (one per frame)"));
  }
  for (int i = 0; i < n; ++i) {
    if (!std::isfinite(arc_length_m[i])) {
      return absl::InvalidArgumentError(
          absl::StrCat("arc_length_m[", i, "] = ", arc_length_m[i], " is not finite"));
    }
    if (i > 0 && arc_length_m[i] < arc_length_m[i - 1]) {
      return absl::InvalidArgumentError(
          absl::StrCat("arc_length_m[", i, "] = ", arc_length_m[i], " is less than arc_length_m[",
                       i - 1, "] = ", arc_length_m[i - 1], " (must be non-decreasing)"));
    }
  }
  if (static_cast<int>(poses.size()) != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("poses has ", poses.size(), " entries, expected ", n, " (one per frame)"));
  }
  for (int i = 0; i < n; ++i) {
    if (!std::isfinite(poses[i].x_m) || !std::isfinite(poses[i].y_m)) {
      return absl::InvalidArgumentError(absl::StrCat("poses[", i, "] position is not finite"));
    }
  }
  const int num_anchors = static_cast<int>(anchor_indices.size());
  if (num_anchors < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("anchor_indices has ", num_anchors, " entries; at least 2 are needed"));
  }
  if (anchor_indices.front() != 0) {
    return absl::InvalidArgumentError(absl::StrCat("anchor_indices[0] = ", anchor_indices.front(),
                                                   "; the first frame (0) must be an anchor"));
  }
  for (int k = 1; k < num_anchors; ++k) {
    if (anchor_indices[k] <= anchor_indices[k - 1]) {
      return absl::InvalidArgumentError(absl::StrCat(
          "anchor_indices[", k, "] = ", anchor_indices[k], " is not greater than anchor_indices[",
          k - 1, "] = ", anchor_indices[k - 1], " (must be strictly increasing)"));
    }
  }
  if (anchor_indices.back() != n - 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("anchor_indices[", num_anchors - 1, "] = ", anchor_indices.back(),
                     "; the last frame (", n - 1, ") must be an anchor"));
  }
  return absl::OkStatus();
}

absl::Status TrainerOptions::Validate() const {
  if (epochs < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("TrainerOptions.epochs must be >= 0, got ", epochs));
  }
  if (!std::isfinite(learning_rate) || learning_rate <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("TrainerOptions.learning_rate must be finite and > 0, got ", learning_rate));
  }
  if (!(adam_beta1 >= 0.0 && adam_beta1 < 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("TrainerOptions.adam_beta1 must be in [0, 1), got ", adam_beta1));
  }
  if (!(adam_beta2 >= 0.0 && adam_beta2 < 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("TrainerOptions.adam_beta2 must be in [0, 1), got ", adam_beta2));
  }
  if (!std::isfinite(adam_epsilon) || adam_epsilon <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("TrainerOptions.adam_epsilon must be finite and > 0, got ", adam_epsilon));
  }
  if (!std::isfinite(weight_decay) || weight_decay < 0.0 || learning_rate * weight_decay >= 1.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("TrainerOptions.weight_decay must be finite, >= 0 and < 1/learning_rate, got ",
                     weight_decay));
  }
  if (batch_frames < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("TrainerOptions.batch_frames must be >= 1, got ", batch_frames));
  }
  if (max_positive_pairs < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "TrainerOptions.max_positive_pairs must be >= 0, got ", max_positive_pairs));
  }
  if (num_threads < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("TrainerOptions.num_threads must be >= 0, got ", num_threads));
  }
  const absl::Status loss_status = losses.Validate();
  if (!loss_status.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("TrainerOptions.losses: ", loss_status.message()));
  }
  return absl::OkStatus();
}

const char* TrainingTerminationName(TrainingTermination termination) {
  switch (termination) {
    case TrainingTermination::kCompleted:
      return "completed";
    case TrainingTermination::kCancelled:
      return "cancelled";
    case TrainingTermination::kNonFinite:
      return "non-finite";
  }
  return "unknown";
}

absl::StatusOr<LossTerms> EvaluateLosses(const std::vector<TrainingSession>& sessions,
                                         const TrainerOptions& options, const Adapter& adapter) {
  FLATVPR_RETURN_IF_ERROR(ValidateInputs(sessions, options, adapter));
  const ThreadCountScope threads(options.num_threads);
  FLATVPR_ASSIGN_OR_RETURN(const TrainingData data, BuildTrainingData(sessions, options));
  return EvaluateOnData(data, options, adapter);
}

absl::StatusOr<TrainingSummary> TrainAdapter(const std::vector<TrainingSession>& sessions,
                                             const TrainerOptions& options, Adapter* adapter,
                                             const ProgressCallback& on_epoch,
                                             const std::atomic<bool>* cancel) {
  if (adapter == nullptr) return absl::InvalidArgumentError("adapter is null");
  FLATVPR_RETURN_IF_ERROR(ValidateInputs(sessions, options, *adapter));
  const Clock::time_point start = Clock::now();
  const ThreadCountScope threads(options.num_threads);
  FLATVPR_ASSIGN_OR_RETURN(const TrainingData data, BuildTrainingData(sessions, options));

  TrainingSummary summary;
  summary.num_frames = data.num_frames();
  summary.initial_losses = EvaluateOnData(data, options, *adapter);

  Adapter::Gradients grads = Adapter::Gradients::Zero(adapter->config());
  const std::vector<TensorView> grad_views = Views(&grads);
  AdamOptimizer optimizer(options, adapter, &grads);
  Adapter::Workspace workspace;
  Batch batch;
  DescriptorMatrix z;
  DescriptorMatrix dloss_dz;
  std::vector<int> row_of_frame(data.num_frames(), -1);
  std::vector<int> scratch;
  std::vector<int> order(data.segments.size());
  std::iota(order.begin(), order.end(), 0);
  std::mt19937_64 rng(options.seed);
  Adapter::Params last_good = adapter->params();

  double train_s = 0.0;
  double rows_processed = 0.0;
  for (int epoch = 1; epoch <= options.epochs; ++epoch) {
    if (cancel != nullptr && cancel->load()) {
      summary.termination = TrainingTermination::kCancelled;
      break;
    }
    const Clock::time_point epoch_start = Clock::now();
    Shuffle(rng, &order);
    const std::vector<size_t> bounds = PackSegments(data, order, options.batch_frames);
    LossTerms sum;
    double rows = 0.0;
    bool finite = true;
    for (size_t b = 0; b + 1 < bounds.size() && finite; ++b) {
      BuildBatch(data, order, bounds[b], bounds[b + 1], options.losses, rng, &row_of_frame,
                 &scratch, &batch);
      adapter->ForwardTrain(batch.f, &z, &workspace);
      dloss_dz.setZero(z.rows(), z.cols());
      const LossTerms terms =
          ComputeLosses<float>(z, batch.f, batch.loss, options.losses, &dloss_dz);
      for (const TensorView& g : grad_views) std::fill_n(g.data, g.size, 0.0f);
      adapter->Backward(workspace, dloss_dz, &grads);
      finite = std::isfinite(terms.total) && AllFinite(grad_views);
      if (!finite) break;
      optimizer.Step();
      Accumulate(terms, static_cast<double>(z.rows()), &sum);
      rows += static_cast<double>(z.rows());
    }
    if (!finite || !AllFinite(Views(&adapter->mutable_params()))) {
      adapter->mutable_params() = last_good;
      summary.termination = TrainingTermination::kNonFinite;
      break;
    }
    last_good = adapter->params();
    train_s += SecondsSince(epoch_start);
    rows_processed += rows;
    summary.batches_per_epoch = static_cast<int>(bounds.size()) - 1;

    EpochStats stats;
    stats.epoch = epoch;
    stats.epochs = options.epochs;
    stats.losses = Scaled(sum, 1.0 / rows);
    stats.elapsed_s = SecondsSince(start);
    summary.history.push_back(stats);
    summary.epochs_run = epoch;
    if (on_epoch) on_epoch(stats);
  }

  summary.final_losses = EvaluateOnData(data, options, *adapter);
  summary.wall_s = SecondsSince(start);
  summary.gflops_per_s =
      train_s > 0.0 ? rows_processed * FlopsPerRow(adapter->config()) / train_s * 1e-9 : 0.0;
  return summary;
}

MemoryEstimate EstimateTrainingMemory(const AdapterConfig& config, const TrainerOptions& options,
                                      int64_t num_frames) {
  const double d = std::max(config.descriptor_dim, 1);
  const double h = std::max(config.hidden_dim, 1);
  const double n = static_cast<double>(std::max<int64_t>(num_frames, 1));
  // A minibatch holds whole segments: up to batch_frames plus one segment,
  // at most every frame.
  const double rows = std::min(n, 2.0 * std::max(options.batch_frames, 1));
  const double scalars = 2.0 * h * d + h * h + 6.0 * h + d;  // float parameters
  MemoryEstimate estimate;
  // Weights, gradients, Adam's m and v, the last finite weights, the best
  // iteration's weights (EM).
  estimate.Add(absl::StrCat("hidden_dim ", config.hidden_dim, " (weights and optimizer state)"),
               6.0 * scalars * sizeof(float));
  // The forward pass keeps 6 N × H and 2 N × D activations, the backward
  // pass 2 N × H more, and the batch, z and dL/dz are N × D each.
  estimate.Add(absl::StrCat("batch_frames ", options.batch_frames, " x hidden_dim ",
                            config.hidden_dim, " (minibatch activations)"),
               rows * (8.0 * h + 5.0 * d) * sizeof(float));
  estimate.Add(absl::StrCat("losses.keep_pairs_per_batch ", options.losses.keep_pairs_per_batch),
               32.0 * std::max(options.losses.keep_pairs_per_batch, 0));
  estimate.Add(absl::StrCat("losses.triplets_per_batch ", options.losses.triplets_per_batch),
               48.0 * std::max(options.losses.triplets_per_batch, 0));
  // The loaded sessions and their training copy, and per-frame bookkeeping.
  estimate.Add(absl::StrCat(num_frames, " frames of descriptor_dim ", config.descriptor_dim,
                            " (the sessions)"),
               n * (2.0 * d * sizeof(float) + 64.0));
  return estimate;
}

}  // namespace flatvpr::learn
