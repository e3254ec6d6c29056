// The tiny route the policy tests learn (tests/policy): 400 m, a frame every
// metre, a pole seen only at every 20th frame, each frame's descriptor its
// phase between poles (one-hot of f mod 20). The best policy closes in on
// the next multiple of 20, then strides 20 m: 20 poles in 20 steps from 0.
#ifndef FLATVPR_TESTS_POLICY_TINY_ROUTE_H_
#define FLATVPR_TESTS_POLICY_TINY_ROUTE_H_

#include <gtest/gtest.h>

#include <vector>

#include "core/nav/baselines.h"
#include "core/nav/observation.h"
#include "core/nav/route_env.h"

namespace flatvpr::policy::testing {

struct TinyRoute {
  std::vector<Pose2> poses;
  DescriptorMatrix descriptors;
  nav::SessionDetections detections;

  TinyRoute() {
    const int frames = 401;
    descriptors = DescriptorMatrix::Zero(frames, 20);
    detections.num_poles = 20;
    detections.begin.push_back(0);
    for (int f = 0; f < frames; ++f) {
      poses.push_back({static_cast<double>(f), 0.0, 0.0});
      descriptors(f, f % 20) = 1.0f;
      if (f > 0 && f % 20 == 0) detections.detections.push_back({f / 20 - 1, 0.9f});
      detections.begin.push_back(static_cast<int>(detections.detections.size()));
    }
  }

  nav::RouteEnvironment Environment() const {
    absl::StatusOr<nav::RouteEnvironment> env = nav::RouteEnvironment::Create(poses, detections);
    EXPECT_TRUE(env.ok()) << env.status();
    return *std::move(env);
  }

  // The encoder without a PCA (the phases are already the features).
  nav::ObservationEncoder Encoder() const {
    nav::ObservationOptions options;
    options.pca_dim = 0;
    absl::StatusOr<nav::ObservationEncoder> encoder =
        nav::ObservationEncoder::Fit(descriptors, options);
    EXPECT_TRUE(encoder.ok()) << encoder.status();
    return *std::move(encoder);
  }
};

}  // namespace flatvpr::policy::testing

#endif  // FLATVPR_TESTS_POLICY_TINY_ROUTE_H_
