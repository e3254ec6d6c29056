#include "storage/repository.h"

#include <sqlite3.h>

#include <bit>
#include <chrono>
#include <condition_variable>
#include <cmath>
#include <cstring>
#include <iterator>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "core/common/status_macros.h"
#include "core/io/text.h"
#include "core/learn/adapter_codec.h"
#include "core/map/route.h"
#include "storage/sqlite_util.h"

namespace flatvpr::storage {
namespace {

using internal::Execute;
using internal::Statement;
using internal::Transaction;

// Descriptor blobs are the in-memory float32 rows; the format is defined as
// little-endian, which this build requires of the host.
static_assert(std::endian::native == std::endian::little,
              "descriptor blobs are stored as little-endian float32");

// Forward migrations: kMigrations[v - 1] takes a database from version v − 1
// to version v. Append only; never edit a released step.
constexpr const char* kMigrations[] = {
    // v1: sessions, frames, adapters, maps.
    R"sql(
CREATE TABLE sessions (
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL,
  label TEXT NOT NULL,
  descriptor_dim INTEGER NOT NULL CHECK (descriptor_dim > 0),
  num_frames INTEGER NOT NULL CHECK (num_frames > 0),
  length_m REAL NOT NULL,
  duration_s REAL NOT NULL,
  has_odometry INTEGER NOT NULL,
  idempotency_key TEXT UNIQUE,
  content_hash INTEGER NOT NULL,
  created_at_ms INTEGER NOT NULL
);
-- A rowid table, not WITHOUT ROWID: rows carry a 4·D-byte descriptor, and
-- large rows are what WITHOUT ROWID tables handle badly (3-4x slower here).
CREATE TABLE frames (
  session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
  frame_index INTEGER NOT NULL,
  timestamp_s REAL NOT NULL,
  x_m REAL NOT NULL,
  y_m REAL NOT NULL,
  theta_rad REAL NOT NULL,
  odom_x_m REAL,
  odom_y_m REAL,
  odom_theta_rad REAL,
  descriptor BLOB NOT NULL,
  PRIMARY KEY (session_id, frame_index)
);
CREATE TABLE adapters (
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL,
  descriptor_dim INTEGER NOT NULL,
  config_json TEXT NOT NULL,
  metrics_json TEXT NOT NULL,
  weights BLOB NOT NULL,
  created_at_ms INTEGER NOT NULL
);
CREATE TABLE adapter_training_sessions (
  adapter_id INTEGER NOT NULL REFERENCES adapters(id) ON DELETE CASCADE,
  position INTEGER NOT NULL,
  session_id INTEGER NOT NULL,
  PRIMARY KEY (adapter_id, position)
) WITHOUT ROWID;
CREATE TABLE maps (
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL,
  source_session_id INTEGER REFERENCES sessions(id) ON DELETE RESTRICT,
  adapter_id INTEGER NOT NULL REFERENCES adapters(id) ON DELETE RESTRICT,
  params_json TEXT NOT NULL,
  provenance_json TEXT NOT NULL,
  metrics_json TEXT NOT NULL,
  descriptor_dim INTEGER NOT NULL,
  num_anchors INTEGER NOT NULL,
  storage_bytes INTEGER NOT NULL,
  map_file BLOB NOT NULL,
  created_at_ms INTEGER NOT NULL
);
)sql",
    // v2: jobs; indexes for the deletion checks.
    R"sql(
CREATE TABLE jobs (
  id INTEGER PRIMARY KEY,
  kind TEXT NOT NULL,
  state TEXT NOT NULL
    CHECK (state IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
  params_json TEXT NOT NULL,
  progress_json TEXT NOT NULL,
  adapter_id INTEGER,
  map_id INTEGER,
  message TEXT NOT NULL,
  created_at_ms INTEGER NOT NULL,
  updated_at_ms INTEGER NOT NULL
);
CREATE INDEX maps_by_adapter ON maps(adapter_id);
CREATE INDEX maps_by_source_session ON maps(source_session_id);
)sql",
    // v3: map lifecycle. A map row is reserved when its build is submitted
    // (state 'building', no adapter or file yet) and completed ('ready') or
    // failed ('failed', with the reason) by the build job. SQLite cannot
    // relax NOT NULL in place, so the table is rebuilt; stored maps are ready.
    R"sql(
CREATE TABLE maps_v3 (
  id INTEGER PRIMARY KEY,
  name TEXT NOT NULL,
  source_session_id INTEGER REFERENCES sessions(id) ON DELETE RESTRICT,
  adapter_id INTEGER REFERENCES adapters(id) ON DELETE RESTRICT,
  params_json TEXT NOT NULL,
  provenance_json TEXT NOT NULL,
  metrics_json TEXT NOT NULL,
  descriptor_dim INTEGER NOT NULL,
  num_anchors INTEGER NOT NULL,
  storage_bytes INTEGER NOT NULL,
  map_file BLOB,
  created_at_ms INTEGER NOT NULL,
  state TEXT NOT NULL CHECK (state IN ('building', 'ready', 'failed')),
  error TEXT NOT NULL,
  CHECK (state <> 'ready' OR (adapter_id IS NOT NULL AND map_file IS NOT NULL))
);
INSERT INTO maps_v3 (id, name, source_session_id, adapter_id, params_json, provenance_json,
                     metrics_json, descriptor_dim, num_anchors, storage_bytes, map_file,
                     created_at_ms, state, error)
  SELECT id, name, source_session_id, adapter_id, params_json, provenance_json, metrics_json,
         descriptor_dim, num_anchors, storage_bytes, map_file, created_at_ms, 'ready', ''
  FROM maps;
DROP TABLE maps;
ALTER TABLE maps_v3 RENAME TO maps;
CREATE INDEX maps_by_adapter ON maps(adapter_id);
CREATE INDEX maps_by_source_session ON maps(source_session_id);
CREATE INDEX maps_by_state ON maps(state);
)sql",
    // v4: ids are never reused. SQLite hands out max(rowid) + 1 without
    // AUTOINCREMENT, so deleting the newest object gave its id to the next
    // one (and a client holding the old id reached the new object). The four
    // tables are rebuilt with AUTOINCREMENT (foreign keys are off while a
    // migration runs, so dropping the old tables cascades nothing; the
    // references of frames, maps and adapter_training_sessions name the
    // tables, which keep their names). The sequences start above every id
    // still named anywhere, so ids deleted before the migration that a job
    // record or a map still names are not handed out again either. maps
    // gains the figures a listing shows, filled from the stored files in
    // FillMapListingColumns.
    R"sql(
CREATE TABLE sessions_v4 (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  name TEXT NOT NULL,
  label TEXT NOT NULL,
  descriptor_dim INTEGER NOT NULL CHECK (descriptor_dim > 0),
  num_frames INTEGER NOT NULL CHECK (num_frames > 0),
  length_m REAL NOT NULL,
  duration_s REAL NOT NULL,
  has_odometry INTEGER NOT NULL,
  idempotency_key TEXT UNIQUE,
  content_hash INTEGER NOT NULL,
  created_at_ms INTEGER NOT NULL
);
INSERT INTO sessions_v4 (id, name, label, descriptor_dim, num_frames, length_m, duration_s,
                         has_odometry, idempotency_key, content_hash, created_at_ms)
  SELECT id, name, label, descriptor_dim, num_frames, length_m, duration_s, has_odometry,
         idempotency_key, content_hash, created_at_ms
  FROM sessions;
DROP TABLE sessions;
ALTER TABLE sessions_v4 RENAME TO sessions;

CREATE TABLE adapters_v4 (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  name TEXT NOT NULL,
  descriptor_dim INTEGER NOT NULL,
  config_json TEXT NOT NULL,
  metrics_json TEXT NOT NULL,
  weights BLOB NOT NULL,
  created_at_ms INTEGER NOT NULL
);
INSERT INTO adapters_v4 (id, name, descriptor_dim, config_json, metrics_json, weights,
                         created_at_ms)
  SELECT id, name, descriptor_dim, config_json, metrics_json, weights, created_at_ms
  FROM adapters;
DROP TABLE adapters;
ALTER TABLE adapters_v4 RENAME TO adapters;

CREATE TABLE maps_v4 (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  name TEXT NOT NULL,
  source_session_id INTEGER REFERENCES sessions(id) ON DELETE RESTRICT,
  adapter_id INTEGER REFERENCES adapters(id) ON DELETE RESTRICT,
  params_json TEXT NOT NULL,
  provenance_json TEXT NOT NULL,
  metrics_json TEXT NOT NULL,
  descriptor_dim INTEGER NOT NULL,
  num_anchors INTEGER NOT NULL,
  storage_bytes INTEGER NOT NULL,
  map_file BLOB,
  created_at_ms INTEGER NOT NULL,
  state TEXT NOT NULL CHECK (state IN ('building', 'ready', 'failed')),
  error TEXT NOT NULL,
  file_bytes INTEGER NOT NULL DEFAULT 0,
  num_polyline_points INTEGER NOT NULL DEFAULT 0,
  route_length_m REAL NOT NULL DEFAULT 0,
  CHECK (state <> 'ready' OR (adapter_id IS NOT NULL AND map_file IS NOT NULL))
);
INSERT INTO maps_v4 (id, name, source_session_id, adapter_id, params_json, provenance_json,
                     metrics_json, descriptor_dim, num_anchors, storage_bytes, map_file,
                     created_at_ms, state, error, file_bytes)
  SELECT id, name, source_session_id, adapter_id, params_json, provenance_json, metrics_json,
         descriptor_dim, num_anchors, storage_bytes, map_file, created_at_ms, state, error,
         coalesce(length(map_file), 0)
  FROM maps;
DROP TABLE maps;
ALTER TABLE maps_v4 RENAME TO maps;
CREATE INDEX maps_by_adapter ON maps(adapter_id);
CREATE INDEX maps_by_source_session ON maps(source_session_id);
CREATE INDEX maps_by_state ON maps(state);

CREATE TABLE jobs_v4 (
  id INTEGER PRIMARY KEY AUTOINCREMENT,
  kind TEXT NOT NULL,
  state TEXT NOT NULL
    CHECK (state IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
  params_json TEXT NOT NULL,
  progress_json TEXT NOT NULL,
  adapter_id INTEGER,
  map_id INTEGER,
  message TEXT NOT NULL,
  created_at_ms INTEGER NOT NULL,
  updated_at_ms INTEGER NOT NULL
);
INSERT INTO jobs_v4 (id, kind, state, params_json, progress_json, adapter_id, map_id, message,
                     created_at_ms, updated_at_ms)
  SELECT id, kind, state, params_json, progress_json, adapter_id, map_id, message,
         created_at_ms, updated_at_ms
  FROM jobs;
DROP TABLE jobs;
ALTER TABLE jobs_v4 RENAME TO jobs;

DELETE FROM sqlite_sequence WHERE name IN ('sessions', 'adapters', 'maps', 'jobs');
INSERT INTO sqlite_sequence (name, seq) VALUES ('sessions', max(
  (SELECT coalesce(max(id), 0) FROM sessions),
  (SELECT coalesce(max(source_session_id), 0) FROM maps),
  (SELECT coalesce(max(session_id), 0) FROM adapter_training_sessions)));
INSERT INTO sqlite_sequence (name, seq) VALUES ('adapters', max(
  (SELECT coalesce(max(id), 0) FROM adapters),
  (SELECT coalesce(max(adapter_id), 0) FROM maps),
  (SELECT coalesce(max(adapter_id), 0) FROM jobs)));
INSERT INTO sqlite_sequence (name, seq) VALUES ('maps', max(
  (SELECT coalesce(max(id), 0) FROM maps),
  (SELECT coalesce(max(map_id), 0) FROM jobs)));
INSERT INTO sqlite_sequence (name, seq) VALUES ('jobs',
  (SELECT coalesce(max(id), 0) FROM jobs));
)sql",
};
static_assert(std::size(kMigrations) == kSchemaVersion);

