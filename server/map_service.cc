#include "server/map_service.h"

#include <spdlog/spdlog.h>

#include <algorithm>

#include <nlohmann/json.hpp>

#include "absl/strings/str_cat.h"
#include "core/map/map_codec.h"
#include "server/auth.h"
#include "server/job_runner.h"
#include "server/proto_convert.h"
#include "proto/status_mapping.h"
#include "server/stored_json.h"

namespace flatvpr::server {

grpc::Status MapServiceImpl::BuildMap(grpc::ServerContext* context,
                                      const v1::BuildMapRequest* request,
                                      v1::BuildMapResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, Role::kWrite, "BuildMap", CallKind::kUnary, &ticket);
      !admit.ok()) {
    return admit;
  }
  absl::StatusOr<storage::SessionInfo> session =
      state_->repository->GetSessionInfo(storage::SessionId{request->session_id()});
  if (!session.ok()) return ToGrpcStatus(session.status());
  absl::StatusOr<MapBuildSetup> setup = MapBuildSetupFromProto(*request);
  if (!setup.ok()) return ToGrpcStatus(setup.status());
  BuildMapJob job;
  job.session_id = session->id;
  job.anchor_spacing_m = setup->anchor_spacing_m;
  job.polyline_tolerance_m = setup->polyline_tolerance_m;
  job.em = setup->em;
  job.fitted_anchors = setup->fitted_anchors;
  job.anchors = setup->anchors;
  job.anchor_storage = setup->anchor_storage;
  for (int64_t id : setup->traversal_session_ids) {
    if (!request->has_train()) {
      return ToGrpcStatus(absl::InvalidArgumentError(
          "anchors.traversal_session_ids need training parameters (train): the EM loop trains "
          "on them"));
    }
    absl::StatusOr<storage::SessionInfo> other =
        state_->repository->GetSessionInfo(storage::SessionId{id});
    if (!other.ok()) return ToGrpcStatus(other.status());
    if (other->descriptor_dim != session->descriptor_dim) {
      return ToGrpcStatus(absl::InvalidArgumentError(
          absl::StrCat("traversal session ", id, " has descriptor dimension ",
                       other->descriptor_dim, ", session ", session->id.value, " ",
                       session->descriptor_dim)));
    }
    job.traversal_session_ids.push_back(other->id);
  }
  job.name = request->name();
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
  } else if (request->has_train()) {
    absl::StatusOr<TrainingSetup> train =
        TrainingSetupFromProto(request->train(), session->descriptor_dim);
    if (!train.ok()) return ToGrpcStatus(train.status());
    job.train = *train;
  } else {
    return ToGrpcStatus(
        absl::InvalidArgumentError("BuildMap needs an adapter_id or training parameters"));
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
  parameters.set_anchor_storage(FloatStorageToProto(job.anchor_storage));
  reservation.params_json = ToStoredJson(parameters);
  reservation.provenance_json =
      nlohmann::json{{"session_id", session->id.value}, {"session_name", session->name}}.dump();
  absl::StatusOr<storage::MapId> map_id = state_->repository->ReserveMap(reservation);
  if (!map_id.ok()) return ToGrpcStatus(map_id.status());
  job.map_id = *map_id;
  ServerState* state = state_;
  int queue_position = 0;
  absl::StatusOr<storage::JobId> job_id = SubmitJob(
      state_, "build_map", *request,
      [state, job](storage::JobId id, const std::atomic<bool>& cancel) {
        RunBuildMapJob(state, id, job, cancel);
      },
      *map_id, &queue_position);
  if (!job_id.ok()) return ToGrpcStatus(job_id.status());
  response->set_job_id(job_id->value);
  response->set_map_id(map_id->value);
  response->set_queue_position(queue_position);
  return grpc::Status::OK;
}

absl::Status MapServiceImpl::ToProto(const storage::MapInfo& info, v1::MapInfo* out) const {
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
  // Polyline figures need the map itself: from the query cache when loaded.
  if (info.state != storage::MapState::kReady) return absl::OkStatus();
  absl::StatusOr<map::MapFileContents> contents = state_->repository->LoadMap(info.id);
  if (!contents.ok()) return contents.status();
  const map::Route& polyline = contents->sparse_map.polyline();
  out->set_num_polyline_points(polyline.num_vertices());
  out->set_length_m(contents->sparse_map.end_arc_length_m() -
                    contents->sparse_map.start_arc_length_m());
  return absl::OkStatus();
}

