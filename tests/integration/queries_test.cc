// End-to-end tests of the query side of the service beyond the round trip:
// QueryPlaceStream and Reconstruct through the client library and the CLI,
// deletes through the CLI, and EvaluateMap honouring the call's deadline.
#include <chrono>
#include <string>
#include <thread>
#include <vector>

#include "core/io/npy.h"
#include "core/map/map_codec.h"
#include "tests/integration/service_fixture.h"

namespace flatvpr::integration {
namespace {

// Arc length of every frame of `session` (cumulative planar distance).
std::vector<double> FrameArcLengths(const Session& session) {
  std::vector<double> s = {0.0};
  for (int i = 1; i < session.num_frames(); ++i) {
    s.push_back(s.back() + std::hypot(session.poses[i].x_m - session.poses[i - 1].x_m,
                                      session.poses[i].y_m - session.poses[i - 1].y_m));
  }
  return s;
}

class QueriesTest : public ServiceTest {
 protected:
  void SetUp() override {
    ServiceTest::SetUp();
    StartServer({"--log-level", "info"});  // request lines, for failure messages
    session_ids_ = UploadWorld();
    ASSERT_EQ(session_ids_.size(), world_.size());
    map_id_ = BuildMapWithTraining(session_ids_[0]);
    ASSERT_GT(map_id_, 0);
  }

  std::vector<int64_t> session_ids_;
  int64_t map_id_ = 0;
};

TEST_F(QueriesTest, StreamAnswersEachFrameAsTheBatchDoes) {
  const DescriptorMatrix queries = world_[1].descriptors.middleRows(200, 6);
  absl::StatusOr<std::vector<v1::PlaceList>> batch =
      client_->QueryPlace(map_id_, queries, 4, v1::SEARCH_MODE_DENSE);
  ASSERT_TRUE(batch.ok()) << batch.status();

  // Dense mode reconstructs at the source session's frames: every place is one.
  const std::vector<double> frame_s = FrameArcLengths(world_[0]);
  for (const v1::PlaceList& list : *batch) {
    for (const v1::Place& place : list.places()) {
      const auto nearest = std::lower_bound(frame_s.begin(), frame_s.end(),
                                            place.arc_length_m() - 1e-9);
      ASSERT_NE(nearest, frame_s.end());
      EXPECT_NEAR(*nearest, place.arc_length_m(), 1e-9);
    }
  }

  absl::StatusOr<std::unique_ptr<client::PlaceQueryStream>> stream =
      client_->OpenPlaceQueryStream(map_id_, 4, v1::SEARCH_MODE_DENSE);
  ASSERT_TRUE(stream.ok()) << stream.status();
  for (int row = 0; row < queries.rows(); ++row) {
    absl::StatusOr<v1::QueryPlaceResponse> answer =
        (*stream)->Query(queries.middleRows(row, 1), 1000 + row);
    ASSERT_TRUE(answer.ok()) << answer.status();
    EXPECT_EQ(answer->request_tag(), 1000u + row);
    ASSERT_EQ(answer->results_size(), 1);
    ExpectPlacesEqual(answer->results(0), (*batch)[row]);
  }
  EXPECT_TRUE((*stream)->Finish().ok());

  // A malformed request ends that stream with its code; a new stream works.
  absl::StatusOr<std::unique_ptr<client::PlaceQueryStream>> bad =
      client_->OpenPlaceQueryStream(map_id_, 4, v1::SEARCH_MODE_DENSE);
  ASSERT_TRUE(bad.ok());
  const DescriptorMatrix wrong_dim = DescriptorMatrix::Zero(1, kDim + 1);
  absl::StatusOr<v1::QueryPlaceResponse> refused = (*bad)->Query(wrong_dim, 1);
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument) << refused.status();
  EXPECT_EQ((*bad)->Query(queries.middleRows(0, 1), 2).status().code(),
            absl::StatusCode::kInvalidArgument);
  absl::StatusOr<std::unique_ptr<client::PlaceQueryStream>> again =
      client_->OpenPlaceQueryStream(map_id_, 4, v1::SEARCH_MODE_DENSE);
  ASSERT_TRUE(again.ok());
  absl::StatusOr<v1::QueryPlaceResponse> fine = (*again)->Query(queries.middleRows(0, 1), 3);
  ASSERT_TRUE(fine.ok()) << fine.status();
  ExpectPlacesEqual(fine->results(0), (*batch)[0]);

