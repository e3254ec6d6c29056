// The server in-process on an ephemeral loopback port, driven through the
// generated stubs: upload → build (training a small adapter) → watch → query
// → reconstruct → evaluate → export/import, and the documented error codes
// for bad input, each leaving the store unchanged.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <new>
#include <thread>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>
#include <grpcpp/health_check_service_interface.h>
#include <gtest/gtest.h>

#include "flatvpr/v1/adapters.grpc.pb.h"
#include "flatvpr/v1/evaluation.grpc.pb.h"
#include "flatvpr/v1/jobs.grpc.pb.h"
#include "flatvpr/v1/maps.grpc.pb.h"
#include "flatvpr/v1/queries.grpc.pb.h"
#include "flatvpr/v1/sessions.grpc.pb.h"
#include "server/flatvpr_server.h"
#include "server/job_runner.h"
#include "storage/repository.h"

namespace flatvpr::server {
namespace {

constexpr int kDim = 8;
constexpr int kFrames = 400;  // 1 m apart on a straight line: a 399 m route

// A smooth, non-periodic-looking descriptor of the place at s metres.
std::vector<float> DescriptorAt(double s_m, double shift) {
  std::vector<float> d(kDim);
  for (int j = 0; j < kDim; ++j) {
    d[j] = static_cast<float>(std::sin(s_m / (20.0 + 9.0 * j) + 0.7 * j) + shift);
  }
  return d;
}

std::string Bytes(const std::vector<float>& values) {
  return std::string(reinterpret_cast<const char*>(values.data()), values.size() * sizeof(float));
}

std::vector<v1::UploadSessionRequest> SessionMessages(const std::string& name, double shift,
                                                      int frames = kFrames, int dim = kDim) {
  std::vector<v1::UploadSessionRequest> messages(1);
  v1::SessionHeader* header = messages[0].mutable_header();
  header->set_name(name);
  header->set_season("test");
  header->set_descriptor_dim(dim);
  for (int begin = 0; begin < frames; begin += 150) {
    v1::UploadSessionRequest chunk_message;
    v1::FrameChunk* chunk = chunk_message.mutable_chunk();
    for (int i = begin; i < std::min(frames, begin + 150); ++i) {
      v1::Frame* frame = chunk->add_frames();
      frame->set_timestamp_s(0.5 * i);
      frame->mutable_pose()->set_x_m(i);
      frame->mutable_pose()->set_y_m(0.0);
      std::vector<float> d = DescriptorAt(i, shift);
      d.resize(dim, 0.0f);
      frame->set_descriptor_f32(Bytes(d));
    }
    messages.push_back(std::move(chunk_message));
  }
  return messages;
}

class ServerE2eTest : public ::testing::Test {
 protected:
  void SetUp() override { StartServer(""); }

  void StartServer(const std::string& auth_token) {
    server_.reset();
    // One file per test, so that ctest -j can run the tests side by side.
    db_path_ = ::testing::TempDir() + "/flatvpr_server_e2e_" +
               ::testing::UnitTest::GetInstance()->current_test_info()->name() + ".db";
    for (const char* suffix : {"", "-wal", "-shm"}) std::remove((db_path_ + suffix).c_str());
    ServerConfig config;
    config.listen_address = "127.0.0.1:0";
    config.database_path = db_path_;
    config.log_level = "off";
    config.auth_token = auth_token;
    auto server = FlatVprServer::Start(config);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
    channel_ = grpc::CreateChannel("127.0.0.1:" + std::to_string(server_->port()),
                                   grpc::InsecureChannelCredentials());
    sessions_ = v1::SessionService::NewStub(channel_);
    maps_ = v1::MapService::NewStub(channel_);
    jobs_ = v1::JobService::NewStub(channel_);
    queries_ = v1::QueryService::NewStub(channel_);
    evaluation_ = v1::EvaluationService::NewStub(channel_);
  }

  void TearDown() override {
    server_.reset();
    for (const char* suffix : {"", "-wal", "-shm"}) std::remove((db_path_ + suffix).c_str());
  }

  grpc::Status Upload(const std::vector<v1::UploadSessionRequest>& messages,
                      v1::UploadSessionResponse* response) {
    grpc::ClientContext context;
    auto writer = sessions_->UploadSession(&context, response);
    for (const auto& message : messages) {
      if (!writer->Write(message)) break;
    }
    writer->WritesDone();
    return writer->Finish();
  }

