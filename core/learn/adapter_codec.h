// Binary file format of a trained adapter (DESIGN.md §4: an adapter is stored
// once and shared by maps). Little-endian, written byte by byte so that it
// does not depend on the host's endianness or struct layout.
//
// Format version 1:
//
//   offset  type      field
//   0       char[8]   magic "FVPRADPT"
//   8       u32       format version (1)
//   12      u64       total size of the encoding in bytes, checksum included
//   20      u32       descriptor_dim D
//   24      u32       hidden_dim H
//   28      f64       residual_scale α_res
//   36      f64       last_layer_init_scale
//   44      u8        is_identity (0 or 1)
//   45      u32       length L of the build parameters, then L bytes (opaque
//                     text supplied by the caller, e.g. JSON)
//           u32       tensor count T (10; 0 for the identity adapter)
//           T ×       { u32 name length, name bytes, u64 element count,
//                       element count × f32 } in AdapterParams::ForEach order
//                       (Eigen's column-major order within a matrix)
//   end-4   u32       CRC-32 (IEEE 802.3) of every byte before it
//
// Every version keeps the magic, the version field at offset 8, the total
// size at offset 12 and the trailing CRC-32, so a reader can always tell a
// newer file from a damaged one.
//
// Thread-safety: all functions are pure.
#ifndef FLATVPR_CORE_LEARN_ADAPTER_CODEC_H_
#define FLATVPR_CORE_LEARN_ADAPTER_CODEC_H_

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "core/learn/adapter.h"

namespace flatvpr::learn {

inline constexpr char kAdapterMagic[8] = {'F', 'V', 'P', 'R', 'A', 'D', 'P', 'T'};
// The version EncodeAdapter writes and the newest DecodeAdapter reads.
inline constexpr uint32_t kAdapterFormatVersion = 1;
// Decoding limits (guards against absurd sizes before allocating).
inline constexpr uint32_t kMaxAdapterBuildParametersBytes = 1u << 20;
inline constexpr uint32_t kMaxAdapterTensorNameBytes = 64;

// How an adapter was made, stored with it.
struct AdapterBuildInfo {
  // Opaque to the codec: the trainer's build parameters as JSON text (loss
  // weights, epochs, learning rate, seed, training session names, ...).
  std::string build_parameters_json;
};

struct DecodedAdapter {
  Adapter adapter;
  AdapterBuildInfo info;
  uint32_t format_version = 0;  // the version the bytes were written in
};

// Encodes `adapter` in the current format version. Weights are written as
// they are; a non-finite weight makes the result undecodable (DataLoss).
std::string EncodeAdapter(const Adapter& adapter, const AdapterBuildInfo& info);

// Decodes an EncodeAdapter result. Never reads outside `bytes`. Errors:
//   InvalidArgument     not an adapter (wrong magic); or the adapter's
//                       descriptor_dim differs from `expected_descriptor_dim`
//   FailedPrecondition  written by a newer format version than this reader
//   DataLoss            anything damaged: truncated or over-long data, a
//                       checksum mismatch, version 0, an invalid config, size
//                       fields that disagree with the config or the file,
//                       unexpected tensor names, NaN/Inf weights
// Messages name the field or tensor at fault.
absl::StatusOr<DecodedAdapter> DecodeAdapter(
    std::string_view bytes, std::optional<int> expected_descriptor_dim = std::nullopt);

}  // namespace flatvpr::learn

#endif  // FLATVPR_CORE_LEARN_ADAPTER_CODEC_H_
