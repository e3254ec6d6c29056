// Limits and load shedding of the real flatvpr-server (issue 7), each set
// with --limit NAME=VALUE: sessions, maps and frames per session, streams per
// connection, Localize particles, unary requests in flight (UNAVAILABLE,
// fast), the job queue position, and names that are not printable UTF-8.
// Every refusal is checked to leave what was stored as it was.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <mutex>
#include <thread>
#include <vector>

#include "tests/integration/service_fixture.h"

namespace flatvpr::integration {
namespace {

using Clock = std::chrono::steady_clock;

std::vector<std::string> WithLimits(const std::vector<std::string>& limits,
                                    std::vector<std::string> flags = {"--log-level", "warn"}) {
  for (const std::string& limit : limits) {
    flags.push_back("--limit");
    flags.push_back(limit);
  }
  return flags;
}

// The first `n` frames of `session`.
Session Prefix(const Session& session, int n) {
  Session out = session;
  out.timestamps_s.resize(n);
  out.poses.resize(n);
  if (!out.odometry.empty()) out.odometry.resize(n);
  out.descriptors = session.descriptors.topRows(n);
  return out;
}

// A loop of `n` nodes on a circle, odometry edges between neighbours and a
// closure from the last to the first, the initial poses drifting away from
// the truth: enough work for the solver to take a noticeable time.
v1::OptimizePoseGraphRequest CircleGraph(int n) {
  v1::OptimizePoseGraphRequest request;
  v1::PoseGraphInput* graph = request.mutable_graph();
  const double radius_m = n / (2.0 * M_PI);
  auto pose_at = [&](int i, double drift) {
    const double a = 2.0 * M_PI * i / n;
    v1::Pose2 p;
    p.set_x_m(radius_m * std::cos(a) + drift * i);
    p.set_y_m(radius_m * std::sin(a));
    p.set_theta_rad(a + M_PI / 2 + 1e-3 * drift * i);
    return p;
  };
  for (int i = 0; i < n; ++i) {
    v1::PoseGraphNode* node = graph->add_nodes();
    node->set_id(i);
    *node->mutable_initial_pose() = pose_at(i, 0.01);
  }
  const double step = 2.0 * M_PI / n;
  for (int i = 0; i < n; ++i) {
    v1::PoseGraphEdge* edge = graph->add_edges();
    edge->set_from_id(i);
    edge->set_to_id((i + 1) % n);
    // b in a's frame for neighbours on the circle: a chord, turned by the step.
    const double chord = 2.0 * radius_m * std::sin(step / 2);
    edge->mutable_measurement()->set_x_m(chord * std::cos(step / 2));
    edge->mutable_measurement()->set_y_m(chord * std::sin(step / 2));
    edge->mutable_measurement()->set_theta_rad(step);
  }
  request.set_max_iterations(30);
  return request;
}

client::UploadSpec Named(const std::string& name) {
  return {.name = name, .season = "", .idempotency_key = ""};
}

class LimitsTest : public ServiceTest {};

TEST_F(LimitsTest, SessionMapAndFrameQuotasRefuseWithResourceExhausted) {
  StartServer(WithLimits({"max_sessions=2", "max_maps=1", "max_session_frames=400"}));
  ASSERT_GT(world_[0].num_frames(), 400);
  // A session over the frame limit is refused while it streams.
  absl::StatusOr<v1::UploadSessionResponse> long_one = client_->UploadSession(world_[0], {});
  ASSERT_FALSE(long_one.ok());
  EXPECT_EQ(long_one.status().code(), absl::StatusCode::kResourceExhausted) << long_one.status();
  EXPECT_NE(long_one.status().message().find("max_session_frames"), std::string::npos)
      << long_one.status();
  EXPECT_EQ(Snapshot(), "");

  std::vector<int64_t> ids;
  for (int s = 0; s < 2; ++s) {
    absl::StatusOr<v1::UploadSessionResponse> up =
        client_->UploadSession(Prefix(world_[s], 400), {});
    ASSERT_TRUE(up.ok()) << up.status();
    ids.push_back(up->session_id());
  }
  const std::string two_sessions = Snapshot();
  absl::StatusOr<v1::UploadSessionResponse> third =
      client_->UploadSession(Prefix(world_[2], 400), {});
  ASSERT_FALSE(third.ok());
  EXPECT_EQ(third.status().code(), absl::StatusCode::kResourceExhausted) << third.status();
  EXPECT_NE(third.status().message().find("max_sessions"), std::string::npos) << third.status();
  EXPECT_EQ(Snapshot(), two_sessions);

  const int64_t map_id = BuildMapWithTraining(ids[0]);
  ASSERT_GT(map_id, 0);
  const std::string one_map = Snapshot();
  v1::BuildMapRequest second;
  second.set_session_id(ids[1]);
  *second.mutable_train() = ShortTraining();
  absl::StatusOr<v1::BuildMapResponse> refused = client_->BuildMap(second);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kResourceExhausted) << refused.status();
  EXPECT_NE(refused.status().message().find("max_maps"), std::string::npos) << refused.status();
  absl::StatusOr<std::string> file = client_->ExportMap(map_id);
  ASSERT_TRUE(file.ok()) << file.status();
  absl::StatusOr<v1::ImportMapResponse> imported = client_->ImportMap(*file, "copy");
  ASSERT_FALSE(imported.ok());
  EXPECT_EQ(imported.status().code(), absl::StatusCode::kResourceExhausted) << imported.status();
  EXPECT_EQ(Snapshot(), one_map);

