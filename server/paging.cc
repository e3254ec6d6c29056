#include "server/paging.h"

#include <algorithm>

#include "absl/strings/escaping.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/match.h"

namespace flatvpr::server {
namespace {

constexpr absl::string_view kTokenPrefix = "flatvpr.page.v1:";

}  // namespace

std::string PageToken(std::string_view listing, int64_t last_id) {
  return absl::WebSafeBase64Escape(
      absl::StrCat(kTokenPrefix, absl::string_view(listing.data(), listing.size()), ":", last_id));
}

absl::StatusOr<storage::ListPage> PageFromRequest(std::string_view listing, bool newest_first,
                                                  int32_t page_size,
                                                  const std::string& page_token) {
  if (page_size < 0) {
    return absl::InvalidArgumentError(absl::StrCat("page_size must be >= 0, got ", page_size));
  }
  storage::ListPage page;
  const int size = page_size == 0 ? kDefaultPageSize : std::min(page_size, kMaxPageSize);
  page.limit = size + 1;
  if (page_token.empty()) return page;
  std::string text;
  int64_t id = 0;
  const std::string want = absl::StrCat(kTokenPrefix, absl::string_view(listing.data(), listing.size()), ":");
  if (!absl::WebSafeBase64Unescape(page_token, &text) ||
      !absl::StartsWith(text, want) ||
      !absl::SimpleAtoi(absl::string_view(text).substr(want.size()), &id) || id <= 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "page_token is not a token of this ", absl::string_view(listing.data(), listing.size()),
        " listing (pass the next_page_token of the previous page, or nothing)"));
  }
  if (newest_first) {
    page.before_id = id;
  } else {
    page.after_id = id;
  }
  return page;
}

bool PageWriter::Add(int64_t id, int64_t bytes) {
  if (full_) return false;
  if (count_ >= limit_ || (count_ > 0 && bytes_ + bytes > byte_budget_)) {
    full_ = true;
    return false;
  }
  ++count_;
  bytes_ += bytes;
  last_id_ = id;
  return true;
}

std::string PageWriter::next_page_token() const {
  return full_ ? PageToken(listing_, last_id_) : std::string();
}

}  // namespace flatvpr::server
