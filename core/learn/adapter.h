// The FlatVPR residual adapter (paper §3, DESIGN.md §2):
//
//   z = f + α_res · Net(f)
//   Net = Linear(D,H) → LayerNorm → GELU → Linear(H,H) → LayerNorm → GELU → Linear(H,D)
//
// GELU is the exact (erf) form, LayerNorm uses ε = 1e-5 with a learned gain
// and bias (PyTorch's defaults). Weights use PyTorch's default Linear init
// (weights and biases uniform ±1/sqrt(fan_in), drawn from std::mt19937_64
// seeded by the caller); the last Linear's weights (not its bias) are then
// scaled by `last_layer_init_scale` so the adapter starts near the identity:
// z ≈ f + α_res·b3 with ‖α_res·b3‖ ≈ α_res·sqrt(D/(3H)).
// In float, erf is Eigen's vectorised rational approximation (a few ulp;
// measured in tests/learn/adapter_test.cc); in double it is std::erf.
//
// Templated on the scalar so that gradients can be checked in double; the
// service and the trainer use `Adapter` (float).
//
// Backward (hand-written, checked against central differences in
// tests/learn/adapter_test.cc). With a = xW^T + b, LayerNorm x̂ = (a − μ)·r,
// r = 1/sqrt(σ² + ε), y = γ⊙x̂ + β, g = GELU(y) = y·Φ(y):
//   dy = dg ⊙ (Φ(y) + y·φ(y))
//   dγ = Σ_rows dy ⊙ x̂,  dβ = Σ_rows dy
//   da = r · (d − mean(d) − x̂ · mean(d ⊙ x̂)),  d = dy ⊙ γ
//   dW = daᵀ·x,  db = Σ_rows da,  dx = da·W
// Batches are row-major N × D, so every Linear is one GEMM over the batch.
//
// Thread-safety: const methods are safe to call concurrently; the training
// entry points write only to the caller's Workspace / Gradients. A batch's
// GEMMs (Eigen) and element-wise passes use OpenMP threads; results are
// deterministic for a given thread count. Inputs must be N × descriptor_dim
// and gradients shaped like the params (checked; a violation aborts).
#ifndef FLATVPR_CORE_LEARN_ADAPTER_H_
#define FLATVPR_CORE_LEARN_ADAPTER_H_

#include <cstdint>
#include <functional>
#include <utility>

#include "absl/status/status.h"
#include "core/common/types.h"

namespace flatvpr::learn {

// Architecture of the adapter. Stored with every adapter and map.
struct AdapterConfig {
  int descriptor_dim = 384;             // D: the foundation model's descriptor size
  int hidden_dim = 512;                 // H
  double residual_scale = 0.1;          // α_res
  double last_layer_init_scale = 0.01;  // scale of the last Linear's initial weights

  absl::Status Validate() const;
};

// Learnable parameters. Linear weights are (out × in), as in PyTorch.
template <typename Scalar>
struct AdapterParamsT {
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;

  Matrix w1;                  // H × D
  Vector b1;                  // H
  Vector ln1_gain, ln1_bias;  // H
  Matrix w2;                  // H × H
  Vector b2;                  // H
  Vector ln2_gain, ln2_bias;  // H
  Matrix w3;                  // D × H
  Vector b3;                  // D

  // Total number of scalars.
  int64_t NumScalars() const;
  // Visits every tensor in a fixed order (the order of the file format and of
  // the optimizer state): name, pointer to the first scalar, scalar count.
  void ForEach(const std::function<void(const char* name, Scalar* data, int64_t size)>& visit);
  void ForEach(
      const std::function<void(const char* name, const Scalar* data, int64_t size)>& visit) const;
  // True when every tensor has the shape `config` asks for.
  bool HasShapeOf(const AdapterConfig& config) const;
  // All tensors zero, shaped for `config`.
  static AdapterParamsT Zero(const AdapterConfig& config);
};

template <typename Scalar>
class AdapterT {
 public:
  using Params = AdapterParamsT<Scalar>;
  using Gradients = AdapterParamsT<Scalar>;
  using Matrix = RowMatrix<Scalar>;  // N × D, a descriptor per row
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;

