#include "core/learn/adapter_codec.h"

#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "gtest/gtest.h"

#include "core/common/byte_codec.h"
#include "core/common/float16.h"

namespace flatvpr::learn {
namespace {

// Field offsets of format version 1 (see adapter_codec.h); version 2 inserts
// the weight storage byte at offset 45, moving the rest by one.
constexpr size_t kVersionOffset = 8;
constexpr size_t kTotalSizeOffset = 12;
constexpr size_t kDescriptorDimOffset = 20;
constexpr size_t kHiddenDimOffset = 24;
constexpr size_t kResidualScaleOffset = 28;
constexpr size_t kBuildLengthOffset = 45;
constexpr size_t kStorageOffsetV2 = 45;

AdapterConfig Config(int descriptor_dim, int hidden_dim) {
  AdapterConfig config;
  config.descriptor_dim = descriptor_dim;
  config.hidden_dim = hidden_dim;
  config.residual_scale = 0.25;
  config.last_layer_init_scale = 0.5;
  return config;
}

AdapterBuildInfo Info() {
  return {R"({"epochs":500,"lr":1e-4,"seed":7,"sessions":["2012-04-29"]})"};
}

void PutU32(std::string* bytes, size_t offset, uint32_t v) {
  for (int i = 0; i < 4; ++i) (*bytes)[offset + i] = static_cast<char>(v >> (8 * i));
}
uint32_t GetU32(const std::string& bytes, size_t offset) {
  uint32_t v = 0;
  for (int i = 0; i < 4; ++i)
    v |= static_cast<uint32_t>(static_cast<uint8_t>(bytes[offset + i])) << (8 * i);
  return v;
}
// Re-seals edited bytes: total size and checksum made consistent again, so a
// test reaches the check behind them.
void Reseal(std::string* bytes) {
  for (int i = 0; i < 8; ++i) {
    (*bytes)[kTotalSizeOffset + i] =
        static_cast<char>(static_cast<uint64_t>(bytes->size()) >> (8 * i));
  }
  const size_t body = bytes->size() - 4;
  PutU32(bytes, body, flatvpr::Crc32(std::string_view(*bytes).substr(0, body)));
}

std::vector<std::vector<float>> Tensors(const Adapter& adapter) {
  std::vector<std::vector<float>> out;
  adapter.params().ForEach([&out](const char*, const float* data, int64_t size) {
    out.emplace_back(data, data + size);
  });
  return out;
}

bool BitEqual(const std::vector<std::vector<float>>& a, const std::vector<std::vector<float>>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i].size() != b[i].size() ||
        std::memcmp(a[i].data(), b[i].data(), a[i].size() * sizeof(float)) != 0) {
      return false;
    }
  }
  return true;
}

bool Contains(const absl::Status& status, std::string_view text) {
  return std::string_view(status.message().data(), status.message().size()).find(text) !=
         std::string_view::npos;
}

TEST(AdapterCodec, RoundTripIsBitExact) {
  const Adapter adapter = Adapter::Initialize(Config(16, 24), 5);
  const std::string bytes = EncodeAdapter(adapter, Info());
  const absl::StatusOr<DecodedAdapter> decoded = DecodeAdapter(bytes);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_EQ(decoded->format_version, 1u);  // float32 keeps version 1
  EXPECT_EQ(decoded->info.weight_storage, FloatStorage::kFloat32);
  EXPECT_EQ(decoded->info.build_parameters_json, Info().build_parameters_json);
  EXPECT_FALSE(decoded->adapter.is_identity());
  const AdapterConfig& config = decoded->adapter.config();
  EXPECT_EQ(config.descriptor_dim, 16);
  EXPECT_EQ(config.hidden_dim, 24);
  EXPECT_EQ(config.residual_scale, 0.25);
  EXPECT_EQ(config.last_layer_init_scale, 0.5);
  EXPECT_TRUE(BitEqual(Tensors(adapter), Tensors(decoded->adapter)));

  std::mt19937 rng(1);
  std::normal_distribution<float> normal;
  DescriptorMatrix f(9, 16);
  for (Eigen::Index i = 0; i < f.size(); ++i) f.data()[i] = normal(rng);
  const DescriptorMatrix z = adapter.Forward(f);
  const DescriptorMatrix z_decoded = decoded->adapter.Forward(f);
  EXPECT_EQ(std::memcmp(z.data(), z_decoded.data(), z.size() * sizeof(float)), 0);
  // Encoding is deterministic.
  EXPECT_EQ(EncodeAdapter(decoded->adapter, decoded->info), bytes);
}

