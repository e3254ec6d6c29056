// flatvpr backup (AdminService.Backup) while the server serves traffic, and
// flatvpr-server --restore: the restored database holds every session and
// map, identical.
#include <atomic>
#include <fstream>
#include <filesystem>
#include <thread>

#include "server/auth.h"
#include "tests/integration/service_fixture.h"

namespace flatvpr::integration {
namespace {

class BackupTest : public ServiceTest {};

TEST_F(BackupTest, OnlineBackupRestoresEverySessionAndMap) {
  StartServer();
  const std::vector<int64_t> sessions = UploadWorld();
  ASSERT_EQ(static_cast<int>(sessions.size()), kSessions);
  const int64_t map_id = BuildMapWithTraining(sessions[0]);
  ASSERT_GT(map_id, 0);

  // Traffic during the backup: queries, and a session upload that commits
  // while the backup runs (it may or may not be in the snapshot).
  std::atomic<bool> stop{false};
  std::atomic<int> queries{0};
  std::thread load([&] {
    absl::StatusOr<std::unique_ptr<Client>> own = Client::Connect(server_->target());
    if (!own.ok()) return;
    for (int i = 0; i < 2000 && !stop.load(); ++i) {
      if ((*own)->QueryPlace(map_id, world_[1].descriptors.middleRows(i % 100, 1), 3,
                             v1::SEARCH_MODE_DENSE)
              .ok()) {
        ++queries;
      }
    }
  });
  const std::string backup = dir_.File("backup.db");
  const CommandResult backed_up = RunCli(server_->target(), {"--json", "backup", "--out", backup});
  stop = true;
  load.join();
  ASSERT_EQ(backed_up.exit_code, 0) << backed_up.err << server_->Log();
  const nlohmann::json info = ParseJson(backed_up);
  EXPECT_EQ(info["bytes"].get<int64_t>(), static_cast<int64_t>(std::filesystem::file_size(backup)));
  EXPECT_EQ(info["sha256"].get<std::string>().size(), 64u);
  EXPECT_EQ(info["schema_version"].get<int>(), 4);
  EXPECT_FALSE(std::filesystem::exists(backup + ".partial"));
  EXPECT_GT(queries.load(), 0);  // the server kept answering

  // What the original holds, to compare.
  absl::StatusOr<std::vector<v1::SessionInfo>> original_sessions = client_->ListSessions();
  absl::StatusOr<std::vector<v1::MapInfo>> original_maps = client_->ListMaps();
  ASSERT_TRUE(original_sessions.ok() && original_maps.ok());
  std::vector<Session> original_frames;
  for (const v1::SessionInfo& s : *original_sessions) {
    absl::StatusOr<Session> frames = client_->DownloadSession(s.session_id());
    ASSERT_TRUE(frames.ok()) << frames.status();
    original_frames.push_back(*std::move(frames));
  }
  absl::StatusOr<std::string> original_map_file = client_->ExportMap(map_id);
  ASSERT_TRUE(original_map_file.ok());

  // Restore into a new database and serve it.
  const std::string restored_db = dir_.File("restored.db");
  const CommandResult restored =
      RunCommand(FLATVPR_SERVER_BIN_FOR_TEST, {"--restore", backup, "--db", restored_db}, 60);
  ASSERT_EQ(restored.exit_code, 0) << restored.err;
  EXPECT_NE(restored.out.find(info["sha256"].get<std::string>()), std::string::npos);
  // Restoring over an existing database is refused and changes nothing.
  const auto size_before = std::filesystem::file_size(restored_db);
  const CommandResult again =
      RunCommand(FLATVPR_SERVER_BIN_FOR_TEST, {"--restore", backup, "--db", restored_db}, 60);
  EXPECT_EQ(again.exit_code, 1);
  EXPECT_NE(again.err.find("exists"), std::string::npos) << again.err;
  EXPECT_EQ(std::filesystem::file_size(restored_db), size_before);
  // A file that is not a database is refused.
  const std::string junk = dir_.File("junk.db");
  std::ofstream(junk) << "not a database";
  const CommandResult bad =
      RunCommand(FLATVPR_SERVER_BIN_FOR_TEST, {"--restore", junk, "--db", dir_.File("x.db")}, 60);
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_FALSE(std::filesystem::exists(dir_.File("x.db")));

  absl::StatusOr<std::unique_ptr<ServerProcess>> second =
      ServerProcess::Start(restored_db, {"--log-level", "warn"});
  ASSERT_TRUE(second.ok()) << second.status();
  absl::StatusOr<std::unique_ptr<Client>> copy = Client::Connect((*second)->target());
  ASSERT_TRUE(copy.ok());
  absl::StatusOr<std::vector<v1::SessionInfo>> copy_sessions = (*copy)->ListSessions();
  absl::StatusOr<std::vector<v1::MapInfo>> copy_maps = (*copy)->ListMaps();
  ASSERT_TRUE(copy_sessions.ok() && copy_maps.ok());
  ASSERT_EQ(copy_sessions->size(), original_sessions->size());
  for (size_t i = 0; i < copy_sessions->size(); ++i) {
    EXPECT_TRUE(MessageDifferencer::Equals((*copy_sessions)[i], (*original_sessions)[i]));
    absl::StatusOr<Session> frames = (*copy)->DownloadSession((*copy_sessions)[i].session_id());
    ASSERT_TRUE(frames.ok()) << frames.status();
    EXPECT_EQ(frames->timestamps_s, original_frames[i].timestamps_s);
    EXPECT_TRUE(frames->descriptors == original_frames[i].descriptors);
  }
  ASSERT_EQ(copy_maps->size(), original_maps->size());
  for (size_t i = 0; i < copy_maps->size(); ++i) {
    EXPECT_TRUE(MessageDifferencer::Equals((*copy_maps)[i], (*original_maps)[i]));
  }
  absl::StatusOr<std::string> copy_map_file = (*copy)->ExportMap(map_id);
  ASSERT_TRUE(copy_map_file.ok());
  EXPECT_EQ(*copy_map_file, *original_map_file);
  // And it answers queries as the original does.
  absl::StatusOr<std::vector<v1::PlaceList>> a =
      client_->QueryPlace(map_id, world_[1].descriptors.topRows(5), 3, v1::SEARCH_MODE_DENSE);
  absl::StatusOr<std::vector<v1::PlaceList>> b =
      (*copy)->QueryPlace(map_id, world_[1].descriptors.topRows(5), 3, v1::SEARCH_MODE_DENSE);
  ASSERT_TRUE(a.ok() && b.ok());
  for (size_t q = 0; q < a->size(); ++q) ExpectPlacesEqual((*a)[q], (*b)[q]);
}

TEST_F(BackupTest, BackupNeedsTheAdminRole) {
  const std::string config = dir_.File("server.jsonc");
  std::ofstream(config) << "{\"api_keys\": [{\"name\": \"w\", \"role\": \"write\", \"sha256\": \""
                        << server::Sha256Hex("wk") << "\"}, {\"name\": \"a\", \"role\": \"admin\", "
                        << "\"sha256\": \"" << server::Sha256Hex("ak") << "\"}]}";
  StartServer({"--log-level", "warn", "--config", config});
  const CommandResult denied =
      RunCli(server_->target(), {"--api-key", "wk", "backup", "--out", dir_.File("b.db")});
  EXPECT_NE(denied.exit_code, 0);
  EXPECT_NE(denied.err.find("PERMISSION_DENIED"), std::string::npos) << denied.err;
  EXPECT_FALSE(std::filesystem::exists(dir_.File("b.db")));
  EXPECT_FALSE(std::filesystem::exists(dir_.File("b.db.partial")));
  const CommandResult allowed =
      RunCli(server_->target(), {"--api-key", "ak", "backup", "--out", dir_.File("b.db")});
  EXPECT_EQ(allowed.exit_code, 0) << allowed.err;
  EXPECT_TRUE(std::filesystem::exists(dir_.File("b.db")));
}

}  // namespace
}  // namespace flatvpr::integration
