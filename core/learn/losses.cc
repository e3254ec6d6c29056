#include "core/learn/losses.h"

#include <algorithm>
#include <cassert>
#include <cmath>

#include "absl/strings/str_cat.h"

namespace flatvpr::learn {
namespace {

constexpr double kMinNorm = 1e-12;

bool FiniteNonNegative(double x) { return std::isfinite(x) && x >= 0.0; }

}  // namespace

absl::Status LossOptions::Validate() const {
  const std::pair<const char*, double> weights[] = {
      {"flat_weight", flat_weight},       {"var_weight", var_weight},
      {"keep_weight", keep_weight},       {"triplet_weight", triplet_weight},
      {"triplet_margin", triplet_margin}, {"positive_radius_m", positive_radius_m}};
  for (const auto& [name, value] : weights) {
    if (!FiniteNonNegative(value)) {
      return absl::InvalidArgumentError(
          absl::StrCat("LossOptions.", name, " must be finite and >= 0, got ", value));
    }
  }
  if (!std::isfinite(negative_radius_m) || negative_radius_m <= positive_radius_m) {
    return absl::InvalidArgumentError(
        absl::StrCat("LossOptions.negative_radius_m (", negative_radius_m,
                     ") must be finite and > positive_radius_m (", positive_radius_m, ")"));
  }
  if (keep_pairs_per_batch < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("LossOptions.keep_pairs_per_batch must be >= 0, got ", keep_pairs_per_batch));
  }
  if (triplets_per_batch < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("LossOptions.triplets_per_batch must be >= 0, got ", triplets_per_batch));
  }
  if (!std::isfinite(variance_epsilon) || variance_epsilon <= 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "LossOptions.variance_epsilon must be finite and > 0, got ", variance_epsilon));
  }
  return absl::OkStatus();
}

template <typename Scalar>
double FlatnessLoss(const RowMatrix<Scalar>& z, const std::vector<FlatnessTarget>& targets,
                    double weight, std::type_identity_t<RowMatrix<Scalar>>* dloss_dz) {
  if (targets.empty()) return 0.0;
  const int dim = static_cast<int>(z.cols());
  const double inv_count = 1.0 / static_cast<double>(targets.size());
  const Scalar grad_scale = static_cast<Scalar>(2.0 * weight * inv_count);
  // One D-vector of scratch, reused for every target.
  Eigen::Matrix<Scalar, 1, Eigen::Dynamic> residual(dim);
  double sum = 0.0;
  for (const FlatnessTarget& target : targets) {
    assert(target.row >= 0 && target.row < z.rows());
    assert(target.anchor_a_row >= 0 && target.anchor_a_row < z.rows());
    assert(target.anchor_b_row >= 0 && target.anchor_b_row < z.rows());
    const Scalar alpha = static_cast<Scalar>(target.alpha);
    residual.noalias() = z.row(target.row) - (Scalar(1) - alpha) * z.row(target.anchor_a_row) -
                         alpha * z.row(target.anchor_b_row);
    sum += static_cast<double>(residual.squaredNorm());
    if (dloss_dz != nullptr) {
      // d/dz_t = 2r, d/dz_A = −2(1−α)r, d/dz_B = −2αr (times weight/T).
      dloss_dz->row(target.row) += grad_scale * residual;
      dloss_dz->row(target.anchor_a_row) -= (grad_scale * (Scalar(1) - alpha)) * residual;
      dloss_dz->row(target.anchor_b_row) -= (grad_scale * alpha) * residual;
    }
  }
  return sum * inv_count;
}