int64_t NowUnixMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// FNV-1a, 64 bits: a stable fingerprint of a session's content for the
// idempotency check (absl::Hash is not stable across processes).
class Fingerprint {
 public:
  void Add(const void* data, size_t size) {
    const auto* bytes = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < size; ++i) {
      hash_ ^= bytes[i];
      hash_ *= 0x100000001b3ull;
    }
  }
  void Add(std::string_view text) {
    const uint64_t size = text.size();
    Add(&size, sizeof(size));
    Add(text.data(), text.size());
  }
  void Add(double v) { Add(&v, sizeof(v)); }
  int64_t value() const { return std::bit_cast<int64_t>(hash_); }

 private:
  uint64_t hash_ = 0xcbf29ce484222325ull;
};

int64_t SessionFingerprint(const SessionMetadata& meta, const Session& frames) {
  Fingerprint f;
  f.Add(meta.name);
  f.Add(meta.label);
  f.Add(static_cast<double>(meta.descriptor_dim));
  f.Add(static_cast<double>(frames.num_frames()));
  for (const double t : frames.timestamps_s) f.Add(t);
  for (const Pose2& p : frames.poses) {
    f.Add(p.x_m);
    f.Add(p.y_m);
    f.Add(p.theta_rad);
  }
  f.Add(frames.descriptors.data(), frames.descriptors.size() * sizeof(float));
  f.Add(static_cast<double>(frames.odometry.size()));
  for (const Pose2& p : frames.odometry) {
    f.Add(p.x_m);
    f.Add(p.y_m);
    f.Add(p.theta_rad);
  }
  return f.value();
}

bool IsFinite(const Pose2& p) {
  return std::isfinite(p.x_m) && std::isfinite(p.y_m) && std::isfinite(p.theta_rad);
}

// `what` (e.g. "session label") is at most kMaxNameBytes of printable UTF-8
// (core/io/text.h); empty only when `may_be_empty`.
absl::Status ValidateText(absl::string_view what, absl::string_view text, bool may_be_empty) {
  return ValidatePrintableText(what, std::string_view(text.data(), text.size()), kMaxNameBytes,
                               may_be_empty);
}

absl::Status ValidateName(absl::string_view what, const std::string& name) {
  return ValidateText(absl::StrCat(what, " name"), name, /*may_be_empty=*/false);
}

// The longest prefix of valid UTF-8 `text` of at most `max_bytes`, not
// cutting a multi-byte character.
absl::string_view Utf8Prefix(absl::string_view text, size_t max_bytes) {
  if (text.size() <= max_bytes) return text;
  size_t end = max_bytes;
  while (end > 0 && (static_cast<unsigned char>(text[end]) & 0xC0) == 0x80) --end;
  return text.substr(0, end);
}

absl::Status ValidateSession(const SessionMetadata& meta, const Session& frames) {
  FLATVPR_RETURN_IF_ERROR(ValidateName("session", meta.name));
  FLATVPR_RETURN_IF_ERROR(ValidateText("session label", meta.label, /*may_be_empty=*/true));
  if (meta.idempotency_key.has_value()) {
    FLATVPR_RETURN_IF_ERROR(
        ValidateText("session idempotency key", *meta.idempotency_key, /*may_be_empty=*/false));
  }
  if (meta.descriptor_dim <= 0 || meta.descriptor_dim > kMaxDescriptorDim) {
    return absl::InvalidArgumentError(absl::StrCat("session descriptor_dim ", meta.descriptor_dim,
                                                   " is outside [1, ", kMaxDescriptorDim, "]"));
  }
  const size_t n = frames.poses.size();
  if (n == 0) return absl::InvalidArgumentError("session has no frames");
  if (frames.timestamps_s.size() != n || static_cast<size_t>(frames.descriptors.rows()) != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("session has ", n, " poses, ", frames.timestamps_s.size(), " timestamps and ",
                     frames.descriptors.rows(), " descriptors; they must be equal"));
  }
  if (frames.descriptors.cols() != meta.descriptor_dim) {
    return absl::InvalidArgumentError(absl::StrCat("session descriptors have dimension ",
                                                   frames.descriptors.cols(),
                                                   ", the header says ", meta.descriptor_dim));
  }
  if (!frames.odometry.empty() && frames.odometry.size() != n) {
    return absl::InvalidArgumentError(absl::StrCat(
        "session has ", frames.odometry.size(), " odometry entries for ", n, " frames"));
  }
  for (size_t i = 0; i < n; ++i) {
    if (!std::isfinite(frames.timestamps_s[i]) || !IsFinite(frames.poses[i]) ||
        (!frames.odometry.empty() && !IsFinite(frames.odometry[i]))) {
      return absl::InvalidArgumentError(
          absl::StrCat("session frame ", i, ": timestamp, pose or odometry is NaN or infinite"));
    }
    if (!frames.descriptors.row(static_cast<Eigen::Index>(i)).allFinite()) {
      return absl::InvalidArgumentError(
          absl::StrCat("session frame ", i, ": descriptor has a NaN or infinite value"));
    }
    if (i > 0 && !(frames.timestamps_s[i] > frames.timestamps_s[i - 1])) {
      return absl::InvalidArgumentError(absl::StrCat(
          "session frame ", i, ": timestamp ", frames.timestamps_s[i],
          " does not increase strictly (previous ", frames.timestamps_s[i - 1], ")"));
    }
  }
  return absl::OkStatus();
}

absl::Status NotFound(absl::string_view what, int64_t id) {
  return absl::NotFoundError(absl::StrCat(what, " ", id, " not found"));
}

SessionInfo ReadSessionInfo(const Statement& s) {
  SessionInfo info;
  info.id = SessionId{s.ColumnInt64(0)};
  info.name = s.ColumnText(1);
  info.label = s.ColumnText(2);
  info.descriptor_dim = static_cast<int>(s.ColumnInt64(3));
  info.num_frames = s.ColumnInt64(4);
  info.length_m = s.ColumnDouble(5);
  info.duration_s = s.ColumnDouble(6);
  info.has_odometry = s.ColumnInt64(7) != 0;
  if (!s.ColumnIsNull(8)) info.idempotency_key = s.ColumnText(8);
  info.created_at_unix_ms = s.ColumnInt64(9);
  return info;
}
constexpr char kSessionColumns[] =
    "id, name, label, descriptor_dim, num_frames, length_m, duration_s, has_odometry, "
    "idempotency_key, created_at_ms";

// Unknown text cannot occur (a CHECK constraint); it reads as failed.
MapState ParseMapState(const std::string& text) {
  if (text == MapStateName(MapState::kBuilding)) return MapState::kBuilding;
  if (text == MapStateName(MapState::kReady)) return MapState::kReady;
  return MapState::kFailed;
}

MapInfo ReadMapInfo(const Statement& s) {
  MapInfo info;
  info.id = MapId{s.ColumnInt64(0)};
  info.name = s.ColumnText(1);
  if (!s.ColumnIsNull(2)) info.source_session_id = SessionId{s.ColumnInt64(2)};
  if (!s.ColumnIsNull(3)) info.adapter_id = AdapterId{s.ColumnInt64(3)};
  info.params_json = s.ColumnText(4);
  info.provenance_json = s.ColumnText(5);
  info.metrics_json = s.ColumnText(6);
  info.descriptor_dim = static_cast<int>(s.ColumnInt64(7));
  info.num_anchors = s.ColumnInt64(8);
  info.storage_bytes = s.ColumnInt64(9);
  info.file_bytes = s.ColumnInt64(10);
  info.created_at_unix_ms = s.ColumnInt64(11);
  info.state = ParseMapState(s.ColumnText(12));
  info.error = s.ColumnText(13);
  info.num_polyline_points = s.ColumnInt64(14);
  info.route_length_m = s.ColumnDouble(15);
  return info;
}
constexpr char kMapColumns[] =
    "id, name, source_session_id, adapter_id, params_json, provenance_json, metrics_json, "
    "descriptor_dim, num_anchors, storage_bytes, file_bytes, created_at_ms, state, error, "
    "num_polyline_points, route_length_m";

