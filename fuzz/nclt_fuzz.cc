// Fuzzes both NCLT readers of core/io/nclt.h on the same input: the official
// ground-truth CSV and the 1 Hz CSV. Invariants of an accepted input: at
// least one pose, one pose per timestamp, strictly increasing finite
// timestamps, finite poses, a non-negative skipped-row count.
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "core/io/nclt.h"
#include "fuzz/fuzz_util.h"

namespace {

void CheckTrack(const absl::StatusOr<flatvpr::io::NcltTrack>& track) {
  if (!track.ok()) return;
  FLATVPR_FUZZ_CHECK(!track->poses.empty());
  FLATVPR_FUZZ_CHECK(track->timestamps_s.size() == track->poses.size());
  FLATVPR_FUZZ_CHECK(track->skipped_nan_rows >= 0);
  for (size_t i = 0; i < track->poses.size(); ++i) {
    FLATVPR_FUZZ_CHECK(std::isfinite(track->timestamps_s[i]));
    FLATVPR_FUZZ_CHECK(i == 0 || track->timestamps_s[i] > track->timestamps_s[i - 1]);
    const flatvpr::Pose2& pose = track->poses[i];
    FLATVPR_FUZZ_CHECK(std::isfinite(pose.x_m) && std::isfinite(pose.y_m) &&
                       std::isfinite(pose.theta_rad));
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const absl::string_view text = flatvpr::fuzz::AsText(data, size);
  CheckTrack(flatvpr::io::ParseNcltGroundTruthCsv(text, "fuzz_groundtruth.csv"));
  CheckTrack(flatvpr::io::ParseNclt1HzCsv(text, "fuzz_1hz.csv"));
  return 0;
}
