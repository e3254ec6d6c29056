#include "server/proto_convert.h"

#include <bit>
#include <cmath>
#include <cstring>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace flatvpr::server {
namespace {

constexpr size_t kMaxSessionNameBytes = 256;
constexpr size_t kMaxIdempotencyKeyBytes = 128;

// Copies `count` little-endian float32 values from `bytes` to `out`.
void LoadFloatsLE(const char* bytes, int64_t count, float* out) {
  if constexpr (std::endian::native == std::endian::little) {
    std::memcpy(out, bytes, static_cast<size_t>(count) * sizeof(float));
  } else {
    for (int64_t i = 0; i < count; ++i) {
      uint32_t word;
      std::memcpy(&word, bytes + 4 * i, 4);
      word = __builtin_bswap32(word);
      std::memcpy(out + i, &word, 4);
    }
  }
}

// Appends `count` floats to `out` as little-endian float32.
void StoreFloatsLE(const float* values, int64_t count, std::string* out) {
  const size_t offset = out->size();
  out->resize(offset + static_cast<size_t>(count) * sizeof(float));
  char* dst = out->data() + offset;
  if constexpr (std::endian::native == std::endian::little) {
    std::memcpy(dst, values, static_cast<size_t>(count) * sizeof(float));
  } else {
    for (int64_t i = 0; i < count; ++i) {
      uint32_t word;
      std::memcpy(&word, values + i, 4);
      word = __builtin_bswap32(word);
      std::memcpy(dst + 4 * i, &word, 4);
    }
  }
}

// Index of the first non-finite value among `count`, or -1.
int64_t FirstNonFinite(const float* values, int64_t count) {
  for (int64_t i = 0; i < count; ++i) {
    if (!std::isfinite(values[i])) return i;
  }
  return -1;
}

bool IsFinite(const v1::Pose2& pose) {
  return std::isfinite(pose.x_m()) && std::isfinite(pose.y_m()) && std::isfinite(pose.theta_rad());
}

absl::Status ValidateDescriptorDim(int descriptor_dim) {
  if (descriptor_dim < 1 || descriptor_dim > kMaxDescriptorDim) {
    return absl::InvalidArgumentError(absl::StrCat("descriptor_dim must be in [1, ",
                                                   kMaxDescriptorDim, "], got ", descriptor_dim));
  }
  return absl::OkStatus();
}

}  // namespace

// ---------------------------------------------------------------- descriptors

absl::StatusOr<DescriptorMatrix> DescriptorsFromBytes(absl::string_view bytes, int descriptor_dim,
                                                      absl::string_view what) {
  FLATVPR_RETURN_IF_ERROR(ValidateDescriptorDim(descriptor_dim));
  const size_t row_bytes = static_cast<size_t>(descriptor_dim) * sizeof(float);
  if (bytes.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("no ", what, " descriptors: 0 bytes"));
  }
  if (bytes.size() % row_bytes != 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        what, " descriptors: ", bytes.size(), " bytes is not a multiple of ", row_bytes, " (",
        descriptor_dim, " float32 per descriptor)"));
  }
  const int64_t rows = static_cast<int64_t>(bytes.size() / row_bytes);
  DescriptorMatrix matrix(rows, descriptor_dim);
  LoadFloatsLE(bytes.data(), rows * descriptor_dim, matrix.data());
  const int64_t bad = FirstNonFinite(matrix.data(), matrix.size());
  if (bad >= 0) {
    return absl::InvalidArgumentError(absl::StrCat(what, " ", bad / descriptor_dim, ": value ",
                                                   bad % descriptor_dim, " is not finite"));
  }
  return matrix;
}

absl::Status DescriptorRowFromBytes(absl::string_view bytes, absl::string_view what, int64_t index,
                                    absl::Span<float> out) {
  const size_t expected = out.size() * sizeof(float);
  if (bytes.size() != expected) {
    return absl::InvalidArgumentError(absl::StrCat(what, " ", index, ": descriptor has ",
                                                   bytes.size(), " bytes, expected ", expected,
                                                   " (", out.size(), " float32)"));
  }
  LoadFloatsLE(bytes.data(), static_cast<int64_t>(out.size()), out.data());
  const int64_t bad = FirstNonFinite(out.data(), static_cast<int64_t>(out.size()));
  if (bad >= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " ", index, ": descriptor value ", bad, " is not finite"));
  }
  return absl::OkStatus();
}

std::string DescriptorsToBytes(const DescriptorMatrix& descriptors) {
  std::string out;
  StoreFloatsLE(descriptors.data(), descriptors.size(), &out);
  return out;
}

void AppendDescriptorBytes(absl::Span<const float> descriptor, std::string* out) {
  StoreFloatsLE(descriptor.data(), static_cast<int64_t>(descriptor.size()), out);
}

