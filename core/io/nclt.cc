#include "core/io/nclt.h"

#include <array>
#include <cmath>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/common/status_macros.h"
#include "core/io/binary_file.h"
#include "core/io/csv.h"

namespace flatvpr::io {
namespace {

// Appends one row to `track`, enforcing strictly increasing timestamps.
absl::Status AppendRow(double t_s, Pose2 pose, absl::string_view name, size_t line_number,
                       NcltTrack* track) {
  if (!track->timestamps_s.empty() && !(t_s > track->timestamps_s.back())) {
    return absl::InvalidArgumentError(
        absl::StrCat("NCLT file '", name, "' line ", line_number, ": timestamp ", t_s,
                     " is not after the previous row's ", track->timestamps_s.back()));
  }
  track->timestamps_s.push_back(t_s);
  track->poses.push_back(pose);
  return absl::OkStatus();
}

absl::Status CheckNotEmpty(const NcltTrack& track, absl::string_view name) {
  if (track.poses.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("NCLT file '", name, "': no valid data row (",
                                                   track.skipped_nan_rows, " NaN row(s) skipped)"));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<NcltTrack> ParseNcltGroundTruthCsv(absl::string_view text, absl::string_view name) {
  constexpr size_t kColumns = 7;  // utime,x,y,z,roll,pitch,yaw
  NcltTrack track;
  const std::vector<absl::string_view> lines = internal::SplitLines(text);
  for (size_t i = 0; i < lines.size(); ++i) {
    const size_t line_number = i + 1;
    if (absl::StripAsciiWhitespace(lines[i]).empty()) continue;
    const std::vector<absl::string_view> fields = absl::StrSplit(lines[i], ',');
    if (fields.size() != kColumns) {
      return absl::InvalidArgumentError(
          absl::StrCat("NCLT file '", name, "' line ", line_number, ": expected ", kColumns,
                       " columns (utime,x,y,z,roll,pitch,yaw), found ", fields.size()));
    }
    std::array<double, kColumns> values;
    // The official files have no header row; a first line whose first field
    // is not a number is taken to be one.
    if (line_number == 1 && !internal::ParseDouble(fields[0], &values[0])) continue;
    bool has_nan = false;
    for (size_t c = 0; c < kColumns; ++c) {
      if (!internal::ParseDouble(fields[c], &values[c])) {
        return absl::InvalidArgumentError(absl::StrCat("NCLT file '", name, "' line ", line_number,
                                                       " column ", c + 1, ": '", fields[c],
                                                       "' is not a number"));
      }
      if (std::isnan(values[c])) has_nan = true;
      if (std::isinf(values[c])) {
        return absl::InvalidArgumentError(absl::StrCat("NCLT file '", name, "' line ", line_number,
                                                       " column ", c + 1, ": infinite value"));
      }
    }
    if (has_nan) {
      ++track.skipped_nan_rows;
      continue;
    }
    FLATVPR_RETURN_IF_ERROR(AppendRow(values[0] * 1e-6, Pose2{values[1], values[2], values[6]},
                                      name, line_number, &track));
  }
  FLATVPR_RETURN_IF_ERROR(CheckNotEmpty(track, name));
  return track;
}

absl::StatusOr<NcltTrack> ReadNcltGroundTruthCsv(const std::string& path) {
  FLATVPR_ASSIGN_OR_RETURN(const std::string text, ReadFileBytes(path));
  return ParseNcltGroundTruthCsv(text, path);
}

absl::StatusOr<NcltTrack> ParseNclt1HzCsv(absl::string_view text, absl::string_view name,
                                          const Nclt1HzOptions& options) {
  const std::vector<absl::string_view> lines = internal::SplitLines(text);
  if (lines.empty()) {
    return absl::InvalidArgumentError(absl::StrCat("NCLT file '", name, "': empty"));
  }
  const std::vector<absl::string_view> header = absl::StrSplit(lines[0], ',');
  std::vector<absl::string_view> required = {"t_s", "gt_x_north_m", "gt_y_east_m", "gt_yaw_rad"};
  if (options.wheel_speeds) {
    required.push_back("wheel_v_left_mps");
    required.push_back("wheel_v_right_mps");
  }
  std::vector<size_t> column_of(required.size());
  for (size_t k = 0; k < required.size(); ++k) {
    column_of[k] = header.size();
    for (size_t c = 0; c < header.size(); ++c) {
      if (absl::StripAsciiWhitespace(header[c]) == required[k]) column_of[k] = c;
    }
    if (column_of[k] == header.size()) {
      return absl::InvalidArgumentError(
          absl::StrCat("NCLT file '", name, "' line 1: header has no column '", required[k], "'"));
    }
  }
  NcltTrack track;
  std::vector<double> values(required.size());
  for (size_t i = 1; i < lines.size(); ++i) {
    const size_t line_number = i + 1;
    if (absl::StripAsciiWhitespace(lines[i]).empty()) continue;
    const std::vector<absl::string_view> fields = absl::StrSplit(lines[i], ',');
    if (fields.size() != header.size()) {
      return absl::InvalidArgumentError(absl::StrCat("NCLT file '", name, "' line ", line_number,
                                                     ": expected ", header.size(),
                                                     " columns, found ", fields.size()));
    }
    bool has_nan = false;
    for (size_t k = 0; k < required.size(); ++k) {
      const absl::string_view field = fields[column_of[k]];
      if (!internal::ParseDouble(field, &values[k])) {
        return absl::InvalidArgumentError(absl::StrCat("NCLT file '", name, "' line ", line_number,
                                                       " column '", required[k], "': '", field,
                                                       "' is not a number"));
      }
      if (std::isnan(values[k])) has_nan = true;
      if (std::isinf(values[k])) {
        return absl::InvalidArgumentError(absl::StrCat("NCLT file '", name, "' line ", line_number,
                                                       " column '", required[k],
                                                       "': infinite value"));
      }
    }
    if (has_nan) {
      ++track.skipped_nan_rows;
      continue;
    }
    FLATVPR_RETURN_IF_ERROR(
        AppendRow(values[0], Pose2{values[1], values[2], values[3]}, name, line_number, &track));
    if (options.wheel_speeds) {
      track.wheel_left_mps.push_back(values[4]);
      track.wheel_right_mps.push_back(values[5]);
    }
  }
  FLATVPR_RETURN_IF_ERROR(CheckNotEmpty(track, name));
  return track;
}

absl::StatusOr<NcltTrack> ReadNclt1HzCsv(const std::string& path, const Nclt1HzOptions& options) {
  FLATVPR_ASSIGN_OR_RETURN(const std::string text, ReadFileBytes(path));
  return ParseNclt1HzCsv(text, path, options);
}

}  // namespace flatvpr::io
