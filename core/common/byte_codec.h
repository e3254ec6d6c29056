// Little-endian byte encoding shared by the project's binary file formats
// (the adapter file, the map file): a writer, a bounds-checked reader and the
// CRC-32 that seals each file. Integers and IEEE floats are written byte by
// byte, so the files do not depend on the host's endianness or struct layout.
//
// Not thread-safe; each writer/reader is used by one thread.
#ifndef FLATVPR_CORE_COMMON_BYTE_CODEC_H_
#define FLATVPR_CORE_COMMON_BYTE_CODEC_H_

#include <array>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

namespace flatvpr {
namespace internal {

constexpr std::array<uint32_t, 256> MakeCrc32Table() {
  std::array<uint32_t, 256> table{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int bit = 0; bit < 8; ++bit) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    table[i] = c;
  }
  return table;
}
inline constexpr std::array<uint32_t, 256> kCrc32Table = MakeCrc32Table();

}  // namespace internal

// CRC-32 (IEEE 802.3, reflected polynomial 0xEDB88320, as in zlib):
// Crc32("123456789") == 0xCBF43926.
inline uint32_t Crc32(std::string_view data) {
  uint32_t crc = 0xFFFFFFFFu;
  for (const char c : data) {
    crc = internal::kCrc32Table[(crc ^ static_cast<uint8_t>(c)) & 0xFFu] ^ (crc >> 8);
  }
  return crc ^ 0xFFFFFFFFu;
}

// Appends little-endian integers and IEEE floats to a byte string.
class ByteWriter {
 public:
  void Bytes(std::string_view data) { out_.append(data); }
  void U8(uint8_t v) { out_.push_back(static_cast<char>(v)); }
  void U32(uint32_t v) {
    for (int i = 0; i < 4; ++i) U8(static_cast<uint8_t>(v >> (8 * i)));
  }
  void U64(uint64_t v) {
    for (int i = 0; i < 8; ++i) U8(static_cast<uint8_t>(v >> (8 * i)));
  }
  void F32(float v) { U32(std::bit_cast<uint32_t>(v)); }
  void F64(double v) { U64(std::bit_cast<uint64_t>(v)); }
  // Overwrites 8 bytes at `offset` (e.g. a size field written before it was known).
  void PatchU64(size_t offset, uint64_t v) {
    for (int i = 0; i < 8; ++i) {
      out_[offset + i] = static_cast<char>(static_cast<uint8_t>(v >> (8 * i)));
    }
  }
  std::string& out() { return out_; }

 private:
  std::string out_;
};

// Bounds-checked little-endian reads over a byte view. Every failure is
// DataLoss naming `what` (e.g. "map file"), the field and the offset.
class ByteReader {
 public:
  ByteReader(std::string_view data, absl::string_view what) : data_(data), what_(what) {}

  size_t offset() const { return offset_; }
  size_t remaining() const { return data_.size() - offset_; }

  absl::Status Bytes(uint64_t n, absl::string_view field, std::string_view* out) {
    if (absl::Status s = Need(n, field); !s.ok()) return s;
    *out = data_.substr(offset_, static_cast<size_t>(n));
    offset_ += static_cast<size_t>(n);
    return absl::OkStatus();
  }
  absl::Status U8(absl::string_view field, uint8_t* out) {
    if (absl::Status s = Need(1, field); !s.ok()) return s;
    *out = static_cast<uint8_t>(Little(1));
    return absl::OkStatus();
  }
  absl::Status U32(absl::string_view field, uint32_t* out) {
    if (absl::Status s = Need(4, field); !s.ok()) return s;
    *out = static_cast<uint32_t>(Little(4));
    return absl::OkStatus();
  }
  absl::Status U64(absl::string_view field, uint64_t* out) {
    if (absl::Status s = Need(8, field); !s.ok()) return s;
    *out = Little(8);
    return absl::OkStatus();
  }
  absl::Status F64(absl::string_view field, double* out) {
    uint64_t bits = 0;
    if (absl::Status s = U64(field, &bits); !s.ok()) return s;
    *out = std::bit_cast<double>(bits);
    return absl::OkStatus();
  }
  // `n` floats; the caller has checked that 4·n bytes remain.
  void F32Unchecked(int64_t n, float* out) {
    for (int64_t k = 0; k < n; ++k) out[k] = std::bit_cast<float>(static_cast<uint32_t>(Little(4)));
  }

 private:
  uint64_t Little(int n) {
    uint64_t v = 0;
    for (int i = 0; i < n; ++i) {
      v |= static_cast<uint64_t>(static_cast<uint8_t>(data_[offset_ + i])) << (8 * i);
    }
    offset_ += n;
    return v;
  }
  absl::Status Need(uint64_t n, absl::string_view field) const {
    if (n > remaining()) {
      return absl::DataLossError(absl::StrCat(what_, " truncated while reading ", field,
                                              " at offset ", offset_, " (need ", n, " bytes, ",
                                              remaining(), " left)"));
    }
    return absl::OkStatus();
  }

  std::string_view data_;
  absl::string_view what_;
  size_t offset_ = 0;
};

}  // namespace flatvpr

#endif  // FLATVPR_CORE_COMMON_BYTE_CODEC_H_
