// Reading a user's recorded sessions for upload: world folders, single
// session folders, and NCLT ground truth paired with an NPY descriptor file.
//
// Only the core/io readers are used (the client never links the numerical
// core). Functions are thread-compatible.
#ifndef FLATVPR_CLIENT_SESSION_FILES_H_
#define FLATVPR_CLIENT_SESSION_FILES_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "core/io/world_folder.h"

namespace flatvpr::client {

// A session read from disk with the season/date label it is uploaded under.
struct LabeledSession {
  Session session;
  std::string label;  // empty when the files carry none
};

// Reads every session of a world folder (see core/io/world_folder.h) with
// the labels of its labels.csv. Errors: those of ReadWorldFolder and
// ReadWorldLabels.
absl::StatusOr<std::vector<LabeledSession>> ReadWorldForUpload(const std::string& dir);

// Reads one session folder. Its label is `label` when not empty, else the
// parent folder's labels.csv entry for it, else empty.
// Errors: those of ReadSessionFolder (a bad parent labels.csv is ignored,
// since the folder may not be part of a world).
absl::StatusOr<LabeledSession> ReadSessionFolderForUpload(const std::string& dir,
                                                          const std::string& label);

// Pairs an NCLT ground-truth CSV (the official 7-column file or a 1 Hz CSV,
// recognised by its header) with an N x D descriptor NPY file whose row i
// belongs to the i-th kept ground-truth row. The session is named `name`.
// Errors: InvalidArgument for an empty name or when the row counts differ
// (the message gives both); those of the NCLT and NPY readers.
absl::StatusOr<LabeledSession> ReadNcltForUpload(const std::string& ground_truth_csv,
                                                 const std::string& descriptors_npy,
                                                 const std::string& name, const std::string& label);

}  // namespace flatvpr::client

#endif  // FLATVPR_CLIENT_SESSION_FILES_H_
