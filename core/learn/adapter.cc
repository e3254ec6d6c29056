#include "core/learn/adapter.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <numbers>
#include <random>
#include <unsupported/Eigen/SpecialFunctions>

#include "absl/strings/str_cat.h"

namespace flatvpr::learn {
namespace {

// Aborts on a broken invariant of the caller's code (not on bad data: that
// is validated before it reaches the adapter).
#define FLATVPR_ADAPTER_CHECK(condition, message)                                            \
  do {                                                                                       \
    if (!(condition)) {                                                                      \
      std::fprintf(stderr, "%s:%d: check failed: %s (%s)\n", __FILE__, __LINE__, #condition, \
                   message);                                                                 \
      std::abort();                                                                          \
    }                                                                                        \
  } while (0)

constexpr double kLayerNormEpsilon = 1e-5;
constexpr int kMaxDim = 1 << 16;
// Rows below which the element-wise passes stay on the calling thread.
constexpr int kMinRowsForThreads = 64;

// Uniform in [-bound, bound) from the top 53 bits of the generator, so that
// the weights depend only on the seed (not on the standard library's
// distribution implementation) and are the same for float and double.
double UniformSymmetric(std::mt19937_64& rng, double bound) {
  const double unit = static_cast<double>(rng() >> 11) * 0x1.0p-53;
  return bound * (2.0 * unit - 1.0);
}

template <typename Matrix>
void FillUniform(std::mt19937_64& rng, double bound, Matrix* m) {
  // Row by row, as PyTorch fills an (out × in) weight.
  for (Eigen::Index r = 0; r < m->rows(); ++r) {
    for (Eigen::Index c = 0; c < m->cols(); ++c) {
      (*m)(r, c) = static_cast<typename Matrix::Scalar>(UniformSymmetric(rng, bound));
    }
  }
}

template <typename Scalar>
using RowArray = Eigen::Map<Eigen::Array<Scalar, 1, Eigen::Dynamic>>;
template <typename Scalar>
using ConstRowArray = Eigen::Map<const Eigen::Array<Scalar, 1, Eigen::Dynamic>>;

template <typename Scalar>
RowArray<Scalar> RowOf(RowMatrix<Scalar>& m, Eigen::Index r) {
  return RowArray<Scalar>(m.data() + r * m.cols(), m.cols());
}
template <typename Scalar>
ConstRowArray<Scalar> RowOf(const RowMatrix<Scalar>& m, Eigen::Index r) {
  return ConstRowArray<Scalar>(m.data() + r * m.cols(), m.cols());
}

// acc += Σ_rows m (a fixed order, so results do not depend on threads).
template <typename Scalar>
void AddColumnSums(const RowMatrix<Scalar>& m, Scalar scale,
                   Eigen::Matrix<Scalar, Eigen::Dynamic, 1>* acc) {
  Eigen::Array<Scalar, 1, Eigen::Dynamic> sum =
      Eigen::Array<Scalar, 1, Eigen::Dynamic>::Zero(m.cols());
  for (Eigen::Index r = 0; r < m.rows(); ++r) sum += RowOf(m, r);
  acc->array() += scale * sum.transpose();
}

// One block's element-wise forward, in place on `a_to_xhat` (which holds
// x·Wᵀ on entry and x̂ on exit):
//   a = x·Wᵀ + b,  x̂ = (a − μ)·r,  y = γ⊙x̂ + β,  g = GELU(y) = ½·y·(1 + erf(y/√2)).
// GELU uses Eigen's erf: std::erf in double, a rational approximation
// accurate to a few ulp in float (tests/learn/adapter_test.cc measures it).
template <typename Scalar>
void LayerNormGeluForward(const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& linear_bias,
                          const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& gain,
                          const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& bias,
                          RowMatrix<Scalar>* a_to_xhat,
                          Eigen::Matrix<Scalar, Eigen::Dynamic, 1>* rstd, RowMatrix<Scalar>* gelu) {
  const Eigen::Index rows = a_to_xhat->rows();
  const Eigen::Index width = a_to_xhat->cols();
  gelu->resize(rows, width);
  rstd->resize(rows);
  const Scalar inv_width = Scalar(1) / static_cast<Scalar>(width);
  const Scalar inv_sqrt2 = static_cast<Scalar>(1.0 / std::numbers::sqrt2);
  const auto b = linear_bias.array().transpose();
  const auto gamma = gain.array().transpose();
  const auto beta = bias.array().transpose();
#pragma omp parallel for schedule(static) if (rows >= kMinRowsForThreads)
  for (Eigen::Index r = 0; r < rows; ++r) {
    RowArray<Scalar> x = RowOf(*a_to_xhat, r);
    x += b;
    const Scalar mean = x.sum() * inv_width;
    x -= mean;
    const Scalar variance = x.square().sum() * inv_width;
    const Scalar inv_std = Scalar(1) / std::sqrt(variance + static_cast<Scalar>(kLayerNormEpsilon));
    x *= inv_std;
    (*rstd)(r) = inv_std;
    RowArray<Scalar> g = RowOf(*gelu, r);
    g = x * gamma + beta;  // y
    g = Scalar(0.5) * g * (Scalar(1) + (g * inv_sqrt2).erf());
  }
}

// The backward of LayerNormGeluForward. On entry `d` holds dL/dg; on exit it
// holds dL/da. Adds dγ, dβ and the linear bias's gradient.
template <typename Scalar>
void LayerNormGeluBackward(const RowMatrix<Scalar>& xhat,
                           const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& rstd,
                           const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& gain,
                           const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>& bias,
                           RowMatrix<Scalar>* d, Eigen::Matrix<Scalar, Eigen::Dynamic, 1>* d_gain,
                           Eigen::Matrix<Scalar, Eigen::Dynamic, 1>* d_bias,
                           Eigen::Matrix<Scalar, Eigen::Dynamic, 1>* d_linear_bias) {
  const Eigen::Index rows = xhat.rows();
  const Eigen::Index width = xhat.cols();
  const Scalar inv_width = Scalar(1) / static_cast<Scalar>(width);
  const Scalar inv_sqrt2 = static_cast<Scalar>(1.0 / std::numbers::sqrt2);
  const Scalar inv_sqrt_2pi = static_cast<Scalar>(std::numbers::inv_sqrtpi / std::numbers::sqrt2);
  const auto gamma = gain.array().transpose();
  const auto beta = bias.array().transpose();
  // dy = dg ⊙ (Φ(y) + y·φ(y)), in place.
#pragma omp parallel for schedule(static) if (rows >= kMinRowsForThreads)
  for (Eigen::Index r = 0; r < rows; ++r) {
    RowArray<Scalar> dy = RowOf(*d, r);
    const auto y = RowOf(xhat, r) * gamma + beta;
    dy *= Scalar(0.5) * (Scalar(1) + (y * inv_sqrt2).erf()) +
          y * inv_sqrt_2pi * (Scalar(-0.5) * y.square()).exp();
  }
  {
    Eigen::Array<Scalar, 1, Eigen::Dynamic> sum_dy_xhat =
        Eigen::Array<Scalar, 1, Eigen::Dynamic>::Zero(width);
    Eigen::Array<Scalar, 1, Eigen::Dynamic> sum_dy =
        Eigen::Array<Scalar, 1, Eigen::Dynamic>::Zero(width);
    for (Eigen::Index r = 0; r < rows; ++r) {
      const auto dy = RowOf(std::as_const(*d), r);
      sum_dy_xhat += dy * RowOf(xhat, r);
      sum_dy += dy;
    }
    d_gain->array() += sum_dy_xhat.transpose();
    d_bias->array() += sum_dy.transpose();
  }
  // da = r·(dx̂ − mean(dx̂) − x̂·mean(dx̂ ⊙ x̂)), dx̂ = dy ⊙ γ, in place.
#pragma omp parallel for schedule(static) if (rows >= kMinRowsForThreads)
  for (Eigen::Index r = 0; r < rows; ++r) {
    RowArray<Scalar> dx = RowOf(*d, r);
    const auto x = RowOf(xhat, r);
    dx *= gamma;
    const Scalar mean_dx = dx.sum() * inv_width;
    const Scalar mean_dx_x = (dx * x).sum() * inv_width;
    dx = rstd(r) * (dx - mean_dx - x * mean_dx_x);
  }
  AddColumnSums(std::as_const(*d), Scalar(1), d_linear_bias);
}

}  // namespace

absl::Status AdapterConfig::Validate() const {
  if (descriptor_dim <= 0 || descriptor_dim > kMaxDim) {
    return absl::InvalidArgumentError(absl::StrCat("AdapterConfig.descriptor_dim must be in [1, ",
                                                   kMaxDim, "], got ", descriptor_dim));
  }
  if (hidden_dim <= 0 || hidden_dim > kMaxDim) {
    return absl::InvalidArgumentError(
        absl::StrCat("AdapterConfig.hidden_dim must be in [1, ", kMaxDim, "], got ", hidden_dim));
  }
  if (!std::isfinite(residual_scale) || residual_scale <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("AdapterConfig.residual_scale must be finite and > 0, got ", residual_scale));
  }
  if (!std::isfinite(last_layer_init_scale) || last_layer_init_scale < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("AdapterConfig.last_layer_init_scale must be finite and >= 0, got ",
                     last_layer_init_scale));
  }
  return absl::OkStatus();
}

