#include "server/flatvpr_server.h"

#include <fstream>
#include <sstream>
#include <utility>

#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server_builder.h>
#include <spdlog/spdlog.h>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "core/common/status_macros.h"
#include "server/adapter_service.h"
#include "server/admin_service.h"
#include "server/evaluation_service.h"
#include "server/job_service.h"
#include "server/listener.h"
#include "server/localization_service.h"
#include "server/map_service.h"
#include "server/metrics.h"
#include "server/pgo_service.h"
#include "server/query_service.h"
#include "server/request_log.h"
#include "server/session_service.h"
#include "storage/backup.h"

namespace flatvpr::server {
namespace {

absl::StatusOr<std::string> ReadPem(const std::string& path, const char* what) {
  std::ifstream in(path, std::ios::binary);
  std::ostringstream text;
  text << in.rdbuf();
  if (!in.good() && !in.eof()) {
    return absl::InvalidArgumentError(absl::StrCat("cannot read ", what));
  }
  if (text.str().find("-----BEGIN ") == std::string::npos) {
    return absl::InvalidArgumentError(absl::StrCat(what, " is not a PEM file (or is unreadable)"));
  }
  return text.str();
}

// Plaintext, TLS, or mutual TLS, from the config's certificate paths. The
// messages name the setting, never a file's contents.
absl::StatusOr<std::shared_ptr<grpc::ServerCredentials>> ServerCredentialsFor(
    const ServerConfig& config) {
  if (config.tls_cert_path.empty()) return grpc::InsecureServerCredentials();
  grpc::SslServerCredentialsOptions options;
  grpc::SslServerCredentialsOptions::PemKeyCertPair pair;
  FLATVPR_ASSIGN_OR_RETURN(pair.private_key, ReadPem(config.tls_key_path, "tls_key_path"));
  FLATVPR_ASSIGN_OR_RETURN(pair.cert_chain, ReadPem(config.tls_cert_path, "tls_cert_path"));
  options.pem_key_cert_pairs.push_back(std::move(pair));
  if (!config.tls_client_ca_path.empty()) {
    FLATVPR_ASSIGN_OR_RETURN(options.pem_root_certs,
                             ReadPem(config.tls_client_ca_path, "tls_client_ca_path"));
    options.client_certificate_request =
        GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY;
  }
  return grpc::SslServerCredentials(options);
}

}  // namespace

absl::StatusOr<std::unique_ptr<FlatVprServer>> FlatVprServer::Start(const ServerConfig& config) {
  FLATVPR_RETURN_IF_ERROR(config.Validate());
  spdlog::set_level(spdlog::level::from_str(config.log_level));
  std::unique_ptr<FlatVprServer> server(new FlatVprServer());
  // First of all: one process owns the database (a second server on it
  // would fail the first one's jobs and serve maps the other deleted).
  FLATVPR_ASSIGN_OR_RETURN(server->database_lock_,
                           storage::DatabaseLock::Acquire(config.database_path));
  if (const storage::RemovedCopies stale = storage::RemoveStaleBackupCopies(config.database_path);
      stale.files > 0) {
    spdlog::warn("removed {} backup copy file(s) ({} bytes) left by a server that stopped "
                 "during a backup",
                 stale.files, stale.bytes);
  }
  FLATVPR_ASSIGN_OR_RETURN(Authenticator auth,
                           Authenticator::Create(config.api_keys, config.auth_token));
  ListenerOptions listen;
  listen.address = config.listen_address;
  listen.max_connections = config.limits.max_connections;
  listen.max_connections_per_peer = config.limits.max_connections_per_peer;
  FLATVPR_ASSIGN_OR_RETURN(server->listener_, Listener::Bind(listen));
  if (!auth.enabled() && !server->listener_->loopback_only()) {
    if (!config.insecure) {
      return absl::FailedPreconditionError(absl::StrCat(
          "refusing to serve ", config.listen_address, " (",
          absl::StrJoin(server->listener_->bound_addresses(), ", "),
          ", not only loopback) without API keys: configure api_keys (or auth_token), listen "
          "on loopback, or pass --insecure"));
    }
    spdlog::warn("serving {} without API keys (--insecure): anyone who reaches it may read, "
                 "change and delete every map",
                 config.listen_address);
  }
  FLATVPR_ASSIGN_OR_RETURN(std::shared_ptr<grpc::ServerCredentials> credentials,
                           ServerCredentialsFor(config));
  storage::RepositoryOptions repository_options;
  repository_options.max_sessions = config.limits.max_sessions;
  repository_options.max_maps = config.limits.max_maps;
  FLATVPR_ASSIGN_OR_RETURN(std::unique_ptr<storage::Repository> repository,
                           storage::Repository::Open(config.database_path, repository_options));
  // A read-only database (FailedPrecondition) or a full disk
  // (ResourceExhausted) cannot take these writes but can still serve every
  // read: log it and go on; the next start on a writable volume marks them.
  const auto can_serve_reads_without = [](const absl::Status& status, const char* what) {
    if (absl::IsFailedPrecondition(status) || absl::IsResourceExhausted(status)) {
      spdlog::warn("{} not marked failed ({}): serving reads; writes will fail until the "
                   "database is writable",
                   what, status.ToString());
      return true;
    }
    return false;
  };
  absl::StatusOr<int64_t> interrupted =
      repository->MarkRunningJobsFailed("interrupted by a server restart");
  if (!interrupted.ok() &&
      !can_serve_reads_without(interrupted.status(), "jobs left running by a previous server")) {
    return interrupted.status();
  }
  if (interrupted.ok() && *interrupted > 0) {
    spdlog::warn("{} job(s) left running by a previous server marked failed", *interrupted);
  }
  absl::StatusOr<int64_t> unfinished =
      repository->MarkBuildingMapsFailed("build interrupted by a server restart");
  if (!unfinished.ok() &&
      !can_serve_reads_without(unfinished.status(), "maps left building by a previous server")) {
    return unfinished.status();
  }
  if (unfinished.ok() && *unfinished > 0) {
    spdlog::warn("{} map(s) left building by a previous server marked failed", *unfinished);
  }

  server->state_ =
      std::make_unique<ServerState>(config, std::move(auth), std::move(repository));
  ServerState* state = server->state_.get();
  server->services_.push_back(std::make_unique<SessionServiceImpl>(state));
  server->services_.push_back(std::make_unique<AdapterServiceImpl>(state));
  server->services_.push_back(std::make_unique<MapServiceImpl>(state));
  server->services_.push_back(std::make_unique<JobServiceImpl>(state));
  server->services_.push_back(std::make_unique<QueryServiceImpl>(state));
  server->services_.push_back(std::make_unique<EvaluationServiceImpl>(state));
  server->services_.push_back(std::make_unique<PoseGraphServiceImpl>(state));
  server->services_.push_back(std::make_unique<LocalizationServiceImpl>(state));
  server->services_.push_back(std::make_unique<AdminServiceImpl>(state));

  Listener* listener = server->listener_.get();
  if (!config.metrics_address.empty()) {
    FLATVPR_RETURN_IF_ERROR(state->metrics.Serve(config.metrics_address, [state, listener] {
      ServerMetrics::Snapshot snapshot;
      snapshot.jobs_queued = state->jobs.num_queued();
      snapshot.jobs_running = state->jobs.num_running();
      snapshot.map_cache_hits = state->maps.hits();
      snapshot.map_cache_misses = state->maps.misses();
      snapshot.map_cache_entries = state->maps.size();
      snapshot.database_size_bytes = DatabaseSizeBytes(state->config.database_path);
      snapshot.localize_streams = state->localize_streams.load();
      snapshot.open_connections = listener->OpenConnections();
      snapshot.refused_connections = listener->refused_connections();
      snapshot.inflight_upload_bytes = state->upload_bytes.held();
      snapshot.idle_streams_cancelled = state->streams.expired_streams();
      return snapshot;
    }));
  }

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  // Connections come from the Listener (bound without SO_REUSEPORT and
  // bounded), not from a port of gRPC's own.
  std::unique_ptr<grpc::experimental::ExternalConnectionAcceptor> acceptor =
      builder.experimental().AddExternalConnectionAcceptor(
          grpc::ServerBuilder::experimental_type::ExternalConnectionType::FROM_FD, credentials);
  builder.SetMaxReceiveMessageSize(config.max_message_bytes);
  builder.SetMaxSendMessageSize(config.max_message_bytes);
  const ServerLimits& limits = config.limits;
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  builder.AddChannelArgument(GRPC_ARG_MAX_CONCURRENT_STREAMS,
                             static_cast<int>(limits.max_concurrent_streams));
  builder.AddChannelArgument(GRPC_ARG_SERVER_HANDSHAKE_TIMEOUT_MS,
                             static_cast<int>(limits.handshake_timeout_ms));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIME_MS, static_cast<int>(limits.keepalive_time_ms));
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_TIMEOUT_MS,
                             static_cast<int>(limits.keepalive_timeout_ms));
  builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_IDLE_MS,
                             static_cast<int>(limits.connection_idle_timeout_ms));
  builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_AGE_MS,
                             static_cast<int>(limits.connection_max_age_ms));
  builder.AddChannelArgument(GRPC_ARG_MAX_CONNECTION_AGE_GRACE_MS,
                             static_cast<int>(limits.connection_max_age_grace_ms));
  if (config.worker_threads > 0) {
    builder.SetSyncServerOption(grpc::ServerBuilder::SyncServerOption::MAX_POLLERS,
                                config.worker_threads);
  }
  for (auto& service : server->services_) builder.RegisterService(service.get());
  std::vector<std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>> interceptors;
  interceptors.push_back(
      std::make_unique<RequestLogInterceptorFactory>(&state->metrics, &state->auth,
                                                     config.max_message_bytes));
  builder.experimental().SetInterceptorCreators(std::move(interceptors));
  server->server_ = builder.BuildAndStart();
  if (server->server_ == nullptr) {
    server->state_->jobs.Shutdown();
    return absl::UnavailableError(absl::StrCat("cannot start serving ", config.listen_address));
  }
  server->acceptor_ = std::move(acceptor);
  server->port_ = listener->port();
  listener->Start(server->acceptor_.get());
  state->streams.Start();
  state->deferred.Start();
  spdlog::info("flatvpr-server listening on port {} ({}; database {}, {} job thread(s), {}, {})",
               listener->port(), absl::StrJoin(listener->bound_addresses(), ", "),
               config.database_path,
               config.job_threads,
               config.tls_cert_path.empty()           ? "plaintext"
               : config.tls_client_ca_path.empty()    ? "TLS"
                                                      : "mutual TLS",
               state->auth.enabled() ? "API keys required" : "no API keys");
  if (const int metrics_port = state->metrics.port(); metrics_port != 0) {
    spdlog::info("Prometheus metrics at http://{}:{}/metrics",
                 config.metrics_address.substr(0, config.metrics_address.rfind(':')), metrics_port);
  }
  return server;
}

FlatVprServer::~FlatVprServer() { Shutdown(); }

void FlatVprServer::Shutdown(std::chrono::milliseconds grace) {
  std::lock_guard<std::mutex> lock(shutdown_mu_);
  if (shut_down_) return;
  shut_down_ = true;
  if (state_ == nullptr) return;  // Start failed before serving: nothing runs yet
  state_->shutting_down.store(true);
  // No new connections; those open are gRPC's to drain and close.
  if (listener_ != nullptr) listener_->Stop();
  if (server_ != nullptr) {
    if (auto* health = server_->GetHealthCheckService()) health->Shutdown();
    // Stops accepting at once; RPCs still running after the grace period are cancelled.
    server_->Shutdown(std::chrono::system_clock::now() + grace);
  }
  state_->streams.Stop();
  // Before the job pool and the cache that its sampler reads.
  state_->metrics.StopServing();
  // Every job stops at its next check and records itself failed.
  state_->jobs.Shutdown();
  state_->deferred.Stop();
  state_->repository.reset();  // closes the database
  spdlog::info("shut down");
}

void FlatVprServer::Wait() {
  if (server_ != nullptr) server_->Wait();
}

}  // namespace flatvpr::server
