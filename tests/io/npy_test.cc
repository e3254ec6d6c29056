#include "core/io/npy.h"

#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <limits>
#include <string>

#include "gtest/gtest.h"

namespace flatvpr::io {
namespace {

std::string TempPath(const std::string& name) {
  return (std::filesystem::path(::testing::TempDir()) / (name + "_" + std::to_string(::getpid())))
      .string();
}

// An NPY file with an arbitrary header dict and payload.
std::string MakeNpy(const std::string& dict, const std::string& payload, int major = 1) {
  std::string header = dict;
  const size_t prefix = major == 1 ? 10 : 12;
  while ((prefix + header.size() + 1) % 64 != 0) header.push_back(' ');
  header.push_back('\n');
  std::string bytes = "\x93NUMPY";
  bytes.push_back(static_cast<char>(major));
  bytes.push_back('\0');
  const size_t len = header.size();
  bytes.push_back(static_cast<char>(len & 0xff));
  bytes.push_back(static_cast<char>((len >> 8) & 0xff));
  if (major != 1) {
    bytes.push_back('\0');
    bytes.push_back('\0');
  }
  return bytes + header + payload;
}

template <typename T>
std::string Payload(std::initializer_list<T> values) {
  std::string out(values.size() * sizeof(T), '\0');
  size_t k = 0;
  for (const T v : values) std::memcpy(out.data() + sizeof(T) * k++, &v, sizeof(T));
  return out;
}

DescriptorMatrix Sample() {
  DescriptorMatrix m(3, 4);
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) m(r, c) = 0.25f * r - 0.5f * c + 1e-7f * (r * 4 + c);
  }
  return m;
}

TEST(Npy, WriteThenReadRoundTripsExactly) {
  const std::string path = TempPath("round_trip.npy");
  const DescriptorMatrix m = Sample();
  ASSERT_TRUE(WriteNpyMatrix(path, m).ok());
  absl::StatusOr<DescriptorMatrix> read = ReadNpyMatrix(path);
  ASSERT_TRUE(read.ok()) << read.status();
  ASSERT_EQ(read->rows(), 3);
  ASSERT_EQ(read->cols(), 4);
  EXPECT_EQ(std::memcmp(read->data(), m.data(), sizeof(float) * 12), 0);
  std::filesystem::remove(path);
}

TEST(Npy, EncodedFileHasVersion1HeaderAlignedTo64Bytes) {
  const std::string bytes = EncodeNpyMatrix(Sample());
  ASSERT_EQ(bytes.substr(0, 8), std::string("\x93NUMPY\x01\x00", 8));
  const size_t header_len = static_cast<uint8_t>(bytes[8]) | (static_cast<uint8_t>(bytes[9]) << 8);
  EXPECT_EQ((10 + header_len) % 64, 0u);
  const std::string dict = bytes.substr(10, header_len);
  EXPECT_NE(dict.find("'descr': '<f4'"), std::string::npos);
  EXPECT_NE(dict.find("'fortran_order': False"), std::string::npos);
  EXPECT_NE(dict.find("'shape': (3, 4)"), std::string::npos);
  EXPECT_EQ(dict.back(), '\n');
  EXPECT_EQ(bytes.size(), 10 + header_len + 12 * sizeof(float));
}

TEST(Npy, ReadsFloat64AsFloat32) {
  const std::string bytes = MakeNpy("{'descr': '<f8', 'fortran_order': False, 'shape': (2, 2), }",
                                    Payload<double>({1.5, -2.0, 0.125, 3.0}));
  absl::StatusOr<DescriptorMatrix> m = ParseNpyMatrix(bytes, "f8.npy");
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ((*m)(0, 0), 1.5f);
  EXPECT_EQ((*m)(0, 1), -2.0f);
  EXPECT_EQ((*m)(1, 0), 0.125f);
  EXPECT_EQ((*m)(1, 1), 3.0f);
}

TEST(Npy, ReadsVersion2HeaderAndDoubleQuotedKeys) {
  const std::string bytes = MakeNpy(R"({"descr": "<f4", "fortran_order": False, "shape": (1, 3)})",
                                    Payload<float>({1.0f, 2.0f, 3.0f}), /*major=*/2);
  absl::StatusOr<DescriptorMatrix> m = ParseNpyMatrix(bytes, "v2.npy");
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->cols(), 3);
  EXPECT_EQ((*m)(0, 2), 3.0f);
}

TEST(Npy, ReadsAnEmptyMatrix) {
  const std::string bytes =
      MakeNpy("{'descr': '<f4', 'fortran_order': False, 'shape': (0, 5), }", "");
  absl::StatusOr<DescriptorMatrix> m = ParseNpyMatrix(bytes, "empty.npy");
  ASSERT_TRUE(m.ok()) << m.status();
  EXPECT_EQ(m->rows(), 0);
  EXPECT_EQ(m->cols(), 5);
}

TEST(Npy, MissingFileIsNotFound) {
  const absl::Status status = ReadNpyMatrix("/nonexistent/dir/x.npy").status();
  EXPECT_EQ(status.code(), absl::StatusCode::kNotFound);
  EXPECT_NE(status.message().find("/nonexistent/dir/x.npy"), absl::string_view::npos);
}

TEST(Npy, WrongMagicIsDataLoss) {
  const absl::Status status = ParseNpyMatrix("PK\x03\x04 not numpy at all", "zip.npy").status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(status.message().find("zip.npy"), absl::string_view::npos);
}

