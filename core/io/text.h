// Printable text: what every name, label, key and piece of imported metadata
// must be before it is stored, and how untrusted text is shown in a log line
// or on a terminal (one definition for storage, server and CLI).
//
// Printable UTF-8 here means well-formed UTF-8 (no stray continuation byte,
// truncated sequence, overlong encoding, UTF-16 surrogate or code point above
// U+10FFFF) without control characters (U+0000–U+001F, U+007F–U+009F) and
// without the bidirectional formatting characters (U+061C, U+200E, U+200F,
// U+202A–U+202E, U+2066–U+2069), which can make a terminal show text in
// another order than it is stored ("Trojan Source", CVE-2021-42574).
//
// It lives in the I/O module because it is about text crossing a boundary
// (stored, logged, shown), and so that the CLI, which may use core/io only,
// shares it.
//
// Thread-safety: pure functions.
#ifndef FLATVPR_CORE_IO_TEXT_H_
#define FLATVPR_CORE_IO_TEXT_H_

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"

namespace flatvpr {
namespace text_internal {

// The code point of the UTF-8 sequence at text[i] and its length in bytes,
// or length 0 when the bytes there are not a well-formed sequence.
struct Decoded {
  uint32_t code = 0;
  int length = 0;
};

inline Decoded DecodeUtf8At(std::string_view text, size_t i) {
  const auto lead = static_cast<unsigned char>(text[i]);
  if (lead < 0x80) return {lead, 1};
  int length = 0;
  uint32_t code = 0;
  if (lead >= 0xC2 && lead <= 0xDF) {
    length = 2, code = lead & 0x1F;
  } else if (lead >= 0xE0 && lead <= 0xEF) {
    length = 3, code = lead & 0x0F;
  } else if (lead >= 0xF0 && lead <= 0xF4) {
    length = 4, code = lead & 0x07;
  } else {
    return {};  // a continuation byte, C0/C1 (overlong) or F5..FF
  }
  if (i + length > text.size()) return {};
  for (int k = 1; k < length; ++k) {
    const auto next = static_cast<unsigned char>(text[i + k]);
    if ((next & 0xC0) != 0x80) return {};
    code = (code << 6) | (next & 0x3F);
  }
  const uint32_t smallest = length == 2 ? 0x80 : length == 3 ? 0x800 : 0x10000;
  if (code < smallest || code > 0x10FFFF || (code >= 0xD800 && code <= 0xDFFF)) return {};
  return {code, length};
}

inline bool IsControl(uint32_t code) { return code < 0x20 || (code >= 0x7F && code <= 0x9F); }

inline bool IsBidiControl(uint32_t code) {
  return code == 0x061C || code == 0x200E || code == 0x200F || (code >= 0x202A && code <= 0x202E) ||
         (code >= 0x2066 && code <= 0x2069);
}

}  // namespace text_internal

// The byte offset of the first character of `text` that is not printable
// UTF-8 (see the header comment), or std::string_view::npos when none is.
inline size_t FirstUnprintable(std::string_view text) {
  size_t i = 0;
  while (i < text.size()) {
    const text_internal::Decoded c = text_internal::DecodeUtf8At(text, i);
    if (c.length == 0 || text_internal::IsControl(c.code) ||
        text_internal::IsBidiControl(c.code)) {
      return i;
    }
    i += c.length;
  }
  return std::string_view::npos;
}

// OK when `text` is at most `max_bytes` of printable UTF-8 and, unless
// `may_be_empty`, not empty. InvalidArgument naming `what` (e.g. "session
// name") and the first offending byte otherwise.
inline absl::Status ValidatePrintableText(absl::string_view what, std::string_view text,
                                          size_t max_bytes, bool may_be_empty) {
  if (text.empty() && !may_be_empty) return absl::InvalidArgumentError(absl::StrCat(what, " is empty"));
  if (text.size() > max_bytes) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " is ", text.size(), " bytes, the limit is ", max_bytes));
  }
  if (const size_t bad = FirstUnprintable(text); bad != std::string_view::npos) {
    return absl::InvalidArgumentError(absl::StrCat(
        what, " is not printable UTF-8: byte ", bad, " (0x",
        absl::Hex(static_cast<unsigned char>(text[bad]), absl::kZeroPad2),
        ") starts a malformed sequence, a control character or a bidirectional override"));
  }
  return absl::OkStatus();
}

// `text` made safe to print on a terminal or inside a double-quoted log
// value: printable characters as they are, `\` and `"` backslash-escaped,
// control and bidirectional formatting characters as \uXXXX, and bytes that
// are not well-formed UTF-8 as \xNN. The result is printable ASCII plus the
// printable UTF-8 of the input.
inline std::string EscapeUntrusted(std::string_view text) {
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out;
  out.reserve(text.size());
  size_t i = 0;
  while (i < text.size()) {
    const text_internal::Decoded c = text_internal::DecodeUtf8At(text, i);
    if (c.length == 0) {
      const auto byte = static_cast<unsigned char>(text[i]);
      out += "\\x";
      out.push_back(kHex[byte >> 4]);
      out.push_back(kHex[byte & 0xF]);
      ++i;
      continue;
    }
    if (text_internal::IsControl(c.code) || text_internal::IsBidiControl(c.code)) {
      out += "\\u";
      for (int shift = 12; shift >= 0; shift -= 4) out.push_back(kHex[(c.code >> shift) & 0xF]);
    } else if (c.code == '\\' || c.code == '"') {
      out.push_back('\\');
      out.push_back(static_cast<char>(c.code));
    } else {
      out.append(text.substr(i, c.length));
    }
    i += c.length;
  }
  return out;
}

}  // namespace flatvpr

#endif  // FLATVPR_CORE_IO_TEXT_H_
