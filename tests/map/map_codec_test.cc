#include "core/map/map_codec.h"

#include <gtest/gtest.h>

#include "core/common/byte_codec.h"
#include "core/common/float16.h"

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "core/learn/adapter_codec.h"
#include "core/map/coded_map.h"
#include "core/map/product_quantizer.h"

namespace flatvpr::map {
namespace {

// Field offsets of format version 1 (see map_codec.h); version 2 inserts the
// anchor descriptor storage byte at offset 32, moving the rest by one.
constexpr size_t kVersionOffset = 8;
constexpr size_t kTotalSizeOffset = 12;
constexpr size_t kDescriptorDimOffset = 20;
constexpr size_t kAnchorCountOffset = 24;
constexpr size_t kVertexCountOffset = 28;
constexpr size_t kAdapterLengthOffset = 32;
constexpr size_t kAdapterOffset = 40;
constexpr size_t kStorageOffsetV2 = 32;

constexpr char kBuild[] = R"({"anchor_interval_m":100,"polyline_tolerance_m":0.5})";
constexpr char kProvenance[] = R"({"session":"2012-04-29","adapter_id":3})";

// A curved route of `num_poses` poses, anchors every `anchor_every` frames,
// seeded random descriptors of dimension `dim`.
SparseMap MakeMap(int num_poses, int anchor_every, int dim, uint32_t seed) {
  std::vector<Pose2> poses;
  for (int i = 0; i < num_poses; ++i) {
    const double a = 0.05 * i;
    poses.push_back({10.0 * std::cos(a), 7.0 * std::sin(a), a + 1.5707963});
  }
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal;
  DescriptorMatrix descriptors(num_poses, dim);
  for (Eigen::Index i = 0; i < descriptors.size(); ++i) descriptors.data()[i] = normal(rng);
  std::vector<int> anchor_frames;
  for (int i = 0; i < num_poses; i += anchor_every) anchor_frames.push_back(i);
  if (anchor_frames.back() != num_poses - 1) anchor_frames.push_back(num_poses - 1);
  absl::StatusOr<SparseMap> map = BuildSparseMap(poses, descriptors, anchor_frames, 0.01);
  EXPECT_TRUE(map.ok()) << map.status();
  return *std::move(map);
}

std::string AdapterBytes(int dim) {
  learn::AdapterConfig config;
  config.descriptor_dim = dim;
  config.hidden_dim = 8;
  return learn::EncodeAdapter(learn::Adapter::Initialize(config, 3), {"{\"epochs\":5}"});
}

MapFileContents Contents(const SparseMap& map, std::string adapter) {
  return MapFileContents{std::move(adapter), map, kBuild, kProvenance};
}

void PutU32(std::string* bytes, size_t offset, uint32_t v) {
  for (int i = 0; i < 4; ++i) (*bytes)[offset + i] = static_cast<char>(v >> (8 * i));
}
void PutU64(std::string* bytes, size_t offset, uint64_t v) {
  for (int i = 0; i < 8; ++i) (*bytes)[offset + i] = static_cast<char>(v >> (8 * i));
}
uint32_t GetU32(const std::string& bytes, size_t offset) {
  uint32_t v = 0;
  for (int i = 0; i < 4; ++i) {
    v |= static_cast<uint32_t>(static_cast<uint8_t>(bytes[offset + i])) << (8 * i);
  }
  return v;
}
uint64_t GetU64(const std::string& bytes, size_t offset) {
  uint64_t v = 0;
  for (int i = 0; i < 8; ++i) {
    v |= static_cast<uint64_t>(static_cast<uint8_t>(bytes[offset + i])) << (8 * i);
  }
  return v;
}
// Re-seals edited bytes: total size and checksum made consistent again, so a
// test reaches the check behind them.
void Reseal(std::string* bytes) {
  PutU64(bytes, kTotalSizeOffset, bytes->size());
  const size_t body = bytes->size() - 4;
  PutU32(bytes, body, flatvpr::Crc32(std::string_view(*bytes).substr(0, body)));
}
// Offset of the first anchor record (either version).
size_t AnchorsOffset(const std::string& bytes) {
  const size_t shift = GetU32(bytes, kVersionOffset) >= 2 ? 1 : 0;
  const size_t build_at = kAdapterOffset + shift + GetU64(bytes, kAdapterLengthOffset + shift);
  const size_t provenance_at = build_at + 4 + GetU32(bytes, build_at);
  return provenance_at + 4 + GetU32(bytes, provenance_at);
}

bool Contains(const absl::Status& status, std::string_view text) {
  return std::string_view(status.message().data(), status.message().size()).find(text) !=
         std::string_view::npos;
}

TEST(MapCodec, RoundTripIsBitExact) {
  const SparseMap map = MakeMap(200, 17, 24, 1);
  const std::string adapter = AdapterBytes(24);
  const std::string bytes = EncodeMapFile(Contents(map, adapter));
  EXPECT_EQ(GetU32(bytes, kVersionOffset), 1u);  // float32 keeps version 1
  absl::StatusOr<MapFileContents> decoded = DecodeMapFile(bytes);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_EQ(decoded->anchor_storage, FloatStorage::kFloat32);
  EXPECT_EQ(decoded->adapter_bytes, adapter);
  EXPECT_TRUE(learn::DecodeAdapter(decoded->adapter_bytes, 24).ok());
  EXPECT_EQ(decoded->build_parameters_json, kBuild);
  EXPECT_EQ(decoded->provenance_json, kProvenance);

  const SparseMap& out = decoded->sparse_map;
  ASSERT_EQ(out.num_anchors(), map.num_anchors());
  ASSERT_EQ(out.descriptor_dim(), 24);
  for (int a = 0; a < map.num_anchors(); ++a) {
    EXPECT_EQ(out.anchors()[a].frame_index, map.anchors()[a].frame_index);
    EXPECT_EQ(out.anchors()[a].pose.x_m, map.anchors()[a].pose.x_m);
    EXPECT_EQ(out.anchors()[a].pose.y_m, map.anchors()[a].pose.y_m);
    EXPECT_EQ(out.anchors()[a].pose.theta_rad, map.anchors()[a].pose.theta_rad);
    EXPECT_EQ(out.anchors()[a].arc_length_m, map.anchors()[a].arc_length_m);
  }
  EXPECT_EQ(std::memcmp(out.anchor_descriptors().data(), map.anchor_descriptors().data(),
                        map.anchor_descriptors().size() * sizeof(float)),
            0);
  ASSERT_EQ(out.polyline().num_vertices(), map.polyline().num_vertices());
  for (int v = 0; v < map.polyline().num_vertices(); ++v) {
    EXPECT_EQ(out.polyline().vertices()[v].x_m, map.polyline().vertices()[v].x_m);
    EXPECT_EQ(out.polyline().vertices()[v].theta_rad, map.polyline().vertices()[v].theta_rad);
    EXPECT_EQ(out.polyline().arc_lengths_m()[v], map.polyline().arc_lengths_m()[v]);
  }
  // Reconstructed pseudo-descriptors are identical bit for bit.
  absl::StatusOr<DescriptorMatrix> z_in = map.ReconstructEvery(0.37, nullptr);
  absl::StatusOr<DescriptorMatrix> z_out = out.ReconstructEvery(0.37, nullptr);
  ASSERT_TRUE(z_in.ok() && z_out.ok());
  ASSERT_EQ(z_in->rows(), z_out->rows());
  EXPECT_EQ(std::memcmp(z_in->data(), z_out->data(), z_in->size() * sizeof(float)), 0);
  EXPECT_EQ(out.StorageBytes(), map.StorageBytes());
  // Encoding is deterministic.
  EXPECT_EQ(EncodeMapFile(*decoded), bytes);
}

// A coded map of `map`'s polyline and descriptors: knots every 2 m, a PQ of
// `code_bytes` trained on random rows.
MapFileContents CodedContents(const SparseMap& anchors_map, int code_bytes, FloatStorage storage) {
  const int dim = anchors_map.descriptor_dim();
  std::mt19937 rng(11);
  std::normal_distribution<float> normal;
  DescriptorMatrix rows(300, dim);
  for (Eigen::Index i = 0; i < rows.size(); ++i) rows.data()[i] = normal(rng);
  ProductQuantizerOptions options;
  options.num_subspaces = code_bytes;
  options.num_centroids = 16;
  absl::StatusOr<ProductQuantizer> pq = ProductQuantizer::Train(rows, options);
  EXPECT_TRUE(pq.ok()) << pq.status();
  const Route& polyline = anchors_map.polyline();
  absl::StatusOr<std::vector<double>> knots =
      KnotArcLengths(polyline.start_arc_length_m(), polyline.end_arc_length_m(), 2.0);
  EXPECT_TRUE(knots.ok());
  DescriptorMatrix values = anchors_map.ReconstructAt(*knots);
  absl::StatusOr<CodedKnots> coded = EncodeKnots(values, 2.0, *pq);
  EXPECT_TRUE(coded.ok()) << coded.status();
  absl::StatusOr<SparseMap> decoded = DecodeKnots(polyline, nullptr, *coded, *pq);
  EXPECT_TRUE(decoded.ok()) << decoded.status();
  MapFileContents contents = Contents(*decoded, "AD");
  contents.anchor_storage = storage;
  contents.metric = Metric::kCosine;
  contents.coded = CodedSection{*coded, *pq};
  return contents;
}

TEST(MapCodec, CodedMapIsVersion4AndDecodesToItsKnots) {
  const SparseMap source = MakeMap(120, 30, 8, 21);
  const MapFileContents contents = CodedContents(source, 4, FloatStorage::kFloat32);
  const std::string bytes = EncodeMapFile(contents);
  EXPECT_EQ(static_cast<uint8_t>(bytes[kVersionOffset]), 4u);
  absl::StatusOr<MapFileContents> decoded = DecodeMapFile(bytes);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  ASSERT_TRUE(decoded->coded.has_value());
  EXPECT_EQ(decoded->coded->knots.codes, contents.coded->knots.codes);
  EXPECT_EQ(decoded->coded->knots.spacing_m, 2.0);
  EXPECT_EQ(decoded->coded->codebook.centroid_values(), contents.coded->codebook.centroid_values());
  EXPECT_EQ(decoded->metric, Metric::kCosine);
  EXPECT_TRUE(decoded->sparse_map.anchor_descriptors() == contents.sparse_map.anchor_descriptors());
  ASSERT_EQ(decoded->sparse_map.num_anchors(), contents.sparse_map.num_anchors());
  EXPECT_EQ(EncodeMapFile(*decoded), bytes);  // re-encoding reproduces the file
  // The map's own bytes: polyline and codes, not the codebook.
  EXPECT_EQ(MapStorageBytes(*decoded),
            int64_t{source.polyline().num_vertices()} * 32 +
                static_cast<int64_t>(contents.coded->knots.codes.size()) + 8);
  EXPECT_EQ(CodebookStorageBytes(*decoded), 16 * 8 * 4);

  // float16 codebooks halve it and decode to the rounded values.
  const MapFileContents half = CodedContents(source, 2, FloatStorage::kFloat16);
  absl::StatusOr<MapFileContents> half_decoded = DecodeMapFile(EncodeMapFile(half));
  ASSERT_TRUE(half_decoded.ok()) << half_decoded.status();
  EXPECT_EQ(CodebookStorageBytes(*half_decoded), 16 * 8 * 2);
  const std::vector<float>& c = half_decoded->coded->codebook.centroid_values();
  for (size_t i = 0; i < c.size(); ++i) {
    EXPECT_EQ(c[i], RoundTripFloat16(half.coded->codebook.centroid_values()[i]));
  }

  // Damage is DataLoss, whatever is truncated.
  for (size_t cut = 1; cut < bytes.size(); cut += 37) {
    EXPECT_EQ(DecodeMapFile(bytes.substr(0, cut)).status().code(), absl::StatusCode::kDataLoss)
        << cut;
  }
}

TEST(MapCodec, WritesLittleEndianHeaderAndExactSize) {
  const SparseMap map = MakeMap(30, 10, 4, 2);
  const std::string bytes = EncodeMapFile(Contents(map, "ADPT"));
  EXPECT_EQ(bytes.substr(0, 8), "FVPRMAP1");
  EXPECT_EQ(bytes.substr(kVersionOffset, 4), std::string("\x01\x00\x00\x00", 4));
  EXPECT_EQ(GetU64(bytes, kTotalSizeOffset), bytes.size());
  EXPECT_EQ(GetU32(bytes, kDescriptorDimOffset), 4u);
  EXPECT_EQ(GetU32(bytes, kAnchorCountOffset), static_cast<uint32_t>(map.num_anchors()));
  EXPECT_EQ(GetU32(bytes, kVertexCountOffset),
            static_cast<uint32_t>(map.polyline().num_vertices()));
  EXPECT_EQ(GetU64(bytes, kAdapterLengthOffset), 4u);
  EXPECT_EQ(bytes.substr(kAdapterOffset, 4), "ADPT");
  const size_t na = map.num_anchors();
  const size_t nv = map.polyline().num_vertices();
  EXPECT_EQ(bytes.size(), 40u + 4 + (4 + sizeof(kBuild) - 1) + (4 + sizeof(kProvenance) - 1) +
                              na * 36 + na * 4 * 4 + nv * 32 + 4);
}

TEST(MapCodec, MapWithoutAdapterRoundTrips) {
  const SparseMap map = MakeMap(50, 10, 8, 3);
  absl::StatusOr<MapFileContents> decoded =
      DecodeMapFile(EncodeMapFile(MapFileContents{"", map, "", ""}));
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_TRUE(decoded->adapter_bytes.empty());
  EXPECT_TRUE(decoded->build_parameters_json.empty());
  EXPECT_EQ(decoded->sparse_map.num_anchors(), map.num_anchors());
}

TEST(MapCodec, WrongMagicIsInvalidArgument) {
  std::string bytes = EncodeMapFile(Contents(MakeMap(30, 10, 4, 4), ""));
  bytes[3] = 'X';
  const absl::Status status = DecodeMapFile(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(Contains(status, "magic")) << status;
  EXPECT_EQ(DecodeMapFile("").status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(DecodeMapFile("FVPRADPT\x01\x00\x00\x00").status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(MapCodec, NewerVersionIsFailedPreconditionAndVersionZeroIsDataLoss) {
  std::string bytes = EncodeMapFile(Contents(MakeMap(30, 10, 4, 5), ""));
  ASSERT_EQ(kMapFileFormatVersion, 4u);
  PutU32(&bytes, kVersionOffset, 5);
  Reseal(&bytes);
  absl::Status status = DecodeMapFile(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(Contains(status, "version 5")) << status;
  // Newer is recognised even when the rest of the file is not understood.
  EXPECT_EQ(DecodeMapFile(bytes.substr(0, 12)).status().code(),
            absl::StatusCode::kFailedPrecondition);
  PutU32(&bytes, kVersionOffset, 0);
  Reseal(&bytes);
  EXPECT_EQ(DecodeMapFile(bytes).status().code(), absl::StatusCode::kDataLoss);
}

TEST(MapCodec, EveryTruncationIsDataLoss) {
  const std::string bytes = EncodeMapFile(Contents(MakeMap(30, 10, 4, 6), "ADPT"));
  for (size_t length = 1; length < bytes.size(); ++length) {
    const absl::Status status = DecodeMapFile(bytes.substr(0, length)).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << "length " << length << ": " << status;
  }
}

TEST(MapCodec, TrailingBytesAreDataLoss) {
  std::string bytes = EncodeMapFile(Contents(MakeMap(30, 10, 4, 7), ""));
  bytes += "junk";
  EXPECT_EQ(DecodeMapFile(bytes).status().code(), absl::StatusCode::kDataLoss);
  // Even when the size and checksum are made consistent with them.
  Reseal(&bytes);
  const absl::Status status = DecodeMapFile(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_TRUE(Contains(status, "records")) << status;
}

TEST(MapCodec, FlippingAnyBitIsDetected) {
  const std::string bytes = EncodeMapFile(Contents(MakeMap(12, 5, 3, 8), "AD"));
  ASSERT_TRUE(DecodeMapFile(bytes).ok());
  for (size_t i = 0; i < bytes.size(); ++i) {
    for (int bit = 0; bit < 8; ++bit) {
      std::string damaged = bytes;
      damaged[i] = static_cast<char>(damaged[i] ^ (1 << bit));
      EXPECT_FALSE(DecodeMapFile(damaged).ok()) << "byte " << i << " bit " << bit;
    }
  }
}

TEST(MapCodec, ChecksumMismatchIsDataLossNamingTheChecksum) {
  std::string bytes = EncodeMapFile(Contents(MakeMap(30, 10, 4, 9), ""));
  bytes[AnchorsOffset(bytes) + 5] ^= 0x40;
  const absl::Status status = DecodeMapFile(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_TRUE(Contains(status, "checksum")) << status;
}

TEST(MapCodec, NanDescriptorIsDataLossNamingTheAnchor) {
  const SparseMap map = MakeMap(30, 10, 4, 10);
  std::string bytes = EncodeMapFile(Contents(map, ""));
  const size_t descriptors_at = AnchorsOffset(bytes) + map.num_anchors() * 36;
  // Anchor 2, element 1.
  PutU32(&bytes, descriptors_at + (2 * 4 + 1) * 4,
         std::bit_cast<uint32_t>(std::numeric_limits<float>::quiet_NaN()));
  Reseal(&bytes);
  const absl::Status status = DecodeMapFile(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_TRUE(Contains(status, "anchor 2")) << status;
}

TEST(MapCodec, InfinitePolylineVertexIsDataLossNamingTheVertex) {
  const SparseMap map = MakeMap(30, 10, 4, 11);
  std::string bytes = EncodeMapFile(Contents(map, ""));
  const size_t vertices_at = AnchorsOffset(bytes) + map.num_anchors() * (36 + 16);
  PutU64(&bytes, vertices_at + 32 + 8,
         std::bit_cast<uint64_t>(std::numeric_limits<double>::infinity()));
  Reseal(&bytes);
  const absl::Status status = DecodeMapFile(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_TRUE(Contains(status, "polyline vertex 1")) << status;
}

TEST(MapCodec, NonIncreasingAnchorArcLengthsAreDataLoss) {
  const SparseMap map = MakeMap(30, 10, 4, 12);
  std::string bytes = EncodeMapFile(Contents(map, ""));
  // Anchor 1's arc length (offset 4 + 3·8 in its record) set to anchor 0's.
  const size_t anchors_at = AnchorsOffset(bytes);
  PutU64(&bytes, anchors_at + 36 + 28, GetU64(bytes, anchors_at + 28));
  Reseal(&bytes);
  const absl::Status status = DecodeMapFile(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_TRUE(Contains(status, "strictly increasing")) << status;
}

TEST(MapCodec, AbsurdCountsAreDataLossWithoutAllocating) {
  const std::string bytes = EncodeMapFile(Contents(MakeMap(30, 10, 4, 13), ""));
  {
    std::string damaged = bytes;
    PutU32(&damaged, kAnchorCountOffset, 0xFFFFFFFFu);
    Reseal(&damaged);
    EXPECT_EQ(DecodeMapFile(damaged).status().code(), absl::StatusCode::kDataLoss);
  }
  {
    std::string damaged = bytes;
    PutU32(&damaged, kDescriptorDimOffset, 0xFFFFFFFFu);
    Reseal(&damaged);
    const absl::Status status = DecodeMapFile(damaged).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "descriptor_dim")) << status;
  }
  {
    std::string damaged = bytes;
    PutU64(&damaged, kAdapterLengthOffset, ~uint64_t{0});
    Reseal(&damaged);
    const absl::Status status = DecodeMapFile(damaged).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "adapter length")) << status;
  }
  {
    std::string damaged = bytes;
    PutU32(&damaged, kAdapterOffset, 0x7FFFFFFFu);  // build parameters length
    Reseal(&damaged);
    const absl::Status status = DecodeMapFile(damaged).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "build parameters")) << status;
  }
  {
    std::string damaged = bytes;
    PutU32(&damaged, kVertexCountOffset, 1);
    Reseal(&damaged);
    EXPECT_EQ(DecodeMapFile(damaged).status().code(), absl::StatusCode::kDataLoss);
  }
}

// ---------------------------------------------------------------------------
// Format version 1 compatibility and float16 anchor storage (version 2).

// A version 1 file written by EncodeMapFile before version 2 existed (the
// code of commit 2ed72b9), for GoldenMapContents() below.
constexpr char kGoldenVersion1[] =
    "\x46\x56\x50\x52\x4d\x41\x50\x31\x01\x00\x00\x00\x08\x01\x00\x00"
    "\x00\x00\x00\x00\x02\x00\x00\x00\x03\x00\x00\x00\x02\x00\x00\x00"
    "\x02\x00\x00\x00\x00\x00\x00\x00\x41\x44\x07\x00\x00\x00\x7b\x22"
    "\x62\x22\x3a\x31\x7d\x07\x00\x00\x00\x7b\x22\x70\x22\x3a\x32\x7d"
    "\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00"
    "\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00"
    "\x00\x00\x00\x00\x05\x00\x00\x00\x00\x00\x00\x00\x00\x00\x04\x40"
    "\x00\x00\x00\x00\x00\x00\xe0\x3f\x00\x00\x00\x00\x00\x00\xd0\x3f"
    "\x66\x66\x66\x66\x66\x66\x04\x40\x09\x00\x00\x00\x00\x00\x00\x00"
    "\x00\x00\x10\x40\x00\x00\x00\x00\x00\x00\xf8\x3f\x00\x00\x00\x00"
    "\x00\x00\xe8\x3f\x00\x00\x00\x00\x00\x80\x11\x40\x00\xe0\xa7\xbf"
    "\x00\xe0\x8f\xbf\x00\xc0\x6f\xbf\x00\xc0\x3f\xbf\x00\xc0\x0f\xbf"
    "\x00\x80\xbf\xbe\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00"
    "\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00"
    "\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x10\x40\x00\x00\x00\x00"
    "\x00\x00\xf8\x3f\x00\x00\x00\x00\x00\x00\xe8\x3f\x00\x00\x00\x00"
    "\x00\x80\x11\x40\xb9\xfb\x79\xde";

std::string GoldenVersion1() { return std::string(kGoldenVersion1, sizeof(kGoldenVersion1) - 1); }

// Exact in float: (k − 7)·0.1875 + 2^−10.
float GoldenValue(int k) { return (k - 7) * 0.1875f + 1.0f / 1024; }

// What kGoldenVersion1 holds: 3 anchors of dimension 2, a 2-vertex polyline.
MapFileContents GoldenMapContents() {
  std::vector<Anchor> anchors = {{0, {0.0, 0.0, 0.0}, 0.0},
                                 {5, {2.5, 0.5, 0.25}, 2.55},
                                 {9, {4.0, 1.5, 0.75}, 4.375}};
  DescriptorMatrix z(3, 2);
  for (int k = 0; k < 6; ++k) z.data()[k] = GoldenValue(k);
  absl::StatusOr<Route> route = Route::Create({{0.0, 0.0, 0.0}, {4.0, 1.5, 0.75}}, {0.0, 4.375});
  EXPECT_TRUE(route.ok()) << route.status();
  absl::StatusOr<SparseMap> map = SparseMap::Create(std::move(anchors), z, *std::move(route));
  EXPECT_TRUE(map.ok()) << map.status();
  return MapFileContents{"AD", *std::move(map), R"({"b":1})", R"({"p":2})"};
}

void ExpectSameMap(const SparseMap& a, const SparseMap& b) {
  ASSERT_EQ(a.num_anchors(), b.num_anchors());
  ASSERT_EQ(a.descriptor_dim(), b.descriptor_dim());
  for (int i = 0; i < a.num_anchors(); ++i) {
    EXPECT_EQ(a.anchors()[i].frame_index, b.anchors()[i].frame_index);
    EXPECT_EQ(a.anchors()[i].pose.x_m, b.anchors()[i].pose.x_m);
    EXPECT_EQ(a.anchors()[i].pose.y_m, b.anchors()[i].pose.y_m);
    EXPECT_EQ(a.anchors()[i].pose.theta_rad, b.anchors()[i].pose.theta_rad);
    EXPECT_EQ(a.anchors()[i].arc_length_m, b.anchors()[i].arc_length_m);
  }
  EXPECT_EQ(std::memcmp(a.anchor_descriptors().data(), b.anchor_descriptors().data(),
                        a.anchor_descriptors().size() * sizeof(float)),
            0);
  ASSERT_EQ(a.polyline().num_vertices(), b.polyline().num_vertices());
  for (int v = 0; v < a.polyline().num_vertices(); ++v) {
    EXPECT_EQ(a.polyline().vertices()[v].x_m, b.polyline().vertices()[v].x_m);
    EXPECT_EQ(a.polyline().vertices()[v].y_m, b.polyline().vertices()[v].y_m);
    EXPECT_EQ(a.polyline().vertices()[v].theta_rad, b.polyline().vertices()[v].theta_rad);
    EXPECT_EQ(a.polyline().arc_lengths_m()[v], b.polyline().arc_lengths_m()[v]);
  }
}

MapFileContents Float16Contents(const SparseMap& map, std::string adapter) {
  MapFileContents contents = Contents(map, std::move(adapter));
  contents.anchor_storage = FloatStorage::kFloat16;
  return contents;
}

// `map` with every anchor descriptor value z replaced by RoundTripFloat16(z).
SparseMap RoundedToFloat16(const SparseMap& map) {
  DescriptorMatrix z = map.anchor_descriptors();
  for (Eigen::Index i = 0; i < z.size(); ++i) z.data()[i] = RoundTripFloat16(z.data()[i]);
  absl::StatusOr<SparseMap> rounded = SparseMap::Create(map.anchors(), z, map.polyline());
  EXPECT_TRUE(rounded.ok()) << rounded.status();
  return *std::move(rounded);
}

// A version 2 file with float32 storage, which EncodeMapFile never writes but
// the format allows: `v1` with the storage byte 0 inserted.
std::string AsVersion2Float32(std::string v1) {
  PutU32(&v1, kVersionOffset, 2);
  v1.insert(kStorageOffsetV2, 1, '\0');
  Reseal(&v1);
  return v1;
}

TEST(MapCodec, Version1FileWrittenBeforeVersion2DecodesBitExactly) {
  const std::string golden = GoldenVersion1();
  ASSERT_EQ(golden.size(), 264u);
  absl::StatusOr<MapFileContents> decoded = DecodeMapFile(golden);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  const MapFileContents expected = GoldenMapContents();
  EXPECT_EQ(decoded->anchor_storage, FloatStorage::kFloat32);
  EXPECT_EQ(decoded->adapter_bytes, "AD");
  EXPECT_EQ(decoded->build_parameters_json, expected.build_parameters_json);
  EXPECT_EQ(decoded->provenance_json, expected.provenance_json);
  ExpectSameMap(decoded->sparse_map, expected.sparse_map);
  for (int k = 0; k < 6; ++k) {
    EXPECT_EQ(decoded->sparse_map.anchor_descriptors().data()[k], GoldenValue(k)) << k;
  }
  // float32 is still written as version 1, byte for byte.
  EXPECT_EQ(EncodeMapFile(expected), golden);
  EXPECT_EQ(EncodeMapFile(*decoded), golden);
}

TEST(MapCodec, Float16RoundTripStoresTheFloat16RoundingOfEveryAnchorValue) {
  const SparseMap map = MakeMap(200, 17, 24, 1);
  const std::string adapter = AdapterBytes(24);
  const std::string bytes = EncodeMapFile(Float16Contents(map, adapter));
  EXPECT_EQ(bytes.substr(0, 8), "FVPRMAP1");
  EXPECT_EQ(GetU32(bytes, kVersionOffset), 2u);
  EXPECT_EQ(static_cast<uint8_t>(bytes[kStorageOffsetV2]), 1u);
  absl::StatusOr<MapFileContents> decoded = DecodeMapFile(bytes);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_EQ(decoded->anchor_storage, FloatStorage::kFloat16);
  EXPECT_EQ(decoded->adapter_bytes, adapter);
  EXPECT_EQ(decoded->build_parameters_json, kBuild);
  EXPECT_EQ(decoded->provenance_json, kProvenance);

  const DescriptorMatrix& z = map.anchor_descriptors();
  const DescriptorMatrix& z16 = decoded->sparse_map.anchor_descriptors();
  ASSERT_EQ(z16.rows(), z.rows());
  ASSERT_EQ(z16.cols(), z.cols());
  int changed = 0;
  for (Eigen::Index i = 0; i < z.size(); ++i) {
    ASSERT_EQ(std::bit_cast<uint32_t>(z16.data()[i]),
              std::bit_cast<uint32_t>(RoundTripFloat16(z.data()[i])))
        << "element " << i << " value " << z.data()[i];
    // Standard normal values: within half a float16 ulp (relative 2^−11, or
    // 2^−25 absolute in the subnormal range).
    EXPECT_LE(std::fabs(z16.data()[i] - z.data()[i]), 0x1p-11f * std::fabs(z.data()[i]) + 0x1p-25f);
    changed += z16.data()[i] != z.data()[i];
  }
  EXPECT_GT(changed, z.size() / 2);  // random floats are rarely float16 values
  // Everything but the descriptors is bit-exact.
  ExpectSameMap(decoded->sparse_map, RoundedToFloat16(map));
  // Decoding and re-encoding reproduces the file; encoding rounded values is exact.
  EXPECT_EQ(EncodeMapFile(*decoded), bytes);
  EXPECT_EQ(EncodeMapFile(Float16Contents(RoundedToFloat16(map), adapter)), bytes);
}

TEST(MapCodec, GoldenMapInFloat16HasTheExpectedBytes) {
  // GoldenValue(k) are float16 values too (multiples of 2^−10 below 2):
  // stored exactly, as little-endian binary16.
  const std::string bytes = EncodeMapFile([] {
    MapFileContents contents = GoldenMapContents();
    contents.anchor_storage = FloatStorage::kFloat16;
    return contents;
  }());
  EXPECT_EQ(bytes.size(), 264u + 1 - 6 * 2);
  const size_t descriptors_at = AnchorsOffset(bytes) + 3 * 36;
  for (int k = 0; k < 6; ++k) {
    const uint16_t bits =
        static_cast<uint16_t>(static_cast<uint8_t>(bytes[descriptors_at + 2 * k]) |
                              static_cast<uint8_t>(bytes[descriptors_at + 2 * k + 1]) << 8);
    EXPECT_EQ(bits, FloatToFloat16Bits(GoldenValue(k))) << k;
  }
  // k = 0: −1.3115234375 = −(1 + 319/1024) → 0xBD3F.
  EXPECT_EQ(static_cast<uint8_t>(bytes[descriptors_at]), 0x3Fu);
  EXPECT_EQ(static_cast<uint8_t>(bytes[descriptors_at + 1]), 0xBDu);
  absl::StatusOr<MapFileContents> decoded = DecodeMapFile(bytes);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  ExpectSameMap(decoded->sparse_map, GoldenMapContents().sparse_map);
}

TEST(MapCodec, FileSizeIsWhatTheStorageAccountingSays) {
  const SparseMap map = MakeMap(300, 23, 40, 14);
  const std::string adapter = AdapterBytes(40);
  const int64_t na = map.num_anchors();
  const int64_t nv = map.polyline().num_vertices();
  EXPECT_EQ(SparseMapStorageBytes(map, FloatStorage::kFloat32), map.StorageBytes());
  EXPECT_EQ(SparseMapStorageBytes(map, FloatStorage::kFloat32), na * (4 * 40 + 36) + nv * 32);
  EXPECT_EQ(SparseMapStorageBytes(map, FloatStorage::kFloat16), na * (2 * 40 + 36) + nv * 32);
  // Fixed header (40 bytes in version 1, 41 in version 2), the adapter and
  // the two texts with their lengths, the map's bytes, the checksum.
  const int64_t texts = static_cast<int64_t>(adapter.size()) + 4 + (sizeof(kBuild) - 1) + 4 +
                        (sizeof(kProvenance) - 1);
  EXPECT_EQ(static_cast<int64_t>(EncodeMapFile(Contents(map, adapter)).size()),
            40 + texts + SparseMapStorageBytes(map, FloatStorage::kFloat32) + 4);
  EXPECT_EQ(static_cast<int64_t>(EncodeMapFile(Float16Contents(map, adapter)).size()),
            41 + texts + SparseMapStorageBytes(map, FloatStorage::kFloat16) + 4);
}

TEST(MapCodec, Float16SaturatesValuesBeyondItsRange) {
  std::vector<Anchor> anchors = {{0, {0.0, 0.0, 0.0}, 0.0}, {1, {1.0, 0.0, 0.0}, 1.0}};
  DescriptorMatrix z(2, 3);
  z << 1e6f, -7e4f, 65519.0f, 0x1p-26f, -0.0f, 3.0f;
  absl::StatusOr<Route> route = Route::Create({{0.0, 0.0, 0.0}, {1.0, 0.0, 0.0}}, {0.0, 1.0});
  ASSERT_TRUE(route.ok());
  absl::StatusOr<SparseMap> map = SparseMap::Create(anchors, z, *route);
  ASSERT_TRUE(map.ok()) << map.status();
  absl::StatusOr<MapFileContents> decoded = DecodeMapFile(EncodeMapFile(Float16Contents(*map, "")));
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  const DescriptorMatrix& z16 = decoded->sparse_map.anchor_descriptors();
  EXPECT_EQ(z16(0, 0), 65504.0f);
  EXPECT_EQ(z16(0, 1), -65504.0f);
  EXPECT_EQ(z16(0, 2), 65504.0f);
  EXPECT_EQ(z16(1, 0), 0.0f);  // 2^−26 is below half the smallest subnormal
  EXPECT_TRUE(std::signbit(z16(1, 1)));
  EXPECT_EQ(z16(1, 2), 3.0f);
}

TEST(MapCodec, Version2WithFloat32StorageDecodes) {
  const SparseMap map = MakeMap(60, 9, 6, 15);
  const std::string v1 = EncodeMapFile(Contents(map, "ADPT"));
  const std::string v2 = AsVersion2Float32(v1);
  absl::StatusOr<MapFileContents> decoded = DecodeMapFile(v2);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_EQ(decoded->anchor_storage, FloatStorage::kFloat32);
  EXPECT_EQ(decoded->adapter_bytes, "ADPT");
  EXPECT_EQ(decoded->provenance_json, kProvenance);
  ExpectSameMap(decoded->sparse_map, map);
  EXPECT_EQ(EncodeMapFile(*decoded), v1);  // float32 is written as version 1
}

// Version 3 (issue 14): a cosine map stores its metric; L2 maps keep the
// older versions' bytes.
TEST(MapCodec, CosineMapsAreVersion3AndL2MapsKeepTheirVersion) {
  const SparseMap map = MakeMap(60, 9, 6, 21);
  for (const FloatStorage storage : {FloatStorage::kFloat32, FloatStorage::kFloat16}) {
    MapFileContents contents = Contents(map, "ADPT");
    contents.anchor_storage = storage;
    const std::string l2 = EncodeMapFile(contents);
    contents.metric = Metric::kCosine;
    const std::string cosine = EncodeMapFile(contents);
    EXPECT_EQ(static_cast<uint8_t>(l2[kVersionOffset]),
              storage == FloatStorage::kFloat32 ? 1u : 2u);
    EXPECT_EQ(static_cast<uint8_t>(cosine[kVersionOffset]), 3u);
    EXPECT_EQ(cosine.size(), l2.size() + (storage == FloatStorage::kFloat32 ? 2u : 1u));
    absl::StatusOr<MapFileContents> decoded = DecodeMapFile(cosine);
    ASSERT_TRUE(decoded.ok()) << decoded.status();
    EXPECT_EQ(decoded->metric, Metric::kCosine);
    EXPECT_EQ(decoded->anchor_storage, storage);
    EXPECT_EQ(decoded->adapter_bytes, "ADPT");
    EXPECT_EQ(EncodeMapFile(*decoded), cosine);  // re-encoding reproduces the file
    // The same map with L2 differs only in the metric (and the version).
    absl::StatusOr<MapFileContents> as_l2 = DecodeMapFile(l2);
    ASSERT_TRUE(as_l2.ok());
    EXPECT_EQ(as_l2->metric, Metric::kL2);
    ExpectSameMap(as_l2->sparse_map, decoded->sparse_map);
    EXPECT_EQ(as_l2->build_parameters_json, decoded->build_parameters_json);
  }
  // Old files rank by L2.
  EXPECT_EQ(DecodeMapFile(GoldenVersion1())->metric, Metric::kL2);
}

TEST(MapCodec, UnknownMetricCodeIsDataLoss) {
  MapFileContents contents = Contents(MakeMap(30, 10, 4, 22), "");
  contents.metric = Metric::kCosine;
  std::string bytes = EncodeMapFile(contents);
  for (const uint8_t code : {2, 255}) {
    std::string damaged = bytes;
    damaged[kStorageOffsetV2 + 1] = static_cast<char>(code);
    Reseal(&damaged);
    const absl::Status status = DecodeMapFile(damaged).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "metric")) << status;
  }
}

TEST(MapCodec, UnknownAnchorStorageCodeIsDataLoss) {
  std::string bytes = EncodeMapFile(Float16Contents(MakeMap(30, 10, 4, 16), ""));
  for (const uint8_t code : {2, 255}) {
    std::string damaged = bytes;
    damaged[kStorageOffsetV2] = static_cast<char>(code);
    Reseal(&damaged);
    const absl::Status status = DecodeMapFile(damaged).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "storage")) << status;
  }
}

TEST(MapCodec, StorageCodeThatDisagreesWithTheRecordsIsDataLoss) {
  const SparseMap map = MakeMap(30, 10, 4, 17);
  {
    // float16 records announced as float32.
    std::string bytes = EncodeMapFile(Float16Contents(map, ""));
    bytes[kStorageOffsetV2] = 0;
    Reseal(&bytes);
    const absl::Status status = DecodeMapFile(bytes).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "records")) << status;
  }
  {
    // float32 records announced as float16.
    std::string bytes = AsVersion2Float32(EncodeMapFile(Contents(map, "")));
    bytes[kStorageOffsetV2] = 1;
    Reseal(&bytes);
    const absl::Status status = DecodeMapFile(bytes).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "records")) << status;
  }
  {
    // A version 1 file relabelled version 2: its first adapter-length byte
    // reads as the storage code, and the rest is shifted.
    std::string bytes = EncodeMapFile(Contents(map, ""));
    PutU32(&bytes, kVersionOffset, 2);
    Reseal(&bytes);
    EXPECT_EQ(DecodeMapFile(bytes).status().code(), absl::StatusCode::kDataLoss);
  }
}

