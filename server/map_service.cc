#include "server/map_service.h"

#include <spdlog/spdlog.h>

#include <algorithm>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/io/text.h"
#include "core/learn/adapter_codec.h"
#include "core/map/map_codec.h"
#include "server/auth.h"
#include "server/job_runner.h"
#include "server/paging.h"
#include "server/proto_convert.h"
#include "proto/status_mapping.h"
#include "server/stored_json.h"

namespace flatvpr::server {
namespace {

// Largest JSON text an imported file may carry in one metadata field.
constexpr size_t kMaxImportedJsonBytes = 64 << 10;

// Every string of `value` (keys too, recursively) is printable UTF-8 of at
// most `max_bytes`; InvalidArgument naming `where` otherwise.
absl::Status ValidateJsonStrings(const nlohmann::json& value, const std::string& where,
                                 size_t max_bytes) {
  if (value.is_string()) {
    return ValidatePrintableText(where, value.get_ref<const std::string&>(), max_bytes,
                                 /*may_be_empty=*/true);
  }
  if (value.is_object()) {
    for (const auto& [key, item] : value.items()) {
      FLATVPR_RETURN_IF_ERROR(
          ValidatePrintableText(absl::StrCat(where, " key"), key, max_bytes, true));
      FLATVPR_RETURN_IF_ERROR(ValidateJsonStrings(item, absl::StrCat(where, ".", key), max_bytes));
    }
  } else if (value.is_array()) {
    for (size_t i = 0; i < value.size(); ++i) {
      FLATVPR_RETURN_IF_ERROR(
          ValidateJsonStrings(value[i], absl::StrCat(where, "[", i, "]"), max_bytes));
    }
  }
  return absl::OkStatus();
}

// `text` (the field `what` of an imported file) is a JSON object within
// kMaxImportedJsonBytes whose strings are printable and short.
absl::Status ValidateImportedJson(const char* what, const std::string& text) {
  if (text.size() > kMaxImportedJsonBytes) {
    return absl::InvalidArgumentError(absl::StrCat("the map file's ", what, " is ", text.size(),
                                                   " bytes, the limit is ", kMaxImportedJsonBytes));
  }
  const nlohmann::json json = nlohmann::json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (json.is_discarded() || !json.is_object()) {
    return absl::InvalidArgumentError(
        absl::StrCat("the map file's ", what, " is not a JSON object"));
  }
  return ValidateJsonStrings(json, absl::StrCat("the map file's ", what), 4096);
}

// A BUILDING map whose job has ended in this process while its map's state
// could not be written (a full disk: deferred_writes.h retries it) is
// reported as what it is: FAILED, with the job's reason.
void ReportEndedBuild(const JobTracker& tracker, v1::MapInfo* info) {
  if (info->state() != v1::MAP_STATE_BUILDING) return;
  const std::optional<JobProgress> job = tracker.FindByMap(info->map_id());
  if (!job.has_value() || !storage::IsTerminal(job->state)) return;
  info->set_state(v1::MAP_STATE_FAILED);
  info->set_error(absl::StrCat("build job ", job->job_id, " ", JobStateName(job->state), ": ",
                               job->message, " (not yet recorded in the database)"));
}

}  // namespace

absl::Status ValidateImportedMetadata(const map::MapFileContents& contents) {
  FLATVPR_RETURN_IF_ERROR(ValidateImportedJson("provenance", contents.provenance_json));
  FLATVPR_RETURN_IF_ERROR(ValidateImportedJson("build parameters", contents.build_parameters_json));
  const nlohmann::json provenance = nlohmann::json::parse(contents.provenance_json);
  if (provenance.contains("session_name")) {
    if (!provenance["session_name"].is_string()) {
      return absl::InvalidArgumentError("the map file's provenance.session_name is not a string");
    }
    FLATVPR_RETURN_IF_ERROR(ValidatePrintableText(
        "the map file's provenance.session_name",
        provenance["session_name"].get_ref<const std::string&>(), storage::kMaxNameBytes,
        /*may_be_empty=*/true));
  }
  v1::MapParameters parameters;
  if (!FromStoredJson(contents.build_parameters_json, &parameters)) {
    return absl::InvalidArgumentError(
        "the map file's build parameters are not MapParameters JSON");
  }
  absl::StatusOr<learn::DecodedAdapter> adapter =
      learn::DecodeAdapter(contents.adapter_bytes, contents.sparse_map.descriptor_dim());
  // An adapter of a newer format, like a map of one: this server cannot read it yet.
  if (absl::IsFailedPrecondition(adapter.status())) return adapter.status();
  if (adapter.ok() && !adapter->info.build_parameters_json.empty()) {
    FLATVPR_RETURN_IF_ERROR(
        ValidateImportedJson("adapter parameters", adapter->info.build_parameters_json));
  }
  return absl::OkStatus();
}

grpc::Status MapServiceImpl::BuildMap(grpc::ServerContext* context,
                                      const v1::BuildMapRequest* request,
                                      v1::BuildMapResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "BuildMap", &ticket); !admit.ok()) {
    return admit;
  }
  absl::StatusOr<storage::SessionInfo> session =
      state_->repository->GetSessionInfo(storage::SessionId{request->session_id()});
  if (!session.ok()) return ToGrpcStatus(session.status());
  absl::StatusOr<MapBuildSetup> setup = MapBuildSetupFromProto(*request);
  if (!setup.ok()) return ToGrpcStatus(setup.status());
  BuildMapJob job;
  job.session_id = session->id;
  int64_t num_frames = session->num_frames;
  job.anchor_spacing_m = setup->anchor_spacing_m;
  job.polyline_tolerance_m = setup->polyline_tolerance_m;
  job.em = setup->em;
  job.fitted_anchors = setup->fitted_anchors;
  job.metric = setup->metric;
  job.anchors = setup->anchors;
  job.anchor_storage = setup->anchor_storage;
  job.knots = setup->knots;
  if (job.knots.has_value()) {
    for (const int64_t id : job.knots->codebook_session_ids) {
      absl::StatusOr<storage::SessionInfo> source =
          state_->repository->GetSessionInfo(storage::SessionId{id});
      if (!source.ok()) return ToGrpcStatus(source.status());
      if (source->descriptor_dim != session->descriptor_dim) {
        return ToGrpcStatus(absl::InvalidArgumentError(
            absl::StrCat("knots.codebook_session_ids: session ", id, " has descriptor dimension ",
                         source->descriptor_dim, ", session ", session->id.value, " ",
                         session->descriptor_dim)));
      }
      num_frames += source->num_frames;
    }
  }
  if (job.knots.has_value() && (session->descriptor_dim % job.knots->code_bytes != 0 ||
                                job.knots->code_bytes > session->descriptor_dim)) {
    return ToGrpcStatus(absl::InvalidArgumentError(
        absl::StrCat("knots.code_bytes ", job.knots->code_bytes, " must divide the session's D = ",
                     session->descriptor_dim)));
  }
  // Another session the build reads: it exists and has the map's D.
  const auto other_session = [&](int64_t id, const char* role,
                                 std::vector<storage::SessionId>* into) -> absl::Status {
    absl::StatusOr<storage::SessionInfo> other =
        state_->repository->GetSessionInfo(storage::SessionId{id});
    if (!other.ok()) return other.status();
    if (other->descriptor_dim != session->descriptor_dim) {
      return absl::InvalidArgumentError(absl::StrCat(
          role, " session ", id, " has descriptor dimension ", other->descriptor_dim,
          ", session ", session->id.value, " ", session->descriptor_dim));
    }
    into->push_back(other->id);
    num_frames += other->num_frames;
    return absl::OkStatus();
  };
  for (int64_t id : setup->traversal_session_ids) {
    if (!request->has_train()) {
      return ToGrpcStatus(absl::InvalidArgumentError(
          "anchors.traversal_session_ids need training parameters (train): the EM loop trains "
          "on them"));
    }
    if (absl::Status s = other_session(id, "traversal", &job.traversal_session_ids); !s.ok()) {
      return ToGrpcStatus(s);
    }
  }
  for (const int64_t id : setup->calibration_session_ids) {
    if (absl::Status s = other_session(id, "calibration", &job.calibration_session_ids);
        !s.ok()) {
      return ToGrpcStatus(s);
    }
  }
  job.name = request->name();
  int adapter_hidden_dim = 0;
  if (request->has_adapter_id()) {
    absl::StatusOr<storage::AdapterInfo> adapter =
        state_->repository->GetAdapter(storage::AdapterId{request->adapter_id()});
    if (!adapter.ok()) return ToGrpcStatus(adapter.status());
    if (adapter->descriptor_dim != session->descriptor_dim) {
      return ToGrpcStatus(absl::InvalidArgumentError(absl::StrCat(
          "adapter ", adapter->id.value, " has descriptor dimension ", adapter->descriptor_dim,
          ", session ", session->id.value, " ", session->descriptor_dim)));
    }
    job.adapter_id = adapter->id;
    v1::TrainingParameters stored;
    FromStoredJson(adapter->config_json, &stored);
    adapter_hidden_dim = stored.adapter().has_hidden_dim() ? stored.adapter().hidden_dim()
                                                           : learn::AdapterConfig{}.hidden_dim;
  } else if (request->has_train()) {
    absl::StatusOr<TrainingSetup> train =
        TrainingSetupFromProto(request->train(), session->descriptor_dim);
    if (!train.ok()) return ToGrpcStatus(train.status());
    job.train = *train;
  } else if (request->identity_adapter()) {
    if (job.em.has_value()) {
      return ToGrpcStatus(absl::InvalidArgumentError(
          "EM anchors train an adapter: they exclude identity_adapter"));
    }
    job.identity_adapter = true;
  } else {
    return ToGrpcStatus(absl::InvalidArgumentError(
        "BuildMap needs an adapter_id, training parameters or identity_adapter"));
  }
  if (absl::Status fits = CheckBuildMapMemory(*state_, num_frames, session->descriptor_dim,
                                              adapter_hidden_dim, &job);
      !fits.ok()) {
    return ToGrpcStatus(fits);
  }
  // The map's id is reserved now (state BUILDING); the job completes or
  // fails it.
  storage::MapReservation reservation;
  reservation.name = job.name.empty() ? session->name : job.name;
  reservation.source_session_id = session->id;
  reservation.adapter_id = job.adapter_id;
  reservation.descriptor_dim = session->descriptor_dim;
  v1::MapParameters parameters;
  parameters.set_anchor_spacing_m(job.anchor_spacing_m);
  parameters.set_polyline_tolerance_m(job.polyline_tolerance_m);
  parameters.set_descriptor_dim(session->descriptor_dim);
  *parameters.mutable_anchors() = job.anchors;
  parameters.mutable_anchors()->set_values(job.fitted_anchors ? v1::ANCHOR_VALUES_FITTED
                                                              : v1::ANCHOR_VALUES_SAMPLED);
  parameters.mutable_anchors()->set_fitted_anchors(job.fitted_anchors);  // for older clients
  parameters.set_anchor_storage(FloatStorageToProto(job.anchor_storage));
  if (job.metric.has_value()) parameters.set_metric(MetricToProto(*job.metric));
  if (job.knots.has_value()) {
    parameters.mutable_knots()->set_spacing_m(job.knots->spacing_m);
    parameters.mutable_knots()->set_code_bytes(job.knots->code_bytes);
    for (const int64_t id : job.knots->codebook_session_ids) {
      parameters.mutable_knots()->add_codebook_session_ids(id);
    }
  }
  reservation.params_json = ToStoredJson(parameters);
  reservation.provenance_json =
      nlohmann::json{{"session_id", session->id.value}, {"session_name", session->name}}.dump();
  absl::StatusOr<storage::Repository::ReservedBuild> reserved =
      state_->repository->ReserveMapBuild(reservation, "build_map", ToStoredJson(*request));
  if (!reserved.ok()) return ToGrpcStatus(reserved.status());
  job.map_id = reserved->map_id;
  ServerState* state = state_;
  int queue_position = 0;
  if (absl::Status submitted = SubmitStoredJob(
          state_, "build_map", reserved->job_id, reserved->map_id,
          [state, job](storage::JobId id, const std::atomic<bool>& cancel) {
            RunBuildMapJob(state, id, job, cancel);
          },
          &queue_position);
      !submitted.ok()) {
    return ToGrpcStatus(submitted);
  }
  response->set_job_id(reserved->job_id.value);
  response->set_map_id(reserved->map_id.value);
  response->set_queue_position(queue_position);
  return grpc::Status::OK;
}