// ---------------------------------------------------------------- small types

Pose2 PoseFromProto(const v1::Pose2& pose) {
  return Pose2{pose.x_m(), pose.y_m(), pose.theta_rad()};
}

void PoseToProto(const Pose2& pose, v1::Pose2* out) {
  out->set_x_m(pose.x_m);
  out->set_y_m(pose.y_m);
  out->set_theta_rad(pose.theta_rad);
}

query::Place PlaceFromProto(const v1::Place& place) {
  query::Place out;
  out.pose = PoseFromProto(place.pose());
  out.arc_length_m = place.arc_length_m();
  out.segment = place.segment();
  out.t = place.t();
  out.distance_sq = place.distance_sq();
  out.score = place.score();
  return out;
}

void PlaceToProto(const query::Place& place, v1::Place* out) {
  PoseToProto(place.pose, out->mutable_pose());
  out->set_arc_length_m(place.arc_length_m);
  out->set_segment(place.segment);
  out->set_t(place.t);
  out->set_distance_sq(place.distance_sq);
  out->set_score(place.score);
}

query::RetrievalMetrics MetricsFromProto(const v1::RetrievalMetrics& metrics) {
  query::RetrievalMetrics out;
  out.num_queries = metrics.num_queries();
  out.mrr = metrics.mrr();
  out.recall_at_1 = metrics.recall_at_1();
  out.recall_at_5 = metrics.recall_at_5();
  out.recall_at_10 = metrics.recall_at_10();
  out.recall_at_20 = metrics.recall_at_20();
  return out;
}

void MetricsToProto(const query::RetrievalMetrics& metrics, v1::RetrievalMetrics* out) {
  out->set_num_queries(metrics.num_queries);
  out->set_mrr(metrics.mrr);
  out->set_recall_at_1(metrics.recall_at_1);
  out->set_recall_at_5(metrics.recall_at_5);
  out->set_recall_at_10(metrics.recall_at_10);
  out->set_recall_at_20(metrics.recall_at_20);
}

learn::LossTerms LossTermsFromProto(const v1::LossTerms& losses) {
  learn::LossTerms out;
  out.flat = losses.flat();
  out.var = losses.var();
  out.keep = losses.keep();
  out.tri = losses.tri();
  out.total = losses.total();
  return out;
}

void LossTermsToProto(const learn::LossTerms& losses, v1::LossTerms* out) {
  out->set_flat(losses.flat);
  out->set_var(losses.var);
  out->set_keep(losses.keep);
  out->set_tri(losses.tri);
  out->set_total(losses.total);
}

absl::StatusOr<query::SearchMode> SearchModeFromProto(v1::SearchMode mode) {
  switch (mode) {
    case v1::SEARCH_MODE_UNSPECIFIED:
    case v1::SEARCH_MODE_DENSE:
      return query::SearchMode::kDense;
    case v1::SEARCH_MODE_SEGMENT:
      return query::SearchMode::kSegment;
    case v1::SEARCH_MODE_ANCHORS:
      return query::SearchMode::kAnchors;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("mode: unknown search mode ", static_cast<int>(mode)));
  }
}

v1::SearchMode SearchModeToProto(query::SearchMode mode) {
  switch (mode) {
    case query::SearchMode::kDense:
      return v1::SEARCH_MODE_DENSE;
    case query::SearchMode::kSegment:
      return v1::SEARCH_MODE_SEGMENT;
    case query::SearchMode::kAnchors:
      return v1::SEARCH_MODE_ANCHORS;
  }
  return v1::SEARCH_MODE_UNSPECIFIED;
}

v1::TrainingTermination TerminationToProto(learn::TrainingTermination termination) {
  switch (termination) {
    case learn::TrainingTermination::kCompleted:
      return v1::TRAINING_TERMINATION_COMPLETED;
    case learn::TrainingTermination::kCancelled:
      return v1::TRAINING_TERMINATION_CANCELLED;
    case learn::TrainingTermination::kNonFinite:
      return v1::TRAINING_TERMINATION_NON_FINITE;
  }
  return v1::TRAINING_TERMINATION_UNSPECIFIED;
}

// ---------------------------------------------------------------- sessions

