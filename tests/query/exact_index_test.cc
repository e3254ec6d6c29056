#include "core/query/exact_index.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <vector>

namespace flatvpr::query {
namespace {

using ::testing::HasSubstr;

DescriptorMatrix RandomMatrix(int rows, int cols, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal(0.f, 1.f);
  DescriptorMatrix m(rows, cols);
  for (int i = 0; i < rows; ++i) {
    for (int j = 0; j < cols; ++j) m(i, j) = normal(rng);
  }
  return m;
}

// Reference: every distance in double precision, full sort by (distance, id).
std::vector<int> BruteForceIds(const DescriptorMatrix& db, const float* q, int k) {
  std::vector<std::pair<double, int>> all;
  for (int i = 0; i < db.rows(); ++i) {
    double d = 0.0;
    for (int j = 0; j < db.cols(); ++j) {
      const double diff = static_cast<double>(db(i, j)) - q[j];
      d += diff * diff;
    }
    all.push_back({d, i});
  }
  std::sort(all.begin(), all.end());
  std::vector<int> ids;
  for (int i = 0; i < std::min<int>(k, all.size()); ++i) ids.push_back(all[i].second);
  return ids;
}

std::vector<int> Ids(const std::vector<Neighbor>& neighbours) {
  std::vector<int> ids;
  for (const Neighbor& n : neighbours) ids.push_back(n.id);
  return ids;
}

TEST(ExactIndex, HandComputedDistancesAndOrder) {
  DescriptorMatrix db(4, 2);
  db << 0, 0,  //
      3, 4,    //
      1, 1,    //
      -2, 0;
  auto index = ExactIndex::Build(db);
  ASSERT_TRUE(index.ok()) << index.status();
  const std::vector<float> q = {1, 0};
  auto result = index->Search(absl::MakeConstSpan(q), 4);
  ASSERT_TRUE(result.ok()) << result.status();
  // |q-x|^2: row0 1, row1 4+16=20, row2 1, row3 9 -> ties (row0,row2) by id.
  ASSERT_EQ(result->size(), 4u);
  EXPECT_EQ((*result)[0].id, 0);
  EXPECT_FLOAT_EQ((*result)[0].distance_sq, 1.f);
  EXPECT_EQ((*result)[1].id, 2);
  EXPECT_FLOAT_EQ((*result)[1].distance_sq, 1.f);
  EXPECT_EQ((*result)[2].id, 3);
  EXPECT_FLOAT_EQ((*result)[2].distance_sq, 9.f);
  EXPECT_EQ((*result)[3].id, 1);
  EXPECT_FLOAT_EQ((*result)[3].distance_sq, 20.f);
}

TEST(ExactIndex, SearchMatchesBruteForceAcrossBlocks) {
  const DescriptorMatrix db = RandomMatrix(1000, 32, 1);
  const DescriptorMatrix queries = RandomMatrix(20, 32, 2);
  ExactIndexOptions options;
  options.block_rows = 97;  // many blocks, last one partial
  auto index = ExactIndex::Build(db, options);
  ASSERT_TRUE(index.ok()) << index.status();
  for (int m = 0; m < queries.rows(); ++m) {
    auto result = index->Search(queries.row(m).data(), 10);
    ASSERT_TRUE(result.ok()) << result.status();
    EXPECT_EQ(Ids(*result), BruteForceIds(db, queries.row(m).data(), 10)) << "query " << m;
    for (const Neighbor& n : *result) {
      EXPECT_NEAR(n.distance_sq, (db.row(n.id) - queries.row(m)).squaredNorm(),
                  1e-5f * n.distance_sq);
    }
    EXPECT_TRUE(std::is_sorted(result->begin(), result->end()));
  }
}

TEST(ExactIndex, SearchBatchEqualsSearchForEveryQuery) {
  const DescriptorMatrix db = RandomMatrix(777, 24, 3);
  const DescriptorMatrix queries = RandomMatrix(45, 24, 4);
  ExactIndexOptions options;
  options.block_rows = 100;
  options.query_block = 8;  // several query tiles, last one partial
  auto index = ExactIndex::Build(db, options);
  ASSERT_TRUE(index.ok()) << index.status();
  auto batch = index->SearchBatch(queries, 7);
  ASSERT_TRUE(batch.ok()) << batch.status();
  ASSERT_EQ(batch->size(), 45u);
  for (int m = 0; m < queries.rows(); ++m) {
    auto single = index->Search(queries.row(m).data(), 7);
    ASSERT_TRUE(single.ok());
    EXPECT_EQ((*batch)[m], *single) << "query " << m;
  }
}

TEST(ExactIndex, DuplicateRowsTieByAscendingId) {
  DescriptorMatrix db = RandomMatrix(50, 8, 5);
  db.row(40) = db.row(7);
  db.row(12) = db.row(7);
  auto index = ExactIndex::Build(db);
  ASSERT_TRUE(index.ok());
  auto result = index->Search(db.row(40).data(), 3);
  ASSERT_TRUE(result.ok());
  EXPECT_EQ(Ids(*result), (std::vector<int>{7, 12, 40}));
  for (const Neighbor& n : *result) EXPECT_EQ(n.distance_sq, 0.f);
}

TEST(ExactIndex, KIsClampedToDatabaseSize) {
  const DescriptorMatrix db = RandomMatrix(5, 4, 6);
  auto index = ExactIndex::Build(db);
  ASSERT_TRUE(index.ok());
  auto result = index->Search(db.row(2).data(), 100);
  ASSERT_TRUE(result.ok());
  EXPECT_EQ(result->size(), 5u);
  EXPECT_EQ((*result)[0].id, 2);
  auto batch = index->SearchBatch(db, 100);
  ASSERT_TRUE(batch.ok());
  for (const auto& r : *batch) EXPECT_EQ(r.size(), 5u);
}

TEST(ExactIndex, ViewGivesSameResultsAsOwnedCopy) {
  const DescriptorMatrix db = RandomMatrix(300, 16, 7);
  const DescriptorMatrix queries = RandomMatrix(10, 16, 8);
  auto owned = ExactIndex::Build(db);
  auto view = ExactIndex::BuildView(db);
  ASSERT_TRUE(owned.ok() && view.ok());
  EXPECT_EQ(*owned->SearchBatch(queries, 5), *view->SearchBatch(queries, 5));
}

TEST(ExactIndex, ResultsDoNotDependOnThreadCount) {
  // Large enough (rows x dim >= 2^22) for the multi-threaded paths to run.
  const DescriptorMatrix db = RandomMatrix(20000, 256, 9);
  const DescriptorMatrix queries = RandomMatrix(6, 256, 10);
  ExactIndexOptions one;
  one.num_threads = 1;
  one.block_rows = 1000;
  ExactIndexOptions two = one;
  two.num_threads = 2;
  auto a = ExactIndex::Build(db, one);
  auto b = ExactIndex::Build(db, two);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(*a->SearchBatch(queries, 10), *b->SearchBatch(queries, 10));
  EXPECT_EQ(*a->Search(queries.row(3).data(), 10), *b->Search(queries.row(3).data(), 10));
  EXPECT_EQ(Ids(*b->Search(queries.row(4).data(), 10)),
            BruteForceIds(db, queries.row(4).data(), 10));
}

TEST(ExactIndex, MovedIndexStillSearches) {
  const DescriptorMatrix db = RandomMatrix(100, 8, 11);
  auto built = ExactIndex::Build(db);
  ASSERT_TRUE(built.ok());
  ExactIndex moved = std::move(*built);
  auto result = moved.Search(db.row(42).data(), 1);
  ASSERT_TRUE(result.ok());
  EXPECT_EQ((*result)[0].id, 42);
}

TEST(ExactIndex, RejectsBadQueries) {
  const DescriptorMatrix db = RandomMatrix(10, 4, 12);
  auto index = ExactIndex::Build(db);
  ASSERT_TRUE(index.ok());
  const std::vector<float> short_query = {1, 2, 3};
  auto wrong_dim = index->Search(absl::MakeConstSpan(short_query), 1);
  EXPECT_EQ(wrong_dim.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(wrong_dim.status().message(), HasSubstr("dimension"));

  auto zero_k = index->Search(db.row(0).data(), 0);
  EXPECT_EQ(zero_k.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(zero_k.status().message(), HasSubstr("k must be positive"));

  std::vector<float> nan_query = {0, std::numeric_limits<float>::quiet_NaN(), 0, 0};
  auto nan = index->Search(absl::MakeConstSpan(nan_query), 1);
  EXPECT_EQ(nan.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(nan.status().message(), HasSubstr("element 1"));

  DescriptorMatrix queries = RandomMatrix(3, 4, 13);
  queries(2, 0) = std::numeric_limits<float>::infinity();
  auto bad_batch = index->SearchBatch(queries, 2);
  EXPECT_EQ(bad_batch.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(bad_batch.status().message(), HasSubstr("row 2"));
  EXPECT_EQ(index->SearchBatch(RandomMatrix(2, 5, 14), 2).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(index->SearchBatch(queries.topRows(2), -1).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(ExactIndex, RejectsBadDatabaseAndOptions) {
  EXPECT_EQ(ExactIndex::Build(DescriptorMatrix(0, 8)).status().code(),
            absl::StatusCode::kInvalidArgument);
  DescriptorMatrix db = RandomMatrix(5, 3, 15);
  db(3, 1) = std::numeric_limits<float>::quiet_NaN();
  auto bad = ExactIndex::Build(db);
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(bad.status().message(), HasSubstr("row 3"));
  ExactIndexOptions options;
  options.block_rows = 0;
  EXPECT_EQ(ExactIndex::Build(RandomMatrix(5, 3, 16), options).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::query
