// A bounded least-recently-used cache of shared, immutable values, used for
// the loaded maps (map id → adapter + searchers). A value handed out stays
// alive for its holders after it is evicted: eviction drops the cache's
// reference only.
//
// Loads happen outside the lock, so a slow load does not block hits on other
// keys; two concurrent misses of one key may both load, and the first to
// finish is kept (both results are equal by construction: values are loaded
// from immutable stored objects whose ids are never reused). Erase()
// (the object was deleted) also stops every load then in progress from
// caching its result: a load that read the object before it was deleted
// still answers its own caller, but cannot put the deleted object back.
//
// Thread-safety: all methods may be called from any thread.
#ifndef FLATVPR_SERVER_LRU_CACHE_H_
#define FLATVPR_SERVER_LRU_CACHE_H_

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <unordered_map>
#include <utility>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"

namespace flatvpr::server {

template <typename Key, typename Value>
class LruCache {
 public:
  using ValuePtr = std::shared_ptr<const Value>;
  using Loader = std::function<absl::StatusOr<ValuePtr>()>;

  // capacity ≥ 1 (checked: a violation aborts).
  explicit LruCache(int capacity) : capacity_(capacity) {
    if (capacity < 1) {
      std::fprintf(stderr, "LruCache: capacity %d must be >= 1\n", capacity);
      std::abort();
    }
  }

  // The cached value, or nullptr. A hit makes the key most recently used.
  // Counts a hit or a miss (hits(), misses()).
  ValuePtr Get(const Key& key) {
    std::lock_guard<std::mutex> lock(mu_);
    ValuePtr value = GetLocked(key);
    if (value != nullptr) {
      ++hits_;
    } else {
      ++misses_;
    }
    return value;
  }

  // Inserts or replaces, evicting the least recently used beyond capacity.
  void Put(const Key& key, ValuePtr value) {
    std::lock_guard<std::mutex> lock(mu_);
    PutLocked(key, std::move(value));
  }

  // The cached value, or the result of `load` (cached when OK and no
  // Erase() ran while it loaded). Errors of `load` are returned and not
  // cached. One hit or one miss, as Get().
  absl::StatusOr<ValuePtr> GetOrLoad(const Key& key, const Loader& load) {
    uint64_t generation = 0;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (ValuePtr hit = GetLocked(key)) {
        ++hits_;
        return hit;
      }
      ++misses_;
      generation = generation_;
    }
    absl::StatusOr<ValuePtr> loaded = load();
    if (!loaded.ok()) return loaded.status();
    std::lock_guard<std::mutex> lock(mu_);
    if (generation != generation_) return *loaded;  // an Erase() raced the load
    if (ValuePtr raced = GetLocked(key)) return raced;
    PutLocked(key, *loaded);
    return *loaded;
  }

  // Drops `key` (e.g. when its map is deleted), and keeps every load in
  // progress now, of any key, from caching its result (see above).
  void Erase(const Key& key) {
    std::lock_guard<std::mutex> lock(mu_);
    ++generation_;
    auto it = index_.find(key);
    if (it == index_.end()) return;
    order_.erase(it->second);
    index_.erase(it);
  }

  int size() const {
    std::lock_guard<std::mutex> lock(mu_);
    return static_cast<int>(order_.size());
  }
  int capacity() const { return capacity_; }

  // Lookups by Get() and GetOrLoad() since construction that found their
  // key (hits) or did not (misses, whether or not a load followed).
  int64_t hits() const {
    std::lock_guard<std::mutex> lock(mu_);
    return hits_;
  }
  int64_t misses() const {
    std::lock_guard<std::mutex> lock(mu_);
    return misses_;
  }

 private:
  using Entry = std::pair<Key, ValuePtr>;

  ValuePtr GetLocked(const Key& key) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    auto it = index_.find(key);
    if (it == index_.end()) return nullptr;
    order_.splice(order_.begin(), order_, it->second);
    return it->second->second;
  }

  void PutLocked(const Key& key, ValuePtr value) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    auto it = index_.find(key);
    if (it != index_.end()) {
      it->second->second = std::move(value);
      order_.splice(order_.begin(), order_, it->second);
      return;
    }
    order_.emplace_front(key, std::move(value));
    index_[key] = order_.begin();
    while (static_cast<int>(order_.size()) > capacity_) {
      index_.erase(order_.back().first);
      order_.pop_back();
    }
  }

  const int capacity_;
  mutable std::mutex mu_;
  std::list<Entry> order_ ABSL_GUARDED_BY(mu_);  // most recently used first
  std::unordered_map<Key, typename std::list<Entry>::iterator> index_ ABSL_GUARDED_BY(mu_);
  // Counts Erase() calls: a load that sees it change does not cache.
  uint64_t generation_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t hits_ ABSL_GUARDED_BY(mu_) = 0;
  int64_t misses_ ABSL_GUARDED_BY(mu_) = 0;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_LRU_CACHE_H_
