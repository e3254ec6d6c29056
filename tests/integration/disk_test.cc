// Disk-full and read-only database (FlatVPR issue 7): the real
// flatvpr-server with its database on a small size-limited tmpfs mounted by
// the test (CI runs as root; without root or when mount(2) fails the test
// FAILS, it does not skip).
//
// The database path given to the server is a symlink in the test's temp
// directory to the file on the mount (SQLite resolves it, so the -wal and
// -shm files live on the mount too), so that the server's log stays on the
// ordinary disk: it is written while the mount is full or read-only.
//
//   DiskFull: uploads sessions until one fails. The failure must be
//     RESOURCE_EXHAUSTED "... database or disk is full" with no file path;
//     every acknowledged session is still listed and downloads identically;
//     GetSession, ListSessions, ListMaps, ExportMap and QueryPlace keep
//     working. A map build started on the full disk fails clearly (its
//     BuildMap answer, or its job FAILED with the reason), and its map is
//     FAILED or absent, never left BUILDING. Once the mount is grown
//     (remount,size=) uploads and builds work again; after a clean stop the
//     database passes PRAGMA integrity_check, and a restarted server lists
//     everything acknowledged.
//   ReadOnlyVolume: a database written, the server stopped, the mount turned
//     read-only, the server started again: it starts and serves every read;
//     every write (upload, build, delete session / map, import) fails with
//     FAILED_PRECONDITION "... readonly database", and nothing changes.
//   ReadOnlyVolumeAfterCrash: the same after a SIGKILL (the -wal and -shm
//     files left behind): everything acknowledged is served.
// Linux refuses to turn a mount read-only while the server holds the
// database open for writing (EBUSY; checked below), so "turned read-only
// while running" is covered at the storage level by
// tests/storage/write_fault_test.cc (a fault-injecting SQLite VFS).
//
// Every mount is under the test's own temp directory and is lazily
// unmounted (umount2 MNT_DETACH) by its owner's destructor, also on failure;
// every wait is bounded (client calls 10 s, jobs 60 s).
#include <gtest/gtest.h>
#include <sys/mount.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <string>
#include <thread>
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

constexpr char kSqliteBin[] = "/usr/bin/sqlite3";
// Room for the schema and a handful of 800-frame, D = 32 sessions (each
// ~0.2 MB in the database and again in the WAL).
constexpr int64_t kSmallMountBytes = 3 << 20;
constexpr int64_t kGrownMountBytes = 64 << 20;
constexpr int kMaxUploads = 60;
// Space given back step by step while a build keeps being refused.
constexpr int64_t kBallastBytes = 256 << 10;
constexpr int64_t kBallastStepBytes = 8 << 10;

// A tmpfs mounted at a fresh directory; lazily unmounted on destruction.
class TmpfsMount {
 public:
  static absl::StatusOr<std::unique_ptr<TmpfsMount>> Mount(const std::string& dir,
                                                           int64_t size_bytes) {
    if (geteuid() != 0) {
      return absl::FailedPreconditionError(
          "this test mounts a tmpfs and must run as root (CI does)");
    }
    std::error_code error;
    std::filesystem::create_directories(dir, error);
    if (error) return absl::InternalError(absl::StrCat("mkdir ", dir, ": ", error.message()));
    const std::string options = absl::StrCat("size=", size_bytes, ",mode=0755");
    if (mount("tmpfs", dir.c_str(), "tmpfs", MS_NOSUID | MS_NODEV, options.c_str()) != 0) {
      return absl::InternalError(absl::StrCat("mount -t tmpfs -o ", options, " ", dir, ": ",
                                              std::strerror(errno)));
    }
    return std::unique_ptr<TmpfsMount>(new TmpfsMount(dir));
  }
  ~TmpfsMount() {
    if (umount2(dir_.c_str(), MNT_DETACH) != 0) {
      std::fprintf(stderr, "umount -l %s: %s\n", dir_.c_str(), std::strerror(errno));
    }
  }
  TmpfsMount(const TmpfsMount&) = delete;
  TmpfsMount& operator=(const TmpfsMount&) = delete;