  int NumSessions() {
    grpc::ClientContext context;
    v1::ListSessionsResponse list;
    EXPECT_TRUE(sessions_->ListSessions(&context, {}, &list).ok());
    return list.sessions_size();
  }

  // Builds a map of `session_id`, training a tiny adapter first; returns the map id.
  int64_t BuildAndWait(int64_t session_id) {
    v1::BuildMapRequest request;
    request.set_session_id(session_id);
    request.set_anchor_spacing_m(50.0);
    v1::TrainingParameters* train = request.mutable_train();
    train->set_epochs(3);
    train->mutable_adapter()->set_hidden_dim(16);
    train->set_anchor_spacing_m(50.0);
    grpc::ClientContext context;
    v1::BuildMapResponse built;
    EXPECT_TRUE(maps_->BuildMap(&context, request, &built).ok());
    grpc::ClientContext watch_context;
    v1::WatchJobRequest watch;
    watch.set_job_id(built.job_id());
    auto reader = jobs_->WatchJob(&watch_context, watch);
    v1::JobProgress progress, last;
    int max_epoch_seen = 0;
    while (reader->Read(&progress)) {
      last = progress;
      max_epoch_seen = std::max(max_epoch_seen, progress.epoch());
    }
    EXPECT_TRUE(reader->Finish().ok());
    EXPECT_EQ(last.state(), v1::JOB_STATE_SUCCEEDED) << last.message();
    EXPECT_EQ(max_epoch_seen, 3);
    EXPECT_GT(last.adapter_id(), 0);
    return last.result_id();
  }

