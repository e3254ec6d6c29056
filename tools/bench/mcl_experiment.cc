#include "tools/bench/mcl_experiment.h"

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <memory>
#include <numbers>
#include <optional>
#include <ostream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "core/common/status_macros.h"
#include "core/common/types.h"
#include "core/io/binary_file.h"
#include "core/io/nclt.h"
#include "core/io/svg_plot.h"
#include "core/io/world_folder.h"
#include "core/learn/adapter.h"
#include "core/learn/trainer.h"
#include "core/map/anchor_selection.h"
#include "core/map/anchors.h"
#include "core/map/route.h"
#include "core/map/sparse_map.h"
#include "core/mcl/monte_carlo_localizer.h"
#include "core/mcl/observation_likelihood.h"
#include "core/mcl/random.h"
#include "core/mcl/route_grid_filter.h"
#include "core/mcl/route_observation_model.h"
#include "core/sim/world.h"
#include "tools/bench/route_adapter.h"

namespace flatvpr::tools {
namespace {

constexpr double kPi = std::numbers::pi;

double WrapAngle(double a) { return std::atan2(std::sin(a), std::cos(a)); }

// A query or map traversal: truth, raw descriptors and odometry.
struct Traversal {
  std::string name;
  std::vector<Pose2> poses;
  DescriptorMatrix descriptors;  // raw
  std::vector<Pose2> odometry;   // odometry[0] = identity
};

// ---------------------------------------------------------------------------
// NCLT 1 Hz files (shared/data/SOURCES.md): ground truth and wheel speeds.

struct NcltSession {
  std::string name;  // "2012-11-04"
  int year = 0, month = 0, day = 0;
  std::vector<Pose2> poses;  // (x north, y east, yaw): used as a planar frame as is
  // Wheel speeds in each row: the last reading at or before t_s − 1.
  std::vector<double> wheel_left_mps;
  std::vector<double> wheel_right_mps;
};

absl::StatusOr<NcltSession> ReadNcltSession(const std::string& dir, const std::string& name) {
  NcltSession session;
  session.name = name;
  const std::vector<std::string> date = absl::StrSplit(name, '-');
  if (date.size() != 3 || !absl::SimpleAtoi(date[0], &session.year) ||
      !absl::SimpleAtoi(date[1], &session.month) || !absl::SimpleAtoi(date[2], &session.day)) {
    return absl::InvalidArgumentError(
        absl::StrCat("NCLT session name '", name, "' is not a date YYYY-MM-DD"));
  }
  const std::string path = absl::StrCat(dir, "/nclt_", name, "_1hz.csv");
  FLATVPR_ASSIGN_OR_RETURN(io::NcltTrack track,
                           io::ReadNclt1HzCsv(path, io::Nclt1HzOptions{.wheel_speeds = true}));
  if (track.poses.size() < 2) {
    return absl::InvalidArgumentError(absl::StrCat(path, ": fewer than 2 usable rows"));
  }
  session.poses = std::move(track.poses);
  session.wheel_left_mps = std::move(track.wheel_left_mps);
  session.wheel_right_mps = std::move(track.wheel_right_mps);
  return session;
}

// Wheel speeds averaged over step i−1 → i: rows i and i+1 hold the readings
// at t_{i−1} and t_i (the source's one-step lag), trapezoid rule.
void StepWheelSpeeds(const NcltSession& s, int i, double* left, double* right) {
  const int next = std::min<int>(i + 1, static_cast<int>(s.poses.size()) - 1);
  *left = 0.5 * (s.wheel_left_mps[i] + s.wheel_left_mps[next]);
  *right = 0.5 * (s.wheel_right_mps[i] + s.wheel_right_mps[next]);
}

// Differential-drive model at Δt = 1 s: Δs = k·(v_l + v_r)/2,
// Δθ = (v_l − v_r)/b (NCLT's yaw turns clockwise seen from above: x north,
// y east, z down). k and b by least squares of the ground-truth step
// lengths and yaw changes of one session.
struct WheelCalibration {
  double speed_scale = 1.0;   // k
  double wheel_base_m = 1.0;  // b
  double yaw_residual_rms_rad = 0.0;
  double yaw_change_rms_rad = 0.0;
  double distance_residual_rms_m = 0.0;
};

absl::StatusOr<WheelCalibration> CalibrateWheels(const NcltSession& s) {
  double dd = 0.0, dy = 0.0, vv = 0.0, vd = 0.0;
  const int n = static_cast<int>(s.poses.size());
  for (int i = 1; i < n; ++i) {
    double left, right;
    StepWheelSpeeds(s, i, &left, &right);
    const Pose2 step = RelativePose(s.poses[i - 1], s.poses[i]);
    const double diff = left - right, v = 0.5 * (left + right);
    const double distance = std::hypot(step.x_m, step.y_m);
    dd += diff * diff;
    dy += diff * step.theta_rad;
    vv += v * v;
    vd += v * distance;
  }
  if (!(dy > 0.0 && vd > 0.0)) {
    return absl::FailedPreconditionError("wheel calibration: speeds do not explain the motion");
  }
  WheelCalibration cal;
  cal.wheel_base_m = dd / dy;
  cal.speed_scale = vd / vv;
  double ry = 0.0, rr = 0.0, rd = 0.0;
  for (int i = 1; i < n; ++i) {
    double left, right;
    StepWheelSpeeds(s, i, &left, &right);
    const Pose2 step = RelativePose(s.poses[i - 1], s.poses[i]);
    const double e = step.theta_rad - (left - right) / cal.wheel_base_m;
    ry += e * e;
    rr += step.theta_rad * step.theta_rad;
    const double ed = std::hypot(step.x_m, step.y_m) - cal.speed_scale * 0.5 * (left + right);
    rd += ed * ed;
  }
  cal.yaw_residual_rms_rad = std::sqrt(ry / (n - 1));
  cal.yaw_change_rms_rad = std::sqrt(rr / (n - 1));
  cal.distance_residual_rms_m = std::sqrt(rd / (n - 1));
  return cal;
}

std::vector<Pose2> WheelOdometry(const NcltSession& s, const WheelCalibration& cal) {
  std::vector<Pose2> odometry(s.poses.size());
  for (size_t i = 1; i < s.poses.size(); ++i) {
    double left, right;
    StepWheelSpeeds(s, static_cast<int>(i), &left, &right);
    const double distance = cal.speed_scale * 0.5 * (left + right);
    const double turn = (left - right) / cal.wheel_base_m;
    // Midpoint (second-order) integration of the arc.
    odometry[i] = {distance * std::cos(0.5 * turn), distance * std::sin(0.5 * turn), turn};
  }
  return odometry;
}

// Ground-truth increments plus the synthetic world's odometry noise
// (docs/WORLD.md): σ = 0.02·√d on dx, dy and 0.5°·√d on dθ.
std::vector<Pose2> NoisyGroundTruthOdometry(const std::vector<Pose2>& poses, uint64_t seed) {
  const sim::WorldOptions world;
  mcl::Rng rng(seed);
  std::vector<Pose2> odometry(poses.size());
  const double heading_noise_rad = world.odometry_heading_noise_deg_per_m * kPi / 180.0;
  for (size_t i = 1; i < poses.size(); ++i) {
    const Pose2 step = RelativePose(poses[i - 1], poses[i]);
    const double root = std::sqrt(std::hypot(step.x_m, step.y_m));
    const double sigma = world.odometry_translation_noise * root;
    odometry[i] = {step.x_m + sigma * rng.Normal(), step.y_m + sigma * rng.Normal(),
                   WrapAngle(step.theta_rad + heading_noise_rad * root * rng.Normal())};
  }
  return odometry;
}

// ---------------------------------------------------------------------------
// Statistics.

double Mean(const std::vector<double>& v) {
  if (v.empty()) return 0.0;
  double sum = 0.0;
  for (double x : v) sum += x;
  return sum / v.size();
}

double Std(const std::vector<double>& v) {
  if (v.empty()) return 0.0;
  const double mean = Mean(v);
  double sum = 0.0;
  for (double x : v) sum += (x - mean) * (x - mean);
  return std::sqrt(sum / v.size());
}

double Median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 == 1 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// First step from which every error ≤ radius, or −1.
int ConvergeStep(const std::vector<double>& error_m, double radius_m) {
  int step = static_cast<int>(error_m.size());
  while (step > 0 && error_m[step - 1] <= radius_m) --step;
  return step == static_cast<int>(error_m.size()) ? -1 : step;
}

const char* ModeColour(const std::string& mode) {
  return mode == "classical" ? "#1f77b4" : "#d62728";
}

absl::Status WriteText(const std::string& path, const std::string& text) {
  std::ofstream file(path);
  file << text;
  file.close();
  if (!file) return absl::InternalError(absl::StrCat("cannot write ", path));
  return absl::OkStatus();
}

// Error vs step (per-season thin lines, median bold) and the error CDF over
// every (season, step) of the runs.
absl::Status WritePlots(const std::string& dir, MclConfiguration* config) {
  const double kMinError = 0.1, kMaxError = 2000.0;
  int max_len = 1;
  for (const MclModeResult& m : config->modes) {
    for (const MclRun& r : m.runs) max_len = std::max<int>(max_len, r.error_m.size());
  }
  const std::string title =
      absl::StrCat(config->dataset, ", ", config->adapter, " adapter, ", config->odometry);
  io::SvgPlot curve(absl::StrCat("MCL error vs step: ", title),
                io::PlotAxis{0.0, static_cast<double>(max_len - 1), false, "step (frame, 1 Hz)"},
                io::PlotAxis{kMinError, kMaxError, true, "position error (m, log)"});
  io::SvgPlot cdf(absl::StrCat("MCL error CDF over all steps: ", title),
              io::PlotAxis{kMinError, kMaxError, true, "position error (m, log)"},
              io::PlotAxis{0.0, 1.0, false, "fraction of steps"});
  for (const MclModeResult& m : config->modes) {
    const std::string colour = ModeColour(m.mode);
    for (const MclRun& r : m.runs) {
      io::PlotSeries s{colour, 0.8, 0.25, {}, ""};
      const int stride = std::max<int>(1, r.error_m.size() / 800);
      for (size_t k = 0; k < r.error_m.size(); k += stride)
        s.points.emplace_back(k, std::max(kMinError, r.error_m[k]));
      curve.Add(std::move(s));
    }
    io::PlotSeries median{colour, 2.5, 1.0, {}, absl::StrCat(m.mode, " (median of seasons)")};
    std::vector<double> all;
    for (int k = 0; k < max_len; ++k) {
      std::vector<double> at;
      for (const MclRun& r : m.runs) {
        if (k < static_cast<int>(r.error_m.size())) at.push_back(r.error_m[k]);
      }
      if (!at.empty() && (k % std::max(1, max_len / 800) == 0 || k == max_len - 1)) {
        median.points.emplace_back(k, std::max(kMinError, Median(at)));
      }
    }
    curve.Add(std::move(median));
    for (const MclRun& r : m.runs) all.insert(all.end(), r.error_m.begin(), r.error_m.end());
    std::sort(all.begin(), all.end());
    io::PlotSeries c{colour, 2.5, 1.0, {}, m.mode};
    const size_t stride = std::max<size_t>(1, all.size() / 1000);
    for (size_t k = 0; k < all.size(); k += stride) {
      c.points.emplace_back(std::max(kMinError, all[k]), static_cast<double>(k + 1) / all.size());
    }
    if (!all.empty()) c.points.emplace_back(std::max(kMinError, all.back()), 1.0);
    cdf.Add(std::move(c));
  }
  io::SvgPlot* plots[2] = {&curve, &cdf};
  const char* suffix[2] = {"_error_vs_step.svg", "_error_cdf.svg"};
  for (int p = 0; p < 2; ++p) {
    const std::string path = absl::StrCat(dir, "/", config->name, suffix[p]);
    FLATVPR_RETURN_IF_ERROR(WriteText(path, plots[p]->Render()));
    config->plots.push_back(path);
  }
  return absl::OkStatus();
}

// ---------------------------------------------------------------------------
// The experiment.

absl::StatusOr<learn::Adapter> TrainMapAdapter(const Traversal& map_traversal,
                                               const MclExperimentOptions& options,
                                               const MclProgress& say,
                                               std::vector<std::string>* notes) {
  RouteAdapterOptions adapter_options;
  adapter_options.epochs = options.adapter_epochs;
  adapter_options.anchor_spacing_m = options.anchor_spacing_m;
  adapter_options.seed = options.seed;
  adapter_options.threads = options.threads;
  say(absl::StrFormat("  training the adapter on %s: %d frames, %d epochs", map_traversal.name,
                      map_traversal.descriptors.rows(), options.adapter_epochs));
  learn::TrainingSummary summary;
  FLATVPR_ASSIGN_OR_RETURN(
      learn::Adapter adapter,
      TrainRouteAdapter(map_traversal.poses, map_traversal.descriptors, adapter_options, &summary));
  notes->push_back(absl::StrFormat("adapter on %s: %d epochs, %.1f s wall", map_traversal.name,
                                   summary.epochs_run, summary.wall_s));
  say(absl::StrFormat("  trained in %.1f s", summary.wall_s));
  return adapter;
}

// <out_dir>/<configuration>_trace.csv (MclExperimentOptions::trace).
absl::Status WriteTrace(const std::string& dir, const MclConfiguration& config) {
  std::string csv =
      "mode,session,step,error_m,along_error_m,truth_lateral_m,estimate_lateral_m,truth_facing,"
      "heading_error_rad,mode_std_m,mode_weight,residual_ratio,state\n";
  for (const MclModeResult& m : config.modes) {
    for (const MclRun& r : m.runs) {
      for (size_t k = 0; k < r.error_m.size(); ++k) {
        absl::StrAppendFormat(&csv, "%s,%s,%d,%.3f,%.3f,%.3f,%.3f,%d,%.3f,%.3f,%.4f,%.4f,%s\n",
                              m.mode, r.query_session, k, r.error_m[k], r.along_error_m[k],
                              r.truth_lateral_m[k], r.estimate_lateral_m[k], r.truth_facing[k],
                              r.heading_error_rad[k], r.mode_std_m[k],
                              r.mode_weight[k], r.residual_ratio[k],
                              mcl::LocalizationStateName(r.state[k]));
      }
    }
  }
  return WriteText(absl::StrCat(dir, "/", config.name, "_trace.csv"), csv);
}

// The map a configuration localizes on: its observation model and calibration.
struct MapModel {
  std::shared_ptr<const mcl::RouteObservationModel> model;
  mcl::ObservationCalibration calibration;
};

// One run of `mode` ("classical", "diffusion", "route-grid") from a global start.
absl::StatusOr<MclRun> RunFilter(const MapModel& map, const Traversal& query,
                                 const DescriptorMatrix& adapted, const std::string& mode,
                                 const MclExperimentOptions& options, uint64_t seed) {
  // Step f: Correct at 0, Update (odometry f, frame f) after; returns the estimate.
  std::function<absl::StatusOr<mcl::LocalizationEstimate>(int)> step;
  std::optional<mcl::MonteCarloLocalizer> mcl_filter;
  std::optional<mcl::RouteGridFilter> grid_filter;
  if (mode == "route-grid") {
    mcl::RouteGridOptions grid;
    grid.likelihood = mcl::Calibrated(grid.likelihood, map.calibration);
    grid.residual_ratio_near = map.calibration.residual_ratio_near;
    if (options.grid_heading_blind_views) grid.heading_aware_views = false;
    grid.motion_noise_fraction = options.grid_motion_noise_fraction;
    FLATVPR_ASSIGN_OR_RETURN(grid_filter, mcl::RouteGridFilter::Create(map.model, grid));
    step = [&](int f) -> absl::StatusOr<mcl::LocalizationEstimate> {
      const Eigen::VectorXf z = adapted.row(f).transpose();
      FLATVPR_ASSIGN_OR_RETURN(mcl::RouteGridUpdateStats stats,
                               f == 0 ? grid_filter->Correct(z)
                                      : grid_filter->Update(query.odometry[f], z));
      return stats.estimate;
    };
  } else {
    mcl::MclOptions mcl_options = options.paper ? mcl::MclOptions::Paper() : mcl::MclOptions();
    mcl_options.mode = mode == "classical" ? mcl::MclMode::kClassical : mcl::MclMode::kDiffusion;
    mcl_options.num_particles = options.num_particles;
    mcl_options.kld_adaptive = options.kld_adaptive;
    if (options.mcl_heading_aware_views) mcl_options.heading_aware_views = true;
    mcl_options.min_particles = options.min_particles;
    mcl_options.max_particles = options.max_particles;
    mcl_options.seed = seed;
    if (!options.paper) {
      mcl_options.likelihood = mcl::Calibrated(mcl_options.likelihood, map.calibration);
      mcl_options.residual_ratio_near = map.calibration.residual_ratio_near;
    }
    FLATVPR_ASSIGN_OR_RETURN(mcl_filter, mcl::MonteCarloLocalizer::Create(map.model, mcl_options));
    // Without a heading state the shared heading starts at the true one.
    mcl_filter->InitializeGlobal(query.poses.front().theta_rad);
    step = [&](int f) -> absl::StatusOr<mcl::LocalizationEstimate> {
      const Eigen::VectorXf z = adapted.row(f).transpose();
      FLATVPR_ASSIGN_OR_RETURN(mcl::MclUpdateStats stats,
                               f == 0 ? mcl_filter->Correct(z)
                                      : mcl_filter->Update(query.odometry[f], z));
      return stats.estimate;
    };
  }
  const int frames = static_cast<int>(query.poses.size());
  const int steps = options.max_steps > 0 ? std::min(frames, options.max_steps) : frames;
  MclRun run;
  run.query_session = query.name;
  run.error_m.reserve(steps);
  const auto start = std::chrono::steady_clock::now();
  for (int f = 0; f < steps; ++f) {
    FLATVPR_ASSIGN_OR_RETURN(const mcl::LocalizationEstimate estimate, step(f));
    const double error = std::hypot(estimate.pose.x_m - query.poses[f].x_m,
                                    estimate.pose.y_m - query.poses[f].y_m);
    run.error_m.push_back(error);
    run.converged.push_back(estimate.converged);
    const mcl::RouteProjection at_estimate =
        map.model->Project({estimate.pose.x_m, estimate.pose.y_m});
    const mcl::RouteProjection at_truth =
        map.model->Project({query.poses[f].x_m, query.poses[f].y_m});
    run.along_error_m.push_back(at_estimate.arc_length_m - at_truth.arc_length_m);
    run.truth_lateral_m.push_back(at_truth.distance_m);
    run.estimate_lateral_m.push_back(at_estimate.distance_m);
    const double tangent =
        map.model->map().polyline().PoseAtArcLength(at_truth.arc_length_m).theta_rad;
    run.truth_facing.push_back(
        std::cos(query.poses[f].theta_rad - tangent) >= 0.0 ? 1 : -1);
    run.heading_error_rad.push_back(
        map::NormalizeAngle(estimate.pose.theta_rad - query.poses[f].theta_rad));
    run.residual_ratio.push_back(estimate.mean_residual_ratio);
    run.mode_std_m.push_back(estimate.modes.empty() ? 0.0 : estimate.modes.front().position_std_m());
    run.mode_weight.push_back(estimate.modes.empty() ? 0.0 : estimate.modes.front().weight);
    run.state.push_back(estimate.state);
    if (f + 1 == steps) {
      run.final_state = absl::StrFormat(
          "%s: %d modes, top %.2f of the weight, std %.1f m; rho %.3f %s",
          mcl::LocalizationStateName(estimate.state), estimate.num_modes,
          estimate.modes.empty() ? 0.0 : estimate.modes.front().weight,
          estimate.modes.empty() ? 0.0 : estimate.modes.front().position_std_m(),
          estimate.mean_residual_ratio, estimate.observations_consistent ? "consistent" : "inconsistent");
    }
    if (estimate.converged) {
      ++run.converged_steps;
      if (error > options.radius_m) ++run.false_converged_steps;
    }
  }
  run.update_ms = 1e3 *
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() /
                  std::max(1, steps);
  run.final_error_m = run.error_m.back();
  run.final_converged = run.converged.back();
  run.converge_step = ConvergeStep(run.error_m, options.radius_m);
  for (size_t k = 0; k < run.error_m.size(); ++k) {
    if (run.error_m[k] <= options.radius_m) {
      run.first_hit_step = static_cast<int>(k);
      break;
    }
  }
  if (run.converge_step >= 0) {
    int within = 0;
    for (size_t k = run.converge_step; k < run.error_m.size(); ++k) within += run.error_m[k] <= 5.0;
    run.within_5m_after_converge =
        static_cast<double>(within) / static_cast<double>(run.error_m.size() - run.converge_step);
  }
  return run;
}

void Summarize(double radius_m, MclModeResult* m) {
  std::vector<double> steps, finals, hits, at100, at300;
  int successes = 0;
  for (const MclRun& r : m->runs) {
    if (r.converge_step >= 0) steps.push_back(r.converge_step);
    if (r.first_hit_step >= 0) hits.push_back(r.first_hit_step);
    if (r.error_m.size() > 100) at100.push_back(r.error_m[100]);
    if (r.error_m.size() > 300) at300.push_back(r.error_m[300]);
    finals.push_back(r.final_error_m);
    successes += r.final_error_m <= radius_m ? 1 : 0;
  }
  m->num_converged = static_cast<int>(steps.size());
  m->mean_converge_step = Mean(steps);
  m->median_converge_step = Median(steps);
  m->success_rate = m->runs.empty() ? 0.0 : static_cast<double>(successes) / m->runs.size();
  m->final_error_mean_m = Mean(finals);
  m->final_error_std_m = Std(finals);
  m->final_error_median_m = Median(finals);
  m->num_hit = static_cast<int>(hits.size());
  m->median_first_hit_step = Median(hits);
  m->median_error_step100_m = Median(at100);
  m->median_error_step300_m = Median(at300);
  std::vector<double> within;
  for (const MclRun& r : m->runs) {
    m->converged_steps += r.converged_steps;
    m->false_converged_steps += r.false_converged_steps;
    m->total_steps += static_cast<int>(r.error_m.size());
    if (r.converge_step >= 0) within.push_back(r.within_5m_after_converge);
  }
  m->within_5m_after_converge = Mean(within);
}

// One configuration: the map of `map_traversal` adapted by `adapter`, every
// query in both modes.
absl::StatusOr<MclConfiguration> RunConfiguration(
    MclConfiguration config, const Traversal& map_traversal, const Traversal& calibration_traversal,
    const std::vector<Traversal>& queries, const learn::Adapter& adapter,
    const MclExperimentOptions& options, const MclProgress& say) {
  const DescriptorMatrix map_adapted = adapter.Forward(map_traversal.descriptors);
  const std::vector<double> map_arc_length_m = map::ArcLengths(map_traversal.poses);
  FLATVPR_ASSIGN_OR_RETURN(const std::vector<int> anchors,
                           map::SelectUniformAnchors(map_arc_length_m, options.anchor_spacing_m));
  // The service's default map: fitted anchors, float16.
  FLATVPR_ASSIGN_OR_RETURN(
      map::SparseMap sparse_map,
      map::BuildAnchorMap(map_traversal.poses, map_adapted, map_arc_length_m, anchors,
                          options.polyline_tolerance_m, /*fitted=*/true, FloatStorage::kFloat16));
  config.map_session = map_traversal.name;
  config.map_anchors = sparse_map.num_anchors();
  config.map_length_m = map_arc_length_m.back();
  FLATVPR_ASSIGN_OR_RETURN(mcl::RouteObservationModel model,
                           mcl::RouteObservationModel::Create(std::move(sparse_map)));
  MapModel map;
  map.model = std::make_shared<const mcl::RouteObservationModel>(std::move(model));
  const DescriptorMatrix calibration_adapted =
      &calibration_traversal == &map_traversal ? map_adapted
                                               : adapter.Forward(calibration_traversal.descriptors);
  FLATVPR_ASSIGN_OR_RETURN(map.calibration,
                           mcl::CalibrateObservations(
                               *map.model, {{&calibration_traversal.poses, &calibration_adapted}}));
  config.calibration = absl::StrFormat(
      "σ_obs %.4f, k %.1f, σ_c %.2f m, ε_c %.3g, σ_θ %.3f rad, ε_θ %.3g, L_c %.0f m, e near %.4f, "
      "ρ near %.3f (%d frames of %s)",
      map.calibration.sigma_obs, map.calibration.dof, map.calibration.corridor_sigma_m,
      map.calibration.corridor_outlier_fraction, map.calibration.turn_sigma_rad,
      map.calibration.turn_outlier_fraction, map.calibration.correlation_length_m,
      map.calibration.residual_sq_near, map.calibration.residual_ratio_near,
      map.calibration.num_frames, calibration_traversal.name);
  say(absl::StrFormat("  %s calibration: %s", config.name, config.calibration));

  std::vector<DescriptorMatrix> adapted;
  for (const Traversal& q : queries) adapted.push_back(adapter.Forward(q.descriptors));
  for (const std::string& mode : options.modes) {
    MclModeResult result;
    result.mode = mode;
    for (size_t q = 0; q < queries.size(); ++q) {
      FLATVPR_ASSIGN_OR_RETURN(MclRun run, RunFilter(map, queries[q], adapted[q], mode,
                                                     options, options.seed + q));
      std::string checkpoints;
      for (const int k : {0, 10, 50, 100, 150, 200, 250, 300, 350, 400, 450, 500, 550, 1000}) {
        if (k < static_cast<int>(run.error_m.size()))
          absl::StrAppendFormat(&checkpoints, " e%d=%.0f", k, run.error_m[k]);
      }
      say(
          absl::StrFormat("  %-24s %-10s %-18s steps %5d  converged at %5d  final %7.1f m "
                          "(%s) false-converged %d  %.3f ms/update;%s",
                          config.name, result.mode, run.query_session, run.error_m.size(),
                          run.converge_step, run.final_error_m, run.final_state,
                          run.false_converged_steps, run.update_ms, checkpoints));
      result.runs.push_back(std::move(run));
    }
    Summarize(options.radius_m, &result);
    config.modes.push_back(std::move(result));
  }
  if (!options.out_dir.empty()) FLATVPR_RETURN_IF_ERROR(WritePlots(options.out_dir, &config));
  if (!options.out_dir.empty() && options.trace)
    FLATVPR_RETURN_IF_ERROR(WriteTrace(options.out_dir, config));
  return config;
}

// The adapters of a dataset: identity, then the trained one (when epochs > 0).
struct MapAdapters {
  std::vector<std::pair<std::string, learn::Adapter>> adapters;
};

absl::StatusOr<MapAdapters> AdaptersFor(const Traversal& map_traversal,
                                        const MclExperimentOptions& options,
                                        const MclProgress& say, std::vector<std::string>* notes) {
  MapAdapters out;
  out.adapters.emplace_back(
      "identity", learn::Adapter::Identity(static_cast<int>(map_traversal.descriptors.cols())));
  if (options.adapter_epochs > 0) {
    FLATVPR_ASSIGN_OR_RETURN(learn::Adapter trained,
                             TrainMapAdapter(map_traversal, options, say, notes));
    out.adapters.emplace_back("trained", std::move(trained));
  }
  return out;
}

absl::Status RunDataset(const std::string& dataset, const std::string& odometry,
                        const std::string& name_prefix, const Traversal& map_traversal,
                        std::vector<Traversal> queries,
                        const MapAdapters& adapters,
                        const MclExperimentOptions& options, const MclProgress& say,
                        MclExperimentResult* result) {
  // The held-out calibration traversal: the last query session, no longer queried.
  std::optional<Traversal> held_out;
  if (options.calibrate_held_out) {
    if (queries.size() < 2) {
      return absl::InvalidArgumentError(absl::StrCat(
          dataset, ": a held-out calibration traversal needs at least 2 query sessions (or "
                   "calibrate on the map session, the default)"));
    }
    held_out = std::move(queries.back());
    queries.pop_back();
  }
  const Traversal& calibration_traversal = held_out.has_value() ? *held_out : map_traversal;
  for (const auto& [adapter_name, adapter] : adapters.adapters) {
    MclConfiguration config;
    config.name = absl::StrCat(name_prefix, "_", adapter_name);
    config.dataset = dataset;
    config.adapter = adapter_name == "trained"
                         ? absl::StrCat("trained (", options.adapter_epochs, " epochs)")
                         : "identity";
    config.odometry = odometry;
    FLATVPR_ASSIGN_OR_RETURN(
        MclConfiguration done,
        RunConfiguration(std::move(config), map_traversal, calibration_traversal, queries, adapter,
                         options, say));
    result->configurations.push_back(std::move(done));
  }
  return absl::OkStatus();
}

absl::Status RunSynthetic(const MclExperimentOptions& options, const MclProgress& say,
                          MclExperimentResult* result) {
  sim::WorldOptions world_options;
  world_options.route_length_m = options.synthetic_length_m;
  say(absl::StrFormat("synthetic world: %d sessions, %.0f m", world_options.num_sessions,
                      world_options.route_length_m));
  FLATVPR_ASSIGN_OR_RETURN(sim::World world, sim::GenerateWorld(world_options));
  std::vector<Traversal> traversals;
  for (size_t k = 0; k < world.sessions.size(); ++k) {
    Session& s = world.sessions[k];
    traversals.push_back({world.season_labels[k], std::move(s.poses), std::move(s.descriptors),
                          std::move(s.odometry)});
  }
  const Traversal map_traversal = std::move(traversals.front());
  const std::vector<Traversal> queries(std::make_move_iterator(traversals.begin() + 1),
                                       std::make_move_iterator(traversals.end()));
  FLATVPR_ASSIGN_OR_RETURN(const MapAdapters adapters,
                           AdaptersFor(map_traversal, options, say, &result->notes));
  return RunDataset("synthetic (docs/WORLD.md, 5 km)", "Session::odometry (2 %, 0.5°/√m)",
                    "synthetic", map_traversal, queries, adapters, options, say, result);
}

absl::Status RunNclt(const MclExperimentOptions& options, const MclProgress& say,
                     MclExperimentResult* result) {
  std::vector<std::string> names;
  {
    std::error_code error;
    for (const auto& entry : std::filesystem::directory_iterator(options.nclt_dir, error)) {
      const std::string file = entry.path().filename().string();
      if (file.rfind("nclt_", 0) == 0 && file.size() > 9 + 4 &&
          file.substr(file.size() - 8) == "_1hz.csv") {
        names.push_back(file.substr(5, file.size() - 5 - 8));
      }
    }
    if (error) {
      return absl::NotFoundError(
          absl::StrCat("cannot list ", options.nclt_dir, ": ", error.message()));
    }
  }
  std::sort(names.begin(), names.end());
  if (std::find(names.begin(), names.end(), options.nclt_map_session) == names.end()) {
    return absl::NotFoundError(
        absl::StrCat("no NCLT session ", options.nclt_map_session, " in ", options.nclt_dir));
  }
  // The map session first, then the others by date.
  std::stable_partition(names.begin(), names.end(),
                        [&](const std::string& n) { return n == options.nclt_map_session; });
  std::vector<NcltSession> sessions;
  std::vector<sim::TrajectorySpec> specs;
  for (const std::string& name : names) {
    FLATVPR_ASSIGN_OR_RETURN(NcltSession s, ReadNcltSession(options.nclt_dir, name));
    specs.push_back({s.year, s.month, s.day, s.poses});
    sessions.push_back(std::move(s));
  }
  say(absl::StrFormat("NCLT: %d sessions, rendering descriptors along the ground truth",
                      sessions.size()));
  FLATVPR_ASSIGN_OR_RETURN(sim::RenderedTrajectories rendered,
                           sim::RenderAlongTrajectories(sim::WorldOptions{}, specs));
  for (size_t k = 0; k < sessions.size(); ++k) {
    result->notes.push_back(
        absl::StrFormat("NCLT %s rendered as %s (foliage %.2f, snow %.2f), %d frames",
                        sessions[k].name, rendered.info[k].season, rendered.info[k].foliage,
                        rendered.info[k].snow, sessions[k].poses.size()));
  }
  result->notes.push_back(absl::StrFormat("NCLT landmarks placed: %d along %.0f m of trajectories",
                                          rendered.landmarks.size(), rendered.route.length_m()));
  FLATVPR_ASSIGN_OR_RETURN(const WheelCalibration cal, CalibrateWheels(sessions.front()));
  result->notes.push_back(absl::StrFormat(
      "NCLT wheel odometry calibrated on %s: wheel base b = %.3f m, speed scale k = %.3f; "
      "per-step residuals: yaw %.3f rad rms (the yaw change itself: %.3f rad rms), distance "
      "%.3f m rms",
      sessions.front().name, cal.wheel_base_m, cal.speed_scale, cal.yaw_residual_rms_rad,
      cal.yaw_change_rms_rad, cal.distance_residual_rms_m));

  const Traversal map_traversal{
      sessions.front().name, sessions.front().poses, rendered.descriptors.front(), {}};
  FLATVPR_ASSIGN_OR_RETURN(const MapAdapters adapters,
                           AdaptersFor(map_traversal, options, say, &result->notes));
  for (const NcltOdometrySource source : options.nclt_odometry) {
    std::vector<Traversal> queries;
    for (size_t k = 1; k < sessions.size(); ++k) {
      Traversal q{sessions[k].name, sessions[k].poses, rendered.descriptors[k], {}};
      q.odometry = source == NcltOdometrySource::kWheels
                       ? WheelOdometry(sessions[k], cal)
                       : NoisyGroundTruthOdometry(sessions[k].poses, options.seed * 1000 + k);
      queries.push_back(std::move(q));
    }
    const bool wheels = source == NcltOdometrySource::kWheels;
    FLATVPR_RETURN_IF_ERROR(RunDataset(
        "NCLT 1 Hz (rendered descriptors)",
        wheels ? "wheel odometry (calibrated)" : "ground-truth increments + noise (2 %, 0.5°/√m)",
        wheels ? "nclt_wheels" : "nclt_gtnoise", map_traversal, queries, adapters, options, say,
        result));
  }
  return absl::OkStatus();
}

absl::Status RunWorldFolder(const MclExperimentOptions& options, const MclProgress& say,
                            MclExperimentResult* result) {
  FLATVPR_ASSIGN_OR_RETURN(std::vector<Session> sessions, io::ReadWorldFolder(options.data_dir));
  size_t map_index = 0;
  if (!options.data_map.empty()) {
    const auto it = std::find_if(sessions.begin(), sessions.end(),
                                 [&](const Session& s) { return s.name == options.data_map; });
    if (it == sessions.end()) {
      return absl::NotFoundError(
          absl::StrCat("no session ", options.data_map, " in ", options.data_dir));
    }
    map_index = static_cast<size_t>(it - sessions.begin());
  }
  if (sessions.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat(options.data_dir, " needs a map session and at least one query session"));
  }
  say(absl::StrFormat("world %s: %d sessions, map %s", options.data_dir, sessions.size(),
                      sessions[map_index].name));
  std::vector<Traversal> queries;
  bool noisy_odometry = false;
  for (size_t k = 0; k < sessions.size(); ++k) {
    if (k == map_index) continue;
    Session& s = sessions[k];
    std::vector<Pose2> odometry = std::move(s.odometry);
    if (odometry.empty()) {
      odometry = NoisyGroundTruthOdometry(s.poses, options.seed * 1000 + k);
      noisy_odometry = true;
    }
    queries.push_back({s.name, std::move(s.poses), std::move(s.descriptors), std::move(odometry)});
  }
  Session& m = sessions[map_index];
  const Traversal map_traversal{m.name, std::move(m.poses), std::move(m.descriptors), {}};
  FLATVPR_ASSIGN_OR_RETURN(const MapAdapters adapters,
                           AdaptersFor(map_traversal, options, say, &result->notes));
  return RunDataset(absl::StrCat("world folder ", options.data_dir),
                    noisy_odometry ? "odometry.csv, or ground-truth increments + noise where absent"
                                   : "the sessions' odometry.csv",
                    "data", map_traversal, queries, adapters, options, say, result);
}

}  // namespace