TEST(MapCodec, Float16EveryTruncationIsDataLoss) {
  const std::string bytes = EncodeMapFile(Float16Contents(MakeMap(30, 10, 4, 18), "ADPT"));
  ASSERT_TRUE(DecodeMapFile(bytes).ok());
  for (size_t length = 1; length < bytes.size(); ++length) {
    const absl::Status status = DecodeMapFile(bytes.substr(0, length)).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << "length " << length << ": " << status;
  }
  std::string longer = bytes + "xy";
  EXPECT_EQ(DecodeMapFile(longer).status().code(), absl::StatusCode::kDataLoss);
  Reseal(&longer);
  const absl::Status status = DecodeMapFile(longer).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_TRUE(Contains(status, "records")) << status;
}

TEST(MapCodec, Float16FlippingAnyBitIsDetected) {
  const std::string bytes = EncodeMapFile(Float16Contents(MakeMap(12, 5, 3, 19), "AD"));
  ASSERT_TRUE(DecodeMapFile(bytes).ok());
  for (size_t i = 0; i < bytes.size(); ++i) {
    for (int bit = 0; bit < 8; ++bit) {
      std::string damaged = bytes;
      damaged[i] = static_cast<char>(damaged[i] ^ (1 << bit));
      const absl::Status status = DecodeMapFile(damaged).status();
      ASSERT_FALSE(status.ok()) << "byte " << i << " bit " << bit;
      // Only the magic reads as "not a map file", only the version as "newer".
      if (status.code() == absl::StatusCode::kInvalidArgument) {
        EXPECT_LT(i, 8u);
      }
      if (status.code() == absl::StatusCode::kFailedPrecondition) {
        EXPECT_TRUE(i >= kVersionOffset && i < kVersionOffset + 4) << i;
      }
    }
  }
}