void MapServiceImpl::ToProto(const storage::MapInfo& info, v1::MapInfo* out) {
  out->set_map_id(info.id.value);
  out->set_name(info.name);
  switch (info.state) {
    case storage::MapState::kBuilding:
      out->set_state(v1::MAP_STATE_BUILDING);
      break;
    case storage::MapState::kReady:
      out->set_state(v1::MAP_STATE_READY);
      break;
    case storage::MapState::kFailed:
      out->set_state(v1::MAP_STATE_FAILED);
      break;
  }
  out->set_error(info.error);
  FromStoredJson(info.params_json, out->mutable_parameters());
  out->mutable_parameters()->set_descriptor_dim(info.descriptor_dim);
  // Maps built before the metric was stored rank by L2 (map file versions 1, 2).
  if (info.state == storage::MapState::kReady &&
      out->parameters().metric() == v1::METRIC_UNSPECIFIED) {
    out->mutable_parameters()->set_metric(v1::METRIC_L2);
  }
  out->set_num_anchors(static_cast<int32_t>(info.num_anchors));
  out->set_storage_bytes(info.storage_bytes);
  FromStoredJson(info.metrics_json, out->mutable_metrics());
  out->set_session_id(info.source_session_id.has_value() ? info.source_session_id->value : 0);
  out->set_adapter_id(info.adapter_id.value);
  out->set_created_unix_ms(info.created_at_unix_ms);
  const nlohmann::json provenance = nlohmann::json::parse(info.provenance_json, nullptr, false);
  if (provenance.is_object()) {
    if (provenance.contains("session_name") && provenance["session_name"].is_string()) {
      out->set_session_name(provenance["session_name"].get<std::string>());
    }
    if (provenance.contains("job_id") && provenance["job_id"].is_number_integer()) {
      out->set_job_id(provenance["job_id"].get<int64_t>());
    }
  }
  out->set_num_polyline_points(static_cast<int32_t>(info.num_polyline_points));
  out->set_length_m(info.route_length_m);
}

