#include "tools/bench/sequence_protocol.h"

#include <algorithm>
#include <cmath>
#include <set>
#include <utility>

#include "core/common/status_macros.h"
#include "core/map/route.h"

namespace flatvpr::tools {

absl::Status SequenceProtocol::Validate() const {
  if (lengths.empty() || end_stride < 1 || !(spacing_m >= 0.0) || !std::isfinite(spacing_m)) {
    return absl::InvalidArgumentError(
        "sequence lengths, a stride >= 1 and a finite spacing >= 0 must be set");
  }
  for (const int l : lengths) {
    if (l < 1) return absl::InvalidArgumentError("sequence lengths must be >= 1");
  }
  return matching.Validate();
}

std::vector<double> TravelledDistances(const Session& session) {
  if (static_cast<int>(session.odometry.size()) != session.num_frames()) {
    return map::ArcLengths(session.poses);
  }
  std::vector<double> out = {0.0};
  for (int i = 1; i < session.num_frames(); ++i) {
    out.push_back(out.back() + std::hypot(session.odometry[i].x_m, session.odometry[i].y_m));
  }
  return out;
}

SequenceQueries ChooseSequences(const Session& season, const SequenceProtocol& protocol) {
  SequenceQueries out;
  out.travelled_m = TravelledDistances(season);
  if (protocol.lengths.empty() || out.travelled_m.empty()) return out;
  const int longest = *std::max_element(protocol.lengths.begin(), protocol.lengths.end());
  const double history = protocol.spacing_m * (longest - 1);
  const std::vector<double>& c = out.travelled_m;
  for (int e = 0; e < static_cast<int>(c.size()); e += protocol.end_stride) {
    if (c[e] - c.front() >= history) out.ends.push_back(e);
  }
  for (const int length : protocol.lengths) {
    std::vector<std::vector<int>>& per_end = out.frames[length];
    for (const int e : out.ends) {
      std::vector<int> frames(length);
      frames[length - 1] = e;
      int i = e;
      for (int j = length - 2; j >= 0; --j) {
        const double target = c[e] - protocol.spacing_m * (length - 1 - j);
        while (i > 0 && c[i] > target) --i;
        frames[j] = i;
      }
      per_end.push_back(std::move(frames));
    }
  }
  return out;
}

absl::StatusOr<std::map<int, query::RetrievalMetrics>> EvaluateSequences(
    const DescriptorMatrix& entries, const std::vector<double>& entry_arc_length_m,
    const std::vector<Eigen::Vector2d>& entry_positions, const DescriptorMatrix& queries,
    const std::vector<Eigen::Vector2d>& query_positions, const SequenceQueries& sequences,
    const SequenceProtocol& protocol, const query::EvaluationOptions& evaluation) {
  std::map<int, query::RetrievalMetrics> out;
  if (sequences.ends.empty()) return out;
  // Distances of every frame any sequence uses, by one GEMM.
  std::set<int> used_set;
  for (const auto& [length, per_end] : sequences.frames) {
    for (const std::vector<int>& frames : per_end) used_set.insert(frames.begin(), frames.end());
  }
  const std::vector<int> used(used_set.begin(), used_set.end());
  std::map<int, int> row_of;
  DescriptorMatrix picked(static_cast<Eigen::Index>(used.size()), queries.cols());
  for (size_t i = 0; i < used.size(); ++i) {
    row_of[used[i]] = static_cast<int>(i);
    picked.row(static_cast<Eigen::Index>(i)) = queries.row(used[i]);
  }
  const RowMatrix<float> distances = query::SquaredDistances(picked, entries);
  const std::vector<double>& travelled = sequences.travelled_m;
  for (const auto& [length, per_end] : sequences.frames) {
    std::vector<std::vector<Eigen::Vector2d>> ranked;
    std::vector<Eigen::Vector2d> truth;
    RowMatrix<float> d(length, entries.rows());
    std::vector<double> steps(length - 1);
    for (const std::vector<int>& frames : per_end) {
      for (int j = 0; j < length; ++j) d.row(j) = distances.row(row_of[frames[j]]);
      for (int j = 0; j + 1 < length; ++j) steps[j] = travelled[frames[j + 1]] - travelled[frames[j]];
      FLATVPR_ASSIGN_OR_RETURN(std::vector<double> costs,
                               query::SequenceCosts(d, entry_arc_length_m, steps, protocol.matching));
      std::vector<Eigen::Vector2d> places;
      for (const int n : query::LowestCosts(costs, evaluation.k_max)) {
        places.push_back(entry_positions[n]);
      }
      ranked.push_back(std::move(places));
      truth.push_back(query_positions[frames.back()]);
    }
    FLATVPR_ASSIGN_OR_RETURN(out[length], query::EvaluateRankings(ranked, truth, evaluation));
  }
  return out;
}

}  // namespace flatvpr::tools