  // mount -o remount,size=<bytes> (works while files are open).
  absl::Status Resize(int64_t size_bytes) {
    return Remount(0, absl::StrCat("size=", size_bytes));
  }
  // mount -o remount,ro / remount,rw. Read-only fails with EBUSY while a
  // file on the mount is open for writing.
  absl::Status SetReadOnly(bool read_only) { return Remount(read_only ? MS_RDONLY : 0, ""); }

  int64_t FreeBytes() const {
    struct statvfs info {};
    if (statvfs(dir_.c_str(), &info) != 0) return -1;
    return static_cast<int64_t>(info.f_bavail) * static_cast<int64_t>(info.f_frsize);
  }
  const std::string& dir() const { return dir_; }

 private:
  explicit TmpfsMount(std::string dir) : dir_(std::move(dir)) {}
  absl::Status Remount(unsigned long flags, const std::string& data) {
    if (mount(nullptr, dir_.c_str(), nullptr, MS_REMOUNT | MS_NOSUID | MS_NODEV | flags,
              data.empty() ? nullptr : data.c_str()) != 0) {
      return absl::Status(errno == EBUSY ? absl::StatusCode::kUnavailable
                                         : absl::StatusCode::kInternal,
                          absl::StrCat("remount ", dir_, " (", data, flags ? " ro" : "",
                                       "): ", std::strerror(errno)));
    }
    return absl::OkStatus();
  }

  std::string dir_;
};

// FNV-1a, 64 bits, of everything a session carries.
uint64_t SessionChecksum(const Session& session) {
  uint64_t hash = 0xcbf29ce484222325ull;
  const auto add = [&hash](const void* data, size_t size) {
    const auto* bytes = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < size; ++i) {
      hash ^= bytes[i];
      hash *= 0x100000001b3ull;
    }
  };
  const int64_t frames = session.num_frames();
  add(&frames, sizeof(frames));
  for (const double t : session.timestamps_s) add(&t, sizeof(t));
  for (const Pose2& p : session.poses) {
    add(&p.x_m, sizeof(double));
    add(&p.y_m, sizeof(double));
    add(&p.theta_rad, sizeof(double));
  }
  add(session.descriptors.data(), sizeof(float) * session.descriptors.size());
  for (const Pose2& p : session.odometry) {
    add(&p.x_m, sizeof(double));
    add(&p.y_m, sizeof(double));
    add(&p.theta_rad, sizeof(double));
  }
  return hash;
}

struct Acknowledged {
  int64_t id = 0;
  std::string name;
  int64_t num_frames = 0;
  uint64_t checksum = 0;
};

class DiskTest : public testing::Test {
 protected:
  void SetUp() override {
    const std::string world_dir = dir_.File("world");
    ASSERT_TRUE(GenerateWorld(world_dir, kRouteLengthM, 2, kDim).ok());
    absl::StatusOr<std::vector<Session>> world = io::ReadWorldFolder(world_dir);
    ASSERT_TRUE(world.ok()) << world.status();
    world_ = *std::move(world);
    ASSERT_EQ(world_.size(), 2u);
    ASSERT_TRUE(std::filesystem::exists(kSqliteBin)) << kSqliteBin << " is needed";
  }

  void MountSmall(int64_t size_bytes) {
    absl::StatusOr<std::unique_ptr<TmpfsMount>> mounted =
        TmpfsMount::Mount(dir_.File("mnt"), size_bytes);
    ASSERT_TRUE(mounted.ok()) << mounted.status();
    mount_ = *std::move(mounted);
    db_path_ = dir_.File("flatvpr.db");
    std::error_code error;
    std::filesystem::create_symlink(mount_->dir() + "/flatvpr.db", db_path_, error);
    ASSERT_FALSE(error) << error.message();
  }

  void StartServer() {
    absl::StatusOr<std::unique_ptr<ServerProcess>> server =
        ServerProcess::Start(db_path_, {"--log-level", "warn"});
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
    client::ClientOptions options;
    options.connect_timeout = absl::Seconds(10);
    options.call_timeout = absl::Seconds(10);
    absl::StatusOr<std::unique_ptr<Client>> client = Client::Connect(server_->target(), options);
    ASSERT_TRUE(client.ok()) << client.status();
    client_ = *std::move(client);
  }

  void StopServer() {
    client_.reset();
    if (server_ != nullptr) {
      const std::string log = server_->Log();
      EXPECT_TRUE(server_->Stop().ok()) << log;
      server_.reset();
    }
  }

