// flatvpr.v1.JobService: follow (server stream), cancel, get and list jobs. Live
// jobs of this process come from the JobTracker; jobs of an earlier process
// (finished, or failed by the restart) from storage.
//
// WatchJob polls the tracker in short waits so that a client's cancellation
// or deadline and server shutdown end the stream promptly; ending the
// stream never cancels the job.
//
// Thread-safety: handlers run concurrently; shared state is in ServerState.
#ifndef FLATVPR_SERVER_JOB_SERVICE_H_
#define FLATVPR_SERVER_JOB_SERVICE_H_

#include "flatvpr/v1/jobs.grpc.pb.h"
#include "server/server_state.h"

namespace flatvpr::server {

class JobServiceImpl final : public v1::JobService::Service {
 public:
  explicit JobServiceImpl(ServerState* state) : state_(state) {}

  grpc::Status WatchJob(grpc::ServerContext* context, const v1::WatchJobRequest* request,
                        grpc::ServerWriter<v1::JobProgress>* writer) override;
  grpc::Status CancelJob(grpc::ServerContext* context, const v1::CancelJobRequest* request,
                         v1::JobProgress* response) override;
  grpc::Status GetJob(grpc::ServerContext* context, const v1::GetJobRequest* request,
                      v1::JobProgress* response) override;
  grpc::Status ListJobs(grpc::ServerContext* context, const v1::ListJobsRequest* request,
                        v1::ListJobsResponse* response) override;

 private:
  // The latest snapshot of a job: live, else stored. NotFound when neither.
  absl::Status Snapshot(int64_t job_id, v1::JobProgress* out) const;

  ServerState* state_;
};

// A stored job record as the API reports it.
void JobRecordToProto(const storage::JobRecord& record, v1::JobProgress* out);

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_JOB_SERVICE_H_