absl::Status MclExperimentOptions::Validate() const {
  auto fail = [](absl::string_view what) {
    return absl::InvalidArgumentError(absl::StrCat("MclExperimentOptions: ", what));
  };
  if (max_steps < 0) return fail("max_steps must be >= 0");
  if (!(radius_m > 0.0)) return fail("radius_m must be > 0");
  if (num_particles < 1) return fail("num_particles must be >= 1");
  if (adapter_epochs < 0) return fail("adapter_epochs must be >= 0");
  if (!(anchor_spacing_m > 0.0)) return fail("anchor_spacing_m must be > 0");
  if (!(polyline_tolerance_m >= 0.0)) return fail("polyline_tolerance_m must be >= 0");
  if (!(synthetic_length_m >= 50.0)) return fail("synthetic_length_m must be >= 50");
  if (!run_synthetic && !run_nclt && data_dir.empty()) return fail("nothing to run");
  if (modes.empty()) return fail("no mode to run");
  for (const std::string& mode : modes) {
    if (mode != "classical" && mode != "diffusion" && mode != "route-grid") {
      return fail(absl::StrCat("unknown mode ", mode, " (classical, diffusion, route-grid)"));
    }
  }
  return absl::OkStatus();
}

void PrintMclTables(const MclExperimentResult& result, double radius_m, std::ostream& out) {
  out << absl::StrFormat(
      "| configuration | mode | seasons | converged (≤ %.0f m, staying) | steps to converge "
      "mean / median | success rate (final ≤ %.0f m) | final error mean ± std (m) | final error "
      "median (m) | steps ≤ 5 m after converging | false \"converged\" steps | ms / update |\n",
      radius_m, radius_m);
  out << "|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const MclConfiguration& c : result.configurations) {
    for (const MclModeResult& m : c.modes) {
      std::vector<double> ms;
      for (const MclRun& r : m.runs) ms.push_back(r.update_ms);
      out << absl::StrFormat(
          "| %s | %s | %d | %d / %d | %s | %.0f %% | %.1f ± %.1f | %.1f | %.0f %% | %d of %d | "
          "%.3f |\n",
          c.name, m.mode, m.runs.size(), m.num_converged, m.runs.size(),
          m.num_converged > 0
              ? absl::StrFormat("%.0f / %.0f", m.mean_converge_step, m.median_converge_step)
              : std::string("—"),
          100.0 * m.success_rate, m.final_error_mean_m, m.final_error_std_m, m.final_error_median_m,
          100.0 * m.within_5m_after_converge, m.false_converged_steps, m.converged_steps,
          Mean(ms));
    }
  }
  out << absl::StrFormat(
      "\nReaching vs keeping the pose:\n\n| configuration | mode | runs ever within %.0f m | "
      "median first step within %.0f m | median error at step 100 (m) | median error at step "
      "300 (m) |\n|---|---|---|---|---|---|\n",
      radius_m, radius_m);
  for (const MclConfiguration& c : result.configurations) {
    for (const MclModeResult& m : c.modes) {
      out << absl::StrFormat(
          "| %s | %s | %d / %d | %s | %.1f | %.1f |\n", c.name, m.mode, m.num_hit, m.runs.size(),
          m.num_hit > 0 ? absl::StrFormat("%.0f", m.median_first_hit_step) : std::string("—"),
          m.median_error_step100_m, m.median_error_step300_m);
    }
  }
  out << "\nPer season (steps to converge, final error in m; — = not converged):\n\n";
  for (const MclConfiguration& c : result.configurations) {
    out << absl::StrFormat("%s (map %s, %d anchors over %.0f m; %s adapter; %s; calibration %s):\n\n",
                           c.name, c.map_session, c.map_anchors, c.map_length_m, c.adapter,
                           c.odometry, c.calibration);
    out << "| query season |";
    for (const MclModeResult& m : c.modes) out << " " << m.mode << " converge | " << m.mode << " final |";
    out << "\n|---|";
    for (size_t k = 0; k < c.modes.size(); ++k) out << "---|---|";
    out << "\n";
    const size_t n = c.modes.empty() ? 0 : c.modes[0].runs.size();
    for (size_t q = 0; q < n; ++q) {
      out << "| " << c.modes[0].runs[q].query_session << " |";
      for (const MclModeResult& m : c.modes) {
        const MclRun& r = m.runs[q];
        out << absl::StrFormat(" %s | %.1f |",
                               r.converge_step >= 0 ? absl::StrCat(r.converge_step) : "—",
                               r.final_error_m);
      }
      out << "\n";
    }
    out << "\n";
  }
}

