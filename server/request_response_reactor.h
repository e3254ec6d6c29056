// A bidirectional stream served as request/response pairs on gRPC's
// callback API: read a request, answer it with one response, read the next.
// One request in flight at a time keeps the answers in request order and
// means Answer is never called concurrently for one stream. An error from
// Answer ends the stream with its status; the client's half-close ends it
// with OK. Used by QueryPlaceStream and Localize.
//
// Thread-safety: gRPC calls the reactor's methods one at a time per stream.
#ifndef FLATVPR_SERVER_REQUEST_RESPONSE_REACTOR_H_
#define FLATVPR_SERVER_REQUEST_RESPONSE_REACTOR_H_

#include <grpcpp/support/server_callback.h>

#include "absl/status/status.h"
#include "proto/status_mapping.h"

namespace flatvpr::server {

template <typename Request, typename Response>
class RequestResponseReactor : public grpc::ServerBidiReactor<Request, Response> {
 protected:
  // Subclasses call Begin() from their constructor once they accept the
  // stream (or Finish with a refusal instead), and delete themselves in
  // OnDone via the default below.
  void Begin() { this->StartRead(&request_); }

  // Answers `request` into `*response` (cleared before the call).
  virtual absl::Status Answer(const Request& request, Response* response) = 0;

 public:
  void OnReadDone(bool ok) override {
    if (!ok) {  // the client half-closed (or went away)
      this->Finish(grpc::Status::OK);
      return;
    }
    response_.Clear();
    const absl::Status answered = Answer(request_, &response_);
    if (!answered.ok()) {
      this->Finish(ToGrpcStatus(answered));
      return;
    }
    this->StartWrite(&response_);
  }

  void OnWriteDone(bool ok) override {
    if (!ok) {
      this->Finish(grpc::Status(grpc::StatusCode::CANCELLED, "client went away"));
      return;
    }
    this->StartRead(&request_);
  }

  void OnDone() override { delete this; }

 private:
  Request request_;
  Response response_;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_REQUEST_RESPONSE_REACTOR_H_
