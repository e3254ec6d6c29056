#include "core/em/em_builder.h"

#include <cmath>
#include <set>

#include <gtest/gtest.h>

#include "core/map/anchors.h"
#include "core/map/route.h"
#include "core/sim/world.h"

namespace flatvpr::em {
namespace {

// A small world of the documented generator (docs/WORLD.md parameters,
// shortened): 1.5 km, 3 sessions, D = 32.
const sim::World& SmallWorld() {
  static const sim::World* world = [] {
    sim::WorldOptions options;
    options.route_length_m = 1500.0;
    options.num_sessions = 3;
    options.num_sessions_with_gap = 0;
    options.descriptor_dim = 32;
    return new sim::World(*sim::GenerateWorld(options));
  }();
  return *world;
}

learn::Adapter SmallAdapter(uint64_t seed = 1) {
  learn::AdapterConfig config;
  config.descriptor_dim = 32;
  config.hidden_dim = 32;
  return learn::Adapter::Initialize(config, seed);
}

EmOptions SmallOptions() {
  EmOptions options;
  options.iterations = 2;
  options.initial_training.epochs = 8;
  options.initial_training.learning_rate = 1e-3;
  options.initial_training.num_threads = 1;
  options.epochs_per_iteration = 3;
  options.e_step.curvature_weight = 0.5;
  return options;
}

TEST(RunEm, RecordsTheTableAndRollsBackToTheBestValidatedIteration) {
  const Session& session = SmallWorld().sessions[0];
  const EmOptions options = SmallOptions();
  std::vector<int> epochs_seen;
  EmCallbacks callbacks;
  callbacks.on_epoch = [&](int iteration, const learn::EpochStats&) {
    epochs_seen.push_back(iteration);
  };
  auto result = RunEm({session}, options, SmallAdapter(), callbacks);
  ASSERT_TRUE(result.ok()) << result.status();
  const EmSummary& summary = result->summary;
  EXPECT_EQ(summary.termination, EmTermination::kCompleted);
  ASSERT_EQ(summary.iterations.size(), 1u + 1u + 2u);  // identity, 0, 1, 2
  EXPECT_EQ(epochs_seen.size(), 8u + 3u + 3u);
  EXPECT_EQ(summary.iterations[0].iteration, kIdentityIteration);
  EXPECT_TRUE(std::isnan(summary.iterations[0].flat_loss));

  const std::vector<int> uniform = *map::SelectUniformAnchors(map::ArcLengths(session.poses), 100.0);
  double best_mrr = -1.0;
  for (size_t r = 0; r < summary.iterations.size(); ++r) {
    const EmIteration& row = summary.iterations[r];
    if (r > 0) {
      EXPECT_EQ(row.iteration, static_cast<int>(r) - 1);
    }
    EXPECT_GE(row.jaccard, 0.0);
    EXPECT_LE(row.jaccard, 1.0);
    EXPECT_GE(row.validation_mrr, 0.0);
    EXPECT_LE(row.validation_mrr, 1.0);
    EXPECT_GT(row.storage_bytes, 0);
    // The fixed budget: |S_0| anchors (within one of the uniform count on
    // the full session, since held-out frames are not candidates).
    EXPECT_NEAR(row.num_anchors, static_cast<int>(uniform.size()), 1);
    best_mrr = std::max(best_mrr, row.validation_mrr);
  }
  EXPECT_DOUBLE_EQ(summary.iterations[1].jaccard, 1.0);
  EXPECT_LT(summary.iterations[2].jaccard, 1.0);  // the E-step moved anchors
  // The returned candidate is the best validated one.
  const EmIteration& best = summary.iterations[summary.best_iteration + 1];
  EXPECT_EQ(best.validation_mrr, best_mrr);
  EXPECT_EQ(summary.fell_back_to_identity, summary.best_iteration == kIdentityIteration);
  EXPECT_EQ(result->adapter.is_identity(), summary.fell_back_to_identity);
  ASSERT_EQ(static_cast<int>(result->anchors.size()), best.num_anchors);
  EXPECT_EQ(result->anchors.front(), 0);
  EXPECT_EQ(result->anchors.back(), session.num_frames() - 1);
  for (int a : result->anchors) {
    EXPECT_FALSE(a % options.validation_stride == options.validation_stride / 2 && a != 0 &&
                 a != session.num_frames() - 1)
        << "held-out frame " << a << " became an anchor";
  }
  EXPECT_GT(summary.num_validation_frames, session.num_frames() / 11);
}

TEST(RunEm, IsDeterministic) {
  const Session& session = SmallWorld().sessions[1];
  EmOptions options = SmallOptions();
  options.iterations = 1;
  auto a = RunEm({session}, options, SmallAdapter());
  auto b = RunEm({session}, options, SmallAdapter());
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->anchors, b->anchors);
  ASSERT_EQ(a->summary.iterations.size(), b->summary.iterations.size());
  for (size_t r = 0; r < a->summary.iterations.size(); ++r) {
    EXPECT_EQ(a->summary.iterations[r].validation_mrr, b->summary.iterations[r].validation_mrr);
  }
}

TEST(RunEm, NeverShipsAnAdapterThatValidatesWorseThanNone) {
  // A deliberately broken M-step (learning rate 0.5): whatever it trains
  // validates below the raw features, and the build falls back.
  const Session& session = SmallWorld().sessions[0];
  EmOptions options = SmallOptions();
  options.iterations = 1;
  options.initial_training.learning_rate = 0.5;
  auto result = RunEm({session}, options, SmallAdapter());
  ASSERT_TRUE(result.ok()) << result.status();
  const auto& rows = result->summary.iterations;
  bool any_worse = false;
  for (size_t r = 1; r < rows.size(); ++r) any_worse |= rows[r].validation_mrr < rows[0].validation_mrr;
  ASSERT_TRUE(any_worse) << "the broken training did not hurt; the test proves nothing";
  for (size_t r = 1; r < rows.size(); ++r) {
    if (result->summary.fell_back_to_identity) {
      EXPECT_LE(rows[r].validation_mrr, rows[0].validation_mrr);
    }
  }
  if (result->summary.fell_back_to_identity) {
    EXPECT_TRUE(result->adapter.is_identity());
    EXPECT_EQ(result->summary.best_iteration, kIdentityIteration);
  } else {
    EXPECT_GT(rows[result->summary.best_iteration + 1].validation_mrr, rows[0].validation_mrr);
  }
}

TEST(RunEm, SeveralTraversalsFeedRobustnessAndValidation) {
  const sim::World& world = SmallWorld();
  EmOptions options = SmallOptions();
  options.iterations = 1;
  options.e_step.robustness_weight = 0.5;
  auto result = RunEm({world.sessions[0], world.sessions[1]}, options, SmallAdapter());
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_GT(result->summary.num_validation_frames,
            (world.sessions[0].num_frames() + world.sessions[1].num_frames()) / 11);
}

TEST(RunEm, CancelReturnsTheBestSoFar) {
  std::atomic<bool> cancel{true};
  auto result = RunEm({SmallWorld().sessions[0]}, SmallOptions(), SmallAdapter(), {}, &cancel);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->summary.termination, EmTermination::kCancelled);
  ASSERT_EQ(result->summary.iterations.size(), 1u);  // the identity only
  EXPECT_TRUE(result->summary.fell_back_to_identity);
}