  // Room made is room to use.
  ASSERT_TRUE(client_->DeleteSession(ids[1]).ok());
  absl::StatusOr<v1::UploadSessionResponse> again =
      client_->UploadSession(Prefix(world_[2], 400), {});
  EXPECT_TRUE(again.ok()) << again.status();
}

TEST_F(LimitsTest, StreamsPerConnectionAndParticlesAreBounded) {
  StartServer(WithLimits({"max_streams_per_connection=2", "max_localize_particles=500"}));
  const std::vector<int64_t> ids = UploadWorld();
  ASSERT_EQ(ids.size(), world_.size());
  const int64_t map_id = BuildMapWithTraining(ids[0]);
  ASSERT_GT(map_id, 0);
  const DescriptorMatrix one = world_[1].descriptors.topRows(1);

  std::vector<std::unique_ptr<client::PlaceQueryStream>> open;
  for (int i = 0; i < 2; ++i) {
    auto stream = client_->OpenPlaceQueryStream(map_id, 3, v1::SEARCH_MODE_DENSE);
    ASSERT_TRUE(stream.ok()) << stream.status();
    absl::StatusOr<v1::QueryPlaceResponse> answer = (*stream)->Query(one, i);
    ASSERT_TRUE(answer.ok()) << answer.status();
    open.push_back(*std::move(stream));
  }
  auto third = client_->OpenPlaceQueryStream(map_id, 3, v1::SEARCH_MODE_DENSE);
  ASSERT_TRUE(third.ok()) << third.status();
  absl::StatusOr<v1::QueryPlaceResponse> refused = (*third)->Query(one, 3);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kResourceExhausted) << refused.status();
  EXPECT_NE(refused.status().message().find("max_streams_per_connection"), std::string::npos)
      << refused.status();
  // Unary calls are not streams: they go on.
  EXPECT_TRUE(client_->QueryPlace(map_id, one, 3, v1::SEARCH_MODE_DENSE).ok());

