// The observation of the learned navigation policies (DESIGN.md §8, issue 16):
// the adapted descriptor of each landing frame, projected to pca_dim
// dimensions by a PCA fitted on the training session (0: no projection) and
// L2-normalised, stacked over the last K landings, oldest first (K·pca_dim
// values; the paper: 256 and K = 3, 768). Before the episode has K landings
// the missing older slots are zero.
//
// PCA: x ↦ Wᵀ(x − μ), μ the training rows' mean and W the eigenvectors of
// their covariance with the pca_dim largest eigenvalues (Eigen's
// SelfAdjointEigenSolver; each column's sign fixed so that its largest
// entry is positive, so the projection does not depend on the solver's
// choice of sign).
//
// A value; Encode and Stack are const and thread-safe.
#ifndef FLATVPR_CORE_NAV_OBSERVATION_H_
#define FLATVPR_CORE_NAV_OBSERVATION_H_

#include <Eigen/Core>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"

namespace flatvpr::nav {

struct ObservationOptions {
  // Dimensions after the PCA; 0 keeps the descriptor as it is.
  int pca_dim = 256;
  // K: landings stacked.
  int stack = 3;

  // InvalidArgument naming the field out of range.
  absl::Status Validate() const;
};

class ObservationEncoder {
 public:
  // Fits the PCA on `training` (one adapted descriptor per row).
  // InvalidArgument for invalid options, pca_dim above the descriptor
  // dimension or above the number of rows, or a non-finite value.
  static absl::StatusOr<ObservationEncoder> Fit(const DescriptorMatrix& training,
                                                const ObservationOptions& options = {});

  // Each row of `descriptors` projected and L2-normalised (a zero row stays
  // zero). InvalidArgument for a wrong dimension.
  absl::StatusOr<DescriptorMatrix> Encode(const DescriptorMatrix& descriptors) const;

  // The stacked observation of the last K of `landings` (frames, rows of
  // `encoded`), into out[0 .. observation_dim()).
  void Stack(const DescriptorMatrix& encoded, const std::vector<int>& landings, float* out) const;

  int descriptor_dim() const { return descriptor_dim_; }
  int frame_dim() const { return frame_dim_; }
  int observation_dim() const { return frame_dim_ * options_.stack; }
  const ObservationOptions& options() const { return options_; }

 private:
  ObservationEncoder(const ObservationOptions& options, int descriptor_dim);

  ObservationOptions options_;
  int descriptor_dim_ = 0;
  int frame_dim_ = 0;
  Eigen::RowVectorXf mean_;
  Eigen::MatrixXf projection_;  // D × pca_dim (empty without PCA)
};

}  // namespace flatvpr::nav

#endif  // FLATVPR_CORE_NAV_OBSERVATION_H_