TEST(RunEm, InvalidInput) {
  EmOptions bad = SmallOptions();
  bad.validation_stride = 1;
  EXPECT_EQ(RunEm({SmallWorld().sessions[0]}, bad, SmallAdapter()).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(RunEm({}, SmallOptions(), SmallAdapter()).status().code(),
            absl::StatusCode::kInvalidArgument);
  learn::AdapterConfig wide;
  wide.descriptor_dim = 64;
  wide.hidden_dim = 16;
  EXPECT_EQ(RunEm({SmallWorld().sessions[0]}, SmallOptions(), learn::Adapter::Initialize(wide, 1))
                .status()
                .code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(SelectAnchorsForMap, KeepsTheUniformBudget) {
  const Session& session = SmallWorld().sessions[2];
  const std::vector<double> s = map::ArcLengths(session.poses);
  EmOptions options;
  auto anchors = SelectAnchorsForMap(session.descriptors, s, options);
  ASSERT_TRUE(anchors.ok()) << anchors.status();
  EXPECT_EQ(anchors->size(), map::SelectUniformAnchors(s, 100.0)->size());
  options.anchor_budget = 30;
  EXPECT_EQ(SelectAnchorsForMap(session.descriptors, s, options)->size(), 30u);
}

}  // namespace
}  // namespace flatvpr::em
