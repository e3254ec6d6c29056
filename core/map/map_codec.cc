#include "core/map/map_codec.h"

#include <array>
#include <bit>
#include <cmath>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "core/common/status_macros.h"

namespace flatvpr::map {
namespace {

constexpr size_t kVersionOffset = 8;
constexpr size_t kTotalSizeOffset = 12;
constexpr size_t kHeaderPrefixBytes = 20;  // magic, version, total size
constexpr size_t kChecksumBytes = 4;
constexpr size_t kAnchorRecordBytes = 4 + 4 * 8;
constexpr size_t kVertexRecordBytes = 4 * 8;

constexpr std::array<uint32_t, 256> MakeCrc32Table() {
  std::array<uint32_t, 256> table{};
  for (uint32_t i = 0; i < 256; ++i) {
    uint32_t c = i;
    for (int bit = 0; bit < 8; ++bit) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    table[i] = c;
  }
  return table;
}
constexpr std::array<uint32_t, 256> kCrc32Table = MakeCrc32Table();

// Appends little-endian integers and IEEE floats.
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
  void PatchU64(size_t offset, uint64_t v) {
    for (int i = 0; i < 8; ++i) {
      out_[offset + i] = static_cast<char>(static_cast<uint8_t>(v >> (8 * i)));
    }
  }
  std::string& out() { return out_; }

 private:
  std::string out_;
};

// Bounds-checked little-endian reads; every failure names the field.
class ByteReader {
 public:
  explicit ByteReader(std::string_view data) : data_(data) {}

  size_t offset() const { return offset_; }
  size_t remaining() const { return data_.size() - offset_; }

  absl::Status Bytes(uint64_t n, absl::string_view field, std::string_view* out) {
    FLATVPR_RETURN_IF_ERROR(Need(n, field));
    *out = data_.substr(offset_, static_cast<size_t>(n));
    offset_ += static_cast<size_t>(n);
    return absl::OkStatus();
  }
  absl::Status U32(absl::string_view field, uint32_t* out) {
    FLATVPR_RETURN_IF_ERROR(Need(4, field));
    *out = static_cast<uint32_t>(Little(4));
    return absl::OkStatus();
  }
  absl::Status U64(absl::string_view field, uint64_t* out) {
    FLATVPR_RETURN_IF_ERROR(Need(8, field));
    *out = Little(8);
    return absl::OkStatus();
  }
  absl::Status F64(absl::string_view field, double* out) {
    uint64_t bits = 0;
    FLATVPR_RETURN_IF_ERROR(U64(field, &bits));
    *out = std::bit_cast<double>(bits);
    return absl::OkStatus();
  }
  // `n` floats; the caller has checked that they fit.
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
      return absl::DataLossError(absl::StrCat("map file truncated while reading ", field,
                                              " at offset ", offset_, " (need ", n, " bytes, ",
                                              remaining(), " left)"));
    }
    return absl::OkStatus();
  }

  std::string_view data_;
  size_t offset_ = 0;
};

absl::Status CheckMagicAndVersion(std::string_view bytes) {
  const std::string_view magic(kMapFileMagic, sizeof(kMapFileMagic));
  if (bytes.size() < magic.size()) {
    if (!bytes.empty() && magic.substr(0, bytes.size()) == bytes) {
      return absl::DataLossError(
          absl::StrCat("map file truncated in the magic (", bytes.size(), " bytes)"));
    }
    return absl::InvalidArgumentError("not a FlatVPR map file: wrong magic (expected \"FVPRMAP1\")");
  }
  if (bytes.substr(0, magic.size()) != magic) {
    return absl::InvalidArgumentError("not a FlatVPR map file: wrong magic (expected \"FVPRMAP1\")");
  }
  ByteReader reader(bytes.substr(kVersionOffset));
  uint32_t version = 0;
  FLATVPR_RETURN_IF_ERROR(reader.U32("format version", &version));
  if (version == 0) return absl::DataLossError("map file format version 0 is invalid");
  if (version > kMapFileFormatVersion) {
    return absl::FailedPreconditionError(absl::StrCat("map file format version ", version,
                                                      " is newer than the newest supported (",
                                                      kMapFileFormatVersion, ")"));
  }
  return absl::OkStatus();
}

absl::Status CheckSizeAndChecksum(std::string_view bytes) {
  ByteReader reader(bytes.substr(kTotalSizeOffset));
  uint64_t total_size = 0;
  FLATVPR_RETURN_IF_ERROR(reader.U64("total size", &total_size));
  if (total_size != bytes.size()) {
    return absl::DataLossError(absl::StrCat("map file is ", bytes.size(),
                                            " bytes but its header says ", total_size,
                                            total_size > bytes.size() ? " (truncated)" : ""));
  }
  if (bytes.size() < kHeaderPrefixBytes + kChecksumBytes) {
    return absl::DataLossError("map file truncated before the checksum");
  }
  const size_t body = bytes.size() - kChecksumBytes;
  ByteReader tail(bytes.substr(body));
  uint32_t stored = 0;
  FLATVPR_RETURN_IF_ERROR(tail.U32("checksum", &stored));
  const uint32_t computed = internal::MapCrc32(bytes.substr(0, body));
  if (stored != computed) {
    return absl::DataLossError(absl::StrCat("map file checksum mismatch: stored ",
                                            absl::Hex(stored), ", computed ", absl::Hex(computed)));
  }
  return absl::OkStatus();
}