  absl::StatusOr<Acknowledged> Upload(const Session& session, const std::string& name) {
    absl::StatusOr<v1::UploadSessionResponse> uploaded =
        client_->UploadSession(session, {.name = name, .season = "disk", .idempotency_key = ""});
    if (!uploaded.ok()) return uploaded.status();
    return Acknowledged{uploaded->session_id(), name, session.num_frames(),
                        SessionChecksum(session)};
  }

  v1::BuildMapRequest BuildRequest(int64_t session_id, const std::string& name) {
    v1::BuildMapRequest request;
    request.set_session_id(session_id);
    *request.mutable_train() = ShortTraining();
    request.set_anchor_spacing_m(kAnchorSpacingM);
    request.set_name(name);
    return request;
  }

  // Builds a map to READY; its id.
  int64_t BuildReadyMap(int64_t session_id, const std::string& name) {
    absl::StatusOr<v1::BuildMapResponse> started = client_->BuildMap(BuildRequest(session_id, name));
    EXPECT_TRUE(started.ok()) << started.status();
    if (!started.ok()) return 0;
    absl::StatusOr<v1::JobProgress> done = WaitForJob(*client_, started->job_id(), 60.0);
    EXPECT_TRUE(done.ok()) << done.status();
    if (!done.ok()) return 0;
    EXPECT_EQ(done->state(), v1::JOB_STATE_SUCCEEDED) << done->message();
    return done->result_id();
  }

  // Every acknowledged session listed, with its content.
  void ExpectSessionsIntact(const std::vector<Acknowledged>& sessions) {
    absl::StatusOr<std::vector<v1::SessionInfo>> listed = client_->ListSessions();
    ASSERT_TRUE(listed.ok()) << listed.status();
    for (const Acknowledged& expected : sessions) {
      SCOPED_TRACE(expected.name);
      const auto it = std::find_if(listed->begin(), listed->end(), [&](const v1::SessionInfo& s) {
        return s.session_id() == expected.id;
      });
      ASSERT_NE(it, listed->end()) << "acknowledged session " << expected.id << " is not listed";
      EXPECT_EQ(it->name(), expected.name);
      EXPECT_EQ(it->num_frames(), expected.num_frames);
      absl::StatusOr<v1::SessionInfo> info = client_->GetSession(expected.id);
      ASSERT_TRUE(info.ok()) << info.status();
      EXPECT_EQ(info->num_frames(), expected.num_frames);
      absl::StatusOr<Session> downloaded = client_->DownloadSession(expected.id);
      ASSERT_TRUE(downloaded.ok()) << downloaded.status();
      EXPECT_EQ(SessionChecksum(*downloaded), expected.checksum) << "content differs";
    }
  }

  // The READY map answers ExportMap with `bytes` and QueryPlace.
  void ExpectMapServes(int64_t map_id, const std::string& bytes) {
    absl::StatusOr<v1::MapInfo> info = client_->GetMap(map_id);
    ASSERT_TRUE(info.ok()) << info.status();
    EXPECT_EQ(info->state(), v1::MAP_STATE_READY);
    absl::StatusOr<std::string> exported = client_->ExportMap(map_id);
    ASSERT_TRUE(exported.ok()) << exported.status();
    EXPECT_TRUE(*exported == bytes) << "map " << map_id << " exports other bytes";
    absl::StatusOr<std::vector<v1::PlaceList>> places =
        client_->QueryPlace(map_id, world_[1].descriptors.topRows(3), 3, v1::SEARCH_MODE_SEGMENT);
    ASSERT_TRUE(places.ok()) << places.status();
    ASSERT_EQ(places->size(), 3u);
    for (const v1::PlaceList& list : *places) EXPECT_GT(list.places_size(), 0);
  }

  void ExpectNoPath(const absl::Status& status) {
    EXPECT_FALSE(absl::StrContains(status.message(), dir_.path())) << status;
    EXPECT_FALSE(absl::StrContains(status.message(), "flatvpr.db")) << status;
  }

  void ExpectDiskFull(const absl::Status& status, const std::string& what) {
    EXPECT_TRUE(absl::IsResourceExhausted(status)) << what << ": " << status;
    EXPECT_TRUE(absl::StrContains(status.message(), "database or disk is full"))
        << what << ": " << status;
    ExpectNoPath(status);
  }

