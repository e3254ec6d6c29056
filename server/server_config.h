// Configuration of flatvpr-server: defaults, an optional JSON config file and
// command-line flags, in that order of precedence (a flag overrides the file,
// the file overrides the default).
//
// JSON keys are the field names below, e.g.
//   {"listen_address": "0.0.0.0:50051", "database_path": "/var/lib/flatvpr.db",
//    "job_threads": 1, "log_level": "debug"}
// The file may carry // and /* */ comments; deploy/flatvpr-server.jsonc
// documents every key. Unknown keys are refused so that a misspelt setting
// is not silently ignored.
//
// Thread-safety: plain values and pure functions.
#ifndef FLATVPR_SERVER_SERVER_CONFIG_H_
#define FLATVPR_SERVER_SERVER_CONFIG_H_

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace flatvpr::server {

// One API key (see server/auth.h): a name for logs and errors, a role
// (read, write or admin) and the SHA-256 of the key, 64 hex digits
// (`printf %s KEY | sha256sum`). JSON: {"name": .., "role": .., "sha256": ..}.
struct ApiKeyConfig {
  std::string name;
  std::string role;
  std::string sha256_hex;
};

// What one server accepts (JSON: the object "limits", e.g.
// {"limits": {"max_sessions": 1000}}; flag: --limit max_sessions=1000, any
// number of times). Beyond a limit a request gets RESOURCE_EXHAUSTED naming
// the limit, except the overload limits (max_inflight_requests,
// max_open_streams), beyond which it gets UNAVAILABLE at once: the server is
// busy, the client should retry with backoff. Every limit is ≥ 1.
struct ServerLimits {
  // Sessions, and maps (any state), stored in the database.
  int64_t max_sessions = 100000;
  int64_t max_maps = 100000;
  // Frames of one uploaded session (also bounded by 2 GiB of descriptors).
  int64_t max_session_frames = 1000000;
  // Unary RPCs being served at once; more are shed with UNAVAILABLE.
  int64_t max_inflight_requests = 256;
  // Streaming RPCs (uploads, imports, downloads, query and Localize
  // streams, job watches, backups) open at once: UNAVAILABLE beyond the
  // server's total, RESOURCE_EXHAUSTED beyond one connection's.
  int64_t max_open_streams = 1024;
  int64_t max_streams_per_connection = 100;
  // Localize streams open at once, and particles of one.
  int64_t max_localize_streams = 256;
  int64_t max_localize_particles = 100000;
  // OptimizePoseGraph's graph, and its iterations.
  int64_t max_pose_graph_nodes = 50000;
  int64_t max_pose_graph_edges = 250000;
  int64_t max_pose_graph_iterations = 1000;
  // Queries of one QueryPlace request, points of one Reconstruct request.
  int64_t max_queries_per_request = 4096;
  int64_t max_reconstruct_points = 100000;
  // Bytes of one imported map file.
  int64_t max_import_map_bytes = int64_t{1} << 30;
  // Bytes held at once by uploads and imports still in progress, server-wide
  // (RESOURCE_EXHAUSTED beyond; the buffers grow with what arrives, never
  // with a declared size).
  int64_t max_inflight_upload_bytes = int64_t{2} << 30;
  // Memory one job (training, EM, a map build) or one large request (a pose
  // graph, a Localize filter) may need by its parameters' estimate
  // (RESOURCE_EXHAUSTED naming the parameter beyond).
  int64_t max_job_memory_bytes = int64_t{4} << 30;
  // Streaming calls open at once from one client: one API key, or one IP
  // address on a server without keys (RESOURCE_EXHAUSTED beyond), so that
  // one client cannot take every stream of the server.
  int64_t max_streams_per_client = 256;
  // A stream whose client sends nothing for this long is cancelled
  // (uploads and imports store nothing; Localize and query streams end).
  int64_t stream_idle_timeout_ms = 60000;
  // Connections: open at once, and from one IP address (beyond either a
  // new connection is closed at once); HTTP/2 streams (calls) at once on
  // one connection; how long a connection may take to finish its TLS and
  // HTTP/2 handshake; keepalive pings to detect dead peers (every
  // keepalive_time_ms, closed when unanswered for keepalive_timeout_ms);
  // a connection without calls closed after connection_idle_timeout_ms;
  // every connection asked to go away after connection_max_age_ms, its
  // calls given connection_max_age_grace_ms more to finish.
  int64_t max_connections = 256;
  int64_t max_connections_per_peer = 64;
  int64_t max_concurrent_streams = 128;
  int64_t handshake_timeout_ms = 10000;
  int64_t keepalive_time_ms = 60000;
  int64_t keepalive_timeout_ms = 20000;
  int64_t connection_idle_timeout_ms = 300000;
  int64_t connection_max_age_ms = 7200000;
  int64_t connection_max_age_grace_ms = 600000;

  // InvalidArgument naming a limit below 1.
  absl::Status Validate() const;
};

// Sets the limit called `name` (a field name above) to `value`.
// InvalidArgument for an unknown name.
absl::Status SetLimit(std::string_view name, int64_t value, ServerLimits* limits);
// The value of the limit called `name`; InvalidArgument for an unknown name.
absl::StatusOr<int64_t> GetLimit(std::string_view name, const ServerLimits& limits);
// Every limit's name, in the order of ServerLimits.
std::vector<std::string_view> LimitNames();

struct ServerConfig {
  // host:port to listen on; port 0 picks a free port (see FlatVprServer::port()).
  std::string listen_address = "127.0.0.1:50051";
  // SQLite database file; created when missing.
  std::string database_path = "./flatvpr.db";
  // gRPC completion-queue threads serving RPCs (0 = gRPC's default).
  int worker_threads = 0;
  // Threads of the job pool (adapter training, map builds). ≥ 1.
  int job_threads = 1;
  // Jobs that may wait for a job thread; more are refused (RESOURCE_EXHAUSTED).
  // A queued job reports its place in the queue (JobProgress.queue_position).
  int job_queue_capacity = 16;
  // Largest request or response message, bytes (gRPC's default is 4 MiB).
  int max_message_bytes = 4 << 20;
  // spdlog level: trace, debug, info, warn, error, critical, off.
  std::string log_level = "info";
  // Loaded maps kept in memory (least recently used are dropped). ≥ 1.
  int map_cache_capacity = 8;
  // API keys with roles (JSON only). When any key (or auth_token) is set,
  // every RPC but health checks and reflection must carry
  // "authorization: Bearer <key>" of a key whose role allows it.
  std::vector<ApiKeyConfig> api_keys;
  // A legacy shared secret: when not empty, an admin key (stored hashed).
  std::string auth_token;
  // Serve without any key on a non-loopback address. Without it the server
  // refuses to start there, so that a misconfiguration cannot expose the
  // maps to the network.
  bool insecure = false;
  // TLS: PEM certificate chain and private key of the server (both or
  // neither); with tls_client_ca_path, clients must present a certificate
  // signed by that CA (mutual TLS).
  std::string tls_cert_path;
  std::string tls_key_path;
  std::string tls_client_ca_path;
  // IP:port of the Prometheus metrics HTTP endpoint (GET /metrics, plain
  // HTTP, no authentication: the metrics carry no secret, see
  // server/metrics.h); port 0 picks a free port (FlatVprServer::metrics_port()).
  // Empty: no metrics endpoint. No loopback rule applies.
  std::string metrics_address;
  // What the server accepts (see ServerLimits).
  ServerLimits limits;

  // InvalidArgument naming the bad field.
  absl::Status Validate() const;
};

// Applies the keys of the JSON object `json_text` (comments allowed) to `config`.
// InvalidArgument for malformed JSON, a non-object, an unknown key or a
// value of the wrong type.
absl::Status ApplyJsonConfig(std::string_view json_text, ServerConfig* config);

// What ParseServerConfig decided.
struct [[nodiscard]] ParsedCommandLine {
  ServerConfig config;
  // --restore FILE: restore this backup into config.database_path and exit
  // instead of serving.
  std::string restore_from;
  // True when the process should exit without serving (--help, --version
  // or a parse error); `exit_code` and `message` say how.
  bool exit_now = false;
  int exit_code = 0;
  std::string message;
};

// Parses argv (flags: --listen, --db, --worker-threads, --job-threads,
// --job-queue, --max-message-bytes, --log-level, --map-cache,
// --auth-token-file (the environment's FLATVPR_AUTH_TOKEN under it;
// --auth-token is refused, exit 2: a secret on the command line shows in
// the process list), --insecure, --tls-cert, --tls-key, --tls-client-ca, --metrics-listen,
// --limit NAME=VALUE (repeatable), --restore FILE, --config FILE). A bad flag gives exit_now with exit_code 2 and the usage
// message; an unreadable or invalid config file or an invalid final config
// gives InvalidArgument.
absl::StatusOr<ParsedCommandLine> ParseCommandLine(int argc, const char* const* argv);

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_SERVER_CONFIG_H_
