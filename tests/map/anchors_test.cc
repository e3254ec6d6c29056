#include "core/map/anchors.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace flatvpr::map {
namespace {

std::vector<double> Range(double start, double stop, double step) {
  std::vector<double> s;
  for (int k = 0; start + k * step <= stop + 1e-12; ++k) s.push_back(start + k * step);
  return s;
}

TEST(SelectUniformAnchors, OneAnchorPerSpacingOnRegularFrames) {
  const std::vector<double> s = Range(0.0, 1000.0, 1.0);  // 1001 frames
  absl::StatusOr<std::vector<int>> anchors = SelectUniformAnchors(s, 100.0);
  ASSERT_TRUE(anchors.ok()) << anchors.status();
  EXPECT_EQ(*anchors, (std::vector<int>{0, 100, 200, 300, 400, 500, 600, 700, 800, 900, 1000}));
}

TEST(SelectUniformAnchors, PicksFirstFrameAtOrAfterEachMultiple) {
  // Multiples of 10: 10 → frame 2 (s = 12), 20 → frame 4 (s = 20), 30 → frame 6 (s = 31).
  const std::vector<double> s = {0.0, 7.0, 12.0, 19.0, 20.0, 29.5, 31.0, 33.0};
  absl::StatusOr<std::vector<int>> anchors = SelectUniformAnchors(s, 10.0);
  ASSERT_TRUE(anchors.ok());
  EXPECT_EQ(*anchors, (std::vector<int>{0, 2, 4, 6, 7}));
}

TEST(SelectUniformAnchors, AFrameAfterAGapStandsForEveryMultipleItPassed) {
  // Frames jump from 5 m to 35 m: 10, 20 and 30 all map to frame 2; 40 → frame 3.
  const std::vector<double> s = {0.0, 5.0, 35.0, 41.0, 45.0};
  absl::StatusOr<std::vector<int>> anchors = SelectUniformAnchors(s, 10.0);
  ASSERT_TRUE(anchors.ok());
  EXPECT_EQ(*anchors, (std::vector<int>{0, 2, 3, 4}));
}

TEST(SelectUniformAnchors, SpacingLongerThanRouteGivesFirstAndLast) {
  const std::vector<double> s = Range(0.0, 50.0, 1.0);
  absl::StatusOr<std::vector<int>> anchors = SelectUniformAnchors(s, 100.0);
  ASSERT_TRUE(anchors.ok());
  EXPECT_EQ(*anchors, (std::vector<int>{0, 50}));
}

TEST(SelectUniformAnchors, RoundingBelowAMultipleStillCounts) {
  // 0.1 m steps accumulate to 9.99999999999998 instead of 10.
  std::vector<double> s = {0.0};
  for (int i = 0; i < 200; ++i) s.push_back(s.back() + 0.1);
  absl::StatusOr<std::vector<int>> anchors = SelectUniformAnchors(s, 10.0);
  ASSERT_TRUE(anchors.ok());
  EXPECT_EQ(*anchors, (std::vector<int>{0, 100, 200}));
}

TEST(SelectUniformAnchors, LastFrameReplacesAnAnchorItTiesWith) {
  // The robot stops at 20 m: frames 2 and 3 share the arc length.
  const std::vector<double> s = {0.0, 10.0, 20.0, 20.0};
  absl::StatusOr<std::vector<int>> anchors = SelectUniformAnchors(s, 10.0);
  ASSERT_TRUE(anchors.ok());
  EXPECT_EQ(*anchors, (std::vector<int>{0, 1, 3}));
}

TEST(SelectUniformAnchors, ArcLengthsNeedNotStartAtZero) {
  const std::vector<double> s = {50.0, 55.0, 60.0, 65.0, 70.0};
  absl::StatusOr<std::vector<int>> anchors = SelectUniformAnchors(s, 10.0);
  ASSERT_TRUE(anchors.ok());
  EXPECT_EQ(*anchors, (std::vector<int>{0, 2, 4}));
}

TEST(SelectUniformAnchors, RejectsInvalidInput) {
  const std::vector<double> s = {0.0, 1.0, 2.0};
  EXPECT_EQ(SelectUniformAnchors(s, 0.0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SelectUniformAnchors(s, -5.0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SelectUniformAnchors(s, NAN).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SelectUniformAnchors({0.0}, 1.0).status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SelectUniformAnchors({0.0, 2.0, 1.0}, 1.0).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SelectUniformAnchors({0.0, NAN}, 1.0).status().code(),
            absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SelectUniformAnchors({3.0, 3.0}, 1.0).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(SelectAnchors, UniformStrategyMatchesSelectUniformAnchors) {
  const std::vector<double> s = Range(0.0, 250.0, 1.0);
  AnchorSelectorOptions options;
  options.spacing_m = 100.0;
  absl::StatusOr<AnchorSelection> selection = SelectAnchors(s, options);
  ASSERT_TRUE(selection.ok());
  EXPECT_EQ(selection->strategy, AnchorStrategy::kUniform);
  EXPECT_EQ(selection->frame_indices, (std::vector<int>{0, 100, 200, 250}));
  options.spacing_m = 0.0;
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(SelectAnchors(s, options).status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::map
