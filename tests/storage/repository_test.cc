#include "storage/repository.h"

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/learn/adapter_codec.h"
#include "core/map/map_codec.h"
#include "core/map/sparse_map.h"
#include "tests/storage/test_session.h"

namespace flatvpr::storage {
namespace {

bool Contains(const absl::Status& status, std::string_view text) {
  return std::string_view(status.message().data(), status.message().size()).find(text) !=
         std::string_view::npos;
}

SessionMetadata Meta(const std::string& name, int dim,
                     std::optional<std::string> key = std::nullopt) {
  return SessionMetadata{name, "2012-04-29", dim, std::move(key)};
}

std::string AdapterBytes(int dim, uint32_t seed) {
  learn::AdapterConfig config;
  config.descriptor_dim = dim;
  config.hidden_dim = 8;
  return learn::EncodeAdapter(learn::Adapter::Initialize(config, seed), {"{\"epochs\":3}"});
}

map::MapFileContents MakeMapContents(const Session& session, int anchor_every) {
  std::vector<int> anchors;
  for (int i = 0; i < session.num_frames(); i += anchor_every) anchors.push_back(i);
  if (anchors.back() != session.num_frames() - 1) anchors.push_back(session.num_frames() - 1);
  absl::StatusOr<map::SparseMap> sparse =
      map::BuildSparseMap(session.poses, session.descriptors, anchors, 0.1);
  EXPECT_TRUE(sparse.ok()) << sparse.status();
  return map::MapFileContents{"", *std::move(sparse), R"({"anchor_interval_m":10})",
                              R"({"built_by":"test"})"};
}

bool SameFloats(const DescriptorMatrix& a, const DescriptorMatrix& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

// Runs one statement on the database file through a separate raw connection
// (to damage or inspect it as another program would).
void RawExec(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  char* error = nullptr;
  EXPECT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &error), SQLITE_OK)
      << (error ? error : "");
  sqlite3_free(error);
  sqlite3_close(db);
}
int64_t RawCount(const std::string& path, const std::string& sql) {
  sqlite3* db = nullptr;
  EXPECT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  sqlite3_stmt* stmt = nullptr;
  EXPECT_EQ(sqlite3_prepare_v2(db, sql.c_str(), -1, &stmt, nullptr), SQLITE_OK);
  EXPECT_EQ(sqlite3_step(stmt), SQLITE_ROW);
  const int64_t count = sqlite3_column_int64(stmt, 0);
  sqlite3_finalize(stmt);
  sqlite3_close(db);
  return count;
}

// Flips one bit of a stored map file, as a bad disk would.
void FlipMapFileByte(const std::string& path, MapId id, size_t offset) {
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path.c_str(), &db), SQLITE_OK);
  sqlite3_stmt* stmt = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(db, "SELECT map_file FROM maps WHERE id = ?", -1, &stmt, nullptr),
            SQLITE_OK);
  sqlite3_bind_int64(stmt, 1, id.value);
  ASSERT_EQ(sqlite3_step(stmt), SQLITE_ROW);
  std::string blob(static_cast<const char*>(sqlite3_column_blob(stmt, 0)),
                   static_cast<size_t>(sqlite3_column_bytes(stmt, 0)));
  sqlite3_finalize(stmt);
  ASSERT_LT(offset, blob.size());
  blob[offset] ^= 0x01;
  ASSERT_EQ(sqlite3_prepare_v2(db, "UPDATE maps SET map_file = ? WHERE id = ?", -1, &stmt, nullptr),
            SQLITE_OK);
  sqlite3_bind_blob(stmt, 1, blob.data(), static_cast<int>(blob.size()), SQLITE_TRANSIENT);
  sqlite3_bind_int64(stmt, 2, id.value);
  EXPECT_EQ(sqlite3_step(stmt), SQLITE_DONE);
  sqlite3_finalize(stmt);
  sqlite3_close(db);
}

class RepositoryTest : public ::testing::Test {
 protected:
  void SetUp() override {
    path_ = ::testing::TempDir() + "flatvpr_repo_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name() + ".db";
    RemoveFiles();
  }
  void TearDown() override { RemoveFiles(); }
  void RemoveFiles() {
    for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path_ + suffix).c_str());
  }
  std::unique_ptr<Repository> OpenOrDie(RepositoryOptions options = {}) {
    absl::StatusOr<std::unique_ptr<Repository>> repo = Repository::Open(path_, std::move(options));
    EXPECT_TRUE(repo.ok()) << repo.status();
    return repo.ok() ? *std::move(repo) : nullptr;
  }
  // A session, an adapter and a map built from it.
  struct Stored {
    SessionId session;
    AdapterId adapter;
    MapId map;
  };
  Stored StoreSessionAdapterMap(Repository* repo, int dim = 8) {
    Stored out;
    const Session session = MakeSession(60, dim, 7);
    out.session = *repo->CreateSession(Meta("spring", dim), session);
    absl::StatusOr<AdapterId> adapter =
        repo->CreateAdapter({"shared", R"({"hidden":8})", {out.session}, R"({"loss":0.1})"},
                            AdapterBytes(dim, 3));
    EXPECT_TRUE(adapter.ok()) << adapter.status();
    out.adapter = *adapter;
    absl::StatusOr<MapId> map = repo->CreateMap(
        {"spring-100m", out.session, out.adapter, R"({"mrr":0.9})"}, MakeMapContents(session, 10));
    EXPECT_TRUE(map.ok()) << map.status();
    out.map = *map;
    return out;
  }

  std::string path_;
};

// ---- Opening, schema, migrations ----

TEST_F(RepositoryTest, OpenCreatesTheCurrentSchemaInWalMode) {
  auto repo = OpenOrDie();
  ASSERT_NE(repo, nullptr);
  EXPECT_EQ(*repo->SchemaVersion(), kSchemaVersion);
  EXPECT_TRUE(repo->ListSessions()->empty());
  EXPECT_TRUE(repo->ListJobs()->empty());
  repo.reset();
  EXPECT_EQ(RawCount(path_, "PRAGMA user_version"), kSchemaVersion);
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open(path_.c_str(), &db), SQLITE_OK);
  sqlite3_stmt* stmt = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(db, "PRAGMA journal_mode", -1, &stmt, nullptr), SQLITE_OK);
  ASSERT_EQ(sqlite3_step(stmt), SQLITE_ROW);
  EXPECT_STREQ(reinterpret_cast<const char*>(sqlite3_column_text(stmt, 0)), "wal");
  sqlite3_finalize(stmt);
  sqlite3_close(db);
}

TEST_F(RepositoryTest, ReopeningKeepsEveryCommittedObject) {
  const Session session = MakeSession(60, 8, 7);
  Stored stored;
  JobId job;
  {
    auto repo = OpenOrDie();
    stored = StoreSessionAdapterMap(repo.get());
    job = *repo->CreateJob("build_map", R"({"session":1})");
  }
  auto repo = OpenOrDie();
  ASSERT_EQ(repo->ListSessions()->size(), 1u);
  absl::StatusOr<Session> loaded = repo->LoadSession(stored.session);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_TRUE(SameFloats(loaded->descriptors, session.descriptors));
  EXPECT_EQ(repo->GetAdapter(stored.adapter)->name, "shared");
  EXPECT_TRUE(repo->LoadMap(stored.map).ok());
  EXPECT_EQ(repo->GetJob(job)->kind, "build_map");
}

TEST_F(RepositoryTest, NewerSchemaVersionIsRefusedWithFailedPrecondition) {
  OpenOrDie();
  RawExec(path_, "PRAGMA user_version = 99");
  const absl::Status status = Repository::Open(path_).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(Contains(status, "99")) << status;
  EXPECT_TRUE(Contains(status, "newer")) << status;
  // Nothing was changed by the refused open.
  EXPECT_EQ(RawCount(path_, "PRAGMA user_version"), 99);
}

