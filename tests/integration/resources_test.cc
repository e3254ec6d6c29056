// Memory, connection and answer bounds against the real server binary
// (issue 13, items 4–9 and 14): buffers grow with what arrives, under a
// server-wide budget, and quiet streams are cut off; one client cannot take
// every stream or connection; listings come in pages; imported metadata is
// validated like every name; logs and metrics record what the client got
// and cannot be forged; and the small holes of item 14.
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>

#include <chrono>
#include <fstream>
#include <random>
#include <regex>
#include <thread>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"
#include "core/map/map_codec.h"
#include "server/auth.h"
#include "server/paging.h"
#include "tests/common/http_get.h"
#include "tests/integration/service_fixture.h"

namespace flatvpr::integration {
namespace {

using Clock = std::chrono::steady_clock;

constexpr char kReadKey[] = "read-key-7d2a";
constexpr char kOtherReadKey[] = "read-key-0b9e";
constexpr char kWriteKey[] = "write-key-55c1";

// The address space of process `pid`, bytes (VmSize of /proc/PID/status):
// a reservation (std::vector::reserve) takes address space at once, and
// under an address-space limit or strict overcommit it is what fails.
int64_t AddressSpaceBytes(pid_t pid) {
  std::ifstream status(absl::StrCat("/proc/", pid, "/status"));
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind("VmSize:", 0) != 0) continue;
    int64_t kib = 0;
    const std::vector<std::string> parts =
        absl::StrSplit(line, absl::ByAnyChar(" \t"), absl::SkipEmpty());
    if (parts.size() >= 2 && absl::SimpleAtoi(parts[1], &kib)) return kib * 1024;
  }
  return -1;
}

// A channel of its own (its own TCP connection: gRPC shares subchannels
// between channels of equal arguments).
std::shared_ptr<grpc::Channel> OwnChannel(const std::string& target, int index) {
  grpc::ChannelArguments args;
  args.SetInt("flatvpr.test.connection", index);
  args.SetMaxReceiveMessageSize(64 << 20);
  return grpc::CreateCustomChannel(target, grpc::InsecureChannelCredentials(), args);
}

bool Connects(const std::shared_ptr<grpc::Channel>& channel, std::chrono::milliseconds timeout) {
  return channel->WaitForConnected(std::chrono::system_clock::now() + timeout);
}

// A raw unary call of `method` with `body` as the serialized request.
grpc::Status RawCall(const std::shared_ptr<grpc::Channel>& channel, const std::string& method,
                     const std::string& body, const std::vector<std::string>& keys = {}) {
  grpc::GenericStub stub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  for (const std::string& key : keys) context.AddMetadata("authorization", "Bearer " + key);
  grpc::Slice slice(body);
  grpc::ByteBuffer request(&slice, 1);
  grpc::ByteBuffer response;
  grpc::Status status;
  bool done = false;
  std::mutex mu;
  std::condition_variable cv;
  stub.UnaryCall(&context, method, grpc::StubOptions(), &request, &response,
                 [&](grpc::Status s) {
                   std::lock_guard<std::mutex> lock(mu);
                   status = std::move(s);
                   done = true;
                   cv.notify_one();
                 });
  std::unique_lock<std::mutex> lock(mu);
  cv.wait(lock, [&] { return done; });
  return status;
}

// The value of the Prometheus sample `series` (full name with labels), or -1.
double Sample(const std::string& text, const std::string& series) {
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    if (!absl::StartsWith(line, series + " ")) continue;
    double value = 0;
    if (absl::SimpleAtod(line.substr(series.size() + 1), &value)) return value;
  }
  return -1;
}

class ResourcesTest : public ServiceTest {
 protected:
  std::string KeyConfig() {
    const std::string path = dir_.File("keys.jsonc");
    std::ofstream(path) << absl::StrCat(R"({"api_keys": [
      {"name": "robot-a", "role": "read", "sha256": ")", server::Sha256Hex(kReadKey), R"("},
      {"name": "robot-b", "role": "read", "sha256": ")", server::Sha256Hex(kOtherReadKey), R"("},
      {"name": "mapper", "role": "write", "sha256": ")", server::Sha256Hex(kWriteKey), R"("}]})");
    return path;
  }
};