absl::Status ValidateSessionHeader(const v1::SessionHeader& header) {
  if (header.name().empty()) {
    return absl::InvalidArgumentError("header.name must not be empty");
  }
  if (header.name().size() > kMaxSessionNameBytes) {
    return absl::InvalidArgumentError(absl::StrCat("header.name must be at most ",
                                                   kMaxSessionNameBytes, " bytes, got ",
                                                   header.name().size()));
  }
  if (header.descriptor_dim() < 1 || header.descriptor_dim() > kMaxDescriptorDim) {
    return absl::InvalidArgumentError(absl::StrCat("header.descriptor_dim must be in [1, ",
                                                   kMaxDescriptorDim, "], got ",
                                                   header.descriptor_dim()));
  }
  if (header.idempotency_key().size() > kMaxIdempotencyKeyBytes) {
    return absl::InvalidArgumentError(absl::StrCat("header.idempotency_key must be at most ",
                                                   kMaxIdempotencyKeyBytes, " bytes, got ",
                                                   header.idempotency_key().size()));
  }
  if (header.num_frames() < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("header.num_frames must be >= 0, got ", header.num_frames()));
  }
  return absl::OkStatus();
}

SessionAssembler::SessionAssembler(const v1::SessionHeader& header, int64_t max_frames)
    : header_(header), descriptor_dim_(header.descriptor_dim()), max_frames_(max_frames) {}

absl::StatusOr<SessionAssembler> SessionAssembler::Create(const v1::SessionHeader& header,
                                                          int64_t max_frames) {
  FLATVPR_RETURN_IF_ERROR(ValidateSessionHeader(header));
  if (max_frames < 0) {
    return absl::InvalidArgumentError(absl::StrCat("max_frames must be >= 0, got ", max_frames));
  }
  if (max_frames > 0 && header.num_frames() > max_frames) {
    return absl::ResourceExhaustedError(absl::StrCat("header.num_frames ", header.num_frames(),
                                                     " exceeds the server's limit of ",
                                                     max_frames, " frames per session (max_session_frames)"));
  }
  // Nothing is reserved from header.num_frames: a header is ~100 bytes and
  // may declare any size, so the buffers grow with the frames that arrive.
  return SessionAssembler(header, max_frames);
}

int64_t SessionAssembler::buffered_bytes() const {
  return static_cast<int64_t>(timestamps_s_.capacity() * sizeof(double) +
                              (poses_.capacity() + odometry_.capacity()) * sizeof(Pose2) +
                              descriptors_.capacity() * sizeof(float));
}

absl::Status SessionAssembler::AddChunk(const v1::FrameChunk& chunk) {
  const int64_t first = num_frames();
  const int64_t count = chunk.frames_size();
  if (max_frames_ > 0 && first + count > max_frames_) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "session exceeds the server's limit of ", max_frames_,
        " frames per session (max_session_frames; frame ", max_frames_, " arrived)"));
  }
  if (header_.num_frames() > 0 && first + count > header_.num_frames()) {
    return absl::InvalidArgumentError(absl::StrCat("frame ", header_.num_frames(),
                                                   ": more frames than header.num_frames = ",
                                                   header_.num_frames()));
  }
  // Validate the whole chunk before appending anything, so that a rejected
  // chunk leaves the assembler unchanged.
  const bool odometry_expected = first == 0
                                     ? (count > 0 && chunk.frames(0).has_odometry())
                                     : has_odometry_;
  double previous_timestamp_s = first > 0 ? timestamps_s_.back() : 0.0;
  for (int64_t i = 0; i < count; ++i) {
    const v1::Frame& frame = chunk.frames(static_cast<int>(i));
    const int64_t index = first + i;
    if (!std::isfinite(frame.timestamp_s())) {
      return absl::InvalidArgumentError(
          absl::StrCat("frame ", index, ": timestamp_s is not finite"));
    }
    if (index > 0 && !(frame.timestamp_s() > previous_timestamp_s)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "frame ", index, ": timestamp_s ", frame.timestamp_s(),
          " is not after the previous frame's ", previous_timestamp_s,
          " (timestamps must be strictly increasing)"));
    }
    previous_timestamp_s = frame.timestamp_s();
    if (!frame.has_pose()) {
      return absl::InvalidArgumentError(absl::StrCat("frame ", index, ": pose is missing"));
    }
    if (!IsFinite(frame.pose())) {
      return absl::InvalidArgumentError(absl::StrCat("frame ", index, ": pose is not finite"));
    }
    if (frame.has_odometry() != odometry_expected) {
      return absl::InvalidArgumentError(absl::StrCat(
          "frame ", index, ": odometry ", frame.has_odometry() ? "present" : "missing",
          ", but frame 0 ", odometry_expected ? "has" : "has none",
          " (odometry must be on every frame or on none)"));
    }
    if (frame.has_odometry() && !IsFinite(frame.odometry())) {
      return absl::InvalidArgumentError(
          absl::StrCat("frame ", index, ": odometry is not finite"));
    }
    const size_t expected_bytes = static_cast<size_t>(descriptor_dim_) * sizeof(float);
    if (frame.descriptor_f32().size() != expected_bytes) {
      return absl::InvalidArgumentError(absl::StrCat(
          "frame ", index, ": descriptor has ", frame.descriptor_f32().size(), " bytes, expected ",
          expected_bytes, " (", descriptor_dim_, " float32)"));
    }
  }

  const size_t old_floats = descriptors_.size();
  descriptors_.resize(old_floats + static_cast<size_t>(count * descriptor_dim_));
  for (int64_t i = 0; i < count; ++i) {
    const v1::Frame& frame = chunk.frames(static_cast<int>(i));
    absl::Span<float> row(descriptors_.data() + old_floats + i * descriptor_dim_,
                          static_cast<size_t>(descriptor_dim_));
    const absl::Status status = DescriptorRowFromBytes(frame.descriptor_f32(), "frame", first + i, row);
    if (!status.ok()) {
      descriptors_.resize(old_floats);
      return status;
    }
  }
  for (int64_t i = 0; i < count; ++i) {
    const v1::Frame& frame = chunk.frames(static_cast<int>(i));
    timestamps_s_.push_back(frame.timestamp_s());
    poses_.push_back(PoseFromProto(frame.pose()));
    if (odometry_expected) odometry_.push_back(PoseFromProto(frame.odometry()));
  }
  if (first == 0 && count > 0) has_odometry_ = odometry_expected;
  return absl::OkStatus();
}

