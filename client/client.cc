#include "client/client.h"

#include <grpcpp/create_channel.h>
#include <openssl/evp.h>
#include <grpcpp/security/credentials.h>
#include <grpcpp/support/byte_buffer.h>
#include <grpcpp/support/channel_arguments.h>
#include <grpcpp/support/stub_options.h>

#include <algorithm>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <mutex>
#include <sstream>
#include <utility>

#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "client/grpc_status.h"

namespace flatvpr::client {
namespace {

constexpr char kHealthCheckMethod[] = "/grpc.health.v1.Health/Check";
// grpc.health.v1.HealthCheckResponse.ServingStatus.SERVING.
constexpr uint64_t kServing = 1;

std::chrono::system_clock::time_point DeadlineAfter(absl::Duration timeout) {
  return std::chrono::system_clock::now() + absl::ToChronoMilliseconds(timeout);
}

// Reads a HealthCheckResponse (field 1, varint `status`) without generated
// code: the message has that single field. Returns false when malformed.
bool ParseHealthStatus(const std::string& bytes, uint64_t* status) {
  *status = 0;  // proto3 default (UNKNOWN) when the field is absent
  size_t i = 0;
  while (i < bytes.size()) {
    const uint8_t key = static_cast<uint8_t>(bytes[i++]);
    if ((key & 7) != 0) return false;  // only varint fields are expected
    uint64_t value = 0;
    int shift = 0;
    while (true) {
      if (i >= bytes.size() || shift > 63) return false;
      const uint8_t byte = static_cast<uint8_t>(bytes[i++]);
      value |= static_cast<uint64_t>(byte & 0x7f) << shift;
      if ((byte & 0x80) == 0) break;
      shift += 7;
    }
    if ((key >> 3) == 1) *status = value;
  }
  return true;
}

void AppendFrame(const Session& session, int row, v1::FrameChunk* chunk) {
  v1::Frame* frame = chunk->add_frames();
  frame->set_timestamp_s(session.timestamps_s[row]);
  const Pose2& pose = session.poses[row];
  frame->mutable_pose()->set_x_m(pose.x_m);
  frame->mutable_pose()->set_y_m(pose.y_m);
  frame->mutable_pose()->set_theta_rad(pose.theta_rad);
  const int dim = session.descriptor_dim();
  frame->set_descriptor_f32(reinterpret_cast<const char*>(session.descriptors.row(row).data()),
                            sizeof(float) * dim);
  if (!session.odometry.empty()) {
    const Pose2& odometry = session.odometry[row];
    frame->mutable_odometry()->set_x_m(odometry.x_m);
    frame->mutable_odometry()->set_y_m(odometry.y_m);
    frame->mutable_odometry()->set_theta_rad(odometry.theta_rad);
  }
}

}  // namespace

static_assert(sizeof(float) == 4, "the API's descriptors are float32");

absl::Status ClientOptions::Validate() const {
  if (connect_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("connect_timeout must be > 0");
  }
  if (call_timeout <= absl::ZeroDuration()) {
    return absl::InvalidArgumentError("call_timeout must be > 0");
  }
  if (max_receive_message_bytes <= 0) {
    return absl::InvalidArgumentError("max_receive_message_bytes must be > 0");
  }
  if (upload_chunk_bytes <= 0) return absl::InvalidArgumentError("upload_chunk_bytes must be > 0");
  if (tls_cert_path.empty() != tls_key_path.empty()) {
    return absl::InvalidArgumentError("a TLS client certificate needs its key, and the key its certificate");
  }
  if (!tls_cert_path.empty() && tls_ca_path.empty()) {
    return absl::InvalidArgumentError("a TLS client certificate needs the server's CA (--tls-ca)");
  }
  return absl::OkStatus();
}

namespace {

absl::StatusOr<std::string> ReadPemFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::InvalidArgumentError(absl::StrCat("cannot read ", path));
  std::ostringstream text;
  text << in.rdbuf();
  if (text.str().find("-----BEGIN ") == std::string::npos) {
    return absl::InvalidArgumentError(absl::StrCat(path, " is not a PEM file"));
  }
  return text.str();
}

// Plaintext, or TLS with the CA (and the client's certificate for mutual TLS).
absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> ChannelCredentialsFor(
    const ClientOptions& options) {
  if (options.tls_ca_path.empty()) return grpc::InsecureChannelCredentials();
  grpc::SslCredentialsOptions ssl;
  absl::StatusOr<std::string> ca = ReadPemFile(options.tls_ca_path);
  if (!ca.ok()) return ca.status();
  ssl.pem_root_certs = *std::move(ca);
  if (!options.tls_cert_path.empty()) {
    absl::StatusOr<std::string> cert = ReadPemFile(options.tls_cert_path);
    if (!cert.ok()) return cert.status();
    absl::StatusOr<std::string> key = ReadPemFile(options.tls_key_path);
    if (!key.ok()) return key.status();
    ssl.pem_cert_chain = *std::move(cert);
    ssl.pem_private_key = *std::move(key);
  }
  return grpc::SslCredentials(ssl);
}

}  // namespace

