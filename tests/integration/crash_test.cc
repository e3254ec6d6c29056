// Crash consistency of the map service (FlatVPR issue 7): the real
// flatvpr-server is SIGKILLed at seeded random moments while it stores
// sessions, builds maps (with short training), imports maps and deletes
// sessions and maps, and is restarted on the same database every time.
//
// After every kill, before the restart, the database file itself is checked
// with the sqlite3 CLI (read-only, so the crash state is not checkpointed
// away): PRAGMA integrity_check is "ok", PRAGMA foreign_key_check is empty,
// every session row has exactly num_frames frame rows and no frame row is
// orphaned. After the restart, through the client library:
//   - every acknowledged session (UploadSession answered OK before the kill)
//     is listed with its frame count, and its downloaded frames hash to the
//     checksum of what was uploaded (timestamps, poses, descriptors, odometry);
//   - every acknowledged map (its build job reported SUCCEEDED, or ImportMap
//     answered OK) is READY, its ExportMap bytes hash as before the kill (an
//     imported map as the reference import), and QueryPlace on it answers;
//   - an upload, build, import or deletion that was not acknowledged either
//     did not happen or happened whole: an unknown session must be the
//     interrupted upload with exactly its content, an unknown map the
//     interrupted build (READY, or FAILED "... interrupted ...") or import
//     (READY, identical bytes); no map is BUILDING; a build job not seen
//     to succeed is FAILED "interrupted ..." unless its map is READY;
//   - an acknowledged deletion stays deleted.
//
// Operations go round-robin (upload, build, import, delete), each run on a
// worker thread while the main thread kills the server after a seeded random
// delay; every client call has a 5 s deadline and the client is recreated
// after each restart. The number of kills is FLATVPR_CRASH_KILLS (default 50,
// ~20 s on the 2-core test machine; soaks pass more); the seed is
// FLATVPR_CRASH_SEED (default kDefaultSeed) and is logged with every kill,
// so a failure names the seed and kill number to look at (kill timing still
// depends on the machine's speed, so a rerun need not fail the same way).
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "client/client.h"
#include "core/io/world_folder.h"
#include "tests/integration/server_process.h"
#include "tests/integration/service_fixture.h"

namespace flatvpr::integration {
namespace {

using Clock = std::chrono::steady_clock;
using client::Client;

constexpr uint32_t kDefaultSeed = 20261213;
constexpr int kDefaultKills = 50;
// A small world: a 300 m route, two sessions, D = kDim (flatvpr-sim seed 7).
constexpr int kCrashRouteM = 300;
constexpr int kCrashWorldSessions = 2;
// Uploads are random slices of a world session of this many frames.
constexpr int kMinUploadFrames = 150;
constexpr int kMaxUploadFrames = 400;
constexpr double kCrashAnchorSpacingM = 50.0;
constexpr char kSqliteBin[] = "/usr/bin/sqlite3";

// The database-file checks run between the kill and the restart; their
// expected output is "ok" (integrity), 0 sessions whose frame count differs
// from num_frames, 0 orphaned frames, and no foreign-key violation.
constexpr char kDatabaseChecks[] =
    "PRAGMA integrity_check;"
    "SELECT count(*) FROM sessions s WHERE s.num_frames <> "
    "(SELECT count(*) FROM frames f WHERE f.session_id = s.id);"
    "SELECT count(*) FROM frames WHERE session_id NOT IN (SELECT id FROM sessions);"
    "PRAGMA foreign_key_check;";

enum class OpKind { kUpload = 0, kBuild = 1, kImport = 2, kDelete = 3 };
constexpr int kNumOpKinds = 4;

const char* OpKindName(OpKind kind) {
  switch (kind) {
    case OpKind::kUpload:
      return "upload";
    case OpKind::kBuild:
      return "build";
    case OpKind::kImport:
      return "import";
    case OpKind::kDelete:
      return "delete";
  }
  return "?";
}

// The kill comes uniformly in [0, MaxKillDelayUs] after the operation
// starts. The bounds are about 1.5 to 2 times the operation's duration on
// this machine (an upload of a few hundred frames, an import or a deletion
// takes 5-10 ms, a build with 3 epochs of training 100-200 ms), so that
// most kills land inside the operation (before, during and just after its
// commit) and some after its answer. Microseconds, for the short ones.
int MaxKillDelayUs(OpKind kind) {
  switch (kind) {
    case OpKind::kUpload:
      return 15'000;
    case OpKind::kBuild:
      return 250'000;
    case OpKind::kImport:
      return 10'000;
    case OpKind::kDelete:
      return 15'000;
  }
  return 0;
}

int EnvInt(const char* name, int fallback) {
  const char* value = std::getenv(name);
  if (value == nullptr || *value == '\0') return fallback;
  return std::atoi(value);
}

// FNV-1a, 64 bits: the test's own fingerprint of what it sent and read back.
class Checksum {
 public:
  void Add(const void* data, size_t size) {
    const auto* bytes = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < size; ++i) {
      hash_ ^= bytes[i];
      hash_ *= 0x100000001b3ull;
    }
  }
  template <typename T>
  void AddValue(const T& value) {
    Add(&value, sizeof(value));
  }
  void AddPose(const Pose2& pose) {
    AddValue(pose.x_m);
    AddValue(pose.y_m);
    AddValue(pose.theta_rad);
  }
  uint64_t value() const { return hash_; }