TEST(Npy, UnknownVersionIsDataLoss) {
  std::string bytes = EncodeNpyMatrix(Sample());
  bytes[6] = 9;
  EXPECT_EQ(ParseNpyMatrix(bytes, "v9.npy").status().code(), absl::StatusCode::kDataLoss);
}

TEST(Npy, MalformedHeaderIsDataLoss) {
  const std::string bytes = MakeNpy("{'descr': '<f4', 'shape': (1, 1), }", Payload<float>({1.0f}));
  const absl::Status status = ParseNpyMatrix(bytes, "nofortran.npy").status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(status.message().find("fortran_order"), absl::string_view::npos);
}

TEST(Npy, IntegerDtypeIsInvalidArgument) {
  const std::string bytes = MakeNpy("{'descr': '<i4', 'fortran_order': False, 'shape': (1, 2), }",
                                    Payload<int32_t>({1, 2}));
  const absl::Status status = ParseNpyMatrix(bytes, "int.npy").status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("<i4"), absl::string_view::npos);
}

TEST(Npy, BigEndianDtypeIsInvalidArgument) {
  const std::string bytes = MakeNpy("{'descr': '>f4', 'fortran_order': False, 'shape': (1, 1), }",
                                    Payload<float>({1.0f}));
  EXPECT_EQ(ParseNpyMatrix(bytes, "be.npy").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(Npy, FortranOrderIsInvalidArgument) {
  const std::string bytes = MakeNpy("{'descr': '<f4', 'fortran_order': True, 'shape': (1, 2), }",
                                    Payload<float>({1.0f, 2.0f}));
  const absl::Status status = ParseNpyMatrix(bytes, "f.npy").status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("fortran_order"), absl::string_view::npos);
}

TEST(Npy, OneAndThreeDimensionalArraysAreInvalidArgument) {
  const std::string one = MakeNpy("{'descr': '<f4', 'fortran_order': False, 'shape': (3,), }",
                                  Payload<float>({1.0f, 2.0f, 3.0f}));
  EXPECT_EQ(ParseNpyMatrix(one, "1d.npy").status().code(), absl::StatusCode::kInvalidArgument);
  const std::string three = MakeNpy(
      "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 1, 1), }", Payload<float>({1.0f}));
  EXPECT_EQ(ParseNpyMatrix(three, "3d.npy").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(Npy, TruncatedDataIsDataLoss) {
  std::string bytes = EncodeNpyMatrix(Sample());
  bytes.resize(bytes.size() - 3);
  const absl::Status status = ParseNpyMatrix(bytes, "short.npy").status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(status.message().find("truncated"), absl::string_view::npos);
}

// Found by fuzz/npy_fuzz (fuzz/regressions/npy_fuzz/): 1073807362 ×
// 2147352580 = 2^61 + 8 float64 values are 2^64 + 64 bytes, which wrapped to
// 64 in size_t, so 64 data bytes passed the size check and the reader tried
// to allocate 2^63 bytes.
TEST(Npy, ShapeWhoseByteSizeOverflowsIsTruncatedNotAllocated) {
  const std::string bytes =
      MakeNpy("{'descr': '<f8', 'fortran_order': False, 'shape': (1073807362, 2147352580), }",
              std::string(64, '\0'));
  const absl::Status status = ParseNpyMatrix(bytes, "huge.npy").status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(status.message().find("truncated"), absl::string_view::npos) << status;
}

// Found by fuzz/npy_fuzz (a timeout): a (1516411477, 0) array holds no value,
// but the finiteness check walked its 1.5e9 empty rows one by one.
TEST(Npy, ManyRowsOfZeroColumnsParseAsAnEmptyMatrix) {
  const std::string bytes =
      MakeNpy("{'descr': '<f4', 'fortran_order': False, 'shape': (2147483647, 0), }", "");
  const absl::StatusOr<DescriptorMatrix> matrix = ParseNpyMatrix(bytes, "tall.npy");
  ASSERT_TRUE(matrix.ok()) << matrix.status();
  EXPECT_EQ(matrix->rows(), 2147483647);
  EXPECT_EQ(matrix->cols(), 0);
}

TEST(Npy, TrailingBytesAreDataLoss) {
  const std::string bytes = EncodeNpyMatrix(Sample()) + "xx";
  EXPECT_EQ(ParseNpyMatrix(bytes, "long.npy").status().code(), absl::StatusCode::kDataLoss);
}

TEST(Npy, NaNValueIsInvalidArgumentNamingTheRow) {
  DescriptorMatrix m = Sample();
  m(2, 1) = std::numeric_limits<float>::quiet_NaN();
  const absl::Status status = ParseNpyMatrix(EncodeNpyMatrix(m), "nan.npy").status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(status.message().find("row 2"), absl::string_view::npos) << status;
}

TEST(Npy, InfinityIsInvalidArgument) {
  DescriptorMatrix m = Sample();
  m(0, 3) = std::numeric_limits<float>::infinity();
  EXPECT_EQ(ParseNpyMatrix(EncodeNpyMatrix(m), "inf.npy").status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(Npy, Float64BeyondFloat32RangeIsInvalidArgument) {
  const std::string bytes = MakeNpy("{'descr': '<f8', 'fortran_order': False, 'shape': (1, 1), }",
                                    Payload<double>({1e300}));
  EXPECT_EQ(ParseNpyMatrix(bytes, "big.npy").status().code(), absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::io