std::string EncodeDescriptors(const DescriptorMatrix& descriptors) {
  // Row-major float32 in memory is the wire layout on little-endian hosts.
  return std::string(reinterpret_cast<const char*>(descriptors.data()),
                     sizeof(float) * static_cast<size_t>(descriptors.size()));
}

absl::StatusOr<DescriptorMatrix> DecodeDescriptors(const std::string& bytes, int descriptor_dim) {
  if (descriptor_dim < 1) {
    return absl::InvalidArgumentError(absl::StrCat("descriptor_dim ", descriptor_dim, " < 1"));
  }
  const size_t row_bytes = sizeof(float) * static_cast<size_t>(descriptor_dim);
  if (bytes.size() % row_bytes != 0) {
    return absl::InvalidArgumentError(absl::StrCat("descriptor block of ", bytes.size(),
                                                   " bytes is not a multiple of 4 x ",
                                                   descriptor_dim));
  }
  DescriptorMatrix out(static_cast<Eigen::Index>(bytes.size() / row_bytes), descriptor_dim);
  if (!bytes.empty()) std::memcpy(out.data(), bytes.data(), bytes.size());
  return out;
}

absl::StatusOr<v1::QueryPlaceResponse> PlaceQueryStream::Query(const DescriptorMatrix& descriptors,
                                                               uint64_t tag) {
  v1::QueryPlaceRequest request;
  request.set_map_id(map_id_);
  request.set_mode(mode_);
  request.set_k(k_);
  request.set_request_tag(tag);
  request.set_descriptors_f32(EncodeDescriptors(descriptors));
  return call_.Call(request);
}

namespace {

v1::QueryPlaceSequenceRequest SequenceRequest(int64_t map_id, int k,
                                              const DescriptorMatrix& descriptors,
                                              const std::vector<double>& step_m) {
  v1::QueryPlaceSequenceRequest request;
  request.set_map_id(map_id);
  request.set_k(k);
  request.set_descriptors_f32(EncodeDescriptors(descriptors));
  for (const double step : step_m) request.add_step_m(step);
  return request;
}

}  // namespace

absl::StatusOr<v1::QueryPlaceSequenceResponse> SequenceQueryStream::Query(
    const DescriptorMatrix& descriptors, const std::vector<double>& step_m, uint64_t tag) {
  v1::QueryPlaceSequenceRequest request = SequenceRequest(map_id_, k_, descriptors, step_m);
  request.set_request_tag(tag);
  return call_.Call(request);
}

absl::StatusOr<v1::LocalizeResponse> LocalizeStream::Odometry(const Pose2& increment,
                                                              uint64_t tag) {
  v1::LocalizeRequest request;
  request.set_request_tag(tag);
  request.mutable_odometry()->set_x_m(increment.x_m);
  request.mutable_odometry()->set_y_m(increment.y_m);
  request.mutable_odometry()->set_theta_rad(increment.theta_rad);
  return call_.Call(request);
}

absl::StatusOr<v1::LocalizeResponse> LocalizeStream::Observe(
    const Eigen::Ref<const Eigen::VectorXf>& descriptor, uint64_t tag) {
  v1::LocalizeRequest request;
  request.set_request_tag(tag);
  request.set_descriptor_f32(reinterpret_cast<const char*>(descriptor.data()),
                             sizeof(float) * descriptor.size());
  return call_.Call(request);
}

absl::StatusOr<v1::LocalizeResponse> LocalizeStream::SetHeading(double heading_rad, uint64_t tag) {
  v1::LocalizeRequest request;
  request.set_request_tag(tag);
  request.set_heading_rad(heading_rad);
  return call_.Call(request);
}

