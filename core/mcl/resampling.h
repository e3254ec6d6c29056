// Resampling steps of the particle filter (DESIGN.md §6).
//
// Effective sample size of normalised weights w (Σ w_i = 1):
//
//   N_eff = 1 / Σ w_i²
//
// Low-variance systematic resampling (Thrun, Burgard & Fox, Probabilistic
// Robotics, Table 4.4): one offset u₀ ∈ [0, 1), pointers u_m = (u₀ + m)/M,
// m = 0 … M−1, sample m takes the particle i whose cumulative weight interval
// [W_{i−1}, W_i) contains u_m. Particle i gets ⌊M·w_i⌋ or ⌈M·w_i⌉ copies, and
// M·w_i in expectation over u₀ ~ U[0, 1).
//
// KLD sample count (Fox, "Adapting the Sample Size in Particle Filters Through
// KLD-Sampling", IJRR 2003, eq. 13): with k occupied histogram bins, the
// number of samples for which the K–L divergence between the sample-based
// and the true posterior is ≤ ε with probability 1 − δ is
//
//   n = (k − 1)/(2ε) · (1 − 2/(9(k − 1)) + sqrt(2/(9(k − 1)))·z_{1−δ})³
//
// (the Wilson–Hilferty approximation of the χ² quantile).
//
// Local kernel regularisation (a regularised particle filter: Musso, Oudjane
// & Le Gland, "Improving Regularised Particle Filters", 2001). A resampling
// copies particles; when the motion noise is small against the belief, the
// copies stay stacked and the cloud collapses onto a few ancestors, tighter
// than the posterior it samples (particle depletion). After a resampling the
// n equally weighted positions are binned on square cells of edge c; the
// n_loc positions in the 3×3 cells around a position's cell have a
// covariance Σ = L·Lᵀ, and the position moves by the kernel
//
//   x ← x + h·L·ξ,   ξ ~ N(0, I₂),   h = (4 / ((d + 2)·n_loc))^{1/(d+4)} = n_loc^{−1/6}
//
// (d = 2; Silverman's bandwidth), sampling the kernel density estimate of
// the belief instead of its stacked copies. Local, so that the modes of a
// multimodal cloud neither blur into one another nor take each other's
// scale; copies of one position with no other position near stay as they
// are. No shrinkage toward a local mean (Liu & West's): with local means
// that is a mean-shift step, which contracts every cloud it is repeated on.
// The kernel adds h²·Σ to the local covariance, n_loc^{−1/3} of it (8 % at
// 2,000 positions): the price of the smoothing, paid at each resampling.
#ifndef FLATVPR_CORE_MCL_RESAMPLING_H_
#define FLATVPR_CORE_MCL_RESAMPLING_H_

#include <vector>

#include "absl/types/span.h"
#include "core/mcl/random.h"

namespace flatvpr::mcl {

// N_eff of normalised weights; 0 for an empty span.
double EffectiveSampleSize(absl::Span<const double> normalized_weights);

// Systematic resampling of `num_samples` particle indices (ascending) into
// *indices (resized) from normalised weights, with offset u₀ = `offset` ∈ [0, 1)
// (the caller draws it). Rounding in the cumulative sum never yields an index
// past the last particle of non-zero weight. Preconditions (asserted): weights
// non-empty, non-negative, summing to 1 up to rounding; num_samples ≥ 0.
void SystematicResample(absl::Span<const double> normalized_weights, int num_samples, double offset,
                        std::vector<int>* indices);

// Fox's n for `num_occupied_bins` = k, `epsilon` = ε > 0 and the standard
// normal upper quantile `z_quantile` = z_{1−δ}; rounded up. 1 when k ≤ 1.
int KldSampleCount(int num_occupied_bins, double epsilon, double z_quantile);

// Regularises positions (x_m[i], y_m[i]) in place as above, cell edge
// `cell_m` > 0, drawing ξ from *rng. `x_m` and `y_m` have one size.
void RegularizeLocally(double cell_m, Rng* rng, std::vector<double>* x_m,
                       std::vector<double>* y_m);

}  // namespace flatvpr::mcl

#endif  // FLATVPR_CORE_MCL_RESAMPLING_H_
