// One retrieval result: a database row id and its squared L2 distance.
//
// Every index in core/query returns neighbours sorted ascending by
// (distance_sq, id); operator< is that order, so equal distances break ties by
// the smaller id and result lists are deterministic.
#ifndef FLATVPR_CORE_QUERY_NEIGHBOR_H_
#define FLATVPR_CORE_QUERY_NEIGHBOR_H_

namespace flatvpr::query {

struct Neighbor {
  int id = -1;              // row index in the database matrix
  float distance_sq = 0.f;  // ||query - database[id]||^2 (descriptor units^2)

  friend bool operator<(const Neighbor& a, const Neighbor& b) {
    return a.distance_sq < b.distance_sq || (a.distance_sq == b.distance_sq && a.id < b.id);
  }
  friend bool operator==(const Neighbor& a, const Neighbor& b) {
    return a.id == b.id && a.distance_sq == b.distance_sq;
  }
};

}  // namespace flatvpr::query

#endif  // FLATVPR_CORE_QUERY_NEIGHBOR_H_
