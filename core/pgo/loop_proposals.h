// Loop-closure candidates proposed by place queries of a session against its
// own map, then verified by geometry (DESIGN.md §7, "beyond the paper";
// issue 5).
//
// Inputs: a PlaceSearcher over the map built from the session (so the map's
// arc length s is the session's own: frame k sits at s_k, non-decreasing),
// and the session's descriptors rectified by the map's adapter, one row per
// pose-graph node. For every queried frame i:
//
//  1. Search the top `places_per_query` places. Results closer to frame i
//     than the exclusion window — |s_place − s_i| < min_arc_separation_m —
//     are its temporal neighbours (on a map of its own session the best match
//     is frame i's own place); the best one of them gives d²_self.
//  2. The best remaining place P (rank order) maps to frame j, the frame
//     whose s_j is nearest s_place. It is a candidate when j < i (each pair
//     proposed once, by its later frame), i − j ≥ min_frame_separation,
//     s_i − s_j ≥ min_arc_separation_m, and it is distinctive:
//     d²_P ≤ max_distance_ratio · d²_self (when no temporal neighbour is in
//     the top k, P ranked first, i.e. it beat the frame's own place).
//  3. Sequence consistency (as SeqSLAM relies on sequences, not single
//     frames): a true revisit is seen by the queries around i too, matching
//     places that advance with them. Candidate (i, s_place) is kept when at
//     least `min_sequence_support` other queried frames i' with
//     |i' − i| ≤ sequence_half_window have their own best distinct match at
//     s' with |(s' − s_place) − (s_i' − s_i)| ≤ sequence_tolerance_m
//     (same direction of travel; opposite-direction revisits are not
//     proposed).
//  4. Measurement. The place query says "frame i was taken at P" (P = the
//     map's pose at s_place, on its polyline); frame j lies at
//     Q = PoseAt(s_j). The candidate edge is (a = j → b = i) with
//
//        Z_ji = Q⁻¹ ∘ P
//
//     (a small offset along the route, the part of s_place − s_j that the
//     frame spacing leaves; nothing of frame i's true pose is used). Its
//     information is diagonal in j's frame (x along the route, y lateral):
//
//        Ω = diag(1/σ_along², 1/σ_lateral², 1/σ_θ²)
//
//     σ_along: the place's position error along the route; σ_lateral: the
//     lateral offset between the two passes (the map cannot see it);
//     σ_θ: their heading difference. Being near-identity in rotation, Ω
//     means the same in the g2o and the paper convention.
//
// Verification (VerifyAndAddLoopClosures): the χ² gate eᵀ Ω_gate e ≤
// chi2_threshold against the current estimate (odometry chained), where the
// gate covariance adds the odometry's expected drift over the arc length
// Δs = s_i − s_j travelled between the two frames:
//
//    Ω_gate⁻¹ = Ω⁻¹ + diag(σ_d², σ_d², σ_h²),
//    σ_d = gate_position_drift_fraction · Δs,
//    σ_h = gate_heading_drift_rad_per_sqrt_m · √Δs,
//
// (loop_closure.h: "callers that expect drift should pass a correspondingly
// weaker Ω"). Accepted candidates join the graph as kLoop edges with the
// measurement's own Ω, not Ω_gate.
//
// Thread-compatible; the searcher is only read.
#ifndef FLATVPR_CORE_PGO_LOOP_PROPOSALS_H_
#define FLATVPR_CORE_PGO_LOOP_PROPOSALS_H_

#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/pgo/loop_closure.h"
#include "core/pgo/pose_graph.h"
#include "core/query/place_search.h"