// ---------------------------------------------------------------------------
// AdapterParamsT

template <typename Scalar>
int64_t AdapterParamsT<Scalar>::NumScalars() const {
  int64_t total = 0;
  ForEach([&total](const char*, const Scalar*, int64_t size) { total += size; });
  return total;
}

template <typename Scalar>
void AdapterParamsT<Scalar>::ForEach(
    const std::function<void(const char* name, Scalar* data, int64_t size)>& visit) {
  visit("w1", w1.data(), w1.size());
  visit("b1", b1.data(), b1.size());
  visit("ln1_gain", ln1_gain.data(), ln1_gain.size());
  visit("ln1_bias", ln1_bias.data(), ln1_bias.size());
  visit("w2", w2.data(), w2.size());
  visit("b2", b2.data(), b2.size());
  visit("ln2_gain", ln2_gain.data(), ln2_gain.size());
  visit("ln2_bias", ln2_bias.data(), ln2_bias.size());
  visit("w3", w3.data(), w3.size());
  visit("b3", b3.data(), b3.size());
}

template <typename Scalar>
void AdapterParamsT<Scalar>::ForEach(
    const std::function<void(const char* name, const Scalar* data, int64_t size)>& visit) const {
  const_cast<AdapterParamsT*>(this)->ForEach(
      [&visit](const char* name, Scalar* data, int64_t size) { visit(name, data, size); });
}