grpc::Status MapServiceImpl::ListMaps(grpc::ServerContext* context,
                                      const v1::ListMapsRequest* request,
                                      v1::ListMapsResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "ListMaps", &ticket); !admit.ok()) {
    return admit;
  }
  absl::StatusOr<storage::ListPage> page = PageFromRequest(
      "maps", /*newest_first=*/false, request->page_size(), request->page_token());
  if (!page.ok()) return ToGrpcStatus(page.status());
  absl::StatusOr<std::vector<storage::MapInfo>> maps = state_->repository->ListMaps(*page);
  if (!maps.ok()) return ToGrpcStatus(maps.status());
  PageWriter writer("maps", *page, state_->config.max_message_bytes);
  for (const storage::MapInfo& info : *maps) {
    v1::MapInfo proto;
    ToProto(info, &proto);
    ReportEndedBuild(state_->tracker, &proto);
    if (!writer.Add(info.id.value, static_cast<int64_t>(proto.ByteSizeLong()))) break;
    *response->add_maps() = std::move(proto);
  }
  response->set_next_page_token(writer.next_page_token());
  return grpc::Status::OK;
}

grpc::Status MapServiceImpl::GetMap(grpc::ServerContext* context,
                                    const v1::GetMapRequest* request, v1::MapInfo* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "GetMap", &ticket); !admit.ok()) {
    return admit;
  }
  absl::StatusOr<storage::MapInfo> info =
      state_->repository->GetMapInfo(storage::MapId{request->map_id()});
  if (!info.ok()) return ToGrpcStatus(info.status());
  ToProto(*info, response);
  ReportEndedBuild(state_->tracker, response);
  return grpc::Status::OK;
}

