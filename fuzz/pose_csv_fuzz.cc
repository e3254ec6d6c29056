// Fuzzes io::ParsePoseCsv (core/io/csv.h) under both headers (poses.csv and
// odometry.csv). Invariants of an accepted input: one pose per timestamp,
// strictly increasing finite timestamps, finite poses, and FormatPoseCsv of
// the result parses back to the same values, bit for bit.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>

#include "core/io/csv.h"
#include "fuzz/fuzz_util.h"

namespace {

using flatvpr::fuzz::SameBits;
using flatvpr::io::TimedPoses;

void CheckRoundTrip(absl::string_view text, absl::string_view header) {
  const absl::StatusOr<TimedPoses> parsed = flatvpr::io::ParsePoseCsv(text, header, "fuzz.csv");
  if (!parsed.ok()) return;
  FLATVPR_FUZZ_CHECK(parsed->timestamps_s.size() == parsed->poses.size());
  for (size_t i = 0; i < parsed->poses.size(); ++i) {
    FLATVPR_FUZZ_CHECK(std::isfinite(parsed->timestamps_s[i]));
    FLATVPR_FUZZ_CHECK(i == 0 || parsed->timestamps_s[i] > parsed->timestamps_s[i - 1]);
    const flatvpr::Pose2& pose = parsed->poses[i];
    FLATVPR_FUZZ_CHECK(std::isfinite(pose.x_m) && std::isfinite(pose.y_m) &&
                       std::isfinite(pose.theta_rad));
  }
  const std::string formatted =
      flatvpr::io::FormatPoseCsv(parsed->timestamps_s, parsed->poses, header);
  const absl::StatusOr<TimedPoses> again =
      flatvpr::io::ParsePoseCsv(formatted, header, "again.csv");
  FLATVPR_FUZZ_CHECK(again.ok());
  FLATVPR_FUZZ_CHECK(again->poses.size() == parsed->poses.size());
  for (size_t i = 0; i < parsed->poses.size(); ++i) {
    FLATVPR_FUZZ_CHECK(SameBits(again->timestamps_s[i], parsed->timestamps_s[i]));
    FLATVPR_FUZZ_CHECK(SameBits(again->poses[i].x_m, parsed->poses[i].x_m));
    FLATVPR_FUZZ_CHECK(SameBits(again->poses[i].y_m, parsed->poses[i].y_m));
    FLATVPR_FUZZ_CHECK(SameBits(again->poses[i].theta_rad, parsed->poses[i].theta_rad));
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const absl::string_view text = flatvpr::fuzz::AsText(data, size);
  CheckRoundTrip(text, flatvpr::io::kPosesCsvHeader);
  CheckRoundTrip(text, flatvpr::io::kOdometryCsvHeader);
  return 0;
}
