// Data integrity against the real server binary (issue 13, items 1–3 and
// 10–12): a deleted map is never answered (ids are not reused, the map cache
// cannot resurrect it), one process owns a database and a port, no request
// size can exhaust the server's memory, secrets stay off the command line,
// the loopback rule checks the address actually bound, and a backup copy
// left by a killed server is removed at start-up.
#include <signal.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <future>
#include <random>
#include <thread>

#include "absl/strings/match.h"
#include "tests/integration/service_fixture.h"

namespace flatvpr::integration {
namespace {

using Clock = std::chrono::steady_clock;

// A straight 1 m-spaced route of `n` frames with seeded random unit
// descriptors of `dim` (large enough that loading its map takes a while).
Session StraightSession(int n, int dim, uint32_t seed) {
  Session session;
  session.name = "long";
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal;
  session.descriptors.resize(n, dim);
  for (int i = 0; i < n; ++i) {
    for (int d = 0; d < dim; ++d) session.descriptors(i, d) = normal(rng);
    session.descriptors.row(i).normalize();
    session.timestamps_s.push_back(0.5 * i);
    session.poses.push_back({static_cast<double>(i), 0.0, 0.0});
  }
  return session;
}

class IntegrityTest : public ServiceTest {
 protected:
  int64_t StartBuild(const v1::BuildMapRequest& request, int64_t* job_id = nullptr) {
    absl::StatusOr<v1::BuildMapResponse> started = client_->BuildMap(request);
    EXPECT_TRUE(started.ok()) << started.status();
    if (!started.ok()) return 0;
    if (job_id != nullptr) *job_id = started->job_id();
    return started->map_id();
  }
  // Builds a map of `session_id` with the stored adapter; waits until READY.
  int64_t BuildWithAdapter(int64_t session_id, int64_t adapter_id) {
    v1::BuildMapRequest request;
    request.set_session_id(session_id);
    request.set_adapter_id(adapter_id);
    int64_t job_id = 0;
    const int64_t map_id = StartBuild(request, &job_id);
    absl::StatusOr<v1::JobProgress> done = WaitForJob(*client_, job_id, 120.0);
    EXPECT_TRUE(done.ok()) << done.status();
    EXPECT_EQ(done->state(), v1::JOB_STATE_SUCCEEDED) << done->message();
    return map_id;
  }
};

// Item 1. Reproduction: a QueryPlace loads map X (a cold load of a
// 20,000-frame 384-d map), DeleteMap(X) answers OK meanwhile, the load then
// put X back in the cache, and the next BuildMap got X's id back: QueryPlace
// answered with the deleted map's data. Now a deleted id stays NOT_FOUND and
// the next map gets a new id. Bounded loop over delays spread across the
// load time.
TEST_F(IntegrityTest, ADeletedMapIsNeverAnsweredEvenWhenItWasLoadingDuringTheDelete) {
  StartServer();
  constexpr int kDim = 384;
  const Session train = StraightSession(400, kDim, 1);
  const Session big = StraightSession(20000, kDim, 2);
  absl::StatusOr<v1::UploadSessionResponse> train_id = client_->UploadSession(train, {.name = "t", .season = "", .idempotency_key = ""});
  absl::StatusOr<v1::UploadSessionResponse> big_id = client_->UploadSession(big, {.name = "big", .season = "", .idempotency_key = ""});
  ASSERT_TRUE(train_id.ok() && big_id.ok()) << train_id.status() << big_id.status();
  v1::TrainAdapterRequest train_request;
  train_request.add_session_ids(train_id->session_id());
  *train_request.mutable_parameters() = ShortTraining();
  train_request.mutable_parameters()->set_epochs(1);
  absl::StatusOr<int64_t> train_job = client_->TrainAdapter(train_request);
  ASSERT_TRUE(train_job.ok()) << train_job.status();
  absl::StatusOr<v1::JobProgress> trained = WaitForJob(*client_, *train_job, 120.0);
  ASSERT_TRUE(trained.ok() && trained->state() == v1::JOB_STATE_SUCCEEDED);
  const int64_t adapter_id = trained->result_id();
  const DescriptorMatrix query = big.descriptors.middleRows(5000, 1);

  // How long a cold load takes (the first query of a fresh map).
  const int64_t first = BuildWithAdapter(big_id->session_id(), adapter_id);
  const Clock::time_point cold = Clock::now();
  ASSERT_TRUE(client_->QueryPlace(first, query, 1, v1::SEARCH_MODE_DENSE).ok());
  const double load_ms = std::chrono::duration<double, std::milli>(Clock::now() - cold).count();
  std::printf("cold load of a 20000-frame 384-d map: %.0f ms\n", load_ms);
  ASSERT_TRUE(client_->DeleteMap(first).ok());
  int64_t last_id = first;

  int raced = 0;
  for (double fraction : {0.1, 0.3, 0.5, 0.7, 0.9}) {
    SCOPED_TRACE(absl::StrCat("delete at ", fraction, " of the load"));
    const int64_t map_id = BuildWithAdapter(big_id->session_id(), adapter_id);  // not loaded yet
    ASSERT_GT(map_id, last_id);  // never an id handed out before
    std::future<absl::StatusOr<std::vector<v1::PlaceList>>> loading =
        std::async(std::launch::async, [&] {
          return client_->QueryPlace(map_id, query, 1, v1::SEARCH_MODE_DENSE);
        });
    std::this_thread::sleep_for(std::chrono::duration<double, std::milli>(fraction * load_ms));
    ASSERT_TRUE(client_->DeleteMap(map_id).ok());
    const absl::StatusOr<std::vector<v1::PlaceList>> during = loading.get();
    // The query that raced the delete may answer from what it read before
    // the delete (it started first), or NOT_FOUND.
    if (during.ok()) {
      ++raced;
    } else {
      EXPECT_TRUE(absl::IsNotFound(during.status())) << during.status();
    }
    // Once the delete has answered, the map is gone for every later call.
    for (int k = 0; k < 3; ++k) {
      absl::StatusOr<std::vector<v1::PlaceList>> after =
          client_->QueryPlace(map_id, query, 1, v1::SEARCH_MODE_DENSE);
      ASSERT_FALSE(after.ok()) << "deleted map " << map_id << " answered";
      EXPECT_TRUE(absl::IsNotFound(after.status())) << after.status();
    }
    EXPECT_TRUE(absl::IsNotFound(client_->GetMap(map_id).status()));
    last_id = map_id;
  }
  // The next map gets a new id and its own data.
  const int64_t next = BuildWithAdapter(big_id->session_id(), adapter_id);
  EXPECT_GT(next, last_id);
  EXPECT_TRUE(client_->QueryPlace(next, query, 1, v1::SEARCH_MODE_DENSE).ok());
  std::printf("queries that raced a delete and answered from before it: %d of 5\n", raced);
}

// Item 2. Reproduction: a second flatvpr-server on the same database
// started, failed the first one's running job ("left running by a previous
// server"), and each then served what the other had deleted; a second one on
// the same port started too (SO_REUSEPORT) and split the clients.
TEST_F(IntegrityTest, OneServerOwnsADatabaseAndAPort) {
  StartServer();
  const std::vector<int64_t> ids = UploadWorld();
  ASSERT_EQ(ids.size(), world_.size());
  // A job that runs for as long as the test does.
  v1::BuildMapRequest slow;
  slow.set_session_id(ids[0]);
  *slow.mutable_train() = ShortTraining();
  slow.mutable_train()->set_epochs(1000000);
  int64_t job_id = 0;
  ASSERT_GT(StartBuild(slow, &job_id), 0);

  absl::StatusOr<int> port = PickFreeLoopbackPort();
  ASSERT_TRUE(port.ok());
  const CommandResult same_db = RunCommand(
      ServerBinary(),
      {"--listen", absl::StrCat("127.0.0.1:", *port), "--db", db_path_}, 20.0);
  EXPECT_EQ(same_db.exit_code, 1) << same_db.out << same_db.err;
  const std::string same_db_output = same_db.out + same_db.err;
  EXPECT_TRUE(absl::StrContains(same_db_output, "is in use by process " +
                                                    std::to_string(server_->pid())))
      << same_db_output;
  EXPECT_TRUE(absl::StrContains(same_db_output, db_path_)) << same_db_output;

  const CommandResult same_port =
      RunCommand(ServerBinary(), {"--listen", server_->target(), "--db", dir_.File("other.db")},
                 20.0);
  EXPECT_EQ(same_port.exit_code, 1) << same_port.out << same_port.err;
  EXPECT_TRUE(absl::StrContains(same_port.out + same_port.err, "in use by another process"))
      << same_port.out << same_port.err;
  EXPECT_FALSE(std::filesystem::exists(dir_.File("other.db")));

  // The first server's job runs on, untouched.
  absl::StatusOr<v1::JobProgress> job = client_->GetJob(job_id);
  ASSERT_TRUE(job.ok()) << job.status();
  EXPECT_TRUE(job->state() == v1::JOB_STATE_RUNNING || job->state() == v1::JOB_STATE_QUEUED)
      << v1::JobState_Name(job->state()) << " " << job->message();

  // A restore cannot write into the database a server holds.
  const CommandResult backup = RunCli(server_->target(), {"backup", "--out", dir_.File("b.db")});
  ASSERT_EQ(backup.exit_code, 0) << backup.err;
  const CommandResult restore =
      RunCommand(ServerBinary(), {"--restore", dir_.File("b.db"), "--db", db_path_}, 60.0);
  EXPECT_EQ(restore.exit_code, 1);
  EXPECT_TRUE(absl::StrContains(restore.out + restore.err, "in use by process"))
      << restore.out << restore.err;
  ASSERT_TRUE(client_->CancelJob(job_id).ok());
  ASSERT_TRUE(server_->Stop().ok());
  // Stopped, the database is free again.
  ASSERT_NO_FATAL_FAILURE(StartServer());
  EXPECT_TRUE(client_->Health().ok());
}

// Item 3. Reproduction: BuildMap with train { hidden_dim: 65536 } under a
// 4 GiB address-space limit killed the server (std::bad_alloc in a job
// thread called std::terminate); keep_pairs_per_batch = 2^31-1 did the same
// after ~14 s. Now each oversize size is refused up front naming it, and a
// size only the data reveals (positive pairs) fails its job only.
TEST_F(IntegrityTest, NoRequestSizeCanExhaustTheServersMemory) {
  StartServer({"--log-level", "warn", "--limit", "max_job_memory_bytes=4194304"});
  const std::vector<int64_t> ids = UploadWorld();
  ASSERT_EQ(ids.size(), world_.size());
  const std::string before = Snapshot();
  struct Oversize {
    const char* words;
    std::function<void(v1::TrainingParameters*)> set;
  };
  const std::vector<Oversize> oversize = {
      {"hidden_dim 65536", [](v1::TrainingParameters* p) { p->mutable_adapter()->set_hidden_dim(65536); }},
      {"keep_pairs_per_batch", [](v1::TrainingParameters* p) {
         p->mutable_losses()->set_keep_pairs_per_batch(std::numeric_limits<int32_t>::max());
       }},
      {"triplets_per_batch", [](v1::TrainingParameters* p) {
         p->mutable_losses()->set_triplets_per_batch(std::numeric_limits<int32_t>::max());
       }},
  };
  for (const Oversize& c : oversize) {
    SCOPED_TRACE(c.words);
    v1::BuildMapRequest build;
    build.set_session_id(ids[0]);
    *build.mutable_train() = ShortTraining();
    c.set(build.mutable_train());
    absl::StatusOr<v1::BuildMapResponse> refused = client_->BuildMap(build);
    ASSERT_FALSE(refused.ok());
    EXPECT_EQ(refused.status().code(), absl::StatusCode::kResourceExhausted) << refused.status();
    EXPECT_TRUE(absl::StrContains(refused.status().message(), c.words)) << refused.status();
    EXPECT_TRUE(absl::StrContains(refused.status().message(), "max_job_memory_bytes"));
    v1::TrainAdapterRequest train;
    train.add_session_ids(ids[0]);
    *train.mutable_parameters() = build.train();
    absl::StatusOr<int64_t> train_refused = client_->TrainAdapter(train);
    ASSERT_FALSE(train_refused.ok());
    EXPECT_EQ(train_refused.status().code(), absl::StatusCode::kResourceExhausted);
  }
  EXPECT_EQ(Snapshot(), before);  // nothing reserved, nothing stored

  // Every frame a positive of every other: counted, and the job fails.
  v1::BuildMapRequest wide;
  wide.set_session_id(ids[0]);
  *wide.mutable_train() = ShortTraining();
  wide.mutable_train()->mutable_losses()->set_positive_radius_m(1e6);
  wide.mutable_train()->mutable_losses()->set_negative_radius_m(2e6);
  int64_t job_id = 0;
  const int64_t map_id = StartBuild(wide, &job_id);
  ASSERT_GT(map_id, 0);
  absl::StatusOr<v1::JobProgress> failed = WaitForJob(*client_, job_id, 60.0);
  ASSERT_TRUE(failed.ok()) << failed.status();
  EXPECT_EQ(failed->state(), v1::JOB_STATE_FAILED);
  EXPECT_EQ(failed->status_code(), static_cast<int>(absl::StatusCode::kResourceExhausted));
  EXPECT_TRUE(absl::StrContains(failed->message(), "positive_radius_m")) << failed->message();
  EXPECT_EQ(client_->GetMap(map_id)->state(), v1::MAP_STATE_FAILED);
  // The server serves on.
  EXPECT_TRUE(client_->Health().ok());
  EXPECT_GT(BuildMapWithTraining(ids[1]), map_id);
}

// Item 10. Reproduction: `--listen 127.evil.invalid:50071` passed the
// loopback check (a text prefix) without keys and resolved through DNS.
TEST_F(IntegrityTest, TheLoopbackRuleChecksTheAddressBound) {
  const CommandResult evil = RunCommand(
      ServerBinary(), {"--listen", "127.evil.invalid:0", "--db", dir_.File("x.db")}, 20.0);
  EXPECT_EQ(evil.exit_code, 1);
  EXPECT_TRUE(absl::StrContains(evil.out + evil.err, "cannot resolve the listen host"))
      << evil.out << evil.err;
  const CommandResult wildcard =
      RunCommand(ServerBinary(), {"--listen", "0.0.0.0:0", "--db", dir_.File("y.db")}, 20.0);
  EXPECT_EQ(wildcard.exit_code, 1);
  EXPECT_TRUE(absl::StrContains(wildcard.out + wildcard.err, "not only loopback"))
      << wildcard.out << wildcard.err;
  // (A name that resolves to loopback only, like localhost, is loopback:
  // ListenerTest.LoopbackIsKnownByTheBoundAddressNotByTheName.)
}

// Item 11. Reproduction: `--auth-token SECRET` showed in `ps` and
// /proc/PID/cmdline. The flag is now an error saying where secrets go.
TEST_F(IntegrityTest, SecretsAreTakenFromAFileOrTheEnvironmentNotTheCommandLine) {
  const CommandResult flag = RunCommand(
      ServerBinary(), {"--auth-token", "s3cret-value", "--db", dir_.File("x.db")}, 20.0);
  EXPECT_EQ(flag.exit_code, 2);
  EXPECT_TRUE(absl::StrContains(flag.err, "--auth-token-file")) << flag.err;
  EXPECT_FALSE(std::filesystem::exists(dir_.File("x.db")));
  const std::string token_file = dir_.File("token");
  std::ofstream(token_file) << "s3cret-value\n";
  StartServer({"--log-level", "warn", "--auth-token-file", token_file});
  std::ifstream cmdline(absl::StrCat("/proc/", server_->pid(), "/cmdline"));
  const std::string args((std::istreambuf_iterator<char>(cmdline)), {});
  EXPECT_FALSE(absl::StrContains(args, "s3cret-value"));
  const CommandResult keyless = RunCli(server_->target(), {"sessions"});
  EXPECT_NE(keyless.exit_code, 0);
  EXPECT_TRUE(absl::StrContains(keyless.err, "UNAUTHENTICATED")) << keyless.err;
  const CommandResult keyed = RunCli(server_->target(), {"--api-key", "s3cret-value", "sessions"});
  EXPECT_EQ(keyed.exit_code, 0) << keyed.err;
}

// Item 12. Reproduction: SIGKILL during a Backup left DB.backup-PID-N (319
// MB) forever. The next start removes such copies (only those).
TEST_F(IntegrityTest, ABackupCopyLeftByAKilledServerIsRemovedAtStart) {
  StartServer();
  ASSERT_EQ(UploadWorld().size(), world_.size());
  server_->Kill();
  const std::string stale = db_path_ + ".backup-99999-0";
  std::filesystem::copy_file(db_path_, stale);
  std::ofstream(stale + ".partial") << std::string(4096, 'x');
  std::ofstream(db_path_ + ".backup-by-hand") << "mine";
  ASSERT_NO_FATAL_FAILURE(StartServer());
  EXPECT_FALSE(std::filesystem::exists(stale));
  EXPECT_FALSE(std::filesystem::exists(stale + ".partial"));
  EXPECT_TRUE(std::filesystem::exists(db_path_ + ".backup-by-hand"));
  EXPECT_TRUE(absl::StrContains(server_->Log(), "removed 2 backup copy file(s)")) << server_->Log();
  EXPECT_EQ(client_->ListSessions()->size(), world_.size());
}

}  // namespace
}  // namespace flatvpr::integration