grpc::Status MapServiceImpl::DeleteMap(grpc::ServerContext* context,
                                       const v1::DeleteMapRequest* request,
                                       v1::DeleteMapResponse*) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "DeleteMap", &ticket); !admit.ok()) {
    return admit;
  }
  const absl::Status deleted = state_->repository->DeleteMap(storage::MapId{request->map_id()});
  if (deleted.ok()) state_->maps.Erase(request->map_id());
  return ToGrpcStatus(deleted);
}

grpc::Status MapServiceImpl::ExportMap(grpc::ServerContext* context,
                                       const v1::ExportMapRequest* request,
                                       grpc::ServerWriter<v1::MapFileChunk>* writer) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "ExportMap", &ticket); !admit.ok()) {
    return admit;
  }
  absl::StatusOr<std::string> file =
      state_->repository->ExportMapFile(storage::MapId{request->map_id()});
  if (!file.ok()) return ToGrpcStatus(file.status());
  // Chunks of 1 MiB, or half the message limit when that is smaller.
  const size_t chunk_bytes =
      std::min(kMapFileChunkBytes, static_cast<size_t>(state_->config.max_message_bytes / 2));
  for (size_t offset = 0; offset < file->size() || offset == 0; offset += chunk_bytes) {
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
    v1::MapFileChunk chunk;
    if (offset == 0) chunk.set_total_bytes(static_cast<int64_t>(file->size()));
    chunk.set_data(file->substr(offset, chunk_bytes));
    if (!writer->Write(chunk)) return grpc::Status(grpc::StatusCode::CANCELLED, "client went away");
    if (file->empty()) break;
  }
  return grpc::Status::OK;
}