absl::Status ReadText(ByteReader* reader, absl::string_view field, std::string* out) {
  uint32_t length = 0;
  FLATVPR_RETURN_IF_ERROR(reader->U32(absl::StrCat(field, " length"), &length));
  if (length > kMaxMapFileTextBytes) {
    return absl::DataLossError(absl::StrCat("map file ", field, " length ", length, " exceeds ",
                                            kMaxMapFileTextBytes));
  }
  std::string_view text;
  FLATVPR_RETURN_IF_ERROR(reader->Bytes(length, field, &text));
  *out = std::string(text);
  return absl::OkStatus();
}

absl::Status ReadPose(ByteReader* reader, absl::string_view what, Pose2* pose, double* s_m) {
  FLATVPR_RETURN_IF_ERROR(reader->F64(what, &pose->x_m));
  FLATVPR_RETURN_IF_ERROR(reader->F64(what, &pose->y_m));
  FLATVPR_RETURN_IF_ERROR(reader->F64(what, &pose->theta_rad));
  FLATVPR_RETURN_IF_ERROR(reader->F64(what, s_m));
  if (!std::isfinite(pose->x_m) || !std::isfinite(pose->y_m) || !std::isfinite(pose->theta_rad) ||
      !std::isfinite(*s_m)) {
    return absl::DataLossError(absl::StrCat("map file ", what, " has a NaN or infinite value"));
  }
  return absl::OkStatus();
}

// A core validation failure of decoded data means the file is damaged.
absl::Status AsDataLoss(const absl::Status& status) {
  if (status.ok()) return status;
  return absl::DataLossError(absl::StrCat("map file content is invalid: ", status.message()));
}

}  // namespace

namespace internal {
uint32_t MapCrc32(std::string_view data) {
  uint32_t crc = 0xFFFFFFFFu;
  for (const char c : data) crc = kCrc32Table[(crc ^ static_cast<uint8_t>(c)) & 0xFFu] ^ (crc >> 8);
  return crc ^ 0xFFFFFFFFu;
}
}  // namespace internal

std::string EncodeMapFile(const MapFileContents& contents) {
  const SparseMap& map = contents.sparse_map;
  const Route& polyline = map.polyline();
  ByteWriter w;
  w.Bytes(std::string_view(kMapFileMagic, sizeof(kMapFileMagic)));
  w.U32(kMapFileFormatVersion);
  w.U64(0);  // total size, patched below
  w.U32(static_cast<uint32_t>(map.descriptor_dim()));
  w.U32(static_cast<uint32_t>(map.num_anchors()));
  w.U32(static_cast<uint32_t>(polyline.num_vertices()));
  w.U64(contents.adapter_bytes.size());
  w.Bytes(contents.adapter_bytes);
  w.U32(static_cast<uint32_t>(contents.build_parameters_json.size()));
  w.Bytes(contents.build_parameters_json);
  w.U32(static_cast<uint32_t>(contents.provenance_json.size()));
  w.Bytes(contents.provenance_json);
  for (const Anchor& anchor : map.anchors()) {
    w.U32(static_cast<uint32_t>(anchor.frame_index));
    w.F64(anchor.pose.x_m);
    w.F64(anchor.pose.y_m);
    w.F64(anchor.pose.theta_rad);
    w.F64(anchor.arc_length_m);
  }
  const DescriptorMatrix& z = map.anchor_descriptors();
  for (Eigen::Index i = 0; i < z.size(); ++i) w.F32(z.data()[i]);  // row-major: row by row
  for (int v = 0; v < polyline.num_vertices(); ++v) {
    const Pose2& pose = polyline.vertices()[v];
    w.F64(pose.x_m);
    w.F64(pose.y_m);
    w.F64(pose.theta_rad);
    w.F64(polyline.arc_lengths_m()[v]);
  }
  w.PatchU64(kTotalSizeOffset, w.out().size() + kChecksumBytes);
  w.U32(internal::MapCrc32(w.out()));
  return std::move(w.out());
}

