// The self-describing map file (DESIGN.md §4, §9 ExportMap/ImportMap): one
// sparse map together with the adapter that rectifies its queries, the build
// parameters and the provenance. Little-endian, written byte by byte so that
// it does not depend on the host's endianness or struct layout.
//
// Format version 1 (anchor descriptors in float32):
//
//   offset  type      field
//   0       char[8]   magic "FVPRMAP1"
//   8       u32       format version (1)
//   12      u64       total size of the encoding in bytes, checksum included
//   20      u32       descriptor_dim D
//   24      u32       anchor count N_a
//   28      u32       polyline vertex count N_v
//   32      u64       adapter length L_a, then L_a bytes: an EncodeAdapter
//                     result, opaque here (0 bytes: no adapter attached)
//           u32       build parameters length L_b, then L_b bytes (JSON text)
//           u32       provenance length L_p, then L_p bytes (JSON text)
//           N_a ×     { i32 frame index, f64 x, f64 y, f64 θ, f64 arc length }
//           N_a × D   f32 anchor descriptors, row by row
//           N_v ×     { f64 x, f64 y, f64 θ, f64 arc length }
//   end-4   u32       CRC-32 (IEEE 802.3) of every byte before it
//
// Format version 2 (the anchor descriptors' storage chosen): version 1 with
// one byte inserted after the counts.
//
//   offset  type      field
//   0…31              as version 1, with format version (2) at offset 8
//   32      u8        anchor descriptor storage S: 0 = float32, 1 = float16
//                     (FloatStorage, core/common/float16.h)
//   33      u64       adapter length L_a, then L_a bytes
//           ...       build parameters, provenance, anchor records: as version 1
//           N_a × D   anchor descriptors, row by row: f32 (S = 0) or IEEE
//                     binary16 as u16 (S = 1)
//           N_v ×     polyline vertices, as version 1
//   end-4   u32       CRC-32 (IEEE 802.3) of every byte before it
//
// Format version 3 (the ranking metric stored): version 2 with one more byte.
//
//   offset  type      field
//   0…32              as version 2, with format version (3) at offset 8
//   33      u8        metric M: 0 = L2, 1 = cosine (map::Metric, metric.h)
//   34      u64       adapter length L_a, then L_a bytes
//           ...       the rest as version 2
//
// Format version 4 (a coded map, issue 14): version 3's header (format
// version 4, anchor count 0, S the codebook's storage), then after the
// provenance a coded section in place of the anchor records and descriptors:
//
//           f64       knot spacing Δ_k, metres (> 0)
//           u32       code bytes M (divides D)
//           u32       centroids per subspace K (2…256)
//           u32       knot count N_k (what KnotArcLengths gives over the polyline)
//           M·K·D/M   codebook values in S, subspace-major (ProductQuantizer)
//           N_k × M   u8 codes, knot after knot
//           N_v ×     polyline vertices, as version 1
//   end-4   u32       CRC-32
//
// The decoded SparseMap's anchors are the knots (coded_map.h DecodeKnots).
// The codebook travels in the file as the adapter does; like the adapter it
// is shared by every map built with the same adapter and coding and is not
// counted in the map's own bytes (MapStorageBytes).
//
// EncodeMapFile writes the oldest version that holds the contents: version 1
// for float32 anchors ranked by L2 (the same bytes as before version 2
// existed, readable by older readers), version 2 for float16 anchors ranked
// by L2, version 3 for a cosine map, version 4 for a coded one. DecodeMapFile reads
// all four; maps of versions 1 and 2 rank by L2.
//
// Every version keeps the magic, the version field at offset 8, the total
// size at offset 12 and the trailing CRC-32, so that a reader can always tell
// a newer file from a damaged one.
//
// The map module does not depend on core/learn: the adapter travels as the
// bytes EncodeAdapter produced, and callers decode it with DecodeAdapter.
//
// Thread-safety: all functions are pure.
#ifndef FLATVPR_CORE_MAP_MAP_CODEC_H_
#define FLATVPR_CORE_MAP_MAP_CODEC_H_

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "core/common/float16.h"
#include "core/map/coded_map.h"
#include "core/map/metric.h"
#include "core/map/sparse_map.h"