  // The CLI's --stream sends one request per row and prints what the batch does.
  const std::string npy = world_dir_ + "/" + world_[1].name + "/descriptors.npy";
  CommandResult streamed =
      RunCli(server_->target(), {"--json", "query", "--map", std::to_string(map_id_), "--npy", npy,
                                 "--row", "200", "--rows", "6", "-k", "4", "--stream"});
  ASSERT_EQ(streamed.exit_code, 0) << streamed.err;
  const nlohmann::json printed = ParseJson(streamed);
  ASSERT_EQ(printed.size(), 6u);
  for (size_t q = 0; q < 6; ++q) {
    ASSERT_EQ(printed[q]["places"].size(), 4u);
    for (size_t r = 0; r < 4; ++r) {
      EXPECT_DOUBLE_EQ(printed[q]["places"][r]["arc_length_m"].get<double>(),
                       (*batch)[q].places(r).arc_length_m());
    }
  }
}

TEST_F(QueriesTest, ReconstructByArcLengthAndPositionThroughLibraryAndCli) {
  absl::StatusOr<v1::MapInfo> map = client_->GetMap(map_id_);
  ASSERT_TRUE(map.ok());
  const std::vector<double> arc_lengths_m = {0.0, 50.0, 100.0, 333.3, map->length_m()};
  absl::StatusOr<client::Reconstruction> by_arc = client_->Reconstruct(map_id_, arc_lengths_m);
  ASSERT_TRUE(by_arc.ok()) << by_arc.status();
  ASSERT_EQ(by_arc->descriptors.rows(), 5);
  ASSERT_EQ(by_arc->descriptors.cols(), kDim);
  for (size_t i = 0; i < arc_lengths_m.size(); ++i) {
    EXPECT_DOUBLE_EQ(by_arc->arc_lengths_m[i], arc_lengths_m[i]);
  }
  // Linear between anchors: the midpoint of the first 100 m segment is the
  // mean of its ends (anchors sit at the first frame reaching each 100 m, so
  // s = 0 and s ≈ 100 are within a frame spacing of the anchors).
  const Eigen::VectorXf mid = by_arc->descriptors.row(1).transpose();
  const Eigen::VectorXf ends =
      0.5f * (by_arc->descriptors.row(0) + by_arc->descriptors.row(2)).transpose();
  EXPECT_LT((mid - ends).norm(), 0.1f * ends.norm());

  // Positions on the route are projected onto it: the pose of s = 333.3 m
  // maps back to (almost) the same arc length and the same descriptor.
  const Pose2 at = by_arc->poses[3];
  absl::StatusOr<client::Reconstruction> by_position =
      client_->ReconstructAtPositions(map_id_, {{at.x_m, at.y_m}});
  ASSERT_TRUE(by_position.ok()) << by_position.status();
  EXPECT_NEAR(by_position->arc_lengths_m[0], 333.3, 1e-6);
  EXPECT_LT((by_position->descriptors.row(0) - by_arc->descriptors.row(3)).norm(), 1e-5f);

  EXPECT_EQ(client_->Reconstruct(map_id_, {map->length_m() + 10.0}).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(client_->Reconstruct(map_id_ + 100, {1.0}).status().code(),
            absl::StatusCode::kNotFound);

  // The CLI writes the same descriptors to an NPY file.
  const std::string out = dir_.File("every100.npy");
  CommandResult cli = RunCli(server_->target(), {"reconstruct", "--map", std::to_string(map_id_),
                                                 "--every-m", "100", "--out", out});
  ASSERT_EQ(cli.exit_code, 0) << cli.err;
  absl::StatusOr<DescriptorMatrix> written = io::ReadNpyMatrix(out);
  ASSERT_TRUE(written.ok()) << written.status();
  const int expected_rows = static_cast<int>(std::floor(map->length_m() / 100.0)) + 1;
  ASSERT_EQ(written->rows(), expected_rows);
  EXPECT_EQ(written->row(0), by_arc->descriptors.row(0));
  EXPECT_EQ(written->row(1), by_arc->descriptors.row(2));
  CommandResult listed = RunCli(server_->target(), {"--json", "reconstruct", "--map",
                                                    std::to_string(map_id_), "--arc-lengths-m",
                                                    "50,100"});
  ASSERT_EQ(listed.exit_code, 0) << listed.err;
  EXPECT_EQ(ParseJson(listed).size(), 2u);
  CommandResult neither =
      RunCli(server_->target(), {"reconstruct", "--map", std::to_string(map_id_)});
  EXPECT_NE(neither.exit_code, 0);
  EXPECT_NE(neither.err.find("exactly one of"), std::string::npos) << neither.err;
}

TEST_F(QueriesTest, CliDeletesWhatNothingUsesAndRefusesTheRest) {
  absl::StatusOr<v1::MapInfo> map = client_->GetMap(map_id_);
  ASSERT_TRUE(map.ok());
  const std::string target = server_->target();
  const std::string before = Snapshot();

  // Refused while in use: the map's source session and its adapter.
  CommandResult session_in_use = RunCli(target, {"delete", "session", std::to_string(session_ids_[0])});
  EXPECT_NE(session_in_use.exit_code, 0);
  EXPECT_NE(session_in_use.err.find("FAILED_PRECONDITION"), std::string::npos)
      << session_in_use.err;
  CommandResult adapter_in_use =
      RunCli(target, {"delete", "adapter", std::to_string(map->adapter_id())});
  EXPECT_NE(adapter_in_use.exit_code, 0);
  EXPECT_NE(adapter_in_use.err.find("FAILED_PRECONDITION"), std::string::npos)
      << adapter_in_use.err;
  CommandResult unknown = RunCli(target, {"delete", "map", "999"});
  EXPECT_NE(unknown.exit_code, 0);
  EXPECT_NE(unknown.err.find("NOT_FOUND"), std::string::npos) << unknown.err;
  CommandResult bad_kind = RunCli(target, {"delete", "robot", "1"});
  EXPECT_NE(bad_kind.exit_code, 0);
  EXPECT_EQ(Snapshot(), before);

  // In order: the map, then its adapter and its session.
  CommandResult map_deleted = RunCli(target, {"--json", "delete", "map", std::to_string(map_id_)});
  ASSERT_EQ(map_deleted.exit_code, 0) << map_deleted.err;
  EXPECT_EQ(ParseJson(map_deleted)["deleted"], "map");
  EXPECT_EQ(client_->GetMap(map_id_).status().code(), absl::StatusCode::kNotFound);
  CommandResult adapter_deleted =
      RunCli(target, {"delete", "adapter", std::to_string(map->adapter_id())});
  ASSERT_EQ(adapter_deleted.exit_code, 0) << adapter_deleted.err;
  CommandResult session_deleted =
      RunCli(target, {"delete", "session", std::to_string(session_ids_[0])});
  ASSERT_EQ(session_deleted.exit_code, 0) << session_deleted.err;
  absl::StatusOr<std::vector<v1::SessionInfo>> sessions = client_->ListSessions();
  ASSERT_TRUE(sessions.ok());
  EXPECT_EQ(sessions->size(), world_.size() - 1);
}

TEST_F(QueriesTest, EvaluateMapHonoursTheCallDeadline) {
  v1::EvaluateMapRequest request;
  request.set_map_id(map_id_);
  request.add_query_session_ids(session_ids_[1]);
  request.add_query_session_ids(session_ids_[2]);
  // The server must stop the work itself (its own status, in its request
  // log) rather than finish an evaluation nobody waits for. The deadline
  // must be long enough for the request to reach the server (on a slow,
  // e.g. sanitizer, build 1 ms may expire in transit) and shorter than the
  // evaluation: doubled from 1 ms until the server reports it (bounded).
  const std::string expected =
      "method=/flatvpr.v1.EvaluationService/EvaluateMap code=DEADLINE_EXCEEDED";
  bool logged = false;
  for (int deadline_ms = 1; deadline_ms <= 256 && !logged; deadline_ms *= 2) {
    client::ClientOptions hurried;
    hurried.call_timeout = absl::Milliseconds(deadline_ms);
    absl::StatusOr<std::unique_ptr<Client>> client = Client::Connect(server_->target(), hurried);
    ASSERT_TRUE(client.ok()) << client.status();
    absl::StatusOr<v1::EvaluateMapResponse> late = (*client)->Evaluate(request);
    ASSERT_EQ(late.status().code(), absl::StatusCode::kDeadlineExceeded)
        << "deadline " << deadline_ms << " ms: " << late.status();
    for (int attempt = 0; attempt < 20 && !logged; ++attempt) {
      logged = server_->Log().find(expected) != std::string::npos;
      if (!logged) std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
  EXPECT_TRUE(logged) << server_->Log();

  // And it still serves: the same evaluation with time to run succeeds.
  absl::StatusOr<v1::EvaluateMapResponse> on_time = client_->Evaluate(request);
  ASSERT_TRUE(on_time.ok()) << on_time.status();
  EXPECT_EQ(on_time->rows_size(), 2);
}

TEST_F(QueriesTest, EmBuildsRecordTheirTableKeepTheBudgetAndFitAnchors) {
  const std::string target = server_->target();
  absl::StatusOr<v1::MapInfo> uniform = client_->GetMap(map_id_);
  ASSERT_TRUE(uniform.ok());
  const int64_t adapter_id = uniform->adapter_id();
  const std::string session = std::to_string(session_ids_[1]);

  // The whole loop: train, then one E/M round, rolled back to the best.
  std::vector<std::string> args = {"--json", "-q", "build", "--session", session, "--em",
                                   "--em-iterations", "1", "--em-epochs", "2"};
  for (const std::string& flag : ShortTrainingFlags()) args.push_back(flag);
  CommandResult em = RunCli(target, args);
  ASSERT_EQ(em.exit_code, 0) << em.err << server_->Log();
  const int64_t em_map = ParseJson(em)["map_id"].get<int64_t>();
  absl::StatusOr<v1::MapInfo> em_info = client_->GetMap(em_map);
  ASSERT_TRUE(em_info.ok()) << em_info.status();
  const v1::MapMetrics& metrics = em_info->metrics();
  ASSERT_EQ(metrics.em_iterations_size(), 3);  // identity, 0, 1
  EXPECT_EQ(metrics.em_iterations(0).iteration(), -1);
  EXPECT_FALSE(metrics.em_iterations(0).has_flat_loss());
  EXPECT_TRUE(metrics.em_iterations(2).has_flat_loss());
  double best_mrr = 0.0;
  for (const v1::EmIterationRow& row : metrics.em_iterations()) {
    best_mrr = std::max(best_mrr, row.validation_mrr());
  }
  EXPECT_EQ(metrics.em_iterations(metrics.em_best_iteration() + 1).validation_mrr(), best_mrr);
  EXPECT_EQ(em_info->parameters().anchors().method(), v1::ANCHOR_METHOD_EM);
  // The budget is the uniform count (of the training frames: within one).
  EXPECT_NEAR(em_info->num_anchors(), ExpectedUniformAnchors(world_[1], kAnchorSpacingM), 1);
  EXPECT_EQ(em_info->num_anchors(), metrics.em_iterations(metrics.em_best_iteration() + 1).num_anchors());

  // With a stored adapter: one E-step, exactly the uniform count, and the
  // table printed by the CLI is absent (no loop ran).
  CommandResult e_step = RunCli(target, {"build", "-q", "--session", session, "--adapter",
                                         std::to_string(adapter_id), "--em"});
  ASSERT_EQ(e_step.exit_code, 0) << e_step.err << server_->Log();
  absl::StatusOr<std::vector<v1::MapInfo>> maps = client_->ListMaps();
  ASSERT_TRUE(maps.ok());
  const v1::MapInfo& e_step_map = maps->back();
  EXPECT_EQ(e_step_map.num_anchors(), ExpectedUniformAnchors(world_[1], kAnchorSpacingM));
  EXPECT_EQ(e_step_map.metrics().em_iterations_size(), 0);

  // Fitted anchors (the default): least squares over the frames can only
  // lower the RMS interpolation error at the same anchors.
  CommandResult sampled = RunCli(target, {"--json", "-q", "build", "--session", session,
                                          "--adapter", std::to_string(adapter_id),
                                          "--sampled-anchors"});
  CommandResult fitted = RunCli(target, {"--json", "-q", "build", "--session", session,
                                         "--adapter", std::to_string(adapter_id)});
  ASSERT_EQ(sampled.exit_code, 0) << sampled.err << server_->Log();
  ASSERT_EQ(fitted.exit_code, 0) << fitted.err << server_->Log();
  absl::StatusOr<v1::MapInfo> sampled_info =
      client_->GetMap(ParseJson(sampled)["map_id"].get<int64_t>());
  absl::StatusOr<v1::MapInfo> fitted_info =
      client_->GetMap(ParseJson(fitted)["map_id"].get<int64_t>());
  ASSERT_TRUE(sampled_info.ok() && fitted_info.ok());
  EXPECT_EQ(fitted_info->num_anchors(), sampled_info->num_anchors());
  EXPECT_EQ(fitted_info->parameters().anchors().values(), v1::ANCHOR_VALUES_FITTED);
  EXPECT_EQ(sampled_info->parameters().anchors().values(), v1::ANCHOR_VALUES_SAMPLED);
  EXPECT_LT(fitted_info->metrics().reconstruction_rmse(),
            sampled_info->metrics().reconstruction_rmse());

  // Several traversals: the loop trains on both, validates on both and
  // weighs the robustness criterion (through the library's BuildMap).
  v1::BuildMapRequest multi;
  multi.set_session_id(session_ids_[1]);
  *multi.mutable_train() = ShortTraining();
  multi.mutable_anchors()->set_method(v1::ANCHOR_METHOD_EM);
  multi.mutable_anchors()->set_iterations(1);
  multi.mutable_anchors()->set_epochs_per_iteration(2);
  multi.mutable_anchors()->set_robustness_weight(0.5);
  multi.mutable_anchors()->add_traversal_session_ids(session_ids_[2]);
  absl::StatusOr<v1::BuildMapResponse> started = client_->BuildMap(multi);
  ASSERT_TRUE(started.ok()) << started.status();
  absl::StatusOr<v1::JobProgress> done = client_->WatchJob(started->job_id());
  ASSERT_TRUE(done.ok()) << done.status();
  ASSERT_EQ(done->state(), v1::JOB_STATE_SUCCEEDED) << done->message() << server_->Log();
  absl::StatusOr<v1::MapInfo> multi_info = client_->GetMap(started->map_id());
  ASSERT_TRUE(multi_info.ok());
  EXPECT_EQ(multi_info->metrics().em_iterations_size(), 3);
  absl::StatusOr<v1::AdapterInfo> multi_adapter = client_->GetAdapter(multi_info->adapter_id());
  ASSERT_TRUE(multi_adapter.ok());
  EXPECT_EQ(multi_adapter->session_ids_size(), 2);

  // Out-of-range EM parameters are refused before anything is stored.
  const std::string before = Snapshot();
  CommandResult bad = RunCli(target, {"build", "--session", session, "--adapter",
                                      std::to_string(adapter_id), "--em", "--keep-ratio", "2"});
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("INVALID_ARGUMENT"), std::string::npos) << bad.err;
  EXPECT_NE(bad.err.find("keep_ratio"), std::string::npos) << bad.err;
  CommandResult stray = RunCli(target, {"build", "--session", session, "--adapter",
                                        std::to_string(adapter_id), "--em-iterations", "3"});
  EXPECT_NE(stray.exit_code, 0);
  v1::BuildMapRequest own = multi;
  own.mutable_anchors()->add_traversal_session_ids(session_ids_[1]);
  EXPECT_EQ(client_->BuildMap(own).status().code(), absl::StatusCode::kInvalidArgument);
  v1::BuildMapRequest unknown = multi;
  unknown.mutable_anchors()->add_traversal_session_ids(999);
  EXPECT_EQ(client_->BuildMap(unknown).status().code(), absl::StatusCode::kNotFound);
  v1::BuildMapRequest stored = multi;
  stored.set_adapter_id(adapter_id);  // replaces train: traversals need training
  EXPECT_EQ(client_->BuildMap(stored).status().code(), absl::StatusCode::kInvalidArgument);
  v1::BuildMapRequest uniform_with_em_fields;
  uniform_with_em_fields.set_session_id(session_ids_[1]);
  uniform_with_em_fields.set_adapter_id(adapter_id);
  uniform_with_em_fields.mutable_anchors()->set_robustness_weight(1.0);
  EXPECT_EQ(client_->BuildMap(uniform_with_em_fields).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(Snapshot(), before);
}

TEST_F(QueriesTest, Float16StorageHalvesWeightsAndAnchorsAndSurvivesExport) {
  const std::string target = server_->target();
  absl::StatusOr<v1::MapInfo> map32 = client_->GetMap(map_id_);
  ASSERT_TRUE(map32.ok());
  absl::StatusOr<v1::AdapterInfo> adapter32 = client_->GetAdapter(map32->adapter_id());
  ASSERT_TRUE(adapter32.ok());

  std::vector<std::string> train = {"--json", "-q", "train-adapter", "--session",
                                    std::to_string(session_ids_[0]), "--weight-storage",
                                    "float16"};
  for (const std::string& flag : ShortTrainingFlags()) train.push_back(flag);
  CommandResult trained = RunCli(target, train);
  ASSERT_EQ(trained.exit_code, 0) << trained.err << server_->Log();
  const int64_t adapter16 = ParseJson(trained)["adapter_id"].get<int64_t>();
  absl::StatusOr<v1::AdapterInfo> info16 = client_->GetAdapter(adapter16);
  ASSERT_TRUE(info16.ok());
  EXPECT_EQ(info16->parameters().weight_storage(), v1::VALUE_STORAGE_FLOAT16);
  // Half the weight bytes, within the file's fixed header and texts.
  EXPECT_LT(info16->weights_bytes(), adapter32->weights_bytes() / 2 + 2048);
  EXPECT_GT(info16->weights_bytes(), adapter32->weights_bytes() / 2 - 2048);

  CommandResult built = RunCli(target, {"--json", "-q", "build", "--session",
                                        std::to_string(session_ids_[0]), "--adapter",
                                        std::to_string(map32->adapter_id()), "--anchor-storage",
                                        "float16"});
  ASSERT_EQ(built.exit_code, 0) << built.err << server_->Log();
  const int64_t map16 = ParseJson(built)["map_id"].get<int64_t>();
  absl::StatusOr<v1::MapInfo> info = client_->GetMap(map16);
  ASSERT_TRUE(info.ok());
  EXPECT_EQ(info->parameters().anchor_storage(), v1::VALUE_STORAGE_FLOAT16);
  ASSERT_EQ(info->num_anchors(), map32->num_anchors());
  // Anchors: 2·D + 36 bytes instead of 4·D + 36 (sparse_map.h's accounting).
  EXPECT_EQ(map32->storage_bytes() - info->storage_bytes(),
            static_cast<int64_t>(info->num_anchors()) * 2 * kDim);

  // It answers (almost) as the float32 map does, and keeps float16 through
  // export and import.
  const DescriptorMatrix queries = world_[1].descriptors.middleRows(300, 4);
  auto a = client_->QueryPlace(map_id_, queries, 1, v1::SEARCH_MODE_SEGMENT);
  auto b = client_->QueryPlace(map16, queries, 1, v1::SEARCH_MODE_SEGMENT);
  ASSERT_TRUE(a.ok() && b.ok());
  for (int q = 0; q < 4; ++q) {
    EXPECT_NEAR((*a)[q].places(0).arc_length_m(), (*b)[q].places(0).arc_length_m(), 1.0);
  }
  const std::string file = dir_.File("map16.fvpr");
  ASSERT_EQ(RunCli(target, {"export", "--map", std::to_string(map16), "--out", file}).exit_code, 0);
  CommandResult imported = RunCli(target, {"--json", "import", file});
  ASSERT_EQ(imported.exit_code, 0) << imported.err;
  absl::StatusOr<v1::MapInfo> copy = client_->GetMap(ParseJson(imported)["map_id"].get<int64_t>());
  ASSERT_TRUE(copy.ok());
  EXPECT_EQ(copy->storage_bytes(), info->storage_bytes());
  auto c = client_->QueryPlace(copy->map_id(), queries, 1, v1::SEARCH_MODE_SEGMENT);
  ASSERT_TRUE(c.ok());
  for (int q = 0; q < 4; ++q) ExpectPlacesEqual((*c)[q], (*b)[q]);

  CommandResult bad = RunCli(target, {"build", "--session", std::to_string(session_ids_[0]),
                                      "--adapter", std::to_string(map32->adapter_id()),
                                      "--anchor-storage", "float8"});
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("float32 or float16"), std::string::npos) << bad.err;
}

TEST_F(QueriesTest, L2AndCosineMapsOfOneSessionDifferOnlyInTheMetric) {
  const std::string target = server_->target();
  absl::StatusOr<v1::MapInfo> trained = client_->GetMap(map_id_);
  ASSERT_TRUE(trained.ok());
  // The world's descriptors are unit-norm: cosine is the default.
  EXPECT_EQ(trained->parameters().metric(), v1::METRIC_COSINE);
  const std::vector<std::string> build = {"--json", "-q", "build", "--session",
                                          std::to_string(session_ids_[0]), "--adapter",
                                          std::to_string(trained->adapter_id())};
  std::vector<int64_t> ids;
  for (const char* metric : {"l2", "cosine"}) {
    std::vector<std::string> args = build;
    args.insert(args.end(), {"--metric", metric});
    CommandResult built = RunCli(target, args);
    ASSERT_EQ(built.exit_code, 0) << built.err << server_->Log();
    ids.push_back(ParseJson(built)["map_id"].get<int64_t>());
  }
  absl::StatusOr<v1::MapInfo> l2 = client_->GetMap(ids[0]);
  absl::StatusOr<v1::MapInfo> cosine = client_->GetMap(ids[1]);
  ASSERT_TRUE(l2.ok() && cosine.ok());
  EXPECT_EQ(l2->parameters().metric(), v1::METRIC_L2);
  EXPECT_EQ(cosine->parameters().metric(), v1::METRIC_COSINE);
  // Everything else of the two MapInfos is equal but identity and time.
  v1::MapInfo a = *l2, b = *cosine;
  for (v1::MapInfo* info : {&a, &b}) {
    info->clear_map_id();
    info->clear_job_id();
    info->clear_created_unix_ms();
    info->mutable_parameters()->clear_metric();
  }
  EXPECT_EQ(a.SerializeAsString(), b.SerializeAsString()) << a.DebugString() << b.DebugString();
  // The stored files: the same adapter, anchors, polyline and texts but the
  // metric.
  absl::StatusOr<std::string> l2_file = client_->ExportMap(ids[0]);
  absl::StatusOr<std::string> cosine_file = client_->ExportMap(ids[1]);
  ASSERT_TRUE(l2_file.ok() && cosine_file.ok());
  absl::StatusOr<map::MapFileContents> x = map::DecodeMapFile(*l2_file);
  absl::StatusOr<map::MapFileContents> y = map::DecodeMapFile(*cosine_file);
  ASSERT_TRUE(x.ok() && y.ok());
  EXPECT_EQ(x->metric, map::Metric::kL2);
  EXPECT_EQ(y->metric, map::Metric::kCosine);
  EXPECT_EQ(x->adapter_bytes, y->adapter_bytes);
  EXPECT_EQ(x->anchor_storage, y->anchor_storage);
  EXPECT_TRUE(x->sparse_map.anchor_descriptors() == y->sparse_map.anchor_descriptors());
  ASSERT_EQ(x->sparse_map.anchors().size(), y->sparse_map.anchors().size());
  for (size_t i = 0; i < x->sparse_map.anchors().size(); ++i) {
    EXPECT_EQ(x->sparse_map.anchors()[i].arc_length_m, y->sparse_map.anchors()[i].arc_length_m);
  }
  // And they rank differently only through the metric: a query scaled by a
  // constant keeps its cosine answer and, in general, not its L2 one.
  const DescriptorMatrix queries = world_[1].descriptors.middleRows(200, 3);
  const DescriptorMatrix scaled = 3.0f * queries;
  auto c1 = client_->QueryPlace(ids[1], queries, 1, v1::SEARCH_MODE_SEGMENT);
  auto c3 = client_->QueryPlace(ids[1], scaled, 1, v1::SEARCH_MODE_SEGMENT);
  ASSERT_TRUE(c1.ok() && c3.ok());
  for (int q = 0; q < 3; ++q) {
    EXPECT_NEAR((*c1)[q].places(0).arc_length_m(), (*c3)[q].places(0).arc_length_m(), 1e-6);
  }

  // An L2 map's file is a version-1 file (what servers before the metric
  // wrote): imported, it ranks by L2 and answers as the map it came from.
  EXPECT_EQ(static_cast<uint8_t>((*l2_file)[8]), 1u);  // the format version's low byte
  absl::StatusOr<v1::ImportMapResponse> import = client_->ImportMap(*l2_file, "old");
  ASSERT_TRUE(import.ok()) << import.status();
  const int64_t imported = import->map_id();
  absl::StatusOr<v1::MapInfo> old = client_->GetMap(imported);
  ASSERT_TRUE(old.ok());
  EXPECT_EQ(old->parameters().metric(), v1::METRIC_L2);
  // (Segment mode: dense mode of a built map reconstructs at its source
  // frames' arc lengths, an imported one every metre.)
  auto original = client_->QueryPlace(ids[0], queries, 3, v1::SEARCH_MODE_SEGMENT);
  auto copy = client_->QueryPlace(imported, queries, 3, v1::SEARCH_MODE_SEGMENT);
  ASSERT_TRUE(original.ok() && copy.ok());
  for (int q = 0; q < 3; ++q) ExpectPlacesEqual((*copy)[q], (*original)[q]);

  CommandResult bad = RunCli(target, {"build", "--session", std::to_string(session_ids_[0]),
                                      "--metric", "dot"});
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("l2 or cosine"), std::string::npos) << bad.err;
}

// A sequence of L frames of another season, spaced about `spacing_m` apart
// by that season's own trajectory, ending at frame `end`: its frames (oldest
// first) and the distances between them.
struct FrameSequence {
  std::vector<int> frames;
  std::vector<double> step_m;
};

FrameSequence SequenceEndingAt(const Session& season, int end, int length, double spacing_m) {
  const std::vector<double> s = FrameArcLengths(season);
  FrameSequence out;
  out.frames.push_back(end);
  int i = end;
  while (static_cast<int>(out.frames.size()) < length && i > 0) {
    const double target = s[out.frames.back()] - spacing_m;
    while (i > 0 && s[i] > target) --i;
    out.frames.push_back(i);
  }
  std::reverse(out.frames.begin(), out.frames.end());
  for (size_t j = 1; j < out.frames.size(); ++j) {
    out.step_m.push_back(s[out.frames[j]] - s[out.frames[j - 1]]);
  }
  return out;
}

DescriptorMatrix Rows(const DescriptorMatrix& m, const std::vector<int>& rows) {
  DescriptorMatrix out(static_cast<Eigen::Index>(rows.size()), m.cols());
  for (size_t i = 0; i < rows.size(); ++i) out.row(i) = m.row(rows[i]);
  return out;
}

TEST_F(QueriesTest, SequencesEndNearTheRobotAndAOneFrameSequenceIsAPlaceQuery) {
  const Session& season = world_[1];
  // One frame: the sequence's answer is dense QueryPlace's.
  const DescriptorMatrix one = season.descriptors.middleRows(300, 1);
  absl::StatusOr<v1::PlaceList> single = client_->QueryPlaceSequence(map_id_, one, {}, 5);
  absl::StatusOr<std::vector<v1::PlaceList>> place =
      client_->QueryPlace(map_id_, one, 5, v1::SEARCH_MODE_DENSE);
  ASSERT_TRUE(single.ok() && place.ok()) << single.status() << place.status();
  ASSERT_EQ(single->places_size(), 5);
  EXPECT_NEAR(single->places(0).arc_length_m(), (*place)[0].places(0).arc_length_m(), 1e-6);
  EXPECT_NEAR(single->places(0).distance_sq(), (*place)[0].places(0).distance_sq(), 1e-4);

  // Ten frames 5 m apart: the best end place is where the last frame was
  // taken, on most of the route (the synthetic seasons differ in appearance).
  absl::StatusOr<std::unique_ptr<client::SequenceQueryStream>> stream =
      client_->OpenSequenceQueryStream(map_id_, 3);
  ASSERT_TRUE(stream.ok()) << stream.status();
  int ends = 0, near = 0, near_backwards = 0;
  for (int end = 100; end < season.num_frames(); end += 50) {
    const FrameSequence seq = SequenceEndingAt(season, end, 10, 5.0);
    ASSERT_EQ(seq.frames.size(), 10u);
    const DescriptorMatrix frames = Rows(season.descriptors, seq.frames);
    absl::StatusOr<v1::PlaceList> answer =
        client_->QueryPlaceSequence(map_id_, frames, seq.step_m, 3);
    ASSERT_TRUE(answer.ok()) << answer.status();
    ASSERT_GE(answer->places_size(), 1);
    const v1::Pose2& found = answer->places(0).pose();
    const double error = std::hypot(found.x_m() - season.poses[end].x_m,
                                    found.y_m() - season.poses[end].y_m);
    ++ends;
    if (error <= 25.0) ++near;
    // The stream answers each window as the unary call does.
    absl::StatusOr<v1::QueryPlaceSequenceResponse> streamed =
        (*stream)->Query(frames, seq.step_m, 7000 + end);
    ASSERT_TRUE(streamed.ok()) << streamed.status();
    EXPECT_EQ(streamed->request_tag(), 7000u + end);
    ExpectPlacesEqual(streamed->places(), *answer);
    // Driving the route backwards: the reversed window ends at its oldest frame.
    std::vector<int> reversed_frames(seq.frames.rbegin(), seq.frames.rend());
    std::vector<double> reversed_steps(seq.step_m.rbegin(), seq.step_m.rend());
    absl::StatusOr<v1::PlaceList> back = client_->QueryPlaceSequence(
        map_id_, Rows(season.descriptors, reversed_frames), reversed_steps, 3);
    ASSERT_TRUE(back.ok()) << back.status();
    ASSERT_GE(back->places_size(), 1);
    const Pose2& oldest = season.poses[seq.frames.front()];
    if (std::hypot(back->places(0).pose().x_m() - oldest.x_m,
                   back->places(0).pose().y_m() - oldest.y_m) <= 25.0) {
      ++near_backwards;
    }
  }
  EXPECT_TRUE((*stream)->Finish().ok());
  ASSERT_GE(ends, 10);
  EXPECT_GE(near, ends * 8 / 10) << near << " of " << ends << " within 25 m";
  EXPECT_GE(near_backwards, ends * 8 / 10) << near_backwards << " of " << ends << " backwards";

  // Bad sequences are refused, naming the problem; the map is unharmed.
  const FrameSequence seq = SequenceEndingAt(season, 400, 4, 5.0);
  const DescriptorMatrix frames = Rows(season.descriptors, seq.frames);
  auto code_of = [&](const v1::QueryPlaceSequenceRequest& request) {
    return client_->QueryPlaceSequenceRaw(request).status();
  };
  v1::QueryPlaceSequenceRequest good;
  good.set_map_id(map_id_);
  good.set_k(3);
  good.set_descriptors_f32(std::string(reinterpret_cast<const char*>(frames.data()),
                                       sizeof(float) * frames.size()));
  for (const double step : seq.step_m) good.add_step_m(step);
  ASSERT_TRUE(client_->QueryPlaceSequenceRaw(good).ok());
  v1::QueryPlaceSequenceRequest r = good;
  r.mutable_step_m()->RemoveLast();
  absl::Status status = code_of(r);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("step_m has 2"), std::string::npos) << status;
  r = good;
  r.set_step_m(1, -1.0);
  EXPECT_EQ(code_of(r).code(), absl::StatusCode::kInvalidArgument);
  r = good;
  r.set_scale_slack(1.0);
  status = code_of(r);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("scale_slack"), std::string::npos) << status;
  r = good;
  r.set_k(0);
  EXPECT_EQ(code_of(r).code(), absl::StatusCode::kInvalidArgument);
  r = good;
  r.set_map_id(map_id_ + 1000);
  EXPECT_EQ(code_of(r).code(), absl::StatusCode::kNotFound);
  // The CLI: rows of an NPY file as one sequence with a constant step.
  const std::string npy = dir_.File("sequence.npy");
  ASSERT_TRUE(io::WriteNpyMatrix(npy, frames).ok());
  CommandResult cli = RunCli(server_->target(),
                             {"--json", "query", "--map", std::to_string(map_id_), "--npy", npy,
                              "--rows", "4", "--sequence", "--step-m", "5", "-k", "2"});
  ASSERT_EQ(cli.exit_code, 0) << cli.err;
  const nlohmann::json j = ParseJson(cli);
  ASSERT_EQ(j.size(), 1u);
  EXPECT_EQ(j[0]["row"].get<int>(), 3);
  EXPECT_EQ(j[0]["sequence_rows"].get<int>(), 4);
  CommandResult wrong = RunCli(server_->target(), {"query", "--map", std::to_string(map_id_),
                                                   "--npy", npy, "--rows", "4", "--sequence"});
  EXPECT_NE(wrong.exit_code, 0);
  EXPECT_NE(wrong.err.find("--step"), std::string::npos) << wrong.err;
}

