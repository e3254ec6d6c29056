// A typed C++ client of the FlatVPR map service (proto/flatvpr/v1).
//
// Wraps the generated gRPC stubs: every call returns absl::Status /
// absl::StatusOr with the server's status code (see grpc_status.h) and takes
// or returns the API's own messages where they are already the natural
// result type (SessionInfo, MapInfo, JobProgress, ...). Descriptors are
// passed as flatvpr::DescriptorMatrix (row-major float32) and encoded as the
// API's little-endian float32 bytes here, in one place.
//
// A Client owns one channel. Its methods are thread-safe (gRPC stubs are) and
// may be called concurrently; each call blocks until its answer arrives or
// the per-call deadline (ClientOptions::call_timeout) passes.
#ifndef FLATVPR_CLIENT_CLIENT_H_
#define FLATVPR_CLIENT_CLIENT_H_

#include <grpcpp/channel.h>
#include <grpcpp/client_context.h>
#include <grpcpp/generic/generic_stub.h>

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "client/bidi_call.h"
// Session, Pose2 and DescriptorMatrix: the records the I/O module reads and
// writes (a world folder's sessions), which the client uploads and downloads.
#include "core/io/world_folder.h"
#include "flatvpr/v1/adapters.grpc.pb.h"
#include "flatvpr/v1/admin.grpc.pb.h"
#include "flatvpr/v1/evaluation.grpc.pb.h"
#include "flatvpr/v1/jobs.grpc.pb.h"
#include "flatvpr/v1/localization.grpc.pb.h"
#include "flatvpr/v1/maps.grpc.pb.h"
#include "flatvpr/v1/pgo.grpc.pb.h"
#include "flatvpr/v1/queries.grpc.pb.h"
#include "flatvpr/v1/sessions.grpc.pb.h"

namespace flatvpr::client {

// Connection and call settings.
struct ClientOptions {
  // How long Connect waits for the channel to become ready.
  absl::Duration connect_timeout = absl::Seconds(5);
  // Deadline of every unary call; long work (training, building) runs as a
  // job and is followed with WatchJob, which has no deadline.
  absl::Duration call_timeout = absl::Seconds(600);
  // Largest message the client accepts (answers of batch queries, exports).
  int max_receive_message_bytes = 256 << 20;
  // Frames per upload message are chosen so a message stays under this size,
  // well below the server's 4 MiB default limit.
  int upload_chunk_bytes = 1 << 20;
  // API key sent on every call as "authorization: Bearer <api_key>" (empty:
  // none, for a server without keys).
  std::string api_key;
  // TLS: the PEM CA that signed the server's certificate (empty: plaintext),
  // and for mutual TLS the client's own PEM certificate chain and key.
  std::string tls_ca_path;
  std::string tls_cert_path;
  std::string tls_key_path;

  // InvalidArgument for a non-positive timeout or size, a client
  // certificate without its key (or without a CA), or an unreadable PEM.
  absl::Status Validate() const;
};

// Progress of an upload: frames sent so far out of the session's total.
using UploadProgressFn = std::function<void(int64_t frames_sent, int64_t num_frames)>;
// Called with every progress message of a watched job.
using JobProgressFn = std::function<void(const v1::JobProgress& progress)>;

// Pseudo-descriptors reconstructed by the server (Client::Reconstruct).
struct Reconstruction {
  DescriptorMatrix descriptors;       // N × D, the map's adapted space
  std::vector<double> arc_lengths_m;  // where each was reconstructed
  std::vector<Pose2> poses;           // the pose on the map's polyline there
};

// A QueryPlaceStream call: one request answered by one response, in order,
// for a robot that queries every frame. Not thread-safe (one caller drives
// it); the call ends when Finish is called or the object is destroyed
// (which cancels it).
class PlaceQueryStream {
 public:
  // Sends the rows of `descriptors` (raw, the map's dimension) as one
  // request tagged `tag` and waits for its answer. After an error the stream
  // is over: the status is the server's (e.g. InvalidArgument for a bad
  // descriptor) and every later call returns it again.
  absl::StatusOr<v1::QueryPlaceResponse> Query(const DescriptorMatrix& descriptors, uint64_t tag);
  // Half-closes the stream and returns the call's final status.
  absl::Status Finish() { return call_.Finish(); }

