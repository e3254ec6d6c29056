// Fuzzes map::DecodeMapFile (core/map/map_codec.h), on the input as given and
// on the input with its total-size field and CRC-32 rewritten to match (so
// that mutations reach the records behind the checksum). Invariants of an
// accepted input:
//   * EncodeMapFile of the result decodes, and encodes to the same bytes
//     again (decode∘encode is the identity on decoded values);
//   * the version matches what the file can hold: float16 anchors from
//     version 2, a metric other than L2 from version 3, coded knots exactly
//     in version 4;
//   * a canonical input (the version EncodeMapFile writes for its contents:
//     4 coded, else 3 cosine, else 2 float16, else 1) re-encodes to exactly
//     its own bytes.
// The embedded adapter blob, opaque to the map codec, is fed to
// learn::DecodeAdapter as its consumers do (any status).
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "core/common/float16.h"
#include "core/learn/adapter_codec.h"
#include "core/map/map_codec.h"
#include "fuzz/fuzz_util.h"

namespace {

using flatvpr::map::MapFileContents;

void DecodeAndCheck(std::string_view bytes) {
  const absl::StatusOr<MapFileContents> decoded = flatvpr::map::DecodeMapFile(bytes);
  if (!decoded.ok()) return;
  const uint32_t version = static_cast<uint8_t>(bytes[8]) |
                           static_cast<uint32_t>(static_cast<uint8_t>(bytes[9])) << 8 |
                           static_cast<uint32_t>(static_cast<uint8_t>(bytes[10])) << 16 |
                           static_cast<uint32_t>(static_cast<uint8_t>(bytes[11])) << 24;
  const bool float16 = decoded->anchor_storage == flatvpr::FloatStorage::kFloat16;
  const bool cosine = decoded->metric == flatvpr::map::Metric::kCosine;
  const bool coded = decoded->coded.has_value();
  FLATVPR_FUZZ_CHECK(version >= 1 && version <= 4);
  FLATVPR_FUZZ_CHECK(version >= 2 || !float16);
  FLATVPR_FUZZ_CHECK(version >= 3 || !cosine);
  FLATVPR_FUZZ_CHECK(coded == (version == 4));

  const uint32_t canonical_version = coded ? 4u : cosine ? 3u : float16 ? 2u : 1u;
  const std::string encoded = flatvpr::map::EncodeMapFile(*decoded);
  if (version == canonical_version) FLATVPR_FUZZ_CHECK(encoded == bytes);
  const absl::StatusOr<MapFileContents> again = flatvpr::map::DecodeMapFile(encoded);
  FLATVPR_FUZZ_CHECK(again.ok());
  FLATVPR_FUZZ_CHECK(again->anchor_storage == decoded->anchor_storage);
  FLATVPR_FUZZ_CHECK(flatvpr::map::EncodeMapFile(*again) == encoded);

  if (!decoded->adapter_bytes.empty()) {
    (void)flatvpr::learn::DecodeAdapter(decoded->adapter_bytes,
                                        decoded->sparse_map.descriptor_dim());
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view bytes = flatvpr::fuzz::AsView(data, size);
  DecodeAndCheck(bytes);
  const std::string sealed = flatvpr::fuzz::SealSizeAndChecksum(bytes);
  if (sealed != bytes) DecodeAndCheck(sealed);
  return 0;
}
