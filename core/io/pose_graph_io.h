// Pose-graph files: g2o and TORO (read and write), and TUM trajectory export.
//
//   g2o   VERTEX_SE2 id x y θ
//         EDGE_SE2 from to dx dy dθ I11 I12 I13 I22 I23 I33   (upper triangle
//                                                               of Ω, row-wise)
//         FIX id [id …]                                        (held fixed)
//   TORO  VERTEX2 id x y θ
//         EDGE2 from to dx dy dθ I11 I12 I22 I33 I13 I23       (TORO's order)
//   TUM   t x y z qx qy qz qw                                  (one pose a line;
//         z = 0, q = (0, 0, sin θ/2, cos θ/2))
//
// Fields are separated by blanks; blank lines and lines starting with '#' are
// skipped; any other tag (landmarks, 3-D types, …) is rejected, so that a
// file is never silently half-read. Node ids may be any integers; the graph's
// node index i is the rank of the id (ascending), node_ids keeps the ids.
// When the file has no vertices at all, the poses are left uninitialized
// (pgo::InitializeFromOdometry chains them). Edges between consecutive
// indices are kOdometry, the others kLoop. The information is returned as
// stored. Note which residual it weights: the public g2o files weight g2o's
// e (pgo::ResidualConvention::kG2o), while the TORO "_P" files of
// ../shared/data/pgo_2d carry Ω_toro = R̃ Ω_g2o R̃ᵀ, i.e. they weight the
// unrotated residual (kPaper): CSAIL_P_toro.graph under kPaper is exactly
// CSAIL.g2o under kG2o (tests/pgo/real_data_test.cc). pgo::ConvertInformation
// maps one to the other. Numbers are written in the shortest form
// that reads back bit-identically. Thread-compatible.
#ifndef FLATVPR_CORE_IO_POSE_GRAPH_IO_H_
#define FLATVPR_CORE_IO_POSE_GRAPH_IO_H_

#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "core/common/types.h"
#include "core/pgo/pose_graph.h"

namespace flatvpr::io {

// Parses g2o text; `name` (a path) is used in messages. Errors:
// InvalidArgument naming the file and 1-based line: unknown tag, wrong field
// count, a non-numeric / non-finite / non-integer field, a duplicate vertex,
// an edge or FIX naming an id without a vertex (when the file has vertices),
// a self-loop; or no vertices and no edges.
absl::StatusOr<pgo::PoseGraph> ParseG2o(absl::string_view text, absl::string_view name);
// The g2o text of `graph` (vertices only when poses_initialized).
std::string FormatG2o(const pgo::PoseGraph& graph);

// As ParseG2o / FormatG2o for TORO 2-D graphs (FIX lines are not TORO).
absl::StatusOr<pgo::PoseGraph> ParseToro(absl::string_view text, absl::string_view name);
std::string FormatToro(const pgo::PoseGraph& graph);

// Read: NotFound (no file) and the parser's errors. Write: atomic, errors of
// WriteFileBytesAtomic.
absl::StatusOr<pgo::PoseGraph> ReadG2o(const std::string& path);
absl::Status WriteG2o(const std::string& path, const pgo::PoseGraph& graph);
absl::StatusOr<pgo::PoseGraph> ReadToro(const std::string& path);
absl::Status WriteToro(const std::string& path, const pgo::PoseGraph& graph);

// TUM trajectory text; timestamp of pose i = timestamps_s[i], or i when
// `timestamps_s` is empty. Precondition: empty or equal lengths.
std::string FormatTumTrajectory(const std::vector<double>& timestamps_s,
                                const std::vector<Pose2>& poses);
// Errors: InvalidArgument when timestamps_s is neither empty nor one per
// pose; those of WriteFileBytesAtomic.
absl::Status WriteTumTrajectory(const std::string& path, const std::vector<double>& timestamps_s,
                                const std::vector<Pose2>& poses);

}  // namespace flatvpr::io

#endif  // FLATVPR_CORE_IO_POSE_GRAPH_IO_H_