namespace flatvpr::pgo {

struct LoopProposalOptions {
  // Places searched per queried frame (k), ≥ 1. In kDense mode the top k
  // are mostly the frame's own neighbourhood: k must exceed the exclusion
  // window's entries (≈ 2·min_arc_separation_m / spacing) to see beyond it.
  int places_per_query = 8;
  // Query every `query_stride`-th node (0, stride, 2·stride, …), ≥ 1.
  int query_stride = 1;
  // Temporal neighbours: candidates need i − j ≥ this (≥ 1) …
  int min_frame_separation = 100;
  // … and s_i − s_j ≥ this many metres of arc length (≥ 0); places within it
  // of s_i count as the frame's own place.
  double min_arc_separation_m = 100.0;
  // Distinctiveness: d²_candidate ≤ ratio · d²_self (> 0).
  double max_distance_ratio = 1.5;
  // Sequence consistency (step 3): neighbours looked at on each side (≥ 0),
  // how many must agree (≥ 0; 0 disables the check), tolerance (> 0). The
  // tolerance must stay well below the window's travel (half_window × frame
  // spacing), or a match that does not advance (a place clamped at a segment
  // end, a "hub" place close to many queries) passes as a sequence.
  int sequence_half_window = 10;
  int min_sequence_support = 5;
  double sequence_tolerance_m = 3.0;
  // Standard deviations of the measurement (> 0), see the header comment.
  double sigma_along_m = 3.0;
  double sigma_lateral_m = 2.0;
  double sigma_theta_rad = 0.15;
  // Gate: threshold, convention (min_index_separation is taken from
  // min_frame_separation).
  LoopClosureGateOptions gate;
  // Expected odometry drift widening the gate (≥ 0), see the header comment.
  double gate_position_drift_fraction = 0.2;
  double gate_heading_drift_rad_per_sqrt_m = 0.01;

  // InvalidArgument naming the first bad field.
  absl::Status Validate() const;
};

// One proposal with where it came from.
struct LoopProposal {
  LoopClosureCandidate candidate;  // from = j (earlier), to = i (the query)
  double arc_separation_m = 0.0;   // s_i − s_j
  float distance_sq = 0.0f;        // d² of the matched place
  float self_distance_sq = 0.0f;   // d²_self (−1 when no temporal neighbour was in the top k)
};

struct [[nodiscard]] LoopProposalResult {
  int num_queries = 0;              // frames queried
  int num_temporal_rejected = 0;    // results dropped as temporal neighbours
  int num_indistinct_rejected = 0;  // best non-neighbour place failed the distance ratio
  int num_inconsistent_rejected = 0;  // not supported by the neighbouring queries
  std::vector<LoopProposal> proposals;
};

// Steps 1–3 of the header comment. `rectified_descriptors` row k and
// `frame_arc_lengths_m[k]` belong to node k. Errors: InvalidArgument for bad
// options, sizes that disagree, an empty input, arc lengths that are not
// finite or decrease; those of PlaceSearcher::SearchBatch.
absl::StatusOr<LoopProposalResult> ProposeLoopClosures(
    const query::PlaceSearcher& searcher, const DescriptorMatrix& rectified_descriptors,
    const std::vector<double>& frame_arc_lengths_m, const LoopProposalOptions& options);

struct [[nodiscard]] LoopProposalVerification {
  LoopProposalResult proposals;
  LoopClosureVerification verification;  // gate χ² (with Ω_gate) per proposal
};

// ProposeLoopClosures, then the drift-widened gate against graph->poses;
// accepted proposals are appended to graph->edges as kLoop edges with their
// measurement Ω. `graph` has one node per descriptor row. Errors: those of
// ProposeLoopClosures and VerifyAndAddLoopClosures (nothing added then).
absl::StatusOr<LoopProposalVerification> ProposeAndVerifyLoopClosures(
    const query::PlaceSearcher& searcher, const DescriptorMatrix& rectified_descriptors,
    const std::vector<double>& frame_arc_lengths_m, const LoopProposalOptions& options,
    PoseGraph* graph);

}  // namespace flatvpr::pgo

#endif  // FLATVPR_CORE_PGO_LOOP_PROPOSALS_H_
