#include "client/progress_bar.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"

namespace flatvpr::client {
namespace {
constexpr int kCells = 20;
constexpr auto kRedrawInterval = std::chrono::milliseconds(100);
}  // namespace

ProgressBar::ProgressBar(std::FILE* out, std::string title)
    : out_(out), title_(std::move(title)), is_terminal_(isatty(fileno(out)) != 0) {}

std::string ProgressBar::Render(absl::string_view title, double fraction,
                                absl::string_view detail) {
  if (!(fraction >= 0.0)) fraction = 0.0;  // also catches NaN
  fraction = std::min(fraction, 1.0);
  const int filled = static_cast<int>(std::floor(fraction * kCells));
  return absl::StrFormat("%s  [%s%s] %3d%%  %s", title, std::string(filled, '#'),
                         std::string(kCells - filled, '-'),
                         static_cast<int>(std::floor(fraction * 100.0)), detail);
}

void ProgressBar::Update(double fraction, absl::string_view detail) {
  if (finished_) return;
  fraction_ = fraction;
  if (!is_terminal_) return;
  const auto now = std::chrono::steady_clock::now();
  if (now - last_draw_ < kRedrawInterval) return;
  last_draw_ = now;
  std::fprintf(out_, "\r%s\x1b[K", Render(title_, fraction, detail).c_str());
  std::fflush(out_);
}

void ProgressBar::Finish(absl::string_view detail) {
  if (finished_) return;
  finished_ = true;
  std::fprintf(out_, "%s%s\n", is_terminal_ ? "\r" : "", Render(title_, fraction_, detail).c_str());
  std::fflush(out_);
}

}  // namespace flatvpr::client
