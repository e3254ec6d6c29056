#include "core/io/text.h"

#include <string>

#include <gtest/gtest.h>

namespace flatvpr {
namespace {

TEST(TextTest, PrintableUtf8PassesAndEveryKindOfUnprintableIsFound) {
  EXPECT_EQ(FirstUnprintable("2012-01-08 winter"), std::string_view::npos);
  EXPECT_EQ(FirstUnprintable("Öresund \xE6\x9D\xB1\xE4\xBA\xAC"), std::string_view::npos);  // 東京
  EXPECT_EQ(FirstUnprintable(""), std::string_view::npos);
  EXPECT_EQ(FirstUnprintable("ab\x1b[31m"), 2u);            // ESC
  EXPECT_EQ(FirstUnprintable("a\nb"), 1u);                  // LF
  EXPECT_EQ(FirstUnprintable("a\rb"), 1u);                  // CR
  EXPECT_EQ(FirstUnprintable("x\x7f"), 1u);                 // DEL
  EXPECT_EQ(FirstUnprintable("x\xC2\x85"), 1u);             // U+0085, a C1 control
  EXPECT_EQ(FirstUnprintable("abc\xE2\x80\xAEtxt.exe"), 3u);  // U+202E RIGHT-TO-LEFT OVERRIDE
  EXPECT_EQ(FirstUnprintable("\xE2\x81\xA6x"), 0u);         // U+2066 LEFT-TO-RIGHT ISOLATE
  EXPECT_EQ(FirstUnprintable("\xE2\x80\x8F"), 0u);          // U+200F RIGHT-TO-LEFT MARK
  EXPECT_EQ(FirstUnprintable("ok\xC3"), 2u);                // truncated sequence
  EXPECT_EQ(FirstUnprintable("\xC0\xAF"), 0u);              // overlong '/'
  EXPECT_EQ(FirstUnprintable("\xED\xA0\x80"), 0u);          // a UTF-16 surrogate
  EXPECT_EQ(FirstUnprintable("\xF4\x90\x80\x80"), 0u);      // above U+10FFFF
  EXPECT_EQ(FirstUnprintable("a\x80"), 1u);                 // a stray continuation byte
  EXPECT_EQ(FirstUnprintable(std::string("a\0b", 3)), 1u);  // NUL
}

TEST(TextTest, ValidationNamesTheFieldTheLimitAndTheByte) {
  EXPECT_TRUE(ValidatePrintableText("session name", "spring", 256, false).ok());
  const absl::Status empty = ValidatePrintableText("session name", "", 256, false);
  EXPECT_EQ(empty.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(empty.message().find("session name is empty"), std::string::npos);
  EXPECT_TRUE(ValidatePrintableText("label", "", 256, true).ok());
  const absl::Status long_name = ValidatePrintableText("map name", std::string(257, 'a'), 256, false);
  EXPECT_NE(long_name.message().find("257 bytes, the limit is 256"), std::string::npos) << long_name;
  const absl::Status bidi = ValidatePrintableText("map name", "x\xE2\x80\xAE", 256, false);
  EXPECT_EQ(bidi.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bidi.message().find("byte 1 (0xe2)"), std::string::npos) << bidi;
}

TEST(TextTest, EscapedTextIsPrintableAndKeepsWhatWasPrintable) {
  EXPECT_EQ(EscapeUntrusted("plain name"), "plain name");
  EXPECT_EQ(EscapeUntrusted("Öresund"), "Öresund");
  EXPECT_EQ(EscapeUntrusted("a\nrpc method=forged"), "a\\u000arpc method=forged");
  EXPECT_EQ(EscapeUntrusted("\x1b[2J"), "\\u001b[2J");
  EXPECT_EQ(EscapeUntrusted("say \"hi\" \\ bye"), "say \\\"hi\\\" \\\\ bye");
  EXPECT_EQ(EscapeUntrusted("evil\xE2\x80\xAEgpj.exe"), "evil\\u202egpj.exe");
  EXPECT_EQ(EscapeUntrusted("bad\xff\xC3"), "bad\\xff\\xc3");
  // Whatever goes in, what comes out is printable.
  const std::string all = [] {
    std::string bytes;
    for (int b = 0; b < 256; ++b) bytes.push_back(static_cast<char>(b));
    return bytes;
  }();
  EXPECT_EQ(FirstUnprintable(EscapeUntrusted(all)), std::string_view::npos);
}

}  // namespace
}  // namespace flatvpr
