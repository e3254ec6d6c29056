// A bidirectional stream served as request/response pairs on gRPC's
// callback API: read a request, answer it with one response, read the next.
// One request in flight at a time keeps the answers in request order and
// means Answer is never called concurrently for one stream. An error from
// Answer ends the stream with its status; the client's half-close ends it
// with OK; a stream idle for the server's stream_idle_timeout_ms is
// cancelled; an exception thrown by Answer ends the stream INTERNAL (logged).
// Used by QueryPlaceStream and Localize.
//
// Thread-safety: gRPC calls the reactor's methods one at a time per stream.
#ifndef FLATVPR_SERVER_REQUEST_RESPONSE_REACTOR_H_
#define FLATVPR_SERVER_REQUEST_RESPONSE_REACTOR_H_

#include <grpcpp/support/server_callback.h>
#include <spdlog/spdlog.h>

#include <exception>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "proto/status_mapping.h"
#include "server/stream_watchdog.h"

namespace flatvpr::server {

template <typename Request, typename Response>
class RequestResponseReactor : public grpc::ServerBidiReactor<Request, Response> {
 protected:
  // Subclasses call Begin() from their constructor once they accept the
  // stream (or Finish with a refusal instead), and delete themselves in
  // OnDone via the default below. `watch` (from the server's
  // StreamWatchdog) cancels the stream when its client sends nothing for
  // the idle timeout.
  void Begin(StreamWatchdog::Watch watch) {
    watch_ = std::move(watch);
    this->StartRead(&request_);
  }

  // Answers `request` into `*response` (cleared before the call).
  virtual absl::Status Answer(const Request& request, Response* response) = 0;

 public:
  void OnReadDone(bool ok) override {
    watch_.Pause();  // answering: not idle
    if (!ok) {  // the client half-closed, went away or was idle too long
      this->Finish(watch_.expired()
                       ? grpc::Status(grpc::StatusCode::CANCELLED,
                                      "no message for stream_idle_timeout_ms: stream ended")
                       : grpc::Status::OK);
      return;
    }
    response_.Clear();
    absl::Status answered;
    // An exception must not escape into gRPC's callback thread (it would
    // end the process): it ends this stream only.
    try {
      answered = Answer(request_, &response_);
    } catch (const std::exception& error) {
      spdlog::error("stream answer failed with an exception: {}", error.what());
      answered = absl::InternalError("internal error while answering (see the server log)");
    } catch (...) {
      spdlog::error("stream answer failed with an unknown exception");
      answered = absl::InternalError("internal error while answering (see the server log)");
    }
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
    watch_.Touch();
    this->StartRead(&request_);
  }

  void OnDone() override { delete this; }

 private:
  Request request_;
  Response response_;
  StreamWatchdog::Watch watch_;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_REQUEST_RESPONSE_REACTOR_H_