// What a map listing shows of a map's file, stored in its row.
struct MapFileFigures {
  int64_t file_bytes = 0;
  int64_t num_polyline_points = 0;
  double route_length_m = 0.0;
};

MapFileFigures FiguresOf(const map::SparseMap& sparse, size_t file_bytes) {
  return {static_cast<int64_t>(file_bytes), static_cast<int64_t>(sparse.polyline().num_vertices()),
          sparse.end_arc_length_m() - sparse.start_arc_length_m()};
}

// Migration 4's second step: the listed figures of every ready map, from its
// stored file. A file that does not decode keeps zeros (LoadMap reports it).
absl::Status FillMapListingColumns(sqlite3* db, absl::string_view context) {
  FLATVPR_ASSIGN_OR_RETURN(
      Statement select,
      Statement::Prepare(db, "SELECT id, map_file FROM maps WHERE state = 'ready'"));
  FLATVPR_ASSIGN_OR_RETURN(
      Statement update,
      Statement::Prepare(db,
                         "UPDATE maps SET num_polyline_points = ?, route_length_m = ? WHERE id = ?"));
  while (true) {
    FLATVPR_ASSIGN_OR_RETURN(const bool row, select.Step(context));
    if (!row) break;
    absl::StatusOr<map::MapFileContents> contents = map::DecodeMapFile(select.ColumnBlob(1));
    if (!contents.ok()) continue;
    const MapFileFigures figures = FiguresOf(contents->sparse_map, select.ColumnBlob(1).size());
    update.Reset();
    update.BindInt64(1, figures.num_polyline_points);
    update.BindDouble(2, figures.route_length_m);
    update.BindInt64(3, select.ColumnInt64(0));
    FLATVPR_RETURN_IF_ERROR(update.Run(context));
  }
  return absl::OkStatus();
}

absl::StatusOr<JobState> ParseJobState(const std::string& text, int64_t job_id) {
  for (const JobState state : {JobState::kQueued, JobState::kRunning, JobState::kSucceeded,
                               JobState::kFailed, JobState::kCancelled}) {
    if (text == JobStateName(state)) return state;
  }
  return absl::DataLossError(absl::StrCat("job ", job_id, " has an unknown state"));
}

absl::StatusOr<JobRecord> ReadJob(const Statement& s) {
  JobRecord job;
  job.id = JobId{s.ColumnInt64(0)};
  job.kind = s.ColumnText(1);
  FLATVPR_ASSIGN_OR_RETURN(job.state, ParseJobState(s.ColumnText(2), job.id.value));
  job.params_json = s.ColumnText(3);
  job.progress_json = s.ColumnText(4);
  if (!s.ColumnIsNull(5)) job.adapter_id = AdapterId{s.ColumnInt64(5)};
  if (!s.ColumnIsNull(6)) job.map_id = MapId{s.ColumnInt64(6)};
  job.message = s.ColumnText(7);
  job.created_at_unix_ms = s.ColumnInt64(8);
  job.updated_at_unix_ms = s.ColumnInt64(9);
  return job;
}
constexpr char kJobColumns[] =
    "id, kind, state, params_json, progress_json, adapter_id, map_id, message, created_at_ms, "
    "updated_at_ms";

// Whether `SELECT 1 FROM <table> WHERE id = ?` finds a row.
absl::StatusOr<bool> RowExists(sqlite3* db, const char* sql, int64_t id,
                               absl::string_view context) {
  FLATVPR_ASSIGN_OR_RETURN(Statement s, Statement::Prepare(db, sql));
  s.BindInt64(1, id);
  return s.Step(context);
}

// The id of one map referencing the object (`sql` selects map ids), if any.
absl::StatusOr<std::optional<int64_t>> FirstReferencingMap(sqlite3* db, const char* sql,
                                                           int64_t id,
                                                           absl::string_view context) {
  FLATVPR_ASSIGN_OR_RETURN(Statement s, Statement::Prepare(db, sql));
  s.BindInt64(1, id);
  FLATVPR_ASSIGN_OR_RETURN(const bool found, s.Step(context));
  if (!found) return std::nullopt;
  return s.ColumnInt64(0);
}

// " WHERE id > ? ORDER BY id [LIMIT n]" (ascending listings) or
// " WHERE id < ? ORDER BY id DESC [LIMIT n]" (newest first) for `page`,
// with the id bound as parameter 1.
std::string PageClause(const ListPage& page, bool newest_first) {
  std::string clause = newest_first ? " WHERE (? = 0 OR id < ?) ORDER BY id DESC"
                                    : " WHERE id > ? ORDER BY id";
  if (page.limit > 0) absl::StrAppend(&clause, " LIMIT ", page.limit);
  return clause;
}

void BindPage(const ListPage& page, bool newest_first, Statement* s) {
  if (newest_first) {
    s->BindInt64(1, page.before_id);
    s->BindInt64(2, page.before_id);
  } else {
    s->BindInt64(1, page.after_id);
  }
}

absl::StatusOr<SessionInfo> GetSessionInfoOn(sqlite3* db, SessionId id) {
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(
          db, absl::StrCat("SELECT ", kSessionColumns, " FROM sessions WHERE id = ?").c_str()));
  s.BindInt64(1, id.value);
  FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step("reading a session"));
  if (!row) return NotFound("session", id.value);
  return ReadSessionInfo(s);
}

}  // namespace

const char* MapStateName(MapState state) {
  switch (state) {
    case MapState::kBuilding:
      return "building";
    case MapState::kReady:
      return "ready";
    case MapState::kFailed:
      return "failed";
  }
  return "failed";
}

const char* JobStateName(JobState state) {
  switch (state) {
    case JobState::kQueued:
      return "queued";
    case JobState::kRunning:
      return "running";
    case JobState::kSucceeded:
      return "succeeded";
    case JobState::kFailed:
      return "failed";
    case JobState::kCancelled:
      return "cancelled";
  }
  return "unknown";
}

bool IsTerminal(JobState state) {
  return state == JobState::kSucceeded || state == JobState::kFailed ||
         state == JobState::kCancelled;
}

absl::Status RepositoryOptions::Validate() const {
  if (busy_timeout_ms < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("busy_timeout_ms must be >= 0, got ", busy_timeout_ms));
  }
  if (reader_connections < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("reader_connections must be >= 0, got ", reader_connections));
  }
  if (max_sessions < 0 || max_maps < 0) {
    return absl::InvalidArgumentError("max_sessions and max_maps must be >= 0 (0: no limit)");
  }
  if (target_schema_version < 1 || target_schema_version > kSchemaVersion) {
    return absl::InvalidArgumentError(absl::StrCat("target_schema_version must be in [1, ",
                                                   kSchemaVersion, "], got ",
                                                   target_schema_version));
  }
  return absl::OkStatus();
}

// ---------------------------------------------------------------------------
// Opening and migrations

absl::StatusOr<std::unique_ptr<Repository>> Repository::Open(const std::string& path,
                                                             RepositoryOptions options) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  sqlite3* db = nullptr;
  const int rc = sqlite3_open_v2(path.c_str(), &db,
                                 SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX,
                                 nullptr);
  if (rc != SQLITE_OK) {
    const int code = db != nullptr ? sqlite3_extended_errcode(db) : rc;
    sqlite3_close(db);
    return internal::SqliteStatus(code, "opening the database");
  }
  sqlite3_extended_result_codes(db, 1);
  // A file that cannot be opened for writing (a read-only volume or file)
  // is opened read-only by SQLite. Such a database serves reads; every
  // write fails with SQLITE_READONLY (FailedPrecondition). A WAL database on
  // a read-only volume cannot be read that way when its -shm index is
  // absent (it cannot be created): reopen it immutable, i.e. without locks
  // or the WAL index, which is sound as long as nothing writes the volume.
  const bool read_only = sqlite3_db_readonly(db, "main") == 1;
  bool immutable = false;
  if (read_only) {
    const int probe = sqlite3_exec(db, "SELECT count(*) FROM sqlite_schema", nullptr, nullptr,
                                   nullptr);
    if ((sqlite3_extended_errcode(db) & 0xFF) == SQLITE_CANTOPEN && probe != SQLITE_OK) {
      sqlite3_close(db);
      db = nullptr;
      // Immutable ignores the WAL: refuse when one was left behind (a crash
      // without its -shm) rather than serve what it overrides.
      sqlite3_vfs* vfs = sqlite3_vfs_find(nullptr);
      int wal_exists = 0;
      if (vfs == nullptr || vfs->xAccess(vfs, (path + "-wal").c_str(), SQLITE_ACCESS_EXISTS,
                                         &wal_exists) != SQLITE_OK ||
          wal_exists != 0) {
        return absl::FailedPreconditionError(
            "opening the database: it is read-only and has a write-ahead log without its index; "
            "make it writable once so that the log is applied");
      }
      // A URI path: '%', '?' and '#' are escaped, the rest is literal.
      std::string uri = "file:";
      for (const char c : path) {
        if (c == '%' || c == '?' || c == '#') {
          absl::StrAppend(&uri, "%", absl::Hex(static_cast<unsigned char>(c), absl::kZeroPad2));
        } else {
          uri.push_back(c);
        }
      }
      uri += "?immutable=1";
      const int reopened = sqlite3_open_v2(
          uri.c_str(), &db, SQLITE_OPEN_READONLY | SQLITE_OPEN_URI | SQLITE_OPEN_NOMUTEX, nullptr);
      if (reopened != SQLITE_OK) {
        const int code = db != nullptr ? sqlite3_extended_errcode(db) : reopened;
        sqlite3_close(db);
        return internal::SqliteStatus(code, "opening the read-only database");
      }
      sqlite3_extended_result_codes(db, 1);
      immutable = true;
    }
  }
  // The Repository owns `db` from here on: every error path closes it.
  std::unique_ptr<Repository> repository(new Repository(db, std::move(options)));
  sqlite3_busy_timeout(db, repository->options_.busy_timeout_ms);
  std::lock_guard<std::mutex> lock(repository->mu_);
  FLATVPR_RETURN_IF_ERROR(Execute(db, "PRAGMA foreign_keys = ON", "opening the database"));
  // WAL: readers in other processes are not blocked by the writer. An
  // in-memory database answers "memory", which is fine. A read-only
  // database keeps the journal mode it has (changing it is a write).
  if (!read_only) {
    FLATVPR_RETURN_IF_ERROR(Execute(db, "PRAGMA journal_mode = WAL", "opening the database"));
  }
  FLATVPR_RETURN_IF_ERROR(repository->Migrate(repository->options_.target_schema_version));
  // An in-memory database exists in this connection only, and an immutable
  // one is read without locks: their reads share the writer's connection.
  if (path != ":memory:" && !path.empty() && !immutable) {
    FLATVPR_RETURN_IF_ERROR(repository->OpenReaders(path));
  }
  return repository;
}