Client::Client(std::string target, ClientOptions options, std::shared_ptr<grpc::Channel> channel)
    : target_(std::move(target)),
      options_(options),
      channel_(std::move(channel)),
      sessions_(v1::SessionService::NewStub(channel_)),
      adapters_(v1::AdapterService::NewStub(channel_)),
      jobs_(v1::JobService::NewStub(channel_)),
      maps_(v1::MapService::NewStub(channel_)),
      queries_(v1::QueryService::NewStub(channel_)),
      evaluation_(v1::EvaluationService::NewStub(channel_)),
      pose_graphs_(v1::PoseGraphService::NewStub(channel_)),
      localization_(v1::LocalizationService::NewStub(channel_)),
      admin_(v1::AdminService::NewStub(channel_)),
      generic_(channel_) {}

absl::StatusOr<std::unique_ptr<Client>> Client::Connect(const std::string& target,
                                                        const ClientOptions& options) {
  if (absl::Status valid = options.Validate(); !valid.ok()) return valid;
  if (target.empty()) return absl::InvalidArgumentError("empty server address");
  grpc::ChannelArguments arguments;
  arguments.SetMaxReceiveMessageSize(options.max_receive_message_bytes);
  absl::StatusOr<std::shared_ptr<grpc::ChannelCredentials>> credentials =
      ChannelCredentialsFor(options);
  if (!credentials.ok()) return credentials.status();
  std::shared_ptr<grpc::Channel> channel = grpc::CreateCustomChannel(target, *credentials, arguments);
  // Wait for READY, but give up at the first TRANSIENT_FAILURE (a refused
  // connection) instead of retrying until the deadline.
  const auto deadline = DeadlineAfter(options.connect_timeout);
  grpc_connectivity_state state = channel->GetState(/*try_to_connect=*/true);
  while (state != GRPC_CHANNEL_READY && state != GRPC_CHANNEL_TRANSIENT_FAILURE &&
         channel->WaitForStateChange(state, deadline)) {
    state = channel->GetState(/*try_to_connect=*/true);
  }
  if (state == GRPC_CHANNEL_TRANSIENT_FAILURE) {
    return absl::UnavailableError(
        absl::StrCat("cannot reach flatvpr-server at ", target,
                     ": connection failed (is the server running and listening there?)"));
  }
  if (state != GRPC_CHANNEL_READY) {
    return absl::UnavailableError(absl::StrCat("cannot reach flatvpr-server at ", target,
                                               ": no connection within ",
                                               absl::FormatDuration(options.connect_timeout)));
  }
  return std::unique_ptr<Client>(new Client(target, options, std::move(channel)));
}

void Client::Authorize(grpc::ClientContext* context) const {
  if (!options_.api_key.empty()) {
    context->AddMetadata("authorization", absl::StrCat("Bearer ", options_.api_key));
  }
}

void Client::PrepareUnary(grpc::ClientContext* context) const {
  context->set_deadline(DeadlineAfter(options_.call_timeout));
  Authorize(context);
}

absl::Status Client::Convert(const grpc::Status& status) const {
  return FromGrpcStatus(status, target_);
}

absl::Status Client::Health() {
  grpc::ClientContext context;
  PrepareUnary(&context);
  // HealthCheckRequest{service: ""} (the whole server) serialises to zero
  // bytes; a default ByteBuffer is "no message", so wrap one empty slice.
  grpc::Slice empty_slice;
  const grpc::ByteBuffer request(&empty_slice, 1);
  grpc::ByteBuffer response;
  std::mutex mu;
  std::condition_variable done_cv;
  bool done = false;
  grpc::Status status;
  generic_.UnaryCall(&context, kHealthCheckMethod, grpc::StubOptions(), &request, &response,
                     [&](grpc::Status result) {
                       std::lock_guard<std::mutex> lock(mu);
                       status = std::move(result);
                       done = true;
                       done_cv.notify_one();
                     });
  {
    std::unique_lock<std::mutex> lock(mu);
    done_cv.wait(lock, [&] { return done; });
  }
  if (!status.ok()) return Convert(status);
  std::vector<grpc::Slice> slices;
  std::string bytes;
  if (response.Dump(&slices).ok()) {
    for (const grpc::Slice& slice : slices) {
      bytes.append(reinterpret_cast<const char*>(slice.begin()), slice.size());
    }
  }
  uint64_t serving_status = 0;
  if (!ParseHealthStatus(bytes, &serving_status)) {
    return absl::DataLossError("malformed grpc.health.v1 answer");
  }
  if (serving_status != kServing) {
    return absl::UnavailableError(absl::StrCat("flatvpr-server at ", target_,
                                               " is not serving (status ", serving_status, ")"));
  }
  return absl::OkStatus();
}