TEST(AdapterCodec, WritesLittleEndianHeader) {
  const std::string bytes = EncodeAdapter(Adapter::Initialize(Config(4, 4), 1), {"{}"});
  EXPECT_EQ(bytes.substr(0, 8), "FVPRADPT");
  EXPECT_EQ(bytes.substr(kVersionOffset, 4), std::string("\x01\x00\x00\x00", 4));
  EXPECT_EQ(bytes.substr(kDescriptorDimOffset, 4), std::string("\x04\x00\x00\x00", 4));
  EXPECT_EQ(GetU32(bytes, kTotalSizeOffset), bytes.size());
  // 0.25 = 0x3FD0000000000000.
  EXPECT_EQ(bytes.substr(kResidualScaleOffset, 8),
            std::string("\x00\x00\x00\x00\x00\x00\xD0\x3F", 8));
  EXPECT_EQ(GetU32(bytes, kBuildLengthOffset), 2u);
  // header 49 + "{}" + count 4 + tensors + checksum 4;
  // tensors: names (2+2+8+8+2+2+8+8+2+2) + 10×(4 + 8) + 4·(16+4+4+4+16+4+4+4+16+4).
  EXPECT_EQ(bytes.size(), 49u + 2 + 4 + (44 + 120 + 4 * 76) + 4);
}

TEST(AdapterCodec, IdentityRoundTrips) {
  const std::string bytes = EncodeAdapter(Adapter::Identity(384), Info());
  const absl::StatusOr<DecodedAdapter> decoded = DecodeAdapter(bytes, 384);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_TRUE(decoded->adapter.is_identity());
  EXPECT_EQ(decoded->adapter.descriptor_dim(), 384);
}

TEST(AdapterCodec, ExpectedDescriptorDimMismatchIsInvalidArgumentNamingBoth) {
  const std::string bytes = EncodeAdapter(Adapter::Initialize(Config(16, 8), 2), Info());
  EXPECT_TRUE(DecodeAdapter(bytes, 16).ok());
  const absl::Status status = DecodeAdapter(bytes, 768).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(Contains(status, "16")) << status;
  EXPECT_TRUE(Contains(status, "768")) << status;
}

TEST(AdapterCodec, EveryTruncationIsDataLoss) {
  const std::string bytes = EncodeAdapter(Adapter::Initialize(Config(4, 4), 3), Info());
  for (size_t length = 0; length < bytes.size(); ++length) {
    const absl::Status status = DecodeAdapter(std::string_view(bytes).substr(0, length)).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << length << ": " << status;
  }
  const absl::Status status = DecodeAdapter(std::string_view(bytes).substr(0, 100)).status();
  EXPECT_TRUE(Contains(status, "truncated")) << status;
}

