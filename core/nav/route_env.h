// The navigation task of the paper's Supplementary D (DESIGN.md §8, issue 16):
// a POMDP along a route.
//
// The route is a session's frames in driving order, at arc lengths s_0 = 0 ≤
// s_1 ≤ … (the cumulative distance between consecutive poses). The robot
// stands at a frame. Action k moves it forward by a_k metres (by default
// {1, 2, 5, 10, 20, 50, 100}) to the frame nearest to s_i + a_k, found by
// binary search over s (O(log N)); ties go to the later frame, and an action
// always moves at least one frame (a robot that is told to go forward does),
// and at most to the last frame.
//
// A pole is detected when the robot *lands* on a frame where the pole's
// detector confidence (landmark_layer.h) is ≥ the threshold; the start frame
// counts as a landing. A pole whose confident stretch lies inside a jump, not
// at its landing frame, is missed (pass-through). Reward of a step:
//   r = detection_reward · (poles detected for the first time)
//       − step_cost − metre_cost · (s_j − s_i).
// The episode ends on the last frame, or after max_steps steps (0: no limit).
//
// A value; not thread-safe; copies are independent episodes over shared
// immutable route data.
#ifndef FLATVPR_CORE_NAV_ROUTE_ENV_H_
#define FLATVPR_CORE_NAV_ROUTE_ENV_H_

#include <memory>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/nav/landmark_layer.h"

namespace flatvpr::nav {

struct RouteEnvOptions {
  // a_k, metres, each > 0.
  std::vector<double> actions_m = {1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0};
  // The detection threshold (the paper: 0.3, 0.4, 0.5).
  double threshold = 0.4;
  double detection_reward = 100.0;
  double step_cost = 1.0;
  double metre_cost = 0.05;
  // Steps per episode at most; 0: until the last frame.
  int max_steps = 0;

  // InvalidArgument naming the first field out of range.
  absl::Status Validate() const;
};

// What one step did.
struct [[nodiscard]] EnvStep {
  int frame = 0;  // the landing frame
  double reward = 0.0;
  int new_detections = 0;   // poles detected for the first time
  double distance_m = 0.0;  // s_j − s_i
  bool done = false;
};

class RouteEnvironment {
 public:
  // A route over `poses` (frames in driving order) with their detections
  // (detections.num_frames() == poses.size()). InvalidArgument for invalid
  // options, fewer than 2 frames, a mismatched detection table or a
  // non-finite pose.
  static absl::StatusOr<RouteEnvironment> Create(const std::vector<Pose2>& poses,
                                                 SessionDetections detections,
                                                 const RouteEnvOptions& options = {});

  // Starts an episode at `start_frame` (clamped to the route), observing its
  // detections (no reward).
  void Reset(int start_frame);
  // Takes action `action` (an index into options().actions_m). After the
  // episode is done, InvalidArgument; so for an action out of range.
  absl::StatusOr<EnvStep> Step(int action);

  // The frame action `action` lands on from `frame` (frame < num_frames() − 1).
  int Land(int frame, int action) const;

  int num_frames() const { return static_cast<int>(arc_length_m_->size()); }
  int num_actions() const { return static_cast<int>(options_.actions_m.size()); }
  double arc_length_m(int frame) const { return (*arc_length_m_)[frame]; }
  const RouteEnvOptions& options() const { return options_; }
  const SessionDetections& detections() const { return *detections_; }

  // The episode so far.
  int frame() const { return frame_; }
  int start_frame() const { return start_frame_; }
  int steps() const { return steps_; }
  double distance_m() const { return distance_m_; }
  double episode_return() const { return return_; }
  int detected() const { return num_detected_; }
  bool done() const { return done_; }
  bool is_detected(int pole) const { return detected_[pole] != 0; }

  // Poles whose confidence reaches the threshold at some frame ≥ from_frame:
  // the poles an episode from there can detect (recall's denominator).
  int DetectablePoles(int from_frame) const;
  // The poles detected at `frame` (confidence ≥ threshold), ascending.
  std::vector<int> PolesAt(int frame) const;

 private:
  RouteEnvironment(std::shared_ptr<const std::vector<double>> arc_length_m,
                   std::shared_ptr<const SessionDetections> detections,
                   const RouteEnvOptions& options);
  // Marks the poles at `frame`; returns how many were new.
  int Observe(int frame);

  std::shared_ptr<const std::vector<double>> arc_length_m_;
  std::shared_ptr<const SessionDetections> detections_;
  RouteEnvOptions options_;
  std::vector<uint8_t> detected_;
  int frame_ = 0;
  int start_frame_ = 0;
  int steps_ = 0;
  double distance_m_ = 0.0;
  double return_ = 0.0;
  int num_detected_ = 0;
  bool done_ = false;
};

}  // namespace flatvpr::nav

#endif  // FLATVPR_CORE_NAV_ROUTE_ENV_H_