absl::StatusOr<v1::UploadSessionResponse> Client::UploadSession(const Session& session,
                                                                const UploadSpec& spec,
                                                                const UploadProgressFn& progress) {
  const int num_frames = session.num_frames();
  const int dim = session.descriptor_dim();
  if (static_cast<int>(session.timestamps_s.size()) != num_frames ||
      session.descriptors.rows() != num_frames ||
      (!session.odometry.empty() && static_cast<int>(session.odometry.size()) != num_frames)) {
    return absl::InvalidArgumentError(
        "session timestamps, poses, descriptors and odometry must have one entry per frame");
  }
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::UploadSessionResponse response;
  std::unique_ptr<grpc::ClientWriter<v1::UploadSessionRequest>> writer =
      sessions_->UploadSession(&context, &response);

  v1::UploadSessionRequest header_message;
  v1::SessionHeader* header = header_message.mutable_header();
  header->set_name(spec.name.empty() ? session.name : spec.name);
  header->set_season(spec.season);
  header->set_descriptor_dim(dim);
  header->set_idempotency_key(spec.idempotency_key);
  header->set_num_frames(num_frames);
  bool stream_ok = writer->Write(header_message);

  // Frame overhead besides the descriptor: timestamp, 2 poses, tags.
  constexpr int kFrameOverheadBytes = 64;
  const int frames_per_chunk =
      std::max(1, options_.upload_chunk_bytes /
                      (static_cast<int>(sizeof(float)) * dim + kFrameOverheadBytes));
  for (int begin = 0; stream_ok && begin < num_frames; begin += frames_per_chunk) {
    const int end = std::min(num_frames, begin + frames_per_chunk);
    v1::UploadSessionRequest chunk_message;
    v1::FrameChunk* chunk = chunk_message.mutable_chunk();
    chunk->mutable_frames()->Reserve(end - begin);
    for (int row = begin; row < end; ++row) AppendFrame(session, row, chunk);
    stream_ok = writer->Write(chunk_message);
    if (stream_ok && progress) progress(end, num_frames);
  }
  // A failed Write means the server already ended the call: its status says why.
  if (stream_ok) writer->WritesDone();
  const grpc::Status status = writer->Finish();
  if (!status.ok()) return Convert(status);
  return response;
}

template <typename Item, typename Request, typename Response, typename Call, typename ItemsOf>
absl::StatusOr<std::vector<Item>> Client::ListAllPages(Call call, ItemsOf items_of) {
  std::vector<Item> all;
  std::string token;
  // Every page names the next; a server that repeated a token would loop,
  // so the number of pages is bounded by what the items could fill.
  for (int page = 0; page < 1000000; ++page) {
    grpc::ClientContext context;
    PrepareUnary(&context);
    Request request;
    request.set_page_token(token);
    Response response;
    const grpc::Status status = call(&context, request, &response);
    if (!status.ok()) return Convert(status);
    const auto& items = items_of(response);
    all.insert(all.end(), items.begin(), items.end());
    if (response.next_page_token().empty()) return all;
    if (response.next_page_token() == token) {
      return absl::InternalError("the server repeated a page token");
    }
    token = response.next_page_token();
  }
  return absl::InternalError("the listing did not end");
}

absl::StatusOr<std::vector<v1::SessionInfo>> Client::ListSessions() {
  return ListAllPages<v1::SessionInfo, v1::ListSessionsRequest, v1::ListSessionsResponse>(
      [this](grpc::ClientContext* context, const v1::ListSessionsRequest& request,
             v1::ListSessionsResponse* response) {
        return sessions_->ListSessions(context, request, response);
      },
      [](const v1::ListSessionsResponse& response) -> const auto& { return response.sessions(); });
}

absl::StatusOr<v1::SessionInfo> Client::GetSession(int64_t session_id) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::GetSessionRequest request;
  request.set_session_id(session_id);
  v1::SessionInfo response;
  const grpc::Status status = sessions_->GetSession(&context, request, &response);
  if (!status.ok()) return Convert(status);
  return response;
}