  std::string db_path_;
  std::unique_ptr<FlatVprServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::SessionService::Stub> sessions_;
  std::unique_ptr<v1::MapService::Stub> maps_;
  std::unique_ptr<v1::JobService::Stub> jobs_;
  std::unique_ptr<v1::QueryService::Stub> queries_;
  std::unique_ptr<v1::EvaluationService::Stub> evaluation_;
};

TEST_F(ServerE2eTest, UploadBuildQueryEvaluateExportImport) {
  v1::UploadSessionResponse db_session, query_session;
  ASSERT_TRUE(Upload(SessionMessages("db", 0.0), &db_session).ok());
  ASSERT_TRUE(Upload(SessionMessages("query", 0.02), &query_session).ok());
  EXPECT_EQ(db_session.num_frames(), kFrames);
  EXPECT_FALSE(db_session.deduplicated());

  const int64_t map_id = BuildAndWait(db_session.session_id());
  ASSERT_GT(map_id, 0);
  {
    grpc::ClientContext context;
    v1::GetMapRequest request;
    request.set_map_id(map_id);
    v1::MapInfo info;
    ASSERT_TRUE(maps_->GetMap(&context, request, &info).ok());
    EXPECT_EQ(info.state(), v1::MAP_STATE_READY);
    EXPECT_EQ(info.num_anchors(), 9);  // 0, 50, …, 350 m and the last frame (399 m)
    EXPECT_DOUBLE_EQ(info.length_m(), 399.0);
    EXPECT_EQ(info.session_id(), db_session.session_id());
    EXPECT_EQ(info.metrics().num_source_frames(), kFrames);
  }

  // A query taken at 200 m: the best place of the dense search lies near 200 m.
  v1::QueryPlaceRequest query;
  query.set_map_id(map_id);
  query.set_k(5);
  query.set_descriptors_f32(Bytes(DescriptorAt(200.0, 0.02)) + Bytes(DescriptorAt(75.0, 0.02)));
  query.set_request_tag(42);
  {
    grpc::ClientContext context;
    v1::QueryPlaceResponse answer;
    ASSERT_TRUE(queries_->QueryPlace(&context, query, &answer).ok());
    ASSERT_EQ(answer.results_size(), 2);
    EXPECT_EQ(answer.request_tag(), 42u);
    ASSERT_EQ(answer.results(0).places_size(), 5);
    EXPECT_NEAR(answer.results(0).places(0).arc_length_m(), 200.0, 25.0);
    EXPECT_NEAR(answer.results(1).places(0).arc_length_m(), 75.0, 25.0);
  }
  // The bidirectional stream answers each request in order, with the same results.
  {
    grpc::ClientContext context;
    auto stream = queries_->QueryPlaceStream(&context);
    for (uint64_t tag = 1; tag <= 3; ++tag) {
      query.set_request_tag(tag);
      ASSERT_TRUE(stream->Write(query));
      v1::QueryPlaceResponse answer;
      ASSERT_TRUE(stream->Read(&answer));
      EXPECT_EQ(answer.request_tag(), tag);
      EXPECT_EQ(answer.results_size(), 2);
    }
    stream->WritesDone();
    EXPECT_TRUE(stream->Finish().ok());
  }
  // Reconstruct at the start of the route: one D-float descriptor at pose (0, 0).
  {
    grpc::ClientContext context;
    v1::ReconstructRequest request;
    request.set_map_id(map_id);
    request.add_arc_lengths_m(0.0);
    request.add_arc_lengths_m(120.5);
    v1::ReconstructResponse answer;
    ASSERT_TRUE(queries_->Reconstruct(&context, request, &answer).ok());
    EXPECT_EQ(answer.descriptor_dim(), kDim);
    EXPECT_EQ(answer.descriptors_f32().size(), 2 * kDim * sizeof(float));
    EXPECT_DOUBLE_EQ(answer.poses(0).x_m(), 0.0);
    EXPECT_NEAR(answer.poses(1).x_m(), 120.5, 1e-9);
  }
  // Evaluation: one row with both methods scored over every query frame.
  {
    grpc::ClientContext context;
    v1::EvaluateMapRequest request;
    request.set_map_id(map_id);
    request.add_query_session_ids(query_session.session_id());
    v1::EvaluateMapResponse answer;
    ASSERT_TRUE(evaluation_->EvaluateMap(&context, request, &answer).ok());
    ASSERT_EQ(answer.rows_size(), 1);
    EXPECT_EQ(answer.rows(0).flatvpr().num_queries(), kFrames);
    EXPECT_EQ(answer.rows(0).baseline().num_queries(), kFrames);
    EXPECT_DOUBLE_EQ(answer.tau_m(), 25.0);
    EXPECT_EQ(answer.k_max(), 20);
    EXPECT_GT(answer.rows(0).flatvpr().recall_at_20(), 0.0);
    EXPECT_EQ(answer.db_session_name(), "db");
  }
  // Export, then import: a second map answering the same query identically.
  std::string file;
  {
    grpc::ClientContext context;
    v1::ExportMapRequest request;
    request.set_map_id(map_id);
    auto reader = maps_->ExportMap(&context, request);
    v1::MapFileChunk chunk;
    while (reader->Read(&chunk)) file += chunk.data();
    ASSERT_TRUE(reader->Finish().ok());
    EXPECT_EQ(file.substr(0, 8), "FVPRMAP1");
  }
  v1::ImportMapResponse imported;
  {
    grpc::ClientContext context;
    auto writer = maps_->ImportMap(&context, &imported);
    v1::MapFileChunk chunk;
    chunk.set_data(file);
    chunk.set_total_bytes(static_cast<int64_t>(file.size()));
    chunk.set_name("imported");
    ASSERT_TRUE(writer->Write(chunk));
    writer->WritesDone();
    ASSERT_TRUE(writer->Finish().ok());
    EXPECT_NE(imported.map_id(), map_id);
  }
  {
    grpc::ClientContext a, b;
    v1::QueryPlaceResponse original, copy;
    query.set_map_id(map_id);
    ASSERT_TRUE(queries_->QueryPlace(&a, query, &original).ok());
    query.set_map_id(imported.map_id());
    ASSERT_TRUE(queries_->QueryPlace(&b, query, &copy).ok());
    EXPECT_EQ(original.results(0).places(0).arc_length_m(),
              copy.results(0).places(0).arc_length_m());
    EXPECT_EQ(original.results(0).places(0).distance_sq(), copy.results(0).places(0).distance_sq());
  }
  // A damaged file is DATA_LOSS and adds nothing.
  {
    std::string damaged = file;
    damaged[damaged.size() / 2] ^= 0x5a;
    grpc::ClientContext context;
    v1::ImportMapResponse response;
    auto writer = maps_->ImportMap(&context, &response);
    v1::MapFileChunk chunk;
    chunk.set_data(damaged);
    writer->Write(chunk);
    writer->WritesDone();
    EXPECT_EQ(writer->Finish().error_code(), grpc::StatusCode::DATA_LOSS);
    grpc::ClientContext list_context;
    v1::ListMapsResponse list;
    ASSERT_TRUE(maps_->ListMaps(&list_context, {}, &list).ok());
    EXPECT_EQ(list.maps_size(), 2);
  }
}

TEST_F(ServerE2eTest, InvalidUploadsAreRefusedWithTheirCodeAndStoreNothing) {
  v1::UploadSessionResponse response;
  // Wrong descriptor length in one frame.
  auto wrong_dim = SessionMessages("bad", 0.0, 20);
  wrong_dim[1].mutable_chunk()->mutable_frames(3)->set_descriptor_f32(std::string(12, '\0'));
  EXPECT_EQ(Upload(wrong_dim, &response).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  // NaN.
  auto nan = SessionMessages("bad", 0.0, 20);
  std::vector<float> d(kDim, std::nanf(""));
  nan[1].mutable_chunk()->mutable_frames(5)->set_descriptor_f32(Bytes(d));
  EXPECT_EQ(Upload(nan, &response).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  // Duplicate timestamp.
  auto duplicate = SessionMessages("bad", 0.0, 20);
  duplicate[1].mutable_chunk()->mutable_frames(7)->set_timestamp_s(
      duplicate[1].chunk().frames(6).timestamp_s());
  EXPECT_EQ(Upload(duplicate, &response).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  // Empty session: a header and no frames.
  auto empty = SessionMessages("bad", 0.0, 0);
  EXPECT_EQ(Upload(empty, &response).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  // No header first.
  auto headless = SessionMessages("bad", 0.0, 20);
  headless.erase(headless.begin());
  EXPECT_EQ(Upload(headless, &response).error_code(), grpc::StatusCode::INVALID_ARGUMENT);
  EXPECT_EQ(NumSessions(), 0);

  // Idempotency: the same key twice stores one session.
  auto keyed = SessionMessages("keyed", 0.0, 30);
  keyed[0].mutable_header()->set_idempotency_key("upload-1");
  v1::UploadSessionResponse first, second;
  ASSERT_TRUE(Upload(keyed, &first).ok());
  ASSERT_TRUE(Upload(keyed, &second).ok());
  EXPECT_EQ(first.session_id(), second.session_id());
  EXPECT_FALSE(first.deduplicated());
  EXPECT_TRUE(second.deduplicated());
  EXPECT_EQ(NumSessions(), 1);
}

TEST_F(ServerE2eTest, UnknownIdsAndBadQueriesAnswerTheirCodes) {
  grpc::ClientContext c1;
  v1::QueryPlaceRequest query;
  query.set_map_id(999);
  query.set_k(1);
  query.set_descriptors_f32(Bytes(DescriptorAt(0.0, 0.0)));
  v1::QueryPlaceResponse answer;
  EXPECT_EQ(queries_->QueryPlace(&c1, query, &answer).error_code(), grpc::StatusCode::NOT_FOUND);

  grpc::ClientContext c2;
  v1::GetJobRequest job;
  job.set_job_id(12345);
  v1::JobProgress progress;
  EXPECT_EQ(jobs_->GetJob(&c2, job, &progress).error_code(), grpc::StatusCode::NOT_FOUND);

  grpc::ClientContext c3;
  v1::BuildMapRequest build;
  build.set_session_id(77);
  build.set_adapter_id(1);
  v1::BuildMapResponse built;
  EXPECT_EQ(maps_->BuildMap(&c3, build, &built).error_code(), grpc::StatusCode::NOT_FOUND);

}

TEST_F(ServerE2eTest, CancelledTrainingEndsCancelledAndStoresNoAdapter) {
  v1::UploadSessionResponse session;
  ASSERT_TRUE(Upload(SessionMessages("db", 0.0), &session).ok());
  auto adapters = v1::AdapterService::NewStub(channel_);
  v1::TrainAdapterRequest request;
  request.add_session_ids(session.session_id());
  request.mutable_parameters()->set_epochs(1000000);  // would run for hours
  request.mutable_parameters()->mutable_adapter()->set_hidden_dim(16);
  request.mutable_parameters()->set_anchor_spacing_m(50.0);
  v1::TrainAdapterResponse started;
  {
    grpc::ClientContext context;
    ASSERT_TRUE(adapters->TrainAdapter(&context, request, &started).ok());
  }
  grpc::ClientContext watch_context;
  v1::WatchJobRequest watch;
  watch.set_job_id(started.job_id());
  auto reader = jobs_->WatchJob(&watch_context, watch);
  v1::JobProgress progress;
  bool cancel_sent = false;
  while (reader->Read(&progress)) {
    if (!cancel_sent && progress.epoch() >= 1) {
      grpc::ClientContext context;
      v1::CancelJobRequest cancel;
      cancel.set_job_id(started.job_id());
      v1::JobProgress after;
      ASSERT_TRUE(jobs_->CancelJob(&context, cancel, &after).ok());
      cancel_sent = true;
    }
  }
  EXPECT_TRUE(reader->Finish().ok());
  EXPECT_TRUE(cancel_sent);
  EXPECT_EQ(progress.state(), v1::JOB_STATE_CANCELLED);
  EXPECT_EQ(progress.result_id(), 0);
  grpc::ClientContext list_context;
  v1::ListAdaptersResponse list;
  ASSERT_TRUE(adapters->ListAdapters(&list_context, {}, &list).ok());
  EXPECT_EQ(list.adapters_size(), 0);
}

TEST_F(ServerE2eTest, AuthTokenIsRequiredWhenConfigured) {
  StartServer("s3cret");
  {
    grpc::ClientContext context;
    v1::ListSessionsResponse list;
    EXPECT_EQ(sessions_->ListSessions(&context, {}, &list).error_code(),
              grpc::StatusCode::UNAUTHENTICATED);
  }
  {
    grpc::ClientContext context;
    context.AddMetadata("authorization", "Bearer wrong");
    v1::ListSessionsResponse list;
    // A key that matches none is not an identity: UNAUTHENTICATED.
    EXPECT_EQ(sessions_->ListSessions(&context, {}, &list).error_code(),
              grpc::StatusCode::UNAUTHENTICATED);
  }
  {
    grpc::ClientContext context;
    context.AddMetadata("authorization", "Bearer s3cret");
    v1::ListSessionsResponse list;
    EXPECT_TRUE(sessions_->ListSessions(&context, {}, &list).ok());
  }
}

TEST_F(ServerE2eTest, RestartMarksMapsLeftBuildingFailed) {
  v1::UploadSessionResponse session;
  ASSERT_TRUE(Upload(SessionMessages("db", 0.0), &session).ok());
  server_.reset();
  // A server that crashed mid-build leaves its reserved map BUILDING.
  storage::MapId reserved;
  {
    auto repository = storage::Repository::Open(db_path_);
    ASSERT_TRUE(repository.ok()) << repository.status();
    storage::MapReservation reservation;
    reservation.name = "crashed build";
    reservation.source_session_id = storage::SessionId{session.session_id()};
    absl::StatusOr<storage::SessionInfo> stored =
        (*repository)->GetSessionInfo(*reservation.source_session_id);
    ASSERT_TRUE(stored.ok()) << stored.status();
    reservation.descriptor_dim = stored->descriptor_dim;
    absl::StatusOr<storage::MapId> id = (*repository)->ReserveMap(reservation);
    ASSERT_TRUE(id.ok()) << id.status();
    reserved = *id;
  }
  ServerConfig config;
  config.listen_address = "127.0.0.1:0";
  config.database_path = db_path_;
  config.log_level = "off";
  auto restarted = FlatVprServer::Start(config);
  ASSERT_TRUE(restarted.ok()) << restarted.status();
  server_ = std::move(*restarted);
  channel_ = grpc::CreateChannel("127.0.0.1:" + std::to_string(server_->port()),
                                 grpc::InsecureChannelCredentials());
  maps_ = v1::MapService::NewStub(channel_);
  grpc::ClientContext context;
  v1::GetMapRequest get;
  get.set_map_id(reserved.value);
  v1::MapInfo info;
  ASSERT_TRUE(maps_->GetMap(&context, get, &info).ok());
  EXPECT_EQ(info.state(), v1::MAP_STATE_FAILED);
  EXPECT_EQ(info.error(), "build interrupted by a server restart");
}

TEST_F(ServerE2eTest, ShutdownDuringTrainingRecordsTheJobFailed) {
  v1::UploadSessionResponse session;
  ASSERT_TRUE(Upload(SessionMessages("db", 0.0), &session).ok());
  auto adapters = v1::AdapterService::NewStub(channel_);
  v1::TrainAdapterRequest request;
  request.add_session_ids(session.session_id());
  request.mutable_parameters()->set_epochs(1000000);
  request.mutable_parameters()->mutable_adapter()->set_hidden_dim(16);
  request.mutable_parameters()->set_anchor_spacing_m(50.0);
  v1::TrainAdapterResponse started;
  {
    grpc::ClientContext context;
    ASSERT_TRUE(adapters->TrainAdapter(&context, request, &started).ok());
  }
  {  // wait for the first epoch, then stop the server under the job
    grpc::ClientContext context;
    v1::WatchJobRequest watch;
    watch.set_job_id(started.job_id());
    auto reader = jobs_->WatchJob(&context, watch);
    v1::JobProgress progress;
    while (reader->Read(&progress) && progress.epoch() < 1) {
    }
    context.TryCancel();
    reader->Finish();
  }
  server_.reset();
  ServerConfig config;
  config.listen_address = "127.0.0.1:0";
  config.database_path = db_path_;
  config.log_level = "off";
  auto restarted = FlatVprServer::Start(config);
  ASSERT_TRUE(restarted.ok()) << restarted.status();
  server_ = std::move(*restarted);
  channel_ = grpc::CreateChannel("127.0.0.1:" + std::to_string(server_->port()),
                                 grpc::InsecureChannelCredentials());
  jobs_ = v1::JobService::NewStub(channel_);
  grpc::ClientContext context;
  v1::GetJobRequest get;
  get.set_job_id(started.job_id());
  v1::JobProgress job;
  ASSERT_TRUE(jobs_->GetJob(&context, get, &job).ok());
  EXPECT_EQ(job.state(), v1::JOB_STATE_FAILED);
  EXPECT_EQ(job.message(), "interrupted by server shutdown");
  EXPECT_EQ(job.status_code(), static_cast<int>(grpc::StatusCode::UNAVAILABLE));
}

TEST_F(ServerE2eTest, RestartKeepsCommittedSessions) {
  v1::UploadSessionResponse session;
  ASSERT_TRUE(Upload(SessionMessages("kept", 0.0, 50), &session).ok());
  server_.reset();  // graceful shutdown closes the database
  ServerConfig config;
  config.listen_address = "127.0.0.1:0";
  config.database_path = db_path_;
  config.log_level = "off";
  auto restarted = FlatVprServer::Start(config);
  ASSERT_TRUE(restarted.ok()) << restarted.status();
  server_ = std::move(*restarted);
  channel_ = grpc::CreateChannel("127.0.0.1:" + std::to_string(server_->port()),
                                 grpc::InsecureChannelCredentials());
  sessions_ = v1::SessionService::NewStub(channel_);
  grpc::ClientContext context;
  v1::GetSessionRequest request;
  request.set_session_id(session.session_id());
  v1::SessionInfo info;
  ASSERT_TRUE(sessions_->GetSession(&context, request, &info).ok());
  EXPECT_EQ(info.name(), "kept");
  EXPECT_EQ(info.num_frames(), 50);
  EXPECT_DOUBLE_EQ(info.length_m(), 49.0);
}

// Issue 13: an exception in a job (std::bad_alloc on a size no estimate
// foresaw, a bug) called std::terminate on the job thread and ended the
// server. Now it fails that job, and its map, only.
TEST_F(ServerE2eTest, AnExceptionInAJobFailsThatJobOnly) {
  v1::UploadSessionResponse uploaded;
  ASSERT_TRUE(Upload(SessionMessages("spring", 0.0), &uploaded).ok());
  ServerState& state = server_->state();
  storage::MapReservation reservation;
  reservation.name = "doomed";
  reservation.source_session_id = storage::SessionId{uploaded.session_id()};
  reservation.descriptor_dim = kDim;
  absl::StatusOr<storage::Repository::ReservedBuild> reserved =
      state.repository->ReserveMapBuild(reservation, "build_map", "{}");
  ASSERT_TRUE(reserved.ok()) << reserved.status();
  ASSERT_TRUE(SubmitStoredJob(&state, "build_map", reserved->job_id, reserved->map_id,
                              [](storage::JobId, const std::atomic<bool>&) {
                                throw std::bad_alloc();
                              })
                  .ok());
  v1::JobProgress failed;
  for (int i = 0; i < 500; ++i) {
    grpc::ClientContext context;
    v1::GetJobRequest request;
    request.set_job_id(reserved->job_id.value);
    ASSERT_TRUE(jobs_->GetJob(&context, request, &failed).ok());
    if (failed.state() == v1::JOB_STATE_FAILED) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  EXPECT_EQ(failed.state(), v1::JOB_STATE_FAILED);
  EXPECT_NE(failed.message().find("bad_alloc"), std::string::npos) << failed.message();
  EXPECT_EQ(failed.status_code(), static_cast<int>(grpc::StatusCode::INTERNAL));
  EXPECT_EQ(state.repository->GetMapInfo(reserved->map_id)->state, storage::MapState::kFailed);
  EXPECT_EQ(state.repository->GetJob(reserved->job_id)->state, storage::JobState::kFailed);
  // The job thread and the server go on.
  EXPECT_GT(BuildAndWait(uploaded.session_id()), 0);
}

}  // namespace
}  // namespace flatvpr::server