template <typename Scalar>
double VarianceLoss(const RowMatrix<Scalar>& z, const RowMatrix<Scalar>& f, double epsilon,
                    double weight, std::type_identity_t<RowMatrix<Scalar>>* dloss_dz) {
  assert(z.rows() == f.rows() && z.cols() == f.cols());
  const Eigen::Index rows = z.rows();
  const Eigen::Index dim = z.cols();
  if (rows == 0 || dim == 0) return 0.0;
  const Scalar inv_rows = Scalar(1) / static_cast<Scalar>(rows);
  // Column statistics; the row-major data is walked row by row so that the
  // reductions vectorise over D.
  using RowVector = Eigen::Matrix<Scalar, 1, Eigen::Dynamic>;
  const RowVector mean_z = z.colwise().sum() * inv_rows;
  const RowVector mean_f = f.colwise().sum() * inv_rows;
  RowVector var_z = RowVector::Zero(dim);
  RowVector var_f = RowVector::Zero(dim);
  for (Eigen::Index i = 0; i < rows; ++i) {
    var_z += (z.row(i) - mean_z).cwiseAbs2();
    var_f += (f.row(i) - mean_f).cwiseAbs2();
  }
  const Scalar eps = static_cast<Scalar>(epsilon);
  const RowVector sigma_z = (var_z * inv_rows).array() + eps;
  const RowVector sigma_f = (var_f * inv_rows).array() + eps;
  double sum = 0.0;
  // coeff[d] = dL/dσ_z[d] · 1/(N σ_z[d]) for active dimensions, 0 otherwise.
  RowVector coeff = RowVector::Zero(dim);
  for (Eigen::Index d = 0; d < dim; ++d) {
    const Scalar sz = std::sqrt(sigma_z[d]);
    const Scalar sf = std::sqrt(sigma_f[d]);
    const Scalar hinge = Scalar(1) - sz / sf;
    if (hinge > Scalar(0)) {
      sum += static_cast<double>(hinge);
      coeff[d] = -static_cast<Scalar>(weight / static_cast<double>(dim)) / (sf * sz) * inv_rows;
    }
  }
  if (dloss_dz != nullptr) {
    // dσ_z[d]/dz_id = (z_id − μ_d) / (N σ_z[d]); the μ term sums to zero.
    for (Eigen::Index i = 0; i < rows; ++i) {
      dloss_dz->row(i).array() += coeff.array() * (z.row(i) - mean_z).array();
    }
  }
  return sum / static_cast<double>(dim);
}

template <typename Scalar>
double CosineKeepLoss(const RowMatrix<Scalar>& z, const RowMatrix<Scalar>& f,
                      const std::vector<KeepPair>& pairs, double weight,
                      std::type_identity_t<RowMatrix<Scalar>>* dloss_dz) {
  if (pairs.empty()) return 0.0;
  const double inv_count = 1.0 / static_cast<double>(pairs.size());
  double sum = 0.0;
  for (const KeepPair& pair : pairs) {
    assert(pair.i >= 0 && pair.i < z.rows() && pair.j >= 0 && pair.j < z.rows());
    const auto zi = z.row(pair.i);
    const auto zj = z.row(pair.j);
    const Scalar norm_zi = std::max(zi.norm(), static_cast<Scalar>(kMinNorm));
    const Scalar norm_zj = std::max(zj.norm(), static_cast<Scalar>(kMinNorm));
    const Scalar norm_fi = std::max(f.row(pair.i).norm(), static_cast<Scalar>(kMinNorm));
    const Scalar norm_fj = std::max(f.row(pair.j).norm(), static_cast<Scalar>(kMinNorm));
    const Scalar cos_z = zi.dot(zj) / (norm_zi * norm_zj);
    const Scalar cos_f = f.row(pair.i).dot(f.row(pair.j)) / (norm_fi * norm_fj);
    const Scalar diff = cos_z - cos_f;
    sum += static_cast<double>(diff * diff);
    if (dloss_dz != nullptr) {
      // ∂cos/∂z_i = z_j/(‖z_i‖‖z_j‖) − cos · z_i/‖z_i‖², symmetric for z_j.
      const Scalar g = static_cast<Scalar>(2.0 * weight * inv_count) * diff;
      const Scalar inv_norms = Scalar(1) / (norm_zi * norm_zj);
      // Read both rows before writing, in case i == j.
      const Eigen::Matrix<Scalar, 1, Eigen::Dynamic> grad_i =
          g * (inv_norms * zj - (cos_z / (norm_zi * norm_zi)) * zi);
      const Eigen::Matrix<Scalar, 1, Eigen::Dynamic> grad_j =
          g * (inv_norms * zi - (cos_z / (norm_zj * norm_zj)) * zj);
      dloss_dz->row(pair.i) += grad_i;
      dloss_dz->row(pair.j) += grad_j;
    }
  }
  return sum * inv_count;
}

