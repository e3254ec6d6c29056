#include "core/map/map_codec.h"

#include <array>
#include <bit>
#include <cmath>
#include <optional>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "core/common/byte_codec.h"
#include "core/common/float16.h"
#include "core/common/status_macros.h"

namespace flatvpr::map {
namespace {

constexpr size_t kVersionOffset = 8;
constexpr size_t kTotalSizeOffset = 12;
constexpr size_t kHeaderPrefixBytes = 20;  // magic, version, total size
constexpr size_t kChecksumBytes = 4;
constexpr size_t kAnchorRecordBytes = 4 + 4 * 8;
constexpr size_t kVertexRecordBytes = 4 * 8;
// The version written for each anchor storage: float32 keeps version 1, the
// layout older readers know.
constexpr uint32_t kFloat32Version = 1;
constexpr uint32_t kFloat16Version = 2;
constexpr uint32_t kMetricVersion = 3;
constexpr uint32_t kCodedVersion = 4;

absl::Status CheckMagicAndVersion(std::string_view bytes, uint32_t* version) {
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
  ByteReader reader(bytes.substr(kVersionOffset), "map file");
  FLATVPR_RETURN_IF_ERROR(reader.U32("format version", version));
  if (*version == 0) return absl::DataLossError("map file format version 0 is invalid");
  if (*version > kMapFileFormatVersion) {
    return absl::FailedPreconditionError(absl::StrCat("map file format version ", *version,
                                                      " is newer than the newest supported (",
                                                      kMapFileFormatVersion, ")"));
  }
  return absl::OkStatus();
}

absl::Status CheckSizeAndChecksum(std::string_view bytes) {
  ByteReader reader(bytes.substr(kTotalSizeOffset), "map file");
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
  ByteReader tail(bytes.substr(body), "map file");
  uint32_t stored = 0;
  FLATVPR_RETURN_IF_ERROR(tail.U32("checksum", &stored));
  const uint32_t computed = Crc32(bytes.substr(0, body));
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

absl::Status ReadAnchorStorage(ByteReader* reader, FloatStorage* storage) {
  uint8_t code = 0;
  FLATVPR_RETURN_IF_ERROR(reader->U8("anchor descriptor storage", &code));
  if (code != static_cast<uint8_t>(FloatStorage::kFloat32) &&
      code != static_cast<uint8_t>(FloatStorage::kFloat16)) {
    return absl::DataLossError(absl::StrCat("map file anchor descriptor storage code ",
                                            static_cast<int>(code),
                                            " is unknown (0 = float32, 1 = float16)"));
  }
  *storage = static_cast<FloatStorage>(code);
  return absl::OkStatus();
}

absl::Status ReadMetric(ByteReader* reader, Metric* metric) {
  uint8_t code = 0;
  FLATVPR_RETURN_IF_ERROR(reader->U8("metric", &code));
  if (code != static_cast<uint8_t>(Metric::kL2) && code != static_cast<uint8_t>(Metric::kCosine)) {
    return absl::DataLossError(absl::StrCat("map file metric code ", static_cast<int>(code),
                                            " is unknown (0 = L2, 1 = cosine)"));
  }
  *metric = static_cast<Metric>(code);
  return absl::OkStatus();
}

// Reads descriptors.size() values stored as `storage`; the caller has checked
// that they fit in what is left.
absl::Status ReadDescriptors(ByteReader* reader, FloatStorage storage,
                             DescriptorMatrix* descriptors) {
  if (storage == FloatStorage::kFloat32) {
    reader->F32Unchecked(descriptors->size(), descriptors->data());
    return absl::OkStatus();
  }
  std::string_view halves;
  FLATVPR_RETURN_IF_ERROR(
      reader->Bytes(uint64_t{2} * descriptors->size(), "anchor descriptors", &halves));
  for (Eigen::Index i = 0; i < descriptors->size(); ++i) {
    const uint16_t bits = static_cast<uint16_t>(static_cast<uint8_t>(halves[2 * i]) |
                                                static_cast<uint8_t>(halves[2 * i + 1]) << 8);
    descriptors->data()[i] = Float16BitsToFloat(bits);
  }
  return absl::OkStatus();
}

// Writes n values as `storage` (float16: rounded, saturating at ±65504).
void WriteValues(ByteWriter* w, const float* values, size_t n, FloatStorage storage) {
  if (storage == FloatStorage::kFloat16) {
    for (size_t i = 0; i < n; ++i) {
      const uint16_t bits = FloatToFloat16BitsSaturating(values[i]);
      w->U8(static_cast<uint8_t>(bits));
      w->U8(static_cast<uint8_t>(bits >> 8));
    }
  } else {
    for (size_t i = 0; i < n; ++i) w->F32(values[i]);
  }
}

// The coded section of a version-4 file (after the texts): knot spacing,
// M, K, knot count, the codebook (M × K × D/M values in `storage`), the codes.
void WriteCodedSection(ByteWriter* w, const CodedSection& coded, FloatStorage storage) {
  const ProductQuantizer& pq = coded.codebook;
  w->F64(coded.knots.spacing_m);
  w->U32(static_cast<uint32_t>(pq.num_subspaces()));
  w->U32(static_cast<uint32_t>(pq.num_centroids()));
  w->U32(static_cast<uint32_t>(coded.knots.codes.size() / pq.code_bytes()));
  WriteValues(w, pq.centroid_values().data(), pq.centroid_values().size(), storage);
  w->Bytes(std::string_view(reinterpret_cast<const char*>(coded.knots.codes.data()),
                            coded.knots.codes.size()));
}

absl::StatusOr<CodedSection> ReadCodedSection(ByteReader* reader, uint32_t descriptor_dim,
                                              FloatStorage storage) {
  double spacing_m = 0.0;
  uint32_t subspaces = 0, centroids = 0, knots = 0;
  FLATVPR_RETURN_IF_ERROR(reader->F64("knot spacing", &spacing_m));
  FLATVPR_RETURN_IF_ERROR(reader->U32("code bytes", &subspaces));
  FLATVPR_RETURN_IF_ERROR(reader->U32("codebook centroids", &centroids));
  FLATVPR_RETURN_IF_ERROR(reader->U32("knot count", &knots));
  if (!std::isfinite(spacing_m) || spacing_m <= 0.0) {
    return absl::DataLossError(absl::StrCat("map file knot spacing ", spacing_m, " is not > 0"));
  }
  if (subspaces == 0 || subspaces > descriptor_dim || descriptor_dim % subspaces != 0 ||
      centroids < 2 || centroids > 256 || knots < 2) {
    return absl::DataLossError(absl::StrCat("map file coding of ", subspaces, " bytes, ",
                                            centroids, " centroids, ", knots,
                                            " knots does not fit dimension ", descriptor_dim));
  }
  const uint64_t values = uint64_t{centroids} * descriptor_dim;
  const uint64_t needed =
      values * static_cast<uint64_t>(BytesPerValue(storage)) + uint64_t{knots} * subspaces;
  if (needed > reader->remaining()) {
    return absl::DataLossError(absl::StrCat("map file coded section needs ", needed,
                                            " bytes but has ", reader->remaining()));
  }
  DescriptorMatrix codebook(1, static_cast<Eigen::Index>(values));
  FLATVPR_RETURN_IF_ERROR(ReadDescriptors(reader, storage, &codebook));
  std::string_view codes;
  FLATVPR_RETURN_IF_ERROR(reader->Bytes(uint64_t{knots} * subspaces, "knot codes", &codes));
  absl::StatusOr<ProductQuantizer> pq = ProductQuantizer::FromCentroids(
      static_cast<int>(descriptor_dim), static_cast<int>(subspaces), static_cast<int>(centroids),
      std::vector<float>(codebook.data(), codebook.data() + codebook.size()));
  if (!pq.ok()) {
    return absl::DataLossError(absl::StrCat("map file codebook is invalid: ", pq.status().message()));
  }
  CodedKnots coded;
  coded.spacing_m = spacing_m;
  coded.codes.assign(codes.begin(), codes.end());
  return CodedSection{std::move(coded), *std::move(pq)};
}

// A core validation failure of decoded data means the file is damaged.
absl::Status AsDataLoss(const absl::Status& status) {
  if (status.ok()) return status;
  return absl::DataLossError(absl::StrCat("map file content is invalid: ", status.message()));
}

}  // namespace

int64_t MapStorageBytes(const MapFileContents& contents) {
  if (!contents.coded.has_value()) {
    return SparseMapStorageBytes(contents.sparse_map, contents.anchor_storage);
  }
  return int64_t{contents.sparse_map.polyline().num_vertices()} *
             static_cast<int64_t>(kVertexRecordBytes) +
         CodedKnotsBytes(contents.coded->knots);
}

int64_t CodebookStorageBytes(const MapFileContents& contents) {
  if (!contents.coded.has_value()) return 0;
  return static_cast<int64_t>(contents.coded->codebook.centroid_values().size()) *
         BytesPerValue(contents.anchor_storage);
}

int64_t SparseMapStorageBytes(const SparseMap& map, FloatStorage anchor_storage) {
  const int64_t anchor_bytes = int64_t{BytesPerValue(anchor_storage)} * map.descriptor_dim() +
                               static_cast<int64_t>(kAnchorRecordBytes);
  return map.num_anchors() * anchor_bytes +
         int64_t{map.polyline().num_vertices()} * static_cast<int64_t>(kVertexRecordBytes);
}

std::string EncodeMapFile(const MapFileContents& contents) {
  const SparseMap& map = contents.sparse_map;
  const Route& polyline = map.polyline();
  ByteWriter w;
  w.Bytes(std::string_view(kMapFileMagic, sizeof(kMapFileMagic)));
  const bool float16 = contents.anchor_storage == FloatStorage::kFloat16;
  const bool cosine = contents.metric == Metric::kCosine;
  const bool coded = contents.coded.has_value();
  w.U32(coded    ? kCodedVersion
        : cosine ? kMetricVersion
        : float16 ? kFloat16Version
                  : kFloat32Version);
  w.U64(0);  // total size, patched below
  w.U32(static_cast<uint32_t>(map.descriptor_dim()));
  w.U32(coded ? 0u : static_cast<uint32_t>(map.num_anchors()));  // a coded map's knots are coded
  w.U32(static_cast<uint32_t>(polyline.num_vertices()));
  if (float16 || cosine || coded) w.U8(static_cast<uint8_t>(contents.anchor_storage));
  if (cosine || coded) w.U8(static_cast<uint8_t>(contents.metric));
  w.U64(contents.adapter_bytes.size());
  w.Bytes(contents.adapter_bytes);
  w.U32(static_cast<uint32_t>(contents.build_parameters_json.size()));
  w.Bytes(contents.build_parameters_json);
  w.U32(static_cast<uint32_t>(contents.provenance_json.size()));
  w.Bytes(contents.provenance_json);
  if (coded) {
    WriteCodedSection(&w, *contents.coded, contents.anchor_storage);
  } else {
    for (const Anchor& anchor : map.anchors()) {
      w.U32(static_cast<uint32_t>(anchor.frame_index));
      w.F64(anchor.pose.x_m);
      w.F64(anchor.pose.y_m);
      w.F64(anchor.pose.theta_rad);
      w.F64(anchor.arc_length_m);
    }
    // Row-major: row by row.
    const DescriptorMatrix& z = map.anchor_descriptors();
    WriteValues(&w, z.data(), static_cast<size_t>(z.size()), contents.anchor_storage);
  }
  for (int v = 0; v < polyline.num_vertices(); ++v) {
    const Pose2& pose = polyline.vertices()[v];
    w.F64(pose.x_m);
    w.F64(pose.y_m);
    w.F64(pose.theta_rad);
    w.F64(polyline.arc_lengths_m()[v]);
  }
  w.PatchU64(kTotalSizeOffset, w.out().size() + kChecksumBytes);
  w.U32(Crc32(w.out()));
  return std::move(w.out());
}

absl::StatusOr<MapFileContents> DecodeMapFile(std::string_view bytes) {
  uint32_t version = 0;
  FLATVPR_RETURN_IF_ERROR(CheckMagicAndVersion(bytes, &version));
  FLATVPR_RETURN_IF_ERROR(CheckSizeAndChecksum(bytes));

  ByteReader reader(bytes.substr(0, bytes.size() - kChecksumBytes), "map file");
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
  // A coded map (version 4) stores no anchors: its knots are the coded section.
  const bool coded = version >= kCodedVersion;
  if (coded && num_anchors != 0) {
    return absl::DataLossError(
        absl::StrCat("coded map file has ", num_anchors, " anchor records, 0 expected"));
  }
  if (!coded && num_anchors < 2) {
    return absl::DataLossError(
        absl::StrCat("map file has ", num_anchors, " anchors, at least 2 are needed"));
  }
  if (num_vertices < 2) {
    return absl::DataLossError(
        absl::StrCat("map file has ", num_vertices, " polyline vertices, at least 2 are needed"));
  }
  FloatStorage anchor_storage = FloatStorage::kFloat32;
  if (version >= 2) {
    FLATVPR_RETURN_IF_ERROR(ReadAnchorStorage(&reader, &anchor_storage));
  }
  Metric metric = Metric::kL2;
  if (version >= 3) FLATVPR_RETURN_IF_ERROR(ReadMetric(&reader, &metric));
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
  std::optional<CodedSection> coded_section;
  if (coded) {
    FLATVPR_ASSIGN_OR_RETURN(coded_section,
                             ReadCodedSection(&reader, descriptor_dim, anchor_storage));
  }

  // Guard before allocating: every record must fit in what is left (64-bit
  // arithmetic: the counts are at most 2^32 and D at most 2^16).
  const uint64_t needed = uint64_t{num_anchors} * kAnchorRecordBytes +
                          uint64_t{num_anchors} * descriptor_dim *
                              static_cast<uint64_t>(BytesPerValue(anchor_storage)) +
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
  FLATVPR_RETURN_IF_ERROR(ReadDescriptors(&reader, anchor_storage, &descriptors));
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
      coded ? DecodeKnots(*polyline, nullptr, coded_section->knots, coded_section->codebook)
            : SparseMap::Create(std::move(anchors), std::move(descriptors), *std::move(polyline));
  FLATVPR_RETURN_IF_ERROR(AsDataLoss(sparse_map.status()));
  return MapFileContents{std::string(adapter_bytes), *std::move(sparse_map),
                         std::move(build_parameters_json), std::move(provenance_json),
                         anchor_storage, metric, std::move(coded_section)};
}

}  // namespace flatvpr::map