  // Intermediate activations of a training forward pass, reused by Backward.
  // Keep one per thread; reusing it across batches avoids reallocation.
  // Defined below the class.
  struct Workspace;

  // A freshly initialised adapter; the same seed gives the same weights.
  static AdapterT Initialize(const AdapterConfig& config, uint64_t seed);
  // The identity map z = f (no network): the paper's raw-feature baseline.
  static AdapterT Identity(int descriptor_dim);
  // An adapter with the given parameters. The config must be valid and the
  // shapes must match it (checked: a violation aborts).
  static AdapterT FromParams(const AdapterConfig& config, Params params);

  bool is_identity() const { return is_identity_; }
  const AdapterConfig& config() const { return config_; }
  int descriptor_dim() const { return config_.descriptor_dim; }
  const Params& params() const { return params_; }
  Params& mutable_params() { return params_; }

  // z for a batch (N × D → N × D) and for one descriptor.
  Matrix Forward(const Matrix& f) const;
  Vector Forward(const Vector& f) const;

  // Training pass: z = Forward(f), keeping what Backward needs in `workspace`.
  void ForwardTrain(const Matrix& f, Matrix* z, Workspace* workspace) const;
  // Given dL/dz (N × D) for the batch of the last ForwardTrain with this
  // workspace, *adds* dL/dθ to `grads` (so several batches can accumulate).
  void Backward(const Workspace& workspace, const Matrix& dloss_dz, Gradients* grads) const;
  // As above, and also writes dL/df (N × D) to `dloss_df` when it is not null
  // (one more GEMM).
  void Backward(const Workspace& workspace, const Matrix& dloss_dz, Gradients* grads,
                Matrix* dloss_df) const;

  // The same adapter in another precision.
  template <typename Other>
  AdapterT<Other> Cast() const;

 private:
  // The forward pass without saving the input (Forward uses it directly).
  void ForwardImpl(const Matrix& f, Matrix* z, Workspace* workspace) const;

  AdapterConfig config_;
  Params params_;
  bool is_identity_ = false;
};

template <typename Scalar>
struct AdapterT<Scalar>::Workspace {
  // Saved by ForwardTrain for Backward (N = rows of the batch).
  Matrix input;         // N × D, a copy of f
  Matrix xhat1, gelu1;  // N × H: first LayerNorm's normalised input, first GELU's output
  Vector rstd1;         // N: 1/sqrt(σ² + ε) of the first LayerNorm per row
  Matrix xhat2, gelu2;  // N × H: the same for the second block
  Vector rstd2;         // N
  // Scratch of Backward: mutable because a Workspace is used by one thread at
  // a time and Backward reads the saved activations through a const reference.
  mutable Matrix scratch_a, scratch_b;  // N × H
};

template <typename Scalar>
template <typename Other>
AdapterT<Other> AdapterT<Scalar>::Cast() const {
  if (is_identity_) return AdapterT<Other>::Identity(config_.descriptor_dim);
  AdapterParamsT<Other> other;
  other.w1 = params_.w1.template cast<Other>();
  other.b1 = params_.b1.template cast<Other>();
  other.ln1_gain = params_.ln1_gain.template cast<Other>();
  other.ln1_bias = params_.ln1_bias.template cast<Other>();
  other.w2 = params_.w2.template cast<Other>();
  other.b2 = params_.b2.template cast<Other>();
  other.ln2_gain = params_.ln2_gain.template cast<Other>();
  other.ln2_bias = params_.ln2_bias.template cast<Other>();
  other.w3 = params_.w3.template cast<Other>();
  other.b3 = params_.b3.template cast<Other>();
  return AdapterT<Other>::FromParams(config_, std::move(other));
}

using Adapter = AdapterT<float>;
using AdapterD = AdapterT<double>;

}  // namespace flatvpr::learn

#endif  // FLATVPR_CORE_LEARN_ADAPTER_H_