TEST_F(QueriesTest, APosePriorRestrictsAndReweightsPlaceQueries) {
  // Frames of another season: the map's top place, with and without a prior
  // around the frame's true position (a GPS fix some metres off).
  const Session& season = world_[1];
  std::vector<int> rows;
  for (int i = 20; i < season.num_frames(); i += 40) rows.push_back(i);
  const DescriptorMatrix queries = Rows(season.descriptors, rows);
  int near_plain = 0, near_disc = 0, near_gaussian = 0;
  for (size_t j = 0; j < rows.size(); ++j) {
    const Pose2& truth = season.poses[rows[j]];
    v1::PlacePrior disc;
    disc.mutable_disc()->mutable_center()->set_x_m(truth.x_m + 12.0);
    disc.mutable_disc()->mutable_center()->set_y_m(truth.y_m - 9.0);
    disc.mutable_disc()->set_radius_m(40.0);
    v1::PlacePrior gaussian;
    gaussian.mutable_gaussian()->mutable_mean()->set_x_m(truth.x_m + 12.0);
    gaussian.mutable_gaussian()->mutable_mean()->set_y_m(truth.y_m - 9.0);
    for (const double c : {225.0, 0.0, 0.0, 0.0, 225.0, 0.0, 0.0, 0.0, 1.0}) {
      gaussian.mutable_gaussian()->add_covariance(c);  // σ 15 m
    }
    const DescriptorMatrix q = queries.middleRows(j, 1);
    auto plain = client_->QueryPlace(map_id_, q, 5, v1::SEARCH_MODE_DENSE);
    auto in_disc = client_->QueryPlace(map_id_, q, 5, v1::SEARCH_MODE_DENSE, &disc);
    auto weighted = client_->QueryPlace(map_id_, q, 5, v1::SEARCH_MODE_DENSE, &gaussian);
    ASSERT_TRUE(plain.ok() && in_disc.ok() && weighted.ok())
        << plain.status() << in_disc.status() << weighted.status();
    const auto error = [&](const v1::Place& p) {
      return std::hypot(p.pose().x_m() - truth.x_m, p.pose().y_m() - truth.y_m);
    };
    ASSERT_GE((*plain)[0].places_size(), 1);
    ASSERT_GE((*in_disc)[0].places_size(), 1);
    ASSERT_GE((*weighted)[0].places_size(), 1);
    near_plain += error((*plain)[0].places(0)) <= 25.0;
    near_disc += error((*in_disc)[0].places(0)) <= 25.0;
    near_gaussian += error((*weighted)[0].places(0)) <= 25.0;
    // Every place lies in the disc; a Gaussian's come best score first.
    for (const v1::Place& p : (*in_disc)[0].places()) {
      EXPECT_LE(std::hypot(p.pose().x_m() - truth.x_m - 12.0, p.pose().y_m() - truth.y_m + 9.0),
                40.0 + 1e-6);
      EXPECT_EQ(p.score(), 0.0);
    }
    for (int r = 1; r < (*weighted)[0].places_size(); ++r) {
      EXPECT_GE((*weighted)[0].places(r - 1).score(), (*weighted)[0].places(r).score());
    }
  }
  const int n = static_cast<int>(rows.size());
  ASSERT_GE(n, 10);
  // The map alone is wrong on some frames (12 of 15 within 25 m when this
  // was written); a prior 15 m off the truth corrects some of them (13 with
  // the 40 m disc, 14 with the 15 m Gaussian). The disc cannot break a
  // correct answer: a place within 25 m of the truth lies inside it.
  EXPECT_LT(near_plain, n);
  EXPECT_GE(near_disc, near_plain) << near_plain << " of " << n << " without the prior";
  EXPECT_GT(near_gaussian, near_plain) << near_plain << " of " << n << " without the prior";

  // A prior far from the route finds nothing; bad priors name the problem.
  v1::PlacePrior far;
  far.mutable_disc()->mutable_center()->set_x_m(1e6);
  far.mutable_disc()->set_radius_m(10.0);
  auto none = client_->QueryPlace(map_id_, queries.middleRows(0, 2), 5, v1::SEARCH_MODE_SEGMENT,
                                  &far);
  ASSERT_TRUE(none.ok()) << none.status();
  ASSERT_EQ(none->size(), 2u);
  EXPECT_EQ((*none)[0].places_size(), 0);
  const auto refused = [&](const v1::PlacePrior& prior, const std::string& names) {
    auto answer = client_->QueryPlace(map_id_, queries.middleRows(0, 1), 5,
                                      v1::SEARCH_MODE_DENSE, &prior);
    EXPECT_EQ(answer.status().code(), absl::StatusCode::kInvalidArgument) << names;
    EXPECT_NE(answer.status().message().find(names), std::string::npos) << answer.status();
  };
  refused(v1::PlacePrior(), "no region");
  v1::PlacePrior bad = far;
  bad.mutable_disc()->set_radius_m(-1.0);
  refused(bad, "radius_m");
  bad.mutable_gaussian()->add_covariance(1.0);
  refused(bad, "9 values");
  bad.mutable_gaussian()->clear_covariance();
  for (const double c : {1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0}) {
    bad.mutable_gaussian()->add_covariance(c);  // [[1, 2], [2, 1]] is indefinite
  }
  refused(bad, "positive definite");

  // The CLI: --near with --radius-m, and with --sigma-m (the score printed).
  const std::string npy = world_dir_ + "/" + season.name + "/descriptors.npy";
  const Pose2& truth = season.poses[rows[3]];
  const std::string near = absl::StrCat(truth.x_m, ",", truth.y_m);
  CommandResult cli = RunCli(server_->target(),
                             {"--json", "query", "--map", std::to_string(map_id_), "--npy", npy,
                              "--row", std::to_string(rows[3]), "--near", near, "--radius-m",
                              "30", "-k", "3"});
  ASSERT_EQ(cli.exit_code, 0) << cli.err;
  const nlohmann::json j = ParseJson(cli);
  ASSERT_EQ(j.size(), 1u);
  for (const nlohmann::json& place : j[0]["places"]) {
    EXPECT_LE(std::hypot(place["pose"]["x_m"].get<double>() - truth.x_m,
                         place["pose"]["y_m"].get<double>() - truth.y_m),
              30.0 + 1e-6);
  }
  CommandResult text = RunCli(server_->target(),
                              {"query", "--map", std::to_string(map_id_), "--npy", npy, "--row",
                               std::to_string(rows[3]), "--near", near, "--sigma-m", "15"});
  ASSERT_EQ(text.exit_code, 0) << text.err;
  EXPECT_NE(text.out.find("score"), std::string::npos) << text.out;
  CommandResult both = RunCli(server_->target(),
                              {"query", "--map", std::to_string(map_id_), "--npy", npy, "--near",
                               near, "--sigma-m", "15", "--radius-m", "3"});
  EXPECT_NE(both.exit_code, 0);
  EXPECT_NE(both.err.find("exactly one"), std::string::npos) << both.err;
}