grpc::Status MapServiceImpl::ListMaps(grpc::ServerContext* context, const v1::ListMapsRequest*,
                                      v1::ListMapsResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, Role::kRead, "ListMaps", CallKind::kUnary, &ticket);
      !admit.ok()) {
    return admit;
  }
  absl::StatusOr<std::vector<storage::MapInfo>> maps = state_->repository->ListMaps();
  if (!maps.ok()) return ToGrpcStatus(maps.status());
  for (const storage::MapInfo& info : *maps) {
    const absl::Status status = ToProto(info, response->add_maps());
    // A map deleted between the listing and the read of its file is gone:
    // leave it out rather than fail the whole list (seen under the soak).
    if (absl::IsNotFound(status)) {
      response->mutable_maps()->RemoveLast();
      continue;
    }
    // Any other failure to read one map's file (e.g. a state change racing
    // the listing) leaves that entry without its polyline figures.
    if (!status.ok()) spdlog::warn("ListMaps: map {}: {}", info.id.value, status.ToString());
  }
  return grpc::Status::OK;
}

grpc::Status MapServiceImpl::GetMap(grpc::ServerContext* context,
                                    const v1::GetMapRequest* request, v1::MapInfo* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, Role::kRead, "GetMap", CallKind::kUnary, &ticket);
      !admit.ok()) {
    return admit;
  }
  absl::StatusOr<storage::MapInfo> info =
      state_->repository->GetMapInfo(storage::MapId{request->map_id()});
  if (!info.ok()) return ToGrpcStatus(info.status());
  return ToGrpcStatus(ToProto(*info, response));
}

grpc::Status MapServiceImpl::DeleteMap(grpc::ServerContext* context,
                                       const v1::DeleteMapRequest* request,
                                       v1::DeleteMapResponse*) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, Role::kWrite, "DeleteMap", CallKind::kUnary, &ticket);
      !admit.ok()) {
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
  if (grpc::Status admit = state_->Admit(*context, Role::kRead, "ExportMap", CallKind::kStream, &ticket);
      !admit.ok()) {
    return admit;
  }
  absl::StatusOr<std::string> file =
      state_->repository->ExportMapFile(storage::MapId{request->map_id()});
  if (!file.ok()) return ToGrpcStatus(file.status());
  for (size_t offset = 0; offset < file->size() || offset == 0; offset += kMapFileChunkBytes) {
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
    v1::MapFileChunk chunk;
    if (offset == 0) chunk.set_total_bytes(static_cast<int64_t>(file->size()));
    chunk.set_data(file->substr(offset, kMapFileChunkBytes));
    if (!writer->Write(chunk)) return grpc::Status(grpc::StatusCode::CANCELLED, "client went away");
    if (file->empty()) break;
  }
  return grpc::Status::OK;
}

grpc::Status MapServiceImpl::ImportMap(grpc::ServerContext* context,
                                       grpc::ServerReader<v1::MapFileChunk>* reader,
                                       v1::ImportMapResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, Role::kWrite, "ImportMap", CallKind::kStream, &ticket);
      !admit.ok()) {
    return admit;
  }
  const uint64_t max_bytes = static_cast<uint64_t>(state_->config.limits.max_import_map_bytes);
  std::string file;
  std::string name;
  v1::MapFileChunk chunk;
  bool first = true;
  while (reader->Read(&chunk)) {
    if (first) {
      name = chunk.name();
      if (chunk.total_bytes() < 0 || static_cast<uint64_t>(chunk.total_bytes()) > max_bytes) {
        return ToGrpcStatus(absl::ResourceExhaustedError(
            absl::StrCat("map file of ", chunk.total_bytes(), " bytes exceeds max_import_map_bytes ",
                         max_bytes)));
      }
      file.reserve(static_cast<size_t>(chunk.total_bytes()));
      first = false;
    }
    if (file.size() + chunk.data().size() > max_bytes) {
      return ToGrpcStatus(absl::ResourceExhaustedError(
          absl::StrCat("map file exceeds max_import_map_bytes ", max_bytes)));
    }
    file += chunk.data();
  }
  if (context->IsCancelled()) {
    return grpc::Status(grpc::StatusCode::CANCELLED, "import cancelled; nothing stored");
  }
  if (file.empty()) {
    return ToGrpcStatus(absl::InvalidArgumentError(
        "empty map file (or its first chunk could not be parsed: a malformed message, or a name "
        "that is not valid UTF-8)"));
  }
  // Decoded here first so that a damaged file answers DATA_LOSS (storage
  // reports every undecodable file as InvalidArgument).
  absl::StatusOr<map::MapFileContents> decoded = map::DecodeMapFile(file);
  if (!decoded.ok()) {
    if (decoded.status().code() == absl::StatusCode::kFailedPrecondition) {
      return ToGrpcStatus(absl::InvalidArgumentError(decoded.status().message()));
    }
    return ToGrpcStatus(decoded.status());
  }
  absl::StatusOr<storage::ImportedMap> imported =
      state_->repository->ImportMap(name.empty() ? "imported map" : name, file);
  if (!imported.ok()) return ToGrpcStatus(imported.status());
  response->set_map_id(imported->map_id.value);
  response->set_adapter_id(imported->adapter_id.value);
  return grpc::Status::OK;
}

}  // namespace flatvpr::server
