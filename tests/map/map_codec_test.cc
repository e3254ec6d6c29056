#include "core/map/map_codec.h"

#include <gtest/gtest.h>

#include "core/common/byte_codec.h"

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "core/learn/adapter_codec.h"

namespace flatvpr::map {
namespace {

// Field offsets of format version 1 (see map_codec.h).
constexpr size_t kVersionOffset = 8;
constexpr size_t kTotalSizeOffset = 12;
constexpr size_t kDescriptorDimOffset = 20;
constexpr size_t kAnchorCountOffset = 24;
constexpr size_t kVertexCountOffset = 28;
constexpr size_t kAdapterLengthOffset = 32;
constexpr size_t kAdapterOffset = 40;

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
// Offset of the first anchor record.
size_t AnchorsOffset(const std::string& bytes) {
  const size_t build_at = kAdapterOffset + GetU64(bytes, kAdapterLengthOffset);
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
  absl::StatusOr<MapFileContents> decoded = DecodeMapFile(bytes);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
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
  PutU32(&bytes, kVersionOffset, 2);
  Reseal(&bytes);
  absl::Status status = DecodeMapFile(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(Contains(status, "version 2")) << status;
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

}  // namespace
}  // namespace flatvpr::map