TEST(MapCodec, Float16InfiniteOrNanDescriptorIsDataLossNamingTheAnchor) {
  const SparseMap map = MakeMap(30, 10, 4, 20);
  const std::string bytes = EncodeMapFile(Float16Contents(map, ""));
  const size_t descriptors_at = AnchorsOffset(bytes) + map.num_anchors() * 36;
  for (const uint16_t bad : {uint16_t{0x7C00}, uint16_t{0xFC00}, uint16_t{0x7E00}}) {
    std::string damaged = bytes;
    // Anchor 1, element 3.
    damaged[descriptors_at + (1 * 4 + 3) * 2] = static_cast<char>(bad & 0xFF);
    damaged[descriptors_at + (1 * 4 + 3) * 2 + 1] = static_cast<char>(bad >> 8);
    Reseal(&damaged);
    const absl::Status status = DecodeMapFile(damaged).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "anchor 1 descriptor")) << status;
  }
}

TEST(MapCodec, Float16AbsurdCountsAreDataLossWithoutAllocating) {
  const std::string bytes = EncodeMapFile(Float16Contents(MakeMap(30, 10, 4, 21), ""));
  {
    std::string damaged = bytes;
    PutU32(&damaged, kAnchorCountOffset, 0xFFFFFFFFu);
    Reseal(&damaged);
    EXPECT_EQ(DecodeMapFile(damaged).status().code(), absl::StatusCode::kDataLoss);
  }
  {
    std::string damaged = bytes;
    PutU64(&damaged, kAdapterLengthOffset + 1, ~uint64_t{0});
    Reseal(&damaged);
    const absl::Status status = DecodeMapFile(damaged).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "adapter length")) << status;
  }
}

}  // namespace
}  // namespace flatvpr::map
