// The sequence protocol of the benchmarks (issue 14): how the frontier and
// Table I score QueryPlaceSequence-style matching (core/query/
// sequence_search.h) of a query season against a DB map's entries.
//
// The query ends are every `end_stride`-th frame of the query season with at
// least (L_max − 1)·spacing_m of history by its own odometry, the same ends
// for every L; a sequence of length L ending at e takes the frames at
// odometry distances 0, spacing_m, … (L − 1)·spacing_m behind e (the latest
// frame at or before each), oldest first. A ranking is the k_max end places
// of lowest path cost; it is correct where the single-frame protocol's
// would be (within τ of the end frame's true position).
//
// Thread-safety: pure functions.
#ifndef FLATVPR_TOOLS_BENCH_SEQUENCE_PROTOCOL_H_
#define FLATVPR_TOOLS_BENCH_SEQUENCE_PROTOCOL_H_

#include <map>
#include <vector>

#include <Eigen/Core>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/query/evaluation.h"
#include "core/query/sequence_search.h"

namespace flatvpr::tools {

struct SequenceProtocol {
  std::vector<int> lengths = {1, 5, 10, 20};  // L
  double spacing_m = 5.0;  // odometry distance between a sequence's frames
  int end_stride = 10;     // every N-th query frame ends a sequence
  query::SequenceOptions matching;

  // InvalidArgument for no lengths, a length < 1, a stride < 1 or a
  // negative spacing, or as SequenceOptions::Validate.
  absl::Status Validate() const;
};

// The cumulative distance travelled at each frame: by the session's odometry
// when it has one per frame, else its arc length (ground truth).
std::vector<double> TravelledDistances(const Session& session);

// One query season's sequences: the end frames and, per L, each end's frames.
struct SequenceQueries {
  std::vector<int> ends;
  std::map<int, std::vector<std::vector<int>>> frames;  // L → per end, L frame indices
  std::vector<double> travelled_m;                     // TravelledDistances of the season
};

SequenceQueries ChooseSequences(const Session& season, const SequenceProtocol& protocol);

// Metrics per L of matching `sequences` of `queries` (as compared: unit rows
// for cosine) against `entries` (one per DB frame, likewise compared) at
// `entry_arc_length_m`, ranked places at `entry_positions`, scored against
// `query_positions`. Empty when the season has no ends.
absl::StatusOr<std::map<int, query::RetrievalMetrics>> EvaluateSequences(
    const DescriptorMatrix& entries, const std::vector<double>& entry_arc_length_m,
    const std::vector<Eigen::Vector2d>& entry_positions, const DescriptorMatrix& queries,
    const std::vector<Eigen::Vector2d>& query_positions, const SequenceQueries& sequences,
    const SequenceProtocol& protocol, const query::EvaluationOptions& evaluation);

}  // namespace flatvpr::tools

#endif  // FLATVPR_TOOLS_BENCH_SEQUENCE_PROTOCOL_H_
