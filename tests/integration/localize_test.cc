// Localize (LocalizationService) and GetSessionFrames against the real
// server: the stream's answers equal the core filter run locally on the
// exported map, malformed messages end only their own stream, many streams
// run at once, snapshots, the CLI replay.
#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>

#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>
#include <thread>

#include "core/learn/adapter_codec.h"
#include "core/map/map_codec.h"
#include "core/mcl/monte_carlo_localizer.h"
#include "core/mcl/route_grid_filter.h"
#include "core/mcl/route_observation_model.h"
#include "server/stored_json.h"
#include "tests/integration/service_fixture.h"

namespace flatvpr::integration {
namespace {

constexpr int kReplayFrames = 120;

class LocalizeTest : public ServiceTest {
 protected:
  void SetUp() override {
    ServiceTest::SetUp();
    if (HasFatalFailure()) return;
    StartServer();
    if (HasFatalFailure()) return;
    session_ids_ = UploadWorld();
    ASSERT_EQ(static_cast<int>(session_ids_.size()), kSessions);
    map_id_ = BuildMapWithTraining(session_ids_[0]);
    ASSERT_GT(map_id_, 0);
  }

  v1::LocalizeStart Start(v1::LocalizationMode mode, uint64_t seed) const {
    v1::LocalizeStart start;
    start.set_map_id(map_id_);
    start.set_mode(mode);
    start.set_seed(seed);
    start.mutable_global()->set_heading_rad(world_[1].poses[0].theta_rad);
    return start;
  }

  // Replays the first kReplayFrames frames of world_[1] (odometry, then
  // descriptor) through `stream`; returns every answer.
  std::vector<v1::LocalizeResponse> Replay(client::LocalizeStream& stream) const {
    std::vector<v1::LocalizeResponse> answers;
    const Session& query = world_[1];
    for (int i = 0; i < kReplayFrames; ++i) {
      if (i > 0) {
        absl::StatusOr<v1::LocalizeResponse> moved = stream.Odometry(query.odometry[i], 2 * i);
        EXPECT_TRUE(moved.ok()) << moved.status();
        if (!moved.ok()) return answers;
        answers.push_back(*moved);
      }
      absl::StatusOr<v1::LocalizeResponse> seen =
          stream.Observe(query.descriptors.row(i).transpose(), 2 * i + 1);
      EXPECT_TRUE(seen.ok()) << seen.status();
      if (!seen.ok()) return answers;
      answers.push_back(*seen);
    }
    return answers;
  }

  std::vector<v1::LocalizeResponse> OpenAndReplay(v1::LocalizationMode mode, uint64_t seed) {
    absl::StatusOr<std::unique_ptr<client::LocalizeStream>> stream =
        client_->OpenLocalizeStream(Start(mode, seed));
    EXPECT_TRUE(stream.ok()) << stream.status();
    if (!stream.ok()) return {};
    std::vector<v1::LocalizeResponse> answers = Replay(**stream);
    EXPECT_TRUE((*stream)->Finish().ok());
    return answers;
  }

  // The map as stored (its anchors, polyline and adapter) and the
  // calibration its build measured.
  struct ExportedMap {
    learn::DecodedAdapter adapter;
    std::shared_ptr<const mcl::RouteObservationModel> model;
    v1::LocalizationCalibration calibration;
  };
  void Export(ExportedMap* out) {
    absl::StatusOr<std::string> file = client_->ExportMap(map_id_);
    ASSERT_TRUE(file.ok()) << file.status();
    absl::StatusOr<map::MapFileContents> contents = map::DecodeMapFile(*file);
    ASSERT_TRUE(contents.ok()) << contents.status();
    absl::StatusOr<learn::DecodedAdapter> adapter =
        learn::DecodeAdapter(contents->adapter_bytes, contents->sparse_map.descriptor_dim());
    ASSERT_TRUE(adapter.ok()) << adapter.status();
    out->adapter = *std::move(adapter);
    absl::StatusOr<mcl::RouteObservationModel> model =
        mcl::RouteObservationModel::Create(contents->sparse_map);
    ASSERT_TRUE(model.ok()) << model.status();
    out->model = std::make_shared<const mcl::RouteObservationModel>(*std::move(model));
    v1::MapParameters parameters;
    ASSERT_TRUE(server::FromStoredJson(contents->build_parameters_json, &parameters));
    out->calibration = parameters.localization();
  }

