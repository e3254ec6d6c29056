#include "core/io/npy.h"

#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/common/status_macros.h"
#include "core/io/binary_file.h"

namespace flatvpr::io {
namespace {

static_assert(std::endian::native == std::endian::little,
              "the NPY reader copies little-endian data directly");

constexpr absl::string_view kMagic = "\x93NUMPY";

// The parsed dictionary of an NPY header.
struct NpyHeader {
  std::string descr;
  bool fortran_order = false;
  std::vector<int64_t> shape;
};

// Returns the text after `'key':` in `dict`, with leading blanks removed, or
// an empty view when the key is absent.
absl::string_view ValueAfterKey(absl::string_view dict, absl::string_view key) {
  for (const char quote : {'\'', '"'}) {
    const std::string quoted = absl::StrCat(std::string(1, quote), key, std::string(1, quote));
    const size_t at = dict.find(quoted);
    if (at == absl::string_view::npos) continue;
    absl::string_view rest = dict.substr(at + quoted.size());
    rest = absl::StripLeadingAsciiWhitespace(rest);
    if (rest.empty() || rest.front() != ':') return {};
    return absl::StripLeadingAsciiWhitespace(rest.substr(1));
  }
  return {};
}

absl::StatusOr<NpyHeader> ParseHeaderDict(absl::string_view dict, absl::string_view name) {
  auto malformed = [&](absl::string_view what) {
    return absl::DataLossError(absl::StrCat("NPY file '", name, "': malformed header (", what,
                                            "): ", absl::StripAsciiWhitespace(dict)));
  };
  NpyHeader header;
  absl::string_view descr = ValueAfterKey(dict, "descr");
  if (descr.empty() || (descr.front() != '\'' && descr.front() != '"')) {
    return malformed("no 'descr' string");
  }
  const size_t descr_end = descr.find(descr.front(), 1);
  if (descr_end == absl::string_view::npos) return malformed("unterminated 'descr'");
  header.descr = std::string(descr.substr(1, descr_end - 1));

  absl::string_view fortran = ValueAfterKey(dict, "fortran_order");
  if (absl::StartsWith(fortran, "True")) {
    header.fortran_order = true;
  } else if (absl::StartsWith(fortran, "False")) {
    header.fortran_order = false;
  } else {
    return malformed("no 'fortran_order' boolean");
  }

  absl::string_view shape = ValueAfterKey(dict, "shape");
  if (shape.empty() || shape.front() != '(') return malformed("no 'shape' tuple");
  const size_t shape_end = shape.find(')');
  if (shape_end == absl::string_view::npos) return malformed("unterminated 'shape'");
  for (absl::string_view item :
       absl::StrSplit(shape.substr(1, shape_end - 1), ',', absl::SkipWhitespace())) {
    int64_t extent = 0;
    if (!absl::SimpleAtoi(absl::StripAsciiWhitespace(item), &extent) || extent < 0) {
      return malformed("bad shape entry");
    }
    header.shape.push_back(extent);
  }
  return header;
}

}  // namespace

absl::StatusOr<DescriptorMatrix> ParseNpyMatrix(absl::string_view bytes, absl::string_view name) {
  if (bytes.size() < kMagic.size() + 2 || bytes.substr(0, kMagic.size()) != kMagic) {
    return absl::DataLossError(
        absl::StrCat("'", name, "' is not an NPY file (missing the \\x93NUMPY magic)"));
  }
  const auto major = static_cast<uint8_t>(bytes[6]);
  const auto minor = static_cast<uint8_t>(bytes[7]);
  size_t header_len = 0;
  size_t prefix = 0;
  if (major == 1 && minor == 0) {
    if (bytes.size() < 10)
      return absl::DataLossError(absl::StrCat("NPY file '", name, "': truncated header"));
    header_len =
        static_cast<uint8_t>(bytes[8]) | (static_cast<size_t>(static_cast<uint8_t>(bytes[9])) << 8);
    prefix = 10;
  } else if ((major == 2 || major == 3) && minor == 0) {
    if (bytes.size() < 12)
      return absl::DataLossError(absl::StrCat("NPY file '", name, "': truncated header"));
    for (int i = 0; i < 4; ++i) {
      header_len |= static_cast<size_t>(static_cast<uint8_t>(bytes[8 + i])) << (8 * i);
    }
    prefix = 12;
  } else {
    return absl::DataLossError(
        absl::StrCat("NPY file '", name, "': unsupported format version ", major, ".", minor));
  }
  if (bytes.size() < prefix + header_len) {
    return absl::DataLossError(absl::StrCat("NPY file '", name, "': truncated header"));
  }
  FLATVPR_ASSIGN_OR_RETURN(NpyHeader header,
                           ParseHeaderDict(bytes.substr(prefix, header_len), name));

  size_t item_size = 0;
  if (header.descr == "<f4") {
    item_size = 4;
  } else if (header.descr == "<f8") {
    item_size = 8;
  } else {
    return absl::InvalidArgumentError(
        absl::StrCat("NPY file '", name, "': unsupported dtype '", header.descr,
                     "' (only little-endian float32 '<f4' and float64 '<f8' are read)"));
  }
  if (header.fortran_order) {
    return absl::InvalidArgumentError(absl::StrCat(
        "NPY file '", name, "': fortran_order True is not supported (save in C order)"));
  }
  if (header.shape.size() != 2) {
    return absl::InvalidArgumentError(absl::StrCat(
        "NPY file '", name, "': expected a 2-D array, got ", header.shape.size(), " dimension(s)"));
  }
  const int64_t rows = header.shape[0];
  const int64_t cols = header.shape[1];
  if (rows > std::numeric_limits<int32_t>::max() || cols > std::numeric_limits<int32_t>::max()) {
    return absl::InvalidArgumentError(absl::StrCat("NPY file '", name, "': shape too large"));
  }
  // Both extents are below 2^31, so `count` fits in 64 bits but count *
  // item_size may not: compare in values, so that a shape whose byte size
  // wraps around cannot pass for a small file.
  const size_t count = static_cast<size_t>(rows) * static_cast<size_t>(cols);
  const absl::string_view data = bytes.substr(prefix + header_len);
  if (data.size() / item_size < count) {
    return absl::DataLossError(absl::StrCat("NPY file '", name, "': data truncated: expected ",
                                            count, " values of ", item_size, " bytes for shape (",
                                            rows, ", ", cols, "), found ", data.size(), " bytes"));
  }
  if (data.size() > count * item_size) {
    return absl::DataLossError(absl::StrCat("NPY file '", name,
                                            "': ", data.size() - count * item_size,
                                            " unexpected bytes after the data"));
  }

  DescriptorMatrix matrix(rows, cols);
  if (item_size == 4) {
    if (count > 0) std::memcpy(matrix.data(), data.data(), count * 4);
  } else {
    for (size_t i = 0; i < count; ++i) {
      double value;
      std::memcpy(&value, data.data() + 8 * i, 8);
      const bool in_range =
          !std::isfinite(value) || std::fabs(value) <= std::numeric_limits<float>::max();
      if (!in_range) {
        return absl::InvalidArgumentError(absl::StrCat("NPY file '", name, "': row ", i / cols,
                                                       " column ", i % cols, " value ", value,
                                                       " exceeds the float32 range"));
      }
      matrix.data()[i] = static_cast<float>(value);
    }
  }
  // One pass over the values, not over rows × columns: a shape like
  // (2^31 - 1, 0) holds no value but would take 2^31 empty row iterations.
  const size_t row_length = static_cast<size_t>(cols);
  for (size_t i = 0; i < count; ++i) {
    const float value = matrix.data()[i];
    if (!std::isfinite(value)) {
      return absl::InvalidArgumentError(absl::StrCat("NPY file '", name, "': row ", i / row_length,
                                                     " column ", i % row_length, " is not finite (",
                                                     value, ")"));
    }
  }
  return matrix;
}

absl::StatusOr<DescriptorMatrix> ReadNpyMatrix(const std::string& path) {
  FLATVPR_ASSIGN_OR_RETURN(const std::string bytes, ReadFileBytes(path));
  return ParseNpyMatrix(bytes, path);
}

std::string EncodeNpyMatrix(const DescriptorMatrix& matrix) {
  std::string dict = absl::StrCat("{'descr': '<f4', 'fortran_order': False, 'shape': (",
                                  matrix.rows(), ", ", matrix.cols(), "), }");
  // Pad with spaces so that the data starts on a 64-byte boundary; the header
  // ends with a newline (numpy.lib.format, version 1.0).
  const size_t unpadded = kMagic.size() + 4 + dict.size() + 1;
  dict.append((64 - unpadded % 64) % 64, ' ');
  dict.push_back('\n');
  std::string bytes(kMagic);
  bytes.push_back('\x01');
  bytes.push_back('\x00');
  bytes.push_back(static_cast<char>(dict.size() & 0xff));
  bytes.push_back(static_cast<char>((dict.size() >> 8) & 0xff));
  bytes += dict;
  const size_t data_bytes = static_cast<size_t>(matrix.size()) * sizeof(float);
  const size_t offset = bytes.size();
  bytes.resize(offset + data_bytes);
  if (data_bytes > 0) std::memcpy(bytes.data() + offset, matrix.data(), data_bytes);
  return bytes;
}

absl::Status WriteNpyMatrix(const std::string& path, const DescriptorMatrix& matrix) {
  return WriteFileBytesAtomic(path, EncodeNpyMatrix(matrix));
}

}  // namespace flatvpr::io
