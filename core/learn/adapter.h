// The FlatVPR residual adapter (paper §3, DESIGN.md §2):
//
//   z = f + α_res · Net(f)
//   Net = Linear(D,H) → LayerNorm → GELU → Linear(H,H) → LayerNorm → GELU → Linear(H,D)
//
// GELU is the exact (erf) form, LayerNorm uses ε = 1e-5 with a learned gain
// and bias (PyTorch's defaults). Weights use PyTorch's default Linear init
// (uniform ±1/sqrt(fan_in)); the last Linear's weights are then scaled by
// `last_layer_init_scale` so the adapter starts near the identity.
//
// Templated on the scalar so that gradients can be checked in double; the
// service and the trainer use `Adapter` (float).
//
// Thread-safety: const methods are safe to call concurrently; the training
// entry points write only to the caller's Workspace / Gradients.
#ifndef FLATVPR_CORE_LEARN_ADAPTER_H_
#define FLATVPR_CORE_LEARN_ADAPTER_H_

#include <cstdint>
#include <functional>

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

  Matrix w1;  // H × D
  Vector b1;  // H
  Vector ln1_gain, ln1_bias;  // H
  Matrix w2;  // H × H
  Vector b2;  // H
  Vector ln2_gain, ln2_bias;  // H
  Matrix w3;  // D × H
  Vector b3;  // D

  // Total number of scalars.
  int64_t NumScalars() const;
  // Visits every tensor in a fixed order (the order of the file format and of
  // the optimizer state): name, pointer to the first scalar, scalar count.
  void ForEach(const std::function<void(const char* name, Scalar* data, int64_t size)>& visit);
  void ForEach(const std::function<void(const char* name, const Scalar* data, int64_t size)>& visit) const;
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
  struct Workspace;

  // A freshly initialised adapter; the same seed gives the same weights.
  static AdapterT Initialize(const AdapterConfig& config, uint64_t seed);
  // The identity map z = f (no network): the paper's raw-feature baseline.
  static AdapterT Identity(int descriptor_dim);
  // An adapter with the given parameters (shapes must match the config).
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

  // The same adapter in another precision.
  template <typename Other>
  AdapterT<Other> Cast() const;

 private:
  AdapterConfig config_;
  Params params_;
  bool is_identity_ = false;
};

using Adapter = AdapterT<float>;
using AdapterD = AdapterT<double>;

}  // namespace flatvpr::learn

#endif  // FLATVPR_CORE_LEARN_ADAPTER_H_