  std::vector<int64_t> session_ids_;
  int64_t map_id_ = 0;
};

// The message a test sends to end a stream.
v1::LocalizeRequest DescriptorRequest(const std::vector<float>& values) {
  v1::LocalizeRequest request;
  request.set_descriptor_f32(reinterpret_cast<const char*>(values.data()),
                             sizeof(float) * values.size());
  return request;
}

TEST_F(LocalizeTest, StreamAnswersEqualTheCoreFilterOnTheExportedMap) {
  ExportedMap exported;
  ASSERT_NO_FATAL_FAILURE(Export(&exported));
  const learn::DecodedAdapter* adapter = &exported.adapter;
  const std::shared_ptr<const mcl::RouteObservationModel>& shared = exported.model;
  const v1::LocalizationCalibration& calibration = exported.calibration;
  // Measured at build: the adapted source frames against the map.
  EXPECT_GT(calibration.num_frames(), 100);
  EXPECT_GT(calibration.sigma_obs(), 0.0);
  EXPECT_GT(calibration.dof(), 1.0);
  EXPECT_GE(calibration.corridor_sigma_m(), 2.0);
  EXPECT_GE(calibration.corridor_outlier_fraction(), 0.0);
  EXPECT_LT(calibration.corridor_outlier_fraction(), 1.0);
  EXPECT_GT(calibration.turn_sigma_rad(), 0.0);
  EXPECT_GT(calibration.correlation_length_m(), 0.0);
  EXPECT_GT(calibration.residual_ratio_near(), 0.0);
  EXPECT_LT(calibration.residual_ratio_near(), 1.0);

  for (const auto& [mode, core_mode] :
       {std::pair{v1::LOCALIZATION_MODE_CLASSICAL, mcl::MclMode::kClassical},
        std::pair{v1::LOCALIZATION_MODE_DIFFUSION, mcl::MclMode::kDiffusion}}) {
    SCOPED_TRACE(mcl::MclMode::kClassical == core_mode ? "classical" : "diffusion");
    absl::StatusOr<std::unique_ptr<client::LocalizeStream>> stream =
        client_->OpenLocalizeStream(Start(mode, 5));
    ASSERT_TRUE(stream.ok()) << stream.status();
    const v1::LocalizeResponse& started = (*stream)->start_response();
    EXPECT_EQ(started.kind(), v1::LOCALIZE_UPDATE_KIND_START);
    EXPECT_EQ(started.step(), 0);
    EXPECT_EQ(started.num_particles(), 2000);
    EXPECT_NEAR(started.effective_sample_size(), 2000.0, 1e-6);
    EXPECT_FALSE(started.converged());
    const std::vector<v1::LocalizeResponse> answers = Replay(**stream);
    ASSERT_EQ(static_cast<int>(answers.size()), 2 * kReplayFrames - 1);
    EXPECT_TRUE((*stream)->Finish().ok());

    // The service's defaults with the calibration the build stored.
    mcl::MclOptions options;
    options.mode = core_mode;
    options.seed = 5;
    options.likelihood.sigma_obs = calibration.sigma_obs();
    options.likelihood.dof = calibration.dof();
    options.likelihood.corridor_sigma_m = calibration.corridor_sigma_m();
    options.likelihood.corridor_outlier_fraction = calibration.corridor_outlier_fraction();
    options.likelihood.correlation_length_m = calibration.correlation_length_m();
    options.residual_ratio_near = calibration.residual_ratio_near();
    absl::StatusOr<mcl::MonteCarloLocalizer> local = mcl::MonteCarloLocalizer::Create(shared, options);
    ASSERT_TRUE(local.ok()) << local.status();
    local->InitializeGlobal(world_[1].poses[0].theta_rad);
    const Session& query = world_[1];
    size_t k = 0;
    for (int i = 0; i < kReplayFrames; ++i) {
      struct Expected {
        absl::StatusOr<mcl::MclUpdateStats> update;
        uint64_t tag;
        v1::LocalizeUpdateKind kind;
      };
      std::vector<Expected> updates;
      if (i > 0) {
        updates.push_back({local->Predict(query.odometry[i]), static_cast<uint64_t>(2 * i),
                           v1::LOCALIZE_UPDATE_KIND_ODOMETRY});
      }
      const DescriptorMatrix raw = query.descriptors.middleRows(i, 1);
      const DescriptorMatrix adapted = adapter->adapter.Forward(raw);
      updates.push_back({local->Correct(adapted.row(0).transpose()),
                         static_cast<uint64_t>(2 * i + 1), v1::LOCALIZE_UPDATE_KIND_OBSERVATION});
      for (const Expected& expected : updates) {
        const absl::StatusOr<mcl::MclUpdateStats>& update = expected.update;
        ASSERT_TRUE(update.ok()) << update.status();
        const v1::LocalizeResponse& answer = answers[k++];
        EXPECT_EQ(answer.step(), static_cast<int64_t>(k));
        EXPECT_EQ(answer.request_tag(), expected.tag);
        EXPECT_EQ(answer.kind(), expected.kind);
        // Bit-identical: the server runs the same filter on the same map.
        EXPECT_EQ(answer.estimate().x_m(), update->estimate.pose.x_m) << "answer " << k;
        EXPECT_EQ(answer.estimate().y_m(), update->estimate.pose.y_m) << "answer " << k;
        EXPECT_EQ(answer.estimate().theta_rad(), update->estimate.pose.theta_rad);
        EXPECT_EQ(answer.effective_sample_size(), update->effective_sample_size);
        EXPECT_EQ(answer.num_particles(), update->num_particles);
        EXPECT_EQ(answer.resampled(), update->resampled);
        EXPECT_EQ(answer.converged(), update->estimate.converged);
        EXPECT_EQ(answer.num_modes(), update->estimate.num_modes);
        EXPECT_EQ(answer.residual_ratio(), update->estimate.mean_residual_ratio);
        EXPECT_EQ(answer.state() == v1::LOCALIZATION_STATE_LOCALIZED, update->estimate.converged);
        ASSERT_EQ(answer.covariance_size(), 9);
        for (int c = 0; c < 9; ++c) {
          EXPECT_EQ(answer.covariance(c), update->estimate.covariance(c / 3, c % 3));
        }
        EXPECT_DOUBLE_EQ(answer.position_std_m(),
                         std::sqrt(update->estimate.covariance(0, 0) + update->estimate.covariance(1, 1)));
        const mcl::RouteProjection projection = shared->Project(
            Eigen::Vector2d(update->estimate.pose.x_m, update->estimate.pose.y_m));
        EXPECT_EQ(answer.arc_length_m(), projection.arc_length_m);
        EXPECT_EQ(answer.distance_to_route_m(), projection.distance_m);
        EXPECT_EQ(answer.particles_size(), 0);  // no snapshots asked for
      }
    }
  }
}

TEST_F(LocalizeTest, ACalibrationOnAnotherTraversalIsStoredAndUsed) {
  // The same session and adapter, calibrated on session 2 (another
  // traversal, as a localizing robot is) instead of its own frames.
  absl::StatusOr<v1::MapInfo> own = client_->GetMap(map_id_);
  ASSERT_TRUE(own.ok()) << own.status();
  v1::BuildMapRequest request;
  request.set_session_id(session_ids_[0]);
  request.set_adapter_id(own->adapter_id());
  request.set_anchor_spacing_m(kAnchorSpacingM);
  request.add_calibration_session_ids(session_ids_[2]);
  absl::StatusOr<v1::BuildMapResponse> started = client_->BuildMap(request);
  ASSERT_TRUE(started.ok()) << started.status();
  absl::StatusOr<v1::JobProgress> done = client_->WatchJob(started->job_id());
  ASSERT_TRUE(done.ok()) << done.status();
  ASSERT_EQ(done->state(), v1::JOB_STATE_SUCCEEDED) << done->message();
  absl::StatusOr<v1::MapInfo> other = client_->GetMap(done->result_id());
  ASSERT_TRUE(other.ok()) << other.status();
  const v1::LocalizationCalibration& in_session = own->parameters().localization();
  const v1::LocalizationCalibration& across = other->parameters().localization();
  ASSERT_EQ(in_session.session_ids_size(), 1);
  EXPECT_EQ(in_session.session_ids(0), session_ids_[0]);
  ASSERT_EQ(across.session_ids_size(), 1);
  EXPECT_EQ(across.session_ids(0), session_ids_[2]);
  // The adapter was trained on the map's own session: its own calibration
  // includes training frames, and says so; another traversal's does not.
  EXPECT_TRUE(in_session.includes_adapter_training_frames());
  EXPECT_FALSE(across.includes_adapter_training_frames());
  // Another season's frames sit farther from the map than its own.
  EXPECT_GT(across.residual_sq_near(), in_session.residual_sq_near());
  EXPECT_GT(across.residual_ratio_near(), in_session.residual_ratio_near());
  // The anchors are the same map: only the calibration differs.
  EXPECT_EQ(other->parameters().anchor_spacing_m(), own->parameters().anchor_spacing_m());

  // Localize uses the stored calibration: a stream on that map answers.
  v1::LocalizeStart start;
  start.set_map_id(done->result_id());
  start.set_mode(v1::LOCALIZATION_MODE_ROUTE_GRID);
  absl::StatusOr<std::unique_ptr<client::LocalizeStream>> stream =
      client_->OpenLocalizeStream(start);
  ASSERT_TRUE(stream.ok()) << stream.status();
  EXPECT_FALSE(Replay(**stream).empty());
  EXPECT_TRUE((*stream)->Finish().ok());

  // The map's own session, an unknown session: refused, naming it.
  request.set_calibration_session_ids(0, session_ids_[0]);
  absl::StatusOr<v1::BuildMapResponse> own_session = client_->BuildMap(request);
  EXPECT_EQ(own_session.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(own_session.status().message().find("calibration_session_ids"), std::string::npos)
      << own_session.status();
  request.set_calibration_session_ids(0, 9999);
  EXPECT_EQ(client_->BuildMap(request).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(LocalizeTest, RouteGridStreamEqualsTheCoreFilterOnTheExportedMap) {
  ExportedMap exported;
  ASSERT_NO_FATAL_FAILURE(Export(&exported));
  const learn::DecodedAdapter* adapter = &exported.adapter;
  const std::shared_ptr<const mcl::RouteObservationModel>& shared = exported.model;
  const v1::LocalizationCalibration& calibration = exported.calibration;
  mcl::RouteGridOptions options;
  options.likelihood.sigma_obs = calibration.sigma_obs();
  options.likelihood.dof = calibration.dof();
  options.likelihood.corridor_sigma_m = calibration.corridor_sigma_m();
  options.likelihood.corridor_outlier_fraction = calibration.corridor_outlier_fraction();
  options.likelihood.turn_sigma_rad = calibration.turn_sigma_rad();
  options.likelihood.turn_outlier_fraction = calibration.turn_outlier_fraction();
  options.likelihood.correlation_length_m = calibration.correlation_length_m();
  options.residual_ratio_near = calibration.residual_ratio_near();
  absl::StatusOr<mcl::RouteGridFilter> local = mcl::RouteGridFilter::Create(shared, options);
  ASSERT_TRUE(local.ok()) << local.status();

  const std::vector<v1::LocalizeResponse> answers =
      OpenAndReplay(v1::LOCALIZATION_MODE_ROUTE_GRID, 1);
  ASSERT_EQ(static_cast<int>(answers.size()), 2 * kReplayFrames - 1);
  const Session& query = world_[1];
  size_t k = 0;
  for (int i = 0; i < kReplayFrames; ++i) {
    std::vector<absl::StatusOr<mcl::RouteGridUpdateStats>> updates;
    if (i > 0) updates.push_back(local->Predict(query.odometry[i]));
    const DescriptorMatrix raw = query.descriptors.middleRows(i, 1);
    const DescriptorMatrix adapted = adapter->adapter.Forward(raw);
    updates.push_back(local->Correct(adapted.row(0).transpose()));
    for (const absl::StatusOr<mcl::RouteGridUpdateStats>& update : updates) {
      ASSERT_TRUE(update.ok()) << update.status();
      const v1::LocalizeResponse& answer = answers[k++];
      EXPECT_EQ(answer.estimate().x_m(), update->estimate.pose.x_m) << "answer " << k;
      EXPECT_EQ(answer.estimate().y_m(), update->estimate.pose.y_m) << "answer " << k;
      EXPECT_EQ(answer.converged(), update->estimate.converged);
      EXPECT_EQ(answer.num_modes(), update->estimate.num_modes);
      EXPECT_EQ(answer.num_particles(), 2 * local->num_cells());
      EXPECT_FALSE(answer.resampled());
    }
  }
}

TEST_F(LocalizeTest, MalformedMessagesEndOnlyTheirOwnStream) {
  // A healthy stream that must keep working while the others fail.
  absl::StatusOr<std::unique_ptr<client::LocalizeStream>> healthy =
      client_->OpenLocalizeStream(Start(v1::LOCALIZATION_MODE_DIFFUSION, 1));
  ASSERT_TRUE(healthy.ok()) << healthy.status();
  const Session& query = world_[1];
  ASSERT_TRUE((*healthy)->Observe(query.descriptors.row(0).transpose()).ok());

  const auto expect_stream_ends = [&](const v1::LocalizeRequest& bad, absl::StatusCode code,
                                      const std::string& words) {
    SCOPED_TRACE(bad.ShortDebugString().substr(0, 120));
    absl::StatusOr<std::unique_ptr<client::LocalizeStream>> stream =
        client_->OpenLocalizeStream(Start(v1::LOCALIZATION_MODE_DIFFUSION, 2));
    ASSERT_TRUE(stream.ok()) << stream.status();
    absl::StatusOr<v1::LocalizeResponse> answer = (*stream)->Send(bad);
    ASSERT_FALSE(answer.ok());
    EXPECT_EQ(answer.status().code(), code) << answer.status();
    EXPECT_NE(answer.status().message().find(words), std::string::npos) << answer.status();
    // The stream is over: later messages get the same status.
    absl::StatusOr<v1::LocalizeResponse> later = (*stream)->Observe(query.descriptors.row(1).transpose());
    EXPECT_EQ(later.status().code(), code);
    // … and the healthy one still answers.
    absl::StatusOr<v1::LocalizeResponse> still = (*healthy)->Odometry(query.odometry[1]);
    EXPECT_TRUE(still.ok()) << still.status();
  };

  std::vector<float> short_descriptor(kDim - 1, 0.1f);
  expect_stream_ends(DescriptorRequest(short_descriptor), absl::StatusCode::kInvalidArgument,
                     "bytes");
  std::vector<float> nan_descriptor(kDim, 0.1f);
  nan_descriptor[7] = std::numeric_limits<float>::quiet_NaN();
  expect_stream_ends(DescriptorRequest(nan_descriptor), absl::StatusCode::kInvalidArgument,
                     "not finite");
  std::vector<float> inf_descriptor(kDim, 0.1f);
  inf_descriptor[0] = std::numeric_limits<float>::infinity();
  expect_stream_ends(DescriptorRequest(inf_descriptor), absl::StatusCode::kInvalidArgument,
                     "not finite");
  v1::LocalizeRequest nan_odometry;
  nan_odometry.mutable_odometry()->set_x_m(std::nan(""));
  expect_stream_ends(nan_odometry, absl::StatusCode::kInvalidArgument,
                     "odometry.x_m is not finite");
  // Finite but astronomic (issue 13: 1e308 gave x = inf and a NaN
  // covariance, answered OK).
  v1::LocalizeRequest huge_odometry;
  huge_odometry.mutable_odometry()->set_y_m(1e308);
  expect_stream_ends(huge_odometry, absl::StatusCode::kInvalidArgument,
                     "odometry.y_m = 1e+308 is beyond the accepted range");
  v1::LocalizeRequest huge_heading;
  huge_heading.set_heading_rad(-1e300);
  expect_stream_ends(huge_heading, absl::StatusCode::kInvalidArgument, "heading_rad");
  v1::LocalizeRequest bad_heading;
  bad_heading.set_heading_rad(std::numeric_limits<double>::infinity());
  expect_stream_ends(bad_heading, absl::StatusCode::kInvalidArgument, "heading_rad");
  v1::LocalizeRequest again;
  *again.mutable_start() = Start(v1::LOCALIZATION_MODE_CLASSICAL, 1);
  expect_stream_ends(again, absl::StatusCode::kInvalidArgument, "`start` again");
  expect_stream_ends(v1::LocalizeRequest(), absl::StatusCode::kInvalidArgument, "empty");

  // Bad starts: the error comes with the start's answer.
  const auto expect_start_fails = [&](const v1::LocalizeStart& start, absl::StatusCode code,
                                      const std::string& words) {
    SCOPED_TRACE(start.ShortDebugString());
    absl::StatusOr<std::unique_ptr<client::LocalizeStream>> stream =
        client_->OpenLocalizeStream(start);
    ASSERT_FALSE(stream.ok());
    EXPECT_EQ(stream.status().code(), code) << stream.status();
    EXPECT_NE(stream.status().message().find(words), std::string::npos) << stream.status();
  };
  v1::LocalizeStart huge_prior = Start(v1::LOCALIZATION_MODE_CLASSICAL, 1);
  huge_prior.mutable_prior()->mutable_mean()->set_x_m(1e308);
  for (int k = 0; k < 9; ++k) huge_prior.mutable_prior()->add_covariance(k % 4 == 0 ? 1.0 : 0.0);
  expect_start_fails(huge_prior, absl::StatusCode::kInvalidArgument, "start.prior.mean.x_m");
  v1::LocalizeStart huge_covariance = huge_prior;
  huge_covariance.mutable_prior()->mutable_mean()->set_x_m(0.0);
  huge_covariance.mutable_prior()->set_covariance(0, 1e308);
  expect_start_fails(huge_covariance, absl::StatusCode::kInvalidArgument,
                     "start.prior.covariance[0]");
  v1::LocalizeStart huge_noise = Start(v1::LOCALIZATION_MODE_CLASSICAL, 1);
  huge_noise.set_motion_noise_std_m(1e300);
  expect_start_fails(huge_noise, absl::StatusCode::kInvalidArgument, "start.motion_noise_std_m");
  v1::LocalizeStart unknown_map = Start(v1::LOCALIZATION_MODE_CLASSICAL, 1);
  unknown_map.set_map_id(map_id_ + 100);
  expect_start_fails(unknown_map, absl::StatusCode::kNotFound, "map");
  v1::LocalizeStart too_many = Start(v1::LOCALIZATION_MODE_CLASSICAL, 1);
  too_many.set_num_particles(1000000);
  expect_start_fails(too_many, absl::StatusCode::kResourceExhausted, "particles");
  v1::LocalizeStart zero = Start(v1::LOCALIZATION_MODE_CLASSICAL, 1);
  zero.set_num_particles(0);
  expect_start_fails(zero, absl::StatusCode::kInvalidArgument, "num_particles");
  v1::LocalizeStart bad_sigma = Start(v1::LOCALIZATION_MODE_CLASSICAL, 1);
  bad_sigma.set_sigma_obs(-1.0);
  expect_start_fails(bad_sigma, absl::StatusCode::kInvalidArgument, "sigma_obs");
  v1::LocalizeStart bad_outliers = Start(v1::LOCALIZATION_MODE_DIFFUSION, 1);
  bad_outliers.set_corridor_outlier_fraction(1.0);
  expect_start_fails(bad_outliers, absl::StatusCode::kInvalidArgument, "corridor_outlier_fraction");
  v1::LocalizeStart short_prior = Start(v1::LOCALIZATION_MODE_CLASSICAL, 1);
  short_prior.mutable_prior()->add_covariance(1.0);
  expect_start_fails(short_prior, absl::StatusCode::kInvalidArgument, "9 values");
  v1::LocalizeStart negative_prior = Start(v1::LOCALIZATION_MODE_CLASSICAL, 1);
  for (int c = 0; c < 9; ++c) negative_prior.mutable_prior()->add_covariance(c % 4 == 0 ? -1.0 : 0.0);
  expect_start_fails(negative_prior, absl::StatusCode::kInvalidArgument, "start.prior");
  // A stream whose first message is not a start.
  {
    grpc::ClientContext context;
    auto stub = v1::LocalizationService::NewStub(
        grpc::CreateChannel(server_->target(), grpc::InsecureChannelCredentials()));
    auto stream = stub->Localize(&context);
    v1::LocalizeRequest odometry;
    odometry.mutable_odometry()->set_x_m(1.0);
    ASSERT_TRUE(stream->Write(odometry));
    v1::LocalizeResponse answer;
    EXPECT_FALSE(stream->Read(&answer));
    const grpc::Status status = stream->Finish();
    EXPECT_EQ(status.error_code(), grpc::StatusCode::INVALID_ARGUMENT);
    EXPECT_NE(status.error_message().find("first message"), std::string::npos);
  }

  // The healthy stream, after all that, still localizes and ends cleanly.
  absl::StatusOr<v1::LocalizeResponse> last = (*healthy)->Observe(query.descriptors.row(1).transpose());
  ASSERT_TRUE(last.ok()) << last.status();
  EXPECT_EQ(last->kind(), v1::LOCALIZE_UPDATE_KIND_OBSERVATION);
  EXPECT_TRUE((*healthy)->Finish().ok());
}

TEST_F(LocalizeTest, ManyStreamsRunAtOnceAndEachEqualsItsSequentialRun) {
  constexpr int kStreams = 6;
  std::vector<std::vector<v1::LocalizeResponse>> sequential;
  for (int s = 0; s < 2; ++s) {
    sequential.push_back(OpenAndReplay(s == 0 ? v1::LOCALIZATION_MODE_CLASSICAL
                                              : v1::LOCALIZATION_MODE_DIFFUSION,
                                       static_cast<uint64_t>(s + 1)));
  }
  std::vector<std::vector<v1::LocalizeResponse>> concurrent(kStreams);
  std::vector<std::thread> threads;
  for (int s = 0; s < kStreams; ++s) {
    threads.emplace_back([&, s] {
      absl::StatusOr<std::unique_ptr<Client>> own = Client::Connect(server_->target());
      if (!own.ok()) return;
      const int kind = s % 2;
      absl::StatusOr<std::unique_ptr<client::LocalizeStream>> stream = (*own)->OpenLocalizeStream(
          Start(kind == 0 ? v1::LOCALIZATION_MODE_CLASSICAL : v1::LOCALIZATION_MODE_DIFFUSION,
                static_cast<uint64_t>(kind + 1)));
      if (!stream.ok()) return;
      concurrent[s] = Replay(**stream);
      (void)(*stream)->Finish();
    });
  }
  for (std::thread& t : threads) t.join();
  for (int s = 0; s < kStreams; ++s) {
    SCOPED_TRACE(s);
    const std::vector<v1::LocalizeResponse>& expected = sequential[s % 2];
    ASSERT_EQ(concurrent[s].size(), expected.size());
    for (size_t k = 0; k < expected.size(); ++k) {
      EXPECT_TRUE(MessageDifferencer::Equals(concurrent[s][k], expected[k])) << "answer " << k;
    }
  }
}

TEST_F(LocalizeTest, SnapshotsCarryTheAskedParticlesEveryNthAnswer) {
  v1::LocalizeStart start = Start(v1::LOCALIZATION_MODE_CLASSICAL, 3);
  start.set_num_particles(800);
  start.set_snapshot_every(10);
  start.set_snapshot_max_particles(100);
  absl::StatusOr<std::unique_ptr<client::LocalizeStream>> stream = client_->OpenLocalizeStream(start);
  ASSERT_TRUE(stream.ok()) << stream.status();
  EXPECT_EQ((*stream)->start_response().particles_size(), 100);
  const std::vector<v1::LocalizeResponse> answers = Replay(**stream);
  ASSERT_FALSE(answers.empty());
  for (const v1::LocalizeResponse& answer : answers) {
    SCOPED_TRACE(answer.step());
    EXPECT_EQ(answer.particles_size(), answer.step() % 10 == 0 ? 100 : 0);
    for (const v1::LocalizeParticle& p : answer.particles()) {
      EXPECT_TRUE(std::isfinite(p.pose().x_m()) && std::isfinite(p.pose().y_m()));
      EXPECT_GE(p.weight(), 0.0);
      EXPECT_LE(p.weight(), 1.0);
    }
  }
  EXPECT_TRUE((*stream)->Finish().ok());
}

TEST_F(LocalizeTest, GetSessionFramesGivesBackTheUploadedSession) {
  absl::StatusOr<Session> downloaded = client_->DownloadSession(session_ids_[1]);
  ASSERT_TRUE(downloaded.ok()) << downloaded.status();
  const Session& uploaded = world_[1];
  ASSERT_EQ(downloaded->num_frames(), uploaded.num_frames());
  EXPECT_EQ(downloaded->timestamps_s, uploaded.timestamps_s);
  EXPECT_TRUE(downloaded->descriptors == uploaded.descriptors);
  ASSERT_EQ(downloaded->odometry.size(), uploaded.odometry.size());
  for (int i = 0; i < uploaded.num_frames(); ++i) {
    EXPECT_EQ(downloaded->poses[i].x_m, uploaded.poses[i].x_m);
    EXPECT_EQ(downloaded->poses[i].theta_rad, uploaded.poses[i].theta_rad);
    EXPECT_EQ(downloaded->odometry[i].y_m, uploaded.odometry[i].y_m);
  }

  // A range in small chunks, through the raw stub.
  auto stub = v1::SessionService::NewStub(
      grpc::CreateChannel(server_->target(), grpc::InsecureChannelCredentials()));
  const auto fetch = [&](int64_t session, int64_t first, int64_t max, int chunk,
                         std::vector<int>* chunk_sizes) {
    grpc::ClientContext context;
    v1::GetSessionFramesRequest request;
    request.set_session_id(session);
    request.set_first_frame(first);
    request.set_max_frames(max);
    request.set_chunk_frames(chunk);
    auto reader = stub->GetSessionFrames(&context, request);
    v1::FrameChunk message;
    std::vector<v1::Frame> frames;
    while (reader->Read(&message)) {
      chunk_sizes->push_back(message.frames_size());
      frames.insert(frames.end(), message.frames().begin(), message.frames().end());
    }
    return std::pair{reader->Finish(), frames};
  };
  std::vector<int> sizes;
  auto [status, frames] = fetch(session_ids_[1], 5, 20, 7, &sizes);
  ASSERT_TRUE(status.ok()) << status.error_message();
  EXPECT_EQ(sizes, (std::vector<int>{7, 7, 6}));
  ASSERT_EQ(frames.size(), 20u);
  EXPECT_EQ(frames[0].timestamp_s(), uploaded.timestamps_s[5]);
  EXPECT_EQ(frames[19].pose().y_m(), uploaded.poses[24].y_m);

  sizes.clear();
  EXPECT_EQ(fetch(session_ids_[1], 0, 0, 20000, &sizes).first.error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(fetch(session_ids_[1], -1, 0, 0, &sizes).first.error_code(),
            grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(fetch(session_ids_[2] + 50, 0, 0, 0, &sizes).first.error_code(),
            grpc::StatusCode::NOT_FOUND);
  EXPECT_TRUE(sizes.empty());
}

TEST_F(LocalizeTest, CliReplaysASessionAndDrawsTheErrorOfEveryMode) {
  const std::string svg = dir_.File("replay.svg");
  const CommandResult result = RunCli(
      server_->target(), {"--json", "localize", "--map", std::to_string(map_id_), "--session",
                          std::to_string(session_ids_[1]), "--max-frames",
                          std::to_string(kReplayFrames), "--svg", svg});
  const nlohmann::json out = ParseJson(result);
  ASSERT_TRUE(out.is_object()) << result.out << result.err << server_->Log();
  ASSERT_EQ(out["runs"].size(), 3u);
  EXPECT_EQ(out["runs"][0]["mode"], "classical");
  EXPECT_EQ(out["runs"][1]["mode"], "diffusion");
  EXPECT_EQ(out["runs"][2]["mode"], "route-grid");
  // Exit 1 exactly when a run ends more than the radius off, saying which.
  bool all_within = true;
  for (const nlohmann::json& run : out["runs"]) {
    all_within = all_within && run["final_error_m"].get<double>() <= 20.0;
    EXPECT_EQ(run["success"].get<bool>(), run["final_error_m"].get<double>() <= 20.0);
    // A run never says localized while more than the radius off.
    EXPECT_EQ(run["false_converged_steps"].get<int>(), 0) << run["mode"];
  }
  EXPECT_EQ(result.exit_code, all_within ? 0 : 1) << result.err;
  if (!all_within) {
    EXPECT_NE(result.err.find("localization failed"), std::string::npos) << result.err;
  }
  // The CLI's replay (seed 1, 2000 particles, heading from the first pose)
  // is the library's: the same errors as a stream driven here.
  const std::vector<v1::LocalizeResponse> classical =
      OpenAndReplay(v1::LOCALIZATION_MODE_CLASSICAL, 1);
  ASSERT_EQ(static_cast<int>(classical.size()), 2 * kReplayFrames - 1);
  const std::vector<double> errors = out["runs"][0]["error_m"].get<std::vector<double>>();
  ASSERT_EQ(static_cast<int>(errors.size()), kReplayFrames);
  for (int i = 0; i < kReplayFrames; ++i) {
    const v1::LocalizeResponse& seen = classical[i == 0 ? 0 : 2 * i];
    EXPECT_DOUBLE_EQ(errors[i], std::hypot(seen.estimate().x_m() - world_[1].poses[i].x_m,
                                           seen.estimate().y_m() - world_[1].poses[i].y_m));
  }
  std::ifstream file(svg);
  std::stringstream text;
  text << file.rdbuf();
  const std::string drawn = text.str();
  EXPECT_NE(drawn.find("<svg"), std::string::npos);
  EXPECT_NE(drawn.find(">classical<"), std::string::npos);
  EXPECT_NE(drawn.find(">diffusion<"), std::string::npos);
  EXPECT_NE(drawn.find(">route-grid<"), std::string::npos);
  size_t lines = 0;
  for (size_t at = drawn.find("<polyline"); at != std::string::npos; at = drawn.find("<polyline", at + 1)) {
    ++lines;
  }
  EXPECT_EQ(lines, 4u);  // the radius, classical, diffusion, route-grid

  const CommandResult table = RunCli(
      server_->target(), {"localize", "--map", std::to_string(map_id_), "--session",
                          std::to_string(session_ids_[1]), "--max-frames", "30", "--mode", "classical"});
  EXPECT_NE(table.out.find("steps to converge"), std::string::npos) << table.out;
  EXPECT_NE(table.out.find("final state"), std::string::npos) << table.out;
  const CommandResult unknown = RunCli(
      server_->target(), {"localize", "--map", std::to_string(map_id_), "--session", "999"});
  EXPECT_NE(unknown.exit_code, 0);
  EXPECT_NE(unknown.err.find("999"), std::string::npos) << unknown.err;
}

}  // namespace
}  // namespace flatvpr::integration
