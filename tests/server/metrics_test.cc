// Observability: the Prometheus endpoint of a server running in-process
// (scraped over loopback HTTP with a plain socket), the request ids of the
// request-log interceptor (echoed as initial metadata, written in the log
// line), and the pieces below them (ServerMetrics, LruCache's hit/miss
// counts, request-id validation).
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include <grpcpp/grpcpp.h>
#include <gtest/gtest.h>
#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>

#include "absl/status/statusor.h"
#include "absl/strings/str_cat.h"
#include "tests/common/http_get.h"
#include "flatvpr/v1/adapters.grpc.pb.h"
#include "flatvpr/v1/jobs.grpc.pb.h"
#include "flatvpr/v1/maps.grpc.pb.h"
#include "flatvpr/v1/queries.grpc.pb.h"
#include "flatvpr/v1/sessions.grpc.pb.h"
#include "server/flatvpr_server.h"
#include "server/lru_cache.h"
#include "server/metrics.h"
#include "server/request_log.h"

namespace flatvpr::server {
namespace {

constexpr char kListSessions[] = "/flatvpr.v1.SessionService/ListSessions";
constexpr char kGetMap[] = "/flatvpr.v1.MapService/GetMap";
constexpr char kQueryPlace[] = "/flatvpr.v1.QueryService/QueryPlace";

// ---------------------------------------------------------------------------
// A Prometheus text exposition, parsed: one sample per line.
// ---------------------------------------------------------------------------
struct Sample {
  std::string name;
  std::map<std::string, std::string> labels;
  double value = 0.0;
};

std::vector<Sample> ParseExposition(const std::string& text) {
  std::vector<Sample> samples;
  std::istringstream lines(text);
  std::string line;
  while (std::getline(lines, line)) {
    if (line.empty() || line[0] == '#') continue;
    Sample sample;
    size_t pos = line.find_first_of("{ ");
    sample.name = line.substr(0, pos);
    if (pos != std::string::npos && line[pos] == '{') {
      ++pos;
      while (pos < line.size() && line[pos] != '}') {
        const size_t eq = line.find('=', pos);
        const size_t open = line.find('"', eq);
        size_t close = open + 1;
        while (close < line.size() && line[close] != '"') close += line[close] == '\\' ? 2 : 1;
        sample.labels[line.substr(pos, eq - pos)] = line.substr(open + 1, close - open - 1);
        pos = close + 1;
        if (pos < line.size() && line[pos] == ',') ++pos;
      }
      ++pos;  // '}'
    }
    sample.value = std::stod(line.substr(line.find_first_not_of(' ', pos)));
    samples.push_back(std::move(sample));
  }
  return samples;
}

// The value of the sample `name` with exactly `labels`, or nullopt.
std::optional<double> Find(const std::vector<Sample>& samples, const std::string& name,
                           const std::map<std::string, std::string>& labels = {}) {
  for (const Sample& sample : samples) {
    if (sample.name == name && sample.labels == labels) return sample.value;
  }
  return std::nullopt;
}

// ---------------------------------------------------------------------------
// Pieces
// ---------------------------------------------------------------------------
TEST(RequestId, AcceptsUpTo64OfLettersDigitsDotUnderscoreDash) {
  EXPECT_TRUE(IsValidRequestId("abc-123"));
  EXPECT_TRUE(IsValidRequestId("A.b_C-9"));
  EXPECT_TRUE(IsValidRequestId(std::string(64, 'x')));
  EXPECT_FALSE(IsValidRequestId(""));
  EXPECT_FALSE(IsValidRequestId(std::string(65, 'x')));
  EXPECT_FALSE(IsValidRequestId("a b"));
  EXPECT_FALSE(IsValidRequestId("a/b"));
  EXPECT_FALSE(IsValidRequestId("a\"b"));
  EXPECT_FALSE(IsValidRequestId("a=b"));
  EXPECT_FALSE(IsValidRequestId("caf\xc3\xa9"));
}

bool IsHex16(const std::string& id) {
  return id.size() == 16 && id.find_first_not_of("0123456789abcdef") == std::string::npos;
}

TEST(RequestId, NewIdsAre16HexDigitsAndDiffer) {
  const std::string a = NewRequestId();
  const std::string b = NewRequestId();
  EXPECT_TRUE(IsHex16(a)) << a;
  EXPECT_TRUE(IsHex16(b)) << b;
  EXPECT_NE(a, b);
  EXPECT_TRUE(IsValidRequestId(a));
}

TEST(LruCacheCounters, CountsHitsAndMissesOfGetAndGetOrLoad) {
  LruCache<int, int> cache(1);
  EXPECT_EQ(cache.Get(1), nullptr);  // miss
  cache.Put(1, std::make_shared<const int>(10));
  EXPECT_NE(cache.Get(1), nullptr);  // hit
  auto load = [] {
    return absl::StatusOr<std::shared_ptr<const int>>(std::make_shared<const int>(20));
  };
  ASSERT_TRUE(cache.GetOrLoad(2, load).ok());  // miss, loads, evicts 1
  ASSERT_TRUE(cache.GetOrLoad(2, load).ok());  // hit
  EXPECT_EQ(cache.Get(1), nullptr);            // miss (evicted)
  EXPECT_EQ(cache.hits(), 2);
  EXPECT_EQ(cache.misses(), 3);
}

TEST(ServerMetrics, CountsRpcsPerMethodAndCodeWithOneHistogramPerMethod) {
  ServerMetrics metrics;
  metrics.RecordRpc(kGetMap, "OK", 0.002);
  metrics.RecordRpc(kGetMap, "OK", 0.004);
  metrics.RecordRpc(kGetMap, "NOT_FOUND", 0.0005);
  metrics.RecordJob("build_map", "succeeded", 42.0);
  const std::vector<Sample> samples = ParseExposition(metrics.ExpositionText());
  EXPECT_EQ(Find(samples, "flatvpr_requests_total", {{"method", kGetMap}, {"code", "OK"}}), 2.0);
  EXPECT_EQ(Find(samples, "flatvpr_requests_total", {{"method", kGetMap}, {"code", "NOT_FOUND"}}),
            1.0);
  EXPECT_EQ(Find(samples, "flatvpr_request_duration_seconds_count", {{"method", kGetMap}}), 3.0);
  const std::optional<double> sum =
      Find(samples, "flatvpr_request_duration_seconds_sum", {{"method", kGetMap}});
  ASSERT_TRUE(sum.has_value());
  EXPECT_NEAR(*sum, 0.0065, 1e-12);
  // Cumulative buckets: 0.0005 ≤ 0.0005; 0.002 ≤ 0.0025; 0.004 ≤ 0.005.
  EXPECT_EQ(Find(samples, "flatvpr_request_duration_seconds_bucket",
                 {{"method", kGetMap}, {"le", "0.0005"}}),
            1.0);
  EXPECT_EQ(Find(samples, "flatvpr_request_duration_seconds_bucket",
                 {{"method", kGetMap}, {"le", "0.0025"}}),
            2.0);
  EXPECT_EQ(Find(samples, "flatvpr_request_duration_seconds_bucket",
                 {{"method", kGetMap}, {"le", "+Inf"}}),
            3.0);
  EXPECT_EQ(Find(samples, "flatvpr_job_duration_seconds_count",
                 {{"kind", "build_map"}, {"state", "succeeded"}}),
            1.0);
  EXPECT_EQ(Find(samples, "flatvpr_job_duration_seconds_bucket",
                 {{"kind", "build_map"}, {"state", "succeeded"}, {"le", "30"}}),
            0.0);
  EXPECT_EQ(Find(samples, "flatvpr_job_duration_seconds_bucket",
                 {{"kind", "build_map"}, {"state", "succeeded"}, {"le", "60"}}),
            1.0);
}

TEST(ServerMetrics, MethodsBeyondTheCapCountAsOther) {
  ServerMetrics metrics;
  for (int i = 0; i < ServerMetrics::kMaxMethods + 5; ++i) {
    metrics.RecordRpc(absl::StrCat("/made.up/M", i), "UNIMPLEMENTED", 0.001);
  }
  const std::vector<Sample> samples = ParseExposition(metrics.ExpositionText());
  const std::string code = "UNIMPLEMENTED";
  EXPECT_EQ(Find(samples, "flatvpr_requests_total", {{"method", "other"}, {"code", code}}), 5.0);
  EXPECT_EQ(Find(samples, "flatvpr_requests_total", {{"method", "/made.up/M0"}, {"code", code}}),
            1.0);
  int series = 0;
  for (const Sample& sample : samples) series += sample.name == "flatvpr_requests_total";
  EXPECT_EQ(series, ServerMetrics::kMaxMethods + 1);
}

// ---------------------------------------------------------------------------
// The server in-process
// ---------------------------------------------------------------------------
constexpr int kDim = 8;

std::vector<v1::UploadSessionRequest> SessionMessages(int frames) {
  std::vector<v1::UploadSessionRequest> messages(2);
  v1::SessionHeader* header = messages[0].mutable_header();
  header->set_name("metrics");
  header->set_season("test");
  header->set_descriptor_dim(kDim);
  v1::FrameChunk* chunk = messages[1].mutable_chunk();
  for (int i = 0; i < frames; ++i) {
    v1::Frame* frame = chunk->add_frames();
    frame->set_timestamp_s(0.5 * i);
    frame->mutable_pose()->set_x_m(i);
    frame->mutable_pose()->set_y_m(0.0);
    std::vector<float> d(kDim);
    for (int j = 0; j < kDim; ++j) {
      d[j] = static_cast<float>(std::sin(i / (20.0 + 9.0 * j) + 0.7 * j));
    }
    frame->set_descriptor_f32(
        std::string(reinterpret_cast<const char*>(d.data()), d.size() * sizeof(float)));
  }
  return messages;
}

class MetricsServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    db_path_ = ::testing::TempDir() + "/flatvpr_metrics_" +
               ::testing::UnitTest::GetInstance()->current_test_info()->name() + ".db";
    RemoveDatabase();
  }