absl::StatusOr<Session> SessionAssembler::Finish() {
  const int64_t n = num_frames();
  if (n == 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("session '", header_.name(), "' is empty: no frames were uploaded"));
  }
  if (header_.num_frames() > 0 && n != header_.num_frames()) {
    return absl::InvalidArgumentError(absl::StrCat("header.num_frames is ", header_.num_frames(),
                                                   " but ", n, " frames arrived"));
  }
  Session session;
  session.name = header_.name();
  session.timestamps_s = std::move(timestamps_s_);
  session.poses = std::move(poses_);
  session.odometry = std::move(odometry_);
  session.descriptors =
      Eigen::Map<const DescriptorMatrix>(descriptors_.data(), n, descriptor_dim_);
  timestamps_s_.clear();
  poses_.clear();
  odometry_.clear();
  descriptors_ = {};
  has_odometry_ = false;
  return session;
}

// ---------------------------------------------------------------- training

absl::StatusOr<TrainingSetup> TrainingSetupFromProto(const v1::TrainingParameters& params,
                                                     int descriptor_dim) {
  TrainingSetup setup;
  learn::AdapterConfig& adapter = setup.adapter;
  adapter.descriptor_dim = descriptor_dim;
  const v1::AdapterConfig& a = params.adapter();
  if (a.has_hidden_dim()) adapter.hidden_dim = a.hidden_dim();
  if (a.has_residual_scale()) adapter.residual_scale = a.residual_scale();
  if (a.has_last_layer_init_scale()) adapter.last_layer_init_scale = a.last_layer_init_scale();
  FLATVPR_RETURN_IF_ERROR(adapter.Validate());

  learn::TrainerOptions& trainer = setup.trainer;
  if (params.has_epochs()) trainer.epochs = params.epochs();
  if (params.has_learning_rate()) trainer.learning_rate = params.learning_rate();
  switch (params.optimizer()) {
    case v1::OPTIMIZER_UNSPECIFIED:
    case v1::OPTIMIZER_ADAM:
      trainer.optimizer = learn::Optimizer::kAdam;
      break;
    case v1::OPTIMIZER_ADAMW:
      trainer.optimizer = learn::Optimizer::kAdamW;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("optimizer: unknown value ", static_cast<int>(params.optimizer())));
  }
  if (params.has_adam_beta1()) trainer.adam_beta1 = params.adam_beta1();
  if (params.has_adam_beta2()) trainer.adam_beta2 = params.adam_beta2();
  if (params.has_adam_epsilon()) trainer.adam_epsilon = params.adam_epsilon();
  if (params.has_weight_decay()) trainer.weight_decay = params.weight_decay();
  if (params.has_batch_frames()) trainer.batch_frames = params.batch_frames();
  if (params.has_seed()) trainer.seed = params.seed();

  learn::LossOptions& losses = trainer.losses;
  const v1::LossOptions& l = params.losses();
  if (l.has_flat_weight()) losses.flat_weight = l.flat_weight();
  if (l.has_var_weight()) losses.var_weight = l.var_weight();
  if (l.has_keep_weight()) losses.keep_weight = l.keep_weight();
  if (l.has_triplet_weight()) losses.triplet_weight = l.triplet_weight();
  if (l.has_triplet_margin()) losses.triplet_margin = l.triplet_margin();
  if (l.has_positive_radius_m()) losses.positive_radius_m = l.positive_radius_m();
  if (l.has_negative_radius_m()) losses.negative_radius_m = l.negative_radius_m();
  if (l.has_keep_pairs_per_batch()) losses.keep_pairs_per_batch = l.keep_pairs_per_batch();
  if (l.has_triplets_per_batch()) losses.triplets_per_batch = l.triplets_per_batch();
  FLATVPR_RETURN_IF_ERROR(trainer.Validate());

  if (params.has_anchor_spacing_m()) setup.anchor_spacing_m = params.anchor_spacing_m();
  if (!std::isfinite(setup.anchor_spacing_m) || setup.anchor_spacing_m <= 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "anchor_spacing_m must be finite and > 0, got ", setup.anchor_spacing_m));
  }
  FLATVPR_ASSIGN_OR_RETURN(setup.weight_storage,
                           FloatStorageFromProto(params.weight_storage(), "weight_storage"));
  return setup;
}