absl::Status Repository::OpenReaders(const std::string& path) {
  for (int i = 0; i < options_.reader_connections; ++i) {
    sqlite3* reader = nullptr;
    const int rc = sqlite3_open_v2(path.c_str(), &reader,
                                   SQLITE_OPEN_READONLY | SQLITE_OPEN_NOMUTEX, nullptr);
    if (rc != SQLITE_OK) {
      const int code = reader != nullptr ? sqlite3_extended_errcode(reader) : rc;
      sqlite3_close(reader);
      return internal::SqliteStatus(code, "opening a read connection");
    }
    sqlite3_extended_result_codes(reader, 1);
    sqlite3_busy_timeout(reader, options_.busy_timeout_ms);
    readers_.push_back(reader);
    FLATVPR_RETURN_IF_ERROR(Execute(reader, "PRAGMA query_only = ON", "opening a read connection"));
  }
  std::lock_guard<std::mutex> lock(readers_mu_);
  idle_readers_ = readers_;
  return absl::OkStatus();
}

Repository::Repository(sqlite3* db, RepositoryOptions options)
    : db_(db), options_(std::move(options)) {}

Repository::~Repository() {
  // Every ReadConnection has ended: they live inside calls on this object.
  for (sqlite3* reader : readers_) sqlite3_close(reader);
  std::lock_guard<std::mutex> lock(mu_);
  sqlite3_close(db_);
}

Repository::ReadConnection::ReadConnection(Repository* repository) : repository_(repository) {
  if (repository->readers_.empty()) {
    writer_lock_ = std::unique_lock<std::mutex>(repository->mu_);
    db_ = repository->db_;
    return;
  }
  std::unique_lock<std::mutex> lock(repository->readers_mu_);
  repository->reader_returned_.wait(lock, [&] { return !repository->idle_readers_.empty(); });
  db_ = repository->idle_readers_.back();
  repository->idle_readers_.pop_back();
}

Repository::ReadConnection::~ReadConnection() {
  if (writer_lock_.owns_lock()) return;  // unlocked by its destructor
  {
    std::lock_guard<std::mutex> lock(repository_->readers_mu_);
    repository_->idle_readers_.push_back(db_);
  }
  repository_->reader_returned_.notify_one();
}

namespace {
absl::StatusOr<int> ReadUserVersion(sqlite3* db) {
  FLATVPR_ASSIGN_OR_RETURN(Statement s, Statement::Prepare(db, "PRAGMA user_version"));
  FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step("reading the schema version"));
  if (!row) return absl::InternalError("reading the schema version: no result");
  return static_cast<int>(s.ColumnInt64(0));
}
}  // namespace

absl::Status Repository::Migrate(int target_version) {
  FLATVPR_ASSIGN_OR_RETURN(const int current, ReadUserVersion(db_));
  if (current > kSchemaVersion) {
    return absl::FailedPreconditionError(absl::StrCat(
        "database schema version ", current, " is newer than this program supports (",
        kSchemaVersion, "); it was written by a newer flatvpr-server"));
  }
  if (current > target_version) {
    return absl::FailedPreconditionError(absl::StrCat("database schema version ", current,
                                                      " is newer than the requested version ",
                                                      target_version));
  }
  if (current < target_version && sqlite3_db_readonly(db_, "main") == 1) {
    return absl::FailedPreconditionError(absl::StrCat(
        "the database is read-only and its schema version ", current,
        " needs migrating to version ", target_version, "; make it writable once"));
  }
  if (current == target_version) return absl::OkStatus();
  // Table rebuilds drop a table other tables reference: with foreign keys
  // on, that would delete (cascade) or refuse. They are off while the steps
  // run (the pragma is a no-op inside a transaction, hence here) and every
  // step checks the references before it commits.
  FLATVPR_RETURN_IF_ERROR(Execute(db_, "PRAGMA foreign_keys = OFF", "migrating the schema"));
  const absl::Status migrated = [&]() -> absl::Status {
    for (int version = current + 1; version <= target_version; ++version) {
      const std::string context = absl::StrCat("migrating the schema to version ", version);
      Transaction txn(db_);
      FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, context));
      // Another process may have migrated while we waited for the lock.
      FLATVPR_ASSIGN_OR_RETURN(const int now, ReadUserVersion(db_));
      if (now >= version) continue;
      FLATVPR_RETURN_IF_ERROR(Execute(db_, kMigrations[version - 1], context));
      if (version == 4) FLATVPR_RETURN_IF_ERROR(FillMapListingColumns(db_, context));
      {
        FLATVPR_ASSIGN_OR_RETURN(Statement check, Statement::Prepare(db_, "PRAGMA foreign_key_check"));
        FLATVPR_ASSIGN_OR_RETURN(const bool violation, check.Step(context));
        if (violation) {
          return absl::DataLossError(absl::StrCat(context, ": table ", check.ColumnText(0),
                                                  " has a row whose reference is broken"));
        }
      }
      FLATVPR_RETURN_IF_ERROR(
          Execute(db_, absl::StrCat("PRAGMA user_version = ", version).c_str(), context));
      FLATVPR_RETURN_IF_ERROR(txn.Commit(context));
    }
    return absl::OkStatus();
  }();
  const absl::Status restored =
      Execute(db_, "PRAGMA foreign_keys = ON", "migrating the schema");
  return migrated.ok() ? restored : migrated;
}

absl::StatusOr<int> Repository::SchemaVersion() {
  const ReadConnection read(this);
  return ReadUserVersion(read.db());
}

// ---------------------------------------------------------------------------
// Sessions

absl::StatusOr<SessionId> Repository::CreateSession(const SessionMetadata& meta,
                                                    const Session& frames, bool* deduplicated) {
  if (deduplicated != nullptr) *deduplicated = false;
  FLATVPR_RETURN_IF_ERROR(ValidateSession(meta, frames));
  const int64_t fingerprint = SessionFingerprint(meta, frames);
  const std::vector<double> arc_length_m = map::ArcLengths(frames.poses);
  const int n = frames.num_frames();
  constexpr char kContext[] = "storing the session";

  std::lock_guard<std::mutex> lock(mu_);
  Transaction txn(db_);
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, kContext));
  if (meta.idempotency_key.has_value()) {
    FLATVPR_ASSIGN_OR_RETURN(
        Statement s,
        Statement::Prepare(db_, "SELECT id, content_hash FROM sessions WHERE idempotency_key = ?"));
    s.BindText(1, *meta.idempotency_key);
    FLATVPR_ASSIGN_OR_RETURN(const bool found, s.Step(kContext));
    if (found) {
      const int64_t existing = s.ColumnInt64(0);
      if (s.ColumnInt64(1) != fingerprint) {
        return absl::AlreadyExistsError(absl::StrCat("idempotency key \"", *meta.idempotency_key,
                                                     "\" was used for session ", existing,
                                                     " with different content"));
      }
      if (deduplicated != nullptr) *deduplicated = true;
      return SessionId{existing};
    }
  }
  FLATVPR_RETURN_IF_ERROR(CheckRoomLocked("sessions", options_.max_sessions, "max_sessions"));

  FLATVPR_ASSIGN_OR_RETURN(
      Statement insert_session,
      Statement::Prepare(db_,
                         "INSERT INTO sessions (name, label, descriptor_dim, num_frames, length_m, "
                         "duration_s, has_odometry, idempotency_key, content_hash, created_at_ms) "
                         "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"));
  insert_session.BindText(1, meta.name);
  insert_session.BindText(2, meta.label);
  insert_session.BindInt64(3, meta.descriptor_dim);
  insert_session.BindInt64(4, n);
  insert_session.BindDouble(5, arc_length_m.back());
  insert_session.BindDouble(6, frames.timestamps_s.back() - frames.timestamps_s.front());
  insert_session.BindInt64(7, frames.odometry.empty() ? 0 : 1);
  if (meta.idempotency_key.has_value()) {
    insert_session.BindText(8, *meta.idempotency_key);
  } else {
    insert_session.BindNull(8);
  }
  insert_session.BindInt64(9, fingerprint);
  insert_session.BindInt64(10, NowUnixMs());
  FLATVPR_RETURN_IF_ERROR(insert_session.Run(kContext));
  const int64_t session_id = sqlite3_last_insert_rowid(db_);

  FLATVPR_ASSIGN_OR_RETURN(
      Statement insert_frame,
      Statement::Prepare(db_,
                         "INSERT INTO frames (session_id, frame_index, timestamp_s, x_m, y_m, "
                         "theta_rad, odom_x_m, odom_y_m, odom_theta_rad, descriptor) "
                         "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"));
  const size_t row_bytes = static_cast<size_t>(meta.descriptor_dim) * sizeof(float);
  for (int i = 0; i < n; ++i) {
    insert_frame.Reset();
    insert_frame.BindInt64(1, session_id);
    insert_frame.BindInt64(2, i);
    insert_frame.BindDouble(3, frames.timestamps_s[i]);
    insert_frame.BindDouble(4, frames.poses[i].x_m);
    insert_frame.BindDouble(5, frames.poses[i].y_m);
    insert_frame.BindDouble(6, frames.poses[i].theta_rad);
    if (frames.odometry.empty()) {
      insert_frame.BindNull(7);
      insert_frame.BindNull(8);
      insert_frame.BindNull(9);
    } else {
      insert_frame.BindDouble(7, frames.odometry[i].x_m);
      insert_frame.BindDouble(8, frames.odometry[i].y_m);
      insert_frame.BindDouble(9, frames.odometry[i].theta_rad);
    }
    insert_frame.BindBlob(10, frames.descriptors.row(i).data(), row_bytes);
    FLATVPR_RETURN_IF_ERROR(insert_frame.Run(kContext));
    if (options_.after_frame_written_for_testing) {
      FLATVPR_RETURN_IF_ERROR(options_.after_frame_written_for_testing(i));
    }
  }
  FLATVPR_RETURN_IF_ERROR(txn.Commit(kContext));
  return SessionId{session_id};
}

