#include "server/request_log.h"

#include <chrono>
#include <cstdint>
#include <random>
#include <string>

#include <google/protobuf/message.h>
#include <grpcpp/server_context.h>
#include <spdlog/spdlog.h>

#include <memory>
#include <optional>

#include "absl/strings/str_cat.h"
#include "core/io/text.h"
#include "server/method_table.h"

namespace flatvpr::server {
namespace {

using grpc::experimental::InterceptionHookPoints;

class RequestLogInterceptor : public grpc::experimental::Interceptor {
 public:
  RequestLogInterceptor(grpc::experimental::ServerRpcInfo* info, ServerMetrics* metrics,
                        const Authenticator* auth, int max_send_bytes)
      : info_(info),
        metrics_(metrics),
        auth_(auth),
        max_send_bytes_(max_send_bytes),
        method_info_(FindMethodByPath(info->method() != nullptr ? info->method() : "")),
        // A method the server does not serve is logged escaped (its name
        // is the client's text) and counted under "unknown".
        method_(method_info_ != nullptr ? std::string(method_info_->path)
                                        : EscapeUntrusted(info->method() != nullptr ? info->method()
                                                                                    : "?")),
        label_(method_info_ != nullptr ? std::string(method_info_->path) : "unknown"),
        start_(std::chrono::steady_clock::now()) {}

  ~RequestLogInterceptor() override {
    if (!logged_) {
      const double seconds = ElapsedSeconds();
      spdlog::info("rpc method={} code=CANCELLED_BY_CLIENT ms={:.3f} request_id={} peer={} key={}",
                   method_, 1e3 * seconds, RequestId(), peer_, KeyName());
      if (metrics_ != nullptr) metrics_->RecordRpc(label_, "CANCELLED", seconds);
    }
  }

  void Intercept(grpc::experimental::InterceptorBatchMethods* methods) override {
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::POST_RECV_INITIAL_METADATA)) {
      if (const auto* received = methods->GetRecvInitialMetadata(); received != nullptr) {
        const auto it = received->find(kRequestIdKey);
        if (it != received->end()) {
          const std::string_view id(it->second.data(), it->second.size());
          if (IsValidRequestId(id)) request_id_ = std::string(id);
        }
        // Who calls, for the log line (the handler checks the key itself).
        if (auth_ != nullptr && auth_->enabled() &&
            (method_info_ == nullptr || !method_info_->open)) {
          caller_ = auth_->Identify(*received);
        }
      }
      if (info_->server_context() != nullptr) peer_ = info_->server_context()->peer();
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_INITIAL_METADATA)) {
      if (auto* sent = methods->GetSendInitialMetadata(); sent != nullptr) {
        sent->emplace(kRequestIdKey, RequestId());
      }
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_MESSAGE)) {
      CheckAnswerSize(methods);
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::POST_SEND_MESSAGE) &&
        !methods->GetSendMessageStatus() && oversize_bytes_ == 0) {
      send_failed_ = true;
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_STATUS)) {
      grpc::Status status = methods->GetSendStatus();
      grpc::Status sent = status;
      if (IsUnparsedRequestStatus(status)) {
        sent = UnparsedStatus();
      } else if (IsHandlerExceptionStatus(status)) {
        // gRPC caught an exception a synchronous handler let escape.
        spdlog::error("rpc method={} request_id={}: the handler threw an exception", method_,
                      RequestId());
        sent = grpc::Status(grpc::StatusCode::INTERNAL,
                            "internal error while handling the request (see the server log)");
      } else if (oversize_bytes_ > 0 && status.ok()) {
        sent = grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                            absl::StrCat("the answer is ", oversize_bytes_,
                                         " bytes, more than the server's message limit of ",
                                         max_send_bytes_,
                                         " bytes (max_message_bytes): ask for less per call"));
      }
      if (sent.error_code() != status.error_code() ||
          sent.error_message() != status.error_message()) {
        methods->ModifySendStatus(sent);
      }
      // What the client got: a stream whose message could not be sent ended
      // without it, whatever the handler returned.
      if (send_failed_ && sent.ok()) {
        sent = grpc::Status(grpc::StatusCode::CANCELLED, "an answer could not be sent");
      }
      Log(sent);
      logged_ = true;
    }
    methods->Proceed();
  }

 private:
  double ElapsedSeconds() const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  }

  // The client's id, or a fresh one made on first use.
  const std::string& RequestId() {
    if (request_id_.empty()) request_id_ = NewRequestId();
    return request_id_;
  }

  // The caller's key name for the log: "-" without keys or before the
  // metadata arrived, "?" for a key that matched none.
  std::string KeyName() const {
    if (!caller_.has_value()) return "-";
    return caller_->ok() ? (*caller_)->key_name : "?";
  }

  // gRPC could not parse the request: the key is checked first (a caller
  // without a valid key learns nothing about the request format), then the
  // request is called malformed.
  grpc::Status UnparsedStatus() const {
    if (caller_.has_value() && !caller_->ok()) {
      return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                          std::string(caller_->status().message()));
    }
    if (caller_.has_value() && method_info_ != nullptr &&
        static_cast<int>((*caller_)->role) < static_cast<int>(method_info_->role)) {
      return grpc::Status(grpc::StatusCode::PERMISSION_DENIED,
                          absl::StrCat("API key '", (*caller_)->key_name, "' has role ",
                                       RoleName((*caller_)->role), "; ", std::string(method_info_->name),
                                       " needs ", RoleName(method_info_->role)));
    }
    return UnparsedRequestStatus();
  }

  // An answer of one of our methods larger than the message limit would
  // fail in gRPC's transport with a status the handler never sees: a unary
  // answer is replaced by an empty message and the call ends
  // RESOURCE_EXHAUSTED saying why; a stream's write fails (the handler sees
  // it) and the call is logged with the status the client got.
  void CheckAnswerSize(grpc::experimental::InterceptorBatchMethods* methods) {
    if (method_info_ == nullptr || method_info_->open || max_send_bytes_ <= 0) return;
    const void* raw = methods->GetSendMessage();
    if (raw == nullptr) return;
    // Every flatvpr.v1 answer is a generated protobuf message.
    const auto* message = static_cast<const google::protobuf::Message*>(raw);
    const size_t bytes = message->ByteSizeLong();
    if (bytes <= static_cast<size_t>(max_send_bytes_)) return;
    oversize_bytes_ = static_cast<int64_t>(bytes);
    if (method_info_->kind == CallKind::kUnary) {
      replacement_.reset(message->New());
      methods->ModifySendMessage(replacement_.get());
    }
  }

  void Log(const grpc::Status& status) {
    const double seconds = ElapsedSeconds();
    const char* code = GrpcCodeName(status.error_code());
    if (status.ok()) {
      spdlog::info("rpc method={} code=OK ms={:.3f} request_id={} peer={} key={}", method_,
                   1e3 * seconds, RequestId(), peer_, KeyName());
    } else {
      spdlog::warn("rpc method={} code={} ms={:.3f} request_id={} peer={} key={} error=\"{}\"",
                   method_, code, 1e3 * seconds, RequestId(), peer_, KeyName(),
                   EscapeUntrusted(status.error_message()));
    }
    if (metrics_ != nullptr) metrics_->RecordRpc(label_, code, seconds);
  }

  grpc::experimental::ServerRpcInfo* info_;
  ServerMetrics* metrics_;
  const Authenticator* auth_;
  const int64_t max_send_bytes_;  // 0: not checked
  const MethodInfo* method_info_;
  std::string method_;  // for the log line
  std::string label_;   // for the metrics
  std::chrono::steady_clock::time_point start_;
  std::string request_id_;
  std::string peer_ = "?";
  std::optional<absl::StatusOr<Authenticator::Caller>> caller_;
  int64_t oversize_bytes_ = 0;  // > 0: the answer exceeded the message limit
  bool send_failed_ = false;
  std::unique_ptr<google::protobuf::Message> replacement_;
  bool logged_ = false;
};

}  // namespace

