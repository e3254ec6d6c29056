// IEEE 754 binary16 ("half", float16) storage for the project's binary file
// formats (the adapter file, the map file), and the choice between float32 and
// float16 storage that those formats offer.
//
// binary16: 1 sign bit, 5 exponent bits (bias 15), 10 fraction bits. Normal
// values ±2^(e−15)·(1 + f/1024) for e = 1…30, subnormals ±2^−14·(f/1024),
// e = 31 is ±inf (f = 0) or NaN. Largest finite value 65504, smallest normal
// 2^−14 ≈ 6.1e−5, smallest subnormal 2^−24 ≈ 6.0e−8, relative rounding error
// at most 2^−11 ≈ 4.9e−4 in the normal range.
//
// float → float16 rounds to nearest, ties to even (IEEE 754-2008 §4.3.1),
// including into the subnormal range; values of magnitude ≥ 65520 (the
// midpoint between 65504 and 2^16) overflow to ±inf; NaN stays NaN. float16 →
// float is exact. The conversions are Eigen::half's (Eigen 3.4): the F16C
// instructions when compiled with them (-march=native on x86-64), otherwise
// Eigen's bit-exact software fallback; tests/common/float16_test.cc checks
// them exhaustively against an exact-arithmetic reference.
//
// Thread-safety: all functions are pure.
#ifndef FLATVPR_CORE_COMMON_FLOAT16_H_
#define FLATVPR_CORE_COMMON_FLOAT16_H_

#include <bit>
#include <cmath>
#include <cstdint>
#include <optional>
#include <type_traits>

#include <Eigen/Core>

#include "absl/strings/string_view.h"

namespace flatvpr {

// How a binary codec stores an array of float32 values. The enumerator values
// are the codes written in the files: never renumber them.
enum class FloatStorage : uint8_t {
  kFloat32 = 0,  // IEEE binary32, bit-exact
  kFloat16 = 1,  // IEEE binary16, see RoundTripFloat16 for what is kept
};

// "float32" / "float16".
inline absl::string_view FloatStorageName(FloatStorage storage) {
  return storage == FloatStorage::kFloat16 ? "float16" : "float32";
}

// The inverse of FloatStorageName; nullopt for any other text.
inline std::optional<FloatStorage> ParseFloatStorage(absl::string_view name) {
  if (name == "float32") return FloatStorage::kFloat32;
  if (name == "float16") return FloatStorage::kFloat16;
  return std::nullopt;
}

// Bytes one value takes in `storage`: 4 or 2.
inline constexpr int BytesPerValue(FloatStorage storage) {
  return storage == FloatStorage::kFloat16 ? 2 : 4;
}

// The largest finite float16, 65504 = (2 − 2^−10)·2^15.
inline constexpr float kFloat16Max = 65504.0f;

static_assert(sizeof(Eigen::half) == 2 && std::is_trivially_copyable_v<Eigen::half>);

// The binary16 bit pattern of `value` rounded to nearest, ties to even
// (overflow → ±inf, NaN → a NaN).
inline uint16_t FloatToFloat16Bits(float value) {
  return std::bit_cast<uint16_t>(Eigen::half(value));
}

// The float of a binary16 bit pattern (exact for every pattern; NaN → NaN).
inline float Float16BitsToFloat(uint16_t bits) {
  return static_cast<float>(std::bit_cast<Eigen::half>(bits));
}

// As FloatToFloat16Bits, but a finite `value` that would overflow to ±inf
// gives ±65504 instead, so that storing finite data always yields finite
// data. ±inf and NaN are kept as they are.
inline uint16_t FloatToFloat16BitsSaturating(float value) {
  const uint16_t bits = FloatToFloat16Bits(value);
  if ((bits & 0x7FFFu) == 0x7C00u && std::isfinite(value)) {
    return static_cast<uint16_t>((bits & 0x8000u) | 0x7BFFu);
  }
  return bits;
}

// What a value stored as float16 by the codecs reads back as:
// Float16BitsToFloat(FloatToFloat16BitsSaturating(value)).
inline float RoundTripFloat16(float value) {
  return Float16BitsToFloat(FloatToFloat16BitsSaturating(value));
}

}  // namespace flatvpr

#endif  // FLATVPR_CORE_COMMON_FLOAT16_H_