TEST(AdapterCodec, TrailingBytesAreDataLoss) {
  std::string bytes = EncodeAdapter(Adapter::Initialize(Config(4, 4), 3), Info());
  bytes += "xx";
  EXPECT_EQ(DecodeAdapter(bytes).status().code(), absl::StatusCode::kDataLoss);
  Reseal(&bytes);  // consistent size and checksum: the parser finds the extra bytes
  const absl::Status status = DecodeAdapter(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_TRUE(Contains(status, "unexpected bytes")) << status;
}

TEST(AdapterCodec, WrongMagicIsInvalidArgument) {
  std::string bytes = EncodeAdapter(Adapter::Initialize(Config(4, 4), 3), Info());
  bytes[3] = 'X';
  const absl::Status status = DecodeAdapter(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_TRUE(Contains(status, "magic")) << status;
  EXPECT_EQ(DecodeAdapter("PK\x03\x04").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(AdapterCodec, NewerVersionIsFailedPrecondition) {
  std::string bytes = EncodeAdapter(Adapter::Initialize(Config(4, 4), 3), Info());
  ASSERT_EQ(kAdapterFormatVersion, 2u);
  PutU32(&bytes, kVersionOffset, kAdapterFormatVersion + 1);
  Reseal(&bytes);
  const absl::Status status = DecodeAdapter(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(Contains(status, "version 3")) << status;

  PutU32(&bytes, kVersionOffset, 0);
  Reseal(&bytes);
  EXPECT_EQ(DecodeAdapter(bytes).status().code(), absl::StatusCode::kDataLoss);
}

TEST(AdapterCodec, ChecksumMismatchIsDataLoss) {
  std::string bytes = EncodeAdapter(Adapter::Initialize(Config(4, 4), 3), Info());
  bytes[bytes.size() / 2] ^= 0x10;
  const absl::Status status = DecodeAdapter(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_TRUE(Contains(status, "checksum")) << status;
}

TEST(AdapterCodec, DimensionsThatDisagreeWithTensorsAreDataLoss) {
  std::string bytes = EncodeAdapter(Adapter::Initialize(Config(4, 4), 3), Info());
  PutU32(&bytes, kHiddenDimOffset, 3);  // tensors are 4-wide
  Reseal(&bytes);
  const absl::Status status = DecodeAdapter(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_TRUE(Contains(status, "w1")) << status;
}

TEST(AdapterCodec, AbsurdSizesAreDataLossWithoutAllocating) {
  const std::string original = EncodeAdapter(Adapter::Initialize(Config(4, 4), 3), Info());
  {
    // 65536 × 65536 would need tens of GB: rejected from the file size.
    std::string bytes = original;
    PutU32(&bytes, kDescriptorDimOffset, 1u << 16);
    PutU32(&bytes, kHiddenDimOffset, 1u << 16);
    Reseal(&bytes);
    const absl::Status status = DecodeAdapter(bytes).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "hidden_dim")) << status;
  }
  {
    std::string bytes = original;
    PutU32(&bytes, kDescriptorDimOffset, 0xFFFFFFFFu);
    Reseal(&bytes);
    const absl::Status status = DecodeAdapter(bytes).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "descriptor_dim")) << status;
  }
  {
    std::string bytes = original;
    PutU32(&bytes, kBuildLengthOffset, 0xFFFFFFF0u);
    Reseal(&bytes);
    const absl::Status status = DecodeAdapter(bytes).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "build parameters")) << status;
  }
  {
    std::string bytes = original;
    // The first tensor's name length (after the build parameters and the
    // tensor count).
    const size_t name_length_offset =
        kBuildLengthOffset + 4 + Info().build_parameters_json.size() + 4;
    ASSERT_EQ(GetU32(bytes, name_length_offset), 2u);
    PutU32(&bytes, name_length_offset, 0x7FFFFFFFu);
    Reseal(&bytes);
    const absl::Status status = DecodeAdapter(bytes).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "name length")) << status;
  }
}

