// Fuzzes learn::DecodeAdapter (core/learn/adapter_codec.h), on the input as
// given and on the input with its total-size field and CRC-32 rewritten to
// match (so that mutations reach the fields behind the checksum). Invariants
// of an accepted input:
//   * EncodeAdapter of the result decodes (with the descriptor_dim it
//     reported as the expected one) and encodes to the same bytes again;
//   * a canonical trained adapter (version 1 with float32 weights, version 2
//     with float16: what EncodeAdapter writes) re-encodes to exactly its own
//     bytes. An identity adapter is exempt: its file carries a hidden_dim and
//     scales that the identity does not use and Adapter::Identity drops.
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "core/common/float16.h"
#include "core/learn/adapter_codec.h"
#include "fuzz/fuzz_util.h"

namespace {

using flatvpr::learn::DecodedAdapter;

void DecodeAndCheck(std::string_view bytes) {
  const absl::StatusOr<DecodedAdapter> decoded = flatvpr::learn::DecodeAdapter(bytes);
  if (!decoded.ok()) return;
  const bool float16 = decoded->info.weight_storage == flatvpr::FloatStorage::kFloat16;
  FLATVPR_FUZZ_CHECK(decoded->format_version == 1 || decoded->format_version == 2);
  FLATVPR_FUZZ_CHECK(decoded->format_version == 2 || !float16);
  FLATVPR_FUZZ_CHECK(decoded->adapter.config().Validate().ok());

  const std::string encoded = flatvpr::learn::EncodeAdapter(decoded->adapter, decoded->info);
  if (!decoded->adapter.is_identity() && decoded->format_version == (float16 ? 2u : 1u)) {
    FLATVPR_FUZZ_CHECK(encoded == bytes);
  }
  const absl::StatusOr<DecodedAdapter> again =
      flatvpr::learn::DecodeAdapter(encoded, decoded->adapter.config().descriptor_dim);
  FLATVPR_FUZZ_CHECK(again.ok());
  FLATVPR_FUZZ_CHECK(again->adapter.is_identity() == decoded->adapter.is_identity());
  FLATVPR_FUZZ_CHECK(again->info.weight_storage == decoded->info.weight_storage);
  FLATVPR_FUZZ_CHECK(again->info.build_parameters_json == decoded->info.build_parameters_json);
  FLATVPR_FUZZ_CHECK(flatvpr::learn::EncodeAdapter(again->adapter, again->info) == encoded);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view bytes = flatvpr::fuzz::AsView(data, size);
  DecodeAndCheck(bytes);
  const std::string sealed = flatvpr::fuzz::SealSizeAndChecksum(bytes);
  if (sealed != bytes) DecodeAndCheck(sealed);
  return 0;
}