 private:
  friend class Client;
  PlaceQueryStream(std::string target, int64_t map_id, int k, v1::SearchMode mode,
                   std::unique_ptr<grpc::ClientContext> context,
                   std::unique_ptr<grpc::ClientReaderWriter<v1::QueryPlaceRequest,
                                                            v1::QueryPlaceResponse>> stream)
      : map_id_(map_id),
        k_(k),
        mode_(mode),
        call_(std::move(target), std::move(context), std::move(stream)) {}

  int64_t map_id_;
  int k_;
  v1::SearchMode mode_;
  BidiCall<v1::QueryPlaceRequest, v1::QueryPlaceResponse> call_;
};

// A QueryPlaceSequenceStream call: a robot sends its sliding window of the
// last L frames each time it wants an answer; one response per request, in
// order. Not thread-safe; the call ends with Finish or destruction.
class SequenceQueryStream {
 public:
  // The end places of the sequence `descriptors` (raw, oldest first) with
  // the L − 1 odometry distances `step_m` between its frames. After an error
  // the stream is over, as PlaceQueryStream.
  absl::StatusOr<v1::QueryPlaceSequenceResponse> Query(const DescriptorMatrix& descriptors,
                                                       const std::vector<double>& step_m,
                                                       uint64_t tag);
  absl::Status Finish() { return call_.Finish(); }

 private:
  friend class Client;
  SequenceQueryStream(std::string target, int64_t map_id, int k,
                      std::unique_ptr<grpc::ClientContext> context,
                      std::unique_ptr<grpc::ClientReaderWriter<
                          v1::QueryPlaceSequenceRequest, v1::QueryPlaceSequenceResponse>> stream)
      : map_id_(map_id), k_(k), call_(std::move(target), std::move(context), std::move(stream)) {}

  int64_t map_id_;
  int k_;
  BidiCall<v1::QueryPlaceSequenceRequest, v1::QueryPlaceSequenceResponse> call_;
};

// A Localize call: one particle filter on the server, fed odometry
// increments and raw descriptors in the robot's order, each answered with
// the filter's estimate. Not thread-safe (one caller drives it); the filter
// ends with the call (Finish, or destruction, which cancels it).
class LocalizeStream {
 public:
  // The answer to the start message (step 0: the initial particle cloud).
  const v1::LocalizeResponse& start_response() const { return start_response_; }

  // A motion update with the increment since the previous message, in the
  // previous robot frame. Errors end the stream, as PlaceQueryStream::Query.
  absl::StatusOr<v1::LocalizeResponse> Odometry(const Pose2& increment, uint64_t tag = 0);
  // An observation update with one raw descriptor of the map's dimension.
  absl::StatusOr<v1::LocalizeResponse> Observe(const Eigen::Ref<const Eigen::VectorXf>& descriptor,
                                               uint64_t tag = 0);
  // Sets the shared heading (e.g. from a compass).
  absl::StatusOr<v1::LocalizeResponse> SetHeading(double heading_rad, uint64_t tag = 0);
  // Any message, as is (tests use it to send malformed ones).
  absl::StatusOr<v1::LocalizeResponse> Send(const v1::LocalizeRequest& request) {
    return call_.Call(request);
  }
  // Half-closes the stream and returns the call's final status.
  absl::Status Finish() { return call_.Finish(); }

 private:
  friend class Client;
  LocalizeStream(std::string target, std::unique_ptr<grpc::ClientContext> context,
                 std::unique_ptr<grpc::ClientReaderWriter<v1::LocalizeRequest,
                                                          v1::LocalizeResponse>> stream)
      : call_(std::move(target), std::move(context), std::move(stream)) {}

  BidiCall<v1::LocalizeRequest, v1::LocalizeResponse> call_;
  v1::LocalizeResponse start_response_;
};

// A backup written by Client::Backup.
struct BackupResult {
  int64_t bytes = 0;
  std::string sha256_hex;  // checked against the server's
  int schema_version = 0;
};

// What an upload needs besides the frames.
struct UploadSpec {
  std::string name;             // session name (the Session's own name when empty)
  std::string season;           // season/date label (may be empty)
  std::string idempotency_key;  // optional; a re-sent upload with it is not stored twice
};

class Client {
 public:
  // Opens a channel to `target` ("host:port") and waits up to
  // options.connect_timeout for it to become ready.
  // Errors: InvalidArgument for bad options or an empty target; Unavailable
  // ("cannot reach flatvpr-server at <target>: ...") when it does not connect.
  static absl::StatusOr<std::unique_ptr<Client>> Connect(const std::string& target,
                                                         const ClientOptions& options = {});