  void ExpectReadOnly(const absl::Status& status, const std::string& what) {
    EXPECT_TRUE(absl::IsFailedPrecondition(status)) << what << ": " << status;
    EXPECT_TRUE(absl::StrContains(status.message(), "readonly database"))
        << what << ": " << status;
    ExpectNoPath(status);
  }

  // PRAGMA integrity_check of the (stopped) server's database, read-only.
  void ExpectDatabaseIntact() {
    const CommandResult result = RunCommand(kSqliteBin,
                                            {"-readonly", mount_->dir() + "/flatvpr.db",
                                             "PRAGMA integrity_check; PRAGMA foreign_key_check;"},
                                            30.0);
    EXPECT_EQ(result.exit_code, 0) << result.err;
    EXPECT_EQ(result.out, "ok\n") << result.err;
  }

  std::string Snapshot() { return StoredSnapshot(*client_); }

  // Declared first: destroyed last, after the mount is detached.
  TempDir dir_;
  std::unique_ptr<TmpfsMount> mount_;
  std::vector<Session> world_;
  std::string db_path_;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<Client> client_;

  void TearDown() override {
    client_.reset();
    server_.reset();  // SIGKILLs a server still running
    mount_.reset();
  }
};

TEST_F(DiskTest, DiskFullFailsClearlyKeepsEverythingAndRecovers) {
  const auto started = Clock::now();
  ASSERT_NO_FATAL_FAILURE(MountSmall(kSmallMountBytes));
  // Ballast, given back in steps below to find the space where a build is
  // accepted but cannot complete.
  const std::string ballast = mount_->dir() + "/ballast";
  {
    std::ofstream out(ballast, std::ios::binary);
    out << std::string(kBallastBytes, 'b');
    ASSERT_TRUE(out.good());
  }
  ASSERT_NO_FATAL_FAILURE(StartServer());

  std::vector<Acknowledged> sessions;
  absl::StatusOr<Acknowledged> base = Upload(world_[0], "base");
  ASSERT_TRUE(base.ok()) << base.status();
  sessions.push_back(*base);
  const int64_t map_id = BuildReadyMap(base->id, "base-map");
  ASSERT_NE(map_id, 0);
  absl::StatusOr<std::string> map_bytes = client_->ExportMap(map_id);
  ASSERT_TRUE(map_bytes.ok()) << map_bytes.status();

  // Fill the disk.
  absl::Status refused = absl::OkStatus();
  for (int i = 0; i < kMaxUploads && refused.ok(); ++i) {
    absl::StatusOr<Acknowledged> uploaded = Upload(world_[i % 2], absl::StrCat("fill-", i));
    if (uploaded.ok()) {
      sessions.push_back(*uploaded);
    } else {
      refused = uploaded.status();
    }
  }
  std::printf("[disk] %zu sessions acknowledged on a %lld KiB tmpfs, then: %s\n", sessions.size(),
              static_cast<long long>(kSmallMountBytes >> 10), refused.ToString().c_str());
  ASSERT_FALSE(refused.ok()) << kMaxUploads << " uploads fit: the mount is not small enough";
  EXPECT_GE(sessions.size(), 4u) << "the mount should hold a handful of sessions";
  ExpectDiskFull(refused, "the upload that did not fit");

  // Reads go on.
  ASSERT_NO_FATAL_FAILURE(ExpectSessionsIntact(sessions));
  ASSERT_NO_FATAL_FAILURE(ExpectMapServes(map_id, *map_bytes));
  absl::StatusOr<std::vector<v1::MapInfo>> maps = client_->ListMaps();
  ASSERT_TRUE(maps.ok()) << maps.status();
  EXPECT_EQ(maps->size(), 1u);
  // A second upload attempt is refused the same way (nothing half-stored
  // took the space back).
  ExpectDiskFull(Upload(world_[0], "again").status(), "a second upload");

  // A map build on the full disk: refused at once, or its job fails; either
  // way clearly, and its map is never left BUILDING. Space is given back in
  // steps until a build gets past its reservation.
  int64_t given_back = 0;
  bool build_accepted = false;
  while (!build_accepted && given_back <= kBallastBytes) {
    SCOPED_TRACE(absl::StrCat(given_back, " bytes of ballast given back"));
    absl::StatusOr<v1::BuildMapResponse> build =
        client_->BuildMap(BuildRequest(base->id, absl::StrCat("full-map-", given_back)));
    if (!build.ok()) {
      ExpectDiskFull(build.status(), "BuildMap");
    } else {
      build_accepted = true;
      absl::StatusOr<v1::JobProgress> job = WaitForJob(*client_, build->job_id(), 60.0);
      ASSERT_TRUE(job.ok()) << job.status();
      std::printf("[disk] build accepted with %lld bytes given back: job %s \"%s\"\n",
                  static_cast<long long>(given_back), v1::JobState_Name(job->state()).c_str(),
                  job->message().c_str());
      absl::StatusOr<v1::MapInfo> info = client_->GetMap(build->map_id());
      if (job->state() == v1::JOB_STATE_SUCCEEDED) {
        // Possible when the step freed enough for the whole map.
        ASSERT_TRUE(info.ok()) << info.status();
        EXPECT_EQ(info->state(), v1::MAP_STATE_READY);
      } else {
        EXPECT_EQ(job->state(), v1::JOB_STATE_FAILED);
        EXPECT_TRUE(absl::StrContains(job->message(), "database or disk is full"))
            << job->message();
        ExpectNoPath(absl::UnknownError(job->message()));
        if (info.ok()) {
          EXPECT_EQ(info->state(), v1::MAP_STATE_FAILED)
              << "map " << build->map_id() << " of a failed build: " << info->error();
          std::printf("[disk] its map is %s: \"%s\"\n", v1::MapState_Name(info->state()).c_str(),
                      info->error().c_str());
        } else {
          EXPECT_TRUE(absl::IsNotFound(info.status())) << info.status();
        }
      }
    }
    if (!build_accepted) {
      given_back += kBallastStepBytes;
      std::filesystem::resize_file(ballast, static_cast<uintmax_t>(
                                                std::max<int64_t>(0, kBallastBytes - given_back)));
    }
  }
  EXPECT_TRUE(build_accepted) << "no build was accepted even with the ballast removed";
  ASSERT_NO_FATAL_FAILURE(ExpectSessionsIntact(sessions));

  // Deleting on a full disk: either done or refused clearly.
  const absl::Status deleted = client_->DeleteSession(sessions.back().id);
  std::printf("[disk] DeleteSession on the full disk: %s\n", deleted.ToString().c_str());
  if (deleted.ok()) {
    sessions.pop_back();
  } else {
    ExpectDiskFull(deleted, "DeleteSession");
  }

  // Space again: writes work.
  ASSERT_TRUE(mount_->Resize(kGrownMountBytes).ok());
  absl::StatusOr<Acknowledged> after = Upload(world_[1], "after");
  ASSERT_TRUE(after.ok()) << after.status();
  sessions.push_back(*after);
  const int64_t after_map = BuildReadyMap(after->id, "after-map");
  EXPECT_NE(after_map, 0);
  ASSERT_NO_FATAL_FAILURE(ExpectSessionsIntact(sessions));

  // A clean stop, the file checked, a restart serving the same.
  ASSERT_NO_FATAL_FAILURE(StopServer());
  ASSERT_NO_FATAL_FAILURE(ExpectDatabaseIntact());
  ASSERT_NO_FATAL_FAILURE(StartServer());
  ASSERT_NO_FATAL_FAILURE(ExpectSessionsIntact(sessions));
  ASSERT_NO_FATAL_FAILURE(ExpectMapServes(map_id, *map_bytes));
  maps = client_->ListMaps();
  ASSERT_TRUE(maps.ok()) << maps.status();
  for (const v1::MapInfo& info : *maps) {
    EXPECT_NE(info.state(), v1::MAP_STATE_BUILDING) << info.name() << " after a restart";
  }
  ASSERT_NO_FATAL_FAILURE(StopServer());
  std::printf("[disk] disk-full scenario: %.1f s\n",
              std::chrono::duration<double>(Clock::now() - started).count());
}