TEST(AdapterCodec, InvalidConfigIsDataLossNamingTheField) {
  std::string bytes = EncodeAdapter(Adapter::Initialize(Config(4, 4), 3), Info());
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const uint64_t bits = std::bit_cast<uint64_t>(nan);
  for (int i = 0; i < 8; ++i) bytes[kResidualScaleOffset + i] = static_cast<char>(bits >> (8 * i));
  Reseal(&bytes);
  const absl::Status status = DecodeAdapter(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_TRUE(Contains(status, "residual_scale")) << status;
}

TEST(AdapterCodec, NonFiniteWeightsAreDataLossNamingTheTensor) {
  for (const float bad :
       {std::numeric_limits<float>::quiet_NaN(), std::numeric_limits<float>::infinity()}) {
    Adapter adapter = Adapter::Initialize(Config(4, 4), 3);
    adapter.mutable_params().w2(1, 2) = bad;
    const absl::Status status = DecodeAdapter(EncodeAdapter(adapter, Info())).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "w2")) << status;
    EXPECT_TRUE(Contains(status, std::isnan(bad) ? "NaN" : "infinite")) << status;
  }
}

TEST(AdapterCodec, EverySingleByteCorruptionIsDetected) {
  const std::string original = EncodeAdapter(Adapter::Initialize(Config(4, 4), 3), Info());
  for (size_t i = 0; i < original.size(); ++i) {
    for (const uint8_t mask : {0x01, 0x80, 0xFF}) {
      std::string bytes = original;
      bytes[i] = static_cast<char>(static_cast<uint8_t>(bytes[i]) ^ mask);
      const absl::Status status = DecodeAdapter(bytes).status();
      ASSERT_FALSE(status.ok()) << "byte " << i << " mask " << int{mask};
      EXPECT_TRUE(status.code() == absl::StatusCode::kDataLoss ||
                  status.code() == absl::StatusCode::kInvalidArgument ||
                  status.code() == absl::StatusCode::kFailedPrecondition)
          << "byte " << i << ": " << status;
      // Only the magic may read as "not an adapter", only the version as "newer".
      if (status.code() == absl::StatusCode::kInvalidArgument) {
        EXPECT_LT(i, 8u);
      }
      if (status.code() == absl::StatusCode::kFailedPrecondition) {
        EXPECT_TRUE(i >= kVersionOffset && i < kVersionOffset + 4) << i;
      }
    }
  }
}

// ---------------------------------------------------------------------------
// Format version 1 compatibility and float16 weight storage (version 2).

// A version 1 file written by EncodeAdapter before version 2 existed (the
// code of commit 2ed72b9), for GoldenAdapter() below.
constexpr char kGoldenVersion1[] =
    "\x46\x56\x50\x52\x41\x44\x50\x54\x01\x00\x00\x00\x4c\x01\x00\x00"
    "\x00\x00\x00\x00\x02\x00\x00\x00\x02\x00\x00\x00\x00\x00\x00\x00"
    "\x00\x00\xd0\x3f\x00\x00\x00\x00\x00\x00\xe0\x3f\x00\x07\x00\x00"
    "\x00\x7b\x22\x65\x22\x3a\x33\x7d\x0a\x00\x00\x00\x02\x00\x00\x00"
    "\x77\x31\x04\x00\x00\x00\x00\x00\x00\x00\x00\xe0\xa7\xbf\x00\xe0"
    "\x8f\xbf\x00\xc0\x6f\xbf\x00\xc0\x3f\xbf\x02\x00\x00\x00\x62\x31"
    "\x02\x00\x00\x00\x00\x00\x00\x00\x00\xc0\x0f\xbf\x00\x80\xbf\xbe"
    "\x08\x00\x00\x00\x6c\x6e\x31\x5f\x67\x61\x69\x6e\x02\x00\x00\x00"
    "\x00\x00\x00\x00\x00\x00\x3f\xbe\x00\x00\x80\x3a\x08\x00\x00\x00"
    "\x6c\x6e\x31\x5f\x62\x69\x61\x73\x02\x00\x00\x00\x00\x00\x00\x00"
    "\x00\x00\x41\x3e\x00\x80\xc0\x3e\x02\x00\x00\x00\x77\x32\x04\x00"
    "\x00\x00\x00\x00\x00\x00\x00\x40\x10\x3f\x00\x40\x40\x3f\x00\x40"
    "\x70\x3f\x00\x20\x90\x3f\x02\x00\x00\x00\x62\x32\x02\x00\x00\x00"
    "\x00\x00\x00\x00\x00\x20\xa8\x3f\x00\x20\xc0\x3f\x08\x00\x00\x00"
    "\x6c\x6e\x32\x5f\x67\x61\x69\x6e\x02\x00\x00\x00\x00\x00\x00\x00"
    "\x00\x20\xd8\x3f\x00\x20\xf0\x3f\x08\x00\x00\x00\x6c\x6e\x32\x5f"
    "\x62\x69\x61\x73\x02\x00\x00\x00\x00\x00\x00\x00\x00\x10\x04\x40"
    "\x00\x10\x10\x40\x02\x00\x00\x00\x77\x33\x04\x00\x00\x00\x00\x00"
    "\x00\x00\x00\x10\x1c\x40\x00\x10\x28\x40\x00\x10\x34\x40\x00\x10"
    "\x40\x40\x02\x00\x00\x00\x62\x33\x02\x00\x00\x00\x00\x00\x00\x00"
    "\x00\x10\x4c\x40\x00\x10\x58\x40\xdf\x29\xa1\x75";

