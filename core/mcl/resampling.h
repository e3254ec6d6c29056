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
#ifndef FLATVPR_CORE_MCL_RESAMPLING_H_
#define FLATVPR_CORE_MCL_RESAMPLING_H_

#include <vector>

#include "absl/types/span.h"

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

}  // namespace flatvpr::mcl

#endif  // FLATVPR_CORE_MCL_RESAMPLING_H_
