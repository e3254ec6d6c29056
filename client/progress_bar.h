// A one-line text progress bar for the CLI, drawn on a terminal stream.
//
// The bar redraws in place ('\r') at most every 100 ms, and on Finish() ends
// the line. When the stream is not a terminal it prints nothing until
// Finish(), which writes one summary line (so logs stay readable).
// Not thread-safe: use from one thread.
#ifndef FLATVPR_CLIENT_PROGRESS_BAR_H_
#define FLATVPR_CLIENT_PROGRESS_BAR_H_

#include <chrono>
#include <cstdio>
#include <string>

#include "absl/strings/string_view.h"

namespace flatvpr::client {

class ProgressBar {
 public:
  // `out` is borrowed (usually stderr); `title` prefixes the line.
  ProgressBar(std::FILE* out, std::string title);

  // Shows `fraction` (clamped to [0, 1]) and a free-form `detail`.
  void Update(double fraction, absl::string_view detail);
  // Draws the final state and ends the line. Idempotent.
  void Finish(absl::string_view detail);

  // The text of the bar for `fraction` and `detail`, e.g.
  // "upload  [#########-----------]  45%  detail" (20 cells wide).
  static std::string Render(absl::string_view title, double fraction, absl::string_view detail);

 private:
  std::FILE* out_;
  std::string title_;
  bool is_terminal_;
  bool finished_ = false;
  double fraction_ = 0.0;
  std::chrono::steady_clock::time_point last_draw_{};
};

}  // namespace flatvpr::client

#endif  // FLATVPR_CLIENT_PROGRESS_BAR_H_
