#include "core/query/flann_index.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <limits>
#include <random>
#include <set>
#include <vector>

#include "core/query/exact_index.h"

namespace flatvpr::query {
namespace {

using ::testing::HasSubstr;

DescriptorMatrix RandomWalk(int rows, int cols, float step, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal(0.f, 1.f);
  DescriptorMatrix m(rows, cols);
  Eigen::RowVectorXf x(cols);
  for (int j = 0; j < cols; ++j) x[j] = normal(rng);
  x.normalize();
  for (int i = 0; i < rows; ++i) {
    for (int j = 0; j < cols; ++j) x[j] += step * normal(rng);
    x.normalize();
    m.row(i) = x;
  }
  return m;
}

double RecallAtK(const std::vector<std::vector<Neighbor>>& approx,
                 const std::vector<std::vector<Neighbor>>& exact) {
  int hits = 0;
  int total = 0;
  for (size_t m = 0; m < exact.size(); ++m) {
    std::set<int> truth;
    for (const Neighbor& n : exact[m]) truth.insert(n.id);
    for (const Neighbor& n : approx[m]) hits += truth.count(n.id);
    total += static_cast<int>(exact[m].size());
  }
  return static_cast<double>(hits) / total;
}

struct Fixture {
  DescriptorMatrix db = RandomWalk(2000, 32, 0.05f, 1);
  DescriptorMatrix queries = RandomWalk(40, 32, 0.05f, 1).array() + 0.01f;
  std::vector<std::vector<Neighbor>> truth = *(*ExactIndex::Build(db)).SearchBatch(queries, 10);
};

TEST(FlannIndex, KdTreeWithUnlimitedChecksIsExact) {
  Fixture f;
  FlannIndexOptions options;
  options.trees = 1;  // FLANN's exact search walks one tree (and says so otherwise)
  auto index = FlannIndex::Build(f.db, options);
  ASSERT_TRUE(index.ok()) << index.status();
  auto result = index->SearchBatch(f.queries, 10, /*checks=*/-1);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_DOUBLE_EQ(RecallAtK(*result, f.truth), 1.0);
  for (size_t m = 0; m < result->size(); ++m) {
    EXPECT_TRUE(std::is_sorted((*result)[m].begin(), (*result)[m].end()));
    for (const Neighbor& n : (*result)[m]) {
      EXPECT_NEAR(n.distance_sq, (f.db.row(n.id) - f.queries.row(m)).squaredNorm(), 1e-5f);
    }
  }
}

TEST(FlannIndex, KMeansTreeFindsMostNeighbours) {
  Fixture f;
  FlannIndexOptions options;
  options.algorithm = FlannIndexOptions::Algorithm::kKMeansTree;
  options.branching = 16;
  auto index = FlannIndex::Build(f.db, options);
  ASSERT_TRUE(index.ok()) << index.status();
  auto unlimited = index->SearchBatch(f.queries, 10, -1);
  ASSERT_TRUE(unlimited.ok());
  EXPECT_DOUBLE_EQ(RecallAtK(*unlimited, f.truth), 1.0);
  // A budget of 512 leaf checks over 2000 points: a sanity bound, not a tuned one.
  auto budget = index->SearchBatch(f.queries, 10, 512);
  ASSERT_TRUE(budget.ok());
  EXPECT_GE(RecallAtK(*budget, f.truth), 0.5);
}

TEST(FlannIndex, SearchEqualsSearchBatchRowAndClampsK) {
  Fixture f;
  FlannIndexOptions options;
  options.trees = 1;
  auto index = FlannIndex::Build(f.db.topRows(30), options);
  ASSERT_TRUE(index.ok());
  auto single = index->Search(f.queries.row(0).data(), 100, -1);
  ASSERT_TRUE(single.ok());
  EXPECT_EQ(single->size(), 30u);
  auto exact = ExactIndex::Build(f.db.topRows(30));
  std::vector<int> ids;
  std::vector<int> exact_ids;
  for (const Neighbor& n : *single) ids.push_back(n.id);
  auto exact_result = exact->Search(f.queries.row(0).data(), 100);
  ASSERT_TRUE(exact_result.ok());
  for (const Neighbor& n : *exact_result) exact_ids.push_back(n.id);
  EXPECT_EQ(ids, exact_ids);
}

TEST(FlannIndex, RejectsBadInput) {
  Fixture f;
  auto index = FlannIndex::Build(f.db.topRows(100));
  ASSERT_TRUE(index.ok());
  const std::vector<float> short_query(31, 0.f);
  auto wrong_dim = index->Search(absl::MakeConstSpan(short_query), 3);
  EXPECT_EQ(wrong_dim.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(wrong_dim.status().message(), HasSubstr("dimension"));
  EXPECT_EQ(index->Search(f.db.row(0).data(), -2).status().code(),
            absl::StatusCode::kInvalidArgument);
  std::vector<float> nan_query(32, 0.f);
  nan_query[0] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(index->Search(absl::MakeConstSpan(nan_query), 1).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(index->Search(f.db.row(0).data(), 1, /*checks=*/-5).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(FlannIndex::Build(DescriptorMatrix(0, 4)).status().code(),
            absl::StatusCode::kInvalidArgument);
  FlannIndexOptions options;
  options.trees = 0;
  EXPECT_EQ(FlannIndex::Build(f.db, options).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::query
