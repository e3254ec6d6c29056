// Repository: the map service's persistent store (DESIGN.md §9) — sessions
// with their frames, trained adapters, sparse maps and jobs — in one SQLite
// database file (or ":memory:").
//
// Every logical write is one transaction: it becomes visible whole when it
// commits, and any failure (validation, a constraint, a full disk, a crash)
// leaves the database as it was. Descriptors are stored as little-endian
// float32 blobs, one per frame. A map is stored as its map file
// (core/map/map_codec.h) *without* the adapter section: the adapter is a
// shared object of its own that the map references by id, and LoadMap joins
// the two back into complete contents (what ExportMap writes).
//
// Schema (PRAGMA user_version = kSchemaVersion; forward migrations run on
// Open, each in its own transaction):
//   v1  sessions(id, name, label, descriptor_dim, num_frames, length_m,
//                duration_s, has_odometry, idempotency_key UNIQUE,
//                content_hash, created_at_ms)
//       frames(session_id → sessions ON DELETE CASCADE, frame_index,
//              timestamp_s, x_m, y_m, theta_rad, odom_x_m, odom_y_m,
//              odom_theta_rad (NULL without odometry), descriptor BLOB)
//       adapters(id, name, descriptor_dim, config_json, metrics_json,
//                weights BLOB, created_at_ms)
//       adapter_training_sessions(adapter_id → adapters ON DELETE CASCADE,
//                position, session_id)  -- provenance, not a foreign key
//       maps(id, name, source_session_id → sessions, adapter_id → adapters,
//            params_json, provenance_json, metrics_json, descriptor_dim,
//            num_anchors, storage_bytes, map_file BLOB, created_at_ms)
//   v2  jobs(id, kind, state, params_json, progress_json, adapter_id,
//            map_id, message, created_at_ms, updated_at_ms);
//       indexes on maps(adapter_id) and maps(source_session_id)
//   v3  maps gains state ('building' | 'ready' | 'failed') and error; a
//       building or failed map may have no adapter_id and no map_file yet
//       (the table is rebuilt; maps stored before are 'ready')
//   v4  ids are never reused: sessions, adapters, maps and jobs are rebuilt
//       with AUTOINCREMENT, their sequences seeded above every id any row
//       still names (a job's map_id, an adapter's training session, ...);
//       maps gains the listed figures num_polyline_points, route_length_m
//       and file_bytes as columns, so that listing reads no map file
//       (filled from the stored files by the migration)
//
// Map lifecycle: ReserveMap stores a 'building' row when a build is
// submitted, so its id is known at once; the build job then calls
// CompleteMap ('ready') or FailMap ('failed', with the reason). Only a ready
// map can be loaded or exported; a building map cannot be deleted.
//
// Deletion rules: a session cannot be deleted while a map built from it
// exists, an adapter cannot be deleted while a map uses it (both
// FailedPrecondition, backed by foreign keys). Adapters trained on a deleted
// session keep their weights and the (now dangling) training session ids.
//
// Thread-safety: all methods may be called concurrently from any thread.
// Writes go through one SQLite connection, serialised by a mutex; reads use
// a small pool of read-only connections of their own (WAL mode: a reader
// sees the last committed state and never waits for a write transaction),
// except for an in-memory or immutable database, whose reads share the
// writer's connection and mutex. A lock held by another process is waited
// for up to busy_timeout_ms, then reported as Unavailable (flatvpr-server
// holds an exclusive lock on its database file, see server/process_lock.h).
#ifndef FLATVPR_STORAGE_REPOSITORY_H_
#define FLATVPR_STORAGE_REPOSITORY_H_

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "absl/base/thread_annotations.h"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/map/map_codec.h"
#include "storage/ids.h"

struct sqlite3;

