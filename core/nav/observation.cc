#include "core/nav/observation.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cstring>

#include "absl/strings/str_cat.h"

namespace flatvpr::nav {

absl::Status ObservationOptions::Validate() const {
  if (pca_dim < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("observation options: pca_dim must be >= 0, got ", pca_dim));
  }
  if (stack < 1 || stack > 64) {
    return absl::InvalidArgumentError(
        absl::StrCat("observation options: stack must be in [1, 64], got ", stack));
  }
  return absl::OkStatus();
}

ObservationEncoder::ObservationEncoder(const ObservationOptions& options, int descriptor_dim)
    : options_(options),
      descriptor_dim_(descriptor_dim),
      frame_dim_(options.pca_dim > 0 ? options.pca_dim : descriptor_dim) {}

absl::StatusOr<ObservationEncoder> ObservationEncoder::Fit(const DescriptorMatrix& training,
                                                           const ObservationOptions& options) {
  if (absl::Status status = options.Validate(); !status.ok()) return status;
  const int dim = static_cast<int>(training.cols());
  if (dim < 1) return absl::InvalidArgumentError("observation encoder: descriptors of dimension 0");
  if (!training.allFinite()) {
    return absl::InvalidArgumentError("observation encoder: a training value is not finite");
  }
  ObservationEncoder encoder(options, dim);
  if (options.pca_dim == 0) return encoder;
  if (options.pca_dim > dim || options.pca_dim > training.rows()) {
    return absl::InvalidArgumentError(absl::StrCat("observation encoder: pca_dim ", options.pca_dim,
                                                   " exceeds the descriptor dimension ", dim,
                                                   " or the ", training.rows(), " training rows"));
  }
  const Eigen::MatrixXd rows = training.cast<double>();
  const Eigen::RowVectorXd mean = rows.colwise().mean();
  const Eigen::MatrixXd centred = rows.rowwise() - mean;
  const Eigen::MatrixXd covariance =
      centred.transpose() * centred / std::max<Eigen::Index>(1, rows.rows() - 1);
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> solver(covariance);
  if (solver.info() != Eigen::Success) {
    return absl::FailedPreconditionError("observation encoder: the PCA did not converge");
  }
  // Eigenvalues ascending: the last pca_dim columns, largest first.
  Eigen::MatrixXd w(dim, options.pca_dim);
  for (int c = 0; c < options.pca_dim; ++c) {
    Eigen::VectorXd v = solver.eigenvectors().col(dim - 1 - c);
    Eigen::Index largest = 0;
    v.cwiseAbs().maxCoeff(&largest);
    if (v(largest) < 0.0) v = -v;
    w.col(c) = v;
  }
  encoder.mean_ = mean.cast<float>();
  encoder.projection_ = w.cast<float>();
  return encoder;
}

absl::StatusOr<DescriptorMatrix> ObservationEncoder::Encode(
    const DescriptorMatrix& descriptors) const {
  if (descriptors.cols() != descriptor_dim_) {
    return absl::InvalidArgumentError(absl::StrCat("observation encoder: descriptors of dimension ",
                                                   descriptors.cols(), ", expected ",
                                                   descriptor_dim_));
  }
  DescriptorMatrix encoded;
  if (projection_.size() > 0) {
    encoded = (descriptors.rowwise() - mean_) * projection_;
  } else {
    encoded = descriptors;
  }
  for (Eigen::Index r = 0; r < encoded.rows(); ++r) {
    const float norm = encoded.row(r).norm();
    if (norm > 0.0f) encoded.row(r) /= norm;
  }
  return encoded;
}

void ObservationEncoder::Stack(const DescriptorMatrix& encoded, const std::vector<int>& landings,
                               float* out) const {
  const int k = options_.stack;
  const int have = std::min<int>(k, static_cast<int>(landings.size()));
  std::fill(out, out + static_cast<size_t>(k - have) * frame_dim_, 0.0f);
  for (int j = 0; j < have; ++j) {
    const int frame = landings[landings.size() - have + j];
    std::memcpy(out + static_cast<size_t>(k - have + j) * frame_dim_, encoded.row(frame).data(),
                sizeof(float) * frame_dim_);
  }
}

}  // namespace flatvpr::nav
