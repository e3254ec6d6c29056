#include "server/server_config.h"

#include <cstdlib>
#include <fstream>
#include <limits>
#include <optional>
#include <sstream>

#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace flatvpr::server {
namespace {

bool IsLogLevel(const std::string& level) {
  for (const char* known : {"trace", "debug", "info", "warn", "error", "critical", "off"}) {
    if (level == known) return true;
  }
  return false;
}

absl::Status ReadFile(const std::string& path, const char* what, std::string* out) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::InvalidArgumentError(absl::StrCat("cannot read ", what, " ", path));
  std::ostringstream text;
  text << in.rdbuf();
  *out = text.str();
  return absl::OkStatus();
}

// Every limit by its name (the JSON key and --limit NAME).
struct LimitField {
  const char* name;
  int64_t ServerLimits::*field;
};
constexpr LimitField kLimitFields[] = {
    {"max_sessions", &ServerLimits::max_sessions},
    {"max_maps", &ServerLimits::max_maps},
    {"max_session_frames", &ServerLimits::max_session_frames},
    {"max_inflight_requests", &ServerLimits::max_inflight_requests},
    {"max_open_streams", &ServerLimits::max_open_streams},
    {"max_streams_per_connection", &ServerLimits::max_streams_per_connection},
    {"max_localize_streams", &ServerLimits::max_localize_streams},
    {"max_localize_particles", &ServerLimits::max_localize_particles},
    {"max_pose_graph_nodes", &ServerLimits::max_pose_graph_nodes},
    {"max_pose_graph_edges", &ServerLimits::max_pose_graph_edges},
    {"max_pose_graph_iterations", &ServerLimits::max_pose_graph_iterations},
    {"max_queries_per_request", &ServerLimits::max_queries_per_request},
    {"max_reconstruct_points", &ServerLimits::max_reconstruct_points},
    {"max_import_map_bytes", &ServerLimits::max_import_map_bytes},
    {"max_inflight_upload_bytes", &ServerLimits::max_inflight_upload_bytes},
    {"max_job_memory_bytes", &ServerLimits::max_job_memory_bytes},
    {"max_streams_per_client", &ServerLimits::max_streams_per_client},
    {"stream_idle_timeout_ms", &ServerLimits::stream_idle_timeout_ms},
    {"max_connections", &ServerLimits::max_connections},
    {"max_connections_per_peer", &ServerLimits::max_connections_per_peer},
    {"max_concurrent_streams", &ServerLimits::max_concurrent_streams},
    {"handshake_timeout_ms", &ServerLimits::handshake_timeout_ms},
    {"keepalive_time_ms", &ServerLimits::keepalive_time_ms},
    {"keepalive_timeout_ms", &ServerLimits::keepalive_timeout_ms},
    {"connection_idle_timeout_ms", &ServerLimits::connection_idle_timeout_ms},
    {"connection_max_age_ms", &ServerLimits::connection_max_age_ms},
    {"connection_max_age_grace_ms", &ServerLimits::connection_max_age_grace_ms},
};

// Applies "NAME=VALUE" (the --limit flag).
absl::Status ApplyLimitFlag(const std::string& text, ServerLimits* limits) {
  const size_t equals = text.find('=');
  int64_t value = 0;
  if (equals == std::string::npos ||
      !absl::SimpleAtoi(absl::string_view(text).substr(equals + 1), &value)) {
    return absl::InvalidArgumentError(
        absl::StrCat("--limit wants NAME=INTEGER, got '", text, "'"));
  }
  return SetLimit(std::string_view(text).substr(0, equals), value, limits);
}

}  // namespace

absl::Status ServerLimits::Validate() const {
  for (const LimitField& limit : kLimitFields) {
    if (this->*limit.field < 1) {
      return absl::InvalidArgumentError(
          absl::StrCat("limit ", limit.name, " must be >= 1, got ", this->*limit.field));
    }
  }
  // These become gRPC channel arguments, which are int.
  for (const int64_t* value :
       {&max_concurrent_streams, &handshake_timeout_ms, &keepalive_time_ms, &keepalive_timeout_ms,
        &connection_idle_timeout_ms, &connection_max_age_ms, &connection_max_age_grace_ms}) {
    if (*value > std::numeric_limits<int>::max()) {
      for (const LimitField& limit : kLimitFields) {
        if (&(this->*limit.field) == value) {
          return absl::InvalidArgumentError(absl::StrCat(
              "limit ", limit.name, " must be <= ", std::numeric_limits<int>::max()));
        }
      }
    }
  }
  return absl::OkStatus();
}

