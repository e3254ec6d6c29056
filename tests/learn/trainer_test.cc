#include "core/learn/trainer.h"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <vector>

namespace flatvpr::learn {
namespace {

constexpr int kDim = 16;
constexpr int kHidden = 32;

// A smooth, curved route: frames about 1 m apart (speed varies) along a
// wavy loop, descriptors a normalised mixture of sinusoids of arc length
// with a ~60 m period, so that they bend well within a 30-frame segment.
TrainingSession CurvedSession(int num_frames, int anchor_every, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  constexpr int kComponents = 6;
  Eigen::MatrixXd directions(kComponents, kDim);
  for (int k = 0; k < kComponents; ++k) {
    for (int d = 0; d < kDim; ++d) directions(k, d) = normal(rng);
  }
  TrainingSession session;
  session.descriptors.resize(num_frames, kDim);
  double s_m = 0.0;
  for (int i = 0; i < num_frames; ++i) {
    if (i > 0) s_m += 1.0 + 0.3 * std::sin(0.05 * i);
    session.arc_length_m.push_back(s_m);
    const double heading = s_m / 80.0 + 0.4 * std::sin(s_m / 25.0);
    Pose2 pose;
    if (i > 0) {
      const double step = s_m - session.arc_length_m[i - 1];
      pose.x_m = session.poses.back().x_m + step * std::cos(heading);
      pose.y_m = session.poses.back().y_m + step * std::sin(heading);
    }
    pose.theta_rad = heading;
    session.poses.push_back(pose);
    Eigen::RowVectorXd f = Eigen::RowVectorXd::Zero(kDim);
    for (int k = 0; k < kComponents; ++k) {
      const double omega = 2.0 * M_PI / (40.0 + 15.0 * k);
      f += std::sin(omega * s_m + k) * directions.row(k);
    }
    f += 0.5 * directions.row(0);  // keep away from the origin
    session.descriptors.row(i) = (f / f.norm()).cast<float>();
  }
  for (int a = 0; a < num_frames - 1; a += anchor_every) session.anchor_indices.push_back(a);
  if (session.anchor_indices.back() != num_frames - 1) {
    session.anchor_indices.push_back(num_frames - 1);
  }
  return session;
}

AdapterConfig SmallConfig() {
  AdapterConfig config;
  config.descriptor_dim = kDim;
  config.hidden_dim = kHidden;
  return config;
}

TrainerOptions FastOptions(int epochs) {
  TrainerOptions options;
  options.epochs = epochs;
  // Ten times the default rate over a tenth-or-less of the epochs: a test
  // budget, not a recommendation.
  options.learning_rate = 1e-3;
  options.batch_frames = 64;
  options.seed = 7;
  options.num_threads = 1;  // the machine is shared; tiny GEMMs gain nothing from threads
  options.losses.keep_pairs_per_batch = 64;
  options.losses.triplets_per_batch = 32;
  return options;
}

bool SameParams(const Adapter& a, const Adapter& b) {
  std::vector<std::vector<float>> values_a, values_b;
  a.params().ForEach([&](const char*, const float* data, int64_t size) {
    values_a.emplace_back(data, data + size);
  });
  b.params().ForEach([&](const char*, const float* data, int64_t size) {
    values_b.emplace_back(data, data + size);
  });
  if (values_a.size() != values_b.size()) return false;
  for (size_t t = 0; t < values_a.size(); ++t) {
    if (values_a[t].size() != values_b[t].size()) return false;
    if (std::memcmp(values_a[t].data(), values_b[t].data(), values_a[t].size() * sizeof(float)) !=
        0) {
      return false;
    }
  }
  return true;
}

TEST(TrainAdapter, ReducesFlatnessLossWithAllLossesOn) {
  const std::vector<TrainingSession> sessions = {CurvedSession(300, 30, 1)};
  Adapter adapter = Adapter::Initialize(SmallConfig(), 3);
  const TrainerOptions options = FastOptions(60);
  absl::StatusOr<TrainingSummary> summary = TrainAdapter(sessions, options, &adapter);
  ASSERT_TRUE(summary.ok()) << summary.status();
  EXPECT_EQ(summary->termination, TrainingTermination::kCompleted);
  EXPECT_EQ(summary->epochs_run, 60);
  ASSERT_EQ(summary->history.size(), 60u);
  EXPECT_EQ(summary->num_frames, 300);
  EXPECT_GT(summary->initial_losses.flat, 0.0);
  // Pairs and triplets were sampled (and some triplets violate the margin on
  // these periodic descriptors), so those terms took part.
  EXPECT_GT(summary->initial_losses.keep, 0.0);
  EXPECT_GT(summary->initial_losses.tri, 0.0);
  // Flattening is what the adapter is trained for: at least halve it.
  EXPECT_LT(summary->final_losses.flat, 0.5 * summary->initial_losses.flat)
      << "initial " << summary->initial_losses.flat << " final " << summary->final_losses.flat;
  EXPECT_LT(summary->final_losses.total, summary->initial_losses.total);
  EXPECT_TRUE(std::isfinite(summary->gflops_per_s));
}

TEST(TrainAdapter, InitialLossesMatchEvaluateLosses) {
  const std::vector<TrainingSession> sessions = {CurvedSession(120, 20, 2)};
  Adapter adapter = Adapter::Initialize(SmallConfig(), 4);
  const TrainerOptions options = FastOptions(0);
  const absl::StatusOr<LossTerms> before = EvaluateLosses(sessions, options, adapter);
  ASSERT_TRUE(before.ok()) << before.status();
  const Adapter initial = adapter;
  absl::StatusOr<TrainingSummary> summary = TrainAdapter(sessions, options, &adapter);
  ASSERT_TRUE(summary.ok()) << summary.status();
  EXPECT_EQ(summary->epochs_run, 0);
  EXPECT_TRUE(summary->history.empty());
  EXPECT_EQ(summary->initial_losses.total, before->total);
  EXPECT_EQ(summary->final_losses.total, before->total);
  EXPECT_TRUE(SameParams(adapter, initial));
}

TEST(TrainAdapter, SameSeedGivesBitIdenticalWeights) {
  const std::vector<TrainingSession> sessions = {CurvedSession(200, 25, 5),
                                                 CurvedSession(150, 30, 6)};
  const TrainerOptions options = FastOptions(4);
  Adapter first = Adapter::Initialize(SmallConfig(), 8);
  Adapter second = Adapter::Initialize(SmallConfig(), 8);
  ASSERT_TRUE(TrainAdapter(sessions, options, &first).ok());
  ASSERT_TRUE(TrainAdapter(sessions, options, &second).ok());
  EXPECT_TRUE(SameParams(first, second));

  TrainerOptions other_seed = options;
  other_seed.seed = options.seed + 1;
  Adapter third = Adapter::Initialize(SmallConfig(), 8);
  ASSERT_TRUE(TrainAdapter(sessions, other_seed, &third).ok());
  EXPECT_FALSE(SameParams(first, third));
}

TEST(TrainAdapter, CancellationAfterEpochKKeepsExactlyKEpochs) {
  const std::vector<TrainingSession> sessions = {CurvedSession(150, 25, 9)};
  constexpr int kStopAfter = 3;
  std::atomic<bool> cancel{false};
  Adapter cancelled = Adapter::Initialize(SmallConfig(), 10);
  absl::StatusOr<TrainingSummary> summary = TrainAdapter(
      sessions, FastOptions(20), &cancelled,
      [&cancel](const EpochStats& stats) {
        if (stats.epoch == kStopAfter) cancel = true;
      },
      &cancel);
  ASSERT_TRUE(summary.ok()) << summary.status();
  EXPECT_EQ(summary->termination, TrainingTermination::kCancelled);
  EXPECT_EQ(summary->epochs_run, kStopAfter);
  EXPECT_EQ(summary->history.size(), static_cast<size_t>(kStopAfter));

  // The adapter is exactly the one a 3-epoch run produces.
  Adapter three_epochs = Adapter::Initialize(SmallConfig(), 10);
  ASSERT_TRUE(TrainAdapter(sessions, FastOptions(kStopAfter), &three_epochs).ok());
  EXPECT_TRUE(SameParams(cancelled, three_epochs));
}

TEST(TrainAdapter, CancelledBeforeStartRunsNoEpoch) {
  const std::vector<TrainingSession> sessions = {CurvedSession(100, 25, 11)};
  const std::atomic<bool> cancel{true};
  Adapter adapter = Adapter::Initialize(SmallConfig(), 12);
  absl::StatusOr<TrainingSummary> summary =
      TrainAdapter(sessions, FastOptions(5), &adapter, {}, &cancel);
  ASSERT_TRUE(summary.ok()) << summary.status();
  EXPECT_EQ(summary->termination, TrainingTermination::kCancelled);
  EXPECT_EQ(summary->epochs_run, 0);
}

TEST(TrainAdapter, ProgressCallbackRunsOncePerEpochInOrder) {
  const std::vector<TrainingSession> sessions = {CurvedSession(100, 20, 13)};
  Adapter adapter = Adapter::Initialize(SmallConfig(), 14);
  std::vector<EpochStats> seen;
  absl::StatusOr<TrainingSummary> summary =
      TrainAdapter(sessions, FastOptions(5), &adapter,
                   [&seen](const EpochStats& stats) { seen.push_back(stats); });
  ASSERT_TRUE(summary.ok()) << summary.status();
  ASSERT_EQ(seen.size(), 5u);
  for (int e = 0; e < 5; ++e) {
    EXPECT_EQ(seen[e].epoch, e + 1);
    EXPECT_EQ(seen[e].epochs, 5);
    EXPECT_EQ(seen[e].losses.total, summary->history[e].losses.total);
    if (e > 0) {
      EXPECT_GE(seen[e].elapsed_s, seen[e - 1].elapsed_s);
    }
  }
}

TEST(TrainAdapter, AdamWDiffersFromAdam) {
  const std::vector<TrainingSession> sessions = {CurvedSession(120, 20, 15)};
  TrainerOptions adam = FastOptions(3);
  TrainerOptions adamw = adam;
  adamw.optimizer = Optimizer::kAdamW;
  Adapter a = Adapter::Initialize(SmallConfig(), 16);
  Adapter b = Adapter::Initialize(SmallConfig(), 16);
  ASSERT_TRUE(TrainAdapter(sessions, adam, &a).ok());
  ASSERT_TRUE(TrainAdapter(sessions, adamw, &b).ok());
  EXPECT_FALSE(SameParams(a, b));
  // Decoupled decay shrinks the weights: ‖w1‖ is smaller under AdamW.
  EXPECT_LT(b.params().w1.norm(), a.params().w1.norm());
}

void ExpectInvalidArgumentMentioning(const absl::Status& status, const std::string& field) {
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << status;
  EXPECT_NE(status.message().find(field), absl::string_view::npos) << status;
}

TEST(TrainAdapter, RejectsInvalidSessionsNamingTheField) {
  const TrainingSession good = CurvedSession(60, 20, 17);
  Adapter adapter = Adapter::Initialize(SmallConfig(), 18);
  const TrainerOptions options = FastOptions(1);

  TrainingSession unsorted = good;
  unsorted.arc_length_m[5] = unsorted.arc_length_m[4] - 1.0;
  ExpectInvalidArgumentMentioning(TrainAdapter({good, unsorted}, options, &adapter).status(),
                                  "sessions[1].arc_length_m[5]");

  TrainingSession short_poses = good;
  short_poses.poses.pop_back();
  ExpectInvalidArgumentMentioning(TrainAdapter({short_poses}, options, &adapter).status(),
                                  "sessions[0].poses");

  TrainingSession nan_descriptor = good;
  nan_descriptor.descriptors(7, 3) = std::nanf("");
  ExpectInvalidArgumentMentioning(TrainAdapter({nan_descriptor}, options, &adapter).status(),
                                  "descriptors row 7");

  TrainingSession missing_last_anchor = good;
  missing_last_anchor.anchor_indices.back() = 50;
  ExpectInvalidArgumentMentioning(TrainAdapter({missing_last_anchor}, options, &adapter).status(),
                                  "anchor_indices");

  TrainingSession unsorted_anchors = good;
  std::swap(unsorted_anchors.anchor_indices[1], unsorted_anchors.anchor_indices[2]);
  ExpectInvalidArgumentMentioning(TrainAdapter({unsorted_anchors}, options, &adapter).status(),
                                  "anchor_indices[2]");

  TrainingSession wrong_dim = good;
  wrong_dim.descriptors = DescriptorMatrix::Ones(60, kDim + 1);
  ExpectInvalidArgumentMentioning(TrainAdapter({wrong_dim}, options, &adapter).status(),
                                  "descriptor_dim");

  ExpectInvalidArgumentMentioning(TrainAdapter({}, options, &adapter).status(), "sessions");
}

TEST(TrainAdapter, RejectsInvalidOptionsAndAdapters) {
  const std::vector<TrainingSession> sessions = {CurvedSession(60, 20, 19)};
  Adapter adapter = Adapter::Initialize(SmallConfig(), 20);

  TrainerOptions bad_rate = FastOptions(1);
  bad_rate.learning_rate = 0.0;
  ExpectInvalidArgumentMentioning(TrainAdapter(sessions, bad_rate, &adapter).status(),
                                  "learning_rate");

  TrainerOptions bad_batch = FastOptions(1);
  bad_batch.batch_frames = 0;
  ExpectInvalidArgumentMentioning(TrainAdapter(sessions, bad_batch, &adapter).status(),
                                  "batch_frames");

  TrainerOptions bad_loss = FastOptions(1);
  bad_loss.losses.keep_weight = -1.0;
  ExpectInvalidArgumentMentioning(TrainAdapter(sessions, bad_loss, &adapter).status(),
                                  "keep_weight");

  Adapter identity = Adapter::Identity(kDim);
  ExpectInvalidArgumentMentioning(TrainAdapter(sessions, FastOptions(1), &identity).status(),
                                  "identity");
  ExpectInvalidArgumentMentioning(TrainAdapter(sessions, FastOptions(1), nullptr).status(),
                                  "adapter");
}

// Memory (issue 13): the estimate grows with each size a client chooses,
// and refusing names the parameter that drives it.
TEST(EstimateTrainingMemory, NamesTheParameterThatDrivesIt) {
  AdapterConfig config;
  config.descriptor_dim = 384;
  TrainerOptions options;
  const MemoryEstimate normal = EstimateTrainingMemory(config, options, 5000);
  // The paper's size: well under 100 MB (2.6 MB of weights, a 1024-row batch).
  EXPECT_LT(normal.total_bytes(), int64_t{100} << 20);
  EXPECT_TRUE(normal.CheckWithin(int64_t{4} << 30, "this training", "max_job_memory_bytes").ok());

  config.hidden_dim = 65536;  // 4.3 G parameters
  const MemoryEstimate wide = EstimateTrainingMemory(config, options, 5000);
  EXPECT_GT(wide.total_bytes(), int64_t{16} << 30);
  const absl::Status refused =
      wide.CheckWithin(int64_t{4} << 30, "this training", "max_job_memory_bytes");
  EXPECT_EQ(refused.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(refused.message().find("hidden_dim 65536"), std::string::npos) << refused;
  EXPECT_NE(refused.message().find("max_job_memory_bytes = 4.0 GiB"), std::string::npos) << refused;

  config.hidden_dim = 512;
  options.losses.keep_pairs_per_batch = std::numeric_limits<int>::max();
  const absl::Status pairs = EstimateTrainingMemory(config, options, 5000)
                                 .CheckWithin(int64_t{4} << 30, "this training", "limit");
  EXPECT_EQ(pairs.code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(pairs.message().find("keep_pairs_per_batch"), std::string::npos) << pairs;
}

// The positive pairs depend on the route: counted, and bounded.
TEST(TrainAdapter, TooManyPositivePairsIsResourceExhaustedNamingTheRadius) {
  const std::vector<TrainingSession> sessions = {CurvedSession(300, 30, 1)};
  TrainerOptions options = FastOptions(1);
  options.losses.positive_radius_m = 1e6;  // every frame is every frame's positive
  options.losses.negative_radius_m = 2e6;
  options.max_positive_pairs = 1000;
  Adapter adapter = Adapter::Initialize(SmallConfig(), 1);
  absl::StatusOr<TrainingSummary> summary = TrainAdapter(sessions, options, &adapter);
  ASSERT_FALSE(summary.ok());
  EXPECT_EQ(summary.status().code(), absl::StatusCode::kResourceExhausted);
  EXPECT_NE(summary.status().message().find("positive_radius_m"), std::string::npos)
      << summary.status();
  options.max_positive_pairs = 0;  // unbounded: 300 frames fit
  EXPECT_TRUE(TrainAdapter(sessions, options, &adapter).ok());
}

}  // namespace
}  // namespace flatvpr::learn
