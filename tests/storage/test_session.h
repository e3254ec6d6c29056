// A synthetic session for the storage tests.
#ifndef FLATVPR_TESTS_STORAGE_TEST_SESSION_H_
#define FLATVPR_TESTS_STORAGE_TEST_SESSION_H_

#include <cstdint>
#include <random>

#include "core/common/types.h"

namespace flatvpr::storage {

// A session of `n` frames on a gentle curve, seeded random descriptors
// (N(0, 1)), timestamps 0.5 s apart, and odometry unless `with_odometry` is false.
inline Session MakeSession(int n, int dim, uint32_t seed, bool with_odometry = true) {
  Session session;
  session.name = "ignored";
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal;
  session.descriptors.resize(n, dim);
  for (Eigen::Index i = 0; i < session.descriptors.size(); ++i) {
    session.descriptors.data()[i] = normal(rng);
  }
  for (int i = 0; i < n; ++i) {
    session.timestamps_s.push_back(100.0 + 0.5 * i);
    session.poses.push_back({2.0 * i, 0.01 * i * i, 0.02 * i});
    if (with_odometry) session.odometry.push_back({i == 0 ? 0.0 : 2.0, 0.001 * i, 0.02});
  }
  return session;
}

}  // namespace flatvpr::storage

#endif  // FLATVPR_TESTS_STORAGE_TEST_SESSION_H_