std::string GoldenVersion1() { return std::string(kGoldenVersion1, sizeof(kGoldenVersion1) - 1); }

// Exact in float: (k − 7)·0.1875 + 2^−10.
float GoldenValue(int k) { return (k - 7) * 0.1875f + 1.0f / 1024; }

// What kGoldenVersion1 holds: D = H = 2, scalar k (in ForEach order) GoldenValue(k).
Adapter GoldenAdapter() {
  const AdapterConfig config = Config(2, 2);
  Adapter::Params params = Adapter::Params::Zero(config);
  int k = 0;
  params.ForEach([&k](const char*, float* data, int64_t size) {
    for (int64_t i = 0; i < size; ++i) data[i] = GoldenValue(k++);
  });
  return Adapter::FromParams(config, std::move(params));
}

AdapterBuildInfo Float16Info() {
  AdapterBuildInfo info = Info();
  info.weight_storage = FloatStorage::kFloat16;
  return info;
}

// `adapter` with every weight w replaced by RoundTripFloat16(w).
Adapter RoundedToFloat16(const Adapter& adapter) {
  Adapter::Params params = adapter.params();
  params.ForEach([](const char*, float* data, int64_t size) {
    for (int64_t i = 0; i < size; ++i) data[i] = RoundTripFloat16(data[i]);
  });
  return Adapter::FromParams(adapter.config(), std::move(params));
}

// A version 2 file with float32 storage, which EncodeAdapter never writes but
// the format allows: `v1` with the storage byte 0 inserted.
std::string AsVersion2Float32(std::string v1) {
  PutU32(&v1, kVersionOffset, 2);
  v1.insert(kStorageOffsetV2, 1, '\0');
  Reseal(&v1);
  return v1;
}

TEST(AdapterCodec, Version1FileWrittenBeforeVersion2DecodesBitExactly) {
  const std::string golden = GoldenVersion1();
  ASSERT_EQ(golden.size(), 332u);
  const absl::StatusOr<DecodedAdapter> decoded = DecodeAdapter(golden, 2);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_EQ(decoded->format_version, 1u);
  EXPECT_EQ(decoded->info.weight_storage, FloatStorage::kFloat32);
  EXPECT_EQ(decoded->info.build_parameters_json, R"({"e":3})");
  const AdapterConfig& config = decoded->adapter.config();
  EXPECT_EQ(config.descriptor_dim, 2);
  EXPECT_EQ(config.hidden_dim, 2);
  EXPECT_EQ(config.residual_scale, 0.25);
  EXPECT_EQ(config.last_layer_init_scale, 0.5);
  const Adapter expected = GoldenAdapter();
  EXPECT_TRUE(BitEqual(Tensors(decoded->adapter), Tensors(expected)));
  EXPECT_EQ(decoded->adapter.params().NumScalars(), 26);
  EXPECT_EQ(decoded->adapter.params().b3(1), GoldenValue(25));
  // float32 is still written as version 1, byte for byte.
  EXPECT_EQ(EncodeAdapter(expected, {R"({"e":3})"}), golden);
  EXPECT_EQ(EncodeAdapter(decoded->adapter, decoded->info), golden);
}

