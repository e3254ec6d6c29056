// The world folder format: a directory of recorded sessions.
//
//   <dir>/
//     labels.csv              optional: header `name,label`, one row per session
//     <session name>/
//       poses.csv             `timestamp,x,y,theta` (see csv.h), N rows
//       descriptors.npy       N x D float32 (see npy.h), row i <-> pose i
//       odometry.csv          optional: `timestamp,dx,dy,dtheta`, N rows with
//                             the same timestamps as poses.csv
//
// A session's name is its folder's name. Every session of a world has the
// same descriptor dimension. This is what flatvpr-sim writes and what the
// client reads a user's data from. Thread-compatible.
#ifndef FLATVPR_CORE_IO_WORLD_FOLDER_H_
#define FLATVPR_CORE_IO_WORLD_FOLDER_H_

#include <map>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"

namespace flatvpr::io {

inline constexpr char kPosesFileName[] = "poses.csv";
inline constexpr char kDescriptorsFileName[] = "descriptors.npy";
inline constexpr char kOdometryFileName[] = "odometry.csv";
inline constexpr char kLabelsFileName[] = "labels.csv";

// Reads one session folder; the session is named after the folder.
// Errors: NotFound (no folder, no poses.csv or no descriptors.npy);
// InvalidArgument when the session has no frames, when descriptors.npy's row
// count differs from poses.csv's, or odometry.csv's rows or timestamps differ
// from poses.csv's; and the errors of the CSV/NPY readers (named by file).
absl::StatusOr<Session> ReadSessionFolder(const std::string& dir);

// Reads every session subfolder of `dir` (entries that are not directories,
// and names beginning with '.', are ignored), sorted by name.
// Errors: NotFound (no such directory); InvalidArgument when there is no
// session subfolder or the descriptor dimensions differ between sessions
// (the message names both sessions); and the errors of ReadSessionFolder.
absl::StatusOr<std::vector<Session>> ReadWorldFolder(const std::string& dir);

// Reads `dir`/labels.csv into name -> label; an empty map when the file is
// absent. Errors: InvalidArgument for a bad header, a row without exactly two
// fields, or a repeated name.
absl::StatusOr<std::map<std::string, std::string>> ReadWorldLabels(const std::string& dir);

// Writes `session` into the folder `dir` (created with its parents), removing
// a stale odometry.csv when the session has no odometry.
// Errors: InvalidArgument when the row counts of timestamps, poses,
// descriptors and (non-empty) odometry differ; file-system errors
// (see WriteFileBytesAtomic).
absl::Status WriteSessionFolder(const std::string& dir, const Session& session);

// Writes each session into `dir`/<session.name>/ and, when `labels` is not
// empty, labels.csv (labels[i] belongs to sessions[i]).
// Errors: InvalidArgument for an empty, repeated or path-like session name
// ('/', ".", ".."), labels of the wrong count or containing ',' or a newline,
// and the errors of WriteSessionFolder.
absl::Status WriteWorldFolder(const std::string& dir, const std::vector<Session>& sessions,
                              const std::vector<std::string>& labels = {});

}  // namespace flatvpr::io

#endif  // FLATVPR_CORE_IO_WORLD_FOLDER_H_
