// Shared fixture of the integration tests: a small synthetic world (an 800 m
// route, 3 sessions, D = 32, flatvpr-sim seed 7), the real flatvpr-server on
// a loopback port with a temporary SQLite database, and a client library
// connection to it. Training is short (3 epochs, H = 32) so the suite stays
// well under two minutes.
#ifndef FLATVPR_TESTS_INTEGRATION_SERVICE_FIXTURE_H_
#define FLATVPR_TESTS_INTEGRATION_SERVICE_FIXTURE_H_

#include <google/protobuf/util/message_differencer.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/client.h"
#include "core/io/world_folder.h"
#include "tests/integration/server_process.h"

namespace flatvpr::integration {

using client::Client;
using google::protobuf::util::MessageDifferencer;

constexpr int kRouteLengthM = 800;
constexpr int kSessions = 3;
constexpr int kDim = 32;
constexpr double kAnchorSpacingM = 100.0;

// Short, fixed training settings (not tuned: the smallest that exercises training).
inline v1::TrainingParameters ShortTraining() {
  v1::TrainingParameters parameters;
  parameters.set_epochs(3);
  parameters.mutable_adapter()->set_hidden_dim(32);
  parameters.set_seed(1);
  return parameters;
}

inline std::vector<std::string> ShortTrainingFlags() {
  return {"--epochs", "3", "--hidden-dim", "32", "--seed", "1"};
}

inline nlohmann::json ParseJson(const CommandResult& result) {
  return nlohmann::json::parse(result.out, nullptr, /*allow_exceptions=*/false);
}

// proto3 JSON writes int64 as a string.
inline int64_t JsonId(const nlohmann::json& value) {
  return value.is_string() ? std::stoll(value.get<std::string>()) : value.get<int64_t>();
}

// Number of uniform anchors the map of `session` must have (core/map/anchors.h):
// the first frame, the first frame reaching each multiple k·Δ, and the last
// frame unless it is itself such an anchor.
inline int ExpectedUniformAnchors(const Session& session, double spacing_m) {
  double arc_m = 0.0;
  int next_multiple = 1;
  int anchors = 1;
  bool last_is_anchor = false;
  for (int i = 1; i < session.num_frames(); ++i) {
    arc_m += std::hypot(session.poses[i].x_m - session.poses[i - 1].x_m,
                        session.poses[i].y_m - session.poses[i - 1].y_m);
    last_is_anchor = false;
    if (arc_m >= next_multiple * spacing_m - 1e-9 * std::max(1.0, next_multiple * spacing_m)) {
      ++anchors;
      last_is_anchor = true;
      while (arc_m >= next_multiple * spacing_m - 1e-9 * std::max(1.0, next_multiple * spacing_m)) {
        ++next_multiple;
      }
    }
  }
  return last_is_anchor ? anchors : anchors + 1;
}

inline void ExpectPlacesEqual(const v1::PlaceList& a, const v1::PlaceList& b) {
  ASSERT_EQ(a.places_size(), b.places_size());
  for (int i = 0; i < a.places_size(); ++i) {
    EXPECT_TRUE(MessageDifferencer::Equals(a.places(i), b.places(i)))
        << a.places(i).DebugString() << " vs " << b.places(i).DebugString();
  }
}

inline void ExpectMetricsConsistent(const v1::RetrievalMetrics& metrics) {
  EXPECT_GE(metrics.recall_at_1(), 0.0);
  EXPECT_LE(metrics.recall_at_1(), metrics.recall_at_5());
  EXPECT_LE(metrics.recall_at_5(), metrics.recall_at_10());
  EXPECT_LE(metrics.recall_at_10(), metrics.recall_at_20());
  EXPECT_LE(metrics.recall_at_20(), 1.0);
  // The reciprocal rank of a query lies between "correct at rank 1" and "correct within 20".
  EXPECT_GE(metrics.mrr(), metrics.recall_at_1() - 1e-12);
  EXPECT_LE(metrics.mrr(), metrics.recall_at_20() + 1e-12);
}

// Every stored session, adapter and map as text: equal snapshots before and
// after a request mean it changed nothing stored.
inline std::string StoredSnapshot(Client& client) {
  std::string text;
  absl::StatusOr<std::vector<v1::SessionInfo>> sessions = client.ListSessions();
  absl::StatusOr<std::vector<v1::AdapterInfo>> adapters = client.ListAdapters();
  absl::StatusOr<std::vector<v1::MapInfo>> maps = client.ListMaps();
  EXPECT_TRUE(sessions.ok() && adapters.ok() && maps.ok());
  if (!sessions.ok() || !adapters.ok() || !maps.ok()) return "";
  for (const auto& s : *sessions) absl::StrAppend(&text, s.DebugString(), "\n");
  for (const auto& a : *adapters) absl::StrAppend(&text, a.DebugString(), "\n");
  for (const auto& m : *maps) absl::StrAppend(&text, m.DebugString(), "\n");
  return text;
}

// Polls job `job_id` with GetJob (every 10 ms, at most `timeout_s`) until it
// is terminal; the first failed GetJob (e.g. the server is gone) is returned.
inline absl::StatusOr<v1::JobProgress> WaitForJob(Client& client, int64_t job_id,
                                                  double timeout_s) {
  const auto deadline =
      std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (true) {
    absl::StatusOr<v1::JobProgress> job = client.GetJob(job_id);
    if (!job.ok()) return job;
    if (job->state() == v1::JOB_STATE_SUCCEEDED || job->state() == v1::JOB_STATE_FAILED ||
        job->state() == v1::JOB_STATE_CANCELLED) {
      return job;
    }
    if (std::chrono::steady_clock::now() >= deadline) {
      return absl::DeadlineExceededError("job did not end");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

class ServiceTest : public testing::Test {
 protected:
  void SetUp() override {
    world_dir_ = dir_.File("world");
    ASSERT_TRUE(GenerateWorld(world_dir_, kRouteLengthM, kSessions, kDim).ok());
    absl::StatusOr<std::vector<Session>> world = io::ReadWorldFolder(world_dir_);
    ASSERT_TRUE(world.ok()) << world.status();
    world_ = *std::move(world);
    ASSERT_EQ(static_cast<int>(world_.size()), kSessions);
    db_path_ = dir_.File("flatvpr.db");
  }

  void StartServer(const std::vector<std::string>& flags = {"--log-level", "warn"}) {
    absl::StatusOr<std::unique_ptr<ServerProcess>> server = ServerProcess::Start(db_path_, flags);
    ASSERT_TRUE(server.ok()) << server.status();
    server_ = *std::move(server);
    absl::StatusOr<std::unique_ptr<Client>> client = Client::Connect(server_->target());
    ASSERT_TRUE(client.ok()) << client.status();
    client_ = *std::move(client);
  }

  // Uploads every world session through the library; returns their ids.
  std::vector<int64_t> UploadWorld() {
    std::vector<int64_t> ids;
    for (const Session& session : world_) {
      absl::StatusOr<v1::UploadSessionResponse> uploaded =
          client_->UploadSession(session, {.name = "", .season = "s", .idempotency_key = ""});
      EXPECT_TRUE(uploaded.ok()) << uploaded.status();
      if (uploaded.ok()) ids.push_back(uploaded->session_id());
    }
    return ids;
  }

  // Builds a map of `session_id` with a freshly trained adapter; returns its id.
  int64_t BuildMapWithTraining(int64_t session_id) {
    v1::BuildMapRequest request;
    request.set_session_id(session_id);
    *request.mutable_train() = ShortTraining();
    request.set_anchor_spacing_m(kAnchorSpacingM);
    absl::StatusOr<v1::BuildMapResponse> started = client_->BuildMap(request);
    EXPECT_TRUE(started.ok()) << started.status();
    if (!started.ok()) return 0;
    absl::StatusOr<v1::JobProgress> done = client_->WatchJob(started->job_id());
    EXPECT_TRUE(done.ok()) << done.status();
    if (!done.ok()) return 0;
    EXPECT_EQ(done->state(), v1::JOB_STATE_SUCCEEDED) << done->message();
    return done->result_id();
  }

  std::string Snapshot() { return StoredSnapshot(*client_); }

  TempDir dir_;
  std::string world_dir_;
  std::string db_path_;
  std::vector<Session> world_;
  std::unique_ptr<ServerProcess> server_;
  std::unique_ptr<Client> client_;
};

}  // namespace flatvpr::integration

#endif  // FLATVPR_TESTS_INTEGRATION_SERVICE_FIXTURE_H_