absl::StatusOr<MapFileContents> DecodeMapFile(std::string_view bytes) {
  FLATVPR_RETURN_IF_ERROR(CheckMagicAndVersion(bytes));
  FLATVPR_RETURN_IF_ERROR(CheckSizeAndChecksum(bytes));

  ByteReader reader(bytes.substr(0, bytes.size() - kChecksumBytes));
  std::string_view skipped;
  FLATVPR_RETURN_IF_ERROR(reader.Bytes(kHeaderPrefixBytes, "header", &skipped));
  uint32_t descriptor_dim = 0;
  uint32_t num_anchors = 0;
  uint32_t num_vertices = 0;
  FLATVPR_RETURN_IF_ERROR(reader.U32("descriptor_dim", &descriptor_dim));
  FLATVPR_RETURN_IF_ERROR(reader.U32("anchor count", &num_anchors));
  FLATVPR_RETURN_IF_ERROR(reader.U32("polyline vertex count", &num_vertices));
  if (descriptor_dim == 0 || descriptor_dim > kMaxMapFileDescriptorDim) {
    return absl::DataLossError(absl::StrCat("map file descriptor_dim ", descriptor_dim,
                                            " is outside [1, ", kMaxMapFileDescriptorDim, "]"));
  }
  if (num_anchors < 2) {
    return absl::DataLossError(
        absl::StrCat("map file has ", num_anchors, " anchors, at least 2 are needed"));
  }
  if (num_vertices < 2) {
    return absl::DataLossError(
        absl::StrCat("map file has ", num_vertices, " polyline vertices, at least 2 are needed"));
  }
  uint64_t adapter_length = 0;
  FLATVPR_RETURN_IF_ERROR(reader.U64("adapter length", &adapter_length));
  if (adapter_length > kMaxMapFileAdapterBytes) {
    return absl::DataLossError(absl::StrCat("map file adapter length ", adapter_length,
                                            " exceeds ", kMaxMapFileAdapterBytes));
  }
  std::string_view adapter_bytes;
  FLATVPR_RETURN_IF_ERROR(reader.Bytes(adapter_length, "adapter", &adapter_bytes));
  std::string build_parameters_json;
  std::string provenance_json;
  FLATVPR_RETURN_IF_ERROR(ReadText(&reader, "build parameters", &build_parameters_json));
  FLATVPR_RETURN_IF_ERROR(ReadText(&reader, "provenance", &provenance_json));

  // Guard before allocating: every record must fit in what is left (64-bit
  // arithmetic: the counts are at most 2^32 and D at most 2^16).
  const uint64_t needed = uint64_t{num_anchors} * kAnchorRecordBytes +
                          uint64_t{num_anchors} * descriptor_dim * 4 +
                          uint64_t{num_vertices} * kVertexRecordBytes;
  if (needed != reader.remaining()) {
    return absl::DataLossError(absl::StrCat(
        "map file with ", num_anchors, " anchors of dimension ", descriptor_dim, " and ",
        num_vertices, " polyline vertices needs ", needed, " bytes of records but has ",
        reader.remaining()));
  }

  std::vector<Anchor> anchors(num_anchors);
  for (uint32_t a = 0; a < num_anchors; ++a) {
    uint32_t frame_index = 0;
    FLATVPR_RETURN_IF_ERROR(reader.U32("anchor frame index", &frame_index));
    if (frame_index > 0x7FFFFFFFu) {
      return absl::DataLossError(
          absl::StrCat("map file anchor ", a, " has a negative frame index"));
    }
    anchors[a].frame_index = static_cast<int>(frame_index);
    FLATVPR_RETURN_IF_ERROR(
        ReadPose(&reader, absl::StrCat("anchor ", a), &anchors[a].pose, &anchors[a].arc_length_m));
  }
  DescriptorMatrix descriptors(num_anchors, descriptor_dim);
  reader.F32Unchecked(descriptors.size(), descriptors.data());
  for (uint32_t a = 0; a < num_anchors; ++a) {
    if (!descriptors.row(a).allFinite()) {
      return absl::DataLossError(
          absl::StrCat("map file anchor ", a, " descriptor has a NaN or infinite value"));
    }
  }
  std::vector<Pose2> vertices(num_vertices);
  std::vector<double> vertex_arc_length_m(num_vertices);
  for (uint32_t v = 0; v < num_vertices; ++v) {
    FLATVPR_RETURN_IF_ERROR(ReadPose(&reader, absl::StrCat("polyline vertex ", v), &vertices[v],
                                     &vertex_arc_length_m[v]));
  }

  absl::StatusOr<Route> polyline = Route::Create(std::move(vertices), std::move(vertex_arc_length_m));
  FLATVPR_RETURN_IF_ERROR(AsDataLoss(polyline.status()));
  absl::StatusOr<SparseMap> sparse_map =
      SparseMap::Create(std::move(anchors), std::move(descriptors), *std::move(polyline));
  FLATVPR_RETURN_IF_ERROR(AsDataLoss(sparse_map.status()));
  return MapFileContents{std::string(adapter_bytes), *std::move(sparse_map),
                         std::move(build_parameters_json), std::move(provenance_json)};
}

}  // namespace flatvpr::map