  const std::string& target() const { return target_; }

  // The standard grpc.health.v1 check of the whole server: OK when SERVING;
  // Unavailable when NOT_SERVING or unreachable.
  absl::Status Health();

  // --- sessions ---
  // Streams `session` (header, then chunks of frames), returning once the
  // server has committed it. `progress` (optional) is called after every chunk.
  absl::StatusOr<v1::UploadSessionResponse> UploadSession(const Session& session,
                                                          const UploadSpec& spec,
                                                          const UploadProgressFn& progress = {});
  // Every stored session (all pages).
  absl::StatusOr<std::vector<v1::SessionInfo>> ListSessions();
  absl::StatusOr<v1::SessionInfo> GetSession(int64_t session_id);
  absl::Status DeleteSession(int64_t session_id);
  // A stored session, frames and all (GetSession + GetSessionFrames): name,
  // timestamps, poses, raw descriptors and odometry when it has it.
  absl::StatusOr<Session> DownloadSession(int64_t session_id);

  // --- adapters ---
  // Starts a training job; returns its job id.
  absl::StatusOr<int64_t> TrainAdapter(const v1::TrainAdapterRequest& request);
  absl::StatusOr<std::vector<v1::AdapterInfo>> ListAdapters();
  absl::StatusOr<v1::AdapterInfo> GetAdapter(int64_t adapter_id);
  absl::Status DeleteAdapter(int64_t adapter_id);

  // --- jobs ---
  // Follows a job until it reaches a terminal state, calling `progress` with
  // each message; returns the last one (whatever its state: the caller
  // inspects state/status_code). Errors: those of the stream (NotFound, ...).
  absl::StatusOr<v1::JobProgress> WatchJob(int64_t job_id, const JobProgressFn& progress = {});
  absl::StatusOr<v1::JobProgress> CancelJob(int64_t job_id);
  absl::StatusOr<v1::JobProgress> GetJob(int64_t job_id);
  // Jobs, newest first: the newest `max_jobs` (0: all), page by page.
  absl::StatusOr<std::vector<v1::JobProgress>> ListJobs(int max_jobs = 0);

  // --- maps ---
  absl::StatusOr<v1::BuildMapResponse> BuildMap(const v1::BuildMapRequest& request);
  // Every stored map (all pages: ListMaps answers a page at a time).
  absl::StatusOr<std::vector<v1::MapInfo>> ListMaps();
  // One page, as the server answers it (page_size, page_token).
  absl::StatusOr<v1::ListMapsResponse> ListMapsPage(const v1::ListMapsRequest& request);
  absl::StatusOr<v1::MapInfo> GetMap(int64_t map_id);
  absl::Status DeleteMap(int64_t map_id);
  // The bytes of the map's self-describing file.
  absl::StatusOr<std::string> ExportMap(int64_t map_id);
  // Uploads a map file (as ExportMap gives it) in chunks; `name` (may be
  // empty) labels the new map.
  absl::StatusOr<v1::ImportMapResponse> ImportMap(const std::string& file_bytes,
                                                  const std::string& name);