namespace flatvpr::storage {

// The schema version this code writes and the newest it opens.
inline constexpr int kSchemaVersion = 4;
// Limits on what a caller may store (larger requests are InvalidArgument).
// Names, labels and idempotency keys are at most kMaxNameBytes of printable
// UTF-8 (core/io/text.h: well-formed, no control characters, no
// bidirectional overrides).
inline constexpr int kMaxDescriptorDim = 1 << 16;
inline constexpr size_t kMaxNameBytes = 256;

struct RepositoryOptions {
  // How long a statement waits for a lock held by another connection before
  // failing with Unavailable, milliseconds (≥ 0).
  int busy_timeout_ms = 5000;
  // Migrate only up to this schema version (1 … kSchemaVersion). Tests use
  // it to create old databases; servers leave the default.
  int target_schema_version = kSchemaVersion;
  // Most sessions, and most maps (any state), the database may hold:
  // CreateSession, CreateMap, ReserveMap and ImportMap return
  // ResourceExhausted when storing one more would exceed it (checked inside
  // their transaction, so concurrent writers cannot overshoot). 0 = no limit.
  int64_t max_sessions = 0;
  int64_t max_maps = 0;
  // Read-only connections that serve reads beside the writer (≥ 0; 0: every
  // read shares the writer's connection and waits for its writes).
  int reader_connections = 4;
  // Tests only: called inside CreateSession's transaction after each frame
  // row is written; a non-OK status aborts the upload (and is returned).
  std::function<absl::Status(int64_t frame_index)> after_frame_written_for_testing;

  absl::Status Validate() const;
};

// What describes a session besides its frames.
struct SessionMetadata {
  std::string name;   // non-empty, ≤ kMaxNameBytes
  std::string label;  // season / date label, e.g. "2012-04-29" (may be empty)
  int descriptor_dim = 0;  // must equal the frames' descriptor width
  // When set, a repeated CreateSession with the same key returns the first
  // session instead of storing a second one (see CreateSession).
  std::optional<std::string> idempotency_key;
};

struct SessionInfo {
  SessionId id;
  std::string name;
  std::string label;
  int descriptor_dim = 0;
  int64_t num_frames = 0;
  double length_m = 0.0;    // 2-D path length of the poses
  double duration_s = 0.0;  // last timestamp − first timestamp
  bool has_odometry = false;
  std::optional<std::string> idempotency_key;
  int64_t created_at_unix_ms = 0;
};

struct AdapterMetadata {
  std::string name;         // non-empty, ≤ kMaxNameBytes
  std::string config_json;  // adapter and loss parameters, epochs, seed, ...
  std::vector<SessionId> training_session_ids;  // each must exist when created
  std::string metrics_json;  // training metrics (final losses, time, ...)
};

struct AdapterInfo {
  AdapterId id;
  std::string name;
  int descriptor_dim = 0;
  std::string config_json;
  std::vector<SessionId> training_session_ids;
  std::string metrics_json;
  int64_t weights_bytes = 0;  // size of the EncodeAdapter blob
  int64_t num_maps = 0;       // maps (any state) that use it
  int64_t created_at_unix_ms = 0;
};

struct MapMetadata {
  std::string name;  // non-empty, ≤ kMaxNameBytes
  // The session the map was built from; nullopt for an imported map.
  std::optional<SessionId> source_session_id;
  AdapterId adapter_id;      // must exist and have the map's descriptor_dim
  std::string metrics_json;  // evaluation numbers, may be "{}" or empty
};

enum class MapState { kBuilding, kReady, kFailed };
// "building", "ready", "failed" (the stored text).
const char* MapStateName(MapState state);

// What a map being built is known by before its build runs (ReserveMap).
struct MapReservation {
  std::string name;  // non-empty, ≤ kMaxNameBytes
  std::optional<SessionId> source_session_id;  // must exist with descriptor_dim
  // The adapter when already known (must exist with descriptor_dim); a
  // build that trains its adapter first leaves it unset until CompleteMap.
  std::optional<AdapterId> adapter_id;
  int descriptor_dim = 0;  // in [1, kMaxDescriptorDim]
  std::string params_json = "{}";      // requested build parameters
  std::string provenance_json = "{}";  // what is known so far (e.g. session name)
};

struct MapInfo {
  MapId id;
  MapState state = MapState::kReady;
  std::string error;  // kFailed: why
  std::string name;
  std::optional<SessionId> source_session_id;
  AdapterId adapter_id;         // value 0 while building before its adapter is known
  std::string params_json;      // the map file's build parameters
  std::string provenance_json;  // the map file's provenance
  std::string metrics_json;
  int descriptor_dim = 0;
  int64_t num_anchors = 0;
  int64_t storage_bytes = 0;  // SparseMap::StorageBytes (adapter excluded)
  int64_t file_bytes = 0;     // size of the stored map file blob (0 unless ready)
  int64_t num_polyline_points = 0;  // vertices of the stored polyline (0 unless ready)
  double route_length_m = 0.0;      // arc length the anchors span (0 unless ready)
  int64_t created_at_unix_ms = 0;
};

// One page of a listing: at most `limit` objects (0: all) whose id is
// greater than `after_id` (ascending listings) or, for ListJobs (newest
// first), smaller than `before_id` (0: from the newest).
struct ListPage {
  int64_t after_id = 0;
  int64_t before_id = 0;
  int64_t limit = 0;
};

// What ImportMap created.
struct ImportedMap {
  AdapterId adapter_id;
  MapId map_id;
};

enum class JobState { kQueued, kRunning, kSucceeded, kFailed, kCancelled };
// "queued", "running", "succeeded", "failed", "cancelled" (the stored text).
const char* JobStateName(JobState state);
// True for kSucceeded, kFailed and kCancelled.
bool IsTerminal(JobState state);

struct JobUpdate {
  JobState state = JobState::kRunning;
  std::string progress_json;  // latest progress (epoch, losses, ETA, ...)
  std::optional<AdapterId> adapter_id;  // result ids once known
  std::optional<MapId> map_id;
  std::string message;  // e.g. the failure reason
};

struct JobRecord {
  JobId id;
  std::string kind;  // e.g. "train_adapter", "build_map"
  JobState state = JobState::kQueued;
  std::string params_json;
  std::string progress_json;
  std::optional<AdapterId> adapter_id;
  std::optional<MapId> map_id;
  std::string message;
  int64_t created_at_unix_ms = 0;
  int64_t updated_at_unix_ms = 0;
};

class Repository {
 public:
  // Opens (creating if needed) the database at `path` (":memory:" for a
  // private in-memory one), enables WAL, foreign keys and the busy timeout,
  // and migrates the schema forward to options.target_schema_version.
  // Errors: InvalidArgument for bad options; FailedPrecondition when the
  // database's schema version is newer than kSchemaVersion (written by a
  // newer server) or newer than the target; DataLoss when the file is not a
  // SQLite database or is corrupt; Unavailable when it cannot be opened or
  // is locked.
  static absl::StatusOr<std::unique_ptr<Repository>> Open(const std::string& path,
                                                          RepositoryOptions options = {});

