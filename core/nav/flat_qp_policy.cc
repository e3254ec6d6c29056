#include "core/nav/flat_qp_policy.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/types/span.h"
#include "core/common/status_macros.h"
#include "core/map/route.h"

namespace flatvpr::nav {
namespace {

double MicrosecondsSince(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start)
      .count();
}

}  // namespace

absl::StatusOr<std::vector<LandmarkView>> MapLandmarkViews(const std::vector<Pose2>& map_poses,
                                                           const SessionDetections& map_detections,
                                                           double min_confidence) {
  if (map_detections.num_frames() != static_cast<int>(map_poses.size())) {
    return absl::InvalidArgumentError(
        absl::StrCat("map landmark views: detections for ", map_detections.num_frames(),
                     " frames, the map session has ", map_poses.size()));
  }
  const std::vector<double> arc_length_m = map::ArcLengths(map_poses);
  std::vector<int> best_frame(map_detections.num_poles, -1);
  std::vector<float> best(map_detections.num_poles, 0.0f);
  for (int f = 0; f < map_detections.num_frames(); ++f) {
    for (int k = map_detections.begin[f]; k < map_detections.begin[f + 1]; ++k) {
      const PoleDetection& d = map_detections.detections[k];
      if (d.confidence >= min_confidence && d.confidence > best[d.pole]) {
        best[d.pole] = d.confidence;
        best_frame[d.pole] = f;
      }
    }
  }
  std::vector<LandmarkView> views;
  for (int pole = 0; pole < map_detections.num_poles; ++pole) {
    const int f = best_frame[pole];
    if (f < 0) continue;
    views.push_back({pole, arc_length_m[f], Eigen::Vector2d(map_poses[f].x_m, map_poses[f].y_m)});
  }
  std::sort(views.begin(), views.end(), [](const LandmarkView& a, const LandmarkView& b) {
    return a.arc_length_m < b.arc_length_m;
  });
  return views;
}

FlatQpPolicy::FlatQpPolicy(const query::PlaceSearcher* searcher, std::vector<LandmarkView> views,
                           const DescriptorMatrix* query_descriptors,
                           const std::vector<Pose2>* query_truth,
                           const FlatQpPolicyOptions& options)
    : searcher_(searcher),
      views_(std::move(views)),
      query_descriptors_(query_descriptors),
      query_truth_(query_truth),
      options_(options) {
  if (options_.localize_with_truth) {
    const map::Route& route = searcher_->map().polyline();
    for (double s = route.start_arc_length_m(); s <= route.end_arc_length_m(); s += 1.0) {
      polyline_points_.push_back(route.PoseAtArcLength(s));
      polyline_arc_m_.push_back(s);
    }
  }
}

absl::StatusOr<int> FlatQpPolicy::Act(const RouteEnvironment& env) {
  const auto start = std::chrono::steady_clock::now();
  FlatQpDecision decision;
  decision.frame = env.frame();
  if (decision.frame >= query_descriptors_->rows() ||
      decision.frame >= static_cast<int>(query_truth_->size())) {
    return absl::InvalidArgumentError(
        absl::StrCat("FlatQP: no descriptor for frame ", decision.frame));
  }
  if (env.steps() == 0) landings_.clear();  // a new episode
  landings_.push_back(decision.frame);
  const DescriptorMatrix& q = *query_descriptors_;
  const int length = std::min<int>(std::max(1, options_.sequence_length), landings_.size());
  std::vector<query::Place> places;
  if (options_.localize_with_truth) {
    const Pose2& truth = (*query_truth_)[decision.frame];
    size_t nearest = 0;
    double best = std::numeric_limits<double>::infinity();
    for (size_t k = 0; k < polyline_points_.size(); ++k) {
      const double d =
          std::hypot(polyline_points_[k].x_m - truth.x_m, polyline_points_[k].y_m - truth.y_m);
      if (d < best) {
        best = d;
        nearest = k;
      }
    }
    query::Place place;
    place.pose = polyline_points_[nearest];
    place.arc_length_m = polyline_arc_m_[nearest];
    places.push_back(place);
  } else if (length == 1) {
    FLATVPR_ASSIGN_OR_RETURN(
        places, searcher_->Search(absl::MakeConstSpan(q.row(decision.frame).data(), q.cols()),
                                  options_.num_places));
  } else {
    DescriptorMatrix sequence(length, q.cols());
    std::vector<double> step_m;
    const int first = static_cast<int>(landings_.size()) - length;
    for (int j = 0; j < length; ++j) {
      const int frame = landings_[first + j];
      sequence.row(j) = q.row(frame);
      if (j > 0)
        step_m.push_back(env.arc_length_m(frame) - env.arc_length_m(landings_[first + j - 1]));
    }
    FLATVPR_ASSIGN_OR_RETURN(places,
                             searcher_->SearchSequence(sequence, step_m, options_.num_places));
  }
  if (places.empty()) return absl::FailedPreconditionError("FlatQP: the map has no places");
  const Pose2& truth = (*query_truth_)[decision.frame];
  for (size_t r = 0; r < places.size(); ++r) {
    const double error = std::hypot(places[r].pose.x_m - truth.x_m, places[r].pose.y_m - truth.y_m);
    if (r == 0) decision.localization_error_m = error;
    if (error <= options_.tau_m && decision.first_correct_rank == query::kNoCorrectResult) {
      decision.first_correct_rank = static_cast<int>(r) + 1;
    }
  }
  const query::Place& here = places.front();
  const auto next =
      std::upper_bound(views_.begin(), views_.end(), here.arc_length_m + options_.min_ahead_m,
                       [](double s, const LandmarkView& v) { return s < v.arc_length_m; });
  const std::vector<double>& actions = env.options().actions_m;
  int action = static_cast<int>(std::max_element(actions.begin(), actions.end()) - actions.begin());
  if (next != views_.end()) {
    decision.nbv_distance_m = next->arc_length_m - here.arc_length_m;
    // The largest action that does not pass the view, else the smallest.
    int shortest = 0;
    int within = -1;
    for (int k = 0; k < static_cast<int>(actions.size()); ++k) {
      if (actions[k] < actions[shortest]) shortest = k;
      if (actions[k] <= decision.nbv_distance_m + options_.landing_slack_m &&
          (within < 0 || actions[k] > actions[within])) {
        within = k;
      }
    }
    action = within >= 0 ? within : shortest;
    const Eigen::Vector2d position(here.pose.x_m, here.pose.y_m);
    const Eigen::Vector2d velocity =
        options_.cruise_speed_mps *
        Eigen::Vector2d(std::cos(here.pose.theta_rad), std::sin(here.pose.theta_rad));
    const auto plan_start = std::chrono::steady_clock::now();
    FLATVPR_ASSIGN_OR_RETURN(
        const FlatQpPlan plan,
        PlanFlatTrajectory(position, velocity, next->position, options_.planner));
    decision.plan_us = MicrosecondsSince(plan_start);
    decision.plan_status = plan.status;
  }
  decision.action = action;
  decision.decision_us = MicrosecondsSince(start);
  decisions_.push_back(decision);
  return action;
}

absl::StatusOr<query::RetrievalMetrics> DecisionMetrics(
    const std::vector<FlatQpDecision>& decisions, int num_places) {
  std::vector<int> ranks;
  ranks.reserve(decisions.size());
  for (const FlatQpDecision& d : decisions) ranks.push_back(d.first_correct_rank);
  return query::MetricsFromFirstCorrectRanks(ranks, num_places);
}

}  // namespace flatvpr::nav