  // --- queries ---
  // Top-k places of each row of `descriptors` (raw, the map's dimension),
  // in one call, within `prior` when given ("I am roughly here"). Returns
  // one PlaceList per row.
  absl::StatusOr<std::vector<v1::PlaceList>> QueryPlace(int64_t map_id,
                                                        const DescriptorMatrix& descriptors, int k,
                                                        v1::SearchMode mode,
                                                        const v1::PlacePrior* prior = nullptr);
  // As above with a prepared request (the load generator reuses one).
  absl::StatusOr<v1::QueryPlaceResponse> QueryPlaceRaw(const v1::QueryPlaceRequest& request);
  // Opens a QueryPlaceStream on `map_id` (k places per query, `mode`). The
  // stream has no deadline; errors of the map arrive with the first answer.
  absl::StatusOr<std::unique_ptr<PlaceQueryStream>> OpenPlaceQueryStream(int64_t map_id, int k,
                                                                        v1::SearchMode mode);
  // The top-k places of the last of L frames (`descriptors`, raw, oldest
  // first) matched as a sequence along the route, with the L − 1 odometry
  // distances `step_m` between them (default slack, both directions).
  absl::StatusOr<v1::PlaceList> QueryPlaceSequence(int64_t map_id,
                                                   const DescriptorMatrix& descriptors,
                                                   const std::vector<double>& step_m, int k);
  // As above with a prepared request (slack, direction, tag).
  absl::StatusOr<v1::QueryPlaceSequenceResponse> QueryPlaceSequenceRaw(
      const v1::QueryPlaceSequenceRequest& request);
  // Opens a QueryPlaceSequenceStream on `map_id` (k places per answer).
  absl::StatusOr<std::unique_ptr<SequenceQueryStream>> OpenSequenceQueryStream(int64_t map_id,
                                                                              int k);
  // Opens a Localize stream with `start` (its map and filter options) and
  // waits for the start's answer. Errors of the start (unknown map, options
  // out of range) are returned here. The stream has no deadline.
  absl::StatusOr<std::unique_ptr<LocalizeStream>> OpenLocalizeStream(
      const v1::LocalizeStart& start);
  // Pseudo-descriptors of a map at arc lengths (metres along its route) or
  // at planar positions (projected onto the route first).
  absl::StatusOr<Reconstruction> Reconstruct(int64_t map_id,
                                             const std::vector<double>& arc_lengths_m);
  absl::StatusOr<Reconstruction> ReconstructAtPositions(
      int64_t map_id, const std::vector<Eigen::Vector2d>& positions_m);

  // --- administration ---
  // An online backup of the server's database into the local file
  // `out_path` (written as `<out_path>.partial`, renamed when the size and
  // SHA-256 match what the server sent; DataLoss otherwise). Admin role.
  absl::StatusOr<BackupResult> Backup(const std::string& out_path);

  // --- evaluation ---
  absl::StatusOr<v1::EvaluateMapResponse> Evaluate(const v1::EvaluateMapRequest& request);

  // --- pose graphs ---
  // One OptimizePoseGraph call (a graph of the request or a stored session).
  absl::StatusOr<v1::OptimizePoseGraphResponse> OptimizePoseGraph(
      const v1::OptimizePoseGraphRequest& request);

  // The query stub, for callers that drive asynchronous calls themselves;
  // they call Authorize on each call's context.
  v1::QueryService::Stub* query_stub() { return queries_.get(); }
  // Adds the API key's metadata (when there is one) to `context`.
  void Authorize(grpc::ClientContext* context) const;

 private:
  Client(std::string target, ClientOptions options, std::shared_ptr<grpc::Channel> channel);

  // Sets the per-call deadline and the API key on `context`.
  void PrepareUnary(grpc::ClientContext* context) const;
  absl::Status Convert(const grpc::Status& status) const;
  absl::StatusOr<Reconstruction> ReconstructRaw(const v1::ReconstructRequest& request);
  // Every item of a paged List RPC: `call` sends one page's request,
  // `items_of` picks the items out of its answer.
  template <typename Item, typename Request, typename Response, typename Call, typename ItemsOf>
  absl::StatusOr<std::vector<Item>> ListAllPages(Call call, ItemsOf items_of);

  std::string target_;
  ClientOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::SessionService::Stub> sessions_;
  std::unique_ptr<v1::AdapterService::Stub> adapters_;
  std::unique_ptr<v1::JobService::Stub> jobs_;
  std::unique_ptr<v1::MapService::Stub> maps_;
  std::unique_ptr<v1::QueryService::Stub> queries_;
  std::unique_ptr<v1::EvaluationService::Stub> evaluation_;
  std::unique_ptr<v1::PoseGraphService::Stub> pose_graphs_;
  std::unique_ptr<v1::LocalizationService::Stub> localization_;
  std::unique_ptr<v1::AdminService::Stub> admin_;
  grpc::GenericStub generic_;  // the health check (no generated stub ships for it)
};

// Encodes rows of `descriptors` as the API's little-endian float32 bytes.
std::string EncodeDescriptors(const DescriptorMatrix& descriptors);
// The inverse: `bytes` as rows of `descriptor_dim` floats. InvalidArgument
// when descriptor_dim < 1 or the size is not a multiple of 4·descriptor_dim.
absl::StatusOr<DescriptorMatrix> DecodeDescriptors(const std::string& bytes, int descriptor_dim);

}  // namespace flatvpr::client

#endif  // FLATVPR_CLIENT_CLIENT_H_