  Repository(const Repository&) = delete;
  Repository& operator=(const Repository&) = delete;
  ~Repository();

  // The database's current schema version (PRAGMA user_version).
  absl::StatusOr<int> SchemaVersion();

  // ---- Sessions ----

  // Stores a session and all its frames in one transaction. Validated before
  // anything is written (InvalidArgument naming the frame): a non-empty name
  // (and a label, a key) within kMaxNameBytes of printable UTF-8; at least one frame; descriptor_dim in
  // [1, kMaxDescriptorDim] equal to frames.descriptors.cols(); one timestamp,
  // pose and descriptor row per frame (and one odometry entry per frame when
  // odometry is present); every value finite; timestamps strictly increasing.
  // `frames.name` is ignored (meta.name is stored).
  // Idempotency: when meta.idempotency_key names a stored session, that
  // session's id is returned and nothing is written if the content (metadata
  // and every frame value) is the same; AlreadyExists if it differs.
  // `deduplicated` (optional) receives whether that happened.
  absl::StatusOr<SessionId> CreateSession(const SessionMetadata& meta, const Session& frames,
                                          bool* deduplicated = nullptr);
  // Sessions by id (ListPage: a page of them).
  absl::StatusOr<std::vector<SessionInfo>> ListSessions(const ListPage& page = {});
  // NotFound "session <id> not found".
  absl::StatusOr<SessionInfo> GetSessionInfo(SessionId id);
  // The frames as a core Session (name = the stored name). NotFound; DataLoss
  // when a stored descriptor blob has the wrong size.
  absl::StatusOr<Session> LoadSession(SessionId id);
  // As LoadSession without the descriptors (an empty matrix): timestamps,
  // poses and odometry only, without reading the descriptor blobs.
  absl::StatusOr<Session> LoadSessionPoses(SessionId id);
  // Deletes the session and its frames. NotFound; FailedPrecondition while a
  // map built from it exists (the message names one).
  absl::Status DeleteSession(SessionId id);

  // ---- Adapters ----

