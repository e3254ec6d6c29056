#include "server/session_service.h"

#include <algorithm>

#include "absl/strings/str_cat.h"
#include "server/auth.h"
#include "server/paging.h"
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
  if (grpc::Status admit = state_->Admit(*context, "UploadSession", &ticket); !admit.ok()) {
    return admit;
  }
  // Everything is buffered and validated first; storage sees the session
  // only once the client has half-closed after its last frame, and writes it
  // in one transaction. A stream that breaks before leaves nothing. The
  // buffer is charged to the server's upload budget as it grows, and a
  // client that goes quiet is cut off by the stream watchdog.
  StreamWatchdog::Watch watch = state_->streams.Register(context);
  ByteBudget::Reservation held = state_->upload_bytes.Open();
  const auto stopped = [&]() -> grpc::Status {
    if (watch.expired()) {
      return grpc::Status(grpc::StatusCode::CANCELLED,
                          absl::StrCat("upload idle for ", state_->streams.idle_timeout().count(),
                                       " ms (stream_idle_timeout_ms); nothing stored"));
    }
    return grpc::Status(grpc::StatusCode::CANCELLED, "upload cancelled; nothing stored");
  };
  v1::UploadSessionRequest message;
  if (!reader->Read(&message)) {
    if (context->IsCancelled()) return stopped();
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
    watch.Touch();
    if (message.has_header()) return Invalid("a second header in one upload");
    if (!message.has_chunk()) return Invalid("an upload message with neither header nor chunk");
    if (absl::Status added = assembler->AddChunk(message.chunk()); !added.ok()) {
      return ToGrpcStatus(added);
    }
    if (absl::Status budget = held.GrowTo(assembler->buffered_bytes()); !budget.ok()) {
      return ToGrpcStatus(budget);
    }
  }
  watch.Pause();  // storing: the client waits for the answer, it is not idle
  if (context->IsCancelled()) return stopped();
  // Finish copies the descriptors into the session's matrix.
  const int64_t descriptor_bytes =
      assembler->num_frames() * int64_t{assembler->header().descriptor_dim()} * 4;
  if (absl::Status budget = held.GrowTo(assembler->buffered_bytes() + descriptor_bytes);
      !budget.ok()) {
    return ToGrpcStatus(budget);
  }
  absl::StatusOr<Session> session = assembler->Finish();
  if (!session.ok()) return ToGrpcStatus(session.status());

  const v1::SessionHeader& header = assembler->header();
  storage::SessionMetadata meta;
  meta.name = header.name();
  meta.label = header.season();
  meta.descriptor_dim = header.descriptor_dim();
  if (!header.idempotency_key().empty()) meta.idempotency_key = header.idempotency_key();
  bool deduplicated = false;
  absl::StatusOr<storage::SessionId> id =
      state_->repository->CreateSession(meta, *session, &deduplicated);
  if (!id.ok()) return ToGrpcStatus(id.status());
  response->set_session_id(id->value);
  response->set_num_frames(session->num_frames());
  response->set_deduplicated(deduplicated);
  return grpc::Status::OK;
}

grpc::Status SessionServiceImpl::ListSessions(grpc::ServerContext* context,
                                              const v1::ListSessionsRequest* request,
                                              v1::ListSessionsResponse* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "ListSessions", &ticket); !admit.ok()) {
    return admit;
  }
  absl::StatusOr<storage::ListPage> page = PageFromRequest(
      "sessions", /*newest_first=*/false, request->page_size(), request->page_token());
  if (!page.ok()) return ToGrpcStatus(page.status());
  absl::StatusOr<std::vector<storage::SessionInfo>> sessions =
      state_->repository->ListSessions(*page);
  if (!sessions.ok()) return ToGrpcStatus(sessions.status());
  PageWriter writer("sessions", *page, state_->config.max_message_bytes);
  for (const storage::SessionInfo& info : *sessions) {
    v1::SessionInfo proto;
    SessionInfoToProto(info, &proto);
    if (!writer.Add(info.id.value, static_cast<int64_t>(proto.ByteSizeLong()))) break;
    *response->add_sessions() = std::move(proto);
  }
  response->set_next_page_token(writer.next_page_token());
  return grpc::Status::OK;
}

grpc::Status SessionServiceImpl::GetSession(grpc::ServerContext* context,
                                            const v1::GetSessionRequest* request,
                                            v1::SessionInfo* response) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "GetSession", &ticket); !admit.ok()) {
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
  if (grpc::Status admit = state_->Admit(*context, "DeleteSession", &ticket); !admit.ok()) {
    return admit;
  }
  return ToGrpcStatus(state_->repository->DeleteSession(storage::SessionId{request->session_id()}));
}

grpc::Status SessionServiceImpl::GetSessionFrames(grpc::ServerContext* context,
                                                  const v1::GetSessionFramesRequest* request,
                                                  grpc::ServerWriter<v1::FrameChunk>* writer) {
  Admission::Ticket ticket;
  if (grpc::Status admit = state_->Admit(*context, "GetSessionFrames", &ticket); !admit.ok()) {
    return admit;
  }
  if (request->first_frame() < 0) return Invalid("first_frame must be >= 0");
  if (request->max_frames() < 0) return Invalid("max_frames must be >= 0");
  if (request->chunk_frames() < 0 || request->chunk_frames() > kMaxChunkFrames) {
    return Invalid(absl::StrCat("chunk_frames must be in [1, ", kMaxChunkFrames, "] (0: the default), got ",
                                request->chunk_frames()));
  }
  absl::StatusOr<storage::SessionInfo> info =
      state_->repository->GetSessionInfo(storage::SessionId{request->session_id()});
  if (!info.ok()) return ToGrpcStatus(info.status());
  // A frame takes its descriptor's 4·D bytes plus ~100 for timestamp,
  // pose, odometry and framing; a chunk must fit the message limit.
  const int64_t frame_bytes = 4 * int64_t{info->descriptor_dim} + 100;
  const int fitting = static_cast<int>(std::clamp<int64_t>(
      state_->config.max_message_bytes * 9 / 10 / frame_bytes, 1, kMaxChunkFrames));
  const int chunk_frames =
      request->chunk_frames() == 0 ? std::min(kDefaultChunkFrames, fitting) : request->chunk_frames();
  if (chunk_frames > fitting) {
    return ToGrpcStatus(absl::ResourceExhaustedError(absl::StrCat(
        "chunk_frames ", chunk_frames, " of ", info->descriptor_dim,
        "-d frames would exceed the server's message limit of ", state_->config.max_message_bytes,
        " bytes (max_message_bytes); ask for at most ", fitting)));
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