TEST_F(RepositoryTest, MigratesAVersion1DatabaseForwardKeepingData) {
  SessionId id;
  {
    RepositoryOptions v1;
    v1.target_schema_version = 1;
    auto repo = OpenOrDie(v1);
    EXPECT_EQ(*repo->SchemaVersion(), 1);
    id = *repo->CreateSession(Meta("old", 4), MakeSession(5, 4, 1));
    EXPECT_FALSE(repo->CreateJob("build_map", "{}").ok());  // no jobs table yet
  }
  EXPECT_EQ(RawCount(path_, "SELECT count(*) FROM sqlite_master WHERE name = 'jobs'"), 0);
  auto repo = OpenOrDie();
  EXPECT_EQ(*repo->SchemaVersion(), kSchemaVersion);
  EXPECT_EQ(repo->GetSessionInfo(id)->name, "old");
  EXPECT_TRUE(repo->CreateJob("build_map", "{}").ok());
  // A version-2 database is not migrated "down" to 1.
  repo.reset();
  RepositoryOptions v1;
  v1.target_schema_version = 1;
  EXPECT_EQ(Repository::Open(path_, v1).status().code(), absl::StatusCode::kFailedPrecondition);
}

TEST_F(RepositoryTest, FileThatIsNotADatabaseIsDataLoss) {
  {
    std::ofstream out(path_, std::ios::binary);
    out << std::string(4096, 'x');
  }
  const absl::Status status = Repository::Open(path_).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << status;
  EXPECT_FALSE(Contains(status, path_)) << status;
}

