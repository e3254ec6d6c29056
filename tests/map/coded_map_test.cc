#include "core/map/coded_map.h"

#include <cmath>
#include <random>
#include <string>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/map/anchor_selection.h"

namespace flatvpr::map {
namespace {

// A straight 600 m route sampled every metre, with descriptors that vary
// smoothly along it (a random walk of slow sinusoids) plus per-frame noise.
struct Track {
  std::vector<Pose2> poses;
  std::vector<double> s;
  DescriptorMatrix z;
};

Track MakeTrack(int dim, double noise, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> normal;
  std::uniform_real_distribution<double> phase(0.0, 6.283);
  Track track;
  const int n = 601;
  track.z.resize(n, dim);
  std::vector<double> phases(dim), periods(dim);
  for (int d = 0; d < dim; ++d) {
    phases[d] = phase(rng);
    periods[d] = 80.0 + (40 * d) % 300;
  }
  for (int i = 0; i < n; ++i) {
    track.poses.push_back({static_cast<double>(i), 0.0, 0.0});
    track.s.push_back(i);
    for (int d = 0; d < dim; ++d) {
      track.z(i, d) =
          static_cast<float>(std::sin(6.283 * i / periods[d] + phases[d])) + noise * normal(rng);
    }
  }
  return track;
}

TEST(CodedMap, KnotsEveryIntervalWithTheEndAsTheLastKnot) {
  auto knots = KnotArcLengths(0.0, 10.0, 4.0);
  ASSERT_TRUE(knots.ok());
  EXPECT_EQ(*knots, (std::vector<double>{0.0, 4.0, 10.0}));  // 8 is within 2 m of the end
  knots = KnotArcLengths(0.0, 10.5, 4.0);
  ASSERT_TRUE(knots.ok());
  EXPECT_EQ(*knots, (std::vector<double>{0.0, 4.0, 8.0, 10.5}));
  knots = KnotArcLengths(5.0, 6.0, 4.0);
  ASSERT_TRUE(knots.ok());
  EXPECT_EQ(*knots, (std::vector<double>{5.0, 6.0}));
  EXPECT_FALSE(KnotArcLengths(0.0, 10.0, 0.0).ok());
  EXPECT_FALSE(KnotArcLengths(3.0, 3.0, 1.0).ok());
}

TEST(CodedMap, KnotFitReproducesAPiecewiseLinearSignal) {
  // Frames sampled from a function linear between the knots: the fit gives
  // back its knot values (up to the tiny smoothness term).
  const std::vector<double> knots = {0.0, 10.0, 25.0, 40.0};
  DescriptorMatrix truth(4, 3);
  truth << 1, 0, 2, -1, 3, 0, 0.5, 0.5, 0.5, 2, -2, 1;
  std::vector<double> s;
  DescriptorMatrix z(81, 3);
  for (int i = 0; i <= 80; ++i) {
    s.push_back(0.5 * i);
    int k = 0;
    while (k + 2 < 4 && s.back() >= knots[k + 1]) ++k;
    const double t = (s.back() - knots[k]) / (knots[k + 1] - knots[k]);
    z.row(i) = ((1.0 - t) * truth.row(k).cast<double>() + t * truth.row(k + 1).cast<double>())
                   .cast<float>();
  }
  auto fit = FitKnotValues(z, s, knots);
  ASSERT_TRUE(fit.ok()) << fit.status();
  EXPECT_LT((*fit - truth).cwiseAbs().maxCoeff(), 1e-3);
  EXPECT_FALSE(FitKnotValues(z, s, {0.0, 10.0, 10.0, 40.0}).ok());
  EXPECT_FALSE(FitKnotValues(z, s, {0.0}).ok());
  EXPECT_FALSE(FitKnotValues(z, s, knots, 0.0).ok());
}

TEST(CodedMap, AKnotWithoutFramesTakesItsNeighboursValue) {
  // Frames at 0..10 m and 30..40 m only; the knot at 20 m has no frame.
  std::vector<double> s;
  DescriptorMatrix z(22, 1);
  for (int i = 0; i <= 10; ++i) s.push_back(i), z(i, 0) = 1.0f;
  for (int i = 0; i <= 10; ++i) s.push_back(30 + i), z(11 + i, 0) = 1.0f;
  auto fit = FitKnotValues(z, s, {0.0, 10.0, 20.0, 30.0, 40.0});
  ASSERT_TRUE(fit.ok());
  EXPECT_NEAR((*fit)(2, 0), 1.0f, 1e-3);
}

TEST(CodedMap, ResidualCodesDecodeToWithinTheQuantizersError) {
  const Track track = MakeTrack(16, 0.05, 11);
  auto coarse = BuildSparseMap(track.poses, track.z, {0, 100, 200, 300, 400, 500, 600}, 0.25);
  ASSERT_TRUE(coarse.ok());
  auto knots_m = KnotArcLengths(0.0, 600.0, 4.0);
  ASSERT_TRUE(knots_m.ok());
  auto residuals = KnotResiduals(track.z, track.s, *knots_m, &*coarse);
  ASSERT_TRUE(residuals.ok());
  ProductQuantizerOptions options;
  options.num_subspaces = 4;
  options.num_centroids = 32;
  auto pq = ProductQuantizer::Train(*residuals, options);
  ASSERT_TRUE(pq.ok());
  auto coded = EncodeKnots(*residuals, 4.0, *pq);
  ASSERT_TRUE(coded.ok());
  EXPECT_EQ(CodedKnotsBytes(*coded), static_cast<int64_t>(knots_m->size()) * 4 + 8);
  auto decoded = DecodeKnots(coarse->polyline(), &*coarse, *coded, *pq);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  ASSERT_EQ(decoded->num_anchors(), static_cast<int>(knots_m->size()));
  // g_k − value_k = PQ(r_k) − r_k: the decoded knots are off by exactly the
  // quantizer's error on the residuals.
  auto values = FitKnotValues(track.z, track.s, *knots_m);
  ASSERT_TRUE(values.ok());
  const DescriptorMatrix quantized = *pq->Decode(coded->codes);
  for (int k = 0; k < decoded->num_anchors(); ++k) {
    EXPECT_NEAR(decoded->anchors()[k].arc_length_m, (*knots_m)[k], 1e-12);
    EXPECT_NEAR(decoded->anchors()[k].pose.x_m, (*knots_m)[k], 1e-9);
    const double error = (decoded->anchor_descriptors().row(k) - values->row(k)).norm();
    const double quantizer_error = (quantized.row(k) - residuals->row(k)).norm();
    EXPECT_NEAR(error, quantizer_error, 1e-4) << "knot " << k;
  }
  // The coarse map takes most of the signal: coding residuals is more
  // accurate than coding the knot values themselves with the same bytes.
  auto direct_pq = ProductQuantizer::Train(*values, options);
  ASSERT_TRUE(direct_pq.ok());
  auto direct = EncodeKnots(*values, 4.0, *direct_pq);
  ASSERT_TRUE(direct.ok());
  auto direct_map = DecodeKnots(coarse->polyline(), nullptr, *direct, *direct_pq);
  ASSERT_TRUE(direct_map.ok());
  const double residual_mse =
      (decoded->anchor_descriptors() - *values).rowwise().squaredNorm().mean();
  const double direct_mse =
      (direct_map->anchor_descriptors() - *values).rowwise().squaredNorm().mean();
  EXPECT_LT(residual_mse, direct_mse);
}

TEST(CodedMap, MismatchedCodesAreInvalidArgument) {
  const Track track = MakeTrack(8, 0.0, 12);
  auto coarse = BuildSparseMap(track.poses, track.z, {0, 300, 600}, 0.25);
  ASSERT_TRUE(coarse.ok());
  auto knots_m = KnotArcLengths(0.0, 600.0, 10.0);
  auto residuals = KnotResiduals(track.z, track.s, *knots_m, &*coarse);
  ASSERT_TRUE(residuals.ok());
  ProductQuantizerOptions options;
  options.num_subspaces = 2;
  options.num_centroids = 16;
  auto pq = ProductQuantizer::Train(*residuals, options);
  ASSERT_TRUE(pq.ok());
  auto coded = EncodeKnots(*residuals, 10.0, *pq);
  ASSERT_TRUE(coded.ok());
  CodedKnots wrong_spacing = *coded;
  wrong_spacing.spacing_m = 20.0;
  EXPECT_EQ(DecodeKnots(coarse->polyline(), &*coarse, wrong_spacing, *pq).status().code(),
            absl::StatusCode::kInvalidArgument);
  CodedKnots short_codes = *coded;
  short_codes.codes.pop_back();
  EXPECT_EQ(DecodeKnots(coarse->polyline(), &*coarse, short_codes, *pq).status().code(),
            absl::StatusCode::kInvalidArgument);
  // A spacing that would list ~6e11 knots (2^39 bytes of arc lengths) is
  // refused before any is listed (map_codec_fuzz found the allocation).
  CodedKnots tiny_spacing = *coded;
  tiny_spacing.spacing_m = 1e-9;
  const absl::Status tiny = DecodeKnots(coarse->polyline(), &*coarse, tiny_spacing, *pq).status();
  EXPECT_EQ(tiny.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(tiny.message()), testing::HasSubstr("cannot cover 600 m"));
}

}  // namespace
}  // namespace flatvpr::map
