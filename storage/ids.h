// Distinct id types of stored objects (STYLE.md: ids that must not be mixed
// are distinct types; bare integers only at the SQL and proto edges).
#ifndef FLATVPR_STORAGE_IDS_H_
#define FLATVPR_STORAGE_IDS_H_

#include <compare>
#include <cstdint>
#include <utility>

namespace flatvpr::storage {

// Each id wraps the row id SQLite assigned (> 0 for stored objects). Ordered
// and hashable with absl::Hash (for absl containers keyed by id).
struct SessionId {
  int64_t value = 0;
  auto operator<=>(const SessionId&) const = default;
  template <typename H>
  friend H AbslHashValue(H h, const SessionId& id) {
    return H::combine(std::move(h), id.value);
  }
};
struct AdapterId {
  int64_t value = 0;
  auto operator<=>(const AdapterId&) const = default;
  template <typename H>
  friend H AbslHashValue(H h, const AdapterId& id) {
    return H::combine(std::move(h), id.value);
  }
};
struct MapId {
  int64_t value = 0;
  auto operator<=>(const MapId&) const = default;
  template <typename H>
  friend H AbslHashValue(H h, const MapId& id) {
    return H::combine(std::move(h), id.value);
  }
};
struct JobId {
  int64_t value = 0;
  auto operator<=>(const JobId&) const = default;
  template <typename H>
  friend H AbslHashValue(H h, const JobId& id) {
    return H::combine(std::move(h), id.value);
  }
};

}  // namespace flatvpr::storage

#endif  // FLATVPR_STORAGE_IDS_H_
