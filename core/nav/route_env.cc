#include "core/nav/route_env.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"

namespace flatvpr::nav {

absl::Status RouteEnvOptions::Validate() const {
  if (actions_m.empty()) return absl::InvalidArgumentError("route env options: no actions");
  for (size_t k = 0; k < actions_m.size(); ++k) {
    if (!(std::isfinite(actions_m[k]) && actions_m[k] > 0.0)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "route env options: actions_m[", k, "] must be finite and > 0, got ", actions_m[k]));
    }
  }
  if (!(threshold > 0.0 && threshold <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("route env options: threshold must be in (0, 1], got ", threshold));
  }
  if (!std::isfinite(detection_reward) || !std::isfinite(step_cost) || !std::isfinite(metre_cost)) {
    return absl::InvalidArgumentError("route env options: rewards and costs must be finite");
  }
  if (max_steps < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("route env options: max_steps must be >= 0, got ", max_steps));
  }
  return absl::OkStatus();
}

absl::StatusOr<RouteEnvironment> RouteEnvironment::Create(const std::vector<Pose2>& poses,
                                                          SessionDetections detections,
                                                          const RouteEnvOptions& options) {
  if (absl::Status status = options.Validate(); !status.ok()) return status;
  if (poses.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("route env: a route needs at least 2 frames, got ", poses.size()));
  }
  if (detections.num_frames() != static_cast<int>(poses.size())) {
    return absl::InvalidArgumentError(absl::StrCat("route env: detections for ",
                                                   detections.num_frames(), " frames, route has ",
                                                   poses.size()));
  }
  auto arc_length = std::make_shared<std::vector<double>>(poses.size(), 0.0);
  for (size_t f = 0; f < poses.size(); ++f) {
    if (!std::isfinite(poses[f].x_m) || !std::isfinite(poses[f].y_m)) {
      return absl::InvalidArgumentError(absl::StrCat("route env: pose ", f, " is not finite"));
    }
    if (f > 0) {
      (*arc_length)[f] = (*arc_length)[f - 1] + std::hypot(poses[f].x_m - poses[f - 1].x_m,
                                                           poses[f].y_m - poses[f - 1].y_m);
    }
  }
  return RouteEnvironment(std::move(arc_length),
                          std::make_shared<const SessionDetections>(std::move(detections)),
                          options);
}

RouteEnvironment::RouteEnvironment(std::shared_ptr<const std::vector<double>> arc_length_m,
                                   std::shared_ptr<const SessionDetections> detections,
                                   const RouteEnvOptions& options)
    : arc_length_m_(std::move(arc_length_m)),
      detections_(std::move(detections)),
      options_(options),
      detected_(detections_->num_poles, 0) {
  Reset(0);
}

void RouteEnvironment::Reset(int start_frame) {
  std::fill(detected_.begin(), detected_.end(), 0);
  frame_ = start_frame_ = std::clamp(start_frame, 0, num_frames() - 1);
  steps_ = 0;
  distance_m_ = 0.0;
  return_ = 0.0;
  num_detected_ = 0;
  Observe(frame_);
  done_ = frame_ == num_frames() - 1;
}

int RouteEnvironment::Land(int frame, int action) const {
  const std::vector<double>& s = *arc_length_m_;
  const double target = s[frame] + options_.actions_m[action];
  const int after = static_cast<int>(std::lower_bound(s.begin(), s.end(), target) - s.begin());
  int landing;
  if (after >= num_frames()) {
    landing = num_frames() - 1;
  } else if (after > 0 && target - s[after - 1] < s[after] - target) {
    landing = after - 1;
  } else {
    landing = after;
  }
  return std::clamp(landing, frame + 1, num_frames() - 1);
}

int RouteEnvironment::Observe(int frame) {
  int fresh = 0;
  const SessionDetections& d = *detections_;
  for (int k = d.begin[frame]; k < d.begin[frame + 1]; ++k) {
    if (d.detections[k].confidence < options_.threshold) continue;
    uint8_t& seen = detected_[d.detections[k].pole];
    if (!seen) {
      seen = 1;
      ++fresh;
    }
  }
  num_detected_ += fresh;
  return fresh;
}

absl::StatusOr<EnvStep> RouteEnvironment::Step(int action) {
  if (done_) return absl::InvalidArgumentError("route env: the episode is over; Reset first");
  if (action < 0 || action >= num_actions()) {
    return absl::InvalidArgumentError(
        absl::StrCat("route env: action ", action, " is not in [0, ", num_actions(), ")"));
  }
  EnvStep step;
  step.frame = Land(frame_, action);
  step.distance_m = arc_length_m(step.frame) - arc_length_m(frame_);
  step.new_detections = Observe(step.frame);
  step.reward = options_.detection_reward * step.new_detections - options_.step_cost -
                options_.metre_cost * step.distance_m;
  frame_ = step.frame;
  ++steps_;
  distance_m_ += step.distance_m;
  return_ += step.reward;
  done_ = frame_ == num_frames() - 1 || (options_.max_steps > 0 && steps_ >= options_.max_steps);
  step.done = done_;
  return step;
}

int RouteEnvironment::DetectablePoles(int from_frame) const {
  const SessionDetections& d = *detections_;
  std::vector<uint8_t> reachable(d.num_poles, 0);
  int count = 0;
  for (int f = std::max(0, from_frame); f < num_frames(); ++f) {
    for (int k = d.begin[f]; k < d.begin[f + 1]; ++k) {
      if (d.detections[k].confidence < options_.threshold || reachable[d.detections[k].pole]) {
        continue;
      }
      reachable[d.detections[k].pole] = 1;
      ++count;
    }
  }
  return count;
}

std::vector<int> RouteEnvironment::PolesAt(int frame) const {
  std::vector<int> poles;
  const SessionDetections& d = *detections_;
  for (int k = d.begin[frame]; k < d.begin[frame + 1]; ++k) {
    if (d.detections[k].confidence >= options_.threshold) poles.push_back(d.detections[k].pole);
  }
  return poles;
}

}  // namespace flatvpr::nav