 private:
  uint64_t hash_ = 0xcbf29ce484222325ull;
};

uint64_t SessionChecksum(const Session& session) {
  Checksum checksum;
  checksum.AddValue(static_cast<int64_t>(session.num_frames()));
  checksum.AddValue(static_cast<int64_t>(session.descriptors.cols()));
  for (const double t : session.timestamps_s) checksum.AddValue(t);
  for (const Pose2& pose : session.poses) checksum.AddPose(pose);
  // DescriptorMatrix is row-major: the buffer is the rows in order.
  checksum.Add(session.descriptors.data(), sizeof(float) * session.descriptors.size());
  checksum.AddValue(static_cast<int64_t>(session.odometry.size()));
  for (const Pose2& pose : session.odometry) checksum.AddPose(pose);
  return checksum.value();
}

uint64_t BytesChecksum(const std::string& bytes) {
  Checksum checksum;
  checksum.Add(bytes.data(), bytes.size());
  return checksum.value();
}

// A status a kill explains: the server went away during or before the call.
bool IsTransportError(const absl::Status& status) {
  return absl::IsUnavailable(status) || absl::IsDeadlineExceeded(status) ||
         absl::IsCancelled(status) || absl::IsUnknown(status) || absl::IsInternal(status) ||
         absl::IsAborted(status);
}

// What the client knows was committed (acknowledged, or found whole after a
// restart).
struct ExpectedSession {
  std::string name;
  int64_t num_frames = 0;
  uint64_t checksum = 0;
};

struct ExpectedMap {
  std::string name;
  bool ready = true;                        // false: FAILED (an interrupted build)
  int64_t source_session_id = 0;            // 0 for an imported map
  std::optional<uint64_t> export_checksum;  // set once its bytes were seen
};

struct Deletion {
  bool is_session = false;
  int64_t id = 0;
};

// One operation, with every random choice made beforehand on the main thread.
struct Operation {
  OpKind kind = OpKind::kUpload;
  int number = 0;
  std::string name;
  Session upload;  // kUpload
  uint64_t upload_checksum = 0;
  int64_t source_session_id = 0;    // kBuild
  std::vector<Deletion> deletions;  // kDelete
};

// What the client saw of an operation. Written by the worker thread, read
// by the main thread after joining it.
struct Outcome {
  bool acknowledged = false;  // upload/import answered OK; build job SUCCEEDED
  int64_t id = 0;             // the session or map id answered
  int64_t job_id = 0;         // build: the job and the reserved map, once answered
  int64_t reserved_map_id = 0;
  std::optional<uint64_t> export_checksum;    // the map's bytes right after its acknowledgement
  std::vector<absl::Status> deletion_status;  // one per deletion attempted, in order
  std::string unexpected;                     // an answer no kill explains (a real failure)
  double elapsed_ms = 0.0;                    // until the operation ended (answered or failed)
};

// Per operation kind: how the kills fell.
struct KindCounts {
  int kills = 0;
  int acknowledged = 0;     // answered OK before the kill
  int committed_later = 0;  // not answered, found committed whole after the restart
  int absent_later = 0;     // not answered, found not done
};

class CrashConsistencyTest : public testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(std::filesystem::exists(kSqliteBin))
        << kSqliteBin << " is needed for PRAGMA integrity_check (scripts/setup installs it)";
    const std::string world_dir = dir_.File("world");
    ASSERT_TRUE(GenerateWorld(world_dir, kCrashRouteM, kCrashWorldSessions, kDim).ok());
    absl::StatusOr<std::vector<Session>> world = io::ReadWorldFolder(world_dir);
    ASSERT_TRUE(world.ok()) << world.status();
    world_ = *std::move(world);
    ASSERT_EQ(static_cast<int>(world_.size()), kCrashWorldSessions);
    db_path_ = dir_.File("crash.db");
  }

  void StartServer() {
    absl::StatusOr<std::unique_ptr<ServerProcess>> server =
        ServerProcess::Start(db_path_, {"--log-level", "warn"});
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
    client::ClientOptions options;
    options.connect_timeout = absl::Seconds(5);
    options.call_timeout = absl::Seconds(5);
    absl::StatusOr<std::unique_ptr<Client>> client = Client::Connect(server_->target(), options);
    ASSERT_TRUE(client.ok()) << client.status();
    client_ = *std::move(client);
  }

  v1::BuildMapRequest BuildRequest(int64_t session_id, const std::string& name) {
    v1::BuildMapRequest request;
    request.set_session_id(session_id);
    *request.mutable_train() = ShortTraining();
    request.set_anchor_spacing_m(kCrashAnchorSpacingM);
    request.set_name(name);
    return request;
  }

  // The world before the first kill: a session, a map built from it (whose
  // exported file every import uses) and one import of that file.
  void CreateBaseline() {
    absl::StatusOr<v1::UploadSessionResponse> base =
        client_->UploadSession(world_[0], {.name = "base", .season = "", .idempotency_key = ""});
    ASSERT_TRUE(base.ok()) << base.status();
    base_session_id_ = base->session_id();
    sessions_[base_session_id_] = {"base", world_[0].num_frames(), SessionChecksum(world_[0])};

    absl::StatusOr<v1::BuildMapResponse> started =
        client_->BuildMap(BuildRequest(base_session_id_, "reference"));
    ASSERT_TRUE(started.ok()) << started.status();
    absl::StatusOr<v1::JobProgress> done = WaitForJob(*client_, started->job_id(), 120.0);
    ASSERT_TRUE(done.ok()) << done.status();
    ASSERT_EQ(done->state(), v1::JOB_STATE_SUCCEEDED) << done->message();
    absl::StatusOr<std::string> file = client_->ExportMap(done->result_id());
    ASSERT_TRUE(file.ok()) << file.status();
    reference_file_ = *std::move(file);
    maps_[done->result_id()] = {"reference", true, base_session_id_,
                                BytesChecksum(reference_file_)};

    absl::StatusOr<v1::ImportMapResponse> imported =
        client_->ImportMap(reference_file_, "reference-import");
    ASSERT_TRUE(imported.ok()) << imported.status();
    absl::StatusOr<std::string> imported_file = client_->ExportMap(imported->map_id());
    ASSERT_TRUE(imported_file.ok()) << imported_file.status();
    import_checksum_ = BytesChecksum(*imported_file);
    maps_[imported->map_id()] = {"reference-import", true, 0, import_checksum_};
  }

  // Every random choice of operation `number` of `kind`.
  Operation PrepareOperation(OpKind kind, int number, std::mt19937& rng) {
    Operation op;
    op.kind = kind;
    op.number = number;
    op.name = absl::StrCat(OpKindName(kind), "-", number);
    switch (kind) {
      case OpKind::kUpload: {
        // A slice of a world session, its descriptors offset by the
        // operation number so that no two uploads have the same content.
        const Session& world = world_[number % world_.size()];
        const int n = world.num_frames();
        const int frames = std::min(
            n, std::uniform_int_distribution<int>(kMinUploadFrames, kMaxUploadFrames)(rng));
        const int start = std::uniform_int_distribution<int>(0, n - frames)(rng);
        op.upload.name = op.name;
        op.upload.timestamps_s.assign(world.timestamps_s.begin() + start,
                                      world.timestamps_s.begin() + start + frames);
        op.upload.poses.assign(world.poses.begin() + start, world.poses.begin() + start + frames);
        if (!world.odometry.empty()) {
          op.upload.odometry.assign(world.odometry.begin() + start,
                                    world.odometry.begin() + start + frames);
        }
        op.upload.descriptors = world.descriptors.middleRows(start, frames);
        op.upload.descriptors.array() += 1e-3f * static_cast<float>(number + 1);
        op.upload_checksum = SessionChecksum(op.upload);
        break;
      }
      case OpKind::kBuild: {
        std::vector<int64_t> sources;
        for (const auto& [id, session] : sessions_) sources.push_back(id);
        op.source_session_id =
            sources[std::uniform_int_distribution<size_t>(0, sources.size() - 1)(rng)];
        break;
      }
      case OpKind::kImport:
        break;
      case OpKind::kDelete: {
        // One map, then one session no map references (another map when
        // there is none). The base session stays: builds need a source.
        std::set<int64_t> referenced = {base_session_id_};
        for (const auto& [id, map] : maps_) referenced.insert(map.source_session_id);
        std::vector<int64_t> map_ids;
        for (const auto& [id, map] : maps_) map_ids.push_back(id);
        std::vector<int64_t> session_ids;
        for (const auto& [id, session] : sessions_) {
          if (!referenced.contains(id)) session_ids.push_back(id);
        }
        auto take = [&rng](std::vector<int64_t>* ids) {
          const size_t i = std::uniform_int_distribution<size_t>(0, ids->size() - 1)(rng);
          const int64_t id = (*ids)[i];
          ids->erase(ids->begin() + static_cast<std::ptrdiff_t>(i));
          return id;
        };
        if (!map_ids.empty()) op.deletions.push_back({false, take(&map_ids)});
        if (!session_ids.empty()) {
          op.deletions.push_back({true, take(&session_ids)});
        } else if (!map_ids.empty()) {
          op.deletions.push_back({false, take(&map_ids)});
        }
        break;
      }
    }
    return op;
  }

  // Runs `op` against `client` (on the worker thread). Every call is bounded
  // by the client's 5 s deadline; once the server is killed they fail at once.
  Outcome Run(const Operation& op, Client* client) {
    Outcome outcome;
    const auto started = Clock::now();
    switch (op.kind) {
      case OpKind::kUpload: {
        absl::StatusOr<v1::UploadSessionResponse> uploaded = client->UploadSession(
            op.upload, {.name = op.name, .season = "crash", .idempotency_key = ""});
        if (uploaded.ok()) {
          outcome.acknowledged = true;
          outcome.id = uploaded->session_id();
          if (uploaded->num_frames() != op.upload.num_frames()) {
            outcome.unexpected = absl::StrCat("upload answered ", uploaded->num_frames(),
                                              " frames for ", op.upload.num_frames());
          }
        } else if (!IsTransportError(uploaded.status())) {
          outcome.unexpected = uploaded.status().ToString();
        }
        break;
      }
      case OpKind::kBuild: {
        absl::StatusOr<v1::BuildMapResponse> started =
            client->BuildMap(BuildRequest(op.source_session_id, op.name));
        if (!started.ok()) {
          if (!IsTransportError(started.status())) outcome.unexpected = started.status().ToString();
          break;
        }
        outcome.job_id = started->job_id();
        outcome.reserved_map_id = started->map_id();
        absl::StatusOr<v1::JobProgress> done = WaitForJob(*client, started->job_id(), 60.0);
        if (!done.ok()) {
          if (!IsTransportError(done.status())) outcome.unexpected = done.status().ToString();
          break;
        }
        if (done->state() != v1::JOB_STATE_SUCCEEDED) {
          // A SIGKILLed server reports nothing: a job seen to end otherwise
          // failed on its own.
          outcome.unexpected =
              absl::StrCat("build job ", done->job_id(), " ended ",
                           v1::JobState_Name(done->state()), ": ", done->message());
          break;
        }
        outcome.acknowledged = true;
        outcome.id = done->result_id();
        if (outcome.id != outcome.reserved_map_id) {
          outcome.unexpected = absl::StrCat("build job answered map ", outcome.id,
                                            ", the reserved map was ", outcome.reserved_map_id);
        }
        absl::StatusOr<std::string> file = client->ExportMap(outcome.id);
        if (file.ok()) outcome.export_checksum = BytesChecksum(*file);
        break;
      }
      case OpKind::kImport: {
        absl::StatusOr<v1::ImportMapResponse> imported =
            client->ImportMap(reference_file_, op.name);
        if (imported.ok()) {
          outcome.acknowledged = true;
          outcome.id = imported->map_id();
          absl::StatusOr<std::string> file = client->ExportMap(outcome.id);
          if (file.ok()) outcome.export_checksum = BytesChecksum(*file);
        } else if (!IsTransportError(imported.status())) {
          outcome.unexpected = imported.status().ToString();
        }
        break;
      }
      case OpKind::kDelete:
        for (const Deletion& deletion : op.deletions) {
          const absl::Status status = deletion.is_session ? client->DeleteSession(deletion.id)
                                                          : client->DeleteMap(deletion.id);
          outcome.deletion_status.push_back(status);
          if (!status.ok()) break;
        }
        break;
    }
    outcome.elapsed_ms = std::chrono::duration<double, std::milli>(Clock::now() - started).count();
    return outcome;
  }

  // The database file as the kill left it (the server is not running).
  void CheckDatabaseFile() {
    const CommandResult result =
        RunCommand(kSqliteBin, {"-readonly", db_path_, kDatabaseChecks}, 60.0);
    EXPECT_EQ(result.exit_code, 0) << result.err;
    EXPECT_EQ(result.out, "ok\n0\n0\n")
        << "integrity_check / partial-session count / orphaned-frame count / foreign_key_check";
  }

  // A deletion that happened: out of the model, its name never to return.
  void Forget(const Deletion& deletion) {
    if (deletion.is_session) {
      deleted_session_names_.insert(sessions_.at(deletion.id).name);
      sessions_.erase(deletion.id);
    } else {
      deleted_map_names_.insert(maps_.at(deletion.id).name);
      maps_.erase(deletion.id);
    }
  }

  // Folds what the client saw into the model; what was not acknowledged
  // becomes pending, resolved by the next Verify.
  void Record(const Operation& op, const Outcome& outcome, KindCounts* counts) {
    EXPECT_EQ(outcome.unexpected, "") << op.name;
    switch (op.kind) {
      case OpKind::kUpload:
        if (outcome.acknowledged) {
          ++counts->acknowledged;
          sessions_[outcome.id] = {op.name, op.upload.num_frames(), op.upload_checksum};
        } else {
          pending_upload_ = ExpectedSession{op.name, op.upload.num_frames(), op.upload_checksum};
        }
        break;
      case OpKind::kBuild:
        if (outcome.job_id != 0)
          jobs_to_check_.push_back({outcome.job_id, outcome.reserved_map_id});
        if (outcome.acknowledged) {
          ++counts->acknowledged;
          maps_[outcome.id] = {op.name, true, op.source_session_id, outcome.export_checksum};
        } else {
          pending_build_ = op;
          pending_build_map_id_ = outcome.reserved_map_id;
        }
        break;
      case OpKind::kImport:
        if (outcome.acknowledged) {
          ++counts->acknowledged;
          if (outcome.export_checksum.has_value()) {
            EXPECT_EQ(*outcome.export_checksum, import_checksum_) << op.name;
          }
          maps_[outcome.id] = {op.name, true, 0, import_checksum_};
        } else {
          pending_import_ = op.name;
        }
        break;
      case OpKind::kDelete:
        for (size_t i = 0; i < outcome.deletion_status.size(); ++i) {
          const Deletion& deletion = op.deletions[i];
          const absl::Status& status = outcome.deletion_status[i];
          if (status.ok()) {
            ++deletions_.acknowledged;
            Forget(deletion);
          } else if (IsTransportError(status)) {
            pending_deletions_.push_back(deletion);
          } else {
            // A definite refusal (e.g. FailedPrecondition): nothing deleted.
            // NotFound would mean something acknowledged was lost.
            EXPECT_FALSE(absl::IsNotFound(status)) << op.name << ": " << status;
          }
        }
        if (outcome.deletion_status.size() == op.deletions.size() &&
            std::all_of(outcome.deletion_status.begin(), outcome.deletion_status.end(),
                        [](const absl::Status& s) { return s.ok(); })) {
          ++counts->acknowledged;
        }
        break;
    }
  }

  // The restarted server against the model (see the file comment).
  void Verify(std::vector<KindCounts>* counts) {
    absl::StatusOr<std::vector<v1::SessionInfo>> session_list = client_->ListSessions();
    ASSERT_TRUE(session_list.ok()) << session_list.status();
    std::map<int64_t, v1::SessionInfo> listed_sessions;
    for (const v1::SessionInfo& info : *session_list) listed_sessions[info.session_id()] = info;
    absl::StatusOr<std::vector<v1::MapInfo>> map_list = client_->ListMaps();
    ASSERT_TRUE(map_list.ok()) << map_list.status();
    std::map<int64_t, v1::MapInfo> listed_maps;
    for (const v1::MapInfo& info : *map_list) listed_maps[info.map_id()] = info;

    // Interrupted deletions: done (absent) or not done (present, and then
    // checked like every other object below).
    for (const Deletion& deletion : pending_deletions_) {
      const bool present = deletion.is_session ? listed_sessions.contains(deletion.id)
                                               : listed_maps.contains(deletion.id);
      if (present) {
        ++deletions_.absent_later;
        continue;
      }
      ++deletions_.committed_later;
      Forget(deletion);
    }
    pending_deletions_.clear();

    // Sessions nobody acknowledged: only the interrupted upload, whole.
    bool pending_upload_found = false;
    for (const auto& [id, info] : listed_sessions) {
      if (sessions_.contains(id)) continue;
      EXPECT_FALSE(deleted_session_names_.contains(info.name()))
          << "deleted session \"" << info.name() << "\" is back as session " << id;
      if (pending_upload_.has_value() && info.name() == pending_upload_->name &&
          !pending_upload_found) {
        pending_upload_found = true;
        sessions_[id] = *pending_upload_;  // its content is checked below
        continue;
      }
      ADD_FAILURE() << "session " << id << " \"" << info.name()
                    << "\" was never uploaded or its upload was not the interrupted one";
    }
    if (pending_upload_.has_value()) {
      KindCounts& c = (*counts)[static_cast<int>(OpKind::kUpload)];
      ++(pending_upload_found ? c.committed_later : c.absent_later);
      pending_upload_.reset();
    }
    for (const auto& [id, expected] : sessions_) {
      auto it = listed_sessions.find(id);
      if (it == listed_sessions.end()) {
        ADD_FAILURE() << "acknowledged session " << id << " \"" << expected.name << "\" is lost";
        continue;
      }
      EXPECT_EQ(it->second.name(), expected.name);
      EXPECT_EQ(it->second.num_frames(), expected.num_frames) << expected.name;
      absl::StatusOr<Session> downloaded = client_->DownloadSession(id);
      ASSERT_TRUE(downloaded.ok()) << expected.name << ": " << downloaded.status();
      EXPECT_EQ(downloaded->num_frames(), expected.num_frames) << expected.name;
      EXPECT_EQ(SessionChecksum(*downloaded), expected.checksum)
          << "session " << id << " \"" << expected.name << "\" has other content than uploaded";
    }

    // Maps: never half-built; unknown ones only from the interrupted build
    // or import.
    bool pending_build_found = false;
    bool pending_build_ready = false;
    bool pending_import_found = false;
    for (const auto& [id, info] : listed_maps) {
      EXPECT_TRUE(info.state() == v1::MAP_STATE_READY || info.state() == v1::MAP_STATE_FAILED)
          << "map " << id << " \"" << info.name() << "\" is " << v1::MapState_Name(info.state())
          << " after a restart";
      if (maps_.contains(id)) continue;
      EXPECT_FALSE(deleted_map_names_.contains(info.name()))
          << "deleted map \"" << info.name() << "\" is back as map " << id;
      if (pending_build_.has_value() && info.name() == pending_build_->name &&
          !pending_build_found) {
        pending_build_found = true;
        if (pending_build_map_id_ != 0) {
          EXPECT_EQ(id, pending_build_map_id_);
        }
        const bool ready = info.state() == v1::MAP_STATE_READY;
        pending_build_ready = ready;
        if (!ready) {
          EXPECT_TRUE(absl::StrContains(info.error(), "interrupted")) << info.error();
        }
        maps_[id] = {info.name(), ready, pending_build_->source_session_id, std::nullopt};
        continue;
      }
      if (pending_import_.has_value() && info.name() == *pending_import_ && !pending_import_found) {
        pending_import_found = true;
        EXPECT_EQ(info.state(), v1::MAP_STATE_READY) << info.name();
        maps_[id] = {info.name(), true, 0, import_checksum_};
        continue;
      }
      ADD_FAILURE() << "map " << id << " \"" << info.name() << "\" ("
                    << v1::MapState_Name(info.state()) << ") was never acknowledged";
    }
    if (pending_build_.has_value()) {
      KindCounts& c = (*counts)[static_cast<int>(OpKind::kBuild)];
      ++(pending_build_ready ? c.committed_later : c.absent_later);
      // A build whose BuildMap answer arrived had its map reserved.
      if (pending_build_map_id_ != 0) {
        EXPECT_TRUE(pending_build_found) << "map " << pending_build_map_id_ << " reserved by "
                                         << pending_build_->name << " is gone";
      }
      pending_build_.reset();
      pending_build_map_id_ = 0;
    }
    if (pending_import_.has_value()) {
      KindCounts& c = (*counts)[static_cast<int>(OpKind::kImport)];
      ++(pending_import_found ? c.committed_later : c.absent_later);
      pending_import_.reset();
    }
    const DescriptorMatrix queries = world_[1].descriptors.topRows(2);
    for (auto& [id, expected] : maps_) {
      auto it = listed_maps.find(id);
      if (it == listed_maps.end()) {
        ADD_FAILURE() << "acknowledged map " << id << " \"" << expected.name << "\" is lost";
        continue;
      }
      EXPECT_EQ(it->second.name(), expected.name);
      if (!expected.ready) {
        EXPECT_EQ(it->second.state(), v1::MAP_STATE_FAILED) << expected.name;
        continue;
      }
      EXPECT_EQ(it->second.state(), v1::MAP_STATE_READY) << expected.name;
      absl::StatusOr<std::string> file = client_->ExportMap(id);
      ASSERT_TRUE(file.ok()) << expected.name << ": " << file.status();
      const uint64_t checksum = BytesChecksum(*file);
      if (!expected.export_checksum.has_value()) expected.export_checksum = checksum;
      EXPECT_EQ(checksum, *expected.export_checksum)
          << "map " << id << " \"" << expected.name << "\" exports other bytes than before";
      absl::StatusOr<std::vector<v1::PlaceList>> places =
          client_->QueryPlace(id, queries, 3, v1::SEARCH_MODE_SEGMENT);
      ASSERT_TRUE(places.ok()) << expected.name << ": " << places.status();
      ASSERT_EQ(places->size(), 2u);
      for (const v1::PlaceList& list : *places) EXPECT_GT(list.places_size(), 0) << expected.name;
    }

    // Build jobs of the last operation: terminal, and consistent with their map.
    for (const auto& [job_id, map_id] : jobs_to_check_) {
      absl::StatusOr<v1::JobProgress> job = client_->GetJob(job_id);
      ASSERT_TRUE(job.ok()) << "job " << job_id << ": " << job.status();
      const bool map_ready = maps_.contains(map_id) && maps_[map_id].ready;
      if (map_ready) {
        EXPECT_EQ(job->state(), v1::JOB_STATE_SUCCEEDED)
            << "job " << job_id << " of READY map " << map_id << ": " << job->message();
      } else {
        EXPECT_EQ(job->state(), v1::JOB_STATE_FAILED) << "job " << job_id;
        EXPECT_TRUE(absl::StrContains(job->message(), "interrupted"))
            << "job " << job_id << ": " << job->message();
      }
    }
    jobs_to_check_.clear();
  }

  TempDir dir_;
  std::vector<Session> world_;
  std::string db_path_;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<Client> client_;

  // The model: what must be there after every restart.
  int64_t base_session_id_ = 0;
  std::string reference_file_;
  uint64_t import_checksum_ = 0;
  std::map<int64_t, ExpectedSession> sessions_;
  std::map<int64_t, ExpectedMap> maps_;
  // Deleted objects by name (unique here): SQLite reuses the largest rowid
  // after it is deleted, so a later object may carry a deleted one's id.
  std::set<std::string> deleted_session_names_;
  std::set<std::string> deleted_map_names_;
  // The last operation, when not acknowledged.
  std::optional<ExpectedSession> pending_upload_;
  std::optional<Operation> pending_build_;
  int64_t pending_build_map_id_ = 0;
  std::optional<std::string> pending_import_;
  std::vector<Deletion> pending_deletions_;
  std::vector<std::pair<int64_t, int64_t>> jobs_to_check_;  // (job id, map id)
  KindCounts deletions_;  // per single deletion (a delete operation has up to two)
};