TEST_F(QueriesTest, CodedMapsAreBuiltQueriedEvaluatedAndExportedAsVersion4) {
  const std::string target = server_->target();
  absl::StatusOr<v1::MapInfo> anchors = client_->GetMap(map_id_);
  ASSERT_TRUE(anchors.ok());
  const std::string adapter = std::to_string(anchors->adapter_id());
  const std::string session = std::to_string(session_ids_[0]);
  CommandResult built = RunCli(target, {"--json", "-q", "build", "--session", session,
                                        "--adapter", adapter, "--knots-m", "8",
                                        "--knot-bytes", "8"});
  ASSERT_EQ(built.exit_code, 0) << built.err << server_->Log();
  const int64_t coded_id = ParseJson(built)["map_id"].get<int64_t>();
  absl::StatusOr<v1::MapInfo> coded = client_->GetMap(coded_id);
  ASSERT_TRUE(coded.ok()) << coded.status();
  EXPECT_EQ(coded->parameters().knots().spacing_m(), 8.0);
  EXPECT_EQ(coded->parameters().knots().code_bytes(), 8);
  // Knots every ~8 m over the ~800 m route; the map's bytes are its polyline
  // and 8 bytes a knot; the codebook (K = 256 centroids of 32 floats) apart.
  EXPECT_NEAR(coded->num_anchors(), coded->length_m() / 8.0, 2.0);
  EXPECT_EQ(coded->storage_bytes(),
            int64_t{coded->num_polyline_points()} * 32 + int64_t{coded->num_anchors()} * 8 + 8);
  EXPECT_EQ(coded->metrics().codebook_bytes(), 256 * kDim * 4);
  EXPECT_LT(coded->storage_bytes(), anchors->storage_bytes());

  // Evaluated against every other season, it beats the 100 m anchor map.
  v1::EvaluateMapRequest request;
  request.add_query_session_ids(session_ids_[1]);
  request.add_query_session_ids(session_ids_[2]);
  request.set_map_id(map_id_);
  absl::StatusOr<v1::EvaluateMapResponse> of_anchors = client_->Evaluate(request);
  request.set_map_id(coded_id);
  absl::StatusOr<v1::EvaluateMapResponse> of_coded = client_->Evaluate(request);
  ASSERT_TRUE(of_anchors.ok() && of_coded.ok()) << of_anchors.status() << of_coded.status();
  EXPECT_TRUE(of_coded->has_baseline());
  EXPECT_GT(of_coded->mean_flatvpr().mrr(), of_anchors->mean_flatvpr().mrr());

  // Exported, it is a version-4 file; imported, it answers as the original.
  absl::StatusOr<std::string> file = client_->ExportMap(coded_id);
  ASSERT_TRUE(file.ok()) << file.status();
  EXPECT_EQ(static_cast<uint8_t>((*file)[8]), 4u);
  absl::StatusOr<v1::ImportMapResponse> imported = client_->ImportMap(*file, "coded copy");
  ASSERT_TRUE(imported.ok()) << imported.status();
  const DescriptorMatrix queries = world_[1].descriptors.middleRows(250, 4);
  for (const v1::SearchMode mode : {v1::SEARCH_MODE_DENSE, v1::SEARCH_MODE_SEGMENT}) {
    auto original = client_->QueryPlace(coded_id, queries, 3, mode);
    auto copy = client_->QueryPlace(imported->map_id(), queries, 3, mode);
    ASSERT_TRUE(original.ok() && copy.ok()) << original.status() << copy.status();
    for (int q = 0; q < queries.rows(); ++q) {
      // Dense mode of an imported map samples every metre (no source
      // session): the same place within a metre.
      EXPECT_NEAR((*original)[q].places(0).arc_length_m(), (*copy)[q].places(0).arc_length_m(),
                  1.0);
    }
  }

  // Without an adapter, the codebook trained on another session: built and
  // evaluated the same way.
  CommandResult raw = RunCli(target, {"--json", "-q", "build", "--session", session,
                                      "--identity-adapter", "--knots-m", "8", "--knot-bytes", "8",
                                      "--codebook-session", std::to_string(session_ids_[1])});
  ASSERT_EQ(raw.exit_code, 0) << raw.err << server_->Log();
  request.set_map_id(ParseJson(raw)["map_id"].get<int64_t>());
  absl::StatusOr<v1::EvaluateMapResponse> of_raw = client_->Evaluate(request);
  ASSERT_TRUE(of_raw.ok()) << of_raw.status();
  EXPECT_GT(of_raw->mean_flatvpr().mrr(), of_anchors->mean_flatvpr().mrr());

  // Bad codings are refused, naming the field.
  CommandResult ragged = RunCli(target, {"build", "--session", session, "--adapter", adapter,
                                         "--knots-m", "8", "--knot-bytes", "5"});
  EXPECT_NE(ragged.exit_code, 0);
  EXPECT_NE(ragged.err.find("code_bytes 5 must divide"), std::string::npos) << ragged.err;
  CommandResult tiny = RunCli(target, {"build", "--session", session, "--adapter", adapter,
                                       "--knots-m", "0.1"});
  EXPECT_NE(tiny.exit_code, 0);
  EXPECT_NE(tiny.err.find("knots.spacing_m"), std::string::npos) << tiny.err;
}

}  // namespace
}  // namespace flatvpr::integration
