#include "core/common/float16.h"

#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>

#include "gtest/gtest.h"

namespace flatvpr {
namespace {

// Reference binary16 → value by the definition (exact in double): the
// value of a non-negative finite pattern; 0x7C00 (inf) counts as 2^16, the
// value the next pattern would have with an unbounded exponent, which is what
// round-to-nearest-even compares against at the top of the range.
double RefMagnitude(uint32_t positive_bits) {
  const int exponent = static_cast<int>(positive_bits >> 10);
  const int fraction = static_cast<int>(positive_bits & 0x3FFu);
  if (exponent == 0) return std::ldexp(fraction, -24);
  return std::ldexp(1024 + fraction, exponent - 25);
}

bool IsNanBits(uint16_t bits) { return (bits & 0x7C00u) == 0x7C00u && (bits & 0x3FFu) != 0; }

double RefHalfToDouble(uint16_t bits) {
  const double sign = (bits & 0x8000u) ? -1.0 : 1.0;
  const uint32_t positive = bits & 0x7FFFu;
  if (positive == 0x7C00u) return sign * std::numeric_limits<double>::infinity();
  return sign * RefMagnitude(positive);
}

// Reference float → binary16, round to nearest, ties to even, by search over
// the ordered patterns and an exact comparison 2|x| vs v(lo) + v(hi) (2|x| is
// exact, and so is the sum of two adjacent binary16 values in double).
uint16_t RefFloatToHalf(float x) {
  const uint16_t sign = std::signbit(x) ? 0x8000u : 0u;
  const double a = std::fabs(static_cast<double>(x));
  if (a >= 65536.0) return sign | 0x7C00u;
  uint32_t lo = 0;  // largest pattern with value ≤ a
  uint32_t hi = 0x7C00u;
  while (hi - lo > 1) {
    const uint32_t mid = (lo + hi) / 2;
    if (RefMagnitude(mid) <= a) {
      lo = mid;
    } else {
      hi = mid;
    }
  }
  if (RefMagnitude(lo) == a) return static_cast<uint16_t>(sign | lo);
  const double twice = 2.0 * a;
  const double sum = RefMagnitude(lo) + RefMagnitude(lo + 1);
  uint32_t chosen = lo;
  if (twice > sum || (twice == sum && (lo & 1u) == 1u)) chosen = lo + 1;
  return static_cast<uint16_t>(sign | chosen);
}

void ExpectConvertsLikeReference(float x) {
  if (std::isnan(x)) {
    EXPECT_TRUE(IsNanBits(FloatToFloat16Bits(x))) << std::bit_cast<uint32_t>(x);
    return;
  }
  ASSERT_EQ(FloatToFloat16Bits(x), RefFloatToHalf(x))
      << "float bits 0x" << std::hex << std::bit_cast<uint32_t>(x) << " value " << x;
}

TEST(Float16, EveryBitPatternConvertsExactlyAndRoundTrips) {
  for (uint32_t b = 0; b <= 0xFFFFu; ++b) {
    const uint16_t bits = static_cast<uint16_t>(b);
    const float value = Float16BitsToFloat(bits);
    if (IsNanBits(bits)) {
      EXPECT_TRUE(std::isnan(value)) << b;
      EXPECT_TRUE(IsNanBits(FloatToFloat16Bits(value))) << b;
      continue;
    }
    ASSERT_EQ(static_cast<double>(value), RefHalfToDouble(bits)) << "pattern " << b;
    ASSERT_EQ(std::signbit(value), (b & 0x8000u) != 0) << "pattern " << b;
    ASSERT_EQ(FloatToFloat16Bits(value), bits) << "pattern " << b;
    ASSERT_EQ(RoundTripFloat16(value), value) << "pattern " << b;
  }
}

TEST(Float16, MidpointsRoundToEvenAndTheirNeighboursToTheNearest) {
  // Every pair of adjacent non-negative patterns, including 65504 | 2^16 (inf).
  for (uint32_t lo = 0; lo < 0x7C00u; ++lo) {
    const uint32_t hi = lo + 1;
    // The midpoint has 12 significant bits: exact in float.
    const float mid = static_cast<float>((RefMagnitude(lo) + RefMagnitude(hi)) / 2.0);
    ASSERT_EQ(static_cast<double>(mid), (RefMagnitude(lo) + RefMagnitude(hi)) / 2.0);
    const uint16_t even = static_cast<uint16_t>((lo & 1u) == 0 ? lo : hi);
    const float above = std::nextafter(mid, std::numeric_limits<float>::infinity());
    const float below = std::nextafter(mid, 0.0f);
    for (const float sign : {1.0f, -1.0f}) {
      const uint16_t sign_bit = sign < 0 ? 0x8000u : 0u;
      ASSERT_EQ(FloatToFloat16Bits(sign * mid), sign_bit | even) << "pair " << lo;
      ASSERT_EQ(FloatToFloat16Bits(sign * above), sign_bit | hi) << "pair " << lo;
      ASSERT_EQ(FloatToFloat16Bits(sign * below), sign_bit | lo) << "pair " << lo;
    }
  }
}

TEST(Float16, SweepOfFloatBitPatternsMatchesTheReference) {
  // About a million patterns spread over all signs, exponents and fractions
  // (1021 is prime, so the low bits are covered too), plus the extremes.
  for (uint64_t b = 0; b <= 0xFFFFFFFFull; b += 1021) {
    ExpectConvertsLikeReference(std::bit_cast<float>(static_cast<uint32_t>(b)));
  }
  for (const float x :
       {std::numeric_limits<float>::max(), std::numeric_limits<float>::lowest(),
        std::numeric_limits<float>::min(), std::numeric_limits<float>::denorm_min(),
        -std::numeric_limits<float>::denorm_min(), std::numeric_limits<float>::infinity(),
        -std::numeric_limits<float>::infinity(), std::numeric_limits<float>::quiet_NaN()}) {
    ExpectConvertsLikeReference(x);
  }
}

TEST(Float16, KnownValues) {
  EXPECT_EQ(FloatToFloat16Bits(0.0f), 0x0000u);
  EXPECT_EQ(FloatToFloat16Bits(-0.0f), 0x8000u);
  EXPECT_EQ(FloatToFloat16Bits(1.0f), 0x3C00u);
  EXPECT_EQ(FloatToFloat16Bits(-2.0f), 0xC000u);
  EXPECT_EQ(FloatToFloat16Bits(0.1f), 0x2E66u);                 // 0.0999755859375
  EXPECT_EQ(FloatToFloat16Bits(1.0f + 0x1p-11f), 0x3C00u);      // tie: to even (down)
  EXPECT_EQ(FloatToFloat16Bits(1.0f + 3 * 0x1p-11f), 0x3C02u);  // tie: to even (up)
  EXPECT_EQ(FloatToFloat16Bits(0x1p-14f), 0x0400u);             // smallest normal
  EXPECT_EQ(FloatToFloat16Bits(0x1p-24f), 0x0001u);             // smallest subnormal
  EXPECT_EQ(FloatToFloat16Bits(0x1p-25f), 0x0000u);             // tie: to even (zero)
  EXPECT_EQ(FloatToFloat16Bits(1.5f * 0x1p-25f), 0x0001u);
  EXPECT_EQ(FloatToFloat16Bits(3 * 0x1p-25f), 0x0002u);  // tie: to even (up)
  EXPECT_EQ(FloatToFloat16Bits(kFloat16Max), 0x7BFFu);
  EXPECT_EQ(FloatToFloat16Bits(65519.996f), 0x7BFFu);
  EXPECT_EQ(FloatToFloat16Bits(65520.0f), 0x7C00u);  // overflow to inf
  EXPECT_EQ(FloatToFloat16Bits(-1e10f), 0xFC00u);
  EXPECT_EQ(FloatToFloat16Bits(std::numeric_limits<float>::infinity()), 0x7C00u);
  EXPECT_TRUE(IsNanBits(FloatToFloat16Bits(std::numeric_limits<float>::quiet_NaN())));
  EXPECT_EQ(Float16BitsToFloat(0x3555u), 0.333251953125f);
  EXPECT_EQ(Float16BitsToFloat(0x0001u), 0x1p-24f);
  EXPECT_EQ(Float16BitsToFloat(0x7BFFu), 65504.0f);
  EXPECT_EQ(Float16BitsToFloat(0xFC00u), -std::numeric_limits<float>::infinity());
}

TEST(Float16, SaturatingKeepsFiniteValuesFinite) {
  EXPECT_EQ(FloatToFloat16BitsSaturating(65520.0f), 0x7BFFu);
  EXPECT_EQ(FloatToFloat16BitsSaturating(-1e30f), 0xFBFFu);
  EXPECT_EQ(FloatToFloat16BitsSaturating(std::numeric_limits<float>::max()), 0x7BFFu);
  EXPECT_EQ(FloatToFloat16BitsSaturating(std::numeric_limits<float>::infinity()), 0x7C00u);
  EXPECT_EQ(FloatToFloat16BitsSaturating(-std::numeric_limits<float>::infinity()), 0xFC00u);
  EXPECT_TRUE(IsNanBits(FloatToFloat16BitsSaturating(std::numeric_limits<float>::quiet_NaN())));
  EXPECT_EQ(RoundTripFloat16(1e6f), kFloat16Max);
  EXPECT_EQ(RoundTripFloat16(-1e6f), -kFloat16Max);
  // Below the overflow threshold it is plain rounding.
  for (uint64_t b = 0; b <= 0xFFFFFFFFull; b += 65537) {
    const float x = std::bit_cast<float>(static_cast<uint32_t>(b));
    if (std::isnan(x) || std::fabs(x) >= 65520.0f) continue;
    ASSERT_EQ(FloatToFloat16BitsSaturating(x), FloatToFloat16Bits(x)) << x;
    ASSERT_EQ(RoundTripFloat16(x), Float16BitsToFloat(FloatToFloat16Bits(x))) << x;
  }
}

TEST(Float16, RoundingErrorIsAtMostHalfAnUlp) {
  // In the normal range |RoundTripFloat16(x) − x| ≤ 2^−11·|x|.
  for (float x = 0x1p-14f; x < 60000.0f; x *= 1.0137f) {
    EXPECT_LE(std::fabs(RoundTripFloat16(x) - x), 0x1p-11f * x) << x;
  }
}

TEST(FloatStorage, NamesParseBackAndSizesAreFourAndTwo) {
  for (const FloatStorage storage : {FloatStorage::kFloat32, FloatStorage::kFloat16}) {
    EXPECT_EQ(ParseFloatStorage(FloatStorageName(storage)), storage);
  }
  EXPECT_EQ(FloatStorageName(FloatStorage::kFloat16), "float16");
  EXPECT_EQ(ParseFloatStorage("fp16"), std::nullopt);
  EXPECT_EQ(BytesPerValue(FloatStorage::kFloat32), 4);
  EXPECT_EQ(BytesPerValue(FloatStorage::kFloat16), 2);
  EXPECT_EQ(static_cast<int>(FloatStorage::kFloat32), 0);  // the codes in the files
  EXPECT_EQ(static_cast<int>(FloatStorage::kFloat16), 1);
}

}  // namespace
}  // namespace flatvpr
