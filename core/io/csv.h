// CSV files of timed planar poses: `poses.csv` (ground truth) and
// `odometry.csv` (relative motion per frame).
//
//   poses.csv     header exactly `timestamp,x,y,theta`     (s, m, m, rad)
//   odometry.csv  header exactly `timestamp,dx,dy,dtheta`  (s, m, m, rad)
//
// One row per frame, comma-separated decimal numbers, timestamps strictly
// increasing. Blank lines and a trailing '\r' on a line are ignored. Numbers
// are written in the shortest form that reads back bit-identically.
// Thread-compatible.
#ifndef FLATVPR_CORE_IO_CSV_H_
#define FLATVPR_CORE_IO_CSV_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/common/types.h"

namespace flatvpr::io {

// A sequence of timestamped planar poses (absolute or relative).
struct TimedPoses {
  std::vector<double> timestamps_s;
  std::vector<Pose2> poses;
};

inline constexpr absl::string_view kPosesCsvHeader = "timestamp,x,y,theta";
inline constexpr absl::string_view kOdometryCsvHeader = "timestamp,dx,dy,dtheta";

// Parses CSV text whose first line must equal `header`, then rows of four
// finite numbers with strictly increasing timestamps. `name` (a path) is used
// in error messages. Errors: InvalidArgument naming the file and the 1-based
// line: bad header, wrong column count, non-numeric field, NaN/Inf, a
// timestamp not after the previous one (unsorted or duplicate), no header.
absl::StatusOr<TimedPoses> ParsePoseCsv(absl::string_view text, absl::string_view header,
                                        absl::string_view name);

// Returns the CSV text of `timestamps_s`/`poses` under `header`.
// Precondition: equal lengths (entries beyond the shorter one are not written).
std::string FormatPoseCsv(const std::vector<double>& timestamps_s, const std::vector<Pose2>& poses,
                          absl::string_view header);

// Reads a poses.csv file. Errors: NotFound (no file) and those of ParsePoseCsv.
absl::StatusOr<TimedPoses> ReadPosesCsv(const std::string& path);
// Reads an odometry.csv file. Errors: NotFound (no file) and those of ParsePoseCsv.
absl::StatusOr<TimedPoses> ReadOdometryCsv(const std::string& path);

// Writes poses.csv / odometry.csv atomically. Errors: InvalidArgument when the
// lengths differ; those of WriteFileBytesAtomic.
absl::Status WritePosesCsv(const std::string& path, const std::vector<double>& timestamps_s,
                           const std::vector<Pose2>& poses);
absl::Status WriteOdometryCsv(const std::string& path, const std::vector<double>& timestamps_s,
                              const std::vector<Pose2>& odometry);

namespace internal {

// Parses one decimal number (the whole of `field`, surrounding blanks
// allowed) into `value`; returns false when it is not a number. "nan" and
// "inf" parse (as NaN/Inf) so that callers can report them specifically.
bool ParseDouble(absl::string_view field, double* value);

// Appends the shortest round-trip decimal form of `value` to `out`.
void AppendDouble(double value, std::string* out);

// Splits `text` into lines (without '\n' and a trailing '\r').
std::vector<absl::string_view> SplitLines(absl::string_view text);

}  // namespace internal
}  // namespace flatvpr::io

#endif  // FLATVPR_CORE_IO_CSV_H_
