#include "server/proto_convert.h"

#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace flatvpr::server {
namespace {

using ::testing::HasSubstr;

constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();
constexpr float kInf = std::numeric_limits<float>::infinity();

// Little-endian float32 bytes of `values`, written byte by byte (independent
// of the code under test).
std::string Bytes(const std::vector<float>& values) {
  std::string out;
  for (float v : values) {
    uint32_t word;
    std::memcpy(&word, &v, 4);
    for (int b = 0; b < 4; ++b) out.push_back(static_cast<char>((word >> (8 * b)) & 0xFF));
  }
  return out;
}

// ---------------------------------------------------------------- descriptors

TEST(DescriptorBytesTest, EncodesLittleEndianFloat32RowMajor) {
  DescriptorMatrix m(2, 2);
  m << 1.0f, -2.0f, 0.5f, 3.0f;
  const std::string bytes = DescriptorsToBytes(m);
  ASSERT_EQ(bytes.size(), 16u);
  // 1.0f = 0x3F800000, -2.0f = 0xC0000000, 0.5f = 0x3F000000, 3.0f = 0x40400000.
  const std::string expected("\x00\x00\x80\x3F\x00\x00\x00\xC0\x00\x00\x00\x3F\x00\x00\x40\x40", 16);
  EXPECT_EQ(bytes, expected);
}

TEST(DescriptorBytesTest, DecodesWhatWasEncodedBitForBit) {
  DescriptorMatrix m(3, 4);
  m << 0.1f, -1e-30f, 3.5e30f, 7.0f,  //
      -0.0f, 1.0f / 3.0f, 2.0f, -8.25f,  //
      1e-45f, 123456.789f, -0.5f, 42.0f;  // 1e-45f is a denormal
  const absl::StatusOr<DescriptorMatrix> back = DescriptorsFromBytes(DescriptorsToBytes(m), 4);
  ASSERT_TRUE(back.ok()) << back.status();
  ASSERT_EQ(back->rows(), 3);
  ASSERT_EQ(back->cols(), 4);
  EXPECT_EQ(std::memcmp(back->data(), m.data(), sizeof(float) * 12), 0);
}

TEST(DescriptorBytesTest, DecodesHandWrittenBytes) {
  const absl::StatusOr<DescriptorMatrix> m =
      DescriptorsFromBytes(Bytes({1.5f, -2.25f, 4.0f, 0.125f, 9.0f, -1.0f}), 3);
  ASSERT_TRUE(m.ok()) << m.status();
  ASSERT_EQ(m->rows(), 2);
  EXPECT_EQ((*m)(0, 0), 1.5f);
  EXPECT_EQ((*m)(0, 1), -2.25f);
  EXPECT_EQ((*m)(0, 2), 4.0f);
  EXPECT_EQ((*m)(1, 0), 0.125f);
  EXPECT_EQ((*m)(1, 1), 9.0f);
  EXPECT_EQ((*m)(1, 2), -1.0f);
}

TEST(DescriptorBytesTest, AppendConcatenatesRows) {
  std::string out;
  const std::vector<float> a = {1.0f, 2.0f};
  const std::vector<float> b = {-3.0f, 0.25f};
  AppendDescriptorBytes(a, &out);
  AppendDescriptorBytes(b, &out);
  EXPECT_EQ(out, Bytes({1.0f, 2.0f, -3.0f, 0.25f}));
}

TEST(DescriptorBytesTest, RejectsLengthNotAMultipleOfTheRowSize) {
  // 3 floats for D = 2.
  const absl::StatusOr<DescriptorMatrix> m = DescriptorsFromBytes(Bytes({1, 2, 3}), 2, "query");
  ASSERT_EQ(m.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(m.status().message(), HasSubstr("12 bytes is not a multiple of 8"));
  // A stray byte.
  EXPECT_EQ(DescriptorsFromBytes(Bytes({1, 2}) + "x", 2).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(DescriptorBytesTest, RejectsEmptyBytes) {
  EXPECT_EQ(DescriptorsFromBytes("", 4).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(DescriptorBytesTest, RejectsBadDimension) {
  EXPECT_EQ(DescriptorsFromBytes(Bytes({1}), 0).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(DescriptorsFromBytes(Bytes({1}), -4).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(DescriptorsFromBytes(Bytes({1}), kMaxDescriptorDim + 1).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(DescriptorBytesTest, NamesTheQueryAndValueThatIsNotFinite) {
  const absl::StatusOr<DescriptorMatrix> nan =
      DescriptorsFromBytes(Bytes({0, 1, 2, 3, 4, kNaN}), 3, "query");
  ASSERT_EQ(nan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(nan.status().message(), HasSubstr("query 1: value 2 is not finite"));

  const absl::StatusOr<DescriptorMatrix> inf =
      DescriptorsFromBytes(Bytes({-kInf, 1, 2, 3}), 2, "query");
  ASSERT_EQ(inf.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(inf.status().message(), HasSubstr("query 0: value 0 is not finite"));
}

TEST(DescriptorBytesTest, RowDecoderChecksLengthAndFiniteness) {
  std::vector<float> row(3);
  ASSERT_TRUE(DescriptorRowFromBytes(Bytes({1, -2, 3}), "frame", 0, absl::MakeSpan(row)).ok());
  EXPECT_EQ(row, (std::vector<float>{1, -2, 3}));

  const absl::Status short_row = DescriptorRowFromBytes(Bytes({1, 2}), "frame", 9, absl::MakeSpan(row));
  EXPECT_EQ(short_row.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(short_row.message(), HasSubstr("frame 9: descriptor has 8 bytes, expected 12"));

  const absl::Status nan_row =
      DescriptorRowFromBytes(Bytes({1, kNaN, 3}), "frame", 4, absl::MakeSpan(row));
  EXPECT_EQ(nan_row.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(nan_row.message(), HasSubstr("frame 4: descriptor value 1 is not finite"));
}

// ---------------------------------------------------------------- small types

TEST(SmallTypesTest, PoseRoundTrips) {
  const Pose2 pose{12.5, -3.25, 1.0471975511965976};
  v1::Pose2 proto;
  PoseToProto(pose, &proto);
  EXPECT_EQ(proto.x_m(), 12.5);
  EXPECT_EQ(proto.y_m(), -3.25);
  EXPECT_EQ(proto.theta_rad(), 1.0471975511965976);
  const Pose2 back = PoseFromProto(proto);
  EXPECT_EQ(back.x_m, pose.x_m);
  EXPECT_EQ(back.y_m, pose.y_m);
  EXPECT_EQ(back.theta_rad, pose.theta_rad);
}

TEST(SmallTypesTest, PlaceRoundTrips) {
  query::Place place;
  place.pose = Pose2{100.0, 20.0, -0.5};
  place.arc_length_m = 1234.5;
  place.segment = 12;
  place.t = 0.345;
  place.distance_sq = 0.0625f;
  v1::Place proto;
  PlaceToProto(place, &proto);
  EXPECT_EQ(proto.pose().x_m(), 100.0);
  EXPECT_EQ(proto.segment(), 12);
  EXPECT_EQ(proto.distance_sq(), 0.0625f);
  const query::Place back = PlaceFromProto(proto);
  EXPECT_EQ(back.pose.y_m, 20.0);
  EXPECT_EQ(back.pose.theta_rad, -0.5);
  EXPECT_EQ(back.arc_length_m, 1234.5);
  EXPECT_EQ(back.segment, 12);
  EXPECT_EQ(back.t, 0.345);
  EXPECT_EQ(back.distance_sq, 0.0625f);
}

TEST(SmallTypesTest, MetricsRoundTrip) {
  query::RetrievalMetrics m;
  m.num_queries = 812;
  m.mrr = 0.6125;
  m.recall_at_1 = 0.5;
  m.recall_at_5 = 0.75;
  m.recall_at_10 = 0.8125;
  m.recall_at_20 = 0.875;
  v1::RetrievalMetrics proto;
  MetricsToProto(m, &proto);
  const query::RetrievalMetrics back = MetricsFromProto(proto);
  EXPECT_EQ(back.num_queries, 812);
  EXPECT_EQ(back.mrr, 0.6125);
  EXPECT_EQ(back.recall_at_1, 0.5);
  EXPECT_EQ(back.recall_at_5, 0.75);
  EXPECT_EQ(back.recall_at_10, 0.8125);
  EXPECT_EQ(back.recall_at_20, 0.875);
}

TEST(SmallTypesTest, LossTermsRoundTrip) {
  learn::LossTerms losses{0.125, 2.5, 0.0625, 0.3, 0.125 + 0.25 + 0.03125 + 0.03};
  v1::LossTerms proto;
  LossTermsToProto(losses, &proto);
  const learn::LossTerms back = LossTermsFromProto(proto);
  EXPECT_EQ(back.flat, 0.125);
  EXPECT_EQ(back.var, 2.5);
  EXPECT_EQ(back.keep, 0.0625);
  EXPECT_EQ(back.tri, 0.3);
  EXPECT_EQ(back.total, losses.total);
}

TEST(SmallTypesTest, SearchModeMapsEachValueAndUnspecifiedIsDense) {
  EXPECT_EQ(*SearchModeFromProto(v1::SEARCH_MODE_UNSPECIFIED), query::SearchMode::kDense);
  EXPECT_EQ(*SearchModeFromProto(v1::SEARCH_MODE_DENSE), query::SearchMode::kDense);
  EXPECT_EQ(*SearchModeFromProto(v1::SEARCH_MODE_SEGMENT), query::SearchMode::kSegment);
  EXPECT_EQ(*SearchModeFromProto(v1::SEARCH_MODE_ANCHORS), query::SearchMode::kAnchors);
  EXPECT_EQ(SearchModeFromProto(static_cast<v1::SearchMode>(99)).status().code(),
            absl::StatusCode::kInvalidArgument);
  for (query::SearchMode mode :
       {query::SearchMode::kDense, query::SearchMode::kSegment, query::SearchMode::kAnchors}) {
    EXPECT_EQ(*SearchModeFromProto(SearchModeToProto(mode)), mode);
  }
}

TEST(SmallTypesTest, TerminationMapsEachValue) {
  EXPECT_EQ(TerminationToProto(learn::TrainingTermination::kCompleted),
            v1::TRAINING_TERMINATION_COMPLETED);
  EXPECT_EQ(TerminationToProto(learn::TrainingTermination::kCancelled),
            v1::TRAINING_TERMINATION_CANCELLED);
  EXPECT_EQ(TerminationToProto(learn::TrainingTermination::kNonFinite),
            v1::TRAINING_TERMINATION_NON_FINITE);
}

// ---------------------------------------------------------------- sessions

v1::SessionHeader Header(int dim, int64_t num_frames = 0) {
  v1::SessionHeader header;
  header.set_name("2012-01-08");
  header.set_season("winter");
  header.set_descriptor_dim(dim);
  header.set_num_frames(num_frames);
  return header;
}

void AddFrame(v1::FrameChunk* chunk, double t, double x, double y, double theta,
              const std::vector<float>& descriptor, bool odometry = false) {
  v1::Frame* frame = chunk->add_frames();
  frame->set_timestamp_s(t);
  frame->mutable_pose()->set_x_m(x);
  frame->mutable_pose()->set_y_m(y);
  frame->mutable_pose()->set_theta_rad(theta);
  frame->set_descriptor_f32(Bytes(descriptor));
  if (odometry) {
    frame->mutable_odometry()->set_x_m(x / 10);
    frame->mutable_odometry()->set_y_m(0.0);
    frame->mutable_odometry()->set_theta_rad(theta / 10);
  }
}

TEST(SessionHeaderTest, AcceptsAValidHeader) { EXPECT_TRUE(ValidateSessionHeader(Header(384)).ok()); }

TEST(SessionHeaderTest, RejectsEachBadField) {
  v1::SessionHeader h = Header(384);
  h.set_name("");
  EXPECT_EQ(ValidateSessionHeader(h).code(), absl::StatusCode::kInvalidArgument);
  h.set_name(std::string(257, 'a'));
  EXPECT_EQ(ValidateSessionHeader(h).code(), absl::StatusCode::kInvalidArgument);
  h = Header(0);
  EXPECT_EQ(ValidateSessionHeader(h).code(), absl::StatusCode::kInvalidArgument);
  h = Header(kMaxDescriptorDim + 1);
  EXPECT_EQ(ValidateSessionHeader(h).code(), absl::StatusCode::kInvalidArgument);
  h = Header(384);
  h.set_idempotency_key(std::string(129, 'k'));
  EXPECT_EQ(ValidateSessionHeader(h).code(), absl::StatusCode::kInvalidArgument);
  h = Header(384, -1);
  EXPECT_EQ(ValidateSessionHeader(h).code(), absl::StatusCode::kInvalidArgument);
}

TEST(SessionAssemblerTest, AssemblesChunksIntoASession) {
  absl::StatusOr<SessionAssembler> assembler = SessionAssembler::Create(Header(2, 3));
  ASSERT_TRUE(assembler.ok()) << assembler.status();
  v1::FrameChunk first, second;
  AddFrame(&first, 10.0, 0.0, 0.0, 0.0, {1.0f, 2.0f}, true);
  AddFrame(&first, 10.5, 1.0, 0.5, 0.1, {3.0f, -4.0f}, true);
  AddFrame(&second, 11.25, 2.0, 1.0, 0.2, {0.5f, 0.25f}, true);
  ASSERT_TRUE(assembler->AddChunk(first).ok());
  ASSERT_TRUE(assembler->AddChunk(second).ok());
  EXPECT_EQ(assembler->num_frames(), 3);
  EXPECT_TRUE(assembler->has_odometry());

  const absl::StatusOr<Session> session = assembler->Finish();
  ASSERT_TRUE(session.ok()) << session.status();
  EXPECT_EQ(session->name, "2012-01-08");
  EXPECT_EQ(session->timestamps_s, (std::vector<double>{10.0, 10.5, 11.25}));
  ASSERT_EQ(session->num_frames(), 3);
  EXPECT_EQ(session->poses[1].x_m, 1.0);
  EXPECT_EQ(session->poses[1].y_m, 0.5);
  EXPECT_EQ(session->poses[2].theta_rad, 0.2);
  ASSERT_EQ(session->odometry.size(), 3u);
  EXPECT_EQ(session->odometry[2].x_m, 0.2);
  EXPECT_EQ(session->odometry[2].theta_rad, 0.02);
  ASSERT_EQ(session->descriptor_dim(), 2);
  EXPECT_EQ(session->descriptors(0, 1), 2.0f);
  EXPECT_EQ(session->descriptors(1, 1), -4.0f);
  EXPECT_EQ(session->descriptors(2, 0), 0.5f);
  EXPECT_EQ(assembler->num_frames(), 0);  // left empty
}

TEST(SessionAssemblerTest, SessionWithoutOdometryHasNone) {
  absl::StatusOr<SessionAssembler> assembler = SessionAssembler::Create(Header(1));
  ASSERT_TRUE(assembler.ok());
  v1::FrameChunk chunk;
  AddFrame(&chunk, 0.0, 0, 0, 0, {1.0f});
  AddFrame(&chunk, 1.0, 1, 0, 0, {2.0f});
  ASSERT_TRUE(assembler->AddChunk(chunk).ok());
  const absl::StatusOr<Session> session = assembler->Finish();
  ASSERT_TRUE(session.ok());
  EXPECT_TRUE(session->odometry.empty());
  EXPECT_EQ(session->num_frames(), 2);
}

// Adds a valid first chunk of two frames (t = 1, 2) to a D = 2 assembler.
SessionAssembler StartedAssembler(int64_t num_frames = 0, int64_t max_frames = 0) {
  absl::StatusOr<SessionAssembler> assembler =
      SessionAssembler::Create(Header(2, num_frames), max_frames);
  EXPECT_TRUE(assembler.ok()) << assembler.status();
  v1::FrameChunk chunk;
  AddFrame(&chunk, 1.0, 0, 0, 0, {1, 1});
  AddFrame(&chunk, 2.0, 1, 0, 0, {2, 2});
  EXPECT_TRUE(assembler->AddChunk(chunk).ok());
  return *std::move(assembler);
}

TEST(SessionAssemblerTest, RejectsUnsortedTimestampNamingTheFrameAndKeepsEarlierFrames) {
  SessionAssembler assembler = StartedAssembler();
  v1::FrameChunk chunk;
  AddFrame(&chunk, 3.0, 2, 0, 0, {3, 3});
  AddFrame(&chunk, 2.5, 3, 0, 0, {4, 4});  // frame 3 goes back in time
  const absl::Status status = assembler.AddChunk(chunk);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("frame 3: timestamp_s 2.5"));
  EXPECT_EQ(assembler.num_frames(), 2);  // the whole chunk was refused
  const absl::StatusOr<Session> session = assembler.Finish();
  ASSERT_TRUE(session.ok());
  EXPECT_EQ(session->num_frames(), 2);
  EXPECT_EQ(session->descriptors(1, 0), 2.0f);
}

TEST(SessionAssemblerTest, RejectsDuplicateTimestampAcrossChunks) {
  SessionAssembler assembler = StartedAssembler();
  v1::FrameChunk chunk;
  AddFrame(&chunk, 2.0, 2, 0, 0, {3, 3});  // same as frame 1
  const absl::Status status = assembler.AddChunk(chunk);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("frame 2:"));
}

TEST(SessionAssemblerTest, RejectsNonFiniteDescriptorNamingTheFrame) {
  SessionAssembler assembler = StartedAssembler();
  v1::FrameChunk chunk;
  AddFrame(&chunk, 3.0, 2, 0, 0, {3, 3});
  AddFrame(&chunk, 4.0, 3, 0, 0, {kInf, 4});
  const absl::Status status = assembler.AddChunk(chunk);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("frame 3: descriptor value 0 is not finite"));
  EXPECT_EQ(assembler.num_frames(), 2);
}

TEST(SessionAssemblerTest, RejectsWrongDescriptorLength) {
  SessionAssembler assembler = StartedAssembler();
  v1::FrameChunk chunk;
  AddFrame(&chunk, 3.0, 2, 0, 0, {3, 3, 3});  // D = 3 in a D = 2 session
  const absl::Status status = assembler.AddChunk(chunk);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("frame 2: descriptor has 12 bytes, expected 8"));
}

TEST(SessionAssemblerTest, RejectsNonFiniteOrMissingPoseAndTimestamp) {
  SessionAssembler assembler = StartedAssembler();
  v1::FrameChunk nan_pose;
  AddFrame(&nan_pose, 3.0, std::nan(""), 0, 0, {3, 3});
  EXPECT_THAT(assembler.AddChunk(nan_pose).message(), HasSubstr("frame 2: pose is not finite"));

  v1::FrameChunk no_pose;
  AddFrame(&no_pose, 3.0, 0, 0, 0, {3, 3});
  no_pose.mutable_frames(0)->clear_pose();
  EXPECT_THAT(assembler.AddChunk(no_pose).message(), HasSubstr("frame 2: pose is missing"));

  v1::FrameChunk inf_time;
  AddFrame(&inf_time, std::numeric_limits<double>::infinity(), 0, 0, 0, {3, 3});
  EXPECT_EQ(assembler.AddChunk(inf_time).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(assembler.num_frames(), 2);
}

TEST(SessionAssemblerTest, RejectsOdometryOnSomeFramesOnly) {
  SessionAssembler assembler = StartedAssembler();  // frames 0-1 without odometry
  v1::FrameChunk chunk;
  AddFrame(&chunk, 3.0, 2, 0, 0, {3, 3}, /*odometry=*/true);
  const absl::Status status = assembler.AddChunk(chunk);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(status.message(), HasSubstr("frame 2: odometry present"));

  absl::StatusOr<SessionAssembler> with = SessionAssembler::Create(Header(2));
  ASSERT_TRUE(with.ok());
  v1::FrameChunk mixed;
  AddFrame(&mixed, 1.0, 0, 0, 0, {1, 1}, true);
  AddFrame(&mixed, 2.0, 1, 0, 0, {2, 2}, false);
  EXPECT_THAT(with->AddChunk(mixed).message(), HasSubstr("frame 1: odometry missing"));
  EXPECT_EQ(with->num_frames(), 0);
}

TEST(SessionAssemblerTest, EmptyUploadIsInvalid) {
  absl::StatusOr<SessionAssembler> assembler = SessionAssembler::Create(Header(4));
  ASSERT_TRUE(assembler.ok());
  ASSERT_TRUE(assembler->AddChunk(v1::FrameChunk()).ok());
  const absl::StatusOr<Session> session = assembler->Finish();
  EXPECT_EQ(session.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(session.status().message(), HasSubstr("empty"));
}

TEST(SessionAssemblerTest, FrameCountMustMatchTheHeader) {
  SessionAssembler short_upload = StartedAssembler(/*num_frames=*/3);
  EXPECT_EQ(short_upload.Finish().status().code(), absl::StatusCode::kInvalidArgument);

  SessionAssembler long_upload = StartedAssembler(/*num_frames=*/2);
  v1::FrameChunk chunk;
  AddFrame(&chunk, 3.0, 2, 0, 0, {3, 3});
  EXPECT_EQ(long_upload.AddChunk(chunk).code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(long_upload.Finish().ok());
}

TEST(SessionAssemblerTest, SizeLimitIsResourceExhausted) {
  SessionAssembler assembler = StartedAssembler(/*num_frames=*/0, /*max_frames=*/3);
  v1::FrameChunk chunk;
  AddFrame(&chunk, 3.0, 2, 0, 0, {3, 3});
  AddFrame(&chunk, 4.0, 3, 0, 0, {4, 4});
  EXPECT_EQ(assembler.AddChunk(chunk).code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(assembler.num_frames(), 2);

  EXPECT_EQ(SessionAssembler::Create(Header(2, 10), 5).status().code(),
            absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(SessionAssembler::Create(Header(0)).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// ---------------------------------------------------------------- training

TEST(TrainingSetupTest, UnsetFieldsTakeTheCoreDefaults) {
  const absl::StatusOr<TrainingSetup> setup = TrainingSetupFromProto(v1::TrainingParameters(), 384);
  ASSERT_TRUE(setup.ok()) << setup.status();
  const learn::AdapterConfig adapter_defaults;
  const learn::TrainerOptions trainer_defaults;
  EXPECT_EQ(setup->adapter.descriptor_dim, 384);
  EXPECT_EQ(setup->adapter.hidden_dim, adapter_defaults.hidden_dim);
  EXPECT_EQ(setup->adapter.residual_scale, adapter_defaults.residual_scale);
  EXPECT_EQ(setup->adapter.last_layer_init_scale, adapter_defaults.last_layer_init_scale);
  EXPECT_EQ(setup->trainer.epochs, trainer_defaults.epochs);
  EXPECT_EQ(setup->trainer.learning_rate, trainer_defaults.learning_rate);
  EXPECT_EQ(setup->trainer.optimizer, learn::Optimizer::kAdam);
  EXPECT_EQ(setup->trainer.batch_frames, trainer_defaults.batch_frames);
  EXPECT_EQ(setup->trainer.seed, trainer_defaults.seed);
  EXPECT_EQ(setup->trainer.losses.flat_weight, trainer_defaults.losses.flat_weight);
  EXPECT_EQ(setup->trainer.losses.negative_radius_m, trainer_defaults.losses.negative_radius_m);
  EXPECT_EQ(setup->anchor_spacing_m, 100.0);
}

v1::TrainingParameters CustomParameters() {
  v1::TrainingParameters p;
  p.mutable_adapter()->set_hidden_dim(64);
  p.mutable_adapter()->set_residual_scale(0.2);
  p.mutable_adapter()->set_last_layer_init_scale(0.0);
  p.set_epochs(30);
  p.set_learning_rate(3e-4);
  p.set_optimizer(v1::OPTIMIZER_ADAMW);
  p.set_weight_decay(0.05);
  p.set_batch_frames(256);
  p.set_seed(7);
  p.set_anchor_spacing_m(50.0);
  p.mutable_losses()->set_flat_weight(2.0);
  p.mutable_losses()->set_triplet_weight(0.0);
  p.mutable_losses()->set_positive_radius_m(5.0);
  p.mutable_losses()->set_negative_radius_m(40.0);
  p.mutable_losses()->set_triplets_per_batch(0);
  return p;
}

TEST(TrainingSetupTest, AppliesEveryGivenField) {
  const absl::StatusOr<TrainingSetup> setup = TrainingSetupFromProto(CustomParameters(), 16);
  ASSERT_TRUE(setup.ok()) << setup.status();
  EXPECT_EQ(setup->adapter.descriptor_dim, 16);
  EXPECT_EQ(setup->adapter.hidden_dim, 64);
  EXPECT_EQ(setup->adapter.residual_scale, 0.2);
  EXPECT_EQ(setup->adapter.last_layer_init_scale, 0.0);
  EXPECT_EQ(setup->trainer.epochs, 30);
  EXPECT_EQ(setup->trainer.learning_rate, 3e-4);
  EXPECT_EQ(setup->trainer.optimizer, learn::Optimizer::kAdamW);
  EXPECT_EQ(setup->trainer.weight_decay, 0.05);
  EXPECT_EQ(setup->trainer.batch_frames, 256);
  EXPECT_EQ(setup->trainer.seed, 7u);
  EXPECT_EQ(setup->trainer.losses.flat_weight, 2.0);
  EXPECT_EQ(setup->trainer.losses.triplet_weight, 0.0);
  EXPECT_EQ(setup->trainer.losses.positive_radius_m, 5.0);
  EXPECT_EQ(setup->trainer.losses.negative_radius_m, 40.0);
  EXPECT_EQ(setup->trainer.losses.triplets_per_batch, 0);
  EXPECT_EQ(setup->anchor_spacing_m, 50.0);
}

TEST(TrainingSetupTest, RoundTripsThroughTheFullySetProto) {
  const absl::StatusOr<TrainingSetup> setup = TrainingSetupFromProto(CustomParameters(), 16);
  ASSERT_TRUE(setup.ok());
  v1::TrainingParameters proto;
  TrainingSetupToProto(*setup, &proto);
  EXPECT_TRUE(proto.has_adam_beta1());  // every field is reported
  EXPECT_EQ(proto.adapter().descriptor_dim(), 16);
  EXPECT_EQ(proto.losses().keep_pairs_per_batch(), learn::LossOptions().keep_pairs_per_batch);
  const absl::StatusOr<TrainingSetup> back = TrainingSetupFromProto(proto, 16);
  ASSERT_TRUE(back.ok());
  v1::TrainingParameters again;
  TrainingSetupToProto(*back, &again);
  EXPECT_EQ(again.SerializeAsString(), proto.SerializeAsString());
}

TEST(TrainingSetupTest, RejectsEachInvalidField) {
  const auto code_with = [](auto mutate, int dim = 16) {
    v1::TrainingParameters p;
    mutate(&p);
    return TrainingSetupFromProto(p, dim).status().code();
  };
  constexpr auto kInvalid = absl::StatusCode::kInvalidArgument;
  EXPECT_EQ(code_with([](v1::TrainingParameters*) {}, 0), kInvalid);
  EXPECT_EQ(code_with([](v1::TrainingParameters* p) { p->mutable_adapter()->set_hidden_dim(0); }),
            kInvalid);
  EXPECT_EQ(code_with([](v1::TrainingParameters* p) {
              p->mutable_adapter()->set_residual_scale(std::nan(""));
            }),
            kInvalid);
  EXPECT_EQ(code_with([](v1::TrainingParameters* p) { p->set_epochs(-1); }), kInvalid);
  EXPECT_EQ(code_with([](v1::TrainingParameters* p) { p->set_learning_rate(0.0); }), kInvalid);
  EXPECT_EQ(code_with([](v1::TrainingParameters* p) { p->set_adam_beta1(1.0); }), kInvalid);
  EXPECT_EQ(code_with([](v1::TrainingParameters* p) { p->set_batch_frames(0); }), kInvalid);
  EXPECT_EQ(code_with([](v1::TrainingParameters* p) {
              p->set_optimizer(static_cast<v1::Optimizer>(17));
            }),
            kInvalid);
  EXPECT_EQ(code_with([](v1::TrainingParameters* p) {
              p->mutable_losses()->set_negative_radius_m(5.0);  // below d_pos = 10
            }),
            kInvalid);
  EXPECT_EQ(code_with([](v1::TrainingParameters* p) { p->mutable_losses()->set_var_weight(-1); }),
            kInvalid);
  EXPECT_EQ(code_with([](v1::TrainingParameters* p) { p->set_anchor_spacing_m(0.0); }), kInvalid);
  EXPECT_EQ(code_with([](v1::TrainingParameters* p) {
              p->set_anchor_spacing_m(std::numeric_limits<double>::infinity());
            }),
            kInvalid);
}

TEST(TrainingSetupTest, ErrorNamesTheField) {
  v1::TrainingParameters p;
  p.set_learning_rate(-0.5);
  EXPECT_THAT(TrainingSetupFromProto(p, 8).status().message(), HasSubstr("learning_rate"));
}

TEST(TrainingMetricsTest, CopiesTheSummary) {
  learn::TrainingSummary summary;
  summary.termination = learn::TrainingTermination::kCancelled;
  summary.epochs_run = 12;
  summary.initial_losses = {1.0, 2.0, 3.0, 4.0, 10.0};
  summary.final_losses = {0.5, 1.0, 1.5, 2.0, 5.0};
  summary.num_frames = 4321;
  summary.wall_s = 8.5;
  summary.gflops_per_s = 55.25;
  v1::TrainingMetrics proto;
  TrainingSummaryToProto(summary, &proto);
  EXPECT_EQ(proto.termination(), v1::TRAINING_TERMINATION_CANCELLED);
  EXPECT_EQ(proto.epochs_run(), 12);
  EXPECT_EQ(proto.initial_losses().total(), 10.0);
  EXPECT_EQ(proto.final_losses().keep(), 1.5);
  EXPECT_EQ(proto.num_frames(), 4321);
  EXPECT_EQ(proto.wall_s(), 8.5);
  EXPECT_EQ(proto.gflops_per_s(), 55.25);
}

TEST(JobProgressTest, EpochStatsGiveLossesAndLinearEta) {
  learn::EpochStats stats;
  stats.epoch = 5;
  stats.epochs = 20;
  stats.elapsed_s = 10.0;
  stats.losses = {0.25, 0.5, 0.125, 0.0625, 0.3};
  v1::JobProgress progress;
  progress.set_job_id(77);
  progress.set_state(v1::JOB_STATE_RUNNING);
  EpochStatsToProgress(stats, &progress);
  EXPECT_EQ(progress.job_id(), 77);  // untouched
  EXPECT_EQ(progress.state(), v1::JOB_STATE_RUNNING);
  EXPECT_EQ(progress.epoch(), 5);
  EXPECT_EQ(progress.epochs(), 20);
  EXPECT_EQ(progress.elapsed_s(), 10.0);
  EXPECT_DOUBLE_EQ(progress.eta_s(), 30.0);  // 2 s per epoch × 15 epochs left
  EXPECT_EQ(progress.losses().flat(), 0.25);
  EXPECT_EQ(progress.losses().total(), 0.3);

  stats.epoch = 20;
  EpochStatsToProgress(stats, &progress);
  EXPECT_EQ(progress.eta_s(), 0.0);
  stats.epoch = 0;
  EpochStatsToProgress(stats, &progress);
  EXPECT_EQ(progress.eta_s(), -1.0);
}

// ---------------------------------------------------------------- maps

TEST(MapBuildSetupTest, DefaultsAndOverrides) {
  v1::BuildMapRequest request;
  const absl::StatusOr<MapBuildSetup> defaults = MapBuildSetupFromProto(request);
  ASSERT_TRUE(defaults.ok());
  EXPECT_EQ(defaults->anchor_spacing_m, 100.0);
  EXPECT_EQ(defaults->polyline_tolerance_m, 0.25);
  request.set_anchor_spacing_m(25.0);
  request.set_polyline_tolerance_m(0.0);
  const absl::StatusOr<MapBuildSetup> custom = MapBuildSetupFromProto(request);
  ASSERT_TRUE(custom.ok());
  EXPECT_EQ(custom->anchor_spacing_m, 25.0);
  EXPECT_EQ(custom->polyline_tolerance_m, 0.0);
}

TEST(MapBuildSetupTest, RejectsBadSpacingAndTolerance) {
  v1::BuildMapRequest request;
  request.set_anchor_spacing_m(-10.0);
  EXPECT_EQ(MapBuildSetupFromProto(request).status().code(), absl::StatusCode::kInvalidArgument);
  request.set_anchor_spacing_m(std::nan(""));
  EXPECT_EQ(MapBuildSetupFromProto(request).status().code(), absl::StatusCode::kInvalidArgument);
  request.set_anchor_spacing_m(100.0);
  request.set_polyline_tolerance_m(-0.1);
  EXPECT_EQ(MapBuildSetupFromProto(request).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(MapBuildSetupTest, FittedAnchorsByDefaultAndTheMetricWhenAsked) {
  v1::BuildMapRequest request;
  absl::StatusOr<MapBuildSetup> setup = MapBuildSetupFromProto(request);
  ASSERT_TRUE(setup.ok());
  EXPECT_TRUE(setup->fitted_anchors);
  EXPECT_FALSE(setup->metric.has_value());  // chosen from the session's descriptors
  request.mutable_anchors()->set_values(v1::ANCHOR_VALUES_SAMPLED);
  request.set_metric(v1::METRIC_L2);
  setup = MapBuildSetupFromProto(request);
  ASSERT_TRUE(setup.ok());
  EXPECT_FALSE(setup->fitted_anchors);
  EXPECT_EQ(setup->metric, map::Metric::kL2);
  request.set_metric(v1::METRIC_COSINE);
  EXPECT_EQ(MapBuildSetupFromProto(request)->metric, map::Metric::kCosine);

  v1::BuildMapRequest contradiction = request;
  contradiction.mutable_anchors()->set_fitted_anchors(true);
  absl::Status status = MapBuildSetupFromProto(contradiction).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("fitted_anchors"), std::string::npos) << status;
  v1::BuildMapRequest unknown_metric = request;
  unknown_metric.set_metric(static_cast<v1::Metric>(7));
  status = MapBuildSetupFromProto(unknown_metric).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("metric"), std::string::npos) << status;
  v1::BuildMapRequest unknown_values = request;
  unknown_values.mutable_anchors()->set_values(static_cast<v1::AnchorValues>(9));
  status = MapBuildSetupFromProto(unknown_values).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("anchors.values"), std::string::npos) << status;
}

// ---------------------------------------------------------------- queries

v1::QueryPlaceRequest Request(int k, const std::vector<float>& values) {
  v1::QueryPlaceRequest request;
  request.set_map_id(3);
  request.set_k(k);
  request.set_descriptors_f32(Bytes(values));
  return request;
}

TEST(PlaceQueryTest, DecodesABatch) {
  v1::QueryPlaceRequest request = Request(5, {1, 2, 3, 4, 5, 6});
  request.set_mode(v1::SEARCH_MODE_SEGMENT);
  const absl::StatusOr<PlaceQuery> query = PlaceQueryFromProto(request, 3, 16);
  ASSERT_TRUE(query.ok()) << query.status();
  EXPECT_EQ(query->mode, query::SearchMode::kSegment);
  EXPECT_EQ(query->k, 5);
  ASSERT_EQ(query->descriptors.rows(), 2);
  EXPECT_EQ(query->descriptors(1, 2), 6.0f);
}

TEST(PlaceQueryTest, RejectsEachInvalidInput) {
  constexpr auto kInvalid = absl::StatusCode::kInvalidArgument;
  EXPECT_EQ(PlaceQueryFromProto(Request(0, {1, 2}), 2, 16).status().code(), kInvalid);
  EXPECT_EQ(PlaceQueryFromProto(Request(kMaxQueryK + 1, {1, 2}), 2, 16).status().code(), kInvalid);
  EXPECT_EQ(PlaceQueryFromProto(Request(1, {}), 2, 16).status().code(), kInvalid);
  EXPECT_EQ(PlaceQueryFromProto(Request(1, {1, 2, 3}), 2, 16).status().code(), kInvalid);
  const absl::StatusOr<PlaceQuery> nan = PlaceQueryFromProto(Request(1, {1, 2, kNaN, 4}), 2, 16);
  EXPECT_EQ(nan.status().code(), kInvalid);
  EXPECT_THAT(nan.status().message(), HasSubstr("query 1: value 0 is not finite"));
  v1::QueryPlaceRequest bad_mode = Request(1, {1, 2});
  bad_mode.set_mode(static_cast<v1::SearchMode>(9));
  EXPECT_EQ(PlaceQueryFromProto(bad_mode, 2, 16).status().code(), kInvalid);
}

TEST(PlaceQueryTest, OversizeBatchIsResourceExhausted) {
  EXPECT_EQ(PlaceQueryFromProto(Request(1, {1, 2, 3, 4, 5, 6}), 2, 2).status().code(),
            absl::StatusCode::kResourceExhausted);
  EXPECT_TRUE(PlaceQueryFromProto(Request(1, {1, 2, 3, 4}), 2, 2).ok());
  EXPECT_TRUE(PlaceQueryFromProto(Request(1, {1, 2, 3, 4, 5, 6}), 2, 0).ok());  // no cap
}

TEST(PlaceQueryTest, PlacesKeepTheirOrderAndTag) {
  query::Place a;
  a.arc_length_m = 10.0;
  a.distance_sq = 0.5f;
  query::Place b;
  b.arc_length_m = 250.0;
  b.segment = 2;
  b.distance_sq = 0.75f;
  v1::QueryPlaceResponse response;
  PlacesToProto({{a, b}, {b}}, 123456789012345ull, &response);
  EXPECT_EQ(response.request_tag(), 123456789012345ull);
  ASSERT_EQ(response.results_size(), 2);
  ASSERT_EQ(response.results(0).places_size(), 2);
  EXPECT_EQ(response.results(0).places(0).arc_length_m(), 10.0);
  EXPECT_EQ(response.results(0).places(1).segment(), 2);
  ASSERT_EQ(response.results(1).places_size(), 1);
  EXPECT_EQ(response.results(1).places(0).distance_sq(), 0.75f);
}

// ---------------------------------------------------------------- evaluation

TEST(EvaluationOptionsTest, DefaultsAndValidation) {
  v1::EvaluateMapRequest request;
  const absl::StatusOr<query::EvaluationOptions> defaults = EvaluationOptionsFromProto(request);
  ASSERT_TRUE(defaults.ok());
  EXPECT_EQ(defaults->tau_m, 25.0);
  EXPECT_EQ(defaults->k_max, 20);
  request.set_tau_m(10.0);
  request.set_k_max(5);
  const absl::StatusOr<query::EvaluationOptions> custom = EvaluationOptionsFromProto(request);
  ASSERT_TRUE(custom.ok());
  EXPECT_EQ(custom->tau_m, 10.0);
  EXPECT_EQ(custom->k_max, 5);
  request.set_tau_m(-1.0);
  EXPECT_EQ(EvaluationOptionsFromProto(request).status().code(),
            absl::StatusCode::kInvalidArgument);
  request.set_tau_m(25.0);
  request.set_k_max(0);
  EXPECT_EQ(EvaluationOptionsFromProto(request).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(EvaluationOptionsTest, SummaryFillsMeansWinRateAndDelta) {
  // Two pairs: adapted MRR 0.8 and 0.4, baseline 0.5 and 0.5.
  query::PairResult p1{"db", "q1", {}, {}};
  p1.baseline.num_queries = 10;
  p1.baseline.mrr = 0.5;
  p1.adapted.num_queries = 10;
  p1.adapted.mrr = 0.8;
  query::PairResult p2 = p1;
  p2.query_session = "q2";
  p2.adapted.mrr = 0.4;
  const absl::StatusOr<query::PairSummary> summary = query::SummarizePairs({p1, p2});
  ASSERT_TRUE(summary.ok());
  v1::EvaluateMapResponse response;
  PairSummaryToProto(*summary, &response);
  EXPECT_DOUBLE_EQ(response.mean_flatvpr().mrr(), 0.6);
  EXPECT_DOUBLE_EQ(response.mean_baseline().mrr(), 0.5);
  EXPECT_EQ(response.mean_flatvpr().num_queries(), 20);
  EXPECT_DOUBLE_EQ(response.win_rate(), 0.5);
  EXPECT_EQ(response.delta_mrr(), summary->delta_mrr);  // copied as is
  EXPECT_NEAR(response.delta_mrr(), 0.1, 1e-12);       // 0.6 - 0.5 in double
}

}  // namespace
}  // namespace flatvpr::server