template <typename Scalar>
bool AdapterParamsT<Scalar>::HasShapeOf(const AdapterConfig& config) const {
  const Eigen::Index d = config.descriptor_dim;
  const Eigen::Index h = config.hidden_dim;
  return w1.rows() == h && w1.cols() == d && b1.size() == h && ln1_gain.size() == h &&
         ln1_bias.size() == h && w2.rows() == h && w2.cols() == h && b2.size() == h &&
         ln2_gain.size() == h && ln2_bias.size() == h && w3.rows() == d && w3.cols() == h &&
         b3.size() == d;
}

template <typename Scalar>
AdapterParamsT<Scalar> AdapterParamsT<Scalar>::Zero(const AdapterConfig& config) {
  const Eigen::Index d = config.descriptor_dim;
  const Eigen::Index h = config.hidden_dim;
  AdapterParamsT p;
  p.w1 = Matrix::Zero(h, d);
  p.b1 = Vector::Zero(h);
  p.ln1_gain = Vector::Zero(h);
  p.ln1_bias = Vector::Zero(h);
  p.w2 = Matrix::Zero(h, h);
  p.b2 = Vector::Zero(h);
  p.ln2_gain = Vector::Zero(h);
  p.ln2_bias = Vector::Zero(h);
  p.w3 = Matrix::Zero(d, h);
  p.b3 = Vector::Zero(d);
  return p;
}

// ---------------------------------------------------------------------------
// AdapterT

template <typename Scalar>
AdapterT<Scalar> AdapterT<Scalar>::Initialize(const AdapterConfig& config, uint64_t seed) {
  const absl::Status valid = config.Validate();
  FLATVPR_ADAPTER_CHECK(valid.ok(), std::string(valid.message()).c_str());
  std::mt19937_64 rng(seed);
  Params p = Params::Zero(config);
  // PyTorch's nn.Linear default: weights and biases U(±1/sqrt(fan_in)).
  const double bound_in = 1.0 / std::sqrt(static_cast<double>(config.descriptor_dim));
  const double bound_hidden = 1.0 / std::sqrt(static_cast<double>(config.hidden_dim));
  FillUniform(rng, bound_in, &p.w1);
  FillUniform(rng, bound_in, &p.b1);
  FillUniform(rng, bound_hidden, &p.w2);
  FillUniform(rng, bound_hidden, &p.b2);
  FillUniform(rng, bound_hidden, &p.w3);
  FillUniform(rng, bound_hidden, &p.b3);
  p.w3 *= static_cast<Scalar>(config.last_layer_init_scale);
  p.ln1_gain.setOnes();
  p.ln2_gain.setOnes();
  return FromParams(config, std::move(p));
}

template <typename Scalar>
AdapterT<Scalar> AdapterT<Scalar>::Identity(int descriptor_dim) {
  FLATVPR_ADAPTER_CHECK(descriptor_dim > 0 && descriptor_dim <= kMaxDim,
                        "descriptor_dim out of range");
  AdapterT adapter;
  adapter.config_.descriptor_dim = descriptor_dim;
  adapter.is_identity_ = true;
  return adapter;
}

template <typename Scalar>
AdapterT<Scalar> AdapterT<Scalar>::FromParams(const AdapterConfig& config, Params params) {
  const absl::Status valid = config.Validate();
  FLATVPR_ADAPTER_CHECK(valid.ok(), std::string(valid.message()).c_str());
  FLATVPR_ADAPTER_CHECK(params.HasShapeOf(config), "parameter shapes do not match the config");
  AdapterT adapter;
  adapter.config_ = config;
  adapter.params_ = std::move(params);
  return adapter;
}