absl::StatusOr<Session> Client::DownloadSession(int64_t session_id) {
  absl::StatusOr<v1::SessionInfo> info = GetSession(session_id);
  if (!info.ok()) return info.status();
  const int dim = info->descriptor_dim();
  const int64_t num_frames = info->num_frames();
  Session session;
  session.name = info->name();
  session.timestamps_s.reserve(num_frames);
  session.poses.reserve(num_frames);
  session.descriptors.resize(num_frames, dim);
  if (info->has_odometry()) session.odometry.reserve(num_frames);

  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::GetSessionFramesRequest request;
  request.set_session_id(session_id);
  std::unique_ptr<grpc::ClientReader<v1::FrameChunk>> reader =
      sessions_->GetSessionFrames(&context, request);
  v1::FrameChunk chunk;
  int64_t row = 0;
  const auto pose_of = [](const v1::Pose2& p) { return Pose2{p.x_m(), p.y_m(), p.theta_rad()}; };
  while (reader->Read(&chunk)) {
    for (const v1::Frame& frame : chunk.frames()) {
      if (row >= num_frames ||
          frame.descriptor_f32().size() != sizeof(float) * static_cast<size_t>(dim)) {
        context.TryCancel();
        (void)reader->Finish();
        return absl::DataLossError(absl::StrCat("session ", session_id, ": frame ", row,
                                                " does not match the session's metadata"));
      }
      session.timestamps_s.push_back(frame.timestamp_s());
      session.poses.push_back(pose_of(frame.pose()));
      std::memcpy(session.descriptors.row(row).data(), frame.descriptor_f32().data(),
                  sizeof(float) * dim);
      if (info->has_odometry()) session.odometry.push_back(pose_of(frame.odometry()));
      ++row;
    }
  }
  if (const grpc::Status status = reader->Finish(); !status.ok()) return Convert(status);
  if (row != num_frames) {
    return absl::DataLossError(absl::StrCat("session ", session_id, ": received ", row,
                                            " frames of ", num_frames));
  }
  return session;
}

absl::Status Client::DeleteSession(int64_t session_id) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::DeleteSessionRequest request;
  request.set_session_id(session_id);
  v1::DeleteSessionResponse response;
  return Convert(sessions_->DeleteSession(&context, request, &response));
}

absl::StatusOr<int64_t> Client::TrainAdapter(const v1::TrainAdapterRequest& request) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::TrainAdapterResponse response;
  const grpc::Status status = adapters_->TrainAdapter(&context, request, &response);
  if (!status.ok()) return Convert(status);
  return response.job_id();
}

absl::StatusOr<std::vector<v1::AdapterInfo>> Client::ListAdapters() {
  return ListAllPages<v1::AdapterInfo, v1::ListAdaptersRequest, v1::ListAdaptersResponse>(
      [this](grpc::ClientContext* context, const v1::ListAdaptersRequest& request,
             v1::ListAdaptersResponse* response) {
        return adapters_->ListAdapters(context, request, response);
      },
      [](const v1::ListAdaptersResponse& response) -> const auto& { return response.adapters(); });
}

absl::StatusOr<v1::AdapterInfo> Client::GetAdapter(int64_t adapter_id) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::GetAdapterRequest request;
  request.set_adapter_id(adapter_id);
  v1::AdapterInfo response;
  const grpc::Status status = adapters_->GetAdapter(&context, request, &response);
  if (!status.ok()) return Convert(status);
  return response;
}

absl::Status Client::DeleteAdapter(int64_t adapter_id) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::DeleteAdapterRequest request;
  request.set_adapter_id(adapter_id);
  v1::DeleteAdapterResponse response;
  return Convert(adapters_->DeleteAdapter(&context, request, &response));
}

absl::StatusOr<v1::JobProgress> Client::WatchJob(int64_t job_id, const JobProgressFn& progress) {
  grpc::ClientContext context;  // no deadline: a job may run for long
  Authorize(&context);
  v1::WatchJobRequest request;
  request.set_job_id(job_id);
  std::unique_ptr<grpc::ClientReader<v1::JobProgress>> reader = jobs_->WatchJob(&context, request);
  v1::JobProgress message;
  v1::JobProgress last;
  bool any = false;
  while (reader->Read(&message)) {
    any = true;
    if (progress) progress(message);
    last = message;
  }
  const grpc::Status status = reader->Finish();
  if (!status.ok()) return Convert(status);
  if (!any) return absl::InternalError(absl::StrCat("WatchJob(", job_id, ") sent no progress"));
  return last;
}

absl::StatusOr<v1::JobProgress> Client::CancelJob(int64_t job_id) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::CancelJobRequest request;
  request.set_job_id(job_id);
  v1::JobProgress response;
  const grpc::Status status = jobs_->CancelJob(&context, request, &response);
  if (!status.ok()) return Convert(status);
  return response;
}