namespace flatvpr::map {

inline constexpr char kMapFileMagic[8] = {'F', 'V', 'P', 'R', 'M', 'A', 'P', '1'};
// The newest version DecodeMapFile reads (see above for what EncodeMapFile writes).
inline constexpr uint32_t kMapFileFormatVersion = 4;
// Decoding limits (guards against absurd sizes before allocating).
inline constexpr uint32_t kMaxMapFileTextBytes = 1u << 20;        // each JSON text
inline constexpr uint64_t kMaxMapFileAdapterBytes = 1ull << 30;   // the adapter blob
inline constexpr uint32_t kMaxMapFileDescriptorDim = 1u << 16;

// A coded map's knots and the codebook that decodes them.
struct CodedSection {
  CodedKnots knots;
  ProductQuantizer codebook;
};

// Everything a map file holds.
struct MapFileContents {
  // EncodeAdapter output; empty when the file carries no adapter (e.g. a map
  // stored next to a shared adapter that it references by id).
  std::string adapter_bytes;
  SparseMap sparse_map;
  // Opaque JSON texts: how the map was built (anchor interval, polyline
  // tolerance, ...) and where it came from (source session, adapter, times).
  std::string build_parameters_json;
  std::string provenance_json;
  // How the file stores the anchor descriptors: EncodeMapFile writes them so,
  // DecodeMapFile reports what the file used (so that decoding and
  // re-encoding reproduces the file). With kFloat16 the map loses precision
  // only when it is encoded: the decoded SparseMap holds
  // RoundTripFloat16(z) of every anchor descriptor value z, in float32.
  FloatStorage anchor_storage = FloatStorage::kFloat32;
  // How the map ranks places (kL2 for files of versions 1 and 2).
  Metric metric = Metric::kL2;
  // A coded map (version 4): sparse_map is then the decoding of these knots
  // over its polyline (EncodeMapFile writes the codes, not sparse_map's
  // anchors), and anchor_storage is the codebook's.
  std::optional<CodedSection> coded = std::nullopt;
};

// The map's own bytes as stored: SparseMapStorageBytes, or for a coded map
// its polyline (32 bytes a vertex) and CodedKnotsBytes. The codebook (like
// the adapter) is not counted: CodebookStorageBytes gives it.
int64_t MapStorageBytes(const MapFileContents& contents);
int64_t CodebookStorageBytes(const MapFileContents& contents);

// SparseMap::StorageBytes with the anchor descriptors in `anchor_storage`,
// i.e. the map's own bytes in an EncodeMapFile result:
//   anchor:           D·b (descriptor, b = 4 for float32, 2 for float16)
//                     + 4 (int32 frame index) + 3·8 (float64 pose x, y, θ)
//                     + 8 (float64 arc length) = b·D + 36 bytes
//   polyline vertex:  3·8 (float64 pose x, y, θ) + 8 (float64 arc length) = 32 bytes
// Equal to map.StorageBytes() for kFloat32. As there, the adapter, the JSON
// texts and the file's fixed header and checksum are not counted.
int64_t SparseMapStorageBytes(const SparseMap& map, FloatStorage anchor_storage);

// Encodes `contents`: format version 1 when contents.anchor_storage is
// kFloat32 and the metric kL2, version 2 when the storage is kFloat16 and the
// metric kL2, version 3 for kCosine. float32 values are written as they
// are; SparseMap guarantees they are finite. float16 anchor descriptors are
// rounded to nearest-even, and a value beyond ±65504 (float16's largest) is
// stored as ±65504 so that the file always decodes (FloatToFloat16BitsSaturating).
std::string EncodeMapFile(const MapFileContents& contents);

// Decodes an EncodeMapFile result of format version 1 to 4 (the result's
// anchor_storage says how the file stored the anchor descriptors, and its
// metric how the map ranks; version 1 is always float32, versions 1 and 2
// always L2). Never reads outside `bytes`. Errors:
//   InvalidArgument     not a map file (wrong magic)
//   FailedPrecondition  written by a newer format version than this reader
//   DataLoss            anything damaged: truncated or over-long data, a
//                       checksum mismatch, version 0, an unknown anchor
//                       descriptor storage or metric code, sizes beyond the limits
//                       or beyond the data, NaN/Inf values, anchors or a
//                       polyline that SparseMap/Route reject
// Messages name the field, anchor or vertex at fault.
absl::StatusOr<MapFileContents> DecodeMapFile(std::string_view bytes);

}  // namespace flatvpr::map

#endif  // FLATVPR_CORE_MAP_MAP_CODEC_H_