absl::StatusOr<FloatStorage> FloatStorageFromProto(v1::ValueStorage storage,
                                                  absl::string_view field) {
  switch (storage) {
    case v1::VALUE_STORAGE_UNSPECIFIED:
    case v1::VALUE_STORAGE_FLOAT32:
      return FloatStorage::kFloat32;
    case v1::VALUE_STORAGE_FLOAT16:
      return FloatStorage::kFloat16;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat(field, " ", static_cast<int>(storage), " is unknown"));
  }
}

absl::StatusOr<std::optional<map::Metric>> MetricFromProto(v1::Metric metric,
                                                          absl::string_view field) {
  switch (metric) {
    case v1::METRIC_UNSPECIFIED:
      return std::optional<map::Metric>();
    case v1::METRIC_L2:
      return std::optional<map::Metric>(map::Metric::kL2);
    case v1::METRIC_COSINE:
      return std::optional<map::Metric>(map::Metric::kCosine);
    default:
      return absl::InvalidArgumentError(
          absl::StrCat(field, ": unknown metric ", static_cast<int>(metric)));
  }
}

bool UsesFittedAnchors(const v1::MapParameters& parameters) {
  switch (parameters.anchors().values()) {
    case v1::ANCHOR_VALUES_FITTED:
      return true;
    case v1::ANCHOR_VALUES_SAMPLED:
      return false;
    default:
      return parameters.anchors().fitted_anchors();
  }
}

v1::Metric MetricToProto(map::Metric metric) {
  return metric == map::Metric::kCosine ? v1::METRIC_COSINE : v1::METRIC_L2;
}

v1::ValueStorage FloatStorageToProto(FloatStorage storage) {
  return storage == FloatStorage::kFloat16 ? v1::VALUE_STORAGE_FLOAT16 : v1::VALUE_STORAGE_FLOAT32;
}

void AdapterConfigToProto(const learn::AdapterConfig& config, v1::AdapterConfig* out) {
  out->set_descriptor_dim(config.descriptor_dim);
  out->set_hidden_dim(config.hidden_dim);
  out->set_residual_scale(config.residual_scale);
  out->set_last_layer_init_scale(config.last_layer_init_scale);
}

void TrainingSetupToProto(const TrainingSetup& setup, v1::TrainingParameters* out) {
  AdapterConfigToProto(setup.adapter, out->mutable_adapter());
  const learn::TrainerOptions& trainer = setup.trainer;
  out->set_epochs(trainer.epochs);
  out->set_learning_rate(trainer.learning_rate);
  out->set_optimizer(trainer.optimizer == learn::Optimizer::kAdamW ? v1::OPTIMIZER_ADAMW
                                                                   : v1::OPTIMIZER_ADAM);
  out->set_adam_beta1(trainer.adam_beta1);
  out->set_adam_beta2(trainer.adam_beta2);
  out->set_adam_epsilon(trainer.adam_epsilon);
  out->set_weight_decay(trainer.weight_decay);
  out->set_batch_frames(trainer.batch_frames);
  out->set_seed(trainer.seed);
  out->set_anchor_spacing_m(setup.anchor_spacing_m);
  out->set_weight_storage(FloatStorageToProto(setup.weight_storage));
  const learn::LossOptions& losses = trainer.losses;
  v1::LossOptions* l = out->mutable_losses();
  l->set_flat_weight(losses.flat_weight);
  l->set_var_weight(losses.var_weight);
  l->set_keep_weight(losses.keep_weight);
  l->set_triplet_weight(losses.triplet_weight);
  l->set_triplet_margin(losses.triplet_margin);
  l->set_positive_radius_m(losses.positive_radius_m);
  l->set_negative_radius_m(losses.negative_radius_m);
  l->set_keep_pairs_per_batch(losses.keep_pairs_per_batch);
  l->set_triplets_per_batch(losses.triplets_per_batch);
}

