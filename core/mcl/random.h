// A small, fast, seeded random source for the particle filter.
//
// Uniform bits: xoshiro256++ (Blackman & Vigna, "Scrambled linear
// pseudorandom number generators", 2021), state seeded by splitmix64 from a
// 64-bit seed. Standard normals: the ziggurat method (Marsaglia & Tsang, "The
// Ziggurat Method for Generating Random Variables", J. Stat. Softw. 2000)
// with 256 layers of equal area v under f(x) = exp(−x²/2):
//
//   x_1 = r,  x_{i+1} = f⁻¹(f(x_i) + v / x_i),  x_0 = v / f(r),
//   r = 3.6541528853610088,  v = 4.92867323399e-3,
//
// and the tail |x| > r drawn by Marsaglia's exponential rejection.
//
// Why not <random>: std::normal_distribution costs ~20–30 ns a sample and the
// MCL update draws 16,000 of them; its output also differs between standard
// libraries. This generator is the same on every platform for a seed.
//
// A Rng is a value (copy = fork of the stream); not thread-safe, one per filter.
#ifndef FLATVPR_CORE_MCL_RANDOM_H_
#define FLATVPR_CORE_MCL_RANDOM_H_

#include <array>
#include <cstdint>

namespace flatvpr::mcl {
namespace internal {

// Layer edges x_i (x_0 = v / f(r), x_1 = r, …, x_256 = 0) and f(x_i).
struct ZigguratTables {
  static constexpr int kLayers = 256;
  std::array<double, kLayers + 1> x;
  std::array<double, kLayers + 1> f;
};
// Built once, immutable.
const ZigguratTables& GetZigguratTables();

}  // namespace internal

class Rng {
 public:
  explicit Rng(uint64_t seed);

  // 64 uniform random bits.
  uint64_t NextBits() {
    const uint64_t result = RotateLeft(state_[0] + state_[3], 23) + state_[0];
    const uint64_t shifted = state_[1] << 17;
    state_[2] ^= state_[0];
    state_[3] ^= state_[1];
    state_[1] ^= state_[2];
    state_[0] ^= state_[3];
    state_[2] ^= shifted;
    state_[3] = RotateLeft(state_[3], 45);
    return result;
  }

  // Uniform in [0, 1), 53 random bits.
  double Uniform() { return static_cast<double>(NextBits() >> 11) * 0x1.0p-53; }

  // Uniform in [low, high).
  double Uniform(double low, double high) { return low + (high - low) * Uniform(); }

  // Standard normal N(0, 1).
  double Normal() {
    const uint64_t bits = NextBits();
    const int layer = static_cast<int>(bits & 0xFF);
    // Bits 11..63 (disjoint from the layer's bits 0..7): u uniform in [−1, 1).
    const double u = static_cast<double>(bits >> 11) * 0x1.0p-52 - 1.0;
    const double z = u * tables_->x[layer];
    if (z < tables_->x[layer + 1] && z > -tables_->x[layer + 1]) return z;
    return NormalSlowPath(layer, z);
  }

 private:
  static uint64_t RotateLeft(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

  // The rare paths of Normal(): the tail and the wedges.
  double NormalSlowPath(int layer, double z);

  std::array<uint64_t, 4> state_;
  const internal::ZigguratTables* tables_;
};

}  // namespace flatvpr::mcl

#endif  // FLATVPR_CORE_MCL_RANDOM_H_