absl::StatusOr<std::vector<SessionInfo>> Repository::ListSessions(const ListPage& page) {
  const ReadConnection read(this);
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(read.db(),
                         absl::StrCat("SELECT ", kSessionColumns, " FROM sessions",
                                      PageClause(page, /*newest_first=*/false))
                             .c_str()));
  BindPage(page, /*newest_first=*/false, &s);
  std::vector<SessionInfo> out;
  while (true) {
    FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step("listing sessions"));
    if (!row) break;
    out.push_back(ReadSessionInfo(s));
  }
  return out;
}

absl::StatusOr<SessionInfo> Repository::GetSessionInfoLocked(SessionId id) {
  return GetSessionInfoOn(db_, id);
}

absl::StatusOr<SessionInfo> Repository::GetSessionInfo(SessionId id) {
  const ReadConnection read(this);
  return GetSessionInfoOn(read.db(), id);
}

absl::StatusOr<Session> Repository::LoadSession(SessionId id) {
  return LoadSessionFrames(id, /*with_descriptors=*/true);
}

absl::StatusOr<Session> Repository::LoadSessionPoses(SessionId id) {
  return LoadSessionFrames(id, /*with_descriptors=*/false);
}

absl::StatusOr<Session> Repository::LoadSessionFrames(SessionId id, bool with_descriptors) {
  const std::string context = absl::StrCat("loading session ", id.value);
  const ReadConnection read(this);
  Transaction txn(read.db());
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kRead, context));
  FLATVPR_ASSIGN_OR_RETURN(const SessionInfo info, GetSessionInfoOn(read.db(), id));
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(read.db(),
                         with_descriptors
                             ? "SELECT frame_index, timestamp_s, x_m, y_m, theta_rad, odom_x_m, "
                               "odom_y_m, odom_theta_rad, descriptor FROM frames "
                               "WHERE session_id = ? ORDER BY frame_index"
                             : "SELECT frame_index, timestamp_s, x_m, y_m, theta_rad, odom_x_m, "
                               "odom_y_m, odom_theta_rad FROM frames "
                               "WHERE session_id = ? ORDER BY frame_index"));
  s.BindInt64(1, id.value);
  Session session;
  session.name = info.name;
  const int64_t n = info.num_frames;
  session.timestamps_s.reserve(n);
  session.poses.reserve(n);
  if (info.has_odometry) session.odometry.reserve(n);
  if (with_descriptors) session.descriptors.resize(n, info.descriptor_dim);
  const size_t row_bytes = static_cast<size_t>(info.descriptor_dim) * sizeof(float);
  int64_t i = 0;
  while (true) {
    FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step(context));
    if (!row) break;
    if (i >= n || s.ColumnInt64(0) != i) {
      return absl::DataLossError(absl::StrCat("session ", id.value, " is damaged: frame ", i,
                                              " is missing or out of place"));
    }
    session.timestamps_s.push_back(s.ColumnDouble(1));
    session.poses.push_back({s.ColumnDouble(2), s.ColumnDouble(3), s.ColumnDouble(4)});
    if (info.has_odometry) {
      session.odometry.push_back({s.ColumnDouble(5), s.ColumnDouble(6), s.ColumnDouble(7)});
    }
    if (!with_descriptors) {
      ++i;
      continue;
    }
    const std::string_view blob = s.ColumnBlob(8);
    if (blob.size() != row_bytes) {
      return absl::DataLossError(absl::StrCat("session ", id.value, " is damaged: frame ", i,
                                              " descriptor has ", blob.size(), " bytes, expected ",
                                              row_bytes));
    }
    std::memcpy(session.descriptors.row(i).data(), blob.data(), row_bytes);
    ++i;
  }
  if (i != n) {
    return absl::DataLossError(absl::StrCat("session ", id.value, " is damaged: ", i,
                                            " frames stored, ", n, " expected"));
  }
  return session;
}

absl::Status Repository::DeleteSession(SessionId id) {
  const std::string context = absl::StrCat("deleting session ", id.value);
  std::lock_guard<std::mutex> lock(mu_);
  Transaction txn(db_);
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, context));
  FLATVPR_ASSIGN_OR_RETURN(const bool exists,
                           RowExists(db_, "SELECT 1 FROM sessions WHERE id = ?", id.value, context));
  if (!exists) return NotFound("session", id.value);
  FLATVPR_ASSIGN_OR_RETURN(
      const std::optional<int64_t> map_id,
      FirstReferencingMap(db_, "SELECT id FROM maps WHERE source_session_id = ? ORDER BY id",
                          id.value, context));
  if (map_id.has_value()) {
    return absl::FailedPreconditionError(absl::StrCat("session ", id.value,
                                                      " cannot be deleted: map ", *map_id,
                                                      " was built from it"));
  }
  FLATVPR_ASSIGN_OR_RETURN(Statement s,
                           Statement::Prepare(db_, "DELETE FROM sessions WHERE id = ?"));
  s.BindInt64(1, id.value);
  FLATVPR_RETURN_IF_ERROR(s.Run(context));
  return txn.Commit(context);
}

// ---------------------------------------------------------------------------
// Adapters

absl::StatusOr<AdapterId> Repository::InsertAdapterLocked(const AdapterMetadata& meta,
                                                          std::string_view adapter_bytes) {
  constexpr char kContext[] = "storing the adapter";
  FLATVPR_RETURN_IF_ERROR(ValidateName("adapter", meta.name));
  absl::StatusOr<learn::DecodedAdapter> decoded = learn::DecodeAdapter(adapter_bytes);
  if (!decoded.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("adapter bytes are invalid: ", decoded.status().message()));
  }
  for (const SessionId session : meta.training_session_ids) {
    FLATVPR_ASSIGN_OR_RETURN(
        const bool exists,
        RowExists(db_, "SELECT 1 FROM sessions WHERE id = ?", session.value, kContext));
    if (!exists) return NotFound("training session", session.value);
  }
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(db_,
                         "INSERT INTO adapters (name, descriptor_dim, config_json, metrics_json, "
                         "weights, created_at_ms) VALUES (?, ?, ?, ?, ?, ?)"));
  s.BindText(1, meta.name);
  s.BindInt64(2, decoded->adapter.descriptor_dim());
  s.BindText(3, meta.config_json);
  s.BindText(4, meta.metrics_json);
  s.BindBlob(5, adapter_bytes.data(), adapter_bytes.size());
  s.BindInt64(6, NowUnixMs());
  FLATVPR_RETURN_IF_ERROR(s.Run(kContext));
  const int64_t adapter_id = sqlite3_last_insert_rowid(db_);
  FLATVPR_ASSIGN_OR_RETURN(
      Statement link,
      Statement::Prepare(db_,
                         "INSERT INTO adapter_training_sessions (adapter_id, position, session_id) "
                         "VALUES (?, ?, ?)"));
  for (size_t k = 0; k < meta.training_session_ids.size(); ++k) {
    link.Reset();
    link.BindInt64(1, adapter_id);
    link.BindInt64(2, static_cast<int64_t>(k));
    link.BindInt64(3, meta.training_session_ids[k].value);
    FLATVPR_RETURN_IF_ERROR(link.Run(kContext));
  }
  return AdapterId{adapter_id};
}

absl::StatusOr<AdapterId> Repository::CreateAdapter(const AdapterMetadata& meta,
                                                    std::string_view adapter_bytes) {
  std::lock_guard<std::mutex> lock(mu_);
  Transaction txn(db_);
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, "storing the adapter"));
  FLATVPR_ASSIGN_OR_RETURN(const AdapterId id, InsertAdapterLocked(meta, adapter_bytes));
  FLATVPR_RETURN_IF_ERROR(txn.Commit("storing the adapter"));
  return id;
}