void TrainingSummaryToProto(const learn::TrainingSummary& summary, v1::TrainingMetrics* out) {
  out->set_termination(TerminationToProto(summary.termination));
  out->set_epochs_run(summary.epochs_run);
  LossTermsToProto(summary.initial_losses, out->mutable_initial_losses());
  LossTermsToProto(summary.final_losses, out->mutable_final_losses());
  out->set_num_frames(summary.num_frames);
  out->set_wall_s(summary.wall_s);
  out->set_gflops_per_s(summary.gflops_per_s);
}

void EpochStatsToProgress(const learn::EpochStats& stats, v1::JobProgress* progress) {
  progress->set_epoch(stats.epoch);
  progress->set_epochs(stats.epochs);
  LossTermsToProto(stats.losses, progress->mutable_losses());
  progress->set_elapsed_s(stats.elapsed_s);
  if (stats.epoch > 0) {
    const int remaining = stats.epochs > stats.epoch ? stats.epochs - stats.epoch : 0;
    progress->set_eta_s(stats.elapsed_s / stats.epoch * remaining);
  } else {
    progress->set_eta_s(-1.0);
  }
}

// ---------------------------------------------------------------- maps

absl::StatusOr<MapBuildSetup> MapBuildSetupFromProto(const v1::BuildMapRequest& request) {
  MapBuildSetup setup;
  if (request.has_anchor_spacing_m()) setup.anchor_spacing_m = request.anchor_spacing_m();
  if (request.has_polyline_tolerance_m()) {
    setup.polyline_tolerance_m = request.polyline_tolerance_m();
  }
  if (!std::isfinite(setup.anchor_spacing_m) || setup.anchor_spacing_m <= 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "anchor_spacing_m must be finite and > 0, got ", setup.anchor_spacing_m));
  }
  if (!std::isfinite(setup.polyline_tolerance_m) || setup.polyline_tolerance_m < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "polyline_tolerance_m must be finite and >= 0, got ", setup.polyline_tolerance_m));
  }
  FLATVPR_ASSIGN_OR_RETURN(setup.anchor_storage,
                           FloatStorageFromProto(request.anchor_storage(), "anchor_storage"));
  FLATVPR_ASSIGN_OR_RETURN(setup.metric, MetricFromProto(request.metric(), "metric"));
  const v1::AnchorSelection& anchors = request.anchors();
  setup.anchors = anchors;
  if (request.has_knots() && request.knots().spacing_m() != 0.0) {
    const v1::KnotCoding& knots = request.knots();
    if (!std::isfinite(knots.spacing_m()) || knots.spacing_m() < 0.5 ||
        knots.spacing_m() > 1000.0) {
      return absl::InvalidArgumentError(absl::StrCat(
          "knots.spacing_m must be in [0.5, 1000] metres (or 0: no knots), got ",
          knots.spacing_m()));
    }
    if (knots.code_bytes() < 0) {
      return absl::InvalidArgumentError(
          absl::StrCat("knots.code_bytes must be >= 1 (0: 64), got ", knots.code_bytes()));
    }
    if (anchors.method() == v1::ANCHOR_METHOD_EM || anchors.values() == v1::ANCHOR_VALUES_SAMPLED) {
      return absl::InvalidArgumentError(
          "knots replace the anchors: they exclude anchors.method EM and ANCHOR_VALUES_SAMPLED");
    }
    setup.knots = MapBuildSetup::Knots{
        knots.spacing_m(), knots.code_bytes() == 0 ? 64 : knots.code_bytes(),
        std::vector<int64_t>(knots.codebook_session_ids().begin(),
                             knots.codebook_session_ids().end())};
  } else if (request.has_knots() &&
             (request.knots().code_bytes() != 0 || !request.knots().codebook_session_ids().empty())) {
    return absl::InvalidArgumentError("knots.code_bytes and codebook_session_ids need knots.spacing_m");
  }
  for (const int64_t id : request.calibration_session_ids()) {
    if (id == request.session_id()) {
      return absl::InvalidArgumentError(
          "calibration_session_ids lists the map's own session: name other traversals (without "
          "any, the source session is used)");
    }
    setup.calibration_session_ids.push_back(id);
  }
  switch (anchors.values()) {
    case v1::ANCHOR_VALUES_UNSPECIFIED:
    case v1::ANCHOR_VALUES_FITTED:
      setup.fitted_anchors = true;
      break;
    case v1::ANCHOR_VALUES_SAMPLED:
      if (anchors.fitted_anchors()) {
        return absl::InvalidArgumentError(
            "anchors.fitted_anchors = true contradicts anchors.values = ANCHOR_VALUES_SAMPLED");
      }
      setup.fitted_anchors = false;
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("anchors.values ", static_cast<int>(anchors.values()), " is unknown"));
  }
  if (anchors.has_anchor_budget() && anchors.anchor_budget() != 0 && anchors.anchor_budget() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("anchors.anchor_budget must be 0 or >= 2, got ", anchors.anchor_budget()));
  }
  switch (anchors.method()) {
    case v1::ANCHOR_METHOD_UNSPECIFIED:
    case v1::ANCHOR_METHOD_UNIFORM:
      if (anchors.has_iterations() || anchors.has_epochs_per_iteration() ||
          anchors.has_keep_ratio() || anchors.has_linearity_weight() ||
          anchors.has_curvature_weight() || anchors.has_robustness_weight() ||
          anchors.has_anchor_budget() || anchors.has_target_mean_residual() ||
          !anchors.traversal_session_ids().empty()) {
        return absl::InvalidArgumentError(
            "anchors: iterations, epochs_per_iteration, keep_ratio, weights, anchor_budget, "
            "target_mean_residual and traversal_session_ids apply to ANCHOR_METHOD_EM only");
      }
      return setup;
    case v1::ANCHOR_METHOD_EM:
      break;
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("anchors.method ", static_cast<int>(anchors.method()), " is unknown"));
  }
  em::EmOptions em;
  em.anchor_spacing_m = setup.anchor_spacing_m;
  em.polyline_tolerance_m = setup.polyline_tolerance_m;
  if (anchors.has_iterations()) {
    if (anchors.iterations() < 0 || anchors.iterations() > 50) {
      return absl::InvalidArgumentError(
          absl::StrCat("anchors.iterations must be in [0, 50], got ", anchors.iterations()));
    }
    em.iterations = anchors.iterations();
  }
  if (anchors.has_epochs_per_iteration()) {
    em.epochs_per_iteration = anchors.epochs_per_iteration();
  }
  if (anchors.has_keep_ratio()) em.e_step.keep_ratio = anchors.keep_ratio();
  if (anchors.has_linearity_weight()) em.e_step.linearity_weight = anchors.linearity_weight();
  if (anchors.has_curvature_weight()) em.e_step.curvature_weight = anchors.curvature_weight();
  if (anchors.has_robustness_weight()) em.e_step.robustness_weight = anchors.robustness_weight();
  if (anchors.has_target_mean_residual()) em.target_mean_residual = anchors.target_mean_residual();
  for (int64_t id : anchors.traversal_session_ids()) {
    if (id == request.session_id()) {
      return absl::InvalidArgumentError(
          "anchors.traversal_session_ids lists the map's own session");
    }
    setup.traversal_session_ids.push_back(id);
  }
  if (anchors.has_anchor_budget()) em.anchor_budget = anchors.anchor_budget();
  if (absl::Status valid = em.Validate(); !valid.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("anchors: ", valid.message()));
  }
  setup.em = em;
  return setup;
}