TEST_F(RepositoryTest, InvalidOptionsAreInvalidArgument) {
  RepositoryOptions options;
  options.busy_timeout_ms = -1;
  EXPECT_EQ(Repository::Open(path_, options).status().code(), absl::StatusCode::kInvalidArgument);
  options = {};
  options.target_schema_version = kSchemaVersion + 1;
  EXPECT_EQ(Repository::Open(path_, options).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(RepositoryInMemory, WorksWithoutAFile) {
  absl::StatusOr<std::unique_ptr<Repository>> repo = Repository::Open(":memory:");
  ASSERT_TRUE(repo.ok()) << repo.status();
  EXPECT_TRUE((*repo)->CreateSession(Meta("m", 4), MakeSession(3, 4, 2)).ok());
  EXPECT_EQ((*repo)->ListSessions()->size(), 1u);
}

// ---- Sessions ----

TEST_F(RepositoryTest, SessionRoundTripIsBitExactWithStats) {
  auto repo = OpenOrDie();
  const Session session = MakeSession(40, 16, 3);
  absl::StatusOr<SessionId> id = repo->CreateSession(Meta("winter", 16), session);
  ASSERT_TRUE(id.ok()) << id.status();
  absl::StatusOr<Session> loaded = repo->LoadSession(*id);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->name, "winter");
  EXPECT_TRUE(SameFloats(loaded->descriptors, session.descriptors));
  ASSERT_EQ(loaded->num_frames(), 40);
  ASSERT_EQ(loaded->odometry.size(), 40u);
  for (int i = 0; i < 40; ++i) {
    EXPECT_EQ(loaded->timestamps_s[i], session.timestamps_s[i]);
    EXPECT_EQ(loaded->poses[i].x_m, session.poses[i].x_m);
    EXPECT_EQ(loaded->poses[i].y_m, session.poses[i].y_m);
    EXPECT_EQ(loaded->poses[i].theta_rad, session.poses[i].theta_rad);
    EXPECT_EQ(loaded->odometry[i].y_m, session.odometry[i].y_m);
  }
  const SessionInfo info = *repo->GetSessionInfo(*id);
  EXPECT_EQ(info.id, *id);
  EXPECT_EQ(info.label, "2012-04-29");
  EXPECT_EQ(info.num_frames, 40);
  EXPECT_EQ(info.descriptor_dim, 16);
  EXPECT_TRUE(info.has_odometry);
  EXPECT_FALSE(info.idempotency_key.has_value());
  EXPECT_DOUBLE_EQ(info.duration_s, 0.5 * 39);
  double length_m = 0.0;
  for (int i = 1; i < 40; ++i) {
    length_m += std::hypot(session.poses[i].x_m - session.poses[i - 1].x_m,
                           session.poses[i].y_m - session.poses[i - 1].y_m);
  }
  EXPECT_NEAR(info.length_m, length_m, 1e-9);
  EXPECT_GT(info.created_at_unix_ms, 1'600'000'000'000);

  // Without odometry.
  const SessionId bare = *repo->CreateSession(Meta("bare", 16), MakeSession(5, 16, 4, false));
  EXPECT_FALSE(repo->GetSessionInfo(bare)->has_odometry);
  EXPECT_TRUE(repo->LoadSession(bare)->odometry.empty());
}

TEST_F(RepositoryTest, LoadSessionPosesSkipsTheDescriptors) {
  auto repo = OpenOrDie();
  const Session session = MakeSession(25, 16, 5);
  const SessionId id = *repo->CreateSession(Meta("poses", 16), session);
  absl::StatusOr<Session> poses = repo->LoadSessionPoses(id);
  ASSERT_TRUE(poses.ok()) << poses.status();
  EXPECT_EQ(poses->name, "poses");
  EXPECT_EQ(poses->descriptors.size(), 0);
  ASSERT_EQ(poses->num_frames(), 25);
  ASSERT_EQ(poses->odometry.size(), 25u);
  for (int i = 0; i < 25; ++i) {
    EXPECT_EQ(poses->timestamps_s[i], session.timestamps_s[i]);
    EXPECT_EQ(poses->poses[i].x_m, session.poses[i].x_m);
    EXPECT_EQ(poses->poses[i].theta_rad, session.poses[i].theta_rad);
    EXPECT_EQ(poses->odometry[i].x_m, session.odometry[i].x_m);
  }
  EXPECT_EQ(repo->LoadSessionPoses(SessionId{999}).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(RepositoryTest, InvalidSessionsAreRejectedAndNothingIsStored) {
  auto repo = OpenOrDie();
  const Session good = MakeSession(10, 4, 1);
  struct Case {
    const char* what;
    SessionMetadata meta;
    Session session;
    const char* message;
  };
  std::vector<Case> cases;
  cases.push_back({"empty name", Meta("", 4), good, "name"});
  cases.push_back({"no frames", Meta("s", 4), MakeSession(0, 4, 1), "no frames"});
  cases.push_back({"dimension mismatch", Meta("s", 8), good, "dimension 4"});
  cases.push_back({"zero dimension", Meta("s", 0), good, "descriptor_dim"});
  Session nan_descriptor = good;
  nan_descriptor.descriptors(6, 2) = std::numeric_limits<float>::quiet_NaN();
  cases.push_back({"NaN descriptor", Meta("s", 4), nan_descriptor, "frame 6"});
  Session inf_pose = good;
  inf_pose.poses[3].y_m = std::numeric_limits<double>::infinity();
  cases.push_back({"infinite pose", Meta("s", 4), inf_pose, "frame 3"});
  Session duplicate = good;
  duplicate.timestamps_s[5] = duplicate.timestamps_s[4];
  cases.push_back({"duplicate timestamp", Meta("s", 4), duplicate, "frame 5"});
  Session unsorted = good;
  std::swap(unsorted.timestamps_s[7], unsorted.timestamps_s[8]);
  cases.push_back({"unsorted timestamps", Meta("s", 4), unsorted, "frame 8"});
  Session short_odometry = good;
  short_odometry.odometry.pop_back();
  cases.push_back({"odometry count", Meta("s", 4), short_odometry, "odometry"});
  Session short_timestamps = good;
  short_timestamps.timestamps_s.pop_back();
  cases.push_back({"timestamp count", Meta("s", 4), short_timestamps, "timestamps"});
  for (const Case& c : cases) {
    const absl::Status status = repo->CreateSession(c.meta, c.session).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << c.what << ": " << status;
    EXPECT_TRUE(Contains(status, c.message)) << c.what << ": " << status;
  }
  EXPECT_TRUE(repo->ListSessions()->empty());
  repo.reset();
  EXPECT_EQ(RawCount(path_, "SELECT count(*) FROM frames"), 0);
}

TEST_F(RepositoryTest, NamesLabelsAndKeysMustBePrintableUtf8) {
  auto repo = OpenOrDie();
  const Session good = MakeSession(10, 4, 1);
  struct Case {
    const char* what;
    SessionMetadata meta;
    const char* message;
  };
  const std::vector<Case> cases = {
      {"stray continuation byte", Meta("a\x80" "b", 4), "byte 1 (0x80)"},
      {"invalid lead byte", Meta("ab\xff", 4), "byte 2 (0xff)"},
      {"truncated sequence", Meta("euro \xe2\x82", 4), "byte 5"},
      {"overlong slash", Meta("\xc0\xaf", 4), "byte 0"},
      {"overlong 3-byte", Meta("\xe0\x80\xaf", 4), "byte 0"},
      {"UTF-16 surrogate", Meta("x\xed\xa0\x80", 4), "byte 1"},
      {"above U+10FFFF", Meta("\xf4\x90\x80\x80", 4), "byte 0"},
      {"newline", Meta("two\nlines", 4), "byte 3 (0x0a)"},
      {"NUL", Meta(std::string("nul\0x", 5), 4), "byte 3 (0x00)"},
      {"DEL", Meta("del\x7f", 4), "byte 3"},
      {"C1 control U+0085", Meta("c1\xc2\x85", 4), "byte 2"},
      {"too long", Meta(std::string(257, 'n'), 4), "257 bytes"},
      {"label", SessionMetadata{"ok", "bad\tlabel", 4, std::nullopt}, "session label"},
      {"key", Meta("ok", 4, std::string("k\xff")), "idempotency key"},
      {"empty key", Meta("ok", 4, std::string()), "idempotency key is empty"},
  };
  for (const Case& c : cases) {
    const absl::Status status = repo->CreateSession(c.meta, good).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << c.what << ": " << status;
    EXPECT_TRUE(Contains(status, c.message)) << c.what << ": " << status;
  }
  EXPECT_TRUE(repo->ListSessions()->empty());
  // Printable UTF-8 of every length class is accepted and kept byte for byte.
  const std::string name = "Stra\xc3\x9f" "e \xe2\x80\x93 \xf0\x9f\x9a\x97";  // "Straße – 🚗"
  absl::StatusOr<SessionId> id = repo->CreateSession(Meta(name, 4), good);
  ASSERT_TRUE(id.ok()) << id.status();
  EXPECT_EQ(repo->GetSessionInfo(*id)->name, name);
  // Map and adapter names are checked the same way.
  absl::StatusOr<AdapterId> adapter =
      repo->CreateAdapter({"tab\there", "{}", {*id}, "{}"}, AdapterBytes(4, 1));
  EXPECT_EQ(adapter.status().code(), absl::StatusCode::kInvalidArgument) << adapter.status();
}

TEST_F(RepositoryTest, ImportedAdapterNameIsCutOnACharacterBoundary) {
  auto repo = OpenOrDie();
  const Stored stored = StoreSessionAdapterMap(repo.get());
  absl::StatusOr<std::string> file = repo->ExportMapFile(stored.map);
  ASSERT_TRUE(file.ok()) << file.status();
  // 127 two-byte characters = 254 bytes, a full-length map name whose
  // adapter name must be cut to make room for " adapter".
  std::string name;
  for (int i = 0; i < 127; ++i) name += "\xc3\xa9";
  absl::StatusOr<ImportedMap> imported = repo->ImportMap(name, *file);
  ASSERT_TRUE(imported.ok()) << imported.status();
  const std::string adapter_name = repo->GetAdapter(imported->adapter_id)->name;
  EXPECT_LE(adapter_name.size(), kMaxNameBytes);
  EXPECT_EQ(adapter_name.substr(adapter_name.size() - 8), " adapter");
  EXPECT_EQ((adapter_name.size() - 8) % 2, 0u);  // no half character
}

TEST_F(RepositoryTest, SessionAndMapQuotasAreResourceExhausted) {
  RepositoryOptions options;
  options.max_sessions = 2;
  options.max_maps = 1;
  auto repo = OpenOrDie(options);
  const Stored stored = StoreSessionAdapterMap(repo.get());  // 1 session, 1 map
  const Session second = MakeSession(20, 8, 2);
  ASSERT_TRUE(repo->CreateSession(Meta("second", 8, std::string("key-2")), second).ok());
  const absl::Status third = repo->CreateSession(Meta("third", 8), MakeSession(20, 8, 3)).status();
  EXPECT_EQ(third.code(), absl::StatusCode::kResourceExhausted) << third;
  EXPECT_TRUE(Contains(third, "max_sessions")) << third;
  // The same upload again (its idempotency key) is not a new session.
  EXPECT_TRUE(repo->CreateSession(Meta("second", 8, std::string("key-2")), second).ok());
  EXPECT_EQ(repo->ListSessions()->size(), 2u);

  const absl::Status map = repo->CreateMap({"again", stored.session, stored.adapter, "{}"},
                                           MakeMapContents(MakeSession(60, 8, 7), 10))
                               .status();
  EXPECT_EQ(map.code(), absl::StatusCode::kResourceExhausted) << map;
  MapReservation reservation;
  reservation.name = "reserved";
  reservation.descriptor_dim = 8;
  reservation.source_session_id = stored.session;
  EXPECT_EQ(repo->ReserveMap(reservation).status().code(), absl::StatusCode::kResourceExhausted);
  absl::StatusOr<std::string> file = repo->ExportMapFile(stored.map);
  ASSERT_TRUE(file.ok());
  EXPECT_EQ(repo->ImportMap("copy", *file).status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_EQ(repo->ListMaps()->size(), 1u);
  EXPECT_EQ(repo->ListAdapters()->size(), 1u);  // the import's adapter was rolled back too

  ASSERT_TRUE(repo->DeleteMap(stored.map).ok());
  EXPECT_TRUE(repo->ImportMap("copy", *file).ok());
  RepositoryOptions negative;
  negative.max_maps = -1;
  EXPECT_EQ(Repository::Open(path_, negative).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST_F(RepositoryTest, FailureMidUploadLeavesNothingBehind) {
  RepositoryOptions options;
  std::atomic<bool> fail{true};
  options.after_frame_written_for_testing = [&fail](int64_t frame_index) {
    if (fail && frame_index == 50) return absl::AbortedError("client disconnected");
    return absl::OkStatus();
  };
  auto repo = OpenOrDie(options);
  const Session session = MakeSession(120, 8, 5);
  const absl::Status status = repo->CreateSession(Meta("cut", 8, "upload-1"), session).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kAborted);
  EXPECT_TRUE(repo->ListSessions()->empty());
  EXPECT_EQ(RawCount(path_, "SELECT count(*) FROM frames"), 0);
  EXPECT_EQ(RawCount(path_, "SELECT count(*) FROM sessions"), 0);
  // The idempotency key was not consumed: a retry stores the session whole.
  fail = false;
  absl::StatusOr<SessionId> id = repo->CreateSession(Meta("cut", 8, "upload-1"), session);
  ASSERT_TRUE(id.ok()) << id.status();
  EXPECT_EQ(repo->GetSessionInfo(*id)->num_frames, 120);
  EXPECT_EQ(RawCount(path_, "SELECT count(*) FROM frames"), 120);
}

TEST_F(RepositoryTest, IdempotencyKeyReturnsTheFirstSessionWithoutDuplicating) {
  auto repo = OpenOrDie();
  const Session session = MakeSession(20, 4, 9);
  const SessionId first = *repo->CreateSession(Meta("a", 4, "key-1"), session);
  const absl::StatusOr<SessionId> again = repo->CreateSession(Meta("a", 4, "key-1"), session);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(*again, first);
  EXPECT_EQ(repo->ListSessions()->size(), 1u);
  EXPECT_EQ(repo->GetSessionInfo(first)->idempotency_key, std::optional<std::string>("key-1"));

  // Same key, different content: refused, nothing added.
  Session changed = session;
  changed.descriptors(3, 1) += 1.0f;
  const absl::Status status = repo->CreateSession(Meta("a", 4, "key-1"), changed).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kAlreadyExists);
  EXPECT_TRUE(Contains(status, "session " + std::to_string(first.value))) << status;
  // Without a key (or with another), the same content is a new session.
  EXPECT_NE(*repo->CreateSession(Meta("a", 4), session), first);
  EXPECT_NE(*repo->CreateSession(Meta("a", 4, "key-2"), session), first);
  EXPECT_EQ(repo->ListSessions()->size(), 3u);
  repo.reset();
  EXPECT_EQ(RawCount(path_, "SELECT count(*) FROM frames"), 60);
}

TEST_F(RepositoryTest, UnknownSessionIsNotFoundNamingTheId) {
  auto repo = OpenOrDie();
  for (const absl::Status& status :
       {repo->GetSessionInfo(SessionId{7}).status(), repo->LoadSession(SessionId{7}).status(),
        repo->DeleteSession(SessionId{7})}) {
    EXPECT_EQ(status.code(), absl::StatusCode::kNotFound);
    EXPECT_EQ(status.message(), "session 7 not found");
  }
}

TEST_F(RepositoryTest, SessionCannotBeDeletedWhileAMapWasBuiltFromIt) {
  auto repo = OpenOrDie();
  const Stored stored = StoreSessionAdapterMap(repo.get());
  const absl::Status status = repo->DeleteSession(stored.session);
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(Contains(status, "map " + std::to_string(stored.map.value))) << status;
  EXPECT_TRUE(repo->LoadSession(stored.session).ok());

  ASSERT_TRUE(repo->DeleteMap(stored.map).ok());
  EXPECT_EQ(repo->DeleteMap(stored.map).code(), absl::StatusCode::kNotFound);
  ASSERT_TRUE(repo->DeleteSession(stored.session).ok());
  EXPECT_EQ(repo->LoadSession(stored.session).status().code(), absl::StatusCode::kNotFound);
  // The adapter trained on it survives, keeping its provenance.
  const AdapterInfo adapter = *repo->GetAdapter(stored.adapter);
  ASSERT_EQ(adapter.training_session_ids.size(), 1u);
  EXPECT_EQ(adapter.training_session_ids[0], stored.session);
  repo.reset();
  EXPECT_EQ(RawCount(path_, "SELECT count(*) FROM frames"), 0);
}

// ---- Adapters ----

TEST_F(RepositoryTest, AdapterRoundTripKeepsBytesAndMetadata) {
  auto repo = OpenOrDie();
  const SessionId s1 = *repo->CreateSession(Meta("s1", 8), MakeSession(5, 8, 1));
  const SessionId s2 = *repo->CreateSession(Meta("s2", 8), MakeSession(5, 8, 2));
  const std::string bytes = AdapterBytes(8, 4);
  absl::StatusOr<AdapterId> id =
      repo->CreateAdapter({"a", R"({"hidden_dim":8})", {s2, s1}, R"({"final_loss":0.5})"}, bytes);
  ASSERT_TRUE(id.ok()) << id.status();
  const AdapterInfo info = *repo->GetAdapter(*id);
  EXPECT_EQ(info.name, "a");
  EXPECT_EQ(info.descriptor_dim, 8);
  EXPECT_EQ(info.config_json, R"({"hidden_dim":8})");
  EXPECT_EQ(info.metrics_json, R"({"final_loss":0.5})");
  EXPECT_EQ(info.training_session_ids, (std::vector<SessionId>{s2, s1}));
  EXPECT_EQ(info.weights_bytes, static_cast<int64_t>(bytes.size()));
  EXPECT_EQ(*repo->LoadAdapterBytes(*id), bytes);
  EXPECT_TRUE(learn::DecodeAdapter(*repo->LoadAdapterBytes(*id), 8).ok());
  EXPECT_EQ(repo->ListAdapters()->size(), 1u);
  EXPECT_EQ(repo->ListAdapters()->front().training_session_ids.size(), 2u);
}

TEST_F(RepositoryTest, InvalidAdaptersAreRejectedAndNothingIsStored) {
  auto repo = OpenOrDie();
  std::string damaged = AdapterBytes(8, 4);
  damaged[30] ^= 1;
  absl::Status status = repo->CreateAdapter({"a", "{}", {}, "{}"}, damaged).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(Contains(status, "checksum")) << status;
  status = repo->CreateAdapter({"a", "{}", {SessionId{42}}, "{}"}, AdapterBytes(8, 4)).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(status.message(), "training session 42 not found");
  EXPECT_EQ(repo->CreateAdapter({"", "{}", {}, "{}"}, AdapterBytes(8, 4)).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(repo->ListAdapters()->empty());
  EXPECT_EQ(repo->GetAdapter(AdapterId{1}).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(repo->LoadAdapterBytes(AdapterId{1}).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(RepositoryTest, AdapterCannotBeDeletedWhileAMapUsesIt) {
  auto repo = OpenOrDie();
  const Stored stored = StoreSessionAdapterMap(repo.get());
  const absl::Status status = repo->DeleteAdapter(stored.adapter);
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(Contains(status, "map " + std::to_string(stored.map.value))) << status;
  EXPECT_TRUE(repo->LoadAdapterBytes(stored.adapter).ok());
  ASSERT_TRUE(repo->DeleteMap(stored.map).ok());
  EXPECT_TRUE(repo->DeleteAdapter(stored.adapter).ok());
  EXPECT_EQ(repo->DeleteAdapter(stored.adapter).code(), absl::StatusCode::kNotFound);
}

// ---- Maps ----

TEST_F(RepositoryTest, MapRoundTripIsBitExactAndJoinsTheAdapter) {
  auto repo = OpenOrDie();
  const Session session = MakeSession(60, 8, 7);
  const Stored stored = StoreSessionAdapterMap(repo.get());
  const map::MapFileContents expected = MakeMapContents(session, 10);

  const MapInfo info = *repo->GetMapInfo(stored.map);
  EXPECT_EQ(info.name, "spring-100m");
  EXPECT_EQ(info.source_session_id, std::optional<SessionId>(stored.session));
  EXPECT_EQ(info.adapter_id, stored.adapter);
  EXPECT_EQ(info.num_anchors, expected.sparse_map.num_anchors());
  EXPECT_EQ(info.storage_bytes, expected.sparse_map.StorageBytes());
  EXPECT_EQ(info.descriptor_dim, 8);
  EXPECT_EQ(info.params_json, expected.build_parameters_json);
  EXPECT_EQ(info.provenance_json, expected.provenance_json);
  EXPECT_EQ(info.metrics_json, R"({"mrr":0.9})");
  EXPECT_GT(info.file_bytes, info.storage_bytes);
  EXPECT_EQ(repo->ListMaps()->size(), 1u);

  absl::StatusOr<map::MapFileContents> loaded = repo->LoadMap(stored.map);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->adapter_bytes, *repo->LoadAdapterBytes(stored.adapter));
  EXPECT_TRUE(SameFloats(loaded->sparse_map.anchor_descriptors(),
                         expected.sparse_map.anchor_descriptors()));
  EXPECT_EQ(loaded->sparse_map.polyline().num_vertices(),
            expected.sparse_map.polyline().num_vertices());

  ASSERT_TRUE(repo->UpdateMapMetrics(stored.map, R"({"mrr":0.95})").ok());
  EXPECT_EQ(repo->GetMapInfo(stored.map)->metrics_json, R"({"mrr":0.95})");
  EXPECT_EQ(repo->UpdateMapMetrics(MapId{99}, "{}").code(), absl::StatusCode::kNotFound);
}

TEST_F(RepositoryTest, ExportThenImportGivesAnEqualMapWithItsOwnAdapter) {
  auto repo = OpenOrDie();
  const Stored stored = StoreSessionAdapterMap(repo.get());
  absl::StatusOr<std::string> file = repo->ExportMapFile(stored.map);
  ASSERT_TRUE(file.ok()) << file.status();
  const map::MapFileContents exported = *map::DecodeMapFile(*file);
  EXPECT_EQ(exported.adapter_bytes, *repo->LoadAdapterBytes(stored.adapter));

  absl::StatusOr<ImportedMap> imported = repo->ImportMap("copy", *file);
  ASSERT_TRUE(imported.ok()) << imported.status();
  EXPECT_NE(imported->adapter_id, stored.adapter);
  EXPECT_NE(imported->map_id, stored.map);
  const MapInfo info = *repo->GetMapInfo(imported->map_id);
  EXPECT_EQ(info.name, "copy");
  EXPECT_FALSE(info.source_session_id.has_value());
  EXPECT_EQ(repo->GetAdapter(imported->adapter_id)->name, "copy adapter");
  // Exporting the imported map reproduces the file byte for byte.
  EXPECT_EQ(*repo->ExportMapFile(imported->map_id), *file);

  // A damaged or adapter-less file is refused and nothing is stored.
  std::string damaged = *file;
  damaged[damaged.size() / 2] ^= 0x10;
  EXPECT_EQ(repo->ImportMap("bad", damaged).status().code(), absl::StatusCode::kInvalidArgument);
  const std::string no_adapter = map::EncodeMapFile(
      map::MapFileContents{"", exported.sparse_map, exported.build_parameters_json, "{}"});
  EXPECT_EQ(repo->ImportMap("bad", no_adapter).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(repo->ListMaps()->size(), 2u);
  EXPECT_EQ(repo->ListAdapters()->size(), 2u);
}

TEST_F(RepositoryTest, MapWithUnknownReferencesOrWrongDimensionIsRejected) {
  auto repo = OpenOrDie();
  const Stored stored = StoreSessionAdapterMap(repo.get());
  const map::MapFileContents contents = MakeMapContents(MakeSession(60, 8, 7), 10);
  absl::Status status = repo->CreateMap({"m", stored.session, AdapterId{77}, "{}"}, contents)
                            .status();
  EXPECT_EQ(status.code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(status.message(), "adapter 77 not found");
  status = repo->CreateMap({"m", SessionId{55}, stored.adapter, "{}"}, contents).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(status.message(), "session 55 not found");
  const AdapterId wide = *repo->CreateAdapter({"wide", "{}", {}, "{}"}, AdapterBytes(16, 1));
  status = repo->CreateMap({"m", stored.session, wide, "{}"}, contents).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(Contains(status, "descriptor_dim 8")) << status;
  EXPECT_EQ(repo->ListMaps()->size(), 1u);
}

TEST_F(RepositoryTest, CorruptMapBlobIsDataLossNamingTheMap) {
  MapId id;
  {
    auto repo = OpenOrDie();
    id = StoreSessionAdapterMap(repo.get()).map;
  }
  // Flip one byte in the middle of the stored blob, as a bad disk would.
  FlipMapFileByte(path_, id, 100);
  auto repo = OpenOrDie();
  const absl::Status status = repo->LoadMap(id).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << status;
  EXPECT_TRUE(Contains(status, "map " + std::to_string(id.value) + " is damaged")) << status;
  EXPECT_EQ(repo->ExportMapFile(id).status().code(), absl::StatusCode::kDataLoss);
  // Metadata stays readable, so the map can be listed and deleted.
  EXPECT_TRUE(repo->GetMapInfo(id).ok());
  EXPECT_TRUE(repo->DeleteMap(id).ok());
}

TEST_F(RepositoryTest, TruncatedMapBlobIsDataLoss) {
  MapId id;
  {
    auto repo = OpenOrDie();
    id = StoreSessionAdapterMap(repo.get()).map;
  }
  RawExec(path_, "UPDATE maps SET map_file = substr(map_file, 1, length(map_file) - 10)");
  auto repo = OpenOrDie();
  EXPECT_EQ(repo->LoadMap(id).status().code(), absl::StatusCode::kDataLoss);
}

// ---- Jobs ----

TEST_F(RepositoryTest, JobLifecycleAndFinalStatesAreFinal) {
  auto repo = OpenOrDie();
  const Stored stored = StoreSessionAdapterMap(repo.get());
  const JobId job = *repo->CreateJob("build_map", R"({"interval_m":100})");
  JobRecord record = *repo->GetJob(job);
  EXPECT_EQ(record.state, JobState::kQueued);
  EXPECT_EQ(record.kind, "build_map");
  EXPECT_EQ(record.params_json, R"({"interval_m":100})");
  EXPECT_FALSE(record.adapter_id.has_value());

  ASSERT_TRUE(repo->UpdateJob(job, {JobState::kRunning, R"({"epoch":3})", stored.adapter,
                                    std::nullopt, ""})
                  .ok());
  record = *repo->GetJob(job);
  EXPECT_EQ(record.state, JobState::kRunning);
  EXPECT_EQ(record.progress_json, R"({"epoch":3})");
  EXPECT_EQ(record.adapter_id, std::optional<AdapterId>(stored.adapter));

  // The adapter id given earlier is kept when a later update omits it.
  ASSERT_TRUE(
      repo->UpdateJob(job, {JobState::kSucceeded, R"({"epoch":5})", std::nullopt, stored.map, "done"})
          .ok());
  record = *repo->GetJob(job);
  EXPECT_EQ(record.state, JobState::kSucceeded);
  EXPECT_EQ(record.adapter_id, std::optional<AdapterId>(stored.adapter));
  EXPECT_EQ(record.map_id, std::optional<MapId>(stored.map));
  EXPECT_EQ(record.message, "done");
  EXPECT_GE(record.updated_at_unix_ms, record.created_at_unix_ms);

  const absl::Status status = repo->UpdateJob(job, {JobState::kCancelled, "", {}, {}, ""});
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(Contains(status, "succeeded")) << status;
  EXPECT_EQ(repo->GetJob(job)->state, JobState::kSucceeded);

  EXPECT_EQ(repo->UpdateJob(JobId{99}, {}).code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(repo->GetJob(JobId{99}).status().message(), "job 99 not found");
  const JobId other = *repo->CreateJob("train_adapter", "{}");
  EXPECT_EQ(repo->UpdateJob(other, {JobState::kRunning, "", std::nullopt, MapId{1234}, ""}).code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(repo->CreateJob("", "{}").status().code(), absl::StatusCode::kInvalidArgument);
  const std::vector<JobRecord> jobs = *repo->ListJobs();
  ASSERT_EQ(jobs.size(), 2u);
  EXPECT_EQ(jobs[0].id, other);  // newest first
  EXPECT_EQ(jobs[1].id, job);
}

TEST_F(RepositoryTest, RestartMarksQueuedAndRunningJobsFailed) {
  JobId queued, running, done;
  {
    auto repo = OpenOrDie();
    queued = *repo->CreateJob("build_map", "{}");
    running = *repo->CreateJob("train_adapter", "{}");
    done = *repo->CreateJob("build_map", "{}");
    ASSERT_TRUE(repo->UpdateJob(running, {JobState::kRunning, R"({"epoch":1})", {}, {}, ""}).ok());
    ASSERT_TRUE(repo->UpdateJob(done, {JobState::kCancelled, "", {}, {}, "by user"}).ok());
  }
  auto repo = OpenOrDie();
  EXPECT_EQ(*repo->MarkRunningJobsFailed("server restarted"), 2);
  for (const JobId id : {queued, running}) {
    const JobRecord record = *repo->GetJob(id);
    EXPECT_EQ(record.state, JobState::kFailed);
    EXPECT_EQ(record.message, "server restarted");
  }
  EXPECT_EQ(repo->GetJob(running)->progress_json, R"({"epoch":1})");
  EXPECT_EQ(repo->GetJob(done)->state, JobState::kCancelled);
  EXPECT_EQ(repo->GetJob(done)->message, "by user");
  EXPECT_EQ(*repo->MarkRunningJobsFailed("again"), 0);
}

// ---- Map lifecycle: reserve, complete, fail ----

TEST_F(RepositoryTest, ReservedMapIsListedBuildingAndRefusesLoadUntilCompleted) {
  auto repo = OpenOrDie();
  const Session session = MakeSession(60, 8, 7);
  const SessionId session_id = *repo->CreateSession(Meta("spring", 8), session);
  const AdapterId adapter =
      *repo->CreateAdapter({"shared", "{}", {session_id}, "{}"}, AdapterBytes(8, 3));
  MapReservation reservation;
  reservation.name = "spring-build";
  reservation.source_session_id = session_id;
  reservation.descriptor_dim = 8;
  reservation.provenance_json = R"({"session_name":"spring"})";
  absl::StatusOr<MapId> id = repo->ReserveMap(reservation);
  ASSERT_TRUE(id.ok()) << id.status();

  const MapInfo building = *repo->GetMapInfo(*id);
  EXPECT_EQ(building.state, MapState::kBuilding);
  EXPECT_EQ(building.name, "spring-build");
  EXPECT_EQ(building.adapter_id.value, 0);
  EXPECT_EQ(building.num_anchors, 0);
  EXPECT_EQ(building.file_bytes, 0);
  EXPECT_EQ(building.provenance_json, R"({"session_name":"spring"})");
  ASSERT_EQ(repo->ListMaps()->size(), 1u);
  EXPECT_EQ(repo->ListMaps()->front().state, MapState::kBuilding);
  const absl::Status load = repo->LoadMap(*id).status();
  EXPECT_EQ(load.code(), absl::StatusCode::kFailedPrecondition) << load;
  EXPECT_TRUE(Contains(load, "map " + std::to_string(id->value) + " is not ready")) << load;
  EXPECT_TRUE(Contains(load, "building")) << load;
  EXPECT_EQ(repo->ExportMapFile(*id).status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(repo->DeleteMap(*id).code(), absl::StatusCode::kFailedPrecondition);

  const map::MapFileContents contents = MakeMapContents(session, 10);
  ASSERT_TRUE(repo->CompleteMap(*id, adapter, R"({"mrr":0.5})", contents).ok());
  const MapInfo ready = *repo->GetMapInfo(*id);
  EXPECT_EQ(ready.state, MapState::kReady);
  EXPECT_EQ(ready.adapter_id, adapter);
  EXPECT_EQ(ready.num_anchors, contents.sparse_map.num_anchors());
  EXPECT_EQ(ready.metrics_json, R"({"mrr":0.5})");
  EXPECT_EQ(ready.provenance_json, contents.provenance_json);
  absl::StatusOr<map::MapFileContents> loaded = repo->LoadMap(*id);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  EXPECT_EQ(loaded->adapter_bytes, *repo->LoadAdapterBytes(adapter));
  EXPECT_TRUE(SameFloats(loaded->sparse_map.anchor_descriptors(),
                         contents.sparse_map.anchor_descriptors()));
  // A completed map is final: neither completed again nor failed.
  EXPECT_EQ(repo->CompleteMap(*id, adapter, "{}", contents).code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(repo->FailMap(*id, "late").code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(repo->DeleteMap(*id).ok());
}

TEST_F(RepositoryTest, FailedMapKeepsItsReasonAndCanBeDeleted) {
  auto repo = OpenOrDie();
  const Session session = MakeSession(60, 8, 7);
  const SessionId session_id = *repo->CreateSession(Meta("spring", 8), session);
  const AdapterId adapter =
      *repo->CreateAdapter({"shared", "{}", {session_id}, "{}"}, AdapterBytes(8, 3));
  MapReservation reservation;
  reservation.name = "doomed";
  reservation.source_session_id = session_id;
  reservation.adapter_id = adapter;
  reservation.descriptor_dim = 8;
  const MapId id = *repo->ReserveMap(reservation);
  EXPECT_EQ(repo->GetMapInfo(id)->adapter_id, adapter);
  ASSERT_TRUE(repo->FailMap(id, "cancelled by request").ok());
  const MapInfo failed = *repo->GetMapInfo(id);
  EXPECT_EQ(failed.state, MapState::kFailed);
  EXPECT_EQ(failed.error, "cancelled by request");
  const absl::Status load = repo->LoadMap(id).status();
  EXPECT_EQ(load.code(), absl::StatusCode::kFailedPrecondition) << load;
  EXPECT_TRUE(Contains(load, "failed (cancelled by request)")) << load;
  EXPECT_EQ(repo->CompleteMap(id, adapter, "{}", MakeMapContents(session, 10)).code(),
            absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(repo->FailMap(id, "again").code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(repo->FailMap(MapId{99}, "x").code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(repo->DeleteMap(id).ok());
  EXPECT_EQ(repo->GetMapInfo(id).status().code(), absl::StatusCode::kNotFound);
}

TEST_F(RepositoryTest, InvalidReservationsAndCompletionsAreRejected) {
  auto repo = OpenOrDie();
  const Session session = MakeSession(60, 8, 7);
  const SessionId session_id = *repo->CreateSession(Meta("spring", 8), session);
  const AdapterId adapter4 =
      *repo->CreateAdapter({"small", "{}", {session_id}, "{}"}, AdapterBytes(4, 3));
  MapReservation reservation;
  reservation.name = "m";
  reservation.source_session_id = session_id;
  reservation.descriptor_dim = 8;
  MapReservation bad = reservation;
  bad.name = "";
  EXPECT_EQ(repo->ReserveMap(bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = reservation;
  bad.descriptor_dim = 0;
  EXPECT_EQ(repo->ReserveMap(bad).status().code(), absl::StatusCode::kInvalidArgument);
  bad = reservation;
  bad.source_session_id = SessionId{99};
  EXPECT_EQ(repo->ReserveMap(bad).status().code(), absl::StatusCode::kNotFound);
  bad = reservation;
  bad.adapter_id = adapter4;
  EXPECT_EQ(repo->ReserveMap(bad).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(repo->ListMaps()->empty());

  const MapId id = *repo->ReserveMap(reservation);
  const map::MapFileContents contents = MakeMapContents(session, 10);
  EXPECT_EQ(repo->CompleteMap(id, AdapterId{99}, "{}", contents).code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(repo->CompleteMap(id, adapter4, "{}", contents).code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(repo->CompleteMap(MapId{99}, adapter4, "{}", contents).code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(repo->GetMapInfo(id)->state, MapState::kBuilding);
}

TEST_F(RepositoryTest, RestartMarksBuildingMapsFailed) {
  MapId building, ready;
  {
    auto repo = OpenOrDie();
    const Stored stored = StoreSessionAdapterMap(repo.get());
    ready = stored.map;
    MapReservation reservation;
    reservation.name = "interrupted";
    reservation.source_session_id = stored.session;
    reservation.descriptor_dim = 8;
    building = *repo->ReserveMap(reservation);
  }
  auto repo = OpenOrDie();
  EXPECT_EQ(*repo->MarkBuildingMapsFailed("server restarted"), 1);
  EXPECT_EQ(repo->GetMapInfo(building)->state, MapState::kFailed);
  EXPECT_EQ(repo->GetMapInfo(building)->error, "server restarted");
  EXPECT_EQ(repo->GetMapInfo(ready)->state, MapState::kReady);
  EXPECT_TRUE(repo->LoadMap(ready).ok());
  EXPECT_EQ(*repo->MarkBuildingMapsFailed("again"), 0);
}

TEST_F(RepositoryTest, Version2MapsAreReadyAfterMigration) {
  const Session session = MakeSession(60, 8, 7);
  AdapterId adapter;
  {
    RepositoryOptions v2;
    v2.target_schema_version = 2;
    auto repo = OpenOrDie(v2);
    const SessionId session_id = *repo->CreateSession(Meta("spring", 8), session);
    adapter = *repo->CreateAdapter({"shared", "{}", {session_id}, "{}"}, AdapterBytes(8, 3));
  }
  // A map row as a version-2 server wrote it (this code writes v3 rows).
  const std::string file = map::EncodeMapFile(MakeMapContents(session, 10));
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(path_.c_str(), &db), SQLITE_OK);
    sqlite3_stmt* stmt = nullptr;
    ASSERT_EQ(sqlite3_prepare_v2(db,
                                 "INSERT INTO maps (id, name, source_session_id, adapter_id, "
                                 "params_json, provenance_json, metrics_json, descriptor_dim, "
                                 "num_anchors, storage_bytes, map_file, created_at_ms) VALUES "
                                 "(7, 'spring-100m', 1, ?, '{}', '{}', '{}', 8, 6, 100, ?, 1)",
                                 -1, &stmt, nullptr),
              SQLITE_OK);
    sqlite3_bind_int64(stmt, 1, adapter.value);
    sqlite3_bind_blob(stmt, 2, file.data(), static_cast<int>(file.size()), SQLITE_TRANSIENT);
    EXPECT_EQ(sqlite3_step(stmt), SQLITE_DONE);
    sqlite3_finalize(stmt);
    sqlite3_close(db);
  }
  const MapId id{7};
  auto repo = OpenOrDie();
  EXPECT_EQ(*repo->SchemaVersion(), kSchemaVersion);
  const MapInfo info = *repo->GetMapInfo(id);
  EXPECT_EQ(info.state, MapState::kReady);
  EXPECT_EQ(info.name, "spring-100m");
  EXPECT_TRUE(repo->LoadMap(id).ok());
  // The migrated table keeps its foreign keys.
  EXPECT_EQ(repo->DeleteAdapter(info.adapter_id).code(), absl::StatusCode::kFailedPrecondition);
}

// ---- Concurrency ----

TEST_F(RepositoryTest, ConcurrentReadersAndWritersDoNotError) {
  auto repo = OpenOrDie();
  const Session session = MakeSession(50, 32, 11);
  std::atomic<int> errors{0};
  auto work = [&](int thread) {
    for (int k = 0; k < 10; ++k) {
      absl::StatusOr<SessionId> id =
          repo->CreateSession(Meta(absl::StrCat("t", thread, "-", k), 32),
                              session);
      if (!id.ok()) {
        ++errors;
        continue;
      }
      absl::StatusOr<Session> loaded = repo->LoadSession(*id);
      if (!loaded.ok() || !SameFloats(loaded->descriptors, session.descriptors)) ++errors;
      if (!repo->ListSessions().ok()) ++errors;
      absl::StatusOr<JobId> job = repo->CreateJob("build_map", "{}");
      if (!job.ok() || !repo->UpdateJob(*job, {JobState::kFailed, "", {}, {}, "x"}).ok()) ++errors;
    }
  };
  std::thread a(work, 0);
  std::thread b(work, 1);
  a.join();
  b.join();
  EXPECT_EQ(errors.load(), 0);
  EXPECT_EQ(repo->ListSessions()->size(), 20u);
  EXPECT_EQ(repo->ListJobs()->size(), 20u);
}

TEST_F(RepositoryTest, TwoConnectionsToOneFileWaitForEachOther) {
  auto first = OpenOrDie();
  auto second = OpenOrDie();
  const Session session = MakeSession(200, 64, 12);
  std::atomic<int> errors{0};
  auto work = [&](Repository* repo, int thread) {
    for (int k = 0; k < 5; ++k) {
      if (!repo->CreateSession(Meta(absl::StrCat("c", thread), 64), session).ok()) ++errors;
      if (!repo->ListSessions().ok()) ++errors;
    }
  };
  std::thread a(work, first.get(), 0);
  std::thread b(work, second.get(), 1);
  a.join();
  b.join();
  EXPECT_EQ(errors.load(), 0);
  EXPECT_EQ(first->ListSessions()->size(), 10u);
  EXPECT_EQ(second->ListSessions()->size(), 10u);
}

// ---- Ids (issue 13) ----

// Without AUTOINCREMENT SQLite hands out max(id) + 1: deleting the newest
// object gave its id to the next one, and a client holding the old id
// reached the new object.
TEST_F(RepositoryTest, IdsOfDeletedObjectsAreNeverHandedOutAgain) {
  auto repo = OpenOrDie();
  const Stored first = StoreSessionAdapterMap(repo.get());
  const absl::StatusOr<JobId> job = repo->CreateJob("build_map", "{}");
  ASSERT_TRUE(job.ok());
  ASSERT_TRUE(repo->DeleteMap(first.map).ok());
  ASSERT_TRUE(repo->DeleteAdapter(first.adapter).ok());
  ASSERT_TRUE(repo->DeleteSession(first.session).ok());
  const Stored second = StoreSessionAdapterMap(repo.get());
  EXPECT_GT(second.session, first.session);
  EXPECT_GT(second.adapter, first.adapter);
  EXPECT_GT(second.map, first.map);
  EXPECT_GT(*repo->CreateJob("build_map", "{}"), *job);
  // Also across a restart.
  ASSERT_TRUE(repo->DeleteMap(second.map).ok());
  repo.reset();
  repo = OpenOrDie();
  const Stored third = StoreSessionAdapterMap(repo.get());
  EXPECT_GT(third.map, second.map);
  EXPECT_EQ(repo->GetMapInfo(second.map).status().code(), absl::StatusCode::kNotFound);
}

// A version-3 database (ids reused) migrates to AUTOINCREMENT tables with
// every row and reference kept, and its sequences start above every id a
// row still names: a job's map_id of a map deleted before the migration is
// not handed out again.
TEST_F(RepositoryTest, Version3MigrationKeepsRowsAndSeedsTheSequencesAboveEveryReference) {
  const Session session = MakeSession(60, 8, 7);
  MapId deleted;
  Stored kept;
  {
    RepositoryOptions v3;
    v3.target_schema_version = 3;
    auto repo = OpenOrDie(v3);
    const SessionId session_id = *repo->CreateSession(Meta("spring", 8), session);
    const AdapterId adapter =
        *repo->CreateAdapter({"shared", "{}", {session_id}, "{}"}, AdapterBytes(8, 3));
    kept = {session_id, adapter, MapId{}};
  }
  // Rows as a version-3 server wrote them: map 1 kept, map 2 deleted after
  // a job recorded it.
  const std::string file = map::EncodeMapFile(MakeMapContents(session, 10));
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(path_.c_str(), &db), SQLITE_OK);
    sqlite3_stmt* stmt = nullptr;
    ASSERT_EQ(sqlite3_prepare_v2(db,
                                 "INSERT INTO maps (id, name, source_session_id, adapter_id, "
                                 "params_json, provenance_json, metrics_json, descriptor_dim, "
                                 "num_anchors, storage_bytes, map_file, created_at_ms, state, "
                                 "error) VALUES (?, 'm', ?, ?, '{}', '{}', '{}', 8, 6, 100, ?, 1, "
                                 "'ready', '')",
                                 -1, &stmt, nullptr),
              SQLITE_OK);
    for (int64_t id : {1, 2}) {
      sqlite3_reset(stmt);
      sqlite3_bind_int64(stmt, 1, id);
      sqlite3_bind_int64(stmt, 2, kept.session.value);
      sqlite3_bind_int64(stmt, 3, kept.adapter.value);
      sqlite3_bind_blob(stmt, 4, file.data(), static_cast<int>(file.size()), SQLITE_TRANSIENT);
      ASSERT_EQ(sqlite3_step(stmt), SQLITE_DONE);
    }
    sqlite3_finalize(stmt);
    ASSERT_EQ(sqlite3_exec(db,
                           "INSERT INTO jobs (id, kind, state, params_json, progress_json, map_id, "
                           "message, created_at_ms, updated_at_ms) "
                           "VALUES (5, 'build_map', 'succeeded', '{}', '', 2, '', 1, 1);"
                           "DELETE FROM maps WHERE id = 2;",
                           nullptr, nullptr, nullptr),
              SQLITE_OK);
    sqlite3_close(db);
    kept.map = MapId{1};
    deleted = MapId{2};
  }
  auto repo = OpenOrDie();
  EXPECT_EQ(*repo->SchemaVersion(), kSchemaVersion);
  // Every row, with its references and its listing figures.
  EXPECT_EQ(repo->LoadSession(kept.session)->num_frames(), 60);
  const MapInfo info = *repo->GetMapInfo(kept.map);
  EXPECT_EQ(info.state, MapState::kReady);
  EXPECT_EQ(info.adapter_id, kept.adapter);
  EXPECT_EQ(info.file_bytes, static_cast<int64_t>(file.size()));
  EXPECT_EQ(info.num_polyline_points, MakeMapContents(session, 10).sparse_map.polyline().num_vertices());
  EXPECT_GT(info.route_length_m, 0.0);
  EXPECT_EQ(repo->ListMaps()->front().num_polyline_points, info.num_polyline_points);
  EXPECT_EQ(repo->GetJob(JobId{5})->map_id, deleted);
  EXPECT_EQ(repo->LoadSessionPoses(kept.session)->num_frames(), 60);  // frames kept (no cascade)
  EXPECT_EQ(repo->DeleteAdapter(kept.adapter).code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_EQ(RawCount(path_, "SELECT count(*) FROM pragma_foreign_key_check"), 0);
  // The next map is not 2 (job 5 names it), nor is the next job 5.
  MapMetadata meta{"next", kept.session, kept.adapter, "{}"};
  EXPECT_EQ(*repo->CreateMap(meta, MakeMapContents(session, 10)), MapId{3});
  EXPECT_EQ(*repo->CreateJob("build_map", "{}"), JobId{6});
}

// A build is reserved whole (map and job in one transaction) or not at all.
TEST_F(RepositoryTest, AMapBuildIsReservedWithItsJobInOneTransaction) {
  auto repo = OpenOrDie();
  const Stored stored = StoreSessionAdapterMap(repo.get());
  MapReservation reservation;
  reservation.name = "building";
  reservation.source_session_id = stored.session;
  reservation.adapter_id = stored.adapter;
  reservation.descriptor_dim = 8;
  absl::StatusOr<Repository::ReservedBuild> reserved =
      repo->ReserveMapBuild(reservation, "build_map", R"({"x":1})");
  ASSERT_TRUE(reserved.ok()) << reserved.status();
  EXPECT_EQ(repo->GetMapInfo(reserved->map_id)->state, MapState::kBuilding);
  EXPECT_EQ(repo->GetJob(reserved->job_id)->map_id, reserved->map_id);
  EXPECT_EQ(repo->GetJob(reserved->job_id)->state, JobState::kQueued);
  // Refused: neither a map nor a job is left.
  const size_t maps = repo->ListMaps()->size();
  const size_t jobs = repo->ListJobs()->size();
  reservation.adapter_id = AdapterId{999};
  EXPECT_EQ(repo->ReserveMapBuild(reservation, "build_map", "{}").status().code(),
            absl::StatusCode::kNotFound);
  EXPECT_EQ(repo->ListMaps()->size(), maps);
  EXPECT_EQ(repo->ListJobs()->size(), jobs);
}

// ---- Listing (issue 13) ----

TEST_F(RepositoryTest, ListingsComeInPagesById) {
  auto repo = OpenOrDie();
  std::vector<SessionId> ids;
  for (int i = 0; i < 5; ++i) {
    ids.push_back(*repo->CreateSession(Meta(absl::StrCat("s", i), 8), MakeSession(10, 8, i)));
  }
  ASSERT_TRUE(repo->DeleteSession(ids[2]).ok());
  std::vector<SessionInfo> page = *repo->ListSessions({.after_id = 0, .before_id = 0, .limit = 2});
  ASSERT_EQ(page.size(), 2u);
  EXPECT_EQ(page[1].id, ids[1]);
  page = *repo->ListSessions({.after_id = ids[1].value, .before_id = 0, .limit = 2});
  ASSERT_EQ(page.size(), 2u);
  EXPECT_EQ(page[0].id, ids[3]);  // the deleted one is skipped, nothing repeated
  EXPECT_EQ(repo->ListSessions({.after_id = ids[4].value, .before_id = 0, .limit = 2})->size(), 0u);
  for (int i = 0; i < 4; ++i) ASSERT_TRUE(repo->CreateJob("train_adapter", "{}").ok());
  std::vector<JobRecord> newest = *repo->ListJobs({.after_id = 0, .before_id = 0, .limit = 3});
  ASSERT_EQ(newest.size(), 3u);
  EXPECT_GT(newest[0].id, newest[1].id);
  std::vector<JobRecord> older =
      *repo->ListJobs({.after_id = 0, .before_id = newest.back().id.value, .limit = 3});
  ASSERT_EQ(older.size(), 1u);
  EXPECT_LT(older[0].id, newest.back().id);
}

// ---- Readers (issue 13) ----

// Reads have connections of their own: a write transaction in progress (a
// 30 MB upload's commit took 249 ms) does not hold them up. The upload is
// held open inside its transaction until the reads are done.
TEST_F(RepositoryTest, ReadsDoNotWaitForAWriteTransaction) {
  std::atomic<bool> armed{false};
  std::atomic<bool> in_transaction{false};
  std::atomic<bool> release{false};
  RepositoryOptions options;
  options.after_frame_written_for_testing = [&](int64_t frame) {
    if (armed.load() && frame == 0) {
      in_transaction = true;
      for (int i = 0; i < 10000 && !release.load(); ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
      }
    }
    return absl::OkStatus();
  };
  auto repo = OpenOrDie(options);
  const SessionId before = *repo->CreateSession(Meta("before", 8), MakeSession(3, 8, 1));
  armed = true;
  std::thread writer([&] {
    EXPECT_TRUE(repo->CreateSession(Meta("during", 8), MakeSession(3, 8, 2)).ok());
  });
  for (int i = 0; i < 5000 && !in_transaction.load(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  ASSERT_TRUE(in_transaction.load());
  // The writer sits inside its transaction (and the repository's write
  // lock) until `release`: every read below must still answer.
  const auto start = std::chrono::steady_clock::now();
  EXPECT_EQ(repo->GetSessionInfo(before)->name, "before");
  EXPECT_EQ(repo->ListSessions()->size(), 1u);  // the uncommitted session is not seen
  EXPECT_EQ(repo->LoadSession(before)->num_frames(), 3);
  EXPECT_EQ(*repo->SchemaVersion(), kSchemaVersion);
  const double read_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count();
  EXPECT_FALSE(release.load());
  release = true;
  writer.join();
  EXPECT_EQ(repo->ListSessions()->size(), 2u);
  std::printf("reads during an open write transaction: %.2f ms\n", read_ms);
}

TEST(RepositoryInMemory, ReadsShareTheWritersConnection) {
  absl::StatusOr<std::unique_ptr<Repository>> repo = Repository::Open(":memory:");
  ASSERT_TRUE(repo.ok()) << repo.status();
  const SessionId id = *(*repo)->CreateSession(Meta("mem", 4), MakeSession(5, 4, 1));
  EXPECT_EQ((*repo)->GetSessionInfo(id)->num_frames, 5);
}

}  // namespace
}  // namespace flatvpr::storage
