// NumPy .npy files of 2-D float matrices: descriptor matrices in and out.
//
// Format (numpy.lib.format, NEP 1): the magic "\x93NUMPY", a major/minor
// version byte pair, a little-endian header length (uint16 for version 1.0,
// uint32 for 2.0 and 3.0), an ASCII Python-dict header with 'descr',
// 'fortran_order' and 'shape', then the raw C-order data.
//
// Read accepts versions 1.0, 2.0 and 3.0, dtypes '<f4' and '<f8' (float64 is
// converted to float32), C order, exactly 2 dimensions, finite values only.
// Write produces version 1.0, '<f4', C order. Thread-compatible.
#ifndef FLATVPR_CORE_IO_NPY_H_
#define FLATVPR_CORE_IO_NPY_H_

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/common/types.h"

namespace flatvpr::io {

// Reads the N x D matrix stored in the .npy file `path`.
// Errors (each message names the file and the problem):
//   NotFound         the file does not exist;
//   DataLoss         not an NPY file (wrong magic), unknown version, malformed
//                    header, data truncated or followed by extra bytes;
//   InvalidArgument  a valid NPY file whose content is not supported: a dtype
//                    other than '<f4'/'<f8' (ints, big-endian, ...),
//                    fortran_order True, not 2-D, or a NaN/Inf value (the
//                    message names the row and column), or a float64 value
//                    beyond float32 range.
absl::StatusOr<DescriptorMatrix> ReadNpyMatrix(const std::string& path);

// As ReadNpyMatrix, from the bytes of an NPY file held in memory; `name` is
// used in error messages in place of the path.
absl::StatusOr<DescriptorMatrix> ParseNpyMatrix(absl::string_view bytes, absl::string_view name);

// Returns the bytes of an NPY version 1.0 '<f4' C-order file holding `matrix`.
std::string EncodeNpyMatrix(const DescriptorMatrix& matrix);

// Writes `matrix` to `path` (atomically, see WriteFileBytesAtomic).
// Errors: those of WriteFileBytesAtomic.
absl::Status WriteNpyMatrix(const std::string& path, const DescriptorMatrix& matrix);

}  // namespace flatvpr::io

#endif  // FLATVPR_CORE_IO_NPY_H_