  // Stores an adapter: `adapter_bytes` must be an EncodeAdapter result
  // (InvalidArgument otherwise, with the decoder's reason); its
  // descriptor_dim is recorded. NotFound when a training session does not
  // exist.
  absl::StatusOr<AdapterId> CreateAdapter(const AdapterMetadata& meta,
                                          std::string_view adapter_bytes);
  absl::StatusOr<std::vector<AdapterInfo>> ListAdapters(const ListPage& page = {});
  absl::StatusOr<AdapterInfo> GetAdapter(AdapterId id);  // NotFound
  // The stored EncodeAdapter bytes (decode with learn::DecodeAdapter). NotFound.
  absl::StatusOr<std::string> LoadAdapterBytes(AdapterId id);
  // NotFound; FailedPrecondition while a map uses it (the message names one).
  absl::Status DeleteAdapter(AdapterId id);

  // ---- Maps ----

  // Stores a map. The anchors, polyline, build parameters and provenance
  // come from `contents`; contents.adapter_bytes is ignored (the map
  // references meta.adapter_id). NotFound when the adapter or the source
  // session does not exist; InvalidArgument when the adapter's or the
  // source session's descriptor_dim differs from the map's, or the name is
  // empty or too long.
  absl::StatusOr<MapId> CreateMap(const MapMetadata& meta, const map::MapFileContents& contents);
  // Reserves a map in state kBuilding (no anchors, no file) and returns its
  // id. Same validation as CreateMap on the name, the source session and the
  // adapter when given; InvalidArgument for a descriptor_dim out of range.
  absl::StatusOr<MapId> ReserveMap(const MapReservation& reservation);
  // ReserveMap and CreateJob(job_kind, params_json) in one transaction, the
  // job naming the map (JobRecord::map_id): a build is reserved whole or
  // not at all (a full disk between the two left a map BUILDING with no job).
  struct ReservedBuild {
    MapId map_id;
    JobId job_id;
  };
  absl::StatusOr<ReservedBuild> ReserveMapBuild(const MapReservation& reservation,
                                                std::string_view job_kind,
                                                std::string_view params_json);
  // Stores the built map into a reserved one, which becomes kReady, in one
  // transaction. NotFound for an unknown map or adapter; FailedPrecondition
  // when the map is not kBuilding (a failed build stays failed);
  // InvalidArgument when the contents' or the adapter's descriptor_dim
  // differs from the reservation's. contents.adapter_bytes is ignored.
  absl::Status CompleteMap(MapId id, AdapterId adapter_id, std::string_view metrics_json,
                           const map::MapFileContents& contents);
  // Marks a reserved map kFailed with `message`. NotFound; FailedPrecondition
  // when it is not kBuilding.
  absl::Status FailMap(MapId id, std::string_view message);
  // Marks every kBuilding map failed with `message` (called at server start,
  // like MarkRunningJobsFailed). Returns how many maps were marked.
  absl::StatusOr<int64_t> MarkBuildingMapsFailed(std::string_view message);
  // Imports a complete map file (with its adapter) in one transaction: the
  // adapter becomes a new stored adapter named "<name> adapter", the map a
  // new map named `name` without a source session. InvalidArgument when the
  // bytes are not a valid map file with a valid adapter of the same
  // dimension (DecodeMapFile's reason included), or `name` is invalid.
  absl::StatusOr<ImportedMap> ImportMap(const std::string& name, std::string_view map_file_bytes);
  // Maps by id; reads no map file.
  absl::StatusOr<std::vector<MapInfo>> ListMaps(const ListPage& page = {});
  absl::StatusOr<MapInfo> GetMapInfo(MapId id);  // NotFound
  // The map with its adapter's bytes filled in. NotFound; FailedPrecondition
  // "map <id> is not ready: it is building|failed (…)"; DataLoss "map <id>
  // is damaged: …" when the stored blob does not decode; FailedPrecondition
  // when it was written in a newer map file format than this program reads.
  absl::StatusOr<map::MapFileContents> LoadMap(MapId id);
  // EncodeMapFile(LoadMap(id)): the self-describing file ExportMap returns.
  absl::StatusOr<std::string> ExportMapFile(MapId id);
  // Replaces the map's metrics (e.g. after an evaluation). NotFound.
  absl::Status UpdateMapMetrics(MapId id, std::string_view metrics_json);
  // NotFound; FailedPrecondition while it is kBuilding (cancel its job
  // first: the map becomes kFailed and can then be deleted).
  absl::Status DeleteMap(MapId id);