absl::StatusOr<std::vector<v1::JobProgress>> Client::ListJobs(int max_jobs) {
  std::vector<v1::JobProgress> all;
  std::string token;
  while (max_jobs <= 0 || static_cast<int>(all.size()) < max_jobs) {
    grpc::ClientContext context;
    PrepareUnary(&context);
    v1::ListJobsRequest request;
    request.set_page_token(token);
    if (max_jobs > 0) {
      request.set_page_size(std::min(1000, max_jobs - static_cast<int>(all.size())));
    }
    v1::ListJobsResponse response;
    const grpc::Status status = jobs_->ListJobs(&context, request, &response);
    if (!status.ok()) return Convert(status);
    all.insert(all.end(), response.jobs().begin(), response.jobs().end());
    if (response.next_page_token().empty() || response.next_page_token() == token) break;
    token = response.next_page_token();
  }
  return all;
}

absl::StatusOr<v1::JobProgress> Client::GetJob(int64_t job_id) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::GetJobRequest request;
  request.set_job_id(job_id);
  v1::JobProgress response;
  const grpc::Status status = jobs_->GetJob(&context, request, &response);
  if (!status.ok()) return Convert(status);
  return response;
}

absl::StatusOr<v1::BuildMapResponse> Client::BuildMap(const v1::BuildMapRequest& request) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::BuildMapResponse response;
  const grpc::Status status = maps_->BuildMap(&context, request, &response);
  if (!status.ok()) return Convert(status);
  return response;
}

absl::StatusOr<std::vector<v1::MapInfo>> Client::ListMaps() {
  return ListAllPages<v1::MapInfo, v1::ListMapsRequest, v1::ListMapsResponse>(
      [this](grpc::ClientContext* context, const v1::ListMapsRequest& request,
             v1::ListMapsResponse* response) { return maps_->ListMaps(context, request, response); },
      [](const v1::ListMapsResponse& response) -> const auto& { return response.maps(); });
}

absl::StatusOr<v1::ListMapsResponse> Client::ListMapsPage(const v1::ListMapsRequest& request) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::ListMapsResponse response;
  const grpc::Status status = maps_->ListMaps(&context, request, &response);
  if (!status.ok()) return Convert(status);
  return response;
}

absl::StatusOr<v1::MapInfo> Client::GetMap(int64_t map_id) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::GetMapRequest request;
  request.set_map_id(map_id);
  v1::MapInfo response;
  const grpc::Status status = maps_->GetMap(&context, request, &response);
  if (!status.ok()) return Convert(status);
  return response;
}

absl::Status Client::DeleteMap(int64_t map_id) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::DeleteMapRequest request;
  request.set_map_id(map_id);
  v1::DeleteMapResponse response;
  return Convert(maps_->DeleteMap(&context, request, &response));
}

absl::StatusOr<std::string> Client::ExportMap(int64_t map_id) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::ExportMapRequest request;
  request.set_map_id(map_id);
  std::unique_ptr<grpc::ClientReader<v1::MapFileChunk>> reader =
      maps_->ExportMap(&context, request);
  std::string bytes;
  v1::MapFileChunk chunk;
  while (reader->Read(&chunk)) {
    if (chunk.total_bytes() > 0 && bytes.empty()) {
      bytes.reserve(static_cast<size_t>(chunk.total_bytes()));
    }
    bytes += chunk.data();
  }
  const grpc::Status status = reader->Finish();
  if (!status.ok()) return Convert(status);
  return bytes;
}

absl::StatusOr<v1::ImportMapResponse> Client::ImportMap(const std::string& file_bytes,
                                                        const std::string& name) {
  constexpr size_t kChunkBytes = 1 << 20;  // the API's limit per chunk
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::ImportMapResponse response;
  std::unique_ptr<grpc::ClientWriter<v1::MapFileChunk>> writer =
      maps_->ImportMap(&context, &response);
  bool stream_ok = true;
  size_t offset = 0;
  do {
    v1::MapFileChunk chunk;
    const size_t length = std::min(kChunkBytes, file_bytes.size() - offset);
    chunk.set_data(file_bytes.data() + offset, length);
    if (offset == 0) {
      chunk.set_total_bytes(static_cast<int64_t>(file_bytes.size()));
      chunk.set_name(name);
    }
    stream_ok = writer->Write(chunk);
    offset += length;
  } while (stream_ok && offset < file_bytes.size());
  if (stream_ok) writer->WritesDone();
  const grpc::Status status = writer->Finish();
  if (!status.ok()) return Convert(status);
  return response;
}