  void TearDown() override {
    sessions_.reset();
    maps_.reset();
    channel_.reset();
    server_.reset();
    RemoveDatabase();
  }

  void RemoveDatabase() {
    for (const char* suffix : {"", "-wal", "-shm"}) std::remove((db_path_ + suffix).c_str());
  }

  // With metrics on an ephemeral loopback port unless `serve_metrics` is
  // false. (Stopping the metrics endpoint takes up to 2 s: civetweb checks
  // its stop flag between 2 s waits. The tests share servers to stay fast.)
  void Start(const std::string& log_level = "off", bool serve_metrics = true) {
    ServerConfig config;
    config.listen_address = "127.0.0.1:0";
    config.database_path = db_path_;
    config.log_level = log_level;
    if (serve_metrics) config.metrics_address = "127.0.0.1:0";
    auto server = FlatVprServer::Start(config);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = std::move(*server);
    if (serve_metrics) {
      ASSERT_GT(server_->metrics_port(), 0);
      ASSERT_NE(server_->metrics_port(), server_->port());
    } else {
      ASSERT_EQ(server_->metrics_port(), 0);
    }
    channel_ = grpc::CreateChannel(absl::StrCat("127.0.0.1:", server_->port()),
                                   grpc::InsecureChannelCredentials());
    sessions_ = v1::SessionService::NewStub(channel_);
    maps_ = v1::MapService::NewStub(channel_);
  }

