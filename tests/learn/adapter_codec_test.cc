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

namespace flatvpr::learn {
namespace {

// Field offsets of format version 1 (see adapter_codec.h).
constexpr size_t kVersionOffset = 8;
constexpr size_t kTotalSizeOffset = 12;
constexpr size_t kDescriptorDimOffset = 20;
constexpr size_t kHiddenDimOffset = 24;
constexpr size_t kResidualScaleOffset = 28;
constexpr size_t kBuildLengthOffset = 45;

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
  EXPECT_EQ(decoded->format_version, kAdapterFormatVersion);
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
  PutU32(&bytes, kVersionOffset, kAdapterFormatVersion + 1);
  Reseal(&bytes);
  const absl::Status status = DecodeAdapter(bytes).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_TRUE(Contains(status, "version 2")) << status;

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

}  // namespace
}  // namespace flatvpr::learn
