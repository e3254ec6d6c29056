// The FlatVPR training losses (paper §3, DESIGN.md §2), as functions of the
// adapter outputs Z (N × D, one row per frame of a minibatch) and, where the
// loss compares against the input, of the raw descriptors F (N × D).
//
//   L = α·L_flat + β·L_var + γ·L_keep + δ·L_tri
//
// Each loss function returns its *unweighted* value and, when `dloss_dz` is
// not null, ADDS `weight · dL/dZ` into it (so the terms of one batch
// accumulate into one matrix that is then handed to AdapterT::Backward).
// Values are accumulated in double whatever the Scalar; the functions are
// explicitly instantiated for float (training) and double (gradient tests).
//
// The minibatch structure (which rows are anchors of which interior frame,
// which pairs and triplets to use) is an input: the trainer samples it with a
// seeded RNG, so the losses themselves are deterministic pure functions.
//
// The gradient output is a non-deduced parameter, so `nullptr` may be passed.
//
// Thread-safety: the functions are reentrant; none allocates more than O(D)
// scratch memory.
#ifndef FLATVPR_CORE_LEARN_LOSSES_H_
#define FLATVPR_CORE_LEARN_LOSSES_H_

#include <type_traits>
#include <vector>

#include "absl/status/status.h"
#include "core/common/types.h"

namespace flatvpr::learn {

// Weights and hyper-parameters of the losses. Stored with every map (they are
// build parameters, DESIGN.md §2).
struct LossOptions {
  double flat_weight = 1.0;  // α: pullback flatness
  double var_weight = 0.1;   // β: variance preservation
  double keep_weight = 0.5;  // γ: cosine-structure keep
  // δ: triplet. The paper gives no value; 0.1 keeps the metric term an order
  // of magnitude below flatness so that it shapes, but does not dominate, Z.
  double triplet_weight = 0.1;

  double triplet_margin = 0.3;      // m, in squared-distance units of Z
  double positive_radius_m = 10.0;  // d_pos: p is within this of a (x, y)
  double negative_radius_m = 50.0;  // d_neg: n is beyond this from a (x, y)

  // Samples per minibatch drawn by the trainer (0 disables the sampled term).
  int keep_pairs_per_batch = 1024;
  int triplets_per_batch = 256;

  // ε added to both per-dimension variances in L_var (see VarianceLoss).
  double variance_epsilon = 1e-8;

  // OK when every weight is finite and ≥ 0, the margin finite and ≥ 0,
  // 0 ≤ d_pos < d_neg, sample counts ≥ 0 and ε > 0.
  absl::Status Validate() const;
};

// The value of each loss (unweighted) and the weighted total
// total = α·flat + β·var + γ·keep + δ·tri.
struct LossTerms {
  double flat = 0.0;
  double var = 0.0;
  double keep = 0.0;
  double tri = 0.0;
  double total = 0.0;
};

// One interior frame of an anchor segment: row `row` should lie at fraction
// `alpha` ∈ [0, 1] of the chord from row `anchor_a_row` to `anchor_b_row`.
struct FlatnessTarget {
  int row = 0;
  int anchor_a_row = 0;
  int anchor_b_row = 0;
  double alpha = 0.0;  // (s_t − s_A) / (s_B − s_A), by arc length
};

// A pair of rows for L_keep.
struct KeepPair {
  int i = 0;
  int j = 0;
};

// An (anchor, positive, negative) triple of rows for L_tri.
struct Triplet {
  int anchor = 0;
  int positive = 0;
  int negative = 0;
};

// Everything a minibatch's losses need besides Z and F.
struct LossBatch {
  std::vector<FlatnessTarget> flatness_targets;
  std::vector<KeepPair> keep_pairs;
  std::vector<Triplet> triplets;
};

// Pullback flatness (paper §3, DESIGN.md §2):
//   L_flat = (1/T) Σ_t ‖z_t − ((1 − α_t) z_A + α_t z_B)‖²
// over the T targets; 0 when there are none. Gradients flow into z_t, z_A
// and z_B. Row indices must be in range (DCHECKed).
template <typename Scalar>
double FlatnessLoss(const RowMatrix<Scalar>& z, const std::vector<FlatnessTarget>& targets,
                    double weight, std::type_identity_t<RowMatrix<Scalar>>* dloss_dz);

// Variance preservation: with population variances over the N rows,
//   σ_z[d] = sqrt(Var_i z_id + ε),  σ_f[d] = sqrt(Var_i f_id + ε),
//   L_var  = (1/D) Σ_d max(0, 1 − σ_z[d] / σ_f[d]).
// ε (LossOptions::variance_epsilon) keeps σ > 0, so a dimension that is
// constant in both F and Z gives ratio 1 and no penalty. The hinge is inactive
// when Z spreads at least as much as F (e.g. the identity adapter). Needs
// N ≥ 1; F is constant with respect to the adapter (no gradient).
template <typename Scalar>
double VarianceLoss(const RowMatrix<Scalar>& z, const RowMatrix<Scalar>& f, double epsilon,
                    double weight, std::type_identity_t<RowMatrix<Scalar>>* dloss_dz);

// Cosine keep:
//   L_keep = (1/P) Σ_(i,j) (cos(z_i, z_j) − cos(f_i, f_j))²,
//   cos(u, v) = u·v / (max(‖u‖, 1e-12) · max(‖v‖, 1e-12)).
// 0 when there are no pairs. Invariant to a positive rescaling of each row
// of Z (so Z = c·F gives 0).
template <typename Scalar>
double CosineKeepLoss(const RowMatrix<Scalar>& z, const RowMatrix<Scalar>& f,
                      const std::vector<KeepPair>& pairs, double weight,
                      std::type_identity_t<RowMatrix<Scalar>>* dloss_dz);

// Triplet (squared Euclidean distances in Z):
//   L_tri = (1/T) Σ max(0, ‖z_a − z_p‖² − ‖z_a − z_n‖² + m).
// 0 when there are no triplets. At the kink (argument exactly 0) the
// gradient is taken as 0.
template <typename Scalar>
double TripletLoss(const RowMatrix<Scalar>& z, const std::vector<Triplet>& triplets, double margin,
                   double weight, std::type_identity_t<RowMatrix<Scalar>>* dloss_dz);

// All four terms with the weights of `options`; adds dL/dZ of the weighted
// total into `dloss_dz` when not null. A term whose weight is 0 is still
// evaluated (for reporting) but adds no gradient. `z` and `f` must have the
// same shape.
template <typename Scalar>
LossTerms ComputeLosses(const RowMatrix<Scalar>& z, const RowMatrix<Scalar>& f,
                        const LossBatch& batch, const LossOptions& options,
                        std::type_identity_t<RowMatrix<Scalar>>* dloss_dz);

}  // namespace flatvpr::learn

#endif  // FLATVPR_CORE_LEARN_LOSSES_H_