  // A finished stream frees its place (the server releases it when the call
  // is done, just after the client sees the status: bounded retries).
  ASSERT_TRUE(open.back()->Finish().ok());
  open.pop_back();
  bool admitted = false;
  for (int attempt = 0; attempt < 50 && !admitted; ++attempt) {
    auto next = client_->OpenPlaceQueryStream(map_id, 3, v1::SEARCH_MODE_DENSE);
    ASSERT_TRUE(next.ok()) << next.status();
    absl::StatusOr<v1::QueryPlaceResponse> answer = (*next)->Query(one, 10 + attempt);
    if (answer.ok()) {
      admitted = true;
      open.push_back(*std::move(next));
    } else {
      ASSERT_EQ(answer.status().code(), absl::StatusCode::kResourceExhausted) << answer.status();
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  EXPECT_TRUE(admitted);
  for (auto& stream : open) EXPECT_TRUE(stream->Finish().ok());
  open.clear();

  v1::LocalizeStart start;
  start.set_map_id(map_id);
  start.set_mode(v1::LOCALIZATION_MODE_CLASSICAL);
  start.set_num_particles(501);
  absl::StatusOr<std::unique_ptr<client::LocalizeStream>> too_many =
      client_->OpenLocalizeStream(start);
  ASSERT_FALSE(too_many.ok());
  EXPECT_EQ(too_many.status().code(), absl::StatusCode::kResourceExhausted) << too_many.status();
  start.set_num_particles(500);
  absl::StatusOr<std::unique_ptr<client::LocalizeStream>> fits = client_->OpenLocalizeStream(start);
  ASSERT_TRUE(fits.ok()) << fits.status();
  EXPECT_TRUE((*fits)->Finish().ok());
}

// More concurrent slow calls than max_inflight_requests: the excess is shed
// with UNAVAILABLE before any admitted call has finished, health checks
// still answer, and the places are free again afterwards.
TEST_F(LimitsTest, OverloadIsShedWithUnavailableAtOnce) {
  StartServer(WithLimits({"max_inflight_requests=2"}));
  const v1::OptimizePoseGraphRequest request = CircleGraph(20000);
  constexpr int kCallers = 8;
  struct Outcome {
    absl::Status status;
    double seconds = 0.0;
  };
  std::vector<Outcome> outcomes(kCallers);
  std::vector<std::unique_ptr<Client>> clients;
  for (int i = 0; i < kCallers; ++i) {
    absl::StatusOr<std::unique_ptr<Client>> c = Client::Connect(server_->target());
    ASSERT_TRUE(c.ok()) << c.status();
    clients.push_back(*std::move(c));
  }
  std::atomic<int> ready{0};
  std::vector<std::thread> threads;
  for (int i = 0; i < kCallers; ++i) {
    threads.emplace_back([&, i] {
      ready.fetch_add(1);
      while (ready.load() < kCallers) std::this_thread::yield();
      const Clock::time_point start = Clock::now();
      absl::StatusOr<v1::OptimizePoseGraphResponse> answer = clients[i]->OptimizePoseGraph(request);
      outcomes[i].seconds = std::chrono::duration<double>(Clock::now() - start).count();
      outcomes[i].status = answer.status();
    });
  }
  // While they run: the health check is not subject to the limit.
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  EXPECT_TRUE(client_->Health().ok());
  for (std::thread& t : threads) t.join();

  int ok = 0, shed = 0;
  double fastest_ok_s = 1e9, slowest_shed_s = 0.0;
  for (const Outcome& outcome : outcomes) {
    if (outcome.status.ok()) {
      ++ok;
      fastest_ok_s = std::min(fastest_ok_s, outcome.seconds);
    } else {
      ASSERT_EQ(outcome.status.code(), absl::StatusCode::kUnavailable) << outcome.status;
      EXPECT_NE(outcome.status.message().find("max_inflight_requests"), std::string::npos)
          << outcome.status;
      ++shed;
      slowest_shed_s = std::max(slowest_shed_s, outcome.seconds);
    }
  }
  std::printf("overload: %d callers, max_inflight_requests 2: %d solved (quickest %.1f ms), "
              "%d shed (slowest refusal %.1f ms)\n",
              kCallers, ok, 1e3 * fastest_ok_s, shed, 1e3 * slowest_shed_s);
  EXPECT_GE(ok, 2) << server_->Log();
  EXPECT_GE(shed, 1);
  // Shed at once: every refusal came back before the quickest admitted solve.
  if (ok > 0 && shed > 0) {
    EXPECT_LT(slowest_shed_s, fastest_ok_s) << "slowest refusal " << slowest_shed_s
                                            << " s, quickest solve " << fastest_ok_s << " s";
  }
  // The places are released: sequential calls all succeed.
  for (int i = 0; i < 3; ++i) {
    EXPECT_TRUE(client_->OptimizePoseGraph(CircleGraph(100)).ok());
  }
}

TEST_F(LimitsTest, QueuedJobsReportTheirPlaceInTheQueue) {
  StartServer({"--log-level", "warn", "--job-threads", "1", "--job-queue", "4"});
  const std::vector<int64_t> ids = UploadWorld();
  ASSERT_EQ(ids.size(), world_.size());
  // The first two jobs (long training) hold the only job thread until each is
  // cancelled; the watch polls every 200 ms, so the second must run longer than that.
  std::vector<int64_t> jobs;
  std::vector<int> positions;
  for (int i = 0; i < 3; ++i) {
    v1::BuildMapRequest build;
    build.set_session_id(ids[i]);
    *build.mutable_train() = ShortTraining();
    if (i < 2) build.mutable_train()->set_epochs(100000);  // runs until cancelled
    absl::StatusOr<v1::BuildMapResponse> started = client_->BuildMap(build);
    ASSERT_TRUE(started.ok()) << started.status();
    jobs.push_back(started->job_id());
    positions.push_back(started->queue_position());
  }
  EXPECT_EQ(positions, (std::vector<int>{0, 1, 2}));
  absl::StatusOr<v1::JobProgress> last = client_->GetJob(jobs[2]);
  ASSERT_TRUE(last.ok()) << last.status();
  EXPECT_EQ(last->state(), v1::JOB_STATE_QUEUED);
  EXPECT_EQ(last->queue_position(), 2);

  // A watch of the last job sees it move up when the first is cancelled.
  std::mutex mu;
  std::vector<int> seen;
  std::thread watcher([&] {
    (void)client_->WatchJob(jobs[2], [&](const v1::JobProgress& progress) {
      std::lock_guard<std::mutex> lock(mu);
      if (progress.state() == v1::JOB_STATE_QUEUED) seen.push_back(progress.queue_position());
    });
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  ASSERT_TRUE(client_->CancelJob(jobs[0]).ok());
  // Wait (bounded) until the second job runs, then for the watch to notice.
  const Clock::time_point deadline = Clock::now() + std::chrono::seconds(20);
  bool moved = false;
  while (Clock::now() < deadline && !moved) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    std::lock_guard<std::mutex> lock(mu);
    moved = std::find(seen.begin(), seen.end(), 1) != seen.end();
  }
  for (int i = 1; i < 3; ++i) (void)client_->CancelJob(jobs[i]);
  watcher.join();
  ASSERT_FALSE(seen.empty());
  EXPECT_EQ(seen.front(), 2);
  EXPECT_TRUE(moved) << "the watch never reported position 1";
}

TEST_F(LimitsTest, NamesMustBePrintableUtf8) {
  StartServer();
  const Session small = Prefix(world_[0], 50);
  // The client library sends the bytes as they are; protobuf on the server
  // refuses a string field that is not UTF-8, and the server says so.
  for (const std::string& name : {std::string("bad\xff name"), std::string("trunc\xe2\x82")}) {
    absl::StatusOr<v1::UploadSessionResponse> up = client_->UploadSession(small, Named(name));
    ASSERT_FALSE(up.ok());
    EXPECT_EQ(up.status().code(), absl::StatusCode::kInvalidArgument) << up.status();
    EXPECT_NE(up.status().message().find("UTF-8"), std::string::npos) << up.status();
  }
  // Valid UTF-8 with a control character: refused by the server's own check.
  absl::StatusOr<v1::UploadSessionResponse> control =
      client_->UploadSession(small, Named("two\nlines"));
  ASSERT_FALSE(control.ok());
  EXPECT_EQ(control.status().code(), absl::StatusCode::kInvalidArgument) << control.status();
  EXPECT_NE(control.status().message().find("printable UTF-8"), std::string::npos)
      << control.status();
  absl::StatusOr<v1::UploadSessionResponse> too_long =
      client_->UploadSession(small, Named(std::string(257, 'n')));
  ASSERT_FALSE(too_long.ok());
  EXPECT_EQ(too_long.status().code(), absl::StatusCode::kInvalidArgument) << too_long.status();
  EXPECT_EQ(Snapshot(), "");
  // Printable UTF-8 beyond ASCII is a fine name.
  absl::StatusOr<v1::UploadSessionResponse> fine =
      client_->UploadSession(small, {.name = "Straße 2012 – été", .season = "hiver", .idempotency_key = ""});
  ASSERT_TRUE(fine.ok()) << fine.status();
  absl::StatusOr<v1::SessionInfo> stored = client_->GetSession(fine->session_id());
  ASSERT_TRUE(stored.ok()) << stored.status();
  EXPECT_EQ(stored->name(), "Straße 2012 – été");
  // A unary request with a name that is not UTF-8 (gRPC answers its parse
  // failure INTERNAL without a message; the server makes it INVALID_ARGUMENT).
  const std::string before = Snapshot();
  v1::BuildMapRequest build;
  build.set_session_id(fine->session_id());
  build.set_name("map \xc3");
  absl::StatusOr<v1::BuildMapResponse> refused = client_->BuildMap(build);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.status().code(), absl::StatusCode::kInvalidArgument) << refused.status();
  EXPECT_NE(refused.status().message().find("not valid UTF-8"), std::string::npos)
      << refused.status();
  EXPECT_EQ(Snapshot(), before);
}

}  // namespace
}  // namespace flatvpr::integration
