#include "server/session_service.h"

#include <algorithm>

#include "absl/strings/str_cat.h"
#include "server/auth.h"
#include "server/proto_convert.h"
#include "proto/status_mapping.h"

namespace flatvpr::server {
namespace {

grpc::Status Invalid(const std::string& message) {
  return grpc::Status(grpc::StatusCode::INVALID_ARGUMENT, message);
}

}  // namespace

void SessionInfoToProto(const storage::SessionInfo& info, v1::SessionInfo* out) {
  out->set_session_id(info.id.value);
  out->set_name(info.name);
  out->set_season(info.label);
  out->set_descriptor_dim(info.descriptor_dim);
  out->set_num_frames(info.num_frames);
  out->set_length_m(info.length_m);
  out->set_duration_s(info.duration_s);
  out->set_has_odometry(info.has_odometry);
  out->set_created_unix_ms(info.created_at_unix_ms);
  out->set_idempotency_key(info.idempotency_key.value_or(""));
}

grpc::Status SessionServiceImpl::UploadSession(
    grpc::ServerContext* context, grpc::ServerReader<v1::UploadSessionRequest>* reader,
    v1::UploadSessionResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, Role::kWrite, "UploadSession", CallKind::kStream, &ticket);
      !admit.ok()) {
    return admit;
  }
  // Everything is buffered and validated first; storage sees the session
  // only once the client has half-closed after its last frame, and writes it
  // in one transaction. A stream that breaks before leaves nothing.
  v1::UploadSessionRequest message;
  if (!reader->Read(&message)) {
    // gRPC gives no message both for a stream closed at once and for a first
    // message protobuf could not parse (e.g. a name that is not UTF-8).
    return Invalid(
        "empty upload: no header (or the header could not be parsed: a malformed message, or a "
        "name, season or idempotency key that is not valid UTF-8)");
  }
  if (!message.has_header()) return Invalid("the first message of an upload must be its header");
  if (absl::Status header = ValidateSessionHeader(message.header()); !header.ok()) {
    return ToGrpcStatus(header);
  }
  const int64_t max_frames = std::min(
      state_->config.limits.max_session_frames,
      std::max<int64_t>(
          1, kMaxSessionDescriptorBytes / (4 * int64_t{message.header().descriptor_dim()})));
  absl::StatusOr<SessionAssembler> assembler =
      SessionAssembler::Create(message.header(), max_frames);
  if (!assembler.ok()) return ToGrpcStatus(assembler.status());
  while (reader->Read(&message)) {
    if (message.has_header()) return Invalid("a second header in one upload");
    if (!message.has_chunk()) return Invalid("an upload message with neither header nor chunk");
    if (absl::Status added = assembler->AddChunk(message.chunk()); !added.ok()) {
      return ToGrpcStatus(added);
    }
  }
  if (context->IsCancelled()) {
    return grpc::Status(grpc::StatusCode::CANCELLED, "upload cancelled; nothing stored");
  }
  absl::StatusOr<Session> session = assembler->Finish();
  if (!session.ok()) return ToGrpcStatus(session.status());

  const v1::SessionHeader& header = assembler->header();
  storage::SessionMetadata meta;
  meta.name = header.name();
  meta.label = header.season();
  meta.descriptor_dim = header.descriptor_dim();
  std::optional<storage::SessionId> existing;
  if (!header.idempotency_key().empty()) {
    meta.idempotency_key = header.idempotency_key();
    absl::StatusOr<std::vector<storage::SessionInfo>> stored = state_->repository->ListSessions();
    if (!stored.ok()) return ToGrpcStatus(stored.status());
    for (const storage::SessionInfo& info : *stored) {
      if (info.idempotency_key == meta.idempotency_key) existing = info.id;
    }
  }
  absl::StatusOr<storage::SessionId> id = state_->repository->CreateSession(meta, *session);
  if (!id.ok()) return ToGrpcStatus(id.status());
  response->set_session_id(id->value);
  response->set_num_frames(session->num_frames());
  response->set_deduplicated(existing.has_value() && *existing == *id);
  return grpc::Status::OK;
}