absl::StatusOr<v1::QueryPlaceResponse> Client::QueryPlaceRaw(const v1::QueryPlaceRequest& request) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::QueryPlaceResponse response;
  const grpc::Status status = queries_->QueryPlace(&context, request, &response);
  if (!status.ok()) return Convert(status);
  return response;
}

absl::StatusOr<std::vector<v1::PlaceList>> Client::QueryPlace(int64_t map_id,
                                                              const DescriptorMatrix& descriptors,
                                                              int k, v1::SearchMode mode,
                                                              const v1::PlacePrior* prior) {
  v1::QueryPlaceRequest request;
  request.set_map_id(map_id);
  request.set_mode(mode);
  request.set_k(k);
  request.set_descriptors_f32(EncodeDescriptors(descriptors));
  if (prior != nullptr) *request.mutable_prior() = *prior;
  absl::StatusOr<v1::QueryPlaceResponse> response = QueryPlaceRaw(request);
  if (!response.ok()) return response.status();
  return std::vector<v1::PlaceList>(response->results().begin(), response->results().end());
}

absl::StatusOr<std::unique_ptr<PlaceQueryStream>> Client::OpenPlaceQueryStream(
    int64_t map_id, int k, v1::SearchMode mode) {
  auto context = std::make_unique<grpc::ClientContext>();
  Authorize(context.get());
  auto stream = queries_->QueryPlaceStream(context.get());
  if (stream == nullptr) return absl::InternalError("could not open QueryPlaceStream");
  return std::unique_ptr<PlaceQueryStream>(
      new PlaceQueryStream(target_, map_id, k, mode, std::move(context), std::move(stream)));
}

absl::StatusOr<v1::QueryPlaceSequenceResponse> Client::QueryPlaceSequenceRaw(
    const v1::QueryPlaceSequenceRequest& request) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::QueryPlaceSequenceResponse response;
  const grpc::Status status = queries_->QueryPlaceSequence(&context, request, &response);
  if (!status.ok()) return Convert(status);
  return response;
}

absl::StatusOr<v1::PlaceList> Client::QueryPlaceSequence(int64_t map_id,
                                                         const DescriptorMatrix& descriptors,
                                                         const std::vector<double>& step_m,
                                                         int k) {
  absl::StatusOr<v1::QueryPlaceSequenceResponse> response =
      QueryPlaceSequenceRaw(SequenceRequest(map_id, k, descriptors, step_m));
  if (!response.ok()) return response.status();
  return response->places();
}

absl::StatusOr<std::unique_ptr<SequenceQueryStream>> Client::OpenSequenceQueryStream(
    int64_t map_id, int k) {
  auto context = std::make_unique<grpc::ClientContext>();
  Authorize(context.get());
  auto stream = queries_->QueryPlaceSequenceStream(context.get());
  if (stream == nullptr) return absl::InternalError("could not open QueryPlaceSequenceStream");
  return std::unique_ptr<SequenceQueryStream>(
      new SequenceQueryStream(target_, map_id, k, std::move(context), std::move(stream)));
}

absl::StatusOr<std::unique_ptr<LocalizeStream>> Client::OpenLocalizeStream(
    const v1::LocalizeStart& start) {
  auto context = std::make_unique<grpc::ClientContext>();
  Authorize(context.get());
  auto stream = localization_->Localize(context.get());
  if (stream == nullptr) return absl::InternalError("could not open Localize");
  std::unique_ptr<LocalizeStream> localize(
      new LocalizeStream(target_, std::move(context), std::move(stream)));
  v1::LocalizeRequest request;
  *request.mutable_start() = start;
  absl::StatusOr<v1::LocalizeResponse> started = localize->Send(request);
  if (!started.ok()) return started.status();
  localize->start_response_ = *std::move(started);
  return localize;
}

