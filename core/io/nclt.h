// Readers of NCLT ground truth (University of Michigan North Campus Long-Term
// dataset, Carlevaris-Bianco, Ushani, Eustice, IJRR 2016).
//
// Two inputs are supported:
//  * the official `groundtruth_<date>.csv`: columns utime,x,y,z,roll,pitch,yaw
//    (utime in microseconds since the UNIX epoch; metres; radians), no header
//    row in the official files (a header row is accepted too); the files begin
//    with rows of NaN, which are skipped and counted;
//  * the 1 Hz CSVs of shared/data/nclt_1hz (see shared/data/SOURCES.md): a
//    header row naming columns, of which t_s, gt_x_north_m, gt_y_east_m and
//    gt_yaw_rad are read (columns are found by name, in any order).
//
// Poses are passed through in NCLT's local frame (x north, y east, yaw as
// given); nothing is re-projected. Thread-compatible.
#ifndef FLATVPR_CORE_IO_NCLT_H_
#define FLATVPR_CORE_IO_NCLT_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/common/types.h"

namespace flatvpr::io {

// A ground-truth track read from an NCLT file.
struct NcltTrack {
  std::vector<double> timestamps_s;  // seconds (utime * 1e-6, or t_s)
  std::vector<Pose2> poses;          // (x, y, yaw)
  // The 1 Hz files' wheel_v_left_mps / wheel_v_right_mps, one per pose, when
  // Nclt1HzOptions::wheel_speeds asked for them (else empty).
  std::vector<double> wheel_left_mps;
  std::vector<double> wheel_right_mps;
  int skipped_nan_rows = 0;  // rows dropped because a used field was NaN
};

// What a 1 Hz file gives besides t_s and the ground-truth pose.
struct Nclt1HzOptions {
  // Also the wheel speeds (columns wheel_v_left_mps, wheel_v_right_mps), which
  // then count as used fields.
  bool wheel_speeds = false;
};

// Parses the text of an official NCLT ground-truth CSV (7 columns, optional
// header). `name` is used in error messages. Rows with a NaN in any column
// are skipped and counted. Errors: InvalidArgument naming the file and the
// 1-based line: wrong column count, non-numeric field, an infinite value, a
// timestamp not after the previous kept row's; no data row at all.
absl::StatusOr<NcltTrack> ParseNcltGroundTruthCsv(absl::string_view text, absl::string_view name);

// Reads an official NCLT ground-truth file. Errors: NotFound and those of
// ParseNcltGroundTruthCsv.
absl::StatusOr<NcltTrack> ReadNcltGroundTruthCsv(const std::string& path);

// Parses the text of a shared/data/nclt_1hz CSV. Rows with a NaN in one of
// the used columns (the four, and the wheel speeds when asked for) are
// skipped and counted (other columns may be NaN).
// Errors: InvalidArgument naming the file and line: a missing required
// column, wrong column count, non-numeric or infinite used field, a
// timestamp not after the previous kept row's; no data row at all.
absl::StatusOr<NcltTrack> ParseNclt1HzCsv(absl::string_view text, absl::string_view name,
                                          const Nclt1HzOptions& options = {});

// Reads a shared/data/nclt_1hz CSV. Errors: NotFound and those of
// ParseNclt1HzCsv.
absl::StatusOr<NcltTrack> ReadNclt1HzCsv(const std::string& path,
                                         const Nclt1HzOptions& options = {});

}  // namespace flatvpr::io

#endif  // FLATVPR_CORE_IO_NCLT_H_
