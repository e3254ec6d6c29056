#include "server/request_log.h"

#include <chrono>
#include <cstdint>
#include <random>
#include <string>

#include <grpcpp/server_context.h>
#include <spdlog/spdlog.h>

namespace flatvpr::server {
namespace {

using grpc::experimental::InterceptionHookPoints;

class RequestLogInterceptor : public grpc::experimental::Interceptor {
 public:
  RequestLogInterceptor(grpc::experimental::ServerRpcInfo* info, ServerMetrics* metrics)
      : info_(info),
        metrics_(metrics),
        method_(info->method() != nullptr ? info->method() : "?"),
        start_(std::chrono::steady_clock::now()) {}

  ~RequestLogInterceptor() override {
    if (!logged_) {
      const double seconds = ElapsedSeconds();
      spdlog::info("rpc method={} code=CANCELLED_BY_CLIENT ms={:.3f} request_id={} peer={}",
                   method_, 1e3 * seconds, RequestId(), peer_);
      if (metrics_ != nullptr) metrics_->RecordRpc(method_, "CANCELLED", seconds);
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
      }
      if (info_->server_context() != nullptr) peer_ = info_->server_context()->peer();
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_INITIAL_METADATA)) {
      if (auto* sent = methods->GetSendInitialMetadata(); sent != nullptr) {
        sent->emplace(kRequestIdKey, RequestId());
      }
    }
    if (methods->QueryInterceptionHookPoint(InterceptionHookPoints::PRE_SEND_STATUS)) {
      grpc::Status status = methods->GetSendStatus();
      if (IsUnparsedRequestStatus(status)) {
        status = UnparsedRequestStatus();
        methods->ModifySendStatus(status);
      }
      const double seconds = ElapsedSeconds();
      const char* code = GrpcCodeName(status.error_code());
      if (status.ok()) {
        spdlog::info("rpc method={} code=OK ms={:.3f} request_id={} peer={}", method_,
                     1e3 * seconds, RequestId(), peer_);
      } else {
        spdlog::warn("rpc method={} code={} ms={:.3f} request_id={} peer={} error=\"{}\"", method_,
                     code, 1e3 * seconds, RequestId(), peer_, Escaped(status.error_message()));
      }
      if (metrics_ != nullptr) metrics_->RecordRpc(method_, code, seconds);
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

  // `text` with " and \ escaped, so that error="..." stays one value.
  static std::string Escaped(const std::string& text) {
    std::string out;
    out.reserve(text.size());
    for (char c : text) {
      if (c == '"' || c == '\\') out.push_back('\\');
      out.push_back(c == '\n' ? ' ' : c);
    }
    return out;
  }

  grpc::experimental::ServerRpcInfo* info_;
  ServerMetrics* metrics_;
  std::string method_;
  std::chrono::steady_clock::time_point start_;
  std::string request_id_;
  std::string peer_ = "?";
  bool logged_ = false;
};

}  // namespace

grpc::experimental::Interceptor* RequestLogInterceptorFactory::CreateServerInterceptor(
    grpc::experimental::ServerRpcInfo* info) {
  return new RequestLogInterceptor(info, metrics_);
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