  // ---- Jobs ----

  // A new job in state kQueued. InvalidArgument when `kind` is empty.
  absl::StatusOr<JobId> CreateJob(std::string_view kind, std::string_view params_json);
  // Records a job's progress or final state. NotFound; FailedPrecondition
  // when the job is already in a terminal state (its outcome is final);
  // NotFound when a result id names no stored adapter or map.
  absl::Status UpdateJob(JobId id, const JobUpdate& update);
  absl::StatusOr<JobRecord> GetJob(JobId id);  // NotFound
  // Jobs, newest first (ListPage::before_id pages backwards).
  absl::StatusOr<std::vector<JobRecord>> ListJobs(const ListPage& page = {});
  // Marks every queued or running job failed with `message` (called at
  // server start: a job interrupted by a restart never stays running),
  // except a build job whose map is already ready, which is marked
  // succeeded (the crash came between CompleteMap and the job's final
  // update; found by integration_crash_test). One transaction. Returns how
  // many jobs were marked failed.
  absl::StatusOr<int64_t> MarkRunningJobsFailed(std::string_view message);

 private:
  // The connection of one read (see the thread-safety note above): a pooled
  // read-only connection, or the writer's with mu_ held while the database
  // has no readers. Returned (or unlocked) on destruction.
  class ReadConnection {
   public:
    explicit ReadConnection(Repository* repository);
    ~ReadConnection();
    ReadConnection(const ReadConnection&) = delete;
    ReadConnection& operator=(const ReadConnection&) = delete;
    sqlite3* db() const { return db_; }

   private:
    Repository* repository_;
    sqlite3* db_ = nullptr;
    std::unique_lock<std::mutex> writer_lock_;  // held when db_ is the writer's
  };

  Repository(sqlite3* db, RepositoryOptions options);

  // Opens options_.reader_connections read-only connections to `path`.
  absl::Status OpenReaders(const std::string& path);

  absl::Status Migrate(int target_version) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // On a full disk, a job's or a build's final state must still be
  // recorded: FailMap and UpdateJob try once more after a truncating WAL
  // checkpoint, which gives the space of superseded log frames back. True
  // when the checkpoint ran.
  bool CheckpointToFreeSpace();
  absl::Status FailMapOnce(MapId id, std::string_view message);
  absl::Status UpdateJobOnce(JobId id, const JobUpdate& update);
  absl::StatusOr<Session> LoadSessionFrames(SessionId id, bool with_descriptors);
  absl::StatusOr<MapId> InsertMapLocked(const MapMetadata& meta,
                                        const map::MapFileContents& contents)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::Status CheckMapReferencesLocked(const std::string& name, int dim,
                                        std::optional<SessionId> source_session_id,
                                        std::optional<AdapterId> adapter_id)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // The map's info; FailedPrecondition unless it is kBuilding.
  absl::StatusOr<MapInfo> GetBuildingMapLocked(MapId id) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<MapId> InsertReservationLocked(const MapReservation& reservation)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<JobId> InsertJobLocked(std::string_view kind, std::string_view params_json,
                                        std::optional<MapId> map_id)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  // ResourceExhausted when `table` (sessions or maps) holds `max` rows (max > 0).
  absl::Status CheckRoomLocked(const char* table, int64_t max, const char* option)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<AdapterId> InsertAdapterLocked(const AdapterMetadata& meta,
                                                std::string_view adapter_bytes)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<AdapterInfo> GetAdapterLocked(AdapterId id) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  absl::StatusOr<SessionInfo> GetSessionInfoLocked(SessionId id)
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  std::mutex mu_;
  sqlite3* db_ ABSL_GUARDED_BY(mu_);
  const RepositoryOptions options_;
  // Read-only connections: all of them (set by Open, closed by the
  // destructor) and those not lent out now.
  std::vector<sqlite3*> readers_;
  std::mutex readers_mu_;
  std::condition_variable reader_returned_;
  std::vector<sqlite3*> idle_readers_ ABSL_GUARDED_BY(readers_mu_);
};

}  // namespace flatvpr::storage

#endif  // FLATVPR_STORAGE_REPOSITORY_H_
