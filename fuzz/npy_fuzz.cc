// Fuzzes io::ParseNpyMatrix (core/io/npy.h). Invariants of an accepted input:
// every value is finite, and EncodeNpyMatrix of the result parses back to the
// same matrix, bit for bit.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>

#include "core/io/npy.h"
#include "fuzz/fuzz_util.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using flatvpr::DescriptorMatrix;
  const absl::StatusOr<DescriptorMatrix> matrix =
      flatvpr::io::ParseNpyMatrix(flatvpr::fuzz::AsText(data, size), "fuzz.npy");
  if (!matrix.ok()) return 0;
  // One pass over the values: Eigen's allFinite() walks every column of a
  // 0 x 1.5e9 matrix (found by this target: a 10 s timeout in the check itself).
  for (Eigen::Index i = 0; i < matrix->size(); ++i) {
    FLATVPR_FUZZ_CHECK(std::isfinite(matrix->data()[i]));
  }
  const std::string encoded = flatvpr::io::EncodeNpyMatrix(*matrix);
  const absl::StatusOr<DescriptorMatrix> again = flatvpr::io::ParseNpyMatrix(encoded, "again.npy");
  FLATVPR_FUZZ_CHECK(again.ok());
  FLATVPR_FUZZ_CHECK(again->rows() == matrix->rows() && again->cols() == matrix->cols());
  FLATVPR_FUZZ_CHECK(matrix->size() == 0 || std::memcmp(again->data(), matrix->data(),
                                                        matrix->size() * sizeof(float)) == 0);
  return 0;
}
