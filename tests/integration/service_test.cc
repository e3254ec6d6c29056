// End-to-end tests of the map service: the real flatvpr-server binary on a
// loopback port, driven by the real client library and the real `flatvpr`
// CLI (see service_fixture.h for the world and the server set-up).
#include <map>
#include <string>
#include <vector>

#include "tests/integration/service_fixture.h"

namespace flatvpr::integration {
namespace {

TEST_F(ServiceTest, UploadTrainBuildQueryEvaluateExportImportRoundTrip) {
  StartServer();
  const std::string target = server_->target();

  // Upload the whole world with the CLI.
  CommandResult upload = RunCli(target, {"--json", "-q", "upload", "--world", world_dir_});
  ASSERT_EQ(upload.exit_code, 0) << upload.err;
  const nlohmann::json uploaded = ParseJson(upload);
  ASSERT_TRUE(uploaded.is_array()) << upload.out;
  ASSERT_EQ(uploaded.size(), world_.size());
  std::vector<int64_t> session_ids;
  for (size_t i = 0; i < world_.size(); ++i) {
    EXPECT_EQ(uploaded[i]["name"], world_[i].name);
    EXPECT_EQ(uploaded[i]["num_frames"].get<int64_t>(), world_[i].num_frames());
    session_ids.push_back(uploaded[i]["session_id"].get<int64_t>());
  }
  absl::StatusOr<v1::SessionInfo> info = client_->GetSession(session_ids[0]);
  ASSERT_TRUE(info.ok()) << info.status();
  EXPECT_EQ(info->name(), world_[0].name);
  EXPECT_EQ(info->descriptor_dim(), kDim);
  EXPECT_EQ(info->num_frames(), world_[0].num_frames());
  EXPECT_TRUE(info->has_odometry());
  EXPECT_DOUBLE_EQ(info->duration_s(),
                   world_[0].timestamps_s.back() - world_[0].timestamps_s.front());

  // Train an adapter on the first session, then build its map with it.
  std::vector<std::string> train_args = {"--json", "-q", "train-adapter", "--session",
                                         std::to_string(session_ids[0])};
  for (const std::string& flag : ShortTrainingFlags()) train_args.push_back(flag);
  CommandResult train = RunCli(target, train_args);
  ASSERT_EQ(train.exit_code, 0) << train.err;
  const int64_t adapter_id = ParseJson(train)["adapter_id"].get<int64_t>();
  absl::StatusOr<v1::AdapterInfo> adapter = client_->GetAdapter(adapter_id);
  ASSERT_TRUE(adapter.ok()) << adapter.status();
  EXPECT_EQ(adapter->config().descriptor_dim(), kDim);
  EXPECT_EQ(adapter->config().hidden_dim(), 32);
  EXPECT_EQ(adapter->metrics().epochs_run(), 3);

  CommandResult build =
      RunCli(target, {"--json", "-q", "build", "--session", std::to_string(session_ids[0]),
                      "--adapter", std::to_string(adapter_id), "--anchor-spacing-m", "100"});
  ASSERT_EQ(build.exit_code, 0) << build.err;
  const int64_t map_id = ParseJson(build)["map_id"].get<int64_t>();
  absl::StatusOr<v1::MapInfo> map = client_->GetMap(map_id);
  ASSERT_TRUE(map.ok()) << map.status();
  EXPECT_EQ(map->state(), v1::MAP_STATE_READY);
  EXPECT_EQ(map->adapter_id(), adapter_id);
  EXPECT_EQ(map->session_id(), session_ids[0]);
  EXPECT_EQ(map->num_anchors(), ExpectedUniformAnchors(world_[0], kAnchorSpacingM));
  EXPECT_EQ(map->metrics().num_source_frames(), world_[0].num_frames());

  // Query three frames of a query session through the library and the CLI.
  const DescriptorMatrix queries = world_[1].descriptors.middleRows(100, 3);
  absl::StatusOr<std::vector<v1::PlaceList>> places =
      client_->QueryPlace(map_id, queries, 5, v1::SEARCH_MODE_DENSE);
  ASSERT_TRUE(places.ok()) << places.status();
  ASSERT_EQ(places->size(), 3u);
  for (const v1::PlaceList& list : *places) {
    ASSERT_EQ(list.places_size(), 5);
    for (int r = 0; r < list.places_size(); ++r) {
      EXPECT_GE(list.places(r).arc_length_m(), 0.0);
      EXPECT_LE(list.places(r).arc_length_m(), map->length_m() + 1e-6);
      if (r > 0) {
        EXPECT_LE(list.places(r - 1).distance_sq(), list.places(r).distance_sq());
      }
    }
  }
  CommandResult query = RunCli(target, {"--json", "query", "--map", std::to_string(map_id), "--npy",
                                        world_dir_ + "/" + world_[1].name + "/descriptors.npy",
                                        "--row", "100", "--rows", "3", "-k", "5"});
  ASSERT_EQ(query.exit_code, 0) << query.err;
  const nlohmann::json cli_places = ParseJson(query);
  ASSERT_EQ(cli_places.size(), 3u);
  for (size_t q = 0; q < 3; ++q) {
    ASSERT_EQ(cli_places[q]["places"].size(), 5u);
    for (size_t r = 0; r < 5; ++r) {
      EXPECT_DOUBLE_EQ(cli_places[q]["places"][r]["arc_length_m"].get<double>(),
                       (*places)[q].places(r).arc_length_m());
    }
  }

  // Evaluate against the other two sessions: library and CLI agree, and the
  // summary is the documented function of the rows.
  v1::EvaluateMapRequest evaluate;
  evaluate.set_map_id(map_id);
  evaluate.add_query_session_ids(session_ids[1]);
  evaluate.add_query_session_ids(session_ids[2]);
  absl::StatusOr<v1::EvaluateMapResponse> result = client_->Evaluate(evaluate);
  ASSERT_TRUE(result.ok()) << result.status();
  ASSERT_EQ(result->rows_size(), 2);
  EXPECT_EQ(result->db_session_name(), world_[0].name);
  EXPECT_TRUE(result->has_baseline());
  EXPECT_TRUE(result->dense_at_source_frames());
  EXPECT_DOUBLE_EQ(result->tau_m(), 25.0);
  EXPECT_EQ(result->k_max(), 20);
  double mean_mrr_flat = 0, mean_mrr_base = 0, wins = 0;
  int total_queries = 0;
  for (int r = 0; r < 2; ++r) {
    const v1::EvaluationRow& row = result->rows(r);
    EXPECT_EQ(row.query_session_id(), session_ids[r + 1]);
    EXPECT_EQ(row.query_session_name(), world_[r + 1].name);
    EXPECT_EQ(row.flatvpr().num_queries(), world_[r + 1].num_frames());
    EXPECT_EQ(row.baseline().num_queries(), world_[r + 1].num_frames());
    ExpectMetricsConsistent(row.flatvpr());
    ExpectMetricsConsistent(row.baseline());
    mean_mrr_flat += row.flatvpr().mrr() / 2;
    mean_mrr_base += row.baseline().mrr() / 2;
    wins += row.flatvpr().mrr() > row.baseline().mrr() ? 0.5 : 0.0;
    total_queries += row.flatvpr().num_queries();
  }
  EXPECT_NEAR(result->mean_flatvpr().mrr(), mean_mrr_flat, 1e-12);
  EXPECT_NEAR(result->mean_baseline().mrr(), mean_mrr_base, 1e-12);
  EXPECT_EQ(result->mean_flatvpr().num_queries(), total_queries);
  EXPECT_DOUBLE_EQ(result->win_rate(), wins);
  EXPECT_NEAR(result->delta_mrr(), mean_mrr_flat - mean_mrr_base, 1e-12);

  CommandResult evaluate_cli = RunCli(
      target, {"--json", "evaluate", "--map", std::to_string(map_id)});  // every other session
  ASSERT_EQ(evaluate_cli.exit_code, 0) << evaluate_cli.err;
  const nlohmann::json evaluated = ParseJson(evaluate_cli);
  ASSERT_EQ(evaluated["rows"].size(), 2u);
  for (int r = 0; r < 2; ++r) {
    EXPECT_DOUBLE_EQ(evaluated["rows"][r]["flatvpr"]["mrr"].get<double>(),
                     result->rows(r).flatvpr().mrr());
    EXPECT_DOUBLE_EQ(evaluated["rows"][r]["baseline"]["recall_at_1"].get<double>(),
                     result->rows(r).baseline().recall_at_1());
  }
  CommandResult table = RunCli(target, {"evaluate", "--map", std::to_string(map_id)});
  ASSERT_EQ(table.exit_code, 0) << table.err;
  EXPECT_NE(table.out.find(world_[1].name), std::string::npos) << table.out;
  EXPECT_NE(table.out.find("win rate"), std::string::npos) << table.out;

  // Export, import: the imported map answers exactly as the original.
  const std::string map_file = dir_.File("map.fvpr");
  CommandResult exported =
      RunCli(target, {"export", "--map", std::to_string(map_id), "--out", map_file});
  ASSERT_EQ(exported.exit_code, 0) << exported.err;
  CommandResult imported = RunCli(target, {"--json", "import", map_file, "--name", "copy"});
  ASSERT_EQ(imported.exit_code, 0) << imported.err;
  const int64_t imported_id = ParseJson(imported)["map_id"].get<int64_t>();
  EXPECT_NE(imported_id, map_id);
  absl::StatusOr<v1::MapInfo> copy = client_->GetMap(imported_id);
  ASSERT_TRUE(copy.ok()) << copy.status();
  EXPECT_EQ(copy->state(), v1::MAP_STATE_READY);
  EXPECT_EQ(copy->name(), "copy");
  EXPECT_EQ(copy->num_anchors(), map->num_anchors());
  EXPECT_TRUE(MessageDifferencer::Equals(copy->parameters(), map->parameters()));
  // Segment and anchor modes depend on the map file alone: identical answers.
  // Dense mode reconstructs at the source session's frames, which the copy
  // has no session for: it samples every 1 m, and has no baseline.
  for (v1::SearchMode mode : {v1::SEARCH_MODE_SEGMENT, v1::SEARCH_MODE_ANCHORS}) {
    absl::StatusOr<std::vector<v1::PlaceList>> original =
        client_->QueryPlace(map_id, queries, 5, mode);
    absl::StatusOr<std::vector<v1::PlaceList>> copy_places =
        client_->QueryPlace(imported_id, queries, 5, mode);
    ASSERT_TRUE(original.ok() && copy_places.ok());
    for (size_t q = 0; q < 3; ++q) ExpectPlacesEqual((*copy_places)[q], (*original)[q]);
  }
  evaluate.set_mode(v1::SEARCH_MODE_SEGMENT);
  absl::StatusOr<v1::EvaluateMapResponse> segment_result = client_->Evaluate(evaluate);
  evaluate.set_map_id(imported_id);
  absl::StatusOr<v1::EvaluateMapResponse> copy_result = client_->Evaluate(evaluate);
  ASSERT_TRUE(segment_result.ok()) << segment_result.status();
  ASSERT_TRUE(copy_result.ok()) << copy_result.status();
  EXPECT_FALSE(copy_result->has_baseline());
  EXPECT_FALSE(copy_result->dense_at_source_frames());
  EXPECT_EQ(copy_result->win_rate(), 0.0);
  for (int r = 0; r < 2; ++r) {
    EXPECT_TRUE(MessageDifferencer::Equals(copy_result->rows(r).flatvpr(),
                                           segment_result->rows(r).flatvpr()));
    EXPECT_FALSE(copy_result->rows(r).has_baseline());
  }
  CommandResult copy_table = RunCli(target, {"evaluate", "--map", std::to_string(imported_id)});
  ASSERT_EQ(copy_table.exit_code, 0) << copy_table.err;
  EXPECT_NE(copy_table.out.find("no baseline"), std::string::npos) << copy_table.out;
  EXPECT_NE(copy_table.out.find("every 1 m"), std::string::npos) << copy_table.out;

  // The CLI's listings show what was stored.
  CommandResult maps = RunCli(target, {"--json", "maps"});
  ASSERT_EQ(maps.exit_code, 0) << maps.err;
  EXPECT_EQ(ParseJson(maps).size(), 2u);
  CommandResult sessions = RunCli(target, {"sessions"});
  ASSERT_EQ(sessions.exit_code, 0) << sessions.err;
  for (const Session& session : world_) {
    EXPECT_NE(sessions.out.find(session.name), std::string::npos) << sessions.out;
  }
  EXPECT_TRUE(server_->Stop().ok()) << server_->Log();
}

TEST_F(ServiceTest, RestartKeepsEveryCommittedSessionAdapterAndMap) {
  StartServer();
  const std::vector<int64_t> ids = UploadWorld();
  ASSERT_EQ(ids.size(), world_.size());
  const int64_t map_id = BuildMapWithTraining(ids[0]);
  ASSERT_NE(map_id, 0);
  const DescriptorMatrix queries = world_[2].descriptors.topRows(4);
  absl::StatusOr<std::vector<v1::PlaceList>> before =
      client_->QueryPlace(map_id, queries, 3, v1::SEARCH_MODE_SEGMENT);
  ASSERT_TRUE(before.ok()) << before.status();
  const std::string snapshot = Snapshot();

  // Graceful stop (SIGTERM) exits 0; a new process on the same file sees everything.
  ASSERT_TRUE(server_->Stop().ok()) << server_->Log();
  StartServer();
  EXPECT_EQ(Snapshot(), snapshot);
  absl::StatusOr<std::vector<v1::PlaceList>> after =
      client_->QueryPlace(map_id, queries, 3, v1::SEARCH_MODE_SEGMENT);
  ASSERT_TRUE(after.ok()) << after.status();
  for (size_t q = 0; q < before->size(); ++q) ExpectPlacesEqual((*after)[q], (*before)[q]);

  // And after a crash (SIGKILL) too: SQLite's WAL keeps committed work.
  server_->Kill();
  StartServer();
  EXPECT_EQ(Snapshot(), snapshot);
}

TEST_F(ServiceTest, SigkillDuringUploadLeavesNoPartialSession) {
  StartServer();
  absl::StatusOr<v1::UploadSessionResponse> kept =
      client_->UploadSession(world_[0], {.name = "kept", .season = "", .idempotency_key = ""});
  ASSERT_TRUE(kept.ok()) << kept.status();

  // A large session (40,000 frames of D = 32 in ~1 MiB messages); the server
  // is killed after the third message has been written.
  Session big;
  big.name = "big";
  const int frames = 40000;
  big.descriptors = DescriptorMatrix::Constant(frames, kDim, 0.25f);
  for (int i = 0; i < frames; ++i) {
    big.timestamps_s.push_back(i * 0.1);
    big.poses.push_back({0.1 * i, 0.0, 0.0});
  }
  int chunks = 0;
  absl::StatusOr<v1::UploadSessionResponse> cut = client_->UploadSession(
      big, {.name = "big", .season = "", .idempotency_key = ""}, [&](int64_t sent, int64_t total) {
        if (++chunks == 3) {
          ASSERT_LT(sent, total);
          server_->Kill();
        }
      });
  ASSERT_GE(chunks, 3);
  EXPECT_FALSE(cut.ok());

  StartServer();
  absl::StatusOr<std::vector<v1::SessionInfo>> sessions = client_->ListSessions();
  ASSERT_TRUE(sessions.ok()) << sessions.status();
  ASSERT_EQ(sessions->size(), 1u);
  EXPECT_EQ((*sessions)[0].session_id(), kept->session_id());
  EXPECT_EQ((*sessions)[0].name(), "kept");
  EXPECT_EQ((*sessions)[0].num_frames(), world_[0].num_frames());

  // The same upload, uninterrupted, then commits in full.
  absl::StatusOr<v1::UploadSessionResponse> full =
      client_->UploadSession(big, {.name = "big", .season = "", .idempotency_key = ""});
  ASSERT_TRUE(full.ok()) << full.status();
  EXPECT_EQ(full->num_frames(), frames);
}

TEST_F(ServiceTest, IdempotencyKeyMakesARepeatedUploadANoOp) {
  StartServer();
  const std::string session_dir = world_dir_ + "/" + world_[1].name;
  CommandResult first = RunCli(server_->target(), {"--json", "-q", "upload", session_dir,
                                                   "--idempotency-key", "robot-7/run-1"});
  ASSERT_EQ(first.exit_code, 0) << first.err;
  CommandResult second = RunCli(server_->target(), {"--json", "-q", "upload", session_dir,
                                                    "--idempotency-key", "robot-7/run-1"});
  ASSERT_EQ(second.exit_code, 0) << second.err;
  const nlohmann::json a = ParseJson(first)[0];
  const nlohmann::json b = ParseJson(second)[0];
  EXPECT_FALSE(a["deduplicated"].get<bool>());
  EXPECT_TRUE(b["deduplicated"].get<bool>());
  EXPECT_EQ(a["session_id"], b["session_id"]);
  absl::StatusOr<std::vector<v1::SessionInfo>> sessions = client_->ListSessions();
  ASSERT_TRUE(sessions.ok());
  ASSERT_EQ(sessions->size(), 1u);
  EXPECT_EQ((*sessions)[0].idempotency_key(), "robot-7/run-1");
  absl::StatusOr<std::map<std::string, std::string>> labels = io::ReadWorldLabels(world_dir_);
  ASSERT_TRUE(labels.ok());
  EXPECT_EQ((*sessions)[0].season(), labels->at(world_[1].name));
}

}  // namespace
}  // namespace flatvpr::integration