  std::vector<Sample> Scrape() {
    absl::StatusOr<std::string> body = HttpGet(server_->metrics_port(), "/metrics");
    EXPECT_TRUE(body.ok()) << body.status();
    return body.ok() ? ParseExposition(*body) : std::vector<Sample>{};
  }

  grpc::Status ListSessions(grpc::ClientContext* context) {
    v1::ListSessionsResponse list;
    return sessions_->ListSessions(context, {}, &list);
  }

  std::string db_path_;
  std::unique_ptr<FlatVprServer> server_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::SessionService::Stub> sessions_;
  std::unique_ptr<v1::MapService::Stub> maps_;
};

TEST_F(MetricsServerTest, ScrapeCountsRpcsByMethodAndCodeAndSamplesTheServer) {
  Start();
  for (int i = 0; i < 2; ++i) {
    grpc::ClientContext context;
    ASSERT_TRUE(ListSessions(&context).ok());
  }
  {
    grpc::ClientContext context;
    v1::GetMapRequest request;
    request.set_map_id(999);
    v1::MapInfo info;
    ASSERT_EQ(maps_->GetMap(&context, request, &info).error_code(), grpc::StatusCode::NOT_FOUND);
  }
  {
    // An unknown map: one cache miss, whose load fails (nothing cached).
    auto queries = v1::QueryService::NewStub(channel_);
    grpc::ClientContext context;
    v1::QueryPlaceRequest request;
    request.set_map_id(999);
    request.set_k(1);
    v1::QueryPlaceResponse response;
    ASSERT_EQ(queries->QueryPlace(&context, request, &response).error_code(),
              grpc::StatusCode::NOT_FOUND);
  }

  const std::vector<Sample> samples = Scrape();
  EXPECT_EQ(Find(samples, "flatvpr_requests_total", {{"method", kListSessions}, {"code", "OK"}}),
            2.0);
  EXPECT_EQ(Find(samples, "flatvpr_requests_total", {{"method", kGetMap}, {"code", "NOT_FOUND"}}),
            1.0);
  EXPECT_EQ(Find(samples, "flatvpr_requests_total", {{"method", kGetMap}, {"code", "OK"}}),
            std::nullopt);
  EXPECT_EQ(
      Find(samples, "flatvpr_requests_total", {{"method", kQueryPlace}, {"code", "NOT_FOUND"}}),
      1.0);
  EXPECT_EQ(Find(samples, "flatvpr_request_duration_seconds_count", {{"method", kListSessions}}),
            2.0);
  EXPECT_EQ(Find(samples, "flatvpr_request_duration_seconds_bucket",
                 {{"method", kListSessions}, {"le", "+Inf"}}),
            2.0);
  EXPECT_EQ(Find(samples, "flatvpr_request_duration_seconds_count", {{"method", kGetMap}}), 1.0);
  const std::optional<double> sum =
      Find(samples, "flatvpr_request_duration_seconds_sum", {{"method", kListSessions}});
  ASSERT_TRUE(sum.has_value());
  EXPECT_GT(*sum, 0.0);
  EXPECT_LT(*sum, 10.0);

  const std::optional<double> db_bytes = Find(samples, "flatvpr_database_size_bytes");
  ASSERT_TRUE(db_bytes.has_value());
  EXPECT_GT(*db_bytes, 0.0);
  EXPECT_EQ(*db_bytes, static_cast<double>(DatabaseSizeBytes(db_path_)));
  EXPECT_EQ(Find(samples, "flatvpr_map_cache_misses_total"), 1.0);
  EXPECT_EQ(Find(samples, "flatvpr_map_cache_hits_total"), 0.0);
  EXPECT_EQ(Find(samples, "flatvpr_map_cache_entries"), 0.0);
  EXPECT_EQ(Find(samples, "flatvpr_jobs_queued"), 0.0);
  EXPECT_EQ(Find(samples, "flatvpr_jobs_running"), 0.0);
  EXPECT_EQ(Find(samples, "flatvpr_localize_streams"), 0.0);

  // A second scrape does not count the cache again (counters follow the
  // cache's totals, they do not add them up).
  const std::vector<Sample> again = Scrape();
  EXPECT_EQ(Find(again, "flatvpr_map_cache_misses_total"), 1.0);
  EXPECT_EQ(Find(again, "flatvpr_requests_total", {{"method", kListSessions}, {"code", "OK"}}),
            2.0);

  // A second server cannot take the metrics port: Unavailable, and the first
  // one still answers.
  ServerConfig config;
  config.listen_address = "127.0.0.1:0";
  config.database_path = db_path_ + ".second";
  config.log_level = "off";
  config.metrics_address = absl::StrCat("127.0.0.1:", server_->metrics_port());
  auto second = FlatVprServer::Start(config);
  EXPECT_EQ(second.status().code(), absl::StatusCode::kUnavailable) << second.status();
  for (const char* suffix : {"", "-wal", "-shm"}) {
    std::remove((config.database_path + suffix).c_str());
  }
  EXPECT_FALSE(Scrape().empty());
}

