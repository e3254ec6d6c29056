#include "core/pgo/loop_proposals.h"

#include <algorithm>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/pgo/se2.h"

namespace flatvpr::pgo {
namespace {

absl::Status PositiveFinite(double value, const char* name) {
  if (std::isfinite(value) && value > 0.0) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat("loop proposals: ", name, " must be finite and > 0, got ", value));
}

absl::Status NonNegativeFinite(double value, const char* name) {
  if (std::isfinite(value) && value >= 0.0) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat("loop proposals: ", name, " must be finite and >= 0, got ", value));
}

// The frame whose arc length is nearest `s_m` (`arc_lengths_m` non-decreasing).
int NearestFrame(const std::vector<double>& arc_lengths_m, double s_m) {
  const auto it = std::lower_bound(arc_lengths_m.begin(), arc_lengths_m.end(), s_m);
  if (it == arc_lengths_m.begin()) return 0;
  if (it == arc_lengths_m.end()) return static_cast<int>(arc_lengths_m.size()) - 1;
  const int after = static_cast<int>(it - arc_lengths_m.begin());
  return (s_m - arc_lengths_m[after - 1] <= *it - s_m) ? after - 1 : after;
}

Eigen::Matrix3d DiagonalInformation(double sigma_x, double sigma_y, double sigma_theta) {
  return Eigen::Vector3d(1.0 / (sigma_x * sigma_x), 1.0 / (sigma_y * sigma_y),
                         1.0 / (sigma_theta * sigma_theta))
      .asDiagonal();
}

}  // namespace

absl::Status LoopProposalOptions::Validate() const {
  if (places_per_query < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("loop proposals: places_per_query must be >= 1, got ", places_per_query));
  }
  if (query_stride < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("loop proposals: query_stride must be >= 1, got ", query_stride));
  }
  if (min_frame_separation < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "loop proposals: min_frame_separation must be >= 1, got ", min_frame_separation));
  }
  FLATVPR_RETURN_IF_ERROR(NonNegativeFinite(min_arc_separation_m, "min_arc_separation_m"));
  FLATVPR_RETURN_IF_ERROR(PositiveFinite(max_distance_ratio, "max_distance_ratio"));
  if (sequence_half_window < 0 || min_sequence_support < 0) {
    return absl::InvalidArgumentError(
        "loop proposals: sequence_half_window and min_sequence_support must be >= 0");
  }
  FLATVPR_RETURN_IF_ERROR(PositiveFinite(sequence_tolerance_m, "sequence_tolerance_m"));
  FLATVPR_RETURN_IF_ERROR(PositiveFinite(sigma_along_m, "sigma_along_m"));
  FLATVPR_RETURN_IF_ERROR(PositiveFinite(sigma_lateral_m, "sigma_lateral_m"));
  FLATVPR_RETURN_IF_ERROR(PositiveFinite(sigma_theta_rad, "sigma_theta_rad"));
  FLATVPR_RETURN_IF_ERROR(
      NonNegativeFinite(gate_position_drift_fraction, "gate_position_drift_fraction"));
  FLATVPR_RETURN_IF_ERROR(
      NonNegativeFinite(gate_heading_drift_rad_per_sqrt_m, "gate_heading_drift_rad_per_sqrt_m"));
  LoopClosureGateOptions gate_check = gate;
  gate_check.min_index_separation = min_frame_separation;
  return gate_check.Validate();
}