absl::StatusOr<BackupResult> Client::Backup(const std::string& out_path) {
  const std::string partial = out_path + ".partial";
  std::ofstream out(partial, std::ios::binary | std::ios::trunc);
  if (!out) return absl::InternalError(absl::StrCat("cannot write ", partial));
  std::unique_ptr<EVP_MD_CTX, decltype(&EVP_MD_CTX_free)> digest(EVP_MD_CTX_new(),
                                                                 &EVP_MD_CTX_free);
  EVP_DigestInit_ex(digest.get(), EVP_sha256(), nullptr);
  grpc::ClientContext context;
  PrepareUnary(&context);
  std::unique_ptr<grpc::ClientReader<v1::BackupChunk>> reader =
      admin_->Backup(&context, v1::BackupRequest());
  v1::BackupChunk chunk;
  BackupResult result;
  std::optional<v1::BackupChunk> last;
  while (reader->Read(&chunk)) {
    out.write(chunk.data().data(), static_cast<std::streamsize>(chunk.data().size()));
    EVP_DigestUpdate(digest.get(), chunk.data().data(), chunk.data().size());
    result.bytes += static_cast<int64_t>(chunk.data().size());
    if (chunk.last()) last = chunk;
  }
  const grpc::Status status = reader->Finish();
  out.close();
  const auto discard = [&](absl::Status error) {
    std::remove(partial.c_str());
    return error;
  };
  if (!status.ok()) return discard(Convert(status));
  if (!out) return discard(absl::InternalError(absl::StrCat("cannot write ", partial)));
  unsigned char hash[EVP_MAX_MD_SIZE];
  unsigned int length = 0;
  EVP_DigestFinal_ex(digest.get(), hash, &length);
  result.sha256_hex = absl::BytesToHexString(absl::string_view(reinterpret_cast<char*>(hash), length));
  if (!last.has_value() || last->total_bytes() != result.bytes || last->sha256() != result.sha256_hex) {
    return discard(absl::DataLossError(absl::StrCat(
        "backup from ", target_, " arrived damaged: ", result.bytes, " bytes with SHA-256 ",
        result.sha256_hex, ", the server sent ", last ? last->total_bytes() : -1, " bytes with ",
        last ? last->sha256() : std::string("no checksum"))));
  }
  result.schema_version = last->schema_version();
  if (std::rename(partial.c_str(), out_path.c_str()) != 0) {
    return discard(absl::InternalError(absl::StrCat("cannot rename the backup onto ", out_path)));
  }
  return result;
}

absl::StatusOr<Reconstruction> Client::ReconstructRaw(const v1::ReconstructRequest& request) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::ReconstructResponse response;
  const grpc::Status status = queries_->Reconstruct(&context, request, &response);
  if (!status.ok()) return Convert(status);
  Reconstruction out;
  absl::StatusOr<DescriptorMatrix> descriptors =
      DecodeDescriptors(response.descriptors_f32(), response.descriptor_dim());
  if (!descriptors.ok()) return descriptors.status();
  out.descriptors = *std::move(descriptors);
  out.arc_lengths_m.assign(response.arc_lengths_m().begin(), response.arc_lengths_m().end());
  for (const v1::Pose2& pose : response.poses()) {
    out.poses.push_back({pose.x_m(), pose.y_m(), pose.theta_rad()});
  }
  if (static_cast<size_t>(out.descriptors.rows()) != out.arc_lengths_m.size() ||
      out.poses.size() != out.arc_lengths_m.size()) {
    return absl::DataLossError("Reconstruct answered with mismatched list lengths");
  }
  return out;
}

absl::StatusOr<Reconstruction> Client::Reconstruct(int64_t map_id,
                                                   const std::vector<double>& arc_lengths_m) {
  v1::ReconstructRequest request;
  request.set_map_id(map_id);
  for (double s : arc_lengths_m) request.add_arc_lengths_m(s);
  return ReconstructRaw(request);
}

absl::StatusOr<Reconstruction> Client::ReconstructAtPositions(
    int64_t map_id, const std::vector<Eigen::Vector2d>& positions_m) {
  v1::ReconstructRequest request;
  request.set_map_id(map_id);
  for (const Eigen::Vector2d& p : positions_m) {
    v1::Point2* point = request.add_positions();
    point->set_x_m(p.x());
    point->set_y_m(p.y());
  }
  return ReconstructRaw(request);
}

absl::StatusOr<v1::EvaluateMapResponse> Client::Evaluate(const v1::EvaluateMapRequest& request) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::EvaluateMapResponse response;
  const grpc::Status status = evaluation_->EvaluateMap(&context, request, &response);
  if (!status.ok()) return Convert(status);
  return response;
}

absl::StatusOr<v1::OptimizePoseGraphResponse> Client::OptimizePoseGraph(
    const v1::OptimizePoseGraphRequest& request) {
  grpc::ClientContext context;
  PrepareUnary(&context);
  v1::OptimizePoseGraphResponse response;
  const grpc::Status status = pose_graphs_->OptimizePoseGraph(&context, request, &response);
  if (!status.ok()) return Convert(status);
  return response;
}

}  // namespace flatvpr::client
