#include "core/io/world_folder.h"

#include <algorithm>
#include <filesystem>
#include <set>
#include <system_error>

#include "absl/strings/ascii.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/common/status_macros.h"
#include "core/io/binary_file.h"
#include "core/io/csv.h"
#include "core/io/npy.h"

namespace flatvpr::io {
namespace {

namespace fs = std::filesystem;

constexpr absl::string_view kLabelsHeader = "name,label";

bool IsValidSessionName(const std::string& name) {
  return !name.empty() && name != "." && name != ".." && name.find('/') == std::string::npos &&
         name.find('\0') == std::string::npos;
}

absl::Status CreateDirectories(const std::string& dir) {
  std::error_code error;
  fs::create_directories(dir, error);
  if (error) return ErrnoToStatus(error.value(), "cannot create directory", dir);
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<Session> ReadSessionFolder(const std::string& dir) {
  std::error_code error;
  if (!fs::is_directory(dir, error)) {
    return absl::NotFoundError(absl::StrCat("session folder '", dir, "' does not exist"));
  }
  const fs::path folder(dir);
  Session session;
  session.name = (folder.filename().empty() ? folder.parent_path() : folder).filename().string();

  const std::string poses_path = (folder / kPosesFileName).string();
  FLATVPR_ASSIGN_OR_RETURN(TimedPoses poses, ReadPosesCsv(poses_path));
  const std::string descriptors_path = (folder / kDescriptorsFileName).string();
  FLATVPR_ASSIGN_OR_RETURN(session.descriptors, ReadNpyMatrix(descriptors_path));
  if (poses.poses.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("session '", session.name, "': '", poses_path, "' has no frames"));
  }
  if (session.descriptors.rows() != static_cast<Eigen::Index>(poses.poses.size())) {
    return absl::InvalidArgumentError(absl::StrCat(
        "session '", session.name, "': '", descriptors_path, "' has ", session.descriptors.rows(),
        " rows but '", poses_path, "' has ", poses.poses.size()));
  }
  session.timestamps_s = std::move(poses.timestamps_s);
  session.poses = std::move(poses.poses);

  const std::string odometry_path = (folder / kOdometryFileName).string();
  if (fs::exists(odometry_path, error)) {
    FLATVPR_ASSIGN_OR_RETURN(TimedPoses odometry, ReadOdometryCsv(odometry_path));
    if (odometry.poses.size() != session.poses.size()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "session '", session.name, "': '", odometry_path, "' has ", odometry.poses.size(),
          " rows but '", poses_path, "' has ", session.poses.size()));
    }
    for (size_t i = 0; i < odometry.timestamps_s.size(); ++i) {
      if (odometry.timestamps_s[i] != session.timestamps_s[i]) {
        return absl::InvalidArgumentError(absl::StrCat(
            "session '", session.name, "': '", odometry_path, "' line ", i + 2, ": timestamp ",
            odometry.timestamps_s[i], " differs from poses.csv's ", session.timestamps_s[i]));
      }
    }
    session.odometry = std::move(odometry.poses);
  }
  return session;
}

absl::StatusOr<std::vector<Session>> ReadWorldFolder(const std::string& dir) {
  std::error_code error;
  if (!fs::is_directory(dir, error)) {
    return absl::NotFoundError(absl::StrCat("world folder '", dir, "' does not exist"));
  }
  std::vector<std::string> names;
  for (const fs::directory_entry& entry : fs::directory_iterator(dir, error)) {
    const std::string name = entry.path().filename().string();
    if (name.starts_with(".") || !entry.is_directory()) continue;
    names.push_back(name);
  }
  if (error) return ErrnoToStatus(error.value(), "cannot list", dir);
  if (names.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("world folder '", dir, "' has no session subfolders"));
  }
  std::sort(names.begin(), names.end());
  std::vector<Session> sessions;
  sessions.reserve(names.size());
  for (const std::string& name : names) {
    FLATVPR_ASSIGN_OR_RETURN(Session session, ReadSessionFolder((fs::path(dir) / name).string()));
    if (!sessions.empty() && session.descriptor_dim() != sessions.front().descriptor_dim()) {
      return absl::InvalidArgumentError(
          absl::StrCat("world folder '", dir, "': session '", session.name,
                       "' has descriptor dimension ", session.descriptor_dim(), " but session '",
                       sessions.front().name, "' has ", sessions.front().descriptor_dim()));
    }
    sessions.push_back(std::move(session));
  }
  return sessions;
}

