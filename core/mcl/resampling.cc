#include "core/mcl/resampling.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdint>
#include <limits>

#include "core/mcl/plane_cells.h"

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

namespace {

// Sums of positions relative to a reference point (rx, ry).
struct Moments {
  double rx = 0.0, ry = 0.0;
  double n = 0.0, sx = 0.0, sy = 0.0, sxx = 0.0, sxy = 0.0, syy = 0.0;
  // Adds `o`'s sums, moved to this reference.
  void Add(const Moments& o) {
    const double dx = o.rx - rx, dy = o.ry - ry;
    sxx += o.sxx + 2.0 * dx * o.sx + o.n * dx * dx;
    syy += o.syy + 2.0 * dy * o.sy + o.n * dy * dy;
    sxy += o.sxy + dx * o.sy + dy * o.sx + o.n * dx * dy;
    sx += o.sx + o.n * dx;
    sy += o.sy + o.n * dy;
    n += o.n;
  }
};

}  // namespace

void RegularizeLocally(double cell_m, Rng* rng, std::vector<double>* x_m,
                       std::vector<double>* y_m) {
  assert(cell_m > 0.0 && x_m->size() == y_m->size());
  const int n = static_cast<int>(x_m->size());
  if (n < 2) return;
  std::vector<double>& x = *x_m;
  std::vector<double>& y = *y_m;
  const double inv_cell = 1.0 / cell_m;
  std::vector<uint64_t> key(n);
  for (int i = 0; i < n; ++i) {
    key[i] = CellKeyOf(x[i], y[i], inv_cell);
  }
  std::vector<uint64_t> cells = key;
  std::sort(cells.begin(), cells.end());
  cells.erase(std::unique(cells.begin(), cells.end()), cells.end());
  const auto cell_of = [&](uint64_t k) {
    const auto it = std::lower_bound(cells.begin(), cells.end(), k);
    return it != cells.end() && *it == k ? static_cast<int>(it - cells.begin()) : -1;
  };
  // Each cell's sums about its first position (exact zeros for copies of one).
  std::vector<int> cell(n);
  std::vector<Moments> own(cells.size());
  for (int i = 0; i < n; ++i) {
    cell[i] = cell_of(key[i]);
    Moments& m = own[cell[i]];
    if (m.n == 0.0) m.rx = x[i], m.ry = y[i];
    const double dx = x[i] - m.rx, dy = y[i] - m.ry;
    m.n += 1.0, m.sx += dx, m.sy += dy, m.sxx += dx * dx, m.sxy += dx * dy, m.syy += dy * dy;
  }
  // Per cell, h·L of its 3×3 neighbourhood (L the Cholesky factor of the
  // covariance; zero when that is zero).
  struct Kernel {
    double l00 = 0.0, l10 = 0.0, l11 = 0.0;
  };
  std::vector<Kernel> kernel(cells.size());
  for (size_t c = 0; c < cells.size(); ++c) {
    const int64_t ix = CellX(cells[c]);
    const int64_t iy = CellY(cells[c]);
    Moments m;
    m.rx = own[c].rx, m.ry = own[c].ry;
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        const int other = cell_of(CellKey(ix + dx, iy + dy));
        if (other >= 0) m.Add(own[other]);
      }
    }
    const double mx = m.sx / m.n, my = m.sy / m.n;
    const double cxx = std::max(0.0, m.sxx / m.n - mx * mx);
    const double cyy = std::max(0.0, m.syy / m.n - my * my);
    const double cxy = m.sxy / m.n - mx * my;
    if (cxx + cyy <= 0.0) continue;
    const double h = std::pow(m.n, -1.0 / 6.0);
    const double l00 = std::sqrt(cxx);
    const double l10 = l00 > 0.0 ? cxy / l00 : 0.0;
    const double l11 = std::sqrt(std::max(0.0, cyy - l10 * l10));
    kernel[c] = {h * l00, h * l10, h * l11};
  }
  for (int i = 0; i < n; ++i) {
    const Kernel& k = kernel[cell[i]];
    if (k.l00 == 0.0 && k.l11 == 0.0) continue;
    const double xi0 = rng->Normal();
    const double xi1 = rng->Normal();
    x[i] += k.l00 * xi0;
    y[i] += k.l10 * xi0 + k.l11 * xi1;
  }
}

}  // namespace flatvpr::mcl