// Item 4. Reproduction: an upload header declaring 10^6 frames of dim 512
// (~100 bytes) reserved ~2 GiB; an ImportMap's first chunk reserved its
// declared total_bytes (up to 1 GiB); an unfinished 100 MiB upload held 184
// MiB for as long as its client liked, then committed.
// Holds an upload whose header declares 10^6 frames of dim 512 (2 GiB) and
// an import whose first chunk declares 1 GiB, each open after its first
// message; Finish() waits for the server to end them.
struct DeclaredStreams {
  explicit DeclaredStreams(const std::shared_ptr<grpc::Channel>& channel)
      : sessions(v1::SessionService::NewStub(channel)), maps(v1::MapService::NewStub(channel)) {
    upload = sessions->UploadSession(&upload_context, &upload_response);
    v1::UploadSessionRequest header;
    header.mutable_header()->set_name("declared");
    header.mutable_header()->set_descriptor_dim(512);
    header.mutable_header()->set_num_frames(1000000);
    EXPECT_TRUE(upload->Write(header));
    import = maps->ImportMap(&import_context, &import_response);
    v1::MapFileChunk first;
    first.set_total_bytes(int64_t{1} << 30);
    first.set_data("FVPM");
    EXPECT_TRUE(import->Write(first));
  }
  std::unique_ptr<v1::SessionService::Stub> sessions;
  std::unique_ptr<v1::MapService::Stub> maps;
  grpc::ClientContext upload_context, import_context;
  v1::UploadSessionResponse upload_response;
  v1::ImportMapResponse import_response;
  std::unique_ptr<grpc::ClientWriter<v1::UploadSessionRequest>> upload;
  std::unique_ptr<grpc::ClientWriter<v1::MapFileChunk>> import;
};

// Item 4. Reproduction: an upload header declaring 10^6 frames of dim 512
// (~100 bytes) reserved ~2 GiB; an ImportMap's first chunk reserved its
// declared total_bytes (up to 1 GiB). Measured as the server's address
// space (+3.2 GiB before the fix).
TEST_F(ResourcesTest, DeclaredSizesReserveNothing) {
  StartServer();
  const int64_t idle_bytes = AddressSpaceBytes(server_->pid());
  ASSERT_GT(idle_bytes, 0);
  {
    DeclaredStreams streams(OwnChannel(server_->target(), 1));
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    const int64_t held_bytes = AddressSpaceBytes(server_->pid());
    std::printf("server address space: %.0f MiB idle, %.0f MiB holding a 2 GiB header and a "
                "1 GiB import\n",
                idle_bytes / 1048576.0, held_bytes / 1048576.0);
    // The streams' threads take some (stacks, allocator arenas); the
    // declared 3 GiB would take it all.
    EXPECT_LT(held_bytes - idle_bytes, int64_t{1} << 30);
    streams.upload_context.TryCancel();
    streams.import_context.TryCancel();
    (void)streams.upload->Finish();
    (void)streams.import->Finish();
  }
  EXPECT_TRUE(client_->ListSessions()->empty());
}

// Item 4. Reproduction: an unfinished 100 MiB upload held 184 MiB for as
// long as its client liked, then committed.
TEST_F(ResourcesTest, QuietStreamsAreCutOffAndStoreNothing) {
  StartServer({"--log-level", "warn", "--limit", "stream_idle_timeout_ms=800"});
  DeclaredStreams streams(OwnChannel(server_->target(), 1));
  // Both go quiet: the server ends them after the idle timeout.
  const Clock::time_point quiet = Clock::now();
  const grpc::Status upload_status = streams.upload->Finish();
  const grpc::Status import_status = streams.import->Finish();
  const double waited_s = std::chrono::duration<double>(Clock::now() - quiet).count();
  EXPECT_EQ(upload_status.error_code(), grpc::StatusCode::CANCELLED) << upload_status.error_message();
  EXPECT_EQ(import_status.error_code(), grpc::StatusCode::CANCELLED) << import_status.error_message();
  EXPECT_LT(waited_s, 10.0);
  EXPECT_TRUE(client_->ListSessions()->empty());
  EXPECT_TRUE(client_->ListMaps()->empty());
  EXPECT_TRUE(absl::StrContains(server_->Log(), "stream_idle_timeout_ms")) << server_->Log();
  // A client that keeps sending is not cut off, however long it takes in
  // all: small chunks 100 ms apart, 1.5 s or more for the upload.
  client::ClientOptions slow_options;
  slow_options.upload_chunk_bytes = 8 << 10;
  absl::StatusOr<std::unique_ptr<Client>> slow = Client::Connect(server_->target(), slow_options);
  ASSERT_TRUE(slow.ok());
  const Clock::time_point slow_start = Clock::now();
  absl::StatusOr<v1::UploadSessionResponse> slow_upload = (*slow)->UploadSession(
      world_[0], {.name = "slow", .season = "", .idempotency_key = ""},
      [](int64_t, int64_t) { std::this_thread::sleep_for(std::chrono::milliseconds(100)); });
  ASSERT_TRUE(slow_upload.ok()) << slow_upload.status();
  EXPECT_GT(std::chrono::duration<double>(Clock::now() - slow_start).count(), 1.0);
}

