#include "core/common/byte_codec.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

namespace flatvpr {
namespace {

TEST(Crc32, MatchesTheStandardCheckValue) {
  EXPECT_EQ(Crc32("123456789"), 0xCBF43926u);
  EXPECT_EQ(Crc32(""), 0u);
}

TEST(ByteWriter, WritesLittleEndian) {
  ByteWriter w;
  w.U32(0x01020304u);
  w.F32(1.0f);
  ASSERT_EQ(w.out().size(), 8u);
  const std::string expected("\x04\x03\x02\x01\x00\x00\x80\x3f", 8);
  EXPECT_EQ(w.out(), expected);
}

TEST(ByteReader, RoundTripsEveryType) {
  ByteWriter w;
  w.U8(7);
  w.U32(0xDEADBEEFu);
  w.U64(0x0123456789ABCDEFull);
  w.F64(-0.0);
  w.F64(std::numeric_limits<double>::denorm_min());
  w.F32(3.5f);
  w.Bytes("xyz");
  w.U64(0);
  w.PatchU64(w.out().size() - 8, 42);
  ByteReader r(w.out(), "test data");
  uint8_t u8 = 0;
  uint32_t u32 = 0;
  uint64_t u64 = 0;
  double d0 = 1.0, d1 = 0.0;
  float f = 0.0f;
  std::string_view text;
  ASSERT_TRUE(r.U8("u8", &u8).ok());
  ASSERT_TRUE(r.U32("u32", &u32).ok());
  ASSERT_TRUE(r.U64("u64", &u64).ok());
  ASSERT_TRUE(r.F64("d0", &d0).ok());
  ASSERT_TRUE(r.F64("d1", &d1).ok());
  r.F32Unchecked(1, &f);
  ASSERT_TRUE(r.Bytes(3, "text", &text).ok());
  ASSERT_TRUE(r.U64("patched", &u64).ok());
  EXPECT_EQ(u8, 7);
  EXPECT_EQ(u32, 0xDEADBEEFu);
  EXPECT_TRUE(std::signbit(d0));
  EXPECT_EQ(d1, std::numeric_limits<double>::denorm_min());
  EXPECT_EQ(f, 3.5f);
  EXPECT_EQ(text, "xyz");
  EXPECT_EQ(u64, 42u);
  EXPECT_EQ(r.remaining(), 0u);
}

TEST(ByteReader, TruncationIsDataLossNamingTheField) {
  const std::string bytes("\x01\x02\x03", 3);
  ByteReader r(bytes, "map file");
  uint32_t v = 0;
  const absl::Status s = r.U32("anchor count", &v);
  EXPECT_EQ(s.code(), absl::StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("map file truncated while reading anchor count"), std::string::npos)
      << s;
  EXPECT_EQ(r.offset(), 0u);  // nothing consumed
}

}  // namespace
}  // namespace flatvpr