template <typename Scalar>
typename AdapterT<Scalar>::Matrix AdapterT<Scalar>::Forward(const Matrix& f) const {
  if (is_identity_) return f;
  Matrix z;
  Workspace workspace;
  ForwardImpl(f, &z, &workspace);
  return z;
}

template <typename Scalar>
typename AdapterT<Scalar>::Vector AdapterT<Scalar>::Forward(const Vector& f) const {
  if (is_identity_) return f;
  const Matrix row = f.transpose();
  return Forward(row).row(0).transpose();
}

template <typename Scalar>
void AdapterT<Scalar>::ForwardTrain(const Matrix& f, Matrix* z, Workspace* workspace) const {
  FLATVPR_ADAPTER_CHECK(f.cols() == config_.descriptor_dim, "input width != descriptor_dim");
  if (is_identity_) {
    *z = f;
    return;
  }
  workspace->input = f;
  ForwardImpl(f, z, workspace);
}

template <typename Scalar>
void AdapterT<Scalar>::ForwardImpl(const Matrix& f, Matrix* z, Workspace* workspace) const {
  FLATVPR_ADAPTER_CHECK(f.cols() == config_.descriptor_dim, "input width != descriptor_dim");
  Workspace& ws = *workspace;
  const Params& p = params_;
  ws.xhat1.resize(f.rows(), config_.hidden_dim);
  ws.xhat1.noalias() = f * p.w1.transpose();
  LayerNormGeluForward(p.b1, p.ln1_gain, p.ln1_bias, &ws.xhat1, &ws.rstd1, &ws.gelu1);
  ws.xhat2.resize(f.rows(), config_.hidden_dim);
  ws.xhat2.noalias() = ws.gelu1 * p.w2.transpose();
  LayerNormGeluForward(p.b2, p.ln2_gain, p.ln2_bias, &ws.xhat2, &ws.rstd2, &ws.gelu2);
  // z = f + α·(g2·W3ᵀ + b3)
  const Scalar alpha = static_cast<Scalar>(config_.residual_scale);
  *z = f;
  z->rowwise() += alpha * p.b3.transpose();
  z->noalias() += alpha * ws.gelu2 * p.w3.transpose();
}

template <typename Scalar>
void AdapterT<Scalar>::Backward(const Workspace& workspace, const Matrix& dloss_dz,
                                Gradients* grads) const {
  Backward(workspace, dloss_dz, grads, nullptr);
}

template <typename Scalar>
void AdapterT<Scalar>::Backward(const Workspace& workspace, const Matrix& dloss_dz,
                                Gradients* grads, Matrix* dloss_df) const {
  if (is_identity_) {
    if (dloss_df != nullptr) *dloss_df = dloss_dz;
    return;
  }
  const Workspace& ws = workspace;
  FLATVPR_ADAPTER_CHECK(
      dloss_dz.rows() == ws.input.rows() && dloss_dz.cols() == config_.descriptor_dim,
      "dloss_dz does not match the last ForwardTrain batch");
  FLATVPR_ADAPTER_CHECK(grads->HasShapeOf(config_), "gradient shapes do not match the config");
  const Params& p = params_;
  const Scalar alpha = static_cast<Scalar>(config_.residual_scale);
  // Last Linear, with the residual scale folded into the GEMMs.
  grads->w3.noalias() += alpha * dloss_dz.transpose() * ws.gelu2;
  AddColumnSums(dloss_dz, alpha, &grads->b3);
  Matrix& d2 = ws.scratch_a;
  d2.resize(dloss_dz.rows(), config_.hidden_dim);
  d2.noalias() = alpha * dloss_dz * p.w3;
  LayerNormGeluBackward(ws.xhat2, ws.rstd2, p.ln2_gain, p.ln2_bias, &d2, &grads->ln2_gain,
                        &grads->ln2_bias, &grads->b2);
  grads->w2.noalias() += d2.transpose() * ws.gelu1;
  Matrix& d1 = ws.scratch_b;
  d1.resize(dloss_dz.rows(), config_.hidden_dim);
  d1.noalias() = d2 * p.w2;
  LayerNormGeluBackward(ws.xhat1, ws.rstd1, p.ln1_gain, p.ln1_bias, &d1, &grads->ln1_gain,
                        &grads->ln1_bias, &grads->b1);
  grads->w1.noalias() += d1.transpose() * ws.input;
  if (dloss_df != nullptr) {
    *dloss_df = dloss_dz;
    dloss_df->noalias() += d1 * p.w1;
  }
}

template struct AdapterParamsT<float>;
template struct AdapterParamsT<double>;
template class AdapterT<float>;
template class AdapterT<double>;

}  // namespace flatvpr::learn
