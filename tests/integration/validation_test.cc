// Invalid requests against the real flatvpr-server: each is answered with the
// code DESIGN.md §9 and the .proto comments document, and nothing stored
// changes. Also the CLI's handling of an unreachable server and the load
// generator's loopback restriction.
#include <grpcpp/client_context.h>
#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>

#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "client/grpc_status.h"
#include "proto/status_mapping.h"
#include "tests/integration/service_fixture.h"

namespace flatvpr::integration {
namespace {

// Sends `messages` on a raw UploadSession stream and returns the status.
absl::StatusCode RawUpload(const std::string& target,
                           const std::vector<v1::UploadSessionRequest>& messages) {
  std::shared_ptr<grpc::Channel> channel =
      grpc::CreateChannel(target, grpc::InsecureChannelCredentials());
  std::unique_ptr<v1::SessionService::Stub> stub = v1::SessionService::NewStub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  v1::UploadSessionResponse response;
  std::unique_ptr<grpc::ClientWriter<v1::UploadSessionRequest>> writer =
      stub->UploadSession(&context, &response);
  bool ok = true;
  for (const v1::UploadSessionRequest& message : messages) {
    ok = ok && writer->Write(message);
  }
  if (ok) writer->WritesDone();
  return flatvpr::FromGrpcCode(writer->Finish().error_code());
}

v1::UploadSessionRequest Header(const std::string& name, int dim, int64_t num_frames = 0) {
  v1::UploadSessionRequest message;
  message.mutable_header()->set_name(name);
  message.mutable_header()->set_descriptor_dim(dim);
  message.mutable_header()->set_num_frames(num_frames);
  return message;
}

v1::UploadSessionRequest Chunk(int frames, int floats_per_descriptor) {
  v1::UploadSessionRequest message;
  for (int i = 0; i < frames; ++i) {
    v1::Frame* frame = message.mutable_chunk()->add_frames();
    frame->set_timestamp_s(i);
    frame->mutable_pose()->set_x_m(i);
    const std::vector<float> descriptor(floats_per_descriptor, 0.5f);
    frame->set_descriptor_f32(descriptor.data(), descriptor.size() * sizeof(float));
  }
  return message;
}

Session SmallSession(int frames) {
  Session session;
  session.name = "small";
  session.descriptors = DescriptorMatrix::Constant(frames, kDim, 0.1f);
  for (int i = 0; i < frames; ++i) {
    session.timestamps_s.push_back(i);
    session.poses.push_back({1.0 * i, 0.0, 0.0});
  }
  return session;
}

class ValidationTest : public ServiceTest {};

TEST_F(ValidationTest, InvalidInputsAreRefusedWithTheirCodesAndChangeNothing) {
  StartServer();
  const std::vector<int64_t> ids = UploadWorld();
  ASSERT_EQ(ids.size(), world_.size());
  const int64_t map_id = BuildMapWithTraining(ids[0]);
  ASSERT_NE(map_id, 0);
  const std::string before = Snapshot();
  const std::string target = server_->target();
  const client::UploadSpec spec{.name = "bad", .season = "", .idempotency_key = ""};

  // Uploads.
  EXPECT_EQ(RawUpload(target, {Header("bad", kDim), Chunk(3, kDim - 1)}),
            absl::StatusCode::kInvalidArgument)
      << "descriptor of the wrong dimension";
  EXPECT_EQ(RawUpload(target, {Header("bad", kDim)}), absl::StatusCode::kInvalidArgument)
      << "empty session";
  EXPECT_EQ(RawUpload(target, {Chunk(3, kDim)}), absl::StatusCode::kInvalidArgument)
      << "no header first";
  EXPECT_EQ(RawUpload(target, {Header("bad", kDim, 5), Chunk(3, kDim)}),
            absl::StatusCode::kInvalidArgument)
      << "fewer frames than announced";
  EXPECT_EQ(RawUpload(target, {Header("bad", kDim, int64_t{1} << 40), Chunk(3, kDim)}),
            absl::StatusCode::kResourceExhausted)
      << "session over the size limit";
  EXPECT_EQ(RawUpload(target, {Header("", kDim), Chunk(3, kDim)}),
            absl::StatusCode::kInvalidArgument)
      << "empty name";

  Session nan_session = SmallSession(10);
  nan_session.descriptors(4, 7) = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(client_->UploadSession(nan_session, spec).status().code(),
            absl::StatusCode::kInvalidArgument);
  Session inf_session = SmallSession(10);
  inf_session.descriptors(2, 0) = std::numeric_limits<float>::infinity();
  EXPECT_EQ(client_->UploadSession(inf_session, spec).status().code(),
            absl::StatusCode::kInvalidArgument);
  Session unsorted = SmallSession(10);
  std::swap(unsorted.timestamps_s[3], unsorted.timestamps_s[4]);
  EXPECT_EQ(client_->UploadSession(unsorted, spec).status().code(),
            absl::StatusCode::kInvalidArgument);
  Session duplicate = SmallSession(10);
  duplicate.timestamps_s[5] = duplicate.timestamps_s[4];
  EXPECT_EQ(client_->UploadSession(duplicate, spec).status().code(),
            absl::StatusCode::kInvalidArgument);
  Session nan_pose = SmallSession(10);
  nan_pose.poses[1].y_m = std::nan("");
  EXPECT_EQ(client_->UploadSession(nan_pose, spec).status().code(),
            absl::StatusCode::kInvalidArgument);

  // Unknown ids.
  constexpr int64_t kUnknown = 987654;
  EXPECT_EQ(client_->GetSession(kUnknown).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->DeleteSession(kUnknown).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->GetAdapter(kUnknown).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->DeleteAdapter(kUnknown).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->GetMap(kUnknown).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->DeleteMap(kUnknown).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->ExportMap(kUnknown).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->WatchJob(kUnknown).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->CancelJob(kUnknown).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(client_->GetJob(kUnknown).status().code(), absl::StatusCode::kNotFound);
  {
    v1::BuildMapRequest build;
    build.set_session_id(kUnknown);
    *build.mutable_train() = ShortTraining();
    EXPECT_EQ(client_->BuildMap(build).status().code(), absl::StatusCode::kNotFound);
    build.set_session_id(ids[0]);
    build.set_adapter_id(kUnknown);
    EXPECT_EQ(client_->BuildMap(build).status().code(), absl::StatusCode::kNotFound);
    v1::TrainAdapterRequest train;
    train.add_session_ids(kUnknown);
    *train.mutable_parameters() = ShortTraining();
    EXPECT_EQ(client_->TrainAdapter(train).status().code(), absl::StatusCode::kNotFound);
  }
  const DescriptorMatrix one = world_[1].descriptors.topRows(1);
  EXPECT_EQ(client_->QueryPlace(kUnknown, one, 5, v1::SEARCH_MODE_DENSE).status().code(),
            absl::StatusCode::kNotFound);
  {
    v1::EvaluateMapRequest evaluate;
    evaluate.set_map_id(map_id);
    evaluate.add_query_session_ids(kUnknown);
    EXPECT_EQ(client_->Evaluate(evaluate).status().code(), absl::StatusCode::kNotFound);
    evaluate.set_map_id(kUnknown);
    evaluate.set_query_session_ids(0, ids[1]);
    EXPECT_EQ(client_->Evaluate(evaluate).status().code(), absl::StatusCode::kNotFound);
  }

  // Queries.
  const DescriptorMatrix narrow = world_[1].descriptors.topLeftCorner(2, kDim - 1);
  EXPECT_EQ(client_->QueryPlace(map_id, narrow, 5, v1::SEARCH_MODE_DENSE).status().code(),
            absl::StatusCode::kInvalidArgument)
      << "query of the wrong dimension";
  DescriptorMatrix nan_query = one;
  nan_query(0, 3) = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(client_->QueryPlace(map_id, nan_query, 5, v1::SEARCH_MODE_DENSE).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(client_->QueryPlace(map_id, one, 0, v1::SEARCH_MODE_DENSE).status().code(),
            absl::StatusCode::kInvalidArgument)
      << "k = 0";
  EXPECT_EQ(client_->QueryPlace(map_id, DescriptorMatrix(0, kDim), 5, v1::SEARCH_MODE_DENSE)
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument)
      << "empty batch";
  EXPECT_EQ(client_
                ->QueryPlace(map_id, DescriptorMatrix::Constant(4097, kDim, 0.1f), 1,
                             v1::SEARCH_MODE_DENSE)
                .status()
                .code(),
            absl::StatusCode::kResourceExhausted)
      << "batch over the 4096-query limit";
  // 5 MiB in one message: over the server's 4 MiB message limit.
  EXPECT_EQ(client_
                ->QueryPlace(map_id, DescriptorMatrix::Constant(40960, kDim, 0.1f), 1,
                             v1::SEARCH_MODE_DENSE)
                .status()
                .code(),
            absl::StatusCode::kResourceExhausted)
      << "message over the size limit";

  // Objects in use, bad parameters, corrupt imports.
  absl::StatusOr<v1::MapInfo> map = client_->GetMap(map_id);
  ASSERT_TRUE(map.ok());
  EXPECT_EQ(client_->DeleteAdapter(map->adapter_id()).code(),
            absl::StatusCode::kFailedPrecondition);
  {
    v1::BuildMapRequest build;
    build.set_session_id(ids[0]);
    build.set_adapter_id(map->adapter_id());
    build.set_anchor_spacing_m(-5.0);
    EXPECT_EQ(client_->BuildMap(build).status().code(), absl::StatusCode::kInvalidArgument);
    v1::EvaluateMapRequest evaluate;
    evaluate.set_map_id(map_id);
    EXPECT_EQ(client_->Evaluate(evaluate).status().code(), absl::StatusCode::kInvalidArgument)
        << "no query sessions";
  }
  absl::StatusOr<std::string> file = client_->ExportMap(map_id);
  ASSERT_TRUE(file.ok()) << file.status();
  std::string corrupt = *file;
  corrupt[corrupt.size() / 2] ^= 0x5a;
  EXPECT_EQ(client_->ImportMap(corrupt, "corrupt").status().code(), absl::StatusCode::kDataLoss);
  EXPECT_EQ(client_->ImportMap(file->substr(0, file->size() / 2), "cut").status().code(),
            absl::StatusCode::kDataLoss);

  EXPECT_EQ(Snapshot(), before) << "a rejected request changed what is stored";
  EXPECT_TRUE(server_->Stop().ok()) << server_->Log();
}

// Occupies the only job thread with a long training job; returns its id.
int64_t StartLongTraining(Client& client, int64_t session_id) {
  v1::TrainAdapterRequest train;
  train.add_session_ids(session_id);
  *train.mutable_parameters() = ShortTraining();
  train.mutable_parameters()->set_epochs(1000000);
  absl::StatusOr<int64_t> job = client.TrainAdapter(train);
  EXPECT_TRUE(job.ok()) << job.status();
  return job.ok() ? *job : 0;
}

TEST_F(ValidationTest, QueuedBuildIsListedBuildingAndRefusesQueries) {
  StartServer({"--log-level", "warn", "--job-threads", "1"});
  const std::vector<int64_t> ids = UploadWorld();
  ASSERT_EQ(ids.size(), world_.size());
  const int64_t long_job = StartLongTraining(*client_, ids[0]);
  ASSERT_NE(long_job, 0);
  // The build waits behind the training job, so its map stays BUILDING.
  v1::BuildMapRequest build;
  build.set_session_id(ids[1]);
  *build.mutable_train() = ShortTraining();
  absl::StatusOr<v1::BuildMapResponse> queued = client_->BuildMap(build);
  ASSERT_TRUE(queued.ok()) << queued.status();
  EXPECT_NE(queued->map_id(), 0) << "BuildMap must reserve the map's id (maps.proto)";
  absl::StatusOr<v1::MapInfo> building = client_->GetMap(queued->map_id());
  ASSERT_TRUE(building.ok()) << building.status();
  EXPECT_EQ(building->state(), v1::MAP_STATE_BUILDING);
  const DescriptorMatrix one = world_[1].descriptors.topRows(1);
  EXPECT_EQ(client_->QueryPlace(queued->map_id(), one, 5, v1::SEARCH_MODE_DENSE).status().code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(client_->ExportMap(queued->map_id()).status().code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(client_->DeleteMap(queued->map_id()).code(), absl::StatusCode::kFailedPrecondition);
  ASSERT_TRUE(client_->CancelJob(queued->job_id()).ok());
  ASSERT_TRUE(client_->CancelJob(long_job).ok());
  absl::StatusOr<v1::MapInfo> failed = client_->GetMap(queued->map_id());
  ASSERT_TRUE(failed.ok()) << failed.status();
  EXPECT_EQ(failed->state(), v1::MAP_STATE_FAILED);
  EXPECT_EQ(client_->QueryPlace(queued->map_id(), one, 5, v1::SEARCH_MODE_DENSE).status().code(),
            absl::StatusCode::kFailedPrecondition);
}

TEST_F(ValidationTest, QueuedAndRunningJobsCanBeCancelledAndStoreNothing) {
  StartServer({"--log-level", "warn", "--job-threads", "1"});
  const std::vector<int64_t> ids = UploadWorld();
  ASSERT_EQ(ids.size(), world_.size());
  const int64_t long_job = StartLongTraining(*client_, ids[0]);
  ASSERT_NE(long_job, 0);
  v1::BuildMapRequest build;
  build.set_session_id(ids[1]);
  *build.mutable_train() = ShortTraining();
  absl::StatusOr<v1::BuildMapResponse> queued = client_->BuildMap(build);
  ASSERT_TRUE(queued.ok()) << queued.status();

  // The queued job is cancelled at once, the running one at its next epoch.
  absl::StatusOr<v1::JobProgress> cancelled_queued = client_->CancelJob(queued->job_id());
  ASSERT_TRUE(cancelled_queued.ok()) << cancelled_queued.status();
  EXPECT_EQ(cancelled_queued->state(), v1::JOB_STATE_CANCELLED);
  CommandResult cancel = RunCli(server_->target(), {"cancel", std::to_string(long_job)});
  EXPECT_EQ(cancel.exit_code, 0) << cancel.err;
  absl::StatusOr<v1::JobProgress> ended = client_->WatchJob(long_job);
  ASSERT_TRUE(ended.ok()) << ended.status();
  EXPECT_EQ(ended->state(), v1::JOB_STATE_CANCELLED);
  EXPECT_EQ(ended->kind(), v1::JOB_KIND_TRAIN_ADAPTER);
  EXPECT_EQ(ended->result_id(), 0);
  absl::StatusOr<std::vector<v1::AdapterInfo>> adapters = client_->ListAdapters();
  ASSERT_TRUE(adapters.ok());
  EXPECT_TRUE(adapters->empty()) << "a cancelled training stored an adapter";

  // The CLI follows a job to its end and reports a cancelled one as an error.
  CommandResult watch = RunCli(server_->target(), {"watch", std::to_string(long_job)});
  EXPECT_EQ(watch.exit_code, 1);
  EXPECT_TRUE(absl::StrContains(watch.err, "CANCELLED")) << watch.err;
  absl::StatusOr<std::vector<v1::MapInfo>> maps = client_->ListMaps();
  ASSERT_TRUE(maps.ok());
  for (const v1::MapInfo& map : *maps) EXPECT_NE(map.state(), v1::MAP_STATE_READY);
}

TEST(CliTest, UnreachableServerIsReportedClearly) {
  absl::StatusOr<int> port = PickFreeLoopbackPort();
  ASSERT_TRUE(port.ok());
  const std::string target = absl::StrCat("127.0.0.1:", *port);
  CommandResult result = RunCli(target, {"sessions"});
  EXPECT_EQ(result.exit_code, 1);
  EXPECT_TRUE(
      absl::StrContains(result.err, absl::StrCat("cannot reach flatvpr-server at ", target)))
      << result.err;
  EXPECT_TRUE(result.out.empty()) << result.out;
}

TEST(CliTest, BenchQueryRefusesNonLoopbackTargets) {
  CommandResult result =
      RunCli("192.0.2.1:50051", {"bench-query", "--map", "1", "--npy", "/nonexistent.npy"});
  EXPECT_EQ(result.exit_code, 1);
  EXPECT_TRUE(absl::StrContains(result.err, "PERMISSION_DENIED")) << result.err;
  EXPECT_TRUE(absl::StrContains(result.err, "192.0.2.1:50051")) << result.err;
}

TEST_F(ValidationTest, BenchQueryRunsABoundedLoadOnLoopback) {
  StartServer();
  const std::vector<int64_t> ids = UploadWorld();
  ASSERT_EQ(ids.size(), world_.size());
  const int64_t map_id = BuildMapWithTraining(ids[0]);
  ASSERT_NE(map_id, 0);
  CommandResult bench =
      RunCli(server_->target(),
             {"--json", "bench-query", "--map", std::to_string(map_id), "--npy",
              world_dir_ + "/" + world_[1].name + "/descriptors.npy", "--connections", "2",
              "--in-flight", "2", "--count", "300", "--warmup", "20", "--duration-s", "30"});
  ASSERT_EQ(bench.exit_code, 0) << bench.err;
  const nlohmann::json report = ParseJson(bench);
  EXPECT_EQ(report["queries"].get<int64_t>(), 300);
  EXPECT_EQ(report["errors"].get<int64_t>(), 0);
  EXPECT_GT(report["p50_us"].get<double>(), 0.0);
  EXPECT_LE(report["p50_us"].get<double>(), report["p99_us"].get<double>());
  EXPECT_GT(report["qps"].get<double>(), 0.0);
}

}  // namespace
}  // namespace flatvpr::integration