TEST_F(MetricsServerTest, FinishedTrainingJobIsInTheJobDurationHistogram) {
  Start();
  v1::UploadSessionResponse session;
  {
    grpc::ClientContext context;
    auto writer = sessions_->UploadSession(&context, &session);
    for (const auto& message : SessionMessages(200)) ASSERT_TRUE(writer->Write(message));
    writer->WritesDone();
    ASSERT_TRUE(writer->Finish().ok());
  }
  auto adapters = v1::AdapterService::NewStub(channel_);
  v1::TrainAdapterRequest request;
  request.add_session_ids(session.session_id());
  request.mutable_parameters()->set_epochs(2);
  request.mutable_parameters()->mutable_adapter()->set_hidden_dim(8);
  request.mutable_parameters()->set_anchor_spacing_m(50.0);
  v1::TrainAdapterResponse started;
  {
    grpc::ClientContext context;
    ASSERT_TRUE(adapters->TrainAdapter(&context, request, &started).ok());
  }
  auto jobs = v1::JobService::NewStub(channel_);
  grpc::ClientContext watch_context;
  watch_context.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(30));
  v1::WatchJobRequest watch;
  watch.set_job_id(started.job_id());
  auto reader = jobs->WatchJob(&watch_context, watch);
  v1::JobProgress progress;
  while (reader->Read(&progress)) {
  }
  ASSERT_TRUE(reader->Finish().ok());
  ASSERT_EQ(progress.state(), v1::JOB_STATE_SUCCEEDED) << progress.message();

  const std::vector<Sample> samples = Scrape();
  const std::map<std::string, std::string> job = {{"kind", "train_adapter"},
                                                  {"state", "succeeded"}};
  EXPECT_EQ(Find(samples, "flatvpr_job_duration_seconds_count", job), 1.0);
  const std::optional<double> seconds = Find(samples, "flatvpr_job_duration_seconds_sum", job);
  ASSERT_TRUE(seconds.has_value());
  EXPECT_GT(*seconds, 0.0);
  EXPECT_LE(*seconds, progress.elapsed_s() + 1.0);
  // (flatvpr_jobs_running may still be 1 here: the job thread counts itself
  // running until its task has returned, just after the final state.)
  EXPECT_EQ(Find(samples, "flatvpr_requests_total",
                 {{"method", "/flatvpr.v1.SessionService/UploadSession"}, {"code", "OK"}}),
            1.0);
  EXPECT_EQ(Find(samples, "flatvpr_requests_total",
                 {{"method", "/flatvpr.v1.JobService/WatchJob"}, {"code", "OK"}}),
            1.0);
}