void EmSummaryToProto(const em::EmSummary& summary, v1::MapMetrics* out) {
  for (const em::EmIteration& row : summary.iterations) {
    v1::EmIterationRow* r = out->add_em_iterations();
    r->set_iteration(row.iteration);
    if (!std::isnan(row.flat_loss)) r->set_flat_loss(row.flat_loss);
    r->set_mean_residual(row.mean_residual);
    r->set_jaccard(row.jaccard);
    r->set_validation_mrr(row.validation_mrr);
    r->set_validation_recall_at_1(row.validation_recall_at_1);
    r->set_num_anchors(row.num_anchors);
    r->set_storage_bytes(row.storage_bytes);
    r->set_wall_s(row.wall_s);
  }
  out->set_em_best_iteration(summary.best_iteration);
  out->set_em_fell_back_to_identity(summary.fell_back_to_identity);
}

// ---------------------------------------------------------------- queries

absl::StatusOr<PlaceQuery> PlaceQueryFromProto(const v1::QueryPlaceRequest& request,
                                               int descriptor_dim, int max_queries) {
  PlaceQuery query;
  FLATVPR_ASSIGN_OR_RETURN(query.mode, SearchModeFromProto(request.mode()));
  if (request.k() < 1 || request.k() > kMaxQueryK) {
    return absl::InvalidArgumentError(
        absl::StrCat("k must be in [1, ", kMaxQueryK, "], got ", request.k()));
  }
  query.k = request.k();
  FLATVPR_RETURN_IF_ERROR(ValidateDescriptorDim(descriptor_dim));
  const size_t row_bytes = static_cast<size_t>(descriptor_dim) * sizeof(float);
  const size_t rows = request.descriptors_f32().size() / row_bytes;
  // Checked before decoding so that an oversize batch costs no copy.
  if (max_queries > 0 && rows > static_cast<size_t>(max_queries)) {
    return absl::ResourceExhaustedError(absl::StrCat(
        "batch of ", rows, " queries exceeds the server's limit of ", max_queries));
  }
  FLATVPR_ASSIGN_OR_RETURN(query.descriptors,
                           DescriptorsFromBytes(request.descriptors_f32(), descriptor_dim, "query"));
  if (request.has_prior()) {
    const v1::PlacePrior& in = request.prior();
    query::PlacePrior& prior = query.prior.emplace();
    switch (in.region_case()) {
      case v1::PlacePrior::kDisc:
        prior.center = {in.disc().center().x_m(), in.disc().center().y_m()};
        prior.radius_m = in.disc().radius_m();
        if (prior.radius_m == 0.0) {
          return absl::InvalidArgumentError("prior.disc.radius_m must be > 0, got 0");
        }
        break;
      case v1::PlacePrior::kGaussian: {
        const v1::PosePrior& g = in.gaussian();
        if (g.covariance_size() != 9) {
          return absl::InvalidArgumentError(
              absl::StrCat("prior.gaussian.covariance must have 9 values (3 x 3 over x, y, theta, "
                           "row-major), got ",
                           g.covariance_size()));
        }
        prior.center = {g.mean().x_m(), g.mean().y_m()};
        prior.covariance.emplace();
        *prior.covariance << g.covariance(0), g.covariance(1), g.covariance(3), g.covariance(4);
        break;
      }
      case v1::PlacePrior::REGION_NOT_SET:
        return absl::InvalidArgumentError("prior has no region: give a disc or a gaussian");
    }
    if (in.has_gate_sigma()) prior.gate_sigma = in.gate_sigma();
  }
  return query;
}

