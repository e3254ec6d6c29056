#include "tools/bench/frontier.h"

#include <cmath>
#include <sstream>

#include <gtest/gtest.h>

#include "core/sim/world.h"

namespace flatvpr::tools {
namespace {

TEST(Frontier, ChargesPqCodesTimesFramesAndEvaluatesEveryRowOnEveryPair) {
  sim::WorldOptions world_options;
  world_options.route_length_m = 600.0;
  world_options.num_sessions = 3;
  world_options.num_sessions_with_gap = 0;
  world_options.descriptor_dim = 32;
  auto world = sim::GenerateWorld(world_options);
  ASSERT_TRUE(world.ok()) << world.status();
  const std::vector<Session> seasons(world->sessions.begin() + 1, world->sessions.end());

  FrontierOptions options;
  options.table.adapter.hidden_dim = 32;
  options.table.trainer.epochs = 2;
  options.pq_bytes = {4, 8};
  options.anchor_spacings_m = {100};
  options.coarse_spacings_m = {0, 100};
  options.knot_spacings_m = {4};
  options.knot_bytes = {8};
  options.table.sequences.lengths = {1, 5};
  auto frontier = RunFrontier(world->sessions.front(), seasons, options);
  ASSERT_TRUE(frontier.ok()) << frontier.status();

  double mean_frames = 0.0;
  for (const Session& s : seasons) mean_frames += s.num_frames();
  mean_frames /= static_cast<double>(seasons.size());
  EXPECT_EQ(frontier->num_pairs, 2);
  EXPECT_DOUBLE_EQ(frontier->dense_bytes_per_map, mean_frames * 4 * 32);

  int pq_rows = 0, coded_rows = 0, flatvpr_rows = 0;
  for (const FrontierRow& row : frontier->rows) {
    SCOPED_TRACE(row.label);
    EXPECT_GT(row.metrics.num_queries, 0);
    EXPECT_GE(row.metrics.mrr, 0.0);
    EXPECT_LE(row.metrics.mrr, 1.0);
    EXPECT_NEAR(row.fraction_of_dense, row.bytes_per_map / frontier->dense_bytes_per_map, 1e-12);
    // One MRR per pair, whose mean is the row's.
    ASSERT_EQ(row.pair_mrr.size(), 2u);
    EXPECT_NEAR(0.5 * (row.pair_mrr[0] + row.pair_mrr[1]), row.metrics.mrr, 1e-12);
    if (row.family == "dense PQ" || row.family == "dense OPQ") {
      ++pq_rows;
      const int code_bytes = row.label.back() == '4' ? 4 : 8;
      double expected = 0.0;
      for (const Session& s : seasons) expected += DensePqBytes(s.num_frames(), code_bytes);
      EXPECT_DOUBLE_EQ(row.bytes_per_map, expected / static_cast<double>(seasons.size()));
      EXPECT_DOUBLE_EQ(row.bytes_per_map, mean_frames * code_bytes);
    } else if (row.family == "dense raw") {
      EXPECT_DOUBLE_EQ(row.fraction_of_dense, 1.0);
      ASSERT_EQ(row.sequence_mrr.size(), 2u);  // L = 1 and 5
      EXPECT_GT(row.sequence_mrr.at(5), 0.0);
    } else if (row.family == "FlatVPR coded") {
      ++coded_rows;
      EXPECT_LT(row.bytes_per_map, frontier->dense_bytes_per_map);
    } else if (row.family == "FlatVPR") {
      ++flatvpr_rows;
    }
  }
  EXPECT_EQ(pq_rows, 4);      // PQ4, PQ8, OPQ4, OPQ8
  EXPECT_EQ(coded_rows, 4);   // {no coarse, coarse 100 m} × {identity, trained}
  EXPECT_EQ(flatvpr_rows, 8);  // sampled/fitted × fp32/fp16 × identity/trained

  std::ostringstream printed;
  PrintFrontier(*frontier, printed);
  EXPECT_NE(printed.str().find("PQ8"), std::string::npos);
  const nlohmann::json j = FrontierToJson(*frontier);
  EXPECT_EQ(j["rows"].size(), frontier->rows.size());
  EXPECT_EQ(j["rows"][0]["pair_mrr"].size(), 2u);
  EXPECT_NE(FrontierSvg(*frontier).find("<svg"), std::string::npos);
}

TEST(Frontier, PairedDeltasAreMeansOfDifferencesWithTheirStandardError) {
  FrontierRow a, b;
  a.pair_mrr = {0.9, 0.8, 0.7, 0.6};
  b.pair_mrr = {0.8, 0.8, 0.75, 0.5};
  const PairedDelta d = ComparePairs(a, b);  // differences 0.1, 0, −0.05, 0.1
  EXPECT_EQ(d.pairs, 4);
  EXPECT_EQ(d.wins, 2);
  EXPECT_EQ(d.ties, 1);
  EXPECT_NEAR(d.mean, 0.0375, 1e-12);
  // Sample variance of the differences: Σ(d − 0.0375)² / 3 = 0.016875 / 3.
  EXPECT_NEAR(d.standard_error, std::sqrt(0.016875 / 3.0 / 4.0), 1e-12);
  b.pair_mrr.pop_back();  // rows of different runs do not compare
  EXPECT_EQ(ComparePairs(a, b).pairs, 0);
}

}  // namespace
}  // namespace flatvpr::tools