template <typename Scalar>
double TripletLoss(const RowMatrix<Scalar>& z, const std::vector<Triplet>& triplets, double margin,
                   double weight, std::type_identity_t<RowMatrix<Scalar>>* dloss_dz) {
  if (triplets.empty()) return 0.0;
  const double inv_count = 1.0 / static_cast<double>(triplets.size());
  const Scalar grad_scale = static_cast<Scalar>(2.0 * weight * inv_count);
  double sum = 0.0;
  for (const Triplet& t : triplets) {
    assert(t.anchor >= 0 && t.anchor < z.rows());
    assert(t.positive >= 0 && t.positive < z.rows());
    assert(t.negative >= 0 && t.negative < z.rows());
    const double d_pos = static_cast<double>((z.row(t.anchor) - z.row(t.positive)).squaredNorm());
    const double d_neg = static_cast<double>((z.row(t.anchor) - z.row(t.negative)).squaredNorm());
    const double hinge = d_pos - d_neg + margin;
    if (hinge <= 0.0) continue;
    sum += hinge;
    if (dloss_dz != nullptr) {
      // ∂/∂z_a = 2(z_n − z_p), ∂/∂z_p = −2(z_a − z_p), ∂/∂z_n = 2(z_a − z_n).
      const Eigen::Matrix<Scalar, 1, Eigen::Dynamic> za = z.row(t.anchor);
      const Eigen::Matrix<Scalar, 1, Eigen::Dynamic> zp = z.row(t.positive);
      const Eigen::Matrix<Scalar, 1, Eigen::Dynamic> zn = z.row(t.negative);
      dloss_dz->row(t.anchor) += grad_scale * (zn - zp);
      dloss_dz->row(t.positive) -= grad_scale * (za - zp);
      dloss_dz->row(t.negative) += grad_scale * (za - zn);
    }
  }
  return sum * inv_count;
}

template <typename Scalar>
LossTerms ComputeLosses(const RowMatrix<Scalar>& z, const RowMatrix<Scalar>& f,
                        const LossBatch& batch, const LossOptions& options,
                        std::type_identity_t<RowMatrix<Scalar>>* dloss_dz) {
  assert(z.rows() == f.rows() && z.cols() == f.cols());
  assert(dloss_dz == nullptr || (dloss_dz->rows() == z.rows() && dloss_dz->cols() == z.cols()));
  auto grad_if = [dloss_dz](double weight) { return weight > 0.0 ? dloss_dz : nullptr; };
  LossTerms terms;
  terms.flat =
      FlatnessLoss(z, batch.flatness_targets, options.flat_weight, grad_if(options.flat_weight));
  terms.var =
      VarianceLoss(z, f, options.variance_epsilon, options.var_weight, grad_if(options.var_weight));
  terms.keep =
      CosineKeepLoss(z, f, batch.keep_pairs, options.keep_weight, grad_if(options.keep_weight));
  terms.tri = TripletLoss(z, batch.triplets, options.triplet_margin, options.triplet_weight,
                          grad_if(options.triplet_weight));
  terms.total = options.flat_weight * terms.flat + options.var_weight * terms.var +
                options.keep_weight * terms.keep + options.triplet_weight * terms.tri;
  return terms;
}

#define FLATVPR_INSTANTIATE_LOSSES(Scalar)                                                         \
  template double FlatnessLoss<Scalar>(                                                            \
      const RowMatrix<Scalar>&, const std::vector<FlatnessTarget>&, double, RowMatrix<Scalar>*);   \
  template double VarianceLoss<Scalar>(const RowMatrix<Scalar>&, const RowMatrix<Scalar>&, double, \
                                       double, RowMatrix<Scalar>*);                                \
  template double CosineKeepLoss<Scalar>(const RowMatrix<Scalar>&, const RowMatrix<Scalar>&,       \
                                         const std::vector<KeepPair>&, double,                     \
                                         RowMatrix<Scalar>*);                                      \
  template double TripletLoss<Scalar>(const RowMatrix<Scalar>&, const std::vector<Triplet>&,       \
                                      double, double, RowMatrix<Scalar>*);                         \
  template LossTerms ComputeLosses<Scalar>(const RowMatrix<Scalar>&, const RowMatrix<Scalar>&,     \
                                           const LossBatch&, const LossOptions&,                   \
                                           RowMatrix<Scalar>*);

FLATVPR_INSTANTIATE_LOSSES(float)
FLATVPR_INSTANTIATE_LOSSES(double)

#undef FLATVPR_INSTANTIATE_LOSSES

}  // namespace flatvpr::learn
