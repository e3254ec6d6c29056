#include "core/query/place_search.h"

#include <algorithm>
#include <cmath>
#include <random>

#include <gtest/gtest.h>

#include "core/map/route.h"
#include "core/map/sparse_map.h"

namespace flatvpr::query {
namespace {

// A straight 400 m route along x with anchors every 100 m and random
// anchor descriptors: every quantity below is known in closed form.
map::SparseMap StraightMap(int dim, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> normal;
  std::vector<map::Anchor> anchors;
  DescriptorMatrix descriptors(5, dim);
  for (int i = 0; i < 5; ++i) {
    anchors.push_back({i * 100, Pose2{100.0 * i, 0.0, 0.0}, 100.0 * i});
    for (int d = 0; d < dim; ++d) descriptors(i, d) = normal(rng);
  }
  auto route = map::Route::Create({Pose2{0, 0, 0}, Pose2{400, 0, 0}});
  return *map::SparseMap::Create(anchors, descriptors, *route);
}

TEST(PlaceSearch, DenseModeFindsTheReconstructedPlace) {
  const map::SparseMap m = StraightMap(8, 1);
  PlaceSearchOptions options;
  options.step_m = 1.0;
  auto searcher = PlaceSearcher::Create(m, options);
  ASSERT_TRUE(searcher.ok()) << searcher.status();
  EXPECT_EQ(searcher->num_entries(), 401);
  EXPECT_FALSE(searcher->uses_ann());
  const Descriptor q = m.InterpolateAt(237.0);
  auto places = searcher->Search(absl::MakeConstSpan(q.data(), q.size()), 3);
  ASSERT_TRUE(places.ok());
  ASSERT_EQ(places->size(), 3u);
  EXPECT_DOUBLE_EQ((*places)[0].arc_length_m, 237.0);
  EXPECT_NEAR((*places)[0].pose.x_m, 237.0, 1e-9);
  EXPECT_EQ((*places)[0].segment, 2);
  EXPECT_NEAR((*places)[0].t, 0.37, 1e-9);
  EXPECT_NEAR((*places)[0].distance_sq, 0.0f, 1e-5);
  EXPECT_LE((*places)[0].distance_sq, (*places)[1].distance_sq);
}

TEST(PlaceSearch, DenseModeAtExplicitArcLengths) {
  const map::SparseMap m = StraightMap(8, 2);
  auto searcher = PlaceSearcher::Create(m, {}, std::vector<double>{10.0, 150.0, 390.0});
  ASSERT_TRUE(searcher.ok());
  EXPECT_EQ(searcher->num_entries(), 3);
  const Descriptor q = m.InterpolateAt(150.0);
  auto places = searcher->Search(absl::MakeConstSpan(q.data(), q.size()), 10);
  ASSERT_TRUE(places.ok());
  ASSERT_EQ(places->size(), 3u);  // k clamped to the entries
  EXPECT_DOUBLE_EQ((*places)[0].arc_length_m, 150.0);
}

TEST(PlaceSearch, ArcLengthsOutsideTheMapAreRejected) {
  const map::SparseMap m = StraightMap(8, 3);
  auto searcher = PlaceSearcher::Create(m, {}, std::vector<double>{10.0, 450.0});
  EXPECT_EQ(searcher.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(searcher.status().message().find("450"), std::string::npos);
}

TEST(PlaceSearch, SegmentModeGivesTheClosedFormPoint) {
  const map::SparseMap m = StraightMap(16, 4);
  PlaceSearchOptions options;
  options.mode = SearchMode::kSegment;
  auto searcher = PlaceSearcher::Create(m, options);
  ASSERT_TRUE(searcher.ok());
  EXPECT_EQ(searcher->num_entries(), 4);
  // A point off the map's curve: the interpolation at s = 325 m plus noise.
  Descriptor q = m.InterpolateAt(325.0);
  q[0] += 0.01f;
  auto places = searcher->Search(absl::MakeConstSpan(q.data(), q.size()), 4);
  ASSERT_TRUE(places.ok());
  ASSERT_EQ(places->size(), 4u);
  const Place& best = (*places)[0];
  const map::SegmentPoint expected = m.NearestOnSegment(3, q.data());
  EXPECT_EQ(best.segment, 3);
  EXPECT_NEAR(best.t, expected.t, 1e-5);
  EXPECT_NEAR(best.arc_length_m, expected.arc_length_m, 1e-3);
  EXPECT_NEAR(best.pose.x_m, expected.arc_length_m, 1e-3);
  EXPECT_NEAR(best.distance_sq, expected.squared_distance, 1e-4);
  // Every other segment's distance matches its closed form too.
  for (const Place& p : *places) {
    EXPECT_NEAR(p.distance_sq, m.NearestOnSegment(p.segment, q.data()).squared_distance, 1e-3);
  }
}

TEST(PlaceSearch, AnchorModeReturnsAnchorsOnly) {
  const map::SparseMap m = StraightMap(8, 5);
  PlaceSearchOptions options;
  options.mode = SearchMode::kAnchors;
  auto searcher = PlaceSearcher::Create(m, options);
  ASSERT_TRUE(searcher.ok());
  const Descriptor q = m.InterpolateAt(210.0);  // closest anchor: 200 m
  auto places = searcher->Search(absl::MakeConstSpan(q.data(), q.size()), 1);
  ASSERT_TRUE(places.ok());
  EXPECT_DOUBLE_EQ((*places)[0].arc_length_m, 200.0);
}

TEST(PlaceSearch, HnswAboveTheThresholdAgreesWithExactOnEasyQueries) {
  const map::SparseMap m = StraightMap(8, 6);
  PlaceSearchOptions options;
  options.ann_min_size = 100;
  auto searcher = PlaceSearcher::Create(m, options);
  ASSERT_TRUE(searcher.ok());
  EXPECT_TRUE(searcher->uses_ann());
  const Descriptor q = m.InterpolateAt(51.0);
  auto places = searcher->Search(absl::MakeConstSpan(q.data(), q.size()), 1);
  ASSERT_TRUE(places.ok());
  EXPECT_DOUBLE_EQ((*places)[0].arc_length_m, 51.0);
}

TEST(PlaceSearch, BatchEqualsSingleQueries) {
  const map::SparseMap m = StraightMap(8, 7);
  for (SearchMode mode : {SearchMode::kDense, SearchMode::kSegment, SearchMode::kAnchors}) {
    PlaceSearchOptions options;
    options.mode = mode;
    auto searcher = PlaceSearcher::Create(m, options);
    ASSERT_TRUE(searcher.ok());
    DescriptorMatrix queries(3, 8);
    queries.row(0) = m.InterpolateAt(12.0).transpose();
    queries.row(1) = m.InterpolateAt(299.0).transpose();
    queries.row(2) = m.InterpolateAt(388.5).transpose();
    auto batch = searcher->SearchBatch(queries, 2);
    ASSERT_TRUE(batch.ok());
    for (int i = 0; i < 3; ++i) {
      const Descriptor q = queries.row(i).transpose();
      auto single = searcher->Search(absl::MakeConstSpan(q.data(), q.size()), 2);
      ASSERT_TRUE(single.ok());
      ASSERT_EQ(single->size(), (*batch)[i].size());
      for (size_t r = 0; r < single->size(); ++r) {
        EXPECT_NEAR((*single)[r].arc_length_m, (*batch)[i][r].arc_length_m, 1e-6);
      }
    }
  }
}

double Cosine(const Descriptor& a, const Descriptor& b) {
  return a.cast<double>().dot(b.cast<double>()) / (a.cast<double>().norm() * b.cast<double>().norm());
}

DescriptorMatrix RandomQueries(int rows, int dim, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> normal;
  DescriptorMatrix queries(rows, dim);
  for (int i = 0; i < rows; ++i) {
    for (int d = 0; d < dim; ++d) queries(i, d) = normal(rng);
  }
  return queries;
}

TEST(PlaceSearch, CosineRankingEqualsABruteForceCosineRanking) {
  const map::SparseMap m = StraightMap(16, 21);
  PlaceSearchOptions options;
  options.metric = map::Metric::kCosine;
  auto searcher = PlaceSearcher::Create(m, options);
  ASSERT_TRUE(searcher.ok()) << searcher.status();
  const DescriptorMatrix queries = RandomQueries(20, 16, 22);
  auto batch = searcher->SearchBatch(queries, 5);
  ASSERT_TRUE(batch.ok());
  for (Eigen::Index i = 0; i < queries.rows(); ++i) {
    const Descriptor q = queries.row(i).transpose();
    std::vector<std::pair<double, int>> brute;  // (−cos, metre)
    for (int s = 0; s <= 400; ++s) brute.push_back({-Cosine(q, m.InterpolateAt(s)), s});
    std::sort(brute.begin(), brute.end());
    ASSERT_EQ((*batch)[i].size(), 5u);
    for (int r = 0; r < 5; ++r) {
      EXPECT_DOUBLE_EQ((*batch)[i][r].arc_length_m, brute[r].second) << "query " << i << " rank " << r;
      EXPECT_NEAR((*batch)[i][r].distance_sq, 2.0 + 2.0 * brute[r].first, 1e-4);
    }
    // A query's length does not change a cosine ranking.
    const Descriptor scaled = 3.5f * q;
    auto single = searcher->Search(absl::MakeConstSpan(scaled.data(), scaled.size()), 5);
    ASSERT_TRUE(single.ok());
    for (int r = 0; r < 5; ++r) EXPECT_DOUBLE_EQ((*single)[r].arc_length_m, brute[r].second);
  }
}

TEST(PlaceSearch, CosineAnchorModeRanksAnchorsByCosine) {
  const map::SparseMap m = StraightMap(16, 23);
  PlaceSearchOptions options;
  options.mode = SearchMode::kAnchors;
  options.metric = map::Metric::kCosine;
  auto searcher = PlaceSearcher::Create(m, options);
  ASSERT_TRUE(searcher.ok());
  const DescriptorMatrix queries = RandomQueries(20, 16, 24);
  for (Eigen::Index i = 0; i < queries.rows(); ++i) {
    const Descriptor q = queries.row(i).transpose();
    std::vector<std::pair<double, int>> brute;
    for (int a = 0; a < 5; ++a) {
      brute.push_back({-Cosine(q, m.anchor_descriptors().row(a).transpose()), 100 * a});
    }
    std::sort(brute.begin(), brute.end());
    auto places = searcher->Search(absl::MakeConstSpan(q.data(), q.size()), 5);
    ASSERT_TRUE(places.ok());
    for (int r = 0; r < 5; ++r) EXPECT_DOUBLE_EQ((*places)[r].arc_length_m, brute[r].second);
  }
}

TEST(PlaceSearch, SegmentCosineMaximiserMatchesADenseScanOfT) {
  const map::SparseMap m = StraightMap(16, 25);
  PlaceSearchOptions options;
  options.mode = SearchMode::kSegment;
  options.metric = map::Metric::kCosine;
  auto searcher = PlaceSearcher::Create(m, options);
  ASSERT_TRUE(searcher.ok());
  DescriptorMatrix queries = RandomQueries(40, 16, 26);
  // Half the queries near the curve, where the maximiser is interior.
  for (int i = 0; i < 20; ++i) {
    queries.row(i) = m.InterpolateAt(7.0 + 19.7 * i).transpose() + 0.05f * queries.row(i);
  }
  auto batch = searcher->SearchBatch(queries, 4);
  ASSERT_TRUE(batch.ok());
  int interior = 0;
  for (Eigen::Index i = 0; i < queries.rows(); ++i) {
    const Descriptor q = queries.row(i).transpose();
    ASSERT_EQ((*batch)[i].size(), 4u);
    for (const Place& place : (*batch)[i]) {
      const Descriptor za = m.anchor_descriptors().row(place.segment).transpose();
      const Descriptor zb = m.anchor_descriptors().row(place.segment + 1).transpose();
      double best = -2.0, best_t = 0.0;
      for (int step = 0; step <= 100000; ++step) {
        const double t = step / 100000.0;
        const Descriptor z = (za.cast<double>() + t * (zb - za).cast<double>()).cast<float>();
        if (const double c = Cosine(q, z); c > best) best = c, best_t = t;
      }
      EXPECT_NEAR(place.distance_sq, 2.0 - 2.0 * best, 1e-5) << "query " << i;
      EXPECT_NEAR(place.t, best_t, 2e-3) << "query " << i << " segment " << place.segment;
      if (best_t > 0.0 && best_t < 1.0) ++interior;
    }
  }
  EXPECT_GT(interior, 20);  // the interior maximiser was exercised, not only the ends
}

TEST(PlaceSearch, SequenceSearchEndsWhereTheSequenceEnds) {
  const map::SparseMap m = StraightMap(16, 27);
  for (const map::Metric metric : {map::Metric::kL2, map::Metric::kCosine}) {
    PlaceSearchOptions options;
    options.metric = metric;
    auto searcher = PlaceSearcher::Create(m, options);
    ASSERT_TRUE(searcher.ok());
    // Ten frames 10 m apart along the route, the last at 283 m, with noise.
    DescriptorMatrix queries = RandomQueries(10, 16, 28) * 0.2f;
    for (int j = 0; j < 10; ++j) queries.row(j) += m.InterpolateAt(193.0 + 10.0 * j).transpose();
    const std::vector<double> steps(9, 10.0);
    auto places = searcher->SearchSequence(queries, steps, 5);
    ASSERT_TRUE(places.ok()) << places.status();
    ASSERT_EQ(places->size(), 5u);
    // (Within one step: the path may slide by the window's slack, 4 m a step.)
    EXPECT_NEAR((*places)[0].arc_length_m, 283.0, 10.0);
    // Driven backwards: the same frames in reverse order end at 193 m.
    const DescriptorMatrix reversed = queries.colwise().reverse();
    auto back = searcher->SearchSequence(reversed, steps, 1);
    ASSERT_TRUE(back.ok());
    EXPECT_NEAR((*back)[0].arc_length_m, 193.0, 10.0);
    // One frame is the single-frame search.
    const DescriptorMatrix one = queries.bottomRows(1);
    auto single = searcher->SearchSequence(one, {}, 3);
    auto batch = searcher->SearchBatch(one, 3);
    ASSERT_TRUE(single.ok() && batch.ok());
    for (int r = 0; r < 3; ++r) {
      EXPECT_DOUBLE_EQ((*single)[r].arc_length_m, (*batch)[0][r].arc_length_m);
    }
    EXPECT_EQ(searcher->SearchSequence(queries, {10.0}, 1).status().code(),
              absl::StatusCode::kInvalidArgument);
  }
  PlaceSearchOptions segment;
  segment.mode = SearchMode::kSegment;
  auto searcher = PlaceSearcher::Create(m, segment);
  ASSERT_TRUE(searcher.ok());
  EXPECT_EQ(searcher->SearchSequence(RandomQueries(2, 16, 29), {1.0}, 1).status().code(),
            absl::StatusCode::kInvalidArgument);
}

// A prior on the straight map: the disc [150, 250] m along x.
PlacePrior DiscAt(double x_m, double radius_m) {
  PlacePrior prior;
  prior.center = {x_m, 0.0};
  prior.radius_m = radius_m;
  return prior;
}

TEST(PlaceSearch, DiscPriorEqualsTheRankingRestrictedToTheDisc) {
  const map::SparseMap m = StraightMap(16, 31);
  for (const map::Metric metric : {map::Metric::kL2, map::Metric::kCosine}) {
    PlaceSearchOptions options;
    options.metric = metric;
    auto searcher = PlaceSearcher::Create(m, options);
    ASSERT_TRUE(searcher.ok()) << searcher.status();
    const DescriptorMatrix queries = RandomQueries(10, 16, 32);
    // The whole ranking, filtered to |x − 200| ≤ 50: what the prior must give.
    auto all = searcher->SearchBatch(queries, searcher->num_entries());
    auto near = searcher->SearchBatchNear(queries, 7, DiscAt(200.0, 50.0));
    ASSERT_TRUE(all.ok() && near.ok()) << near.status();
    for (Eigen::Index i = 0; i < queries.rows(); ++i) {
      std::vector<Place> expected;
      for (const Place& p : (*all)[i]) {
        if (std::abs(p.pose.x_m - 200.0) <= 50.0 && expected.size() < 7) expected.push_back(p);
      }
      ASSERT_EQ((*near)[i].size(), 7u);
      for (size_t r = 0; r < 7; ++r) {
        EXPECT_DOUBLE_EQ((*near)[i][r].arc_length_m, expected[r].arc_length_m)
            << "query " << i << " rank " << r;
        EXPECT_NEAR((*near)[i][r].distance_sq, expected[r].distance_sq, 1e-4);
        EXPECT_EQ((*near)[i][r].score, 0.0);
      }
    }
  }
}

TEST(PlaceSearch, GaussianPriorRanksByTheLogPosterior) {
  const map::SparseMap m = StraightMap(16, 33);
  auto searcher = PlaceSearcher::Create(m, {});
  ASSERT_TRUE(searcher.ok()) << searcher.status();
  PlacePrior prior;
  prior.center = {120.0, 3.0};
  prior.covariance = Eigen::Matrix2d{{400.0, 0.0}, {0.0, 25.0}};  // σ_x 20 m, σ_y 5 m
  prior.gate_sigma = 2.5;
  const double sigma_sq = 0.5;
  prior.descriptor_log_likelihood = [&](double e) { return -e / (2.0 * sigma_sq); };
  const DescriptorMatrix queries = RandomQueries(5, 16, 34);
  auto near = searcher->SearchBatchNear(queries, 400, prior);
  ASSERT_TRUE(near.ok()) << near.status();
  for (Eigen::Index i = 0; i < queries.rows(); ++i) {
    // Brute force over the metres of the route: inside the gate when
    // m² = (x − 120)²/400 + 9/25 ≤ 6.25.
    std::vector<std::pair<double, int>> brute;  // (−score, metre)
    for (int s = 0; s <= 400; ++s) {
      const double m_sq = (s - 120.0) * (s - 120.0) / 400.0 + 9.0 / 25.0;
      if (m_sq > 6.25) continue;
      const double e = (queries.row(i).transpose() - m.InterpolateAt(s)).squaredNorm();
      brute.push_back({e / (2.0 * sigma_sq) + 0.5 * m_sq, s});
    }
    std::sort(brute.begin(), brute.end());
    ASSERT_EQ((*near)[i].size(), brute.size()) << "the gate holds x in [120 ± 48.6] m";
    for (size_t r = 0; r < brute.size(); ++r) {
      EXPECT_DOUBLE_EQ((*near)[i][r].arc_length_m, brute[r].second) << "query " << i;
      EXPECT_NEAR((*near)[i][r].score, -brute[r].first, 1e-4);
    }
  }
}

TEST(PlaceSearch, APriorTurnsAWrongFirstPlaceIntoTheRightOne) {
  // A query taken at 330 m that resembles 80 m more: without a prior the
  // map answers far from 330 m; a GPS-like disc around 320 m gives 330 m.
  const map::SparseMap m = StraightMap(16, 35);
  auto searcher = PlaceSearcher::Create(m, {});
  ASSERT_TRUE(searcher.ok());
  const DescriptorMatrix q =
      (0.45f * m.InterpolateAt(330.0) + 0.55f * m.InterpolateAt(80.0)).transpose();
  auto plain = searcher->SearchBatch(q, 1);
  auto near = searcher->SearchBatchNear(q, 1, DiscAt(320.0, 30.0));
  ASSERT_TRUE(plain.ok() && near.ok());
  EXPECT_GT(std::abs((*plain)[0][0].arc_length_m - 330.0), 100.0);
  EXPECT_NEAR((*near)[0][0].arc_length_m, 330.0, 5.0);
}

TEST(PlaceSearch, PriorsInSegmentAndAnchorModes) {
  const map::SparseMap m = StraightMap(16, 36);
  const DescriptorMatrix queries = RandomQueries(6, 16, 37);
  for (const SearchMode mode : {SearchMode::kSegment, SearchMode::kAnchors}) {
    PlaceSearchOptions options;
    options.mode = mode;
    auto searcher = PlaceSearcher::Create(m, options);
    ASSERT_TRUE(searcher.ok());
    auto all = searcher->SearchBatch(queries, searcher->num_entries());
    auto near = searcher->SearchBatchNear(queries, 10, DiscAt(150.0, 120.0));
    ASSERT_TRUE(all.ok() && near.ok()) << near.status();
    for (Eigen::Index i = 0; i < queries.rows(); ++i) {
      std::vector<Place> expected;
      for (const Place& p : (*all)[i]) {
        if (std::abs(p.pose.x_m - 150.0) <= 120.0) expected.push_back(p);
      }
      ASSERT_EQ((*near)[i].size(), expected.size());
      for (size_t r = 0; r < expected.size(); ++r) {
        EXPECT_DOUBLE_EQ((*near)[i][r].arc_length_m, expected[r].arc_length_m);
      }
    }
  }
}

TEST(PlaceSearch, AnEmptyRegionGivesNoPlacesAndBadPriorsAreInvalid) {
  const map::SparseMap m = StraightMap(8, 38);
  auto searcher = PlaceSearcher::Create(m, {});
  ASSERT_TRUE(searcher.ok());
  const DescriptorMatrix q = RandomQueries(2, 8, 39);
  auto far = searcher->SearchBatchNear(q, 5, [] {
    PlacePrior p = DiscAt(200.0, 10.0);
    p.center.y() = 500.0;  // 500 m off the route
    return p;
  }());
  ASSERT_TRUE(far.ok());
  EXPECT_TRUE((*far)[0].empty() && (*far)[1].empty());

  const auto invalid = [&](PlacePrior prior, const std::string& names) {
    auto result = searcher->SearchBatchNear(q, 5, prior);
    EXPECT_EQ(result.status().code(), absl::StatusCode::kInvalidArgument) << names;
    EXPECT_NE(std::string(result.status().message()).find(names), std::string::npos)
        << result.status();
  };
  invalid(PlacePrior{}, "exactly one");
  invalid(DiscAt(200.0, -3.0), "radius_m");
  invalid(DiscAt(std::nan(""), 10.0), "center");
  PlacePrior both = DiscAt(200.0, 10.0);
  both.covariance = Eigen::Matrix2d::Identity();
  invalid(both, "exactly one");
  PlacePrior gaussian;
  gaussian.covariance = Eigen::Matrix2d{{1.0, 2.0}, {2.0, 1.0}};  // indefinite
  gaussian.descriptor_log_likelihood = [](double e) { return -e; };
  invalid(gaussian, "positive definite");
  gaussian.covariance = Eigen::Matrix2d::Identity();
  gaussian.gate_sigma = 0.0;
  invalid(gaussian, "gate_sigma");
  gaussian.gate_sigma = 3.0;
  gaussian.descriptor_log_likelihood = nullptr;
  invalid(gaussian, "log-likelihood");
}

TEST(PlaceSearch, BadQueriesAreInvalidArgument) {
  const map::SparseMap m = StraightMap(8, 8);
  auto searcher = PlaceSearcher::Create(m, {});
  ASSERT_TRUE(searcher.ok());
  std::vector<float> short_query(7, 0.0f);
  EXPECT_EQ(searcher->Search(short_query, 1).status().code(), absl::StatusCode::kInvalidArgument);
  std::vector<float> nan_query(8, 0.0f);
  nan_query[3] = std::nanf("");
  EXPECT_EQ(searcher->Search(nan_query, 1).status().code(), absl::StatusCode::kInvalidArgument);
  std::vector<float> ok_query(8, 0.0f);
  EXPECT_EQ(searcher->Search(ok_query, 0).status().code(), absl::StatusCode::kInvalidArgument);
  PlaceSearchOptions bad;
  bad.step_m = 0.0;
  EXPECT_EQ(PlaceSearcher::Create(m, bad).status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(PlaceSearch, EvaluateSearcherScoresAgainstTruth) {
  const map::SparseMap m = StraightMap(8, 9);
  auto searcher = PlaceSearcher::Create(m, {});
  ASSERT_TRUE(searcher.ok());
  DescriptorMatrix queries(2, 8);
  queries.row(0) = m.InterpolateAt(100.0).transpose();
  queries.row(1) = m.InterpolateAt(300.0).transpose();
  // The first query's truth is where it was taken; the second's is 100 m off.
  const std::vector<Eigen::Vector2d> truth = {{100.0, 0.0}, {200.0, 0.0}};
  EvaluationOptions eval;
  eval.tau_m = 25.0;
  eval.k_max = 1;
  auto metrics = EvaluateSearcher(*searcher, queries, truth, eval);
  ASSERT_TRUE(metrics.ok());
  EXPECT_EQ(metrics->num_queries, 2);
  EXPECT_DOUBLE_EQ(metrics->recall_at_1, 0.5);
  EXPECT_DOUBLE_EQ(metrics->mrr, 0.5);
}

TEST(PlaceSearch, EvaluateSearcherInBlocksAndStoppable) {
  const map::SparseMap m = StraightMap(8, 10);
  auto searcher = PlaceSearcher::Create(m, {});
  ASSERT_TRUE(searcher.ok());
  // 2.5 blocks of queries, each taken at its own (known) place.
  const int num_queries = 2 * kEvaluationBlockRows + kEvaluationBlockRows / 2;
  DescriptorMatrix queries(num_queries, 8);
  std::vector<Eigen::Vector2d> truth;
  for (int i = 0; i < num_queries; ++i) {
    const double s = 400.0 * i / (num_queries - 1);
    queries.row(i) = m.InterpolateAt(s).transpose();
    truth.emplace_back(s, 0.0);
  }
  EvaluationOptions eval;
  eval.k_max = 5;
  int asked = 0;
  auto all = EvaluateSearcher(*searcher, queries, truth, eval, [&] { return ++asked > 99; });
  ASSERT_TRUE(all.ok()) << all.status();
  EXPECT_EQ(asked, 3);  // once per block
  EXPECT_EQ(all->num_queries, num_queries);
  EXPECT_DOUBLE_EQ(all->recall_at_1, 1.0);

  asked = 0;
  auto stopped = EvaluateSearcher(*searcher, queries, truth, eval, [&] { return ++asked > 1; });
  EXPECT_EQ(stopped.status().code(), absl::StatusCode::kCancelled);
  EXPECT_EQ(asked, 2);
  EXPECT_NE(stopped.status().message().find("after 1024 of 2560"), std::string::npos)
      << stopped.status();
}

}  // namespace
}  // namespace flatvpr::query
