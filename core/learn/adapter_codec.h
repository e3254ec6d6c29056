// Binary file format of a trained adapter (DESIGN.md §4: an adapter is stored
// once and shared by maps). Little-endian, written byte by byte so that it
// does not depend on the host's endianness or struct layout.
//
// Format version 1 (weights in float32):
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
// Format version 2 (the weights' storage chosen): version 1 with one byte
// inserted after is_identity.
//
//   offset  type      field
//   0…44              as version 1, with format version (2) at offset 8
//   45      u8        weight storage S: 0 = float32, 1 = float16
//                     (FloatStorage, core/common/float16.h), for all tensors
//                     (the LayerNorm gains and biases included)
//   46      u32       length L of the build parameters, then L bytes
//           u32       tensor count T (10; 0 for the identity adapter)
//           T ×       { u32 name length, name bytes, u64 element count,
//                       element count × (f32 if S = 0, IEEE binary16 as u16
//                       if S = 1) } in the order of version 1
//   end-4   u32       CRC-32 (IEEE 802.3) of every byte before it
//
// EncodeAdapter writes version 1 for float32 weights (the same bytes as before
// version 2 existed, readable by older readers) and version 2 only for
// float16. DecodeAdapter reads both.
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
#include "core/common/float16.h"
#include "core/learn/adapter.h"

namespace flatvpr::learn {

inline constexpr char kAdapterMagic[8] = {'F', 'V', 'P', 'R', 'A', 'D', 'P', 'T'};
// The newest version DecodeAdapter reads. EncodeAdapter writes version 1 for
// float32 weights and version 2 for float16 weights.
inline constexpr uint32_t kAdapterFormatVersion = 2;
// Decoding limits (guards against absurd sizes before allocating).
inline constexpr uint32_t kMaxAdapterBuildParametersBytes = 1u << 20;
inline constexpr uint32_t kMaxAdapterTensorNameBytes = 64;

// How an adapter was made, stored with it.
struct AdapterBuildInfo {
  // Opaque to the codec: the trainer's build parameters as JSON text (loss
  // weights, epochs, learning rate, seed, training session names, ...).
  std::string build_parameters_json;
  // How the file stores the weights: EncodeAdapter writes them so,
  // DecodeAdapter reports what the file used (so that decoding and
  // re-encoding reproduces the file). With kFloat16 every weight w of the
  // decoded adapter is RoundTripFloat16(w) (held in float32).
  FloatStorage weight_storage = FloatStorage::kFloat32;
};

struct DecodedAdapter {
  Adapter adapter;
  AdapterBuildInfo info;
  uint32_t format_version = 0;  // the version the bytes were written in
};

// Encodes `adapter` with its weights in info.weight_storage: format version 1
// for kFloat32 (weights written as they are), version 2 for kFloat16 (weights
// rounded to nearest-even; a finite weight beyond ±65504, float16's largest,
// is stored as ±65504). A non-finite weight makes the result undecodable
// (DataLoss) in either storage.
std::string EncodeAdapter(const Adapter& adapter, const AdapterBuildInfo& info);

// Decodes an EncodeAdapter result of format version 1 or 2 into a float32
// adapter; info.weight_storage says how the file stored the weights (version
// 1 is always float32). Never reads outside `bytes`. Errors:
//   InvalidArgument     not an adapter (wrong magic); or the adapter's
//                       descriptor_dim differs from `expected_descriptor_dim`
//   FailedPrecondition  written by a newer format version than this reader
//   DataLoss            anything damaged: truncated or over-long data, a
//                       checksum mismatch, version 0, an unknown weight
//                       storage code, an invalid config, size
//                       fields that disagree with the config or the file,
//                       unexpected tensor names, NaN/Inf weights
// Messages name the field or tensor at fault.
absl::StatusOr<DecodedAdapter> DecodeAdapter(
    std::string_view bytes, std::optional<int> expected_descriptor_dim = std::nullopt);

}  // namespace flatvpr::learn

#endif  // FLATVPR_CORE_LEARN_ADAPTER_CODEC_H_