TEST(AdapterCodec, Float16RoundTripStoresTheFloat16RoundingOfEveryWeight) {
  const Adapter adapter = Adapter::Initialize(Config(16, 24), 5);
  const std::string bytes = EncodeAdapter(adapter, Float16Info());
  EXPECT_EQ(bytes.substr(0, 8), "FVPRADPT");
  EXPECT_EQ(GetU32(bytes, kVersionOffset), 2u);
  EXPECT_EQ(static_cast<uint8_t>(bytes[kStorageOffsetV2]), 1u);
  const absl::StatusOr<DecodedAdapter> decoded = DecodeAdapter(bytes, 16);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_EQ(decoded->format_version, 2u);
  EXPECT_EQ(decoded->info.weight_storage, FloatStorage::kFloat16);
  EXPECT_EQ(decoded->info.build_parameters_json, Info().build_parameters_json);
  const AdapterConfig& config = decoded->adapter.config();
  EXPECT_EQ(config.hidden_dim, 24);
  EXPECT_EQ(config.residual_scale, 0.25);
  EXPECT_EQ(config.last_layer_init_scale, 0.5);

  const std::vector<std::vector<float>> original = Tensors(adapter);
  const std::vector<std::vector<float>> stored = Tensors(decoded->adapter);
  ASSERT_EQ(stored.size(), 10u);
  int64_t changed = 0;
  int64_t total = 0;
  for (size_t t = 0; t < original.size(); ++t) {
    ASSERT_EQ(stored[t].size(), original[t].size());
    for (size_t i = 0; i < original[t].size(); ++i) {
      ASSERT_EQ(std::bit_cast<uint32_t>(stored[t][i]),
                std::bit_cast<uint32_t>(RoundTripFloat16(original[t][i])))
          << "tensor " << t << " element " << i << " value " << original[t][i];
      changed += stored[t][i] != original[t][i];
      ++total;
    }
  }
  EXPECT_GT(changed, total / 2);  // the uniform initial weights: LayerNorm 1/0 are exact
  // The decoded adapter is the float32 adapter with rounded weights.
  const Adapter rounded = RoundedToFloat16(adapter);
  EXPECT_TRUE(BitEqual(stored, Tensors(rounded)));
  std::mt19937 rng(2);
  std::normal_distribution<float> normal;
  DescriptorMatrix f(5, 16);
  for (Eigen::Index i = 0; i < f.size(); ++i) f.data()[i] = normal(rng);
  const DescriptorMatrix z = rounded.Forward(f);
  const DescriptorMatrix z_decoded = decoded->adapter.Forward(f);
  EXPECT_EQ(std::memcmp(z.data(), z_decoded.data(), z.size() * sizeof(float)), 0);
  // Decoding and re-encoding reproduces the file; encoding rounded weights is exact.
  EXPECT_EQ(EncodeAdapter(decoded->adapter, decoded->info), bytes);
  EXPECT_EQ(EncodeAdapter(rounded, Float16Info()), bytes);
}