grpc::Status MapServiceImpl::ImportMap(grpc::ServerContext* context,
                                       grpc::ServerReader<v1::MapFileChunk>* reader,
                                       v1::ImportMapResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "ImportMap", &ticket); !admit.ok()) {
    return admit;
  }
  const uint64_t max_bytes = static_cast<uint64_t>(state_->config.limits.max_import_map_bytes);
  // The file grows with the chunks that arrive (never by the declared
  // total_bytes), charged to the server's upload budget; a client that goes
  // quiet is cut off by the stream watchdog.
  StreamWatchdog::Watch watch = state_->streams.Register(context);
  ByteBudget::Reservation held = state_->upload_bytes.Open();
  std::string file;
  std::string name;
  v1::MapFileChunk chunk;
  bool first = true;
  while (reader->Read(&chunk)) {
    watch.Touch();
    if (first) {
      name = chunk.name();
      if (chunk.total_bytes() < 0) {
        return ToGrpcStatus(absl::InvalidArgumentError(
            absl::StrCat("total_bytes must be >= 0 (0: unknown), got ", chunk.total_bytes())));
      }
      if (static_cast<uint64_t>(chunk.total_bytes()) > max_bytes) {
        return ToGrpcStatus(absl::ResourceExhaustedError(
            absl::StrCat("map file of ", chunk.total_bytes(), " bytes exceeds max_import_map_bytes ",
                         max_bytes)));
      }
      first = false;
    }
    if (file.size() + chunk.data().size() > max_bytes) {
      return ToGrpcStatus(absl::ResourceExhaustedError(
          absl::StrCat("map file exceeds max_import_map_bytes ", max_bytes)));
    }
    file += chunk.data();
    if (absl::Status budget = held.GrowTo(static_cast<int64_t>(file.capacity())); !budget.ok()) {
      return ToGrpcStatus(budget);
    }
  }
  watch.Pause();  // storing: the client waits for the answer, it is not idle
  if (context->IsCancelled()) {
    return grpc::Status(grpc::StatusCode::CANCELLED,
                        watch.expired() ? absl::StrCat("import idle for ",
                                                       state_->streams.idle_timeout().count(),
                                                       " ms (stream_idle_timeout_ms); nothing stored")
                                        : std::string("import cancelled; nothing stored"));
  }
  if (file.empty()) {
    return ToGrpcStatus(absl::InvalidArgumentError(
        "empty map file (or its first chunk could not be parsed: a malformed message, or a name "
        "that is not valid UTF-8)"));
  }
  // Decoding and storing hold about two more copies of the file.
  if (absl::Status budget = held.GrowTo(static_cast<int64_t>(file.capacity() + 2 * file.size()));
      !budget.ok()) {
    return ToGrpcStatus(budget);
  }
  // Decoded here first so that a damaged file answers DATA_LOSS and one of
  // a newer format FAILED_PRECONDITION (storage reports every undecodable
  // file as InvalidArgument).
  absl::StatusOr<map::MapFileContents> decoded = map::DecodeMapFile(file);
  if (!decoded.ok()) return ToGrpcStatus(decoded.status());
  if (absl::Status valid = ValidateImportedMetadata(*decoded); !valid.ok()) {
    return ToGrpcStatus(valid);
  }
  absl::StatusOr<storage::ImportedMap> imported =
      state_->repository->ImportMap(name.empty() ? "imported map" : name, file);
  if (!imported.ok()) return ToGrpcStatus(imported.status());
  response->set_map_id(imported->map_id.value);
  response->set_adapter_id(imported->adapter_id.value);
  return grpc::Status::OK;
}

}  // namespace flatvpr::server
