#include "server/adapter_service.h"

#include <set>

#include "absl/strings/str_cat.h"
#include "server/auth.h"
#include "server/job_runner.h"
#include "server/paging.h"
#include "server/proto_convert.h"
#include "proto/status_mapping.h"
#include "server/stored_json.h"

namespace flatvpr::server {

grpc::Status AdapterServiceImpl::TrainAdapter(grpc::ServerContext* context,
                                              const v1::TrainAdapterRequest* request,
                                              v1::TrainAdapterResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "TrainAdapter", &ticket); !admit.ok()) {
    return admit;
  }
  if (request->session_ids().empty()) {
    return ToGrpcStatus(absl::InvalidArgumentError("session_ids is empty"));
  }
  TrainAdapterJob job;
  std::set<int64_t> seen;
  int descriptor_dim = 0;
  int64_t num_frames = 0;
  for (int64_t id : request->session_ids()) {
    if (!seen.insert(id).second) {
      return ToGrpcStatus(absl::InvalidArgumentError(absl::StrCat("session ", id, " is listed twice")));
    }
    absl::StatusOr<storage::SessionInfo> info =
        state_->repository->GetSessionInfo(storage::SessionId{id});
    if (!info.ok()) return ToGrpcStatus(info.status());
    if (descriptor_dim != 0 && info->descriptor_dim != descriptor_dim) {
      return ToGrpcStatus(absl::InvalidArgumentError(
          absl::StrCat("session ", id, " has descriptor dimension ", info->descriptor_dim,
                       ", the first session ", descriptor_dim)));
    }
    descriptor_dim = info->descriptor_dim;
    num_frames += info->num_frames;
    job.session_ids.push_back(info->id);
  }
  absl::StatusOr<TrainingSetup> setup =
      TrainingSetupFromProto(request->parameters(), descriptor_dim);
  if (!setup.ok()) return ToGrpcStatus(setup.status());
  job.plan = *setup;
  job.name = request->name();
  if (absl::Status fits = CheckTrainAdapterMemory(*state_, num_frames, &job); !fits.ok()) {
    return ToGrpcStatus(fits);
  }
  ServerState* state = state_;
  int queue_position = 0;
  absl::StatusOr<storage::JobId> job_id = SubmitJob(
      state_, "train_adapter", *request,
      [state, job](storage::JobId id, const std::atomic<bool>& cancel) {
        RunTrainAdapterJob(state, id, job, cancel);
      },
      &queue_position);
  if (!job_id.ok()) return ToGrpcStatus(job_id.status());
  response->set_job_id(job_id->value);
  response->set_queue_position(queue_position);
  return grpc::Status::OK;
}

void AdapterServiceImpl::ToProto(const storage::AdapterInfo& info, v1::AdapterInfo* out) const {
  out->set_adapter_id(info.id.value);
  out->set_name(info.name);
  FromStoredJson(info.config_json, out->mutable_parameters());
  *out->mutable_config() = out->parameters().adapter();
  out->mutable_config()->set_descriptor_dim(info.descriptor_dim);
  for (storage::SessionId id : info.training_session_ids) out->add_session_ids(id.value);
  FromStoredJson(info.metrics_json, out->mutable_metrics());
  out->set_weights_bytes(info.weights_bytes);
  out->set_created_unix_ms(info.created_at_unix_ms);
  out->set_num_maps(static_cast<int32_t>(info.num_maps));
}

grpc::Status AdapterServiceImpl::ListAdapters(grpc::ServerContext* context,
                                              const v1::ListAdaptersRequest* request,
                                              v1::ListAdaptersResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "ListAdapters", &ticket); !admit.ok()) {
    return admit;
  }
  absl::StatusOr<storage::ListPage> page = PageFromRequest(
      "adapters", /*newest_first=*/false, request->page_size(), request->page_token());
  if (!page.ok()) return ToGrpcStatus(page.status());
  absl::StatusOr<std::vector<storage::AdapterInfo>> adapters =
      state_->repository->ListAdapters(*page);
  if (!adapters.ok()) return ToGrpcStatus(adapters.status());
  PageWriter writer("adapters", *page, state_->config.max_message_bytes);
  for (const storage::AdapterInfo& info : *adapters) {
    v1::AdapterInfo proto;
    ToProto(info, &proto);
    if (!writer.Add(info.id.value, static_cast<int64_t>(proto.ByteSizeLong()))) break;
    *response->add_adapters() = std::move(proto);
  }
  response->set_next_page_token(writer.next_page_token());
  return grpc::Status::OK;
}

grpc::Status AdapterServiceImpl::GetAdapter(grpc::ServerContext* context,
                                            const v1::GetAdapterRequest* request,
                                            v1::AdapterInfo* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "GetAdapter", &ticket); !admit.ok()) {
    return admit;
  }
  absl::StatusOr<storage::AdapterInfo> info =
      state_->repository->GetAdapter(storage::AdapterId{request->adapter_id()});
  if (!info.ok()) return ToGrpcStatus(info.status());
  ToProto(*info, response);
  return grpc::Status::OK;
}

grpc::Status AdapterServiceImpl::DeleteAdapter(grpc::ServerContext* context,
                                               const v1::DeleteAdapterRequest* request,
                                               v1::DeleteAdapterResponse*) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "DeleteAdapter", &ticket); !admit.ok()) {
    return admit;
  }
  return ToGrpcStatus(state_->repository->DeleteAdapter(storage::AdapterId{request->adapter_id()}));
}

}  // namespace flatvpr::server