TEST_F(DiskTest, ReadOnlyVolumeServesReadsAndRefusesWrites) {
  ASSERT_NO_FATAL_FAILURE(MountSmall(kGrownMountBytes));
  ASSERT_NO_FATAL_FAILURE(StartServer());
  absl::StatusOr<Acknowledged> base = Upload(world_[0], "base");
  ASSERT_TRUE(base.ok()) << base.status();
  absl::StatusOr<Acknowledged> other = Upload(world_[1], "other");
  ASSERT_TRUE(other.ok()) << other.status();
  const int64_t map_id = BuildReadyMap(base->id, "base-map");
  ASSERT_NE(map_id, 0);
  absl::StatusOr<std::string> map_bytes = client_->ExportMap(map_id);
  ASSERT_TRUE(map_bytes.ok()) << map_bytes.status();
  const std::string before = Snapshot();

  // Linux will not turn the volume read-only under the running server.
  const absl::Status busy = mount_->SetReadOnly(true);
  std::printf("[disk] remount,ro while the server runs: %s\n", busy.ToString().c_str());
  EXPECT_TRUE(absl::IsUnavailable(busy)) << "expected EBUSY: " << busy;
  if (busy.ok()) {
    ASSERT_TRUE(mount_->SetReadOnly(false).ok());
  }

  ASSERT_NO_FATAL_FAILURE(StopServer());
  ASSERT_TRUE(mount_->SetReadOnly(true).ok());
  ASSERT_NO_FATAL_FAILURE(StartServer());
  EXPECT_EQ(Snapshot(), before);
  ASSERT_NO_FATAL_FAILURE(ExpectSessionsIntact({*base, *other}));
  ASSERT_NO_FATAL_FAILURE(ExpectMapServes(map_id, *map_bytes));
  absl::StatusOr<std::vector<v1::AdapterInfo>> adapters = client_->ListAdapters();
  ASSERT_TRUE(adapters.ok()) << adapters.status();
  ASSERT_EQ(adapters->size(), 1u);
  EXPECT_TRUE(client_->GetAdapter(adapters->front().adapter_id()).ok());

  // Every kind of write.
  ExpectReadOnly(Upload(world_[1], "ro").status(), "UploadSession");
  ExpectReadOnly(client_->BuildMap(BuildRequest(base->id, "ro-map")).status(), "BuildMap");
  ExpectReadOnly(client_->DeleteSession(other->id), "DeleteSession");
  ExpectReadOnly(client_->DeleteMap(map_id), "DeleteMap");
  ExpectReadOnly(client_->ImportMap(*map_bytes, "ro-import").status(), "ImportMap");
  EXPECT_EQ(Snapshot(), before);
  ASSERT_NO_FATAL_FAILURE(ExpectSessionsIntact({*base, *other}));
  const std::string log = server_->Log();
  EXPECT_TRUE(absl::StrContains(log, "readonly database"))
      << "the start-up should log that it serves reads only:\n" << log;
  ASSERT_NO_FATAL_FAILURE(StopServer());
}