TEST_F(MetricsServerTest, RequestIdIsEchoedAsInitialMetadataAndLogged) {
  std::ostringstream log;
  auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(log);
  std::shared_ptr<spdlog::logger> previous = spdlog::default_logger();
  spdlog::set_default_logger(std::make_shared<spdlog::logger>("metrics_test", sink));
  Start("info", /*serve_metrics=*/false);

  auto request_id_of = [](const grpc::ClientContext& context) -> std::string {
    const auto& metadata = context.GetServerInitialMetadata();
    const auto it = metadata.find(kRequestIdKey);
    return it == metadata.end() ? "<none>" : std::string(it->second.data(), it->second.size());
  };
  {
    grpc::ClientContext context;
    context.AddMetadata(kRequestIdKey, "abc-123");
    ASSERT_TRUE(ListSessions(&context).ok());
    EXPECT_EQ(request_id_of(context), "abc-123");
  }
  std::string generated;
  {
    grpc::ClientContext context;
    context.AddMetadata(kRequestIdKey, "not valid!");
    ASSERT_TRUE(ListSessions(&context).ok());
    generated = request_id_of(context);
    EXPECT_TRUE(IsHex16(generated)) << generated;
  }
  {
    grpc::ClientContext context;  // no id: one is made, and sent back on errors too
    v1::GetMapRequest request;
    request.set_map_id(999);
    v1::MapInfo info;
    ASSERT_EQ(maps_->GetMap(&context, request, &info).error_code(), grpc::StatusCode::NOT_FOUND);
    EXPECT_TRUE(IsHex16(request_id_of(context))) << request_id_of(context);
    EXPECT_NE(request_id_of(context), generated);
  }
  server_.reset();  // every server thread has logged and stopped
  spdlog::set_default_logger(previous);

  const std::string text = log.str();
  EXPECT_NE(text.find(absl::StrCat("rpc method=", kListSessions, " code=OK ms=")),
            std::string::npos)
      << text;
  EXPECT_NE(text.find(" request_id=abc-123 peer=ipv4:127.0.0.1:"), std::string::npos) << text;
  EXPECT_NE(text.find(absl::StrCat(" request_id=", generated, " ")), std::string::npos) << text;
  EXPECT_EQ(text.find("not valid!"), std::string::npos) << text;
  EXPECT_NE(text.find(absl::StrCat("rpc method=", kGetMap, " code=NOT_FOUND ms=")),
            std::string::npos)
      << text;
}

}  // namespace
}  // namespace flatvpr::server
