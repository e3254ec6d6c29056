// Conversions between the flatvpr.v1 proto messages and the core's types —
// the only place the service translates one into the other, so handlers stay
// "validate → convert → call → convert → map status".
//
// Descriptor encoding (proto/flatvpr/v1/common.proto): a `bytes` field of
// little-endian IEEE-754 float32, row-major, 4·D bytes per descriptor.
//
// Every *FromProto function validates what it converts and answers
// InvalidArgument naming the field (and the frame or query index) that is
// wrong; size limits answer ResourceExhausted. Unset proto3 `optional`
// fields take the core's defaults. *ToProto functions cannot fail.
//
// Thread-safety: pure functions; SessionAssembler is a value type used by one
// upload at a time.
#ifndef FLATVPR_SERVER_PROTO_CONVERT_H_
#define FLATVPR_SERVER_PROTO_CONVERT_H_

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/types/span.h"
#include "core/common/float16.h"
#include "core/common/types.h"
#include "core/em/em_builder.h"
#include "core/learn/adapter.h"
#include "core/learn/losses.h"
#include "core/learn/trainer.h"
#include "core/query/evaluation.h"
#include "core/query/place_search.h"
#include "flatvpr/v1/adapters.pb.h"
#include "flatvpr/v1/common.pb.h"
#include "flatvpr/v1/evaluation.pb.h"
#include "flatvpr/v1/jobs.pb.h"
#include "flatvpr/v1/maps.pb.h"
#include "flatvpr/v1/queries.pb.h"
#include "flatvpr/v1/sessions.pb.h"

namespace flatvpr::server {

// Largest descriptor dimension accepted from a request (the adapter's limit).
inline constexpr int kMaxDescriptorDim = 1 << 16;
// Largest k of a place query.
inline constexpr int kMaxQueryK = 100;

// ---------------------------------------------------------------- descriptors

// Decodes `bytes` as rows of `descriptor_dim` float32 values. `what` names a
// row in errors ("query" → "query 3: value 17 is not finite").
// InvalidArgument when descriptor_dim is not in [1, kMaxDescriptorDim], the
// length is zero or not a multiple of 4·descriptor_dim, or a value is NaN/Inf.
absl::StatusOr<DescriptorMatrix> DescriptorsFromBytes(absl::string_view bytes, int descriptor_dim,
                                                      absl::string_view what = "descriptor");

// Decodes one descriptor of exactly `out.size()` floats into `out`.
// InvalidArgument (naming `what` and `index`) for a wrong length or a
// non-finite value; `out` is unspecified on error.
absl::Status DescriptorRowFromBytes(absl::string_view bytes, absl::string_view what, int64_t index,
                                    absl::Span<float> out);

// Encodes rows (row-major, as stored) as little-endian float32 bytes.
std::string DescriptorsToBytes(const DescriptorMatrix& descriptors);
// Appends one descriptor's bytes to `out`.
void AppendDescriptorBytes(absl::Span<const float> descriptor, std::string* out);

// ---------------------------------------------------------------- small types

Pose2 PoseFromProto(const v1::Pose2& pose);
void PoseToProto(const Pose2& pose, v1::Pose2* out);

query::Place PlaceFromProto(const v1::Place& place);
void PlaceToProto(const query::Place& place, v1::Place* out);

query::RetrievalMetrics MetricsFromProto(const v1::RetrievalMetrics& metrics);
void MetricsToProto(const query::RetrievalMetrics& metrics, v1::RetrievalMetrics* out);

learn::LossTerms LossTermsFromProto(const v1::LossTerms& losses);
void LossTermsToProto(const learn::LossTerms& losses, v1::LossTerms* out);

// SEARCH_MODE_UNSPECIFIED means dense. InvalidArgument for a value outside
// the enum (a newer client).
absl::StatusOr<query::SearchMode> SearchModeFromProto(v1::SearchMode mode);
v1::SearchMode SearchModeToProto(query::SearchMode mode);

v1::TrainingTermination TerminationToProto(learn::TrainingTermination termination);

// ---------------------------------------------------------------- sessions

// Validates an upload's header: name non-empty and ≤ 256 bytes, descriptor
// dimension in [1, kMaxDescriptorDim], idempotency key ≤ 128 bytes,
// num_frames ≥ 0. InvalidArgument naming the field otherwise.
absl::Status ValidateSessionHeader(const v1::SessionHeader& header);

// Collects the frames of one upload into a Session, validating each chunk as
// it arrives: descriptor length 4·D and finite values, finite poses,
// odometry and timestamps, timestamps strictly increasing across chunks,
// odometry on every frame or on none (the first frame decides). Errors name
// the frame's index within the whole upload. A rejected chunk leaves the
// assembler as it was before the chunk.
class SessionAssembler {
 public:
  // `max_frames` > 0 caps the session's size (ResourceExhausted beyond it);
  // 0 means no cap. InvalidArgument as ValidateSessionHeader, or when
  // header.num_frames exceeds max_frames (ResourceExhausted).
  static absl::StatusOr<SessionAssembler> Create(const v1::SessionHeader& header,
                                                 int64_t max_frames = 0);