TEST_F(DiskTest, ReadOnlyVolumeAfterACrashServesWhatWasAcknowledged) {
  ASSERT_NO_FATAL_FAILURE(MountSmall(kGrownMountBytes));
  ASSERT_NO_FATAL_FAILURE(StartServer());
  absl::StatusOr<Acknowledged> base = Upload(world_[0], "base");
  ASSERT_TRUE(base.ok()) << base.status();
  absl::StatusOr<Acknowledged> other = Upload(world_[1], "other");
  ASSERT_TRUE(other.ok()) << other.status();
  const std::string before = Snapshot();
  client_.reset();
  server_->Kill();
  server_.reset();
  ASSERT_TRUE(std::filesystem::exists(mount_->dir() + "/flatvpr.db-wal"));
  ASSERT_TRUE(mount_->SetReadOnly(true).ok());
  ASSERT_NO_FATAL_FAILURE(StartServer());
  EXPECT_EQ(Snapshot(), before);
  ASSERT_NO_FATAL_FAILURE(ExpectSessionsIntact({*base, *other}));
  absl::StatusOr<Acknowledged> refused = Upload(world_[1], "ro");
  ExpectReadOnly(refused.status(), "UploadSession");
  ASSERT_NO_FATAL_FAILURE(StopServer());
}

}  // namespace
}  // namespace flatvpr::integration
