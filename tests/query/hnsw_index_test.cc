#include "core/query/hnsw_index.h"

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

// A smooth random walk on the unit sphere: consecutive rows are highly
// correlated, as descriptors along a route are.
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

// Database rows at random positions, perturbed and renormalised.
DescriptorMatrix PerturbedQueries(const DescriptorMatrix& db, int count, float noise,
                                  uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> pick(0, static_cast<int>(db.rows()) - 1);
  std::normal_distribution<float> normal(0.f, noise);
  DescriptorMatrix q(count, db.cols());
  for (int m = 0; m < count; ++m) {
    q.row(m) = db.row(pick(rng));
    for (int j = 0; j < db.cols(); ++j) q(m, j) += normal(rng);
    q.row(m).normalize();
  }
  return q;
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

class HnswIndexTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    db_ = new DescriptorMatrix(RandomWalk(3000, 64, 0.05f, 1));
    queries_ = new DescriptorMatrix(PerturbedQueries(*db_, 100, 0.05f, 2));
  }
  static void TearDownTestSuite() {
    delete db_;
    delete queries_;
  }
  static DescriptorMatrix* db_;
  static DescriptorMatrix* queries_;
};
DescriptorMatrix* HnswIndexTest::db_ = nullptr;
DescriptorMatrix* HnswIndexTest::queries_ = nullptr;

TEST_F(HnswIndexTest, RecallAt10AgainstExactIsAtLeast095WithDefaults) {
  auto hnsw = HnswIndex::Build(*db_);
  ASSERT_TRUE(hnsw.ok()) << hnsw.status();
  auto exact = ExactIndex::BuildView(*db_);
  ASSERT_TRUE(exact.ok());
  auto approx_results = hnsw->SearchBatch(*queries_, 10);
  auto exact_results = exact->SearchBatch(*queries_, 10);
  ASSERT_TRUE(approx_results.ok() && exact_results.ok());
  EXPECT_GE(RecallAtK(*approx_results, *exact_results), 0.95);
}

TEST_F(HnswIndexTest, ReturnsSortedExactSquaredDistances) {
  auto hnsw = HnswIndex::Build(*db_);
  ASSERT_TRUE(hnsw.ok());
  for (int m = 0; m < 10; ++m) {
    auto result = hnsw->Search(queries_->row(m).data(), 10);
    ASSERT_TRUE(result.ok()) << result.status();
    ASSERT_EQ(result->size(), 10u);
    EXPECT_TRUE(std::is_sorted(result->begin(), result->end()));
    for (const Neighbor& n : *result) {
      // hnswlib's L2Space is the squared distance, not its square root.
      EXPECT_NEAR(n.distance_sq, (db_->row(n.id) - queries_->row(m)).squaredNorm(), 1e-5f);
    }
  }
}

TEST_F(HnswIndexTest, SearchBatchEqualsSearchAndLargerEfNeverHurtsMuch) {
  auto hnsw = HnswIndex::Build(*db_);
  ASSERT_TRUE(hnsw.ok());
  auto batch = hnsw->SearchBatch(*queries_, 10);
  ASSERT_TRUE(batch.ok());
  for (int m = 0; m < 20; ++m) EXPECT_EQ((*batch)[m], *hnsw->Search(queries_->row(m).data(), 10));

  auto exact = ExactIndex::BuildView(*db_);
  auto truth = exact->SearchBatch(*queries_, 10);
  auto wide = hnsw->SearchBatch(*queries_, 10, /*ef_search=*/400);
  ASSERT_TRUE(wide.ok());
  EXPECT_GE(RecallAtK(*wide, *truth), 0.99);
}

TEST_F(HnswIndexTest, SingleThreadedBuildIsDeterministic) {
  const DescriptorMatrix small = db_->topRows(500);
  auto a = HnswIndex::Build(small);
  auto b = HnswIndex::Build(small);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(*a->SearchBatch(*queries_, 10, 16), *b->SearchBatch(*queries_, 10, 16));
}

TEST(HnswIndex, KIsClampedToDatabaseSize) {
  const DescriptorMatrix db = RandomWalk(20, 16, 0.3f, 3);
  auto hnsw = HnswIndex::Build(db);
  ASSERT_TRUE(hnsw.ok());
  auto result = hnsw->Search(db.row(5).data(), 50);
  ASSERT_TRUE(result.ok());
  ASSERT_EQ(result->size(), 20u);
  EXPECT_EQ((*result)[0].id, 5);
  EXPECT_EQ((*result)[0].distance_sq, 0.f);
  // Same ids as exact search; distances agree up to float summation order.
  auto exact = ExactIndex::Build(db);
  auto truth = exact->Search(db.row(5).data(), 50);
  ASSERT_TRUE(truth.ok());
  for (int i = 0; i < 20; ++i) {
    EXPECT_EQ((*result)[i].id, (*truth)[i].id);
    EXPECT_NEAR((*result)[i].distance_sq, (*truth)[i].distance_sq, 1e-5f);
  }
}

TEST(HnswIndex, ParallelBuildFindsTheSameNearestRow) {
  const DescriptorMatrix db = RandomWalk(1000, 32, 0.1f, 4);
  HnswIndexOptions options;
  options.build_threads = 2;
  auto hnsw = HnswIndex::Build(db, options);
  ASSERT_TRUE(hnsw.ok()) << hnsw.status();
  for (int i = 0; i < 1000; i += 97) {
    auto result = hnsw->Search(db.row(i).data(), 1);
    ASSERT_TRUE(result.ok());
    EXPECT_EQ((*result)[0].id, i);
  }
}

TEST(HnswIndex, RejectsBadInput) {
  const DescriptorMatrix db = RandomWalk(50, 8, 0.2f, 5);
  auto hnsw = HnswIndex::Build(db);
  ASSERT_TRUE(hnsw.ok());
  const std::vector<float> short_query(7, 0.f);
  auto wrong_dim = hnsw->Search(absl::MakeConstSpan(short_query), 3);
  EXPECT_EQ(wrong_dim.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(wrong_dim.status().message(), HasSubstr("dimension"));
  EXPECT_EQ(hnsw->Search(db.row(0).data(), 0).status().code(), absl::StatusCode::kInvalidArgument);
  std::vector<float> nan_query(8, 0.f);
  nan_query[3] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(hnsw->Search(absl::MakeConstSpan(nan_query), 1).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(hnsw->SearchBatch(DescriptorMatrix::Zero(2, 9), 1).status().code(),
            absl::StatusCode::kInvalidArgument);

  EXPECT_EQ(HnswIndex::Build(DescriptorMatrix(0, 8)).status().code(),
            absl::StatusCode::kInvalidArgument);
  HnswIndexOptions options;
  options.M = 1;
  EXPECT_EQ(HnswIndex::Build(db, options).status().code(), absl::StatusCode::kInvalidArgument);
  options = HnswIndexOptions();
  options.ef_search = 0;
  EXPECT_EQ(HnswIndex::Build(db, options).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::query
