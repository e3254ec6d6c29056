#include "tools/bench/season_table.h"

#include <sstream>

#include <gtest/gtest.h>

#include "absl/strings/str_cat.h"
#include "core/sim/world.h"

namespace flatvpr::tools {
namespace {

TEST(SeasonTable, EveryOrderedPairIsEvaluatedWithEveryMethod) {
  sim::WorldOptions world_options;
  world_options.route_length_m = 1000.0;
  world_options.num_sessions = 4;
  world_options.num_sessions_with_gap = 1;
  world_options.descriptor_dim = 32;
  auto world = sim::GenerateWorld(world_options);
  ASSERT_TRUE(world.ok()) << world.status();
  const std::vector<Session> seasons(world->sessions.begin() + 1, world->sessions.end());

  SeasonTableOptions options;
  options.adapter.hidden_dim = 32;
  options.trainer.epochs = 3;
  auto table = RunSeasonTable(world->sessions.front(), seasons, options);
  ASSERT_TRUE(table.ok()) << table.status();
  EXPECT_EQ(table->training_session, world->sessions.front().name);
  ASSERT_EQ(table->pairs.size(), 6u);  // 3 seasons, ordered pairs
  for (const PairRow& row : table->pairs) {
    EXPECT_NE(row.db_session, row.query_session);
    EXPECT_NE(row.db_session, table->training_session);
    for (const auto* m : {&row.baseline, &row.flatvpr, &row.flatvpr_segment,
                          &row.nearest_anchor, &row.dense_raw}) {
      EXPECT_GT(m->num_queries, 0);
      EXPECT_GE(m->mrr, 0.0);
      EXPECT_LE(m->mrr, 1.0);
      EXPECT_LE(m->recall_at_1, m->recall_at_5);
      EXPECT_LE(m->recall_at_5, m->recall_at_10);
      EXPECT_LE(m->recall_at_10, m->recall_at_20);
    }
  }
  EXPECT_EQ(table->training.epochs_run, 3);
  ASSERT_EQ(table->storage.size(), 3u);
  for (const MapStorage& s : table->storage) {
    // 100 m anchors over ~1 km: about 11 anchors; far below the dense map.
    EXPECT_GE(s.num_anchors, 8);
    EXPECT_LE(s.num_anchors, 13);
    EXPECT_LT(s.sparse_bytes, s.dense_bytes / 20);
  }
  std::ostringstream printed;
  PrintSeasonTable(*table, printed);
  EXPECT_NE(printed.str().find("Average"), std::string::npos);
  const nlohmann::json j = SeasonTableToJson(*table);
  EXPECT_EQ(j["pairs"].size(), 6u);
  EXPECT_DOUBLE_EQ(j["overall"]["flatvpr"]["mrr"].get<double>(),
                   MeanOf(table->pairs, &PairRow::flatvpr).mrr);
}

TEST(SeasonTable, SequenceColumnsAndBothMetricsAreReported) {
  sim::WorldOptions world_options;
  world_options.route_length_m = 600.0;
  world_options.num_sessions = 3;
  world_options.num_sessions_with_gap = 0;
  world_options.descriptor_dim = 32;
  auto world = sim::GenerateWorld(world_options);
  ASSERT_TRUE(world.ok()) << world.status();
  const std::vector<Session> seasons(world->sessions.begin() + 1, world->sessions.end());
  for (const map::Metric metric : {map::Metric::kCosine, map::Metric::kL2}) {
    SeasonTableOptions options;
    options.adapter.hidden_dim = 32;
    options.trainer.epochs = 2;
    options.metric = metric;
    options.sequence_methods = true;
    options.sequences.lengths = {1, 5};
    auto table = RunSeasonTable(world->sessions.front(), seasons, options);
    ASSERT_TRUE(table.ok()) << table.status();
    EXPECT_TRUE(table->options.fitted_anchors);  // the default
    ASSERT_EQ(table->pairs.size(), 2u);
    for (const PairRow& row : table->pairs) {
      ASSERT_EQ(row.flatvpr_sequence.size(), 2u);
      ASSERT_EQ(row.dense_raw_sequence.size(), 2u);
      for (const auto* by_length : {&row.flatvpr_sequence, &row.dense_raw_sequence}) {
        for (const auto& [length, m] : *by_length) {
          EXPECT_GT(m.num_queries, 0);
          EXPECT_GE(m.mrr, 0.0);
          EXPECT_LE(m.mrr, 1.0);
        }
        // The same ends for every L.
        EXPECT_EQ(by_length->at(1).num_queries, by_length->at(5).num_queries);
      }
    }
    std::ostringstream printed;
    PrintSeasonTable(*table, printed);
    EXPECT_NE(printed.str().find(absl::StrCat("metric ", map::MetricName(metric))),
              std::string::npos);
    EXPECT_NE(printed.str().find("L=5"), std::string::npos);
    const nlohmann::json j = SeasonTableToJson(*table);
    EXPECT_EQ(j["metric"].get<std::string>(), map::MetricName(metric));
    EXPECT_DOUBLE_EQ(j["overall"]["sequence_mrr"]["flatvpr"]["L5"].get<double>(),
                     MeanSequenceMrr(table->pairs, &PairRow::flatvpr_sequence, 5));
  }
}

TEST(SeasonTable, FewerThanTwoSeasonsIsInvalid) {
  Session s;
  EXPECT_EQ(RunSeasonTable(s, {s}, {}).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::tools