namespace {
constexpr char kAdapterColumns[] =
    "id, name, descriptor_dim, config_json, metrics_json, length(weights), created_at_ms, "
    "(SELECT count(*) FROM maps WHERE maps.adapter_id = adapters.id)";

AdapterInfo ReadAdapterInfo(const Statement& s) {
  AdapterInfo info;
  info.id = AdapterId{s.ColumnInt64(0)};
  info.name = s.ColumnText(1);
  info.descriptor_dim = static_cast<int>(s.ColumnInt64(2));
  info.config_json = s.ColumnText(3);
  info.metrics_json = s.ColumnText(4);
  info.weights_bytes = s.ColumnInt64(5);
  info.created_at_unix_ms = s.ColumnInt64(6);
  info.num_maps = s.ColumnInt64(7);
  return info;
}

absl::Status ReadTrainingSessions(sqlite3* db, AdapterInfo* info) {
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s, Statement::Prepare(db,
                                      "SELECT session_id FROM adapter_training_sessions WHERE "
                                      "adapter_id = ? ORDER BY position"));
  s.BindInt64(1, info->id.value);
  while (true) {
    FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step("reading an adapter"));
    if (!row) break;
    info->training_session_ids.push_back(SessionId{s.ColumnInt64(0)});
  }
  return absl::OkStatus();
}


absl::StatusOr<AdapterInfo> GetAdapterOn(sqlite3* db, AdapterId id) {
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(
          db, absl::StrCat("SELECT ", kAdapterColumns, " FROM adapters WHERE id = ?").c_str()));
  s.BindInt64(1, id.value);
  FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step("reading an adapter"));
  if (!row) return NotFound("adapter", id.value);
  AdapterInfo info = ReadAdapterInfo(s);
  FLATVPR_RETURN_IF_ERROR(ReadTrainingSessions(db, &info));
  return info;
}
}  // namespace

absl::StatusOr<AdapterInfo> Repository::GetAdapterLocked(AdapterId id) {
  return GetAdapterOn(db_, id);
}

absl::StatusOr<AdapterInfo> Repository::GetAdapter(AdapterId id) {
  const ReadConnection read(this);
  return GetAdapterOn(read.db(), id);
}

absl::StatusOr<std::vector<AdapterInfo>> Repository::ListAdapters(const ListPage& page) {
  const ReadConnection read(this);
  Transaction txn(read.db());
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kRead, "listing adapters"));
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(read.db(), absl::StrCat("SELECT ", kAdapterColumns, " FROM adapters",
                                                 PageClause(page, /*newest_first=*/false))
                                        .c_str()));
  BindPage(page, /*newest_first=*/false, &s);
  std::vector<AdapterInfo> out;
  while (true) {
    FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step("listing adapters"));
    if (!row) break;
    out.push_back(ReadAdapterInfo(s));
  }
  for (AdapterInfo& info : out) FLATVPR_RETURN_IF_ERROR(ReadTrainingSessions(read.db(), &info));
  return out;
}

absl::StatusOr<std::string> Repository::LoadAdapterBytes(AdapterId id) {
  const ReadConnection read(this);
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s, Statement::Prepare(read.db(), "SELECT weights FROM adapters WHERE id = ?"));
  s.BindInt64(1, id.value);
  FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step("loading an adapter"));
  if (!row) return NotFound("adapter", id.value);
  return std::string(s.ColumnBlob(0));
}

absl::Status Repository::DeleteAdapter(AdapterId id) {
  const std::string context = absl::StrCat("deleting adapter ", id.value);
  std::lock_guard<std::mutex> lock(mu_);
  Transaction txn(db_);
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, context));
  FLATVPR_ASSIGN_OR_RETURN(const bool exists,
                           RowExists(db_, "SELECT 1 FROM adapters WHERE id = ?", id.value, context));
  if (!exists) return NotFound("adapter", id.value);
  FLATVPR_ASSIGN_OR_RETURN(
      const std::optional<int64_t> map_id,
      FirstReferencingMap(db_, "SELECT id FROM maps WHERE adapter_id = ? ORDER BY id", id.value,
                          context));
  if (map_id.has_value()) {
    return absl::FailedPreconditionError(absl::StrCat("adapter ", id.value,
                                                      " cannot be deleted: map ", *map_id,
                                                      " uses it"));
  }
  FLATVPR_ASSIGN_OR_RETURN(Statement s,
                           Statement::Prepare(db_, "DELETE FROM adapters WHERE id = ?"));
  s.BindInt64(1, id.value);
  FLATVPR_RETURN_IF_ERROR(s.Run(context));
  return txn.Commit(context);
}

// ---------------------------------------------------------------------------
// Maps

absl::Status Repository::CheckMapReferencesLocked(const std::string& name, int dim,
                                                  std::optional<SessionId> source_session_id,
                                                  std::optional<AdapterId> adapter_id) {
  FLATVPR_RETURN_IF_ERROR(ValidateName("map", name));
  if (dim < 1 || dim > kMaxDescriptorDim) {
    return absl::InvalidArgumentError(absl::StrCat("map descriptor_dim ", dim, " is outside [1, ",
                                                   kMaxDescriptorDim, "]"));
  }
  if (adapter_id.has_value()) {
    FLATVPR_ASSIGN_OR_RETURN(const AdapterInfo adapter, GetAdapterLocked(*adapter_id));
    if (adapter.descriptor_dim != dim) {
      return absl::InvalidArgumentError(absl::StrCat("map descriptor_dim ", dim,
                                                     " differs from adapter ", adapter_id->value,
                                                     "'s ", adapter.descriptor_dim));
    }
  }
  if (source_session_id.has_value()) {
    FLATVPR_ASSIGN_OR_RETURN(const SessionInfo session, GetSessionInfoLocked(*source_session_id));
    if (session.descriptor_dim != dim) {
      return absl::InvalidArgumentError(
          absl::StrCat("map descriptor_dim ", dim, " differs from session ",
                       source_session_id->value, "'s ", session.descriptor_dim));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<MapId> Repository::InsertMapLocked(const MapMetadata& meta,
                                                  const map::MapFileContents& contents) {
  constexpr char kContext[] = "storing the map";
  const int dim = contents.sparse_map.descriptor_dim();
  FLATVPR_RETURN_IF_ERROR(
      CheckMapReferencesLocked(meta.name, dim, meta.source_session_id, meta.adapter_id));
  FLATVPR_RETURN_IF_ERROR(CheckRoomLocked("maps", options_.max_maps, "max_maps"));
  // Stored without the adapter: it is referenced by id.
  const std::string file = map::EncodeMapFile(
      map::MapFileContents{"", contents.sparse_map, contents.build_parameters_json,
                           contents.provenance_json, contents.anchor_storage, contents.metric,
                           contents.coded});
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(db_,
                         "INSERT INTO maps (name, source_session_id, adapter_id, params_json, "
                         "provenance_json, metrics_json, descriptor_dim, num_anchors, "
                         "storage_bytes, map_file, created_at_ms, state, error, file_bytes, "
                         "num_polyline_points, route_length_m) "
                         "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 'ready', '', ?, ?, ?)"));
  const MapFileFigures figures = FiguresOf(contents.sparse_map, file.size());
  s.BindText(1, meta.name);
  s.BindOptionalInt64(2, meta.source_session_id.has_value()
                             ? std::optional<int64_t>(meta.source_session_id->value)
                             : std::nullopt);
  s.BindInt64(3, meta.adapter_id.value);
  s.BindText(4, contents.build_parameters_json);
  s.BindText(5, contents.provenance_json);
  s.BindText(6, meta.metrics_json);
  s.BindInt64(7, dim);
  s.BindInt64(8, contents.sparse_map.num_anchors());
  s.BindInt64(9, map::MapStorageBytes(contents));
  s.BindBlob(10, file.data(), file.size());
  s.BindInt64(11, NowUnixMs());
  s.BindInt64(12, figures.file_bytes);
  s.BindInt64(13, figures.num_polyline_points);
  s.BindDouble(14, figures.route_length_m);
  FLATVPR_RETURN_IF_ERROR(s.Run(kContext));
  return MapId{sqlite3_last_insert_rowid(db_)};
}

absl::StatusOr<MapId> Repository::CreateMap(const MapMetadata& meta,
                                            const map::MapFileContents& contents) {
  std::lock_guard<std::mutex> lock(mu_);
  Transaction txn(db_);
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, "storing the map"));
  FLATVPR_ASSIGN_OR_RETURN(const MapId id, InsertMapLocked(meta, contents));
  FLATVPR_RETURN_IF_ERROR(txn.Commit("storing the map"));
  return id;
}

absl::StatusOr<MapId> Repository::InsertReservationLocked(const MapReservation& reservation) {
  constexpr char kContext[] = "reserving the map";
  FLATVPR_RETURN_IF_ERROR(CheckMapReferencesLocked(reservation.name, reservation.descriptor_dim,
                                                   reservation.source_session_id,
                                                   reservation.adapter_id));
  FLATVPR_RETURN_IF_ERROR(CheckRoomLocked("maps", options_.max_maps, "max_maps"));
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(db_,
                         "INSERT INTO maps (name, source_session_id, adapter_id, params_json, "
                         "provenance_json, metrics_json, descriptor_dim, num_anchors, "
                         "storage_bytes, map_file, created_at_ms, state, error) "
                         "VALUES (?, ?, ?, ?, ?, '{}', ?, 0, 0, NULL, ?, 'building', '')"));
  s.BindText(1, reservation.name);
  s.BindOptionalInt64(2, reservation.source_session_id.has_value()
                             ? std::optional<int64_t>(reservation.source_session_id->value)
                             : std::nullopt);
  s.BindOptionalInt64(3, reservation.adapter_id.has_value()
                             ? std::optional<int64_t>(reservation.adapter_id->value)
                             : std::nullopt);
  s.BindText(4, reservation.params_json);
  s.BindText(5, reservation.provenance_json);
  s.BindInt64(6, reservation.descriptor_dim);
  s.BindInt64(7, NowUnixMs());
  FLATVPR_RETURN_IF_ERROR(s.Run(kContext));
  return MapId{sqlite3_last_insert_rowid(db_)};
}