absl::Status SetLimit(std::string_view name, int64_t value, ServerLimits* limits) {
  for (const LimitField& limit : kLimitFields) {
    if (name == limit.name) {
      limits->*limit.field = value;
      return absl::OkStatus();
    }
  }
  std::string known;
  for (const LimitField& limit : kLimitFields) absl::StrAppend(&known, known.empty() ? "" : ", ", limit.name);
  return absl::InvalidArgumentError(
      absl::StrCat("unknown limit '", absl::string_view(name.data(), name.size()), "' (known: ", known, ")"));
}

absl::StatusOr<int64_t> GetLimit(std::string_view name, const ServerLimits& limits) {
  for (const LimitField& limit : kLimitFields) {
    if (name == limit.name) return limits.*limit.field;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("unknown limit '", absl::string_view(name.data(), name.size()), "'"));
}

std::vector<std::string_view> LimitNames() {
  std::vector<std::string_view> names;
  for (const LimitField& limit : kLimitFields) names.push_back(limit.name);
  return names;
}

absl::Status ServerConfig::Validate() const {
  if (listen_address.empty() || listen_address.find(':') == std::string::npos) {
    return absl::InvalidArgumentError(
        absl::StrCat("listen_address must be host:port, got '", listen_address, "'"));
  }
  if (database_path.empty()) return absl::InvalidArgumentError("database_path is empty");
  if (worker_threads < 0) return absl::InvalidArgumentError("worker_threads must be >= 0");
  if (job_threads < 1) return absl::InvalidArgumentError("job_threads must be >= 1");
  if (job_queue_capacity < 0) {
    return absl::InvalidArgumentError("job_queue_capacity must be >= 0");
  }
  if (max_message_bytes < 1024) {
    return absl::InvalidArgumentError("max_message_bytes must be >= 1024");
  }
  if (!IsLogLevel(log_level)) {
    return absl::InvalidArgumentError(absl::StrCat("unknown log_level '", log_level, "'"));
  }
  if (map_cache_capacity < 1) {
    return absl::InvalidArgumentError("map_cache_capacity must be >= 1");
  }
  if (tls_cert_path.empty() != tls_key_path.empty()) {
    return absl::InvalidArgumentError("tls_cert_path and tls_key_path go together: give both");
  }
  if (!tls_client_ca_path.empty() && tls_cert_path.empty()) {
    return absl::InvalidArgumentError(
        "tls_client_ca_path (mutual TLS) needs tls_cert_path and tls_key_path");
  }
  if (!metrics_address.empty() && (metrics_address.find(':') == std::string::npos ||
                                   metrics_address.find(',') != std::string::npos)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "metrics_address must be empty or one IP:port, got '", metrics_address, "'"));
  }
  return limits.Validate();
}

