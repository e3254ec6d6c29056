#include "core/io/csv.h"

#include <charconv>
#include <cmath>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/common/status_macros.h"
#include "core/io/binary_file.h"

namespace flatvpr::io {
namespace internal {

bool ParseDouble(absl::string_view field, double* value) {
  field = absl::StripAsciiWhitespace(field);
  if (field.empty()) return false;
  if (field.front() == '+') field.remove_prefix(1);
  const char* begin = field.data();
  const char* end = field.data() + field.size();
  const auto result = std::from_chars(begin, end, *value);
  return result.ec == std::errc() && result.ptr == end;
}

void AppendDouble(double value, std::string* out) {
  char buffer[64];
  const auto result = std::to_chars(buffer, buffer + sizeof(buffer), value);
  out->append(buffer, result.ptr);
}

std::vector<absl::string_view> SplitLines(absl::string_view text) {
  std::vector<absl::string_view> lines = absl::StrSplit(text, '\n');
  for (absl::string_view& line : lines) {
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
  }
  // A final newline leaves one empty piece that is not a line.
  if (!lines.empty() && lines.back().empty()) lines.pop_back();
  return lines;
}

}  // namespace internal

absl::StatusOr<TimedPoses> ParsePoseCsv(absl::string_view text, absl::string_view header,
                                        absl::string_view name) {
  const std::vector<absl::string_view> lines = internal::SplitLines(text);
  if (lines.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("CSV file '", name, "': empty, expected the header '", header, "'"));
  }
  if (absl::StripAsciiWhitespace(lines[0]) != header) {
    return absl::InvalidArgumentError(absl::StrCat("CSV file '", name, "' line 1: header is '",
                                                   lines[0], "', expected '", header, "'"));
  }
  TimedPoses out;
  out.timestamps_s.reserve(lines.size() - 1);
  out.poses.reserve(lines.size() - 1);
  for (size_t i = 1; i < lines.size(); ++i) {
    const absl::string_view line = lines[i];
    if (absl::StripAsciiWhitespace(line).empty()) continue;
    const size_t line_number = i + 1;
    const std::vector<absl::string_view> fields = absl::StrSplit(line, ',');
    if (fields.size() != 4) {
      return absl::InvalidArgumentError(absl::StrCat("CSV file '", name, "' line ", line_number,
                                                     ": expected 4 columns, found ",
                                                     fields.size()));
    }
    double values[4];
    for (int c = 0; c < 4; ++c) {
      if (!internal::ParseDouble(fields[c], &values[c])) {
        return absl::InvalidArgumentError(absl::StrCat("CSV file '", name, "' line ", line_number,
                                                       " column ", c + 1, ": '", fields[c],
                                                       "' is not a number"));
      }
      if (!std::isfinite(values[c])) {
        return absl::InvalidArgumentError(absl::StrCat("CSV file '", name, "' line ", line_number,
                                                       " column ", c + 1, ": value '", fields[c],
                                                       "' is not finite"));
      }
    }
    if (!out.timestamps_s.empty() && !(values[0] > out.timestamps_s.back())) {
      return absl::InvalidArgumentError(
          absl::StrCat("CSV file '", name, "' line ", line_number, ": timestamp ", fields[0],
                       values[0] == out.timestamps_s.back() ? " duplicates" : " is before",
                       " the previous row's (timestamps must be strictly increasing)"));
    }
    out.timestamps_s.push_back(values[0]);
    out.poses.push_back(Pose2{values[1], values[2], values[3]});
  }
  return out;
}

std::string FormatPoseCsv(const std::vector<double>& timestamps_s, const std::vector<Pose2>& poses,
                          absl::string_view header) {
  std::string text(header);
  text.push_back('\n');
  text.reserve(text.size() + poses.size() * 64);
  const size_t n = std::min(timestamps_s.size(), poses.size());
  for (size_t i = 0; i < n; ++i) {
    internal::AppendDouble(timestamps_s[i], &text);
    text.push_back(',');
    internal::AppendDouble(poses[i].x_m, &text);
    text.push_back(',');
    internal::AppendDouble(poses[i].y_m, &text);
    text.push_back(',');
    internal::AppendDouble(poses[i].theta_rad, &text);
    text.push_back('\n');
  }
  return text;
}

namespace {

absl::StatusOr<TimedPoses> ReadPoseCsvFile(const std::string& path, absl::string_view header) {
  FLATVPR_ASSIGN_OR_RETURN(const std::string text, ReadFileBytes(path));
  return ParsePoseCsv(text, header, path);
}

absl::Status WritePoseCsvFile(const std::string& path, const std::vector<double>& timestamps_s,
                              const std::vector<Pose2>& poses, absl::string_view header) {
  if (timestamps_s.size() != poses.size()) {
    return absl::InvalidArgumentError(absl::StrCat("cannot write '", path,
                                                   "': ", timestamps_s.size(), " timestamps but ",
                                                   poses.size(), " poses"));
  }
  return WriteFileBytesAtomic(path, FormatPoseCsv(timestamps_s, poses, header));
}

}  // namespace

absl::StatusOr<TimedPoses> ReadPosesCsv(const std::string& path) {
  return ReadPoseCsvFile(path, kPosesCsvHeader);
}

absl::StatusOr<TimedPoses> ReadOdometryCsv(const std::string& path) {
  return ReadPoseCsvFile(path, kOdometryCsvHeader);
}

absl::Status WritePosesCsv(const std::string& path, const std::vector<double>& timestamps_s,
                           const std::vector<Pose2>& poses) {
  return WritePoseCsvFile(path, timestamps_s, poses, kPosesCsvHeader);
}

absl::Status WriteOdometryCsv(const std::string& path, const std::vector<double>& timestamps_s,
                              const std::vector<Pose2>& odometry) {
  return WritePoseCsvFile(path, timestamps_s, odometry, kOdometryCsvHeader);
}

}  // namespace flatvpr::io