absl::StatusOr<MapId> Repository::ReserveMap(const MapReservation& reservation) {
  constexpr char kContext[] = "reserving the map";
  std::lock_guard<std::mutex> lock(mu_);
  Transaction txn(db_);
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, kContext));
  FLATVPR_ASSIGN_OR_RETURN(const MapId id, InsertReservationLocked(reservation));
  FLATVPR_RETURN_IF_ERROR(txn.Commit(kContext));
  return id;
}

absl::StatusOr<Repository::ReservedBuild> Repository::ReserveMapBuild(
    const MapReservation& reservation, std::string_view job_kind, std::string_view params_json) {
  constexpr char kContext[] = "reserving the map build";
  if (job_kind.empty()) return absl::InvalidArgumentError("job kind is empty");
  std::lock_guard<std::mutex> lock(mu_);
  Transaction txn(db_);
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, kContext));
  ReservedBuild reserved;
  FLATVPR_ASSIGN_OR_RETURN(reserved.map_id, InsertReservationLocked(reservation));
  FLATVPR_ASSIGN_OR_RETURN(reserved.job_id, InsertJobLocked(job_kind, params_json, reserved.map_id));
  FLATVPR_RETURN_IF_ERROR(txn.Commit(kContext));
  return reserved;
}

absl::Status Repository::CheckRoomLocked(const char* table, int64_t max, const char* option) {
  if (max <= 0) return absl::OkStatus();
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s, Statement::Prepare(db_, absl::StrCat("SELECT count(*) FROM ", table).c_str()));
  FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step("counting stored objects"));
  const int64_t count = row ? s.ColumnInt64(0) : 0;
  if (count >= max) {
    return absl::ResourceExhaustedError(absl::StrCat("the server holds ", count, " ", table,
                                                     ", its limit (", option, "); delete one first"));
  }
  return absl::OkStatus();
}

absl::StatusOr<MapInfo> Repository::GetBuildingMapLocked(MapId id) {
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(db_,
                         absl::StrCat("SELECT ", kMapColumns, " FROM maps WHERE id = ?").c_str()));
  s.BindInt64(1, id.value);
  FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step("reading a map"));
  if (!row) return NotFound("map", id.value);
  MapInfo info = ReadMapInfo(s);
  if (info.state != MapState::kBuilding) {
    return absl::FailedPreconditionError(
        absl::StrCat("map ", id.value, " is ", MapStateName(info.state), ", not building"));
  }
  return info;
}

absl::Status Repository::CompleteMap(MapId id, AdapterId adapter_id, std::string_view metrics_json,
                                     const map::MapFileContents& contents) {
  const std::string context = absl::StrCat("completing map ", id.value);
  std::lock_guard<std::mutex> lock(mu_);
  Transaction txn(db_);
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, context));
  FLATVPR_ASSIGN_OR_RETURN(const MapInfo info, GetBuildingMapLocked(id));
  const int dim = contents.sparse_map.descriptor_dim();
  if (dim != info.descriptor_dim) {
    return absl::InvalidArgumentError(absl::StrCat("map ", id.value, " was reserved for descriptor_dim ",
                                                   info.descriptor_dim, ", the built map has ", dim));
  }
  FLATVPR_RETURN_IF_ERROR(
      CheckMapReferencesLocked(info.name, dim, info.source_session_id, adapter_id));
  // Stored without the adapter: it is referenced by id.
  const std::string file = map::EncodeMapFile(
      map::MapFileContents{"", contents.sparse_map, contents.build_parameters_json,
                           contents.provenance_json, contents.anchor_storage, contents.metric,
                           contents.coded});
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(db_,
                         "UPDATE maps SET adapter_id = ?, params_json = ?, provenance_json = ?, "
                         "metrics_json = ?, num_anchors = ?, storage_bytes = ?, map_file = ?, "
                         "state = 'ready', error = '', file_bytes = ?, num_polyline_points = ?, "
                         "route_length_m = ? WHERE id = ?"));
  const MapFileFigures figures = FiguresOf(contents.sparse_map, file.size());
  s.BindInt64(1, adapter_id.value);
  s.BindText(2, contents.build_parameters_json);
  s.BindText(3, contents.provenance_json);
  s.BindText(4, metrics_json);
  s.BindInt64(5, contents.sparse_map.num_anchors());
  s.BindInt64(6, map::MapStorageBytes(contents));
  s.BindBlob(7, file.data(), file.size());
  s.BindInt64(8, figures.file_bytes);
  s.BindInt64(9, figures.num_polyline_points);
  s.BindDouble(10, figures.route_length_m);
  s.BindInt64(11, id.value);
  FLATVPR_RETURN_IF_ERROR(s.Run(context));
  return txn.Commit(context);
}

bool Repository::CheckpointToFreeSpace() {
  std::lock_guard<std::mutex> lock(mu_);
  // TRUNCATE: copy the log's pages into the database and cut the log to
  // zero bytes. Its superseded frames are space the disk gets back.
  return sqlite3_exec(db_, "PRAGMA wal_checkpoint(TRUNCATE)", nullptr, nullptr, nullptr) ==
         SQLITE_OK;
}

absl::Status Repository::FailMap(MapId id, std::string_view message) {
  absl::Status status = FailMapOnce(id, message);
  if (absl::IsResourceExhausted(status) && CheckpointToFreeSpace()) {
    status = FailMapOnce(id, message);
  }
  return status;
}

absl::Status Repository::FailMapOnce(MapId id, std::string_view message) {
  const std::string context = absl::StrCat("failing map ", id.value);
  std::lock_guard<std::mutex> lock(mu_);
  Transaction txn(db_);
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, context));
  FLATVPR_RETURN_IF_ERROR(GetBuildingMapLocked(id).status());
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(db_, "UPDATE maps SET state = 'failed', error = ? WHERE id = ?"));
  s.BindText(1, message);
  s.BindInt64(2, id.value);
  FLATVPR_RETURN_IF_ERROR(s.Run(context));
  return txn.Commit(context);
}

absl::StatusOr<int64_t> Repository::MarkBuildingMapsFailed(std::string_view message) {
  std::lock_guard<std::mutex> lock(mu_);
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(db_,
                         "UPDATE maps SET state = 'failed', error = ? WHERE state = 'building'"));
  s.BindText(1, message);
  FLATVPR_RETURN_IF_ERROR(s.Run("marking interrupted map builds failed"));
  return static_cast<int64_t>(sqlite3_changes(db_));
}

absl::StatusOr<ImportedMap> Repository::ImportMap(const std::string& name,
                                                  std::string_view map_file_bytes) {
  FLATVPR_RETURN_IF_ERROR(ValidateName("map", name));
  absl::StatusOr<map::MapFileContents> contents = map::DecodeMapFile(map_file_bytes);
  if (!contents.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("map file is invalid: ", contents.status().message()));
  }
  if (contents->adapter_bytes.empty()) {
    return absl::InvalidArgumentError("map file is invalid: it carries no adapter");
  }
  absl::StatusOr<learn::DecodedAdapter> adapter = learn::DecodeAdapter(
      contents->adapter_bytes, contents->sparse_map.descriptor_dim());
  if (!adapter.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat("map file's adapter is invalid: ", adapter.status().message()));
  }
  AdapterMetadata adapter_meta;
  adapter_meta.name = absl::StrCat(Utf8Prefix(name, kMaxNameBytes - 8), " adapter");
  adapter_meta.config_json = adapter->info.build_parameters_json;
  adapter_meta.metrics_json = "{}";

  std::lock_guard<std::mutex> lock(mu_);
  Transaction txn(db_);
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, "importing the map"));
  ImportedMap imported;
  FLATVPR_ASSIGN_OR_RETURN(imported.adapter_id,
                           InsertAdapterLocked(adapter_meta, contents->adapter_bytes));
  MapMetadata map_meta;
  map_meta.name = name;
  map_meta.adapter_id = imported.adapter_id;
  map_meta.metrics_json = "{}";
  FLATVPR_ASSIGN_OR_RETURN(imported.map_id, InsertMapLocked(map_meta, *contents));
  FLATVPR_RETURN_IF_ERROR(txn.Commit("importing the map"));
  return imported;
}

absl::StatusOr<std::vector<MapInfo>> Repository::ListMaps(const ListPage& page) {
  const ReadConnection read(this);
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s, Statement::Prepare(read.db(), absl::StrCat("SELECT ", kMapColumns, " FROM maps",
                                                              PageClause(page, false))
                                                     .c_str()));
  BindPage(page, /*newest_first=*/false, &s);
  std::vector<MapInfo> out;
  while (true) {
    FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step("listing maps"));
    if (!row) break;
    out.push_back(ReadMapInfo(s));
  }
  return out;
}

absl::StatusOr<MapInfo> Repository::GetMapInfo(MapId id) {
  const ReadConnection read(this);
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(read.db(),
                         absl::StrCat("SELECT ", kMapColumns, " FROM maps WHERE id = ?").c_str()));
  s.BindInt64(1, id.value);
  FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step("reading a map"));
  if (!row) return NotFound("map", id.value);
  return ReadMapInfo(s);
}