TEST_F(ResourcesTest, UploadsInProgressShareOneByteBudget) {
  StartServer({"--log-level", "warn", "--limit", "max_inflight_upload_bytes=1000000"});
  // 20,000 frames of 32 floats: 2.6 MB of descriptors, over the budget.
  Session big;
  big.name = "big";
  big.descriptors = DescriptorMatrix::Constant(20000, kDim, 0.1f);
  for (int i = 0; i < 20000; ++i) {
    big.timestamps_s.push_back(i);
    big.poses.push_back({1.0 * i, 0.0, 0.0});
  }
  absl::StatusOr<v1::UploadSessionResponse> refused =
      client_->UploadSession(big, {.name = "big", .season = "", .idempotency_key = ""});
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kResourceExhausted) << refused.status();
  EXPECT_TRUE(absl::StrContains(refused.status().message(), "max_inflight_upload_bytes"))
      << refused.status();
  EXPECT_TRUE(client_->ListSessions()->empty());
  // What fits goes through, and the budget is whole again afterwards.
  EXPECT_TRUE(client_->UploadSession(world_[0], {.name = "s", .season = "", .idempotency_key = ""}).ok());
  EXPECT_TRUE(client_->UploadSession(world_[1], {.name = "t", .season = "", .idempotency_key = ""}).ok());
}

// Item 5. Reproduction: 20 idle QueryPlaceStreams of one read key over 3
// connections made UploadSession and WatchJob answer UNAVAILABLE for every
// other client; 400 silent TCP connections and 1,000 header-only calls
// stayed open ≥ 45 s, uncounted.
TEST_F(ResourcesTest, OneClientCannotTakeEveryStream) {
  StartServer({"--log-level", "warn", "--config", KeyConfig(), "--limit",
               "max_streams_per_client=3", "--limit", "max_open_streams=8"});
  client::ClientOptions writer_options;
  writer_options.api_key = kWriteKey;
  absl::StatusOr<std::unique_ptr<Client>> writer = Client::Connect(server_->target(), writer_options);
  ASSERT_TRUE(writer.ok()) << writer.status();
  std::swap(client_, *writer);
  const std::vector<int64_t> ids = UploadWorld();
  ASSERT_EQ(ids.size(), world_.size());
  const int64_t map_id = BuildMapWithTraining(ids[0]);
  ASSERT_GT(map_id, 0);
  const DescriptorMatrix one = world_[1].descriptors.topRows(1);

  // robot-a holds its 3 streams over 3 connections.
  std::vector<std::unique_ptr<Client>> connections;
  std::vector<std::unique_ptr<client::PlaceQueryStream>> held;
  for (int i = 0; i < 4; ++i) {
    client::ClientOptions options;
    options.api_key = kReadKey;
    absl::StatusOr<std::unique_ptr<Client>> c = Client::Connect(server_->target(), options);
    ASSERT_TRUE(c.ok()) << c.status();
    connections.push_back(*std::move(c));
  }
  for (int i = 0; i < 3; ++i) {
    auto stream = connections[i]->OpenPlaceQueryStream(map_id, 3, v1::SEARCH_MODE_DENSE);
    ASSERT_TRUE(stream.ok()) << stream.status();
    ASSERT_TRUE((*stream)->Query(one, i).ok());
    held.push_back(*std::move(stream));
  }
  auto fourth = connections[3]->OpenPlaceQueryStream(map_id, 3, v1::SEARCH_MODE_DENSE);
  ASSERT_TRUE(fourth.ok());
  absl::StatusOr<v1::QueryPlaceResponse> refused = (*fourth)->Query(one, 4);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kResourceExhausted) << refused.status();
  EXPECT_TRUE(absl::StrContains(refused.status().message(), "robot-a"));
  EXPECT_TRUE(absl::StrContains(refused.status().message(), "max_streams_per_client"));
  // Every other client still streams: uploads, job watches, queries.
  EXPECT_TRUE(client_->UploadSession(world_[2], {.name = "more", .season = "", .idempotency_key = ""}).ok());
  v1::TrainAdapterRequest train;
  train.add_session_ids(ids[1]);
  *train.mutable_parameters() = ShortTraining();
  absl::StatusOr<int64_t> job = client_->TrainAdapter(train);
  ASSERT_TRUE(job.ok());
  EXPECT_TRUE(client_->WatchJob(*job).ok());
  client::ClientOptions b_options;
  b_options.api_key = kOtherReadKey;
  absl::StatusOr<std::unique_ptr<Client>> b = Client::Connect(server_->target(), b_options);
  ASSERT_TRUE(b.ok());
  auto b_stream = (*b)->OpenPlaceQueryStream(map_id, 3, v1::SEARCH_MODE_DENSE);
  ASSERT_TRUE(b_stream.ok());
  EXPECT_TRUE((*b_stream)->Query(one, 9).ok());
  EXPECT_TRUE((*b_stream)->Finish().ok());
  for (auto& stream : held) EXPECT_TRUE(stream->Finish().ok());
}

