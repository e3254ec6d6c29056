#include "server/job_service.h"

#include <chrono>
#include <thread>

#include "server/auth.h"
#include "server/job_runner.h"
#include "server/paging.h"
#include "proto/status_mapping.h"
#include "server/stored_json.h"

namespace flatvpr::server {
namespace {

bool IsTerminal(v1::JobState state) {
  return state == v1::JOB_STATE_SUCCEEDED || state == v1::JOB_STATE_FAILED ||
         state == v1::JOB_STATE_CANCELLED;
}

}  // namespace

void JobRecordToProto(const storage::JobRecord& record, v1::JobProgress* out) {
  FromStoredJson(record.progress_json, out);
  out->set_job_id(record.id.value);
  out->set_kind(record.kind == "train_adapter" ? v1::JOB_KIND_TRAIN_ADAPTER
                                               : v1::JOB_KIND_BUILD_MAP);
  switch (record.state) {
    case storage::JobState::kQueued:
      out->set_state(v1::JOB_STATE_QUEUED);
      break;
    case storage::JobState::kRunning:
      out->set_state(v1::JOB_STATE_RUNNING);
      break;
    case storage::JobState::kSucceeded:
      out->set_state(v1::JOB_STATE_SUCCEEDED);
      break;
    case storage::JobState::kFailed:
      out->set_state(v1::JOB_STATE_FAILED);
      if (out->status_code() == 0) out->set_status_code(grpc::StatusCode::ABORTED);
      break;
    case storage::JobState::kCancelled:
      out->set_state(v1::JOB_STATE_CANCELLED);
      break;
  }
  if (record.adapter_id) out->set_adapter_id(record.adapter_id->value);
  if (record.state == storage::JobState::kSucceeded) {
    out->set_result_id(record.kind == "train_adapter"
                           ? (record.adapter_id ? record.adapter_id->value : 0)
                           : (record.map_id ? record.map_id->value : 0));
  }
  if (!record.message.empty()) out->set_message(record.message);
  out->set_created_unix_ms(record.created_at_unix_ms);
  if (IsTerminal(out->state())) out->set_finished_unix_ms(record.updated_at_unix_ms);
}

absl::Status JobServiceImpl::Snapshot(int64_t job_id, v1::JobProgress* out) const {
  if (auto live = state_->tracker.Get(job_id)) {
    JobProgressToProto(*live, out);
    if (out->state() == v1::JOB_STATE_QUEUED) {
      out->set_queue_position(state_->jobs.QueuePosition(job_id));
    }
    return absl::OkStatus();
  }
  absl::StatusOr<storage::JobRecord> record = state_->repository->GetJob(storage::JobId{job_id});
  if (!record.ok()) return record.status();
  JobRecordToProto(*record, out);
  return absl::OkStatus();
}

grpc::Status JobServiceImpl::WatchJob(grpc::ServerContext* context,
                                      const v1::WatchJobRequest* request,
                                      grpc::ServerWriter<v1::JobProgress>* writer) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "WatchJob", &ticket); !admit.ok()) {
    return admit;
  }
  const int64_t job_id = request->job_id();
  v1::JobProgress progress;
  if (absl::Status status = Snapshot(job_id, &progress); !status.ok()) return ToGrpcStatus(status);
  if (!writer->Write(progress)) return grpc::Status(grpc::StatusCode::CANCELLED, "client went away");
  int64_t version = 0;
  if (auto live = state_->tracker.Get(job_id)) version = live->version;
  while (!IsTerminal(progress.state())) {
    if (context->IsCancelled()) {
      const bool expired = context->deadline() <= std::chrono::system_clock::now();
      return grpc::Status(expired ? grpc::StatusCode::DEADLINE_EXCEEDED : grpc::StatusCode::CANCELLED,
                          "watch ended before the job finished (the job goes on)");
    }
    auto live = state_->tracker.WaitForUpdate(
        job_id, version, std::chrono::steady_clock::now() + std::chrono::milliseconds(200));
    if (!live.has_value()) {
      // No longer live (e.g. it never started in this process): the stored record.
      if (absl::Status status = Snapshot(job_id, &progress); !status.ok()) {
        return ToGrpcStatus(status);
      }
      if (!IsTerminal(progress.state()) && state_->shutting_down.load()) {
        return grpc::Status(grpc::StatusCode::UNAVAILABLE, "the server is shutting down");
      }
      if (!writer->Write(progress)) break;
      if (!IsTerminal(progress.state())) std::this_thread::sleep_for(std::chrono::milliseconds(200));
      continue;
    }
    if (live->version == version) {
      // Nothing new but the queue: a waiting job moves up as others start.
      if (progress.state() != v1::JOB_STATE_QUEUED) continue;
      const int position = state_->jobs.QueuePosition(job_id);
      if (position == 0 || position == progress.queue_position()) continue;
      progress.set_queue_position(position);
      if (!writer->Write(progress)) {
        return grpc::Status(grpc::StatusCode::CANCELLED, "client went away");
      }
      continue;
    }
    version = live->version;
    progress.Clear();
    JobProgressToProto(*live, &progress);
    if (progress.state() == v1::JOB_STATE_QUEUED) {
      progress.set_queue_position(state_->jobs.QueuePosition(job_id));
    }
    if (!writer->Write(progress)) {
      return grpc::Status(grpc::StatusCode::CANCELLED, "client went away");
    }
  }
  return grpc::Status::OK;
}

