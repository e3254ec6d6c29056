#include "core/mcl/resampling.h"

#include <cassert>
#include <cmath>
#include <limits>

namespace flatvpr::mcl {

double EffectiveSampleSize(absl::Span<const double> normalized_weights) {
  double sum_sq = 0.0;
  for (const double w : normalized_weights) sum_sq += w * w;
  return sum_sq > 0.0 ? 1.0 / sum_sq : 0.0;
}

void SystematicResample(absl::Span<const double> normalized_weights, int num_samples, double offset,
                        std::vector<int>* indices) {
  assert(!normalized_weights.empty());
  assert(num_samples >= 0);
  assert(offset >= 0.0 && offset < 1.0);
  const int num_particles = static_cast<int>(normalized_weights.size());
  int last_positive = num_particles - 1;
  while (last_positive > 0 && normalized_weights[last_positive] <= 0.0) --last_positive;
  indices->resize(num_samples);
  const double step = 1.0 / num_samples;
  int i = 0;
  double cumulative = normalized_weights[0];
  for (int m = 0; m < num_samples; ++m) {
    const double pointer = (offset + m) * step;
    while (pointer >= cumulative && i < last_positive) {
      ++i;
      cumulative += normalized_weights[i];
    }
    (*indices)[m] = i;
  }
}

int KldSampleCount(int num_occupied_bins, double epsilon, double z_quantile) {
  if (num_occupied_bins <= 1) return 1;
  const double k_minus_one = num_occupied_bins - 1;
  const double a = 2.0 / (9.0 * k_minus_one);
  const double b = 1.0 - a + std::sqrt(a) * z_quantile;
  const double n = std::ceil(k_minus_one / (2.0 * epsilon) * b * b * b);
  if (n >= static_cast<double>(std::numeric_limits<int>::max())) {
    return std::numeric_limits<int>::max();
  }
  return static_cast<int>(n);
}

}  // namespace flatvpr::mcl