TEST_F(ResourcesTest, ConnectionsAreBoundedAndSilentOrIdleOnesClosed) {
  StartServer({"--log-level", "warn", "--limit", "max_connections=3", "--limit",
               "handshake_timeout_ms=500", "--limit", "connection_idle_timeout_ms=1500"});
  // The fixture's client holds one connection; two more fit, a fourth not.
  // (The start-up probe's connection may take a moment to close.)
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  std::vector<std::shared_ptr<grpc::Channel>> channels;
  for (int i = 1; i <= 2; ++i) {
    channels.push_back(OwnChannel(server_->target(), i));
    ASSERT_TRUE(Connects(channels.back(), std::chrono::seconds(5))) << i;
    EXPECT_TRUE(RawCall(channels.back(), "/flatvpr.v1.SessionService/ListSessions", "").ok());
  }
  auto fourth = OwnChannel(server_->target(), 3);
  const grpc::Status refused = RawCall(fourth, "/flatvpr.v1.SessionService/ListSessions", "");
  EXPECT_EQ(refused.error_code(), grpc::StatusCode::UNAVAILABLE) << refused.error_message();
  EXPECT_TRUE(absl::StrContains(server_->Log(), "refused a connection")) << server_->Log();

  // Connections without calls are closed after connection_idle_timeout_ms,
  // which makes room again.
  const Clock::time_point idle_since = Clock::now();
  bool went_idle = false;
  while (!went_idle && Clock::now() - idle_since < std::chrono::seconds(10)) {
    went_idle = channels.front()->GetState(false) == GRPC_CHANNEL_IDLE;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  EXPECT_TRUE(went_idle) << "an idle connection stayed open";
  bool admitted = false;
  for (int attempt = 0; attempt < 100 && !admitted; ++attempt) {
    admitted = RawCall(fourth, "/flatvpr.v1.SessionService/ListSessions", "").ok();
    if (!admitted) std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_TRUE(admitted);

  // A silent TCP connection (no HTTP/2 preface) is closed after the
  // handshake timeout. The server sends its HTTP/2 settings at once; then,
  // waiting for the client's in vain, it closes.
  const int port = std::stoi(server_->target().substr(server_->target().rfind(':') + 1));
  const int silent = socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in address{};
  address.sin_family = AF_INET;
  address.sin_port = htons(static_cast<uint16_t>(port));
  address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(connect(silent, reinterpret_cast<sockaddr*>(&address), sizeof(address)), 0);
  const Clock::time_point opened = Clock::now();
  bool closed = false;
  while (!closed && Clock::now() - opened < std::chrono::seconds(10)) {
    pollfd p{silent, POLLIN, 0};
    if (poll(&p, 1, 1000) != 1) continue;
    char buffer[256];
    closed = recv(silent, buffer, sizeof(buffer), 0) <= 0;
  }
  EXPECT_TRUE(closed);
  const double closed_after_s = std::chrono::duration<double>(Clock::now() - opened).count();
  std::printf("silent TCP connection closed after %.2f s (handshake_timeout_ms 500)\n",
              closed_after_s);
  EXPECT_LT(closed_after_s, 5.0);
  close(silent);
}

// Item 6. Reproduction: ListMaps/ListSessions had no pagination; four
// imported maps with a 1 MB session_name made ListMaps fail for every client
// (and the log said code=OK).
TEST_F(ResourcesTest, ListingsComeInPagesThatFitTheMessageLimit) {
  StartServer({"--log-level", "warn", "--max-message-bytes", "16384"});
  for (int i = 0; i < 30; ++i) {
    Session tiny;
    tiny.timestamps_s = {0.0, 1.0};
    tiny.poses = {{0, 0, 0}, {1, 0, 0}};
    tiny.descriptors = DescriptorMatrix::Constant(2, 4, 0.5f);
    ASSERT_TRUE(client_
                    ->UploadSession(tiny, {.name = absl::StrCat("session-", i, "-",
                                                                std::string(200, 'n')),
                                           .season = std::string(200, 's'),
                                           .idempotency_key = ""})
                    .ok());
  }
  auto stub = v1::SessionService::NewStub(OwnChannel(server_->target(), 1));
  std::vector<int64_t> seen;
  std::string token;
  int pages = 0;
  do {
    grpc::ClientContext context;
    v1::ListSessionsRequest request;
    request.set_page_size(1000);
    request.set_page_token(token);
    v1::ListSessionsResponse response;
    const grpc::Status status = stub->ListSessions(&context, request, &response);
    ASSERT_TRUE(status.ok()) << status.error_message();
    EXPECT_LE(response.ByteSizeLong(), 16384u);
    for (const v1::SessionInfo& s : response.sessions()) seen.push_back(s.session_id());
    token = response.next_page_token();
    ++pages;
  } while (!token.empty() && pages < 100);
  EXPECT_EQ(seen.size(), 30u);
  EXPECT_GT(pages, 1) << "16 KiB cannot hold 30 sessions of ~500 bytes";
  EXPECT_TRUE(std::is_sorted(seen.begin(), seen.end()));
  // page_size is honoured; bad requests are INVALID_ARGUMENT.
  grpc::ClientContext small_context;
  v1::ListSessionsRequest small;
  small.set_page_size(7);
  v1::ListSessionsResponse small_page;
  ASSERT_TRUE(stub->ListSessions(&small_context, small, &small_page).ok());
  EXPECT_EQ(small_page.sessions_size(), 7);
  for (const auto& [size, token_text] : std::vector<std::pair<int, std::string>>{
           {-1, ""}, {10, "not-a-token"}, {10, server::PageToken("maps", 3)}}) {
    grpc::ClientContext context;
    v1::ListSessionsRequest bad;
    bad.set_page_size(size);
    bad.set_page_token(token_text);
    v1::ListSessionsResponse ignored;
    EXPECT_EQ(stub->ListSessions(&context, bad, &ignored).error_code(),
              grpc::StatusCode::INVALID_ARGUMENT)
        << size << " " << token_text;
  }
  // The client library and the CLI page through everything.
  EXPECT_EQ(client_->ListSessions()->size(), 30u);
  const CommandResult cli = RunCli(server_->target(), {"--json", "sessions"});
  ASSERT_EQ(cli.exit_code, 0) << cli.err;
  EXPECT_EQ(ParseJson(cli).size(), 30u);
}

TEST_F(ResourcesTest, JobsAreListedNewestFirstInPages) {
  StartServer();
  const std::vector<int64_t> ids = UploadWorld();
  std::vector<int64_t> job_ids;
  for (int i = 0; i < 3; ++i) {
    v1::TrainAdapterRequest train;
    train.add_session_ids(ids[i]);
    *train.mutable_parameters() = ShortTraining();
    absl::StatusOr<int64_t> job = client_->TrainAdapter(train);
    ASSERT_TRUE(job.ok()) << job.status();
    job_ids.push_back(*job);
    ASSERT_TRUE(client_->WatchJob(*job).ok());
  }
  absl::StatusOr<std::vector<v1::JobProgress>> jobs = client_->ListJobs();
  ASSERT_TRUE(jobs.ok()) << jobs.status();
  ASSERT_EQ(jobs->size(), 3u);
  EXPECT_EQ((*jobs)[0].job_id(), job_ids[2]);
  EXPECT_EQ((*jobs)[2].job_id(), job_ids[0]);
  EXPECT_EQ((*jobs)[0].state(), v1::JOB_STATE_SUCCEEDED);
  EXPECT_EQ(client_->ListJobs(2)->size(), 2u);
  const CommandResult cli = RunCli(server_->target(), {"jobs", "--last", "2"});
  ASSERT_EQ(cli.exit_code, 0) << cli.err;
  EXPECT_TRUE(absl::StrContains(cli.out, "succeeded")) << cli.out;
}

// Item 7. Reproduction: a map file's provenance with ESC/CR/LF in
// session_name was stored, and `flatvpr maps` printed the escape sequences
// to the terminal; malformed JSON was accepted.
TEST_F(ResourcesTest, ImportedMetadataIsValidatedLikeEveryName) {
  StartServer();
  const std::vector<int64_t> ids = UploadWorld();
  const int64_t map_id = BuildMapWithTraining(ids[0]);
  ASSERT_GT(map_id, 0);
  absl::StatusOr<std::string> file = client_->ExportMap(map_id);
  ASSERT_TRUE(file.ok());
  absl::StatusOr<map::MapFileContents> contents = map::DecodeMapFile(*file);
  ASSERT_TRUE(contents.ok()) << contents.status();
  const std::string before = Snapshot();
  struct Bad {
    std::string provenance;
    std::string words;
  };
  for (const Bad& bad : std::vector<Bad>{
           {R"({"session_name": "evil\u001b[2J\r\nname"})", "session_name"},
           {R"({"session_name": "x)" + std::string(300, 'y') + R"("})", "256"},
           {"{\"session_name\": \"ltr\xE2\x80\xAEtxt\"}", "session_name"},
           {R"({"session_name": )", "not a JSON object"},
           {"[1, 2]", "not a JSON object"},
           {"{\"note\": \"" + std::string(70000, 'z') + "\"}", "limit"}}) {
    SCOPED_TRACE(bad.provenance.substr(0, 60));
    map::MapFileContents crafted = *contents;
    crafted.provenance_json = bad.provenance;
    absl::StatusOr<v1::ImportMapResponse> imported =
        client_->ImportMap(map::EncodeMapFile(crafted), "crafted");
    ASSERT_FALSE(imported.ok());
    EXPECT_EQ(imported.status().code(), absl::StatusCode::kInvalidArgument) << imported.status();
    EXPECT_TRUE(absl::StrContains(imported.status().message(), bad.words)) << imported.status();
  }
  // Item 14: a file of a newer format is FAILED_PRECONDITION (as the proto
  // says), a negative total_bytes INVALID_ARGUMENT.
  std::string newer = *file;
  newer[8] = 99;  // the format version, u32 little-endian at offset 8
  absl::StatusOr<v1::ImportMapResponse> too_new = client_->ImportMap(newer, "newer");
  ASSERT_FALSE(too_new.ok());
  EXPECT_EQ(too_new.status().code(), absl::StatusCode::kFailedPrecondition) << too_new.status();
  auto maps = v1::MapService::NewStub(OwnChannel(server_->target(), 1));
  grpc::ClientContext context;
  v1::ImportMapResponse response;
  auto writer = maps->ImportMap(&context, &response);
  v1::MapFileChunk chunk;
  chunk.set_total_bytes(-1);
  chunk.set_data(*file);
  writer->Write(chunk);
  writer->WritesDone();
  const grpc::Status negative = writer->Finish();
  EXPECT_EQ(negative.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << negative.error_message();
  EXPECT_TRUE(absl::StrContains(negative.error_message(), "total_bytes"));
  EXPECT_EQ(Snapshot(), before);
  // A valid non-ASCII name is kept as it is.
  map::MapFileContents fine = *contents;
  fine.provenance_json = R"({"session_name": "Öresund"})";
  absl::StatusOr<v1::ImportMapResponse> ok = client_->ImportMap(map::EncodeMapFile(fine), "Öresund");
  ASSERT_TRUE(ok.ok()) << ok.status();
  EXPECT_EQ(client_->GetMap(ok->map_id())->session_name(), "Öresund");
  const CommandResult listed = RunCli(server_->target(), {"maps"});
  EXPECT_TRUE(absl::StrContains(listed.out, "Öresund")) << listed.out;
}

// Item 8. Reproduction: QueryPlace of 4,096 queries × k = 100 failed to send
// ("Sent message larger than max (22,571,776 …)") and was logged and counted
// OK; Reconstruct of 100,000 points the same.
TEST_F(ResourcesTest, AnAnswerOverTheMessageLimitIsRefusedAndRecordedAsSuch) {
  absl::StatusOr<int> metrics_port = PickFreeLoopbackPort();
  ASSERT_TRUE(metrics_port.ok());
  StartServer({"--log-level", "info", "--metrics-listen",
               absl::StrCat("127.0.0.1:", *metrics_port)});
  const std::vector<int64_t> ids = UploadWorld();
  const int64_t map_id = BuildMapWithTraining(ids[0]);
  ASSERT_GT(map_id, 0);
  DescriptorMatrix queries(4096, kDim);
  for (int i = 0; i < 4096; ++i) queries.row(i) = world_[1].descriptors.row(i % world_[1].num_frames());
  absl::StatusOr<std::vector<v1::PlaceList>> big =
      client_->QueryPlace(map_id, queries, 100, v1::SEARCH_MODE_DENSE);
  ASSERT_FALSE(big.ok());
  EXPECT_EQ(big.status().code(), absl::StatusCode::kResourceExhausted) << big.status();
  EXPECT_TRUE(absl::StrContains(big.status().message(), "max_message_bytes")) << big.status();
  // The same through the stream.
  auto stream = client_->OpenPlaceQueryStream(map_id, 100, v1::SEARCH_MODE_DENSE);
  ASSERT_TRUE(stream.ok());
  absl::StatusOr<v1::QueryPlaceResponse> streamed = (*stream)->Query(queries, 1);
  EXPECT_EQ(streamed.status().code(), absl::StatusCode::kResourceExhausted) << streamed.status();
  // Reconstruct: refused before computing.
  std::vector<double> arc_lengths(100000, 10.0);
  absl::StatusOr<client::Reconstruction> points = client_->Reconstruct(map_id, arc_lengths);
  ASSERT_FALSE(points.ok());
  EXPECT_EQ(points.status().code(), absl::StatusCode::kResourceExhausted) << points.status();
  EXPECT_TRUE(absl::StrContains(points.status().message(), "points per call")) << points.status();
  // What fits still answers.
  EXPECT_TRUE(client_->QueryPlace(map_id, queries.topRows(64), 100, v1::SEARCH_MODE_DENSE).ok());
  // The log and the metrics say what the client got.
  const std::string log = server_->Log();
  EXPECT_TRUE(absl::StrContains(log, "method=/flatvpr.v1.QueryService/QueryPlace code=RESOURCE_EXHAUSTED"))
      << log;
  absl::StatusOr<std::string> metrics = HttpGet(*metrics_port, "/metrics");
  ASSERT_TRUE(metrics.ok()) << metrics.status();
  EXPECT_EQ(Sample(*metrics, "flatvpr_requests_total{code=\"RESOURCE_EXHAUSTED\",method=\"/flatvpr.v1.QueryService/QueryPlace\"}"), 1.0)
      << *metrics;
}

// Item 9. Reproduction: the method path was logged as sent (a crafted path
// forged a log line), and 256 made-up method names took every metric label,
// after which real RPCs were counted as method="other".
TEST_F(ResourcesTest, ClientTextCannotForgeALogLineOrCrowdOutTheMetrics) {
  absl::StatusOr<int> metrics_port = PickFreeLoopbackPort();
  ASSERT_TRUE(metrics_port.ok());
  StartServer({"--log-level", "info", "--metrics-listen",
               absl::StrCat("127.0.0.1:", *metrics_port)});
  auto channel = OwnChannel(server_->target(), 1);
  const grpc::Status forged = RawCall(
      channel, "/flatvpr.v1.MapService/GetMap\x1b[2K\rrpc method=/forged code=OK", "");
  EXPECT_EQ(forged.error_code(), grpc::StatusCode::UNIMPLEMENTED) << forged.error_message();
  for (int i = 0; i < 300; ++i) {
    (void)RawCall(channel, absl::StrCat("/made.up.Service/Method", i), "");
  }
  ASSERT_TRUE(client_->ListSessions().ok());
  const std::string log = server_->Log();
  for (absl::string_view line : absl::StrSplit(log, '\n')) {
    EXPECT_FALSE(absl::StrContains(line, "\x1b")) << line;
    EXPECT_FALSE(absl::StartsWith(line, "rpc method=/forged")) << line;
  }
  EXPECT_TRUE(absl::StrContains(log, "\\u001b[2K\\u000drpc method=/forged")) << log;
  absl::StatusOr<std::string> metrics = HttpGet(*metrics_port, "/metrics");
  ASSERT_TRUE(metrics.ok()) << metrics.status();
  EXPECT_FALSE(absl::StrContains(*metrics, "made.up")) << *metrics;
  EXPECT_FALSE(absl::StrContains(*metrics, "method=\"other\""));
  EXPECT_GE(Sample(*metrics, "flatvpr_requests_total{code=\"UNIMPLEMENTED\",method=\"unknown\"}"), 300.0);
  EXPECT_EQ(Sample(*metrics, "flatvpr_requests_total{code=\"OK\",method=\"/flatvpr.v1.SessionService/ListSessions\"}"), 1.0);
}

// Item 14: a bidirectional override in a name; the key is checked before
// the request body; two authorization headers; the log names the key.
TEST_F(ResourcesTest, KeysAreCheckedFirstAndNamesMustNotReorderText) {
  StartServer({"--log-level", "info", "--config", KeyConfig()});
  auto channel = OwnChannel(server_->target(), 1);
  const std::string garbage("\xff\xff\xff\xff\x0f", 5);
  const grpc::Status keyless = RawCall(channel, "/flatvpr.v1.MapService/GetMap", garbage);
  EXPECT_EQ(keyless.error_code(), grpc::StatusCode::UNAUTHENTICATED) << keyless.error_message();
  const grpc::Status wrong_role =
      RawCall(channel, "/flatvpr.v1.MapService/DeleteMap", garbage, {kReadKey});
  EXPECT_EQ(wrong_role.error_code(), grpc::StatusCode::PERMISSION_DENIED) << wrong_role.error_message();
  const grpc::Status malformed =
      RawCall(channel, "/flatvpr.v1.MapService/GetMap", garbage, {kReadKey});
  EXPECT_EQ(malformed.error_code(), grpc::StatusCode::INVALID_ARGUMENT) << malformed.error_message();
  const grpc::Status twice = RawCall(channel, "/flatvpr.v1.SessionService/ListSessions", "",
                                     {kReadKey, kOtherReadKey});
  EXPECT_EQ(twice.error_code(), grpc::StatusCode::UNAUTHENTICATED) << twice.error_message();
  EXPECT_TRUE(absl::StrContains(twice.error_message(), "more than one"));
  EXPECT_TRUE(RawCall(channel, "/flatvpr.v1.SessionService/ListSessions", "", {kReadKey}).ok());

  client::ClientOptions options;
  options.api_key = kWriteKey;
  absl::StatusOr<std::unique_ptr<Client>> writer = Client::Connect(server_->target(), options);
  ASSERT_TRUE(writer.ok());
  absl::StatusOr<v1::UploadSessionResponse> bidi = (*writer)->UploadSession(
      world_[0], {.name = "report\xE2\x80\xAEgpj.exe", .season = "", .idempotency_key = ""});
  ASSERT_FALSE(bidi.ok());
  EXPECT_EQ(bidi.status().code(), absl::StatusCode::kInvalidArgument) << bidi.status();
  EXPECT_TRUE((*writer)->ListSessions()->empty());
  const std::string log = server_->Log();
  EXPECT_TRUE(absl::StrContains(log, "ListSessions code=OK")) << log;
  EXPECT_TRUE(std::regex_search(log, std::regex("ListSessions code=OK [^\\n]* key=robot-a")))
      << log;
  EXPECT_TRUE(std::regex_search(log, std::regex("UploadSession code=INVALID_ARGUMENT [^\\n]* key=mapper")))
      << log;
}

}  // namespace
}  // namespace flatvpr::integration