grpc::experimental::Interceptor* RequestLogInterceptorFactory::CreateServerInterceptor(
    grpc::experimental::ServerRpcInfo* info) {
  return new RequestLogInterceptor(info, metrics_, auth_, max_send_bytes_);
}

bool IsHandlerExceptionStatus(const grpc::Status& status) {
  return status.error_code() == grpc::StatusCode::UNKNOWN &&
         status.error_message() == "Unexpected error in RPC handling";
}

bool IsUnparsedRequestStatus(const grpc::Status& status) {
  return status.error_code() == grpc::StatusCode::INTERNAL && status.error_message().empty();
}

grpc::Status UnparsedRequestStatus() {
  return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT,
                      "the request could not be parsed: a malformed protobuf message, or a "
                      "string field (a name, label or key) that is not valid UTF-8");
}

bool IsValidRequestId(std::string_view id) {
  if (id.empty() || id.size() > 64) return false;
  for (char c : id) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == '-';
    if (!ok) return false;
  }
  return true;
}

std::string NewRequestId() {
  thread_local std::mt19937_64 generator = [] {
    std::random_device device;
    std::seed_seq seed{device(), device(), device(), device()};
    return std::mt19937_64(seed);
  }();
  static constexpr char kHex[] = "0123456789abcdef";
  uint64_t bits = generator();
  std::string id(16, '0');
  for (int i = 15; i >= 0; --i, bits >>= 4) id[i] = kHex[bits & 0xf];
  return id;
}

const char* GrpcCodeName(grpc::StatusCode code) {
  switch (code) {
    case grpc::StatusCode::OK:
      return "OK";
    case grpc::StatusCode::CANCELLED:
      return "CANCELLED";
    case grpc::StatusCode::UNKNOWN:
      return "UNKNOWN";
    case grpc::StatusCode::INVALID_ARGUMENT:
      return "INVALID_ARGUMENT";
    case grpc::StatusCode::DEADLINE_EXCEEDED:
      return "DEADLINE_EXCEEDED";
    case grpc::StatusCode::NOT_FOUND:
      return "NOT_FOUND";
    case grpc::StatusCode::ALREADY_EXISTS:
      return "ALREADY_EXISTS";
    case grpc::StatusCode::PERMISSION_DENIED:
      return "PERMISSION_DENIED";
    case grpc::StatusCode::RESOURCE_EXHAUSTED:
      return "RESOURCE_EXHAUSTED";
    case grpc::StatusCode::FAILED_PRECONDITION:
      return "FAILED_PRECONDITION";
    case grpc::StatusCode::ABORTED:
      return "ABORTED";
    case grpc::StatusCode::OUT_OF_RANGE:
      return "OUT_OF_RANGE";
    case grpc::StatusCode::UNIMPLEMENTED:
      return "UNIMPLEMENTED";
    case grpc::StatusCode::INTERNAL:
      return "INTERNAL";
    case grpc::StatusCode::UNAVAILABLE:
      return "UNAVAILABLE";
    case grpc::StatusCode::DATA_LOSS:
      return "DATA_LOSS";
    case grpc::StatusCode::UNAUTHENTICATED:
      return "UNAUTHENTICATED";
    default:
      return "UNKNOWN_CODE";
  }
}

}  // namespace flatvpr::server
