#include "core/mcl/random.h"

#include <cmath>

namespace flatvpr::mcl {
namespace {

constexpr double kTailStart = 3.6541528853610088;  // r
constexpr double kLayerArea = 4.92867323399e-3;    // v

}  // namespace

namespace internal {
namespace {

ZigguratTables MakeZigguratTables() {
  ZigguratTables tables;
  constexpr int n = ZigguratTables::kLayers;
  const auto f = [](double x) { return std::exp(-0.5 * x * x); };
  tables.x[0] = kLayerArea / f(kTailStart);
  tables.x[1] = kTailStart;
  for (int i = 1; i < n - 1; ++i) {
    tables.x[i + 1] = std::sqrt(-2.0 * std::log(f(tables.x[i]) + kLayerArea / tables.x[i]));
  }
  // f(x_255) + v / x_255 is 1 up to rounding; the top edge is exactly 0.
  tables.x[n] = 0.0;
  for (int i = 0; i <= n; ++i) tables.f[i] = f(tables.x[i]);
  return tables;
}

}  // namespace

const ZigguratTables& GetZigguratTables() {
  static const ZigguratTables* const tables = new ZigguratTables(MakeZigguratTables());
  return *tables;
}

}  // namespace internal

Rng::Rng(uint64_t seed) : tables_(&internal::GetZigguratTables()) {
  // splitmix64 expands the seed; it never yields an all-zero xoshiro state.
  for (uint64_t& word : state_) {
    seed += 0x9E3779B97F4A7C15ULL;
    uint64_t z = seed;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    word = z ^ (z >> 31);
  }
}

double Rng::NormalSlowPath(int layer, double z) {
  while (true) {
    if (layer == 0) {
      // Tail beyond r: a = −ln(U₁)/r, b = −ln(U₂), accept when 2b ≥ a².
      double a = 0.0;
      double b = 0.0;
      do {
        a = -std::log(1.0 - Uniform()) / kTailStart;
        b = -std::log(1.0 - Uniform());
      } while (2.0 * b < a * a);
      return z > 0.0 ? kTailStart + a : -(kTailStart + a);
    }
    // Wedge of layer i: accept when a uniform height lies under f(z).
    const double y = tables_->f[layer] + Uniform() * (tables_->f[layer + 1] - tables_->f[layer]);
    if (y < std::exp(-0.5 * z * z)) return z;
    // Rejected: draw again from the start.
    const uint64_t bits = NextBits();
    layer = static_cast<int>(bits & 0xFF);
    z = (static_cast<double>(bits >> 11) * 0x1.0p-52 - 1.0) * tables_->x[layer];
    if (z < tables_->x[layer + 1] && z > -tables_->x[layer + 1]) return z;
  }
}

}  // namespace flatvpr::mcl