TEST(AdapterCodec, Float16FileSizeHalvesTheWeightBytes) {
  for (const auto& [d, h] : {std::pair{4, 4}, std::pair{16, 24}, std::pair{384, 512}}) {
    const Adapter adapter = Adapter::Initialize(Config(d, h), 1);
    const int64_t scalars = adapter.params().NumScalars();
    ASSERT_EQ(scalars, 2 * d * h + h * h + 6 * h + d);
    const int64_t text = static_cast<int64_t>(Info().build_parameters_json.size());
    // Header up to the text length (49 bytes in version 1, 50 in version 2),
    // text, tensor count, names (44 bytes) with their lengths and counts
    // (10 × 12), weights, checksum.
    const int64_t fixed = text + 4 + 44 + 120 + 4;
    EXPECT_EQ(static_cast<int64_t>(EncodeAdapter(adapter, Info()).size()),
              49 + fixed + 4 * scalars);
    EXPECT_EQ(static_cast<int64_t>(EncodeAdapter(adapter, Float16Info()).size()),
              50 + fixed + 2 * scalars);
  }
}

TEST(AdapterCodec, Float16IdentityRoundTrips) {
  const std::string bytes = EncodeAdapter(Adapter::Identity(384), Float16Info());
  EXPECT_EQ(GetU32(bytes, kVersionOffset), 2u);
  const absl::StatusOr<DecodedAdapter> decoded = DecodeAdapter(bytes, 384);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_TRUE(decoded->adapter.is_identity());
  EXPECT_EQ(decoded->info.weight_storage, FloatStorage::kFloat16);
  EXPECT_EQ(EncodeAdapter(decoded->adapter, decoded->info), bytes);
}

TEST(AdapterCodec, Float16SaturatesFiniteWeightsBeyondItsRange) {
  Adapter adapter = Adapter::Initialize(Config(4, 4), 3);
  adapter.mutable_params().w1(0, 0) = 1e5f;
  adapter.mutable_params().b3(2) = -7e4f;
  adapter.mutable_params().ln1_gain(1) = 0x1p-26f;  // below half the smallest subnormal
  const absl::StatusOr<DecodedAdapter> decoded =
      DecodeAdapter(EncodeAdapter(adapter, Float16Info()));
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_EQ(decoded->adapter.params().w1(0, 0), 65504.0f);
  EXPECT_EQ(decoded->adapter.params().b3(2), -65504.0f);
  EXPECT_EQ(decoded->adapter.params().ln1_gain(1), 0.0f);
}

TEST(AdapterCodec, Float16NonFiniteWeightsAreDataLossNamingTheTensor) {
  for (const float bad :
       {std::numeric_limits<float>::quiet_NaN(), -std::numeric_limits<float>::infinity()}) {
    Adapter adapter = Adapter::Initialize(Config(4, 4), 3);
    adapter.mutable_params().ln2_bias(3) = bad;
    const absl::Status status = DecodeAdapter(EncodeAdapter(adapter, Float16Info())).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "ln2_bias element 3")) << status;
    EXPECT_TRUE(Contains(status, std::isnan(bad) ? "NaN" : "infinite")) << status;
  }
}

TEST(AdapterCodec, Version2WithFloat32StorageDecodes) {
  const Adapter adapter = Adapter::Initialize(Config(8, 4), 4);
  const std::string v1 = EncodeAdapter(adapter, Info());
  const std::string v2 = AsVersion2Float32(v1);
  const absl::StatusOr<DecodedAdapter> decoded = DecodeAdapter(v2);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_EQ(decoded->format_version, 2u);
  EXPECT_EQ(decoded->info.weight_storage, FloatStorage::kFloat32);
  EXPECT_EQ(decoded->info.build_parameters_json, Info().build_parameters_json);
  EXPECT_TRUE(BitEqual(Tensors(decoded->adapter), Tensors(adapter)));
  EXPECT_EQ(EncodeAdapter(decoded->adapter, decoded->info), v1);  // written as version 1
}

TEST(AdapterCodec, UnknownWeightStorageCodeIsDataLoss) {
  const std::string bytes = EncodeAdapter(Adapter::Initialize(Config(4, 4), 3), Float16Info());
  for (const uint8_t code : {2, 128}) {
    std::string damaged = bytes;
    damaged[kStorageOffsetV2] = static_cast<char>(code);
    Reseal(&damaged);
    const absl::Status status = DecodeAdapter(damaged).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
    EXPECT_TRUE(Contains(status, "weight storage")) << status;
  }
}