absl::StatusOr<LoopProposalResult> ProposeLoopClosures(
    const query::PlaceSearcher& searcher, const DescriptorMatrix& rectified_descriptors,
    const std::vector<double>& frame_arc_lengths_m, const LoopProposalOptions& options) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  const int num_frames = static_cast<int>(rectified_descriptors.rows());
  if (num_frames == 0) return absl::InvalidArgumentError("loop proposals: no frames");
  if (static_cast<int>(frame_arc_lengths_m.size()) != num_frames) {
    return absl::InvalidArgumentError(
        absl::StrCat("loop proposals: ", frame_arc_lengths_m.size(), " arc lengths for ",
                     num_frames, " descriptor rows"));
  }
  for (int k = 0; k < num_frames; ++k) {
    if (!std::isfinite(frame_arc_lengths_m[k]) ||
        (k > 0 && frame_arc_lengths_m[k] < frame_arc_lengths_m[k - 1])) {
      return absl::InvalidArgumentError(absl::StrCat(
          "loop proposals: arc length of frame ", k, " is not finite or decreases"));
    }
  }

  DescriptorMatrix queries((num_frames + options.query_stride - 1) / options.query_stride,
                           rectified_descriptors.cols());
  for (int q = 0; q < queries.rows(); ++q) {
    queries.row(q) = rectified_descriptors.row(q * options.query_stride);
  }
  FLATVPR_ASSIGN_OR_RETURN(std::vector<std::vector<query::Place>> results,
                           searcher.SearchBatch(queries, options.places_per_query));

  LoopProposalResult result;
  result.num_queries = static_cast<int>(queries.rows());
  // Steps 1–2 per query: the best distinct place beyond the exclusion
  // window (nullptr when there is none).
  std::vector<const query::Place*> matches(result.num_queries, nullptr);
  std::vector<float> self_distances(result.num_queries, -1.0f);
  for (int q = 0; q < result.num_queries; ++q) {
    const double s_i = frame_arc_lengths_m[q * options.query_stride];
    const query::Place* match = nullptr;
    int match_rank = -1;
    for (int rank = 0; rank < static_cast<int>(results[q].size()); ++rank) {
      const query::Place& place = results[q][rank];
      if (std::abs(place.arc_length_m - s_i) < options.min_arc_separation_m) {
        ++result.num_temporal_rejected;
        if (self_distances[q] < 0.0f) self_distances[q] = place.distance_sq;
        continue;
      }
      if (match == nullptr) {
        match = &place;
        match_rank = rank;
      }
    }
    if (match == nullptr) continue;
    const bool distinct =
        self_distances[q] >= 0.0f
            ? match->distance_sq <= options.max_distance_ratio * self_distances[q]
            : match_rank == 0;
    if (!distinct) {
      ++result.num_indistinct_rejected;
      continue;
    }
    matches[q] = match;
  }

  const Eigen::Matrix3d information =
      DiagonalInformation(options.sigma_along_m, options.sigma_lateral_m, options.sigma_theta_rad);
  for (int q = 0; q < result.num_queries; ++q) {
    const query::Place* match = matches[q];
    if (match == nullptr) continue;
    const int i = q * options.query_stride;
    const double s_i = frame_arc_lengths_m[i];
    // Step 3: support by the neighbouring queries.
    int support = 0;
    for (int other = std::max(0, q - options.sequence_half_window);
         other <= std::min(result.num_queries - 1, q + options.sequence_half_window); ++other) {
      if (other == q || matches[other] == nullptr) continue;
      const double expected = frame_arc_lengths_m[other * options.query_stride] - s_i;
      const double seen = matches[other]->arc_length_m - match->arc_length_m;
      if (std::abs(seen - expected) <= options.sequence_tolerance_m) ++support;
    }
    if (support < options.min_sequence_support) {
      ++result.num_inconsistent_rejected;
      continue;
    }
    const int j = NearestFrame(frame_arc_lengths_m, match->arc_length_m);
    const double separation_m = s_i - frame_arc_lengths_m[j];
    if (j >= i || i - j < options.min_frame_separation ||
        separation_m < options.min_arc_separation_m) {
      continue;  // proposed by the later frame, or a temporal neighbour after all
    }
    const SE2 place_pose(match->pose);
    const SE2 frame_j_pose(searcher.map().PoseAt(frame_arc_lengths_m[j]));
    LoopProposal proposal;
    proposal.candidate = LoopClosureCandidate{j, i, frame_j_pose.Between(place_pose).ToPose2(),
                                              information};
    proposal.arc_separation_m = separation_m;
    proposal.distance_sq = match->distance_sq;
    proposal.self_distance_sq = self_distances[q];
    result.proposals.push_back(proposal);
  }
  return result;
}

absl::StatusOr<LoopProposalVerification> ProposeAndVerifyLoopClosures(
    const query::PlaceSearcher& searcher, const DescriptorMatrix& rectified_descriptors,
    const std::vector<double>& frame_arc_lengths_m, const LoopProposalOptions& options,
    PoseGraph* graph) {
  FLATVPR_ASSIGN_OR_RETURN(
      LoopProposalResult proposals,
      ProposeLoopClosures(searcher, rectified_descriptors, frame_arc_lengths_m, options));
  if (graph->num_nodes() != rectified_descriptors.rows()) {
    return absl::InvalidArgumentError(absl::StrCat("loop proposals: the graph has ",
                                                   graph->num_nodes(), " nodes for ",
                                                   rectified_descriptors.rows(), " frames"));
  }
  // Gate with Ω_gate on a copy that has the poses only; the real edges get
  // the measurement's Ω.
  std::vector<LoopClosureCandidate> gate_candidates;
  gate_candidates.reserve(proposals.proposals.size());
  const Eigen::Vector3d measurement_variance(options.sigma_along_m * options.sigma_along_m,
                                             options.sigma_lateral_m * options.sigma_lateral_m,
                                             options.sigma_theta_rad * options.sigma_theta_rad);
  for (const LoopProposal& proposal : proposals.proposals) {
    const double sigma_d = options.gate_position_drift_fraction * proposal.arc_separation_m;
    const double sigma_h =
        options.gate_heading_drift_rad_per_sqrt_m * std::sqrt(proposal.arc_separation_m);
    const Eigen::Vector3d variance =
        measurement_variance + Eigen::Vector3d(sigma_d * sigma_d, sigma_d * sigma_d,
                                               sigma_h * sigma_h);
    LoopClosureCandidate gate_candidate = proposal.candidate;
    gate_candidate.information = variance.cwiseInverse().asDiagonal();
    gate_candidates.push_back(gate_candidate);
  }
  PoseGraph probe;
  probe.poses = graph->poses;
  probe.node_ids = graph->node_ids;
  probe.poses_initialized = graph->poses_initialized;
  LoopClosureGateOptions gate = options.gate;
  gate.min_index_separation = options.min_frame_separation;
  FLATVPR_ASSIGN_OR_RETURN(LoopClosureVerification verification,
                           VerifyAndAddLoopClosures(gate_candidates, gate, &probe));
  for (size_t k = 0; k < proposals.proposals.size(); ++k) {
    if (!verification.accepted[k]) continue;
    const LoopClosureCandidate& candidate = proposals.proposals[k].candidate;
    graph->edges.push_back(PoseGraphEdge{candidate.from, candidate.to, candidate.measurement,
                                         candidate.information, EdgeClass::kLoop});
  }
  return LoopProposalVerification{std::move(proposals), std::move(verification)};
}

}  // namespace flatvpr::pgo
