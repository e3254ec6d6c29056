#include "client/session_files.h"

#include <filesystem>
#include <fstream>
#include <map>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "core/io/nclt.h"
#include "core/io/npy.h"

namespace flatvpr::client {
namespace {

// True when the first line of `path` names the 1 Hz CSV columns (the official
// NCLT files have no header, or a numeric-free 7-column one without t_s).
bool LooksLikeNclt1Hz(const std::string& path) {
  std::ifstream in(path);
  std::string first_line;
  std::getline(in, first_line);
  return absl::StrContains(first_line, "t_s") && absl::StrContains(first_line, "gt_x_north_m");
}

}  // namespace

absl::StatusOr<std::vector<LabeledSession>> ReadWorldForUpload(const std::string& dir) {
  absl::StatusOr<std::vector<Session>> sessions = io::ReadWorldFolder(dir);
  if (!sessions.ok()) return sessions.status();
  absl::StatusOr<std::map<std::string, std::string>> labels = io::ReadWorldLabels(dir);
  if (!labels.ok()) return labels.status();
  std::vector<LabeledSession> out;
  out.reserve(sessions->size());
  for (Session& session : *sessions) {
    LabeledSession labeled;
    const auto it = labels->find(session.name);
    if (it != labels->end()) labeled.label = it->second;
    labeled.session = std::move(session);
    out.push_back(std::move(labeled));
  }
  return out;
}

absl::StatusOr<LabeledSession> ReadSessionFolderForUpload(const std::string& dir,
                                                          const std::string& label) {
  absl::StatusOr<Session> session = io::ReadSessionFolder(dir);
  if (!session.ok()) return session.status();
  LabeledSession labeled;
  labeled.label = label;
  if (labeled.label.empty()) {
    const std::filesystem::path parent =
        std::filesystem::path(dir).lexically_normal().parent_path();
    absl::StatusOr<std::map<std::string, std::string>> labels =
        io::ReadWorldLabels(parent.empty() ? "." : parent.string());
    if (labels.ok()) {
      const auto it = labels->find(session->name);
      if (it != labels->end()) labeled.label = it->second;
    }
  }
  labeled.session = *std::move(session);
  return labeled;
}

absl::StatusOr<LabeledSession> ReadNcltForUpload(const std::string& ground_truth_csv,
                                                 const std::string& descriptors_npy,
                                                 const std::string& name,
                                                 const std::string& label) {
  if (name.empty()) return absl::InvalidArgumentError("an NCLT upload needs a session name");
  absl::StatusOr<io::NcltTrack> track = LooksLikeNclt1Hz(ground_truth_csv)
                                            ? io::ReadNclt1HzCsv(ground_truth_csv)
                                            : io::ReadNcltGroundTruthCsv(ground_truth_csv);
  if (!track.ok()) return track.status();
  absl::StatusOr<DescriptorMatrix> descriptors = io::ReadNpyMatrix(descriptors_npy);
  if (!descriptors.ok()) return descriptors.status();
  if (static_cast<size_t>(descriptors->rows()) != track->poses.size()) {
    return absl::InvalidArgumentError(
        absl::StrCat(descriptors_npy, " has ", descriptors->rows(), " rows but ", ground_truth_csv,
                     " has ", track->poses.size(), " usable ground-truth rows"));
  }
  LabeledSession labeled;
  labeled.label = label;
  labeled.session.name = name;
  labeled.session.timestamps_s = std::move(track->timestamps_s);
  labeled.session.poses = std::move(track->poses);
  labeled.session.descriptors = *std::move(descriptors);
  return labeled;
}

}  // namespace flatvpr::client