absl::StatusOr<map::MapFileContents> Repository::LoadMap(MapId id) {
  const std::string context = absl::StrCat("loading map ", id.value);
  const ReadConnection read(this);
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s, Statement::Prepare(read.db(),
                                      "SELECT maps.map_file, adapters.weights, maps.state, "
                                      "maps.error FROM maps LEFT JOIN adapters ON adapters.id = "
                                      "maps.adapter_id WHERE maps.id = ?"));
  s.BindInt64(1, id.value);
  FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step(context));
  if (!row) return NotFound("map", id.value);
  const MapState state = ParseMapState(s.ColumnText(2));
  if (state != MapState::kReady) {
    const std::string error = s.ColumnText(3);
    return absl::FailedPreconditionError(
        absl::StrCat("map ", id.value, " is not ready: it is ", MapStateName(state),
                     error.empty() ? "" : " (", error, error.empty() ? "" : ")"));
  }
  absl::StatusOr<map::MapFileContents> contents = map::DecodeMapFile(s.ColumnBlob(0));
  if (!contents.ok()) {
    if (contents.status().code() == absl::StatusCode::kFailedPrecondition) {
      return absl::FailedPreconditionError(
          absl::StrCat("map ", id.value, " cannot be read: ", contents.status().message()));
    }
    return absl::DataLossError(
        absl::StrCat("map ", id.value, " is damaged: ", contents.status().message()));
  }
  contents->adapter_bytes = std::string(s.ColumnBlob(1));
  return contents;
}

absl::StatusOr<std::string> Repository::ExportMapFile(MapId id) {
  FLATVPR_ASSIGN_OR_RETURN(const map::MapFileContents contents, LoadMap(id));
  return map::EncodeMapFile(contents);
}

absl::Status Repository::UpdateMapMetrics(MapId id, std::string_view metrics_json) {
  const std::string context = absl::StrCat("updating map ", id.value);
  std::lock_guard<std::mutex> lock(mu_);
  FLATVPR_ASSIGN_OR_RETURN(Statement s,
                           Statement::Prepare(db_, "UPDATE maps SET metrics_json = ? WHERE id = ?"));
  s.BindText(1, metrics_json);
  s.BindInt64(2, id.value);
  FLATVPR_RETURN_IF_ERROR(s.Run(context));
  if (sqlite3_changes(db_) == 0) return NotFound("map", id.value);
  return absl::OkStatus();
}

absl::Status Repository::DeleteMap(MapId id) {
  const std::string context = absl::StrCat("deleting map ", id.value);
  std::lock_guard<std::mutex> lock(mu_);
  Transaction txn(db_);
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, context));
  {
    FLATVPR_ASSIGN_OR_RETURN(Statement s,
                             Statement::Prepare(db_, "SELECT state FROM maps WHERE id = ?"));
    s.BindInt64(1, id.value);
    FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step(context));
    if (!row) return NotFound("map", id.value);
    if (ParseMapState(s.ColumnText(0)) == MapState::kBuilding) {
      return absl::FailedPreconditionError(absl::StrCat(
          "map ", id.value, " is still building: cancel its job, then delete the failed map"));
    }
  }
  FLATVPR_ASSIGN_OR_RETURN(Statement s, Statement::Prepare(db_, "DELETE FROM maps WHERE id = ?"));
  s.BindInt64(1, id.value);
  FLATVPR_RETURN_IF_ERROR(s.Run(context));
  return txn.Commit(context);
}

// ---------------------------------------------------------------------------
// Jobs

absl::StatusOr<JobId> Repository::InsertJobLocked(std::string_view kind,
                                                  std::string_view params_json,
                                                  std::optional<MapId> map_id) {
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(db_,
                         "INSERT INTO jobs (kind, state, params_json, progress_json, map_id, "
                         "message, created_at_ms, updated_at_ms) "
                         "VALUES (?, 'queued', ?, '', ?, '', ?, ?)"));
  const int64_t now = NowUnixMs();
  s.BindText(1, kind);
  s.BindText(2, params_json);
  s.BindOptionalInt64(3, map_id.has_value() ? std::optional<int64_t>(map_id->value) : std::nullopt);
  s.BindInt64(4, now);
  s.BindInt64(5, now);
  FLATVPR_RETURN_IF_ERROR(s.Run("storing the job"));
  return JobId{sqlite3_last_insert_rowid(db_)};
}

absl::StatusOr<JobId> Repository::CreateJob(std::string_view kind, std::string_view params_json) {
  if (kind.empty()) return absl::InvalidArgumentError("job kind is empty");
  std::lock_guard<std::mutex> lock(mu_);
  return InsertJobLocked(kind, params_json, std::nullopt);
}

absl::Status Repository::UpdateJob(JobId id, const JobUpdate& update) {
  absl::Status status = UpdateJobOnce(id, update);
  if (absl::IsResourceExhausted(status) && CheckpointToFreeSpace()) {
    status = UpdateJobOnce(id, update);
  }
  return status;
}

absl::Status Repository::UpdateJobOnce(JobId id, const JobUpdate& update) {
  const std::string context = absl::StrCat("updating job ", id.value);
  std::lock_guard<std::mutex> lock(mu_);
  Transaction txn(db_);
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, context));
  {
    FLATVPR_ASSIGN_OR_RETURN(Statement s,
                             Statement::Prepare(db_, "SELECT state FROM jobs WHERE id = ?"));
    s.BindInt64(1, id.value);
    FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step(context));
    if (!row) return NotFound("job", id.value);
    FLATVPR_ASSIGN_OR_RETURN(const JobState current, ParseJobState(s.ColumnText(0), id.value));
    if (IsTerminal(current)) {
      return absl::FailedPreconditionError(absl::StrCat("job ", id.value, " has already ",
                                                        JobStateName(current)));
    }
  }
  if (update.adapter_id.has_value()) {
    FLATVPR_ASSIGN_OR_RETURN(const bool exists,
                             RowExists(db_, "SELECT 1 FROM adapters WHERE id = ?",
                                       update.adapter_id->value, context));
    if (!exists) return NotFound("adapter", update.adapter_id->value);
  }
  if (update.map_id.has_value()) {
    FLATVPR_ASSIGN_OR_RETURN(
        const bool exists,
        RowExists(db_, "SELECT 1 FROM maps WHERE id = ?", update.map_id->value, context));
    if (!exists) return NotFound("map", update.map_id->value);
  }
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(db_,
                         "UPDATE jobs SET state = ?, progress_json = ?, "
                         "adapter_id = COALESCE(?, adapter_id), map_id = COALESCE(?, map_id), "
                         "message = ?, updated_at_ms = ? WHERE id = ?"));
  s.BindText(1, JobStateName(update.state));
  s.BindText(2, update.progress_json);
  s.BindOptionalInt64(3, update.adapter_id.has_value()
                             ? std::optional<int64_t>(update.adapter_id->value)
                             : std::nullopt);
  s.BindOptionalInt64(
      4, update.map_id.has_value() ? std::optional<int64_t>(update.map_id->value) : std::nullopt);
  s.BindText(5, update.message);
  s.BindInt64(6, NowUnixMs());
  s.BindInt64(7, id.value);
  FLATVPR_RETURN_IF_ERROR(s.Run(context));
  return txn.Commit(context);
}

absl::StatusOr<JobRecord> Repository::GetJob(JobId id) {
  const ReadConnection read(this);
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(read.db(),
                         absl::StrCat("SELECT ", kJobColumns, " FROM jobs WHERE id = ?").c_str()));
  s.BindInt64(1, id.value);
  FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step("reading a job"));
  if (!row) return NotFound("job", id.value);
  return ReadJob(s);
}

absl::StatusOr<std::vector<JobRecord>> Repository::ListJobs(const ListPage& page) {
  const ReadConnection read(this);
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(read.db(), absl::StrCat("SELECT ", kJobColumns, " FROM jobs",
                                                 PageClause(page, /*newest_first=*/true))
                                        .c_str()));
  BindPage(page, /*newest_first=*/true, &s);
  std::vector<JobRecord> out;
  while (true) {
    FLATVPR_ASSIGN_OR_RETURN(const bool row, s.Step("listing jobs"));
    if (!row) break;
    FLATVPR_ASSIGN_OR_RETURN(JobRecord job, ReadJob(s));
    out.push_back(std::move(job));
  }
  return out;
}

absl::StatusOr<int64_t> Repository::MarkRunningJobsFailed(std::string_view message) {
  constexpr char kContext[] = "marking interrupted jobs failed";
  std::lock_guard<std::mutex> lock(mu_);
  Transaction txn(db_);
  FLATVPR_RETURN_IF_ERROR(txn.Begin(Transaction::Mode::kWrite, kContext));
  {
    // A build job whose map is ready did succeed: CompleteMap commits before
    // the job's final UpdateJob, and a crash between the two lost only the
    // latter. Record the success rather than contradict the map.
    FLATVPR_ASSIGN_OR_RETURN(
        Statement s,
        Statement::Prepare(db_,
                           "UPDATE jobs SET state = 'succeeded', message = '', updated_at_ms = ?, "
                           "adapter_id = (SELECT maps.adapter_id FROM maps "
                           "WHERE maps.id = jobs.map_id) "
                           "WHERE state IN ('queued', 'running') AND "
                           "map_id IN (SELECT id FROM maps WHERE state = 'ready')"));
    s.BindInt64(1, NowUnixMs());
    FLATVPR_RETURN_IF_ERROR(s.Run(kContext));
  }
  FLATVPR_ASSIGN_OR_RETURN(
      Statement s,
      Statement::Prepare(db_,
                         "UPDATE jobs SET state = 'failed', message = ?, updated_at_ms = ? "
                         "WHERE state IN ('queued', 'running')"));
  s.BindText(1, message);
  s.BindInt64(2, NowUnixMs());
  FLATVPR_RETURN_IF_ERROR(s.Run(kContext));
  const auto failed = static_cast<int64_t>(sqlite3_changes(db_));
  FLATVPR_RETURN_IF_ERROR(txn.Commit(kContext));
  return failed;
}

}  // namespace flatvpr::storage
