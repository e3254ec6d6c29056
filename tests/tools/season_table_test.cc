#include "tools/bench/season_table.h"

#include <sstream>

#include <gtest/gtest.h>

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

TEST(SeasonTable, FewerThanTwoSeasonsIsInvalid) {
  Session s;
  EXPECT_EQ(RunSeasonTable(s, {s}, {}).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::tools