absl::StatusOr<MclExperimentResult> RunMclExperiment(const MclExperimentOptions& options,
                                                     std::ostream& out,
                                                     const MclProgress& progress) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  const auto say = [&](const std::string& line) {
    if (progress) progress(line);
  };
  const auto start = std::chrono::steady_clock::now();
  if (!options.out_dir.empty()) {
    std::error_code error;
    std::filesystem::create_directories(options.out_dir, error);
    if (error) {
      return absl::InternalError(
          absl::StrCat("cannot create ", options.out_dir, ": ", error.message()));
    }
  }
  MclExperimentResult result;
  if (options.run_synthetic) FLATVPR_RETURN_IF_ERROR(RunSynthetic(options, say, &result));
  if (options.run_nclt) FLATVPR_RETURN_IF_ERROR(RunNclt(options, say, &result));
  if (!options.data_dir.empty()) FLATVPR_RETURN_IF_ERROR(RunWorldFolder(options, say, &result));
  result.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

  std::ostringstream text;
  text << absl::StrFormat(
      "Global localization: N = %d particles; %s; route-grid: RouteGridOptions defaults (1 m "
      "cells x 2 directions, junctions within 5 m, heading-aware views) with the map's "
      "calibration; maps: Δ = %.0f m fitted float16 "
      "anchors; at most %d steps per run; filter seed %d + query index; radius %.0f m; "
      "\"converged\" is the filter's own state (localized).\n\n",
      options.num_particles,
      options.paper ? "MCL: MclOptions::Paper() (2-D state, heading from the odometry starting "
                      "at the true initial heading, σ_obs = 0.20 Gaussian, uniform start over "
                      "the bounding box, no corridor, no injection)"
                    : "MCL: MclOptions defaults (3-D state, start along the route, Student-t "
                      "ν = 5 likelihood and corridor from the map's calibration, injection "
                      "0.001/0.1, regularised resampling over 20 m cells, diffusion M = 3, "
                      "η = 0.05, σ_diff = 0.01; localized: top mode ≥ 90 %, std ≤ 10 m, "
                      "consistent)",
      options.anchor_spacing_m, options.max_steps, static_cast<int>(options.seed),
      options.radius_m);
  PrintMclTables(result, options.radius_m, text);
  for (const std::string& note : result.notes) text << "- " << note << "\n";
  for (const MclConfiguration& c : result.configurations) {
    for (const std::string& plot : c.plots) text << "- plot: " << plot << "\n";
  }
  text << absl::StrFormat("- total wall time %.1f s\n", result.wall_s);
  out << text.str();
  if (!options.out_dir.empty()) {
    FLATVPR_RETURN_IF_ERROR(WriteText(options.out_dir + "/summary.md", text.str()));
  }
  return result;
}