grpc::Status SessionServiceImpl::ListSessions(grpc::ServerContext* context,
                                              const v1::ListSessionsRequest*,
                                              v1::ListSessionsResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, Role::kRead, "ListSessions", CallKind::kUnary, &ticket);
      !admit.ok()) {
    return admit;
  }
  absl::StatusOr<std::vector<storage::SessionInfo>> sessions = state_->repository->ListSessions();
  if (!sessions.ok()) return ToGrpcStatus(sessions.status());
  for (const storage::SessionInfo& info : *sessions) {
    SessionInfoToProto(info, response->add_sessions());
  }
  return grpc::Status::OK;
}

grpc::Status SessionServiceImpl::GetSession(grpc::ServerContext* context,
                                            const v1::GetSessionRequest* request,
                                            v1::SessionInfo* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, Role::kRead, "GetSession", CallKind::kUnary, &ticket);
      !admit.ok()) {
    return admit;
  }
  absl::StatusOr<storage::SessionInfo> info =
      state_->repository->GetSessionInfo(storage::SessionId{request->session_id()});
  if (!info.ok()) return ToGrpcStatus(info.status());
  SessionInfoToProto(*info, response);
  return grpc::Status::OK;
}

grpc::Status SessionServiceImpl::DeleteSession(grpc::ServerContext* context,
                                               const v1::DeleteSessionRequest* request,
                                               v1::DeleteSessionResponse*) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, Role::kWrite, "DeleteSession", CallKind::kUnary, &ticket);
      !admit.ok()) {
    return admit;
  }
  return ToGrpcStatus(state_->repository->DeleteSession(storage::SessionId{request->session_id()}));
}

grpc::Status SessionServiceImpl::GetSessionFrames(grpc::ServerContext* context,
                                                  const v1::GetSessionFramesRequest* request,
                                                  grpc::ServerWriter<v1::FrameChunk>* writer) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, Role::kRead, "GetSessionFrames", CallKind::kStream, &ticket);
      !admit.ok()) {
    return admit;
  }
  if (request->first_frame() < 0) return Invalid("first_frame must be >= 0");
  if (request->max_frames() < 0) return Invalid("max_frames must be >= 0");
  const int chunk_frames = request->chunk_frames() == 0 ? kDefaultChunkFrames : request->chunk_frames();
  if (chunk_frames < 1 || chunk_frames > kMaxChunkFrames) {
    return Invalid(absl::StrCat("chunk_frames must be in [1, ", kMaxChunkFrames, "], got ",
                                request->chunk_frames()));
  }
  absl::StatusOr<Session> session =
      state_->repository->LoadSession(storage::SessionId{request->session_id()});
  if (!session.ok()) return ToGrpcStatus(session.status());
  const int64_t num_frames = session->num_frames();
  const int64_t first = std::min(request->first_frame(), num_frames);
  const int64_t last =
      request->max_frames() == 0 ? num_frames : std::min(num_frames, first + request->max_frames());
  const bool has_odometry = !session->odometry.empty();
  v1::FrameChunk chunk;
  for (int64_t begin = first; begin < last; begin += chunk_frames) {
    if (context->IsCancelled()) return grpc::Status(grpc::StatusCode::CANCELLED, "cancelled");
    chunk.Clear();
    const int64_t end = std::min(last, begin + chunk_frames);
    for (int64_t i = begin; i < end; ++i) {
      v1::Frame* frame = chunk.add_frames();
      frame->set_timestamp_s(session->timestamps_s[i]);
      PoseToProto(session->poses[i], frame->mutable_pose());
      AppendDescriptorBytes(absl::Span<const float>(session->descriptors.row(i).data(),
                                                    session->descriptors.cols()),
                            frame->mutable_descriptor_f32());
      if (has_odometry) PoseToProto(session->odometry[i], frame->mutable_odometry());
    }
    if (!writer->Write(chunk)) return grpc::Status(grpc::StatusCode::CANCELLED, "client went away");
  }
  return grpc::Status::OK;
}

}  // namespace flatvpr::server