  // Appends a chunk's frames (all or none). InvalidArgument for a bad frame,
  // ResourceExhausted past max_frames or header.num_frames (> 0).
  absl::Status AddChunk(const v1::FrameChunk& chunk);

  // The assembled session (name from the header). InvalidArgument when no
  // frame arrived or header.num_frames (> 0) differs from the count. The
  // assembler is left empty.
  absl::StatusOr<Session> Finish();

  const v1::SessionHeader& header() const { return header_; }
  int64_t num_frames() const { return static_cast<int64_t>(timestamps_s_.size()); }
  // Bytes its buffers hold now (their capacity): what the frames received
  // so far cost, never what the header declared.
  int64_t buffered_bytes() const;
  bool has_odometry() const { return has_odometry_; }

 private:
  SessionAssembler(const v1::SessionHeader& header, int64_t max_frames);

  v1::SessionHeader header_;
  int descriptor_dim_ = 0;
  int64_t max_frames_ = 0;  // 0: no cap
  bool has_odometry_ = false;
  std::vector<double> timestamps_s_;
  std::vector<Pose2> poses_;
  std::vector<Pose2> odometry_;
  std::vector<float> descriptors_;  // num_frames × D, row-major
};

// ---------------------------------------------------------------- training

// What a TrainingParameters message asks for, with defaults applied.
struct TrainingSetup {
  learn::AdapterConfig adapter;    // descriptor_dim from the training sessions
  learn::TrainerOptions trainer;   // seed also seeds the adapter's initial weights
  double anchor_spacing_m = 100.0;  // uniform anchors delimiting training segments
  FloatStorage weight_storage = FloatStorage::kFloat32;  // of the stored adapter
};

// Applies `params` over the core defaults for sessions of `descriptor_dim`
// and validates the result with AdapterConfig::Validate,
// TrainerOptions::Validate and the anchor spacing (finite, > 0).
// InvalidArgument naming the bad field; an unknown optimizer value is
// InvalidArgument too.
absl::StatusOr<TrainingSetup> TrainingSetupFromProto(const v1::TrainingParameters& params,
                                                     int descriptor_dim);
// Every field set (AdapterInfo.parameters reports the values used).
void TrainingSetupToProto(const TrainingSetup& setup, v1::TrainingParameters* out);

void AdapterConfigToProto(const learn::AdapterConfig& config, v1::AdapterConfig* out);

// Termination, epochs, initial/final losses, frames, wall time, GFLOP/s.
void TrainingSummaryToProto(const learn::TrainingSummary& summary, v1::TrainingMetrics* out);

// Fills the epoch fields of `progress` from one finished epoch: epoch,
// epochs, losses, elapsed_s and eta_s = elapsed_s / epoch · (epochs − epoch)
// (−1 before the first epoch). Id, kind, state and the rest are untouched.
void EpochStatsToProgress(const learn::EpochStats& stats, v1::JobProgress* progress);

// ---------------------------------------------------------------- maps

// Parameters of a map build, with defaults applied.
struct MapBuildSetup {
  double anchor_spacing_m = 100.0;     // uniform anchor spacing, metres
  double polyline_tolerance_m = 0.25;  // polyline simplification, metres
  std::optional<em::EmOptions> em;     // set for ANCHOR_METHOD_EM
  bool fitted_anchors = true;          // AnchorSelection.values (FITTED unless SAMPLED)
  // The requested metric; nullopt: chosen from the source descriptors.
  std::optional<map::Metric> metric;
  v1::AnchorSelection anchors;         // as requested, stored with the map
  FloatStorage anchor_storage = FloatStorage::kFloat32;
  std::vector<int64_t> traversal_session_ids;  // EM: other traversals of the route
  std::vector<int64_t> calibration_session_ids;  // traversals to calibrate localization on
  // A coded map's knots (KnotCoding); nullopt: an anchor map.
  struct Knots {
    double spacing_m = 8.0;
    int code_bytes = 64;
    std::vector<int64_t> codebook_session_ids;  // empty: the adapter's training sessions
  };
  std::optional<Knots> knots;
};

// The build parameters of `request` (not its adapter source). InvalidArgument
// when anchor_spacing_m is not finite and > 0, polyline_tolerance_m not
// finite and ≥ 0, an anchor selection field is out of range (named), or
// knots are out of range or combined with EM anchors or sampled values (the
// divisibility of D by code_bytes is checked against the session).
absl::StatusOr<MapBuildSetup> MapBuildSetupFromProto(const v1::BuildMapRequest& request);

// VALUE_STORAGE_* to the codecs' storage; InvalidArgument naming `field`
// for an unknown value.
absl::StatusOr<FloatStorage> FloatStorageFromProto(v1::ValueStorage storage,
                                                  absl::string_view field);
v1::ValueStorage FloatStorageToProto(FloatStorage storage);

// Whether a map built with `parameters` has fitted anchor values: values
// FITTED, or — for maps stored before `values` existed, whose UNSPECIFIED
// meant sampled — the old fitted_anchors switch.
bool UsesFittedAnchors(const v1::MapParameters& parameters);

// METRIC_* to the map's metric (nullopt for METRIC_UNSPECIFIED);
// InvalidArgument naming `field` for an unknown value.
absl::StatusOr<std::optional<map::Metric>> MetricFromProto(v1::Metric metric,
                                                          absl::string_view field);
v1::Metric MetricToProto(map::Metric metric);

// The EM summary into a map's metrics.
void EmSummaryToProto(const em::EmSummary& summary, v1::MapMetrics* out);

// ---------------------------------------------------------------- queries

// A validated place query.
struct PlaceQuery {
  query::SearchMode mode = query::SearchMode::kDense;
  int k = 1;
  DescriptorMatrix descriptors;  // raw, N × D, N ≥ 1
  // The request's pose prior, without its ℓ_d (the map's, set by the
  // caller); validated by the search.
  std::optional<query::PlacePrior> prior;
};

// Decodes a QueryPlaceRequest against a map of `descriptor_dim`.
// InvalidArgument for k outside [1, kMaxQueryK], an unknown mode, no
// descriptors, a length not a multiple of 4·D, NaN/Inf ("query i: ...");
// ResourceExhausted for more than `max_queries` (> 0) descriptors.
absl::StatusOr<PlaceQuery> PlaceQueryFromProto(const v1::QueryPlaceRequest& request,
                                               int descriptor_dim, int max_queries);

// A validated sequence query.
struct PlaceSequenceQuery {
  int k = 1;
  DescriptorMatrix descriptors;  // raw, L × D, oldest first, L ≥ 1
  std::vector<double> step_m;    // L − 1 odometry distances
  query::SequenceOptions options;
};

// Decodes a QueryPlaceSequenceRequest against a map of `descriptor_dim`.
// InvalidArgument as PlaceQueryFromProto, and for step_m not of length
// L − 1, a negative or non-finite step, slack out of range;
// ResourceExhausted for more than `max_frames` (> 0) frames.
absl::StatusOr<PlaceSequenceQuery> PlaceSequenceQueryFromProto(
    const v1::QueryPlaceSequenceRequest& request, int descriptor_dim, int max_frames);

// One PlaceList per query, in order, and the request's tag.
void PlacesToProto(const std::vector<std::vector<query::Place>>& results, uint64_t request_tag,
                   v1::QueryPlaceResponse* out);

// ---------------------------------------------------------------- evaluation

// τ and k_max of `request` over the defaults, validated with
// EvaluationOptions::Validate (InvalidArgument).
absl::StatusOr<query::EvaluationOptions> EvaluationOptionsFromProto(
    const v1::EvaluateMapRequest& request);

// Means, win rate and ΔMRR of `summary` into `out` (rows are untouched).
void PairSummaryToProto(const query::PairSummary& summary, v1::EvaluateMapResponse* out);

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_PROTO_CONVERT_H_
