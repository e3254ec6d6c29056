// Pages of the List RPCs (AIP-158): page_size with a default and a maximum,
// and an opaque page_token that resumes a listing after the last object of
// the previous page. Objects are listed by id (jobs newest first), so a page
// never repeats or skips an object that existed through the whole listing,
// whatever is added or deleted meanwhile.
//
// A page also ends once its answer reaches kPageByteBudget of the message
// limit (PageWriter), so that no listing can fail for exceeding it.
//
// Thread-safety: pure functions; a PageWriter serves one call.
#ifndef FLATVPR_SERVER_PAGING_H_
#define FLATVPR_SERVER_PAGING_H_

#include <cstdint>
#include <string>
#include <string_view>

#include "absl/status/statusor.h"
#include "storage/repository.h"

namespace flatvpr::server {

inline constexpr int kDefaultPageSize = 100;
inline constexpr int kMaxPageSize = 1000;
// The share of max_message_bytes one page's answer may take.
inline constexpr double kPageByteBudget = 0.5;

// The storage page that `page_size` and `page_token` ask for, from the
// listing called `listing` ("sessions", "maps", ...): one more object than
// the page holds, to know whether another page follows. InvalidArgument for
// a negative page_size or a token that is not one of this listing's.
absl::StatusOr<storage::ListPage> PageFromRequest(std::string_view listing, bool newest_first,
                                                  int32_t page_size, const std::string& page_token);

// The token that resumes `listing` after the object `last_id`.
std::string PageToken(std::string_view listing, int64_t last_id);

// Decides which of the fetched objects go into the answer.
class PageWriter {
 public:
  // `page`: what PageFromRequest returned; `max_message_bytes`: the server's limit.
  PageWriter(std::string_view listing, const storage::ListPage& page, int max_message_bytes)
      : listing_(listing),
        limit_(page.limit - 1),
        byte_budget_(static_cast<int64_t>(kPageByteBudget * max_message_bytes)) {}

  // Whether the object `id` (of `bytes` encoded bytes) goes into the page:
  // false once the page is full; then next_page_token() says where to go on.
  bool Add(int64_t id, int64_t bytes);
  // After the objects: the token of the next page, or "" when the listing
  // is complete.
  std::string next_page_token() const;

 private:
  std::string listing_;
  int64_t limit_;
  int64_t byte_budget_;
  int64_t count_ = 0;
  int64_t bytes_ = 0;
  int64_t last_id_ = 0;
  bool full_ = false;
};

}  // namespace flatvpr::server

#endif  // FLATVPR_SERVER_PAGING_H_
