#include "server/lru_cache.h"

#include <future>
#include <memory>
#include <string>
#include <thread>

#include <gtest/gtest.h>

namespace flatvpr::server {
namespace {

using Cache = LruCache<int, std::string>;

std::shared_ptr<const std::string> Value(const std::string& text) {
  return std::make_shared<const std::string>(text);
}

TEST(LruCacheTest, EvictsTheLeastRecentlyUsed) {
  Cache cache(2);
  cache.Put(1, Value("one"));
  cache.Put(2, Value("two"));
  ASSERT_NE(cache.Get(1), nullptr);  // 1 is now the most recently used
  cache.Put(3, Value("three"));      // evicts 2
  EXPECT_EQ(cache.size(), 2);
  EXPECT_EQ(cache.Get(2), nullptr);
  EXPECT_EQ(*cache.Get(1), "one");
  EXPECT_EQ(*cache.Get(3), "three");
}

TEST(LruCacheTest, AnEvictedValueStaysAliveForItsHolder) {
  Cache cache(1);
  cache.Put(1, Value("one"));
  std::shared_ptr<const std::string> held = cache.Get(1);
  cache.Put(2, Value("two"));
  EXPECT_EQ(cache.Get(1), nullptr);
  EXPECT_EQ(*held, "one");
}

TEST(LruCacheTest, GetOrLoadLoadsOnceAndCaches) {
  Cache cache(4);
  int loads = 0;
  auto loader = [&]() -> absl::StatusOr<std::shared_ptr<const std::string>> {
    ++loads;
    return Value("loaded");
  };
  auto first = cache.GetOrLoad(5, loader);
  auto second = cache.GetOrLoad(5, loader);
  ASSERT_TRUE(first.ok());
  ASSERT_TRUE(second.ok());
  EXPECT_EQ(loads, 1);
  EXPECT_EQ(first->get(), second->get());
}

TEST(LruCacheTest, LoadErrorsAreReturnedAndNotCached) {
  Cache cache(4);
  int loads = 0;
  auto failing = [&]() -> absl::StatusOr<std::shared_ptr<const std::string>> {
    ++loads;
    return absl::NotFoundError("map 5 not found");
  };
  EXPECT_EQ(cache.GetOrLoad(5, failing).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(cache.GetOrLoad(5, failing).status().code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(loads, 2);
  EXPECT_EQ(cache.size(), 0);
}

TEST(LruCacheTest, EraseDropsOneKey) {
  Cache cache(4);
  cache.Put(1, Value("one"));
  cache.Put(2, Value("two"));
  cache.Erase(1);
  cache.Erase(42);  // absent: no-op
  EXPECT_EQ(cache.Get(1), nullptr);
  EXPECT_EQ(*cache.Get(2), "two");
  EXPECT_EQ(cache.size(), 1);
}

// The race of issue 13: a map deleted while a query was loading it must not
// be put back into the cache by that load. The load is held open until the
// erase has happened, then finishes; its own caller still gets what it
// loaded, but the next lookup misses.
TEST(LruCacheTest, AnEraseDuringASlowLoadKeepsTheLoadedValueOutOfTheCache) {
  Cache cache(4);
  std::promise<void> load_started;
  std::promise<void> erased;
  std::shared_future<void> erased_future = erased.get_future().share();
  auto slow = [&]() -> absl::StatusOr<std::shared_ptr<const std::string>> {
    load_started.set_value();
    erased_future.wait();
    return Value("deleted map");
  };
  std::future<absl::StatusOr<std::shared_ptr<const std::string>>> loading =
      std::async(std::launch::async, [&] { return cache.GetOrLoad(7, slow); });
  load_started.get_future().wait();
  cache.Erase(7);
  erased.set_value();
  absl::StatusOr<std::shared_ptr<const std::string>> loaded = loading.get();
  ASSERT_TRUE(loaded.ok());
  EXPECT_EQ(**loaded, "deleted map");
  EXPECT_EQ(cache.Get(7), nullptr);
  EXPECT_EQ(cache.size(), 0);
  // A load that starts after the erase caches as usual.
  ASSERT_TRUE(cache.GetOrLoad(7, [] { return absl::StatusOr<std::shared_ptr<const std::string>>(
                                        Value("new")); })
                  .ok());
  EXPECT_EQ(*cache.Get(7), "new");
}

}  // namespace
}  // namespace flatvpr::server
