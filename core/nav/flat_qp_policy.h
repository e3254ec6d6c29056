// FlatQP as a navigation policy (the paper's Supplementary D; issue 16): at
// each landing the robot localizes with a place query against the map, takes
// the next pole of the map's landmark layer ahead of it as the next-best view
// (NBV), and plans its flat-output trajectory toward it (flat_qp.h).
//
// The map's landmark layer (MapLandmarkViews): for every pole the map session
// detected (confidence ≥ a floor at some frame, whatever the season made of
// it), its best viewpoint — the map frame of highest confidence — at that
// frame's arc length along the map session (map::ArcLengths, the map's own
// arc length).
//
// One decision, from the adapted descriptors of the last L landings (the
// current one last) and the distances driven between them (odometry):
//   1. places = searcher.SearchSequence of them (L = 1: Search of the
//      current one), k places; the top place gives ŝ and the pose;
//   2. NBV = the first view with arc length > ŝ + min_ahead_m (none: the
//      largest action, toward the route's end);
//   3. the step = the largest action a_k ≤ s_NBV − ŝ + landing_slack_m, so
//      that the robot closes in on the view without passing it (the
//      smallest action when none is that short);
//   4. the trajectory: PlanFlatTrajectory from the top place's position, at
//      cruise_speed_mps along its heading, to the NBV's position — the motion
//      a controller would follow for the next N·Δt; its status and solve time
//      are recorded. The discrete task moves by the action of step 3.
// Each decision is recorded with the rank of the first place within τ of the
// landing frame's true position (the paper's FlatQP R@1, R@5, MRR columns).
//
// Holds pointers to the searcher, the query's descriptors and true poses,
// which must outlive it; not thread-safe.
#ifndef FLATVPR_CORE_NAV_FLAT_QP_POLICY_H_
#define FLATVPR_CORE_NAV_FLAT_QP_POLICY_H_

#include <Eigen/Core>
#include <vector>

#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/nav/flat_qp.h"
#include "core/nav/landmark_layer.h"
#include "core/nav/route_env.h"
#include "core/query/evaluation.h"
#include "core/query/place_search.h"

namespace flatvpr::nav {

// A pole's best viewpoint along the map session.
struct LandmarkView {
  int pole = 0;
  double arc_length_m = 0.0;
  Eigen::Vector2d position = Eigen::Vector2d::Zero();
};

// The views of the poles `map_detections` (of the frames `map_poses`) sees
// at ≥ min_confidence, by arc length. InvalidArgument for mismatched sizes.
absl::StatusOr<std::vector<LandmarkView>> MapLandmarkViews(const std::vector<Pose2>& map_poses,
                                                           const SessionDetections& map_detections,
                                                           double min_confidence);

struct FlatQpPolicyOptions {
  FlatQpOptions planner;
  // Places per query (the ranks R@k counts within).
  int num_places = 5;
  // τ of R@k, metres (the paper's 25 m).
  double tau_m = 25.0;
  // L: the landings a query matches as a sequence (1: the current alone).
  int sequence_length = 5;
  // A view this close ahead of ŝ is the one the robot stands at: the next.
  double min_ahead_m = 0.5;
  // An action may pass the view by this much (a landing is on the nearest frame).
  double landing_slack_m = 0.5;
  // The trajectory's start speed along the localized heading (≤ v_max).
  double cruise_speed_mps = 1.0;
  // A diagnostic, not a method: ŝ and the pose from the map's polyline point
  // nearest to the true position (sampled every metre) instead of a place
  // query, to tell the planner's targeting from the localization.
  bool localize_with_truth = false;
};

// What one decision saw and did.
struct FlatQpDecision {
  int frame = 0;
  int first_correct_rank = query::kNoCorrectResult;  // 1-based, or none within num_places
  double localization_error_m = 0.0;                 // top place to the truth
  double nbv_distance_m = 0.0;                       // s_NBV − ŝ (0 without a view ahead)
  int action = 0;
  SocpStatus plan_status = SocpStatus::kMaxIterations;
  double plan_us = 0.0;      // PlanFlatTrajectory
  double decision_us = 0.0;  // the whole decision, search included
};

class FlatQpPolicy {
 public:
  // `searcher` over the map; `views` from MapLandmarkViews; the query
  // session's adapted descriptors (one row per frame) and true poses.
  FlatQpPolicy(const query::PlaceSearcher* searcher, std::vector<LandmarkView> views,
               const DescriptorMatrix* query_descriptors, const std::vector<Pose2>* query_truth,
               const FlatQpPolicyOptions& options = {});

  // The action at env's current frame (a Policy of baselines.h). Errors of
  // the search and of the planner's input checks.
  absl::StatusOr<int> Act(const RouteEnvironment& env);

  const std::vector<FlatQpDecision>& decisions() const { return decisions_; }

 private:
  const query::PlaceSearcher* searcher_;
  std::vector<LandmarkView> views_;
  const DescriptorMatrix* query_descriptors_;
  const std::vector<Pose2>* query_truth_;
  FlatQpPolicyOptions options_;
  std::vector<FlatQpDecision> decisions_;
  std::vector<int> landings_;           // this episode's landing frames
  std::vector<Pose2> polyline_points_;  // localize_with_truth: the map every metre
  std::vector<double> polyline_arc_m_;
};

// R@1, R@5 and MRR over `decisions` (ranks within num_places).
absl::StatusOr<query::RetrievalMetrics> DecisionMetrics(
    const std::vector<FlatQpDecision>& decisions, int num_places);

}  // namespace flatvpr::nav

#endif  // FLATVPR_CORE_NAV_FLAT_QP_POLICY_H_