TEST(AdapterCodec, StorageCodeThatDisagreesWithTheTensorsIsDataLoss) {
  const Adapter adapter = Adapter::Initialize(Config(4, 4), 3);
  {
    // float16 tensors announced as float32: the first tensor overruns.
    std::string bytes = EncodeAdapter(adapter, Float16Info());
    bytes[kStorageOffsetV2] = 0;
    Reseal(&bytes);
    EXPECT_EQ(DecodeAdapter(bytes).status().code(), absl::StatusCode::kDataLoss);
  }
  {
    // float32 tensors announced as float16: the second tensor's name is
    // read inside the first tensor's weights.
    std::string bytes = AsVersion2Float32(EncodeAdapter(adapter, Info()));
    bytes[kStorageOffsetV2] = 1;
    Reseal(&bytes);
    EXPECT_EQ(DecodeAdapter(bytes).status().code(), absl::StatusCode::kDataLoss);
  }
  {
    // A version 1 file relabelled version 2.
    std::string bytes = EncodeAdapter(adapter, Info());
    PutU32(&bytes, kVersionOffset, 2);
    Reseal(&bytes);
    EXPECT_EQ(DecodeAdapter(bytes).status().code(), absl::StatusCode::kDataLoss);
  }
}

TEST(AdapterCodec, Float16EveryTruncationAndTrailingBytesAreDataLoss) {
  const std::string bytes = EncodeAdapter(Adapter::Initialize(Config(4, 4), 3), Float16Info());
  ASSERT_TRUE(DecodeAdapter(bytes).ok());
  for (size_t length = 0; length < bytes.size(); ++length) {
    const absl::Status status = DecodeAdapter(std::string_view(bytes).substr(0, length)).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << length << ": " << status;
  }
  std::string longer = bytes + "xx";
  EXPECT_EQ(DecodeAdapter(longer).status().code(), absl::StatusCode::kDataLoss);
  Reseal(&longer);
  const absl::Status status = DecodeAdapter(longer).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_TRUE(Contains(status, "unexpected bytes")) << status;
}

TEST(AdapterCodec, Float16AbsurdSizesAreDataLossWithoutAllocating) {
  std::string bytes = EncodeAdapter(Adapter::Initialize(Config(4, 4), 3), Float16Info());
  PutU32(&bytes, kDescriptorDimOffset, 1u << 16);
  PutU32(&bytes, kHiddenDimOffset, 1u << 16);
  Reseal(&bytes);
  const absl::Status status = DecodeAdapter(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_TRUE(Contains(status, "hidden_dim")) << status;
}

TEST(AdapterCodec, Float16EverySingleByteCorruptionIsDetected) {
  const std::string original = EncodeAdapter(Adapter::Initialize(Config(4, 4), 3), Float16Info());
  for (size_t i = 0; i < original.size(); ++i) {
    for (const uint8_t mask : {0x01, 0x80, 0xFF}) {
      std::string bytes = original;
      bytes[i] = static_cast<char>(static_cast<uint8_t>(bytes[i]) ^ mask);
      const absl::Status status = DecodeAdapter(bytes).status();
      ASSERT_FALSE(status.ok()) << "byte " << i << " mask " << int{mask};
      EXPECT_TRUE(status.code() == absl::StatusCode::kDataLoss ||
                  status.code() == absl::StatusCode::kInvalidArgument ||
                  status.code() == absl::StatusCode::kFailedPrecondition)
          << "byte " << i << ": " << status;
      if (status.code() == absl::StatusCode::kInvalidArgument) {
        EXPECT_LT(i, 8u);
      }
      if (status.code() == absl::StatusCode::kFailedPrecondition) {
        EXPECT_TRUE(i >= kVersionOffset && i < kVersionOffset + 4) << i;
      }
    }
  }
}

}  // namespace
}  // namespace flatvpr::learn
