// One bidirectional gRPC call driven as request/response pairs: write one
// request, read its one answer. Shared by the client's stream wrappers
// (PlaceQueryStream, LocalizeStream). Not thread-safe; one caller drives it.
// Destroying an unfinished call cancels it.
#ifndef FLATVPR_CLIENT_BIDI_CALL_H_
#define FLATVPR_CLIENT_BIDI_CALL_H_

#include <grpcpp/client_context.h>
#include <grpcpp/support/sync_stream.h>

#include <memory>
#include <optional>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/grpc_status.h"

namespace flatvpr::client {

template <typename Request, typename Response>
class BidiCall {
 public:
  BidiCall(std::string target, std::unique_ptr<grpc::ClientContext> context,
           std::unique_ptr<grpc::ClientReaderWriter<Request, Response>> stream)
      : target_(std::move(target)), context_(std::move(context)), stream_(std::move(stream)) {}

  ~BidiCall() {
    if (!final_status_.has_value()) {
      context_->TryCancel();
      (void)stream_->Finish();
    }
  }
  BidiCall(const BidiCall&) = delete;
  BidiCall& operator=(const BidiCall&) = delete;

  // Sends `request` and waits for its answer. After an error the call is
  // over: the status is the server's, and every later call returns it.
  absl::StatusOr<Response> Call(const Request& request) {
    if (final_status_.has_value()) {
      return final_status_->ok() ? absl::FailedPreconditionError("the stream is finished")
                                 : *final_status_;
    }
    Response response;
    // A failed write or read means the call is over; its status says why.
    if (!stream_->Write(request) || !stream_->Read(&response)) {
      const absl::Status status = FinishCall();
      if (status.ok()) return absl::InternalError("the server ended the stream without an answer");
      return status;
    }
    return response;
  }

  // Half-closes the stream and returns the call's final status.
  absl::Status Finish() {
    if (final_status_.has_value()) return *final_status_;
    stream_->WritesDone();
    return FinishCall();
  }

 private:
  absl::Status FinishCall() {
    if (!final_status_.has_value()) final_status_ = FromGrpcStatus(stream_->Finish(), target_);
    return *final_status_;
  }

  std::string target_;
  std::unique_ptr<grpc::ClientContext> context_;
  std::unique_ptr<grpc::ClientReaderWriter<Request, Response>> stream_;
  std::optional<absl::Status> final_status_;  // set once the call is over
};

}  // namespace flatvpr::client

#endif  // FLATVPR_CLIENT_BIDI_CALL_H_