grpc::Status JobServiceImpl::CancelJob(grpc::ServerContext* context,
                                       const v1::CancelJobRequest* request,
                                       v1::JobProgress* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "CancelJob", &ticket); !admit.ok()) {
    return admit;
  }
  // A queued job is cancelled at once; a running one stops at its next epoch
  // boundary; a finished or unknown one is left as it is.
  if (state_->jobs.Cancel(request->job_id()) == JobPool::CancelOutcome::kDequeued) {
    RecordCancelledBeforeStart(state_, storage::JobId{request->job_id()});
  }
  return ToGrpcStatus(Snapshot(request->job_id(), response));
}

grpc::Status JobServiceImpl::GetJob(grpc::ServerContext* context, const v1::GetJobRequest* request,
                                    v1::JobProgress* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "GetJob", &ticket); !admit.ok()) {
    return admit;
  }
  return ToGrpcStatus(Snapshot(request->job_id(), response));
}

grpc::Status JobServiceImpl::ListJobs(grpc::ServerContext* context,
                                      const v1::ListJobsRequest* request,
                                      v1::ListJobsResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "ListJobs", &ticket); !admit.ok()) {
    return admit;
  }
  absl::StatusOr<storage::ListPage> page = PageFromRequest(
      "jobs", /*newest_first=*/true, request->page_size(), request->page_token());
  if (!page.ok()) return ToGrpcStatus(page.status());
  absl::StatusOr<std::vector<storage::JobRecord>> jobs = state_->repository->ListJobs(*page);
  if (!jobs.ok()) return ToGrpcStatus(jobs.status());
  PageWriter writer("jobs", *page, state_->config.max_message_bytes);
  for (const storage::JobRecord& record : *jobs) {
    // A job of this process reports its live progress, as GetJob does.
    v1::JobProgress proto;
    if (auto live = state_->tracker.Get(record.id.value)) {
      JobProgressToProto(*live, &proto);
      if (proto.state() == v1::JOB_STATE_QUEUED) {
        proto.set_queue_position(state_->jobs.QueuePosition(record.id.value));
      }
    } else {
      JobRecordToProto(record, &proto);
    }
    if (!writer.Add(record.id.value, static_cast<int64_t>(proto.ByteSizeLong()))) break;
    *response->add_jobs() = std::move(proto);
  }
  response->set_next_page_token(writer.next_page_token());
  return grpc::Status::OK;
}

}  // namespace flatvpr::server