absl::Status ApplyJsonConfig(std::string_view json_text, ServerConfig* config) {
  // JSON with // and /* */ comments (nlohmann ≥ 3.9), so that the example
  // deploy/flatvpr-server.jsonc can document every key in place.
  const nlohmann::json json = nlohmann::json::parse(json_text, nullptr, /*allow_exceptions=*/false,
                                                    /*ignore_comments=*/true);
  if (json.is_discarded()) return absl::InvalidArgumentError("config file is not valid JSON");
  if (!json.is_object()) return absl::InvalidArgumentError("config file must be a JSON object");
  for (const auto& [key, value] : json.items()) {
    auto want_string = [&](std::string* field) -> absl::Status {
      if (!value.is_string()) {
        return absl::InvalidArgumentError(absl::StrCat("config key '", key, "' must be a string"));
      }
      *field = value.get<std::string>();
      return absl::OkStatus();
    };
    auto want_int = [&](int* field) -> absl::Status {
      if (!value.is_number_integer()) {
        return absl::InvalidArgumentError(
            absl::StrCat("config key '", key, "' must be an integer"));
      }
      *field = value.get<int>();
      return absl::OkStatus();
    };
    if (key == "listen_address") {
      FLATVPR_RETURN_IF_ERROR(want_string(&config->listen_address));
    } else if (key == "database_path") {
      FLATVPR_RETURN_IF_ERROR(want_string(&config->database_path));
    } else if (key == "worker_threads") {
      FLATVPR_RETURN_IF_ERROR(want_int(&config->worker_threads));
    } else if (key == "job_threads") {
      FLATVPR_RETURN_IF_ERROR(want_int(&config->job_threads));
    } else if (key == "job_queue_capacity") {
      FLATVPR_RETURN_IF_ERROR(want_int(&config->job_queue_capacity));
    } else if (key == "max_message_bytes") {
      FLATVPR_RETURN_IF_ERROR(want_int(&config->max_message_bytes));
    } else if (key == "log_level") {
      FLATVPR_RETURN_IF_ERROR(want_string(&config->log_level));
    } else if (key == "map_cache_capacity") {
      FLATVPR_RETURN_IF_ERROR(want_int(&config->map_cache_capacity));
    } else if (key == "auth_token") {
      FLATVPR_RETURN_IF_ERROR(want_string(&config->auth_token));
    } else if (key == "insecure") {
      if (!value.is_boolean()) {
        return absl::InvalidArgumentError("config key 'insecure' must be true or false");
      }
      config->insecure = value.get<bool>();
    } else if (key == "tls_cert_path") {
      FLATVPR_RETURN_IF_ERROR(want_string(&config->tls_cert_path));
    } else if (key == "tls_key_path") {
      FLATVPR_RETURN_IF_ERROR(want_string(&config->tls_key_path));
    } else if (key == "tls_client_ca_path") {
      FLATVPR_RETURN_IF_ERROR(want_string(&config->tls_client_ca_path));
    } else if (key == "metrics_address") {
      FLATVPR_RETURN_IF_ERROR(want_string(&config->metrics_address));
    } else if (key == "limits") {
      if (!value.is_object()) {
        return absl::InvalidArgumentError("config key 'limits' must be an object");
      }
      for (const auto& [name, limit] : value.items()) {
        if (!limit.is_number_integer()) {
          return absl::InvalidArgumentError(
              absl::StrCat("limits.", name, " must be an integer"));
        }
        FLATVPR_RETURN_IF_ERROR(SetLimit(name, limit.get<int64_t>(), &config->limits));
      }
    } else if (key == "api_keys") {
      if (!value.is_array()) {
        return absl::InvalidArgumentError("config key 'api_keys' must be an array");
      }
      config->api_keys.clear();
      for (size_t i = 0; i < value.size(); ++i) {
        const nlohmann::json& entry = value[i];
        ApiKeyConfig key_config;
        std::string* fields[3] = {&key_config.name, &key_config.role, &key_config.sha256_hex};
        const char* names[3] = {"name", "role", "sha256"};
        if (!entry.is_object() || entry.size() != 3) {
          return absl::InvalidArgumentError(absl::StrCat(
              "api_keys[", i, "] must be an object with exactly name, role and sha256"));
        }
        for (int f = 0; f < 3; ++f) {
          const auto it = entry.find(names[f]);
          if (it == entry.end() || !it->is_string()) {
            return absl::InvalidArgumentError(
                absl::StrCat("api_keys[", i, "].", names[f], " must be a string"));
          }
          *fields[f] = it->get<std::string>();
        }
        config->api_keys.push_back(std::move(key_config));
      }
    } else {
      return absl::InvalidArgumentError(absl::StrCat("unknown config key '", key, "'"));
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<ParsedCommandLine> ParseCommandLine(int argc, const char* const* argv) {
  ParsedCommandLine parsed;
  ServerConfig flags;  // values of the flags given; applied over the file below
  std::string config_path;
  CLI::App app("flatvpr-server: the FlatVPR map service (gRPC)", "flatvpr-server");
  app.set_version_flag("--version", "flatvpr-server 0.1.0");
  app.add_option("--config", config_path, "JSON config file (flags override it)");
  app.add_option("--restore", parsed.restore_from,
                 "restore this backup (flatvpr backup) into --db, then exit");
  auto* listen = app.add_option("--listen", flags.listen_address, "host:port to listen on");
  auto* db = app.add_option("--db", flags.database_path, "SQLite database file");
  auto* workers = app.add_option("--worker-threads", flags.worker_threads,
                                 "RPC threads (0 = gRPC default)");
  auto* jobs = app.add_option("--job-threads", flags.job_threads, "job pool threads");
  auto* queue = app.add_option("--job-queue", flags.job_queue_capacity, "queued jobs bound");
  auto* max_message = app.add_option("--max-message-bytes", flags.max_message_bytes,
                                     "largest request/response message");
  auto* log_level = app.add_option("--log-level", flags.log_level,
                                   "trace|debug|info|warn|error|critical|off");
  auto* cache = app.add_option("--map-cache", flags.map_cache_capacity, "loaded maps kept");
  // A secret on the command line is visible to every local user (ps,
  // /proc/PID/cmdline): the flag stays only to say so.
  std::string auth_token_flag;
  auto* auth = app.add_option("--auth-token", auth_token_flag,
                              "refused: use --auth-token-file or $FLATVPR_AUTH_TOKEN");
  std::string auth_token_file;
  auto* auth_file = app.add_option("--auth-token-file", auth_token_file,
                                   "file whose first line is an admin key (legacy shared "
                                   "secret; prefer api_keys in the config file)");
  auto* insecure = app.add_flag("--insecure", flags.insecure,
                                "allow serving without API keys beyond loopback");
  auto* tls_cert = app.add_option("--tls-cert", flags.tls_cert_path, "PEM certificate chain");
  auto* tls_key = app.add_option("--tls-key", flags.tls_key_path, "PEM private key");
  auto* tls_client_ca = app.add_option("--tls-client-ca", flags.tls_client_ca_path,
                                       "PEM CA of client certificates (mutual TLS)");
  auto* metrics = app.add_option("--metrics-listen", flags.metrics_address,
                                 "IP:port of the Prometheus /metrics endpoint (empty: none)");
  std::vector<std::string> limit_flags;
  app.add_option("--limit", limit_flags, "NAME=VALUE: a limit (see ServerLimits), repeatable");
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& error) {
    std::ostringstream out, err;
    parsed.exit_now = true;
    parsed.exit_code = app.exit(error, out, err);
    parsed.message = out.str() + err.str();
    return parsed;
  }
  ServerConfig config;
  if (!config_path.empty()) {
    std::string text;
    FLATVPR_RETURN_IF_ERROR(ReadFile(config_path, "config file", &text));
    absl::Status status = ApplyJsonConfig(text, &config);
    if (!status.ok()) {
      return absl::InvalidArgumentError(absl::StrCat(config_path, ": ", status.message()));
    }
  }
  if (listen->count() > 0) config.listen_address = flags.listen_address;
  if (db->count() > 0) config.database_path = flags.database_path;
  if (workers->count() > 0) config.worker_threads = flags.worker_threads;
  if (jobs->count() > 0) config.job_threads = flags.job_threads;
  if (queue->count() > 0) config.job_queue_capacity = flags.job_queue_capacity;
  if (max_message->count() > 0) config.max_message_bytes = flags.max_message_bytes;
  if (log_level->count() > 0) config.log_level = flags.log_level;
  if (cache->count() > 0) config.map_cache_capacity = flags.map_cache_capacity;
  if (auth->count() > 0) {
    parsed.exit_now = true;
    parsed.exit_code = 2;
    parsed.message =
        "flatvpr-server: --auth-token would show the secret in the process list (ps, "
        "/proc/PID/cmdline); put it in a file (--auth-token-file FILE, mode 0600), in "
        "$FLATVPR_AUTH_TOKEN, or configure api_keys (hashes) in the config file\n";
    return parsed;
  }
  if (const char* from_env = std::getenv("FLATVPR_AUTH_TOKEN");
      from_env != nullptr && *from_env != '\0') {
    config.auth_token = from_env;
  }
  if (auth_file->count() > 0) {
    std::string text;
    FLATVPR_RETURN_IF_ERROR(ReadFile(auth_token_file, "--auth-token-file", &text));
    const size_t end = text.find_first_of("\r\n");
    config.auth_token = text.substr(0, end);
    if (config.auth_token.empty()) {
      return absl::InvalidArgumentError(
          absl::StrCat("--auth-token-file ", auth_token_file, ": the first line is empty"));
    }
  }
  if (insecure->count() > 0) config.insecure = flags.insecure;
  if (tls_cert->count() > 0) config.tls_cert_path = flags.tls_cert_path;
  if (tls_key->count() > 0) config.tls_key_path = flags.tls_key_path;
  if (tls_client_ca->count() > 0) config.tls_client_ca_path = flags.tls_client_ca_path;
  if (metrics->count() > 0) config.metrics_address = flags.metrics_address;
  for (const std::string& limit : limit_flags) {
    FLATVPR_RETURN_IF_ERROR(ApplyLimitFlag(limit, &config.limits));
  }
  FLATVPR_RETURN_IF_ERROR(config.Validate());
  parsed.config = std::move(config);
  return parsed;
}

}  // namespace flatvpr::server