TEST_F(CrashConsistencyTest, SigkillDuringWritesLosesNothingAcknowledgedAndLeavesNothingPartial) {
  const int kills = EnvInt("FLATVPR_CRASH_KILLS", kDefaultKills);
  const uint32_t seed = static_cast<uint32_t>(EnvInt("FLATVPR_CRASH_SEED", kDefaultSeed));
  ASSERT_GT(kills, 0);
  std::printf("[crash] seed %u, %d kills (FLATVPR_CRASH_SEED, FLATVPR_CRASH_KILLS)\n", seed, kills);
  const auto test_started = Clock::now();
  std::mt19937 rng(seed);

  ASSERT_NO_FATAL_FAILURE(StartServer());
  ASSERT_NO_FATAL_FAILURE(CreateBaseline());
  std::vector<KindCounts> counts(kNumOpKinds);
  ASSERT_NO_FATAL_FAILURE(Verify(&counts));

  for (int kill = 0; kill < kills; ++kill) {
    const OpKind kind = static_cast<OpKind>(kill % kNumOpKinds);
    const int delay_us = std::uniform_int_distribution<int>(0, MaxKillDelayUs(kind))(rng);
    const std::string where = absl::StrCat("seed ", seed, ", kill ", kill, " (", OpKindName(kind),
                                           " killed after ", delay_us / 1000.0, " ms)");
    SCOPED_TRACE(where);
    const Operation op = PrepareOperation(kind, kill, rng);
    ++counts[static_cast<int>(kind)].kills;

    Outcome outcome;
    const auto started = Clock::now();
    std::thread worker([&] { outcome = Run(op, client_.get()); });
    std::this_thread::sleep_until(started + std::chrono::microseconds(delay_us));
    server_->Kill();
    worker.join();
    client_.reset();
    std::printf("[crash] %s: %s (the operation ended after %.1f ms)\n", where.c_str(),
                outcome.acknowledged ? "acknowledged" : "not acknowledged", outcome.elapsed_ms);
    std::fflush(stdout);

    CheckDatabaseFile();
    Record(op, outcome, &counts[static_cast<int>(kind)]);
    ASSERT_NO_FATAL_FAILURE(StartServer());
    ASSERT_NO_FATAL_FAILURE(Verify(&counts));
    // Stop at the first inconsistency: what follows would only repeat it.
    ASSERT_FALSE(HasFailure()) << "first inconsistency at " << where << "; server log:\n"
                               << server_->Log();
  }

  const double elapsed_s = std::chrono::duration<double>(Clock::now() - test_started).count();
  for (int k = 0; k < kNumOpKinds; ++k) {
    const KindCounts& c = counts[k];
    std::printf(
        "[crash] %-6s kills %3d: acknowledged %3d, interrupted then committed %3d, "
        "interrupted and not done %3d\n",
        OpKindName(static_cast<OpKind>(k)), c.kills, c.acknowledged, c.committed_later,
        c.absent_later);
  }
  std::printf(
      "[crash] single deletions: acknowledged %d, interrupted then done %d, "
      "interrupted and not done %d\n",
      deletions_.acknowledged, deletions_.committed_later, deletions_.absent_later);
  std::printf("[crash] final model: %zu sessions, %zu maps; %.1f s in all\n", sessions_.size(),
              maps_.size(), elapsed_s);
  EXPECT_TRUE(server_->Stop().ok()) << server_->Log();
}

}  // namespace
}  // namespace flatvpr::integration