void AddMclCommand(CLI::App* app, std::function<int()>* run) {
  auto options = std::make_shared<MclExperimentOptions>();
  auto odometry = std::make_shared<std::string>("both");
  auto skip_synthetic = std::make_shared<bool>(false);
  auto skip_nclt = std::make_shared<bool>(false);
  CLI::App* cmd = app->add_subcommand(
      "mcl",
      "MCL global localization, classical vs diffusion, on the synthetic world and on the "
      "NCLT 1 Hz routes: steps to converge, success rate, final error, SVG plots");
  cmd->add_option("--out-dir", options->out_dir, "directory of the SVG plots and summary.md")
      ->capture_default_str();
  cmd->add_option("--max-steps", options->max_steps, "frames per run (0 = whole session)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--particles", options->num_particles, "particles N")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_flag("--grid-heading-blind-views", options->grid_heading_blind_views,
                "the route grid sees every cell with its own pass's view, whatever its direction");
  cmd->add_option("--grid-motion-noise-fraction", options->grid_motion_noise_fraction,
                  "the route grid's motion noise per metre driven (f)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_flag("--mcl-heading-aware-views", options->mcl_heading_aware_views,
                "MCL sees a particle with the view of a segment that runs its way, or none");
  cmd->add_flag("--kld", options->kld_adaptive,
                 "KLD-adaptive particle count between --min-particles and --max-particles "
                 "(--particles at the global start)");
  cmd->add_option("--min-particles", options->min_particles, "KLD: fewest particles")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--max-particles", options->max_particles, "KLD: most particles")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--radius", options->radius_m, "convergence / success radius, metres")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--epochs", options->adapter_epochs,
                  "adapter training epochs on each map session (0 = identity adapter only)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--seed", options->seed, "filter seed base and adapter seed")
      ->capture_default_str();
  cmd->add_option("--threads", options->threads, "training threads (0 = all cores)")
      ->capture_default_str();
  cmd->add_option("--spacing", options->anchor_spacing_m, "anchor spacing, metres")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--length-m", options->synthetic_length_m, "synthetic route length, metres")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--nclt-dir", options->nclt_dir, "folder of nclt_<date>_1hz.csv")
      ->capture_default_str();
  cmd->add_option("--nclt-map", options->nclt_map_session, "NCLT session the map is built from")
      ->capture_default_str();
  cmd->add_option("--nclt-odometry", *odometry, "wheels | gt-noise | both")
      ->check(CLI::IsMember({"wheels", "gt-noise", "both"}))
      ->capture_default_str();
  cmd->add_flag("--paper", options->paper,
                "MCL in the paper's configuration (2-D state, σ_obs = 0.20, uniform start, no "
                "corridor, no injection) instead of the calibrated route-aware defaults");
  cmd->add_flag("--calibrate-held-out", options->calibrate_held_out,
                "calibrate the observations on a held-out traversal (the last query session, "
                "then not queried) instead of the map session's own frames");
  cmd->add_flag("--trace", options->trace,
                 "also write <configuration>_trace.csv (per step: error, along-route error, "
                 "the top mode's std, the state) to --out-dir");
  cmd->add_option("--modes", options->modes, "filters: classical, diffusion, route-grid")
      ->capture_default_str();
  cmd->add_option("--data", options->data_dir,
                  "also run on this world folder (README format); with --skip-synthetic "
                  "--skip-nclt only on it")
      ->check(CLI::ExistingDirectory);
  cmd->add_option("--map", options->data_map, "map session's name in --data (default: the first)");
  cmd->add_flag("--skip-synthetic", *skip_synthetic, "do not run the synthetic world");
  cmd->add_flag("--skip-nclt", *skip_nclt, "do not run NCLT");
  cmd->callback([=]() {
    *run = [=]() {
      MclExperimentOptions o = *options;
      o.run_synthetic = !*skip_synthetic;
      o.run_nclt = !*skip_nclt;
      o.nclt_odometry.clear();
      if (*odometry != "gt-noise") o.nclt_odometry.push_back(NcltOdometrySource::kWheels);
      if (*odometry != "wheels") o.nclt_odometry.push_back(NcltOdometrySource::kGroundTruthNoise);
      const absl::StatusOr<MclExperimentResult> result = RunMclExperiment(
          o, std::cout, [](const std::string& line) { std::cerr << line << "\n"; });
      if (!result.ok()) {
        std::cerr << "flatvpr-bench mcl: " << result.status().ToString() << "\n";
        return 1;
      }
      return 0;
    };
  });
}

}  // namespace flatvpr::tools