absl::StatusOr<std::map<std::string, std::string>> ReadWorldLabels(const std::string& dir) {
  const std::string path = (fs::path(dir) / kLabelsFileName).string();
  std::map<std::string, std::string> labels;
  std::error_code error;
  if (!fs::exists(path, error)) return labels;
  FLATVPR_ASSIGN_OR_RETURN(const std::string text, ReadFileBytes(path));
  const std::vector<absl::string_view> lines = internal::SplitLines(text);
  if (lines.empty() || absl::StripAsciiWhitespace(lines[0]) != kLabelsHeader) {
    return absl::InvalidArgumentError(
        absl::StrCat("labels file '", path, "' line 1: expected the header '", kLabelsHeader, "'"));
  }
  for (size_t i = 1; i < lines.size(); ++i) {
    if (absl::StripAsciiWhitespace(lines[i]).empty()) continue;
    const std::vector<std::string> fields = absl::StrSplit(lines[i], ',');
    if (fields.size() != 2) {
      return absl::InvalidArgumentError(absl::StrCat(
          "labels file '", path, "' line ", i + 1, ": expected 2 columns, found ", fields.size()));
    }
    if (!labels.emplace(fields[0], fields[1]).second) {
      return absl::InvalidArgumentError(absl::StrCat("labels file '", path, "' line ", i + 1,
                                                     ": session '", fields[0], "' repeated"));
    }
  }
  return labels;
}

absl::Status WriteSessionFolder(const std::string& dir, const Session& session) {
  const size_t frames = session.poses.size();
  if (session.timestamps_s.size() != frames ||
      session.descriptors.rows() != static_cast<Eigen::Index>(frames) ||
      (!session.odometry.empty() && session.odometry.size() != frames)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "session '", session.name, "': inconsistent row counts (", session.timestamps_s.size(),
        " timestamps, ", frames, " poses, ", session.descriptors.rows(), " descriptors, ",
        session.odometry.size(), " odometry)"));
  }
  FLATVPR_RETURN_IF_ERROR(CreateDirectories(dir));
  const fs::path folder(dir);
  FLATVPR_RETURN_IF_ERROR(
      WritePosesCsv((folder / kPosesFileName).string(), session.timestamps_s, session.poses));
  FLATVPR_RETURN_IF_ERROR(
      WriteNpyMatrix((folder / kDescriptorsFileName).string(), session.descriptors));
  const std::string odometry_path = (folder / kOdometryFileName).string();
  if (!session.odometry.empty()) {
    FLATVPR_RETURN_IF_ERROR(
        WriteOdometryCsv(odometry_path, session.timestamps_s, session.odometry));
  } else {
    std::error_code error;
    fs::remove(odometry_path, error);
    if (error) return ErrnoToStatus(error.value(), "cannot remove stale", odometry_path);
  }
  return absl::OkStatus();
}

absl::Status WriteWorldFolder(const std::string& dir, const std::vector<Session>& sessions,
                              const std::vector<std::string>& labels) {
  std::set<std::string> names;
  for (const Session& session : sessions) {
    if (!IsValidSessionName(session.name)) {
      return absl::InvalidArgumentError(
          absl::StrCat("session name '", session.name, "' cannot be a folder name"));
    }
    if (!names.insert(session.name).second) {
      return absl::InvalidArgumentError(absl::StrCat("session name '", session.name, "' repeated"));
    }
  }
  if (!labels.empty() && labels.size() != sessions.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat(labels.size(), " labels for ", sessions.size(), " sessions"));
  }
  for (const std::string& label : labels) {
    if (label.find_first_of(",\n\r") != std::string::npos) {
      return absl::InvalidArgumentError(
          absl::StrCat("label '", label, "' contains a comma or a line break"));
    }
  }
  FLATVPR_RETURN_IF_ERROR(CreateDirectories(dir));
  for (const Session& session : sessions) {
    FLATVPR_RETURN_IF_ERROR(WriteSessionFolder((fs::path(dir) / session.name).string(), session));
  }
  if (!labels.empty()) {
    std::string text = absl::StrCat(kLabelsHeader, "\n");
    for (size_t i = 0; i < sessions.size(); ++i) {
      absl::StrAppend(&text, sessions[i].name, ",", labels[i], "\n");
    }
    FLATVPR_RETURN_IF_ERROR(WriteFileBytesAtomic((fs::path(dir) / kLabelsFileName).string(), text));
  }
  return absl::OkStatus();
}

}  // namespace flatvpr::io