absl::StatusOr<PlaceSequenceQuery> PlaceSequenceQueryFromProto(
    const v1::QueryPlaceSequenceRequest& request, int descriptor_dim, int max_frames) {
  // The frames as a batch of queries: k, the block's length, its values and
  // the frame limit are checked as QueryPlace checks them.
  v1::QueryPlaceRequest frames;
  frames.set_k(request.k());
  frames.set_descriptors_f32(request.descriptors_f32());
  FLATVPR_ASSIGN_OR_RETURN(PlaceQuery decoded,
                           PlaceQueryFromProto(frames, descriptor_dim, max_frames));
  PlaceSequenceQuery query;
  query.k = decoded.k;
  query.descriptors = std::move(decoded.descriptors);
  const int length = static_cast<int>(query.descriptors.rows());
  if (request.step_m_size() != length - 1) {
    return absl::InvalidArgumentError(absl::StrCat("step_m has ", request.step_m_size(),
                                                   " distances; ", length,
                                                   " frames need ", length - 1));
  }
  for (int j = 0; j < request.step_m_size(); ++j) {
    const double step = request.step_m(j);
    if (!std::isfinite(step) || step < 0.0) {
      return absl::InvalidArgumentError(
          absl::StrCat("step_m[", j, "] = ", step, " must be finite and >= 0"));
    }
    query.step_m.push_back(step);
  }
  if (request.has_scale_slack()) query.options.scale_slack = request.scale_slack();
  if (request.has_slack_m()) query.options.slack_m = request.slack_m();
  query.options.both_directions = !request.forward_only();
  FLATVPR_RETURN_IF_ERROR(query.options.Validate());
  return query;
}

void PlacesToProto(const std::vector<std::vector<query::Place>>& results, uint64_t request_tag,
                   v1::QueryPlaceResponse* out) {
  out->set_request_tag(request_tag);
  out->mutable_results()->Reserve(static_cast<int>(results.size()));
  for (const std::vector<query::Place>& places : results) {
    v1::PlaceList* list = out->add_results();
    list->mutable_places()->Reserve(static_cast<int>(places.size()));
    for (const query::Place& place : places) PlaceToProto(place, list->add_places());
  }
}

// ---------------------------------------------------------------- evaluation

absl::StatusOr<query::EvaluationOptions> EvaluationOptionsFromProto(
    const v1::EvaluateMapRequest& request) {
  query::EvaluationOptions options;
  if (request.has_tau_m()) options.tau_m = request.tau_m();
  if (request.has_k_max()) options.k_max = request.k_max();
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  return options;
}

void PairSummaryToProto(const query::PairSummary& summary, v1::EvaluateMapResponse* out) {
  MetricsToProto(summary.adapted, out->mutable_mean_flatvpr());
  MetricsToProto(summary.baseline, out->mutable_mean_baseline());
  out->set_win_rate(summary.win_rate);
  out->set_delta_mrr(summary.delta_mrr);
}

}  // namespace flatvpr::server
