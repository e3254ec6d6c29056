// Helpers shared by the libFuzzer targets of fuzz/ (not a library: each
// target includes this header).
//
// A target's only oracle is "no crash, no sanitizer report, no hang", plus
// the invariants it states with FLATVPR_FUZZ_CHECK; a failed check prints the
// condition and aborts, which libFuzzer reports as a crash and saves the input.
#ifndef FLATVPR_FUZZ_FUZZ_UTIL_H_
#define FLATVPR_FUZZ_FUZZ_UTIL_H_

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <string_view>

#include "absl/strings/string_view.h"
#include "core/common/byte_codec.h"

#define FLATVPR_FUZZ_CHECK(condition)                                                             \
  do {                                                                                            \
    if (!(condition)) {                                                                           \
      std::fprintf(stderr, "%s:%d: fuzz invariant failed: %s\n", __FILE__, __LINE__, #condition); \
      std::abort();                                                                               \
    }                                                                                             \
  } while (false)

namespace flatvpr::fuzz {

// The input as bytes for the binary codecs (std::string_view) and as text
// for the io readers (absl::string_view, a distinct type in Debian's Abseil).
inline std::string_view AsView(const uint8_t* data, size_t size) {
  return std::string_view(reinterpret_cast<const char*>(data), size);
}
inline absl::string_view AsText(const uint8_t* data, size_t size) {
  return absl::string_view(reinterpret_cast<const char*>(data), size);
}

// True when the two doubles have the same bits (so NaN == NaN, 0 != -0).
inline bool SameBits(double a, double b) { return std::memcmp(&a, &b, sizeof(a)) == 0; }

// The project's binary files (the adapter file, the map file) keep the total
// size as a u64 at offset 12 and a CRC-32 of everything before it in the last
// 4 bytes. Returns `bytes` with both fields rewritten to match, so that the
// fuzzer's mutations reach the fields behind the checksum; inputs too short
// to hold both fields are returned unchanged.
inline std::string SealSizeAndChecksum(std::string_view bytes) {
  constexpr size_t kTotalSizeOffset = 12;
  constexpr size_t kChecksumBytes = 4;
  std::string sealed(bytes);
  if (sealed.size() < kTotalSizeOffset + 8 + kChecksumBytes) return sealed;
  const uint64_t size = sealed.size();
  for (int i = 0; i < 8; ++i) {
    sealed[kTotalSizeOffset + i] = static_cast<char>(static_cast<uint8_t>(size >> (8 * i)));
  }
  const size_t body = sealed.size() - kChecksumBytes;
  const uint32_t crc = Crc32(std::string_view(sealed).substr(0, body));
  for (int i = 0; i < 4; ++i) {
    sealed[body + i] = static_cast<char>(static_cast<uint8_t>(crc >> (8 * i)));
  }
  return sealed;
}

}  // namespace flatvpr::fuzz

#endif  // FLATVPR_FUZZ_FUZZ_UTIL_H_
