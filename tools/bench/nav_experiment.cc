#include "tools/bench/nav_experiment.h"

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <map>
#include <memory>
#include <optional>
#include <utility>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "core/common/status_macros.h"
#include "core/io/binary_file.h"
#include "core/io/nclt.h"
#include "core/io/svg_plot.h"
#include "core/map/anchor_selection.h"
#include "core/map/anchors.h"
#include "core/map/route.h"
#include "core/nav/baselines.h"
#include "core/nav/flat_qp_policy.h"
#include "core/nav/landmark_layer.h"
#include "core/nav/observation.h"
#include "core/nav/route_env.h"
#include "core/policy/diffusion_policy.h"
#include "core/policy/dqn.h"
#include "core/query/place_search.h"
#include "core/sim/world.h"
#include "tools/bench/route_adapter.h"

namespace flatvpr::tools {
namespace {

struct NavSession {
  std::string name;
  std::vector<Pose2> poses;
  nav::SeasonConditions conditions;
  DescriptorMatrix descriptors;  // adapted (raw until RunDataset adapts them)
};

struct NavDataset {
  std::string name;
  std::vector<NavSession> sessions;  // [0] trains, the rest are evaluated
  std::vector<nav::Pole> poles;
};

absl::StatusOr<NavDataset> SyntheticDataset(const NavExperimentOptions& options) {
  sim::WorldOptions world_options;
  world_options.route_length_m = options.synthetic_length_m;
  FLATVPR_ASSIGN_OR_RETURN(sim::World world, sim::GenerateWorld(world_options));
  NavDataset dataset;
  dataset.name = "synthetic";
  for (size_t k = 0; k < world.sessions.size(); ++k) {
    dataset.sessions.push_back({world.season_labels[k], std::move(world.sessions[k].poses),
                                nav::ConditionsOf(world.info[k]),
                                std::move(world.sessions[k].descriptors)});
  }
  FLATVPR_ASSIGN_OR_RETURN(dataset.poles, nav::PlacePoles(world.route));
  return dataset;
}

absl::StatusOr<NavDataset> NcltDataset(const NavExperimentOptions& options) {
  std::vector<std::string> names;
  std::error_code error;
  for (const auto& entry : std::filesystem::directory_iterator(options.nclt_dir, error)) {
    const std::string file = entry.path().filename().string();
    if (file.rfind("nclt_", 0) == 0 && file.size() > 13 &&
        file.substr(file.size() - 8) == "_1hz.csv") {
      names.push_back(file.substr(5, file.size() - 13));
    }
  }
  if (error) {
    return absl::NotFoundError(
        absl::StrCat("cannot list ", options.nclt_dir, ": ", error.message()));
  }
  if (names.size() < 2) {
    return absl::NotFoundError(
        absl::StrCat("fewer than 2 nclt_<date>_1hz.csv files in ", options.nclt_dir));
  }
  std::sort(names.begin(), names.end());
  NavDataset dataset;
  dataset.name = "nclt";
  std::vector<sim::TrajectorySpec> specs;
  for (const std::string& name : names) {
    const std::vector<std::string> date = absl::StrSplit(name, '-');
    sim::TrajectorySpec spec;
    if (date.size() != 3 || !absl::SimpleAtoi(date[0], &spec.year) ||
        !absl::SimpleAtoi(date[1], &spec.month) || !absl::SimpleAtoi(date[2], &spec.day)) {
      return absl::InvalidArgumentError(
          absl::StrCat("NCLT file name 'nclt_", name, "_1hz.csv' does not hold a date"));
    }
    FLATVPR_ASSIGN_OR_RETURN(
        io::NcltTrack track,
        io::ReadNclt1HzCsv(absl::StrCat(options.nclt_dir, "/nclt_", name, "_1hz.csv")));
    spec.poses = track.poses;
    specs.push_back(std::move(spec));
    dataset.sessions.push_back({name, std::move(track.poses), {}, {}});
  }
  FLATVPR_ASSIGN_OR_RETURN(sim::RenderedTrajectories rendered,
                           sim::RenderAlongTrajectories(sim::WorldOptions{}, specs));
  for (size_t k = 0; k < dataset.sessions.size(); ++k) {
    dataset.sessions[k].conditions = nav::ConditionsOf(rendered.info[k]);
    dataset.sessions[k].descriptors = std::move(rendered.descriptors[k]);
    dataset.sessions[k].name = absl::StrCat(dataset.sessions[k].name, " ", rendered.info[k].season);
  }
  FLATVPR_ASSIGN_OR_RETURN(dataset.poles, nav::PlacePoles(rendered.route));
  return dataset;
}

// Mean length (frames) of the confident runs and the number of poles seen in more than one.
void RunStatistics(const nav::SessionDetections& d, double threshold, double* mean_run_frames,
                   int* runs) {
  std::vector<int> last(d.num_poles, -2);
  int frames = 0;
  *runs = 0;
  for (int f = 0; f < d.num_frames(); ++f) {
    for (int k = d.begin[f]; k < d.begin[f + 1]; ++k) {
      if (d.detections[k].confidence < threshold) continue;
      const int pole = d.detections[k].pole;
      if (last[pole] != f - 1) ++*runs;
      last[pole] = f;
      ++frames;
    }
  }
  *mean_run_frames = *runs > 0 ? static_cast<double>(frames) / *runs : 0.0;
}

// FlatQP's map: the training session's 100 m fitted float16 anchor map (the
// service's default build) of its adapted descriptors, searched densely at 1 m
// by cosine.
absl::StatusOr<query::PlaceSearcher> MapSearcher(const NavSession& map_session) {
  const std::vector<double> arc_length_m = map::ArcLengths(map_session.poses);
  FLATVPR_ASSIGN_OR_RETURN(const std::vector<int> anchors,
                           map::SelectUniformAnchors(arc_length_m, 100.0));
  FLATVPR_ASSIGN_OR_RETURN(
      map::SparseMap sparse_map,
      map::BuildAnchorMap(map_session.poses, map_session.descriptors, arc_length_m, anchors,
                          /*polyline_tolerance_m=*/0.25, /*fitted=*/true, FloatStorage::kFloat16));
  query::PlaceSearchOptions search;
  search.mode = query::SearchMode::kDense;
  search.metric = map::Metric::kCosine;
  return query::PlaceSearcher::Create(std::move(sparse_map), search);
}

absl::Status RunDataset(NavDataset dataset, const NavExperimentOptions& options,
                        const NavProgress& say, NavExperimentResult* result) {
  // The FlatVPR adapter, trained on the training session, adapts every
  // session's descriptors (epochs 0: the identity).
  if (options.adapter_epochs > 0) {
    RouteAdapterOptions adapter_options;
    adapter_options.epochs = options.adapter_epochs;
    adapter_options.seed = options.seed;
    learn::TrainingSummary summary;
    FLATVPR_ASSIGN_OR_RETURN(
        const learn::Adapter adapter,
        TrainRouteAdapter(dataset.sessions.front().poses, dataset.sessions.front().descriptors,
                          adapter_options, &summary));
    for (NavSession& session : dataset.sessions) {
      session.descriptors = adapter.Forward(session.descriptors);
    }
    result->notes.push_back(absl::StrFormat("%s: adapter trained on %s, %d epochs, %.1f s",
                                            dataset.name, dataset.sessions.front().name,
                                            summary.epochs_run, summary.wall_s));
    say(result->notes.back());
  }
  result->notes.push_back(absl::StrFormat("%s: %d poles; training session %s (not evaluated)",
                                          dataset.name, dataset.poles.size(),
                                          dataset.sessions.front().name));
  const NavSession& map_session = dataset.sessions.front();
  FLATVPR_ASSIGN_OR_RETURN(const query::PlaceSearcher searcher, MapSearcher(map_session));
  FLATVPR_ASSIGN_OR_RETURN(
      const nav::SessionDetections map_detections,
      nav::DetectPoles(map_session.poses, dataset.poles, map_session.conditions));
  for (const double threshold : options.thresholds) {
    nav::RouteEnvOptions env_options;
    env_options.threshold = threshold;
    int detectable = 0, runs_total = 0, oracle_missed = 0, multi_run = 0;
    nav::ObservationOptions observation;
    observation.pca_dim = options.pca_dim;
    FLATVPR_ASSIGN_OR_RETURN(const nav::ObservationEncoder encoder,
                             nav::ObservationEncoder::Fit(map_session.descriptors, observation));
    FLATVPR_ASSIGN_OR_RETURN(const DescriptorMatrix training_encoded,
                             encoder.Encode(map_session.descriptors));
    // FlatDQN and FlatDM, trained on the training session at this threshold.
    nav::SessionDetections training_detections = map_detections;
    FLATVPR_ASSIGN_OR_RETURN(nav::RouteEnvironment training_env,
                             nav::RouteEnvironment::Create(
                                 map_session.poses, std::move(training_detections), env_options));
    std::optional<policy::DqnPolicy> dqn;
    if (options.dqn_episodes > 0) {
      policy::DqnOptions dqn_options;
      dqn_options.episodes = options.dqn_episodes;
      dqn_options.seed = options.seed;
      policy::DqnTrainingSummary summary;
      FLATVPR_ASSIGN_OR_RETURN(
          dqn,
          policy::DqnPolicy::Train(training_env, encoder, training_encoded, dqn_options, &summary));
      result->notes.push_back(absl::StrFormat(
          "%s τ %.1f FlatDQN: trained on %s, %d episodes, %d steps, %d gradient steps in %.1f s; "
          "last 10 %% of episodes: loss %.4f, return %.1f",
          dataset.name, threshold, map_session.name, summary.episodes, summary.environment_steps,
          summary.gradient_steps, summary.wall_s, summary.mean_loss_last_episodes,
          summary.mean_return_last_episodes));
      say(result->notes.back());
    }
    std::optional<policy::FlatDmPolicy> dm;
    if (options.dm_episodes > 0) {
      policy::FlatDmOptions dm_options;
      dm_options.episodes = options.dm_episodes;
      dm_options.diffusion.seed = options.seed;
      policy::DiffusionTrainingSummary summary;
      FLATVPR_ASSIGN_OR_RETURN(
          dm, policy::FlatDmPolicy::Train(training_env, encoder, training_encoded, dm_options,
                                          &summary));
      result->notes.push_back(absl::StrFormat(
          "%s τ %.1f FlatDM: trained on %d oracle decisions of %s (%d episodes), %d gradient "
          "steps in %.1f s; loss of the last 10 %% %.4f",
          dataset.name, threshold, summary.examples, map_session.name, options.dm_episodes,
          summary.gradient_steps, summary.wall_s, summary.mean_loss_last_steps));
      say(result->notes.back());
    }
    FLATVPR_ASSIGN_OR_RETURN(const std::vector<nav::LandmarkView> views,
                             nav::MapLandmarkViews(map_session.poses, map_detections,
                                                   nav::LandmarkLayerOptions().min_confidence));
    std::vector<nav::FlatQpDecision> decisions;
    double run_frames = 0.0;
    for (size_t k = 1; k < dataset.sessions.size(); ++k) {
      const NavSession& session = dataset.sessions[k];
      FLATVPR_ASSIGN_OR_RETURN(nav::SessionDetections detections,
                               nav::DetectPoles(session.poses, dataset.poles, session.conditions));
      double mean_run = 0.0;
      int runs = 0;
      RunStatistics(detections, threshold, &mean_run, &runs);
      run_frames += mean_run * runs;
      runs_total += runs;
      FLATVPR_ASSIGN_OR_RETURN(
          nav::RouteEnvironment env,
          nav::RouteEnvironment::Create(session.poses, std::move(detections), env_options));
      detectable += env.DetectablePoles(0);
      const auto row_of = [&](const std::string& method, const nav::EpisodeResult& episode,
                              double seconds) {
        NavEpisodeRow row;
        row.dataset = dataset.name;
        row.threshold = threshold;
        row.method = method;
        row.session = session.name;
        row.detected = episode.detected;
        row.detectable = episode.detectable;
        row.steps = episode.steps;
        row.distance_m = episode.distance_m;
        row.episode_return = episode.episode_return;
        row.decision_us = episode.steps > 0 ? 1e6 * seconds / episode.steps : 0.0;
        result->rows.push_back(row);
        return row;
      };
      const auto seconds_since = [](std::chrono::steady_clock::time_point start) {
        return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
      };
      // One method's episode from the first frame, timed, as a row.
      const auto run = [&](const std::string& method,
                           const nav::Policy& policy) -> absl::StatusOr<NavEpisodeRow> {
        const auto start = std::chrono::steady_clock::now();
        FLATVPR_ASSIGN_OR_RETURN(const nav::EpisodeResult episode, nav::RunEpisode(env, 0, policy));
        return row_of(method, episode, seconds_since(start));
      };
      for (const double stride_m : {1.0, 5.0}) {
        FLATVPR_RETURN_IF_ERROR(run(absl::StrFormat("stride %.0f m", stride_m),
                                    nav::FixedStridePolicy(env_options, stride_m))
                                    .status());
      }
      const auto oracle_start = std::chrono::steady_clock::now();
      FLATVPR_ASSIGN_OR_RETURN(const nav::OracleResult oracle, nav::RunOracle(env, 0));
      oracle_missed += oracle.missed_runs;
      multi_run += oracle.multi_run_poles;
      row_of("oracle", oracle.episode, seconds_since(oracle_start));
      NavEpisodeRow flat_qp_row;
      for (const bool with_truth : {false, true}) {
        nav::FlatQpPolicyOptions flat_qp_options;
        flat_qp_options.localize_with_truth = with_truth;
        nav::FlatQpPolicy flat_qp(&searcher, views, &session.descriptors, &session.poses,
                                  flat_qp_options);
        FLATVPR_ASSIGN_OR_RETURN(
            const NavEpisodeRow row,
            run(with_truth ? "FlatQP, true position (diagnostic)" : "FlatQP",
                [&](const nav::RouteEnvironment& e) { return flat_qp.Act(e); }));
        if (!with_truth) {
          flat_qp_row = row;
          decisions.insert(decisions.end(), flat_qp.decisions().begin(), flat_qp.decisions().end());
        }
      }
      FLATVPR_ASSIGN_OR_RETURN(const DescriptorMatrix encoded, encoder.Encode(session.descriptors));
      if (dm.has_value()) {
        FLATVPR_RETURN_IF_ERROR(run("FlatDM", nav::WithLandings([&](const std::vector<int>& l) {
                                      return dm->Act(encoded, l);
                                    }))
                                    .status());
      }
      if (dqn.has_value()) {
        FLATVPR_RETURN_IF_ERROR(run("FlatDQN", nav::WithLandings([&](const std::vector<int>& l) {
                                      return dqn->Act(encoded, l);
                                    }))
                                    .status());
      }
      say(absl::StrFormat("  %s %s τ %.1f: %d detectable poles, oracle %d steps, FlatQP %d / %d",
                          dataset.name, session.name, threshold, oracle.episode.detectable,
                          oracle.episode.steps, flat_qp_row.detected, flat_qp_row.steps));
    }
    FLATVPR_ASSIGN_OR_RETURN(
        const query::RetrievalMetrics localization,
        nav::DecisionMetrics(decisions, nav::FlatQpPolicyOptions().num_places));
    std::vector<double> plan_us, errors;
    int optimal = 0;
    for (const nav::FlatQpDecision& d : decisions) {
      errors.push_back(d.localization_error_m);
      if (d.plan_us > 0.0) {
        plan_us.push_back(d.plan_us);
        optimal += d.plan_status == nav::SocpStatus::kOptimal;
      }
    }
    const auto median = [](std::vector<double> v) {
      if (v.empty()) return 0.0;
      std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
      return v[v.size() / 2];
    };
    result->notes.push_back(absl::StrFormat(
        "%s τ %.1f FlatQP: localization over %d decisions R@1 %.3f, R@5 %.3f, MRR %.3f (τ 25 m), "
        "median error %.1f m; %d plans, %d optimal, median solve %.0f µs",
        dataset.name, threshold, localization.num_queries, localization.recall_at_1,
        localization.recall_at_5, localization.mrr, median(errors), plan_us.size(), optimal,
        median(plan_us)));
    result->notes.push_back(absl::StrFormat(
        "%s τ %.1f: %d detectable poles over %d sessions; confident runs %.1f frames long on "
        "average (%d runs); %d poles seen in more than one run; %d runs no path lands in",
        dataset.name, threshold, detectable, dataset.sessions.size() - 1,
        runs_total > 0 ? run_frames / runs_total : 0.0, runs_total, multi_run, oracle_missed));
  }
  return absl::OkStatus();
}

absl::Status WriteText(const std::string& path, const std::string& text) {
  return io::WriteFileBytesAtomic(path, text);
}

const char* MethodColour(const std::string& method) {
  if (method == "oracle") return "#2ca02c";
  if (method == "stride 1 m") return "#1f77b4";
  if (method == "FlatQP") return "#d62728";
  if (method == "FlatDQN") return "#8c564b";
  if (method == "FlatDM") return "#e377c2";
  if (method == "FlatQP, true position (diagnostic)") return "#9467bd";
  return "#ff7f0e";
}

// Per dataset and threshold: recall and steps per evaluated session.
absl::Status WritePlots(const std::string& dir, NavExperimentResult* result) {
  std::map<std::pair<std::string, double>, std::map<std::string, std::vector<NavEpisodeRow>>>
      groups;
  for (const NavEpisodeRow& row : result->rows) {
    groups[{row.dataset, row.threshold}][row.method].push_back(row);
  }
  for (const auto& [key, methods] : groups) {
    const auto& [dataset, threshold] = key;
    int sessions = 0;
    int max_steps = 1;
    for (const auto& [method, rows] : methods) {
      sessions = std::max<int>(sessions, rows.size());
      for (const NavEpisodeRow& row : rows) max_steps = std::max(max_steps, row.steps);
    }
    const std::string title = absl::StrFormat("%s, threshold %.1f", dataset, threshold);
    io::SvgPlot recall(
        absl::StrCat("Recall per session: ", title),
        io::PlotAxis{0.0, std::max(1.0, sessions - 1.0), false, "evaluated session (by date)"},
        io::PlotAxis{0.0, 1.0, false, "recall (detected / detectable)"});
    io::SvgPlot steps(
        absl::StrCat("Steps per session: ", title),
        io::PlotAxis{0.0, std::max(1.0, sessions - 1.0), false, "evaluated session (by date)"},
        io::PlotAxis{1.0, 10.0 * max_steps, true, "steps (log)"});
    for (const auto& [method, rows] : methods) {
      io::PlotSeries r{MethodColour(method), 2.0, 1.0, {}, method};
      io::PlotSeries s{MethodColour(method), 2.0, 1.0, {}, method};
      for (size_t k = 0; k < rows.size(); ++k) {
        const double detectable = std::max(1, rows[k].detectable);
        r.points.emplace_back(k, rows[k].detected / detectable);
        s.points.emplace_back(k, std::max(1, rows[k].steps));
      }
      recall.Add(std::move(r));
      steps.Add(std::move(s));
    }
    const std::string stem =
        absl::StrFormat("%s/%s_t%02d", dir, dataset, static_cast<int>(std::lround(threshold * 10)));
    FLATVPR_RETURN_IF_ERROR(WriteText(stem + "_recall.svg", recall.Render()));
    FLATVPR_RETURN_IF_ERROR(WriteText(stem + "_steps.svg", steps.Render()));
    result->plots.push_back(stem + "_recall.svg");
    result->plots.push_back(stem + "_steps.svg");
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<NavExperimentResult> RunNavExperiment(const NavExperimentOptions& options,
                                                     const NavProgress& progress) {
  const NavProgress say = progress ? progress : [](const std::string&) {};
  for (const double threshold : options.thresholds) {
    if (!(threshold > 0.0 && threshold <= 1.0)) {
      return absl::InvalidArgumentError(
          absl::StrCat("nav: a threshold must be in (0, 1], got ", threshold));
    }
  }
  NavExperimentResult result;
  if (!options.skip_synthetic) {
    say("synthetic world: generating");
    FLATVPR_ASSIGN_OR_RETURN(NavDataset dataset, SyntheticDataset(options));
    FLATVPR_RETURN_IF_ERROR(RunDataset(std::move(dataset), options, say, &result));
  }
  if (!options.skip_nclt) {
    say("NCLT: reading and placing poles");
    FLATVPR_ASSIGN_OR_RETURN(NavDataset dataset, NcltDataset(options));
    FLATVPR_RETURN_IF_ERROR(RunDataset(std::move(dataset), options, say, &result));
  }
  if (!options.out_dir.empty()) {
    std::error_code error;
    std::filesystem::create_directories(options.out_dir, error);
    if (error) {
      return absl::InternalError(absl::StrCat("cannot create ", options.out_dir));
    }
    FLATVPR_RETURN_IF_ERROR(WritePlots(options.out_dir, &result));
    FLATVPR_RETURN_IF_ERROR(WriteText(options.out_dir + "/summary.md", NavSummary(result)));
  }
  return result;
}

std::string NavSummary(const NavExperimentResult& result) {
  std::string text;
  absl::StrAppend(
      &text,
      "| dataset | threshold | method | recall | detected / detectable | steps | "
      "distance (km) | return | µs / decision |\n|---|---|---|---|---|---|---|---|---|\n");
  struct Sum {
    int detected = 0, detectable = 0, steps = 0, episodes = 0;
    double distance_m = 0.0, episode_return = 0.0, decision_us = 0.0;
  };
  std::vector<std::pair<std::tuple<std::string, double, std::string>, Sum>> sums;
  for (const NavEpisodeRow& row : result.rows) {
    const auto key = std::make_tuple(row.dataset, row.threshold, row.method);
    auto it = std::find_if(sums.begin(), sums.end(), [&](const auto& s) { return s.first == key; });
    if (it == sums.end()) it = sums.insert(sums.end(), {key, Sum{}});
    Sum& s = it->second;
    s.detected += row.detected;
    s.detectable += row.detectable;
    s.steps += row.steps;
    s.distance_m += row.distance_m;
    s.episode_return += row.episode_return;
    s.decision_us += row.decision_us;
    ++s.episodes;
  }
  for (const auto& [key, s] : sums) {
    const auto& [dataset, threshold, method] = key;
    absl::StrAppendFormat(
        &text, "| %s | %.1f | %s | %.1f %% | %d / %d | %d | %.1f | %.0f | %.2f |\n", dataset,
        threshold, method, s.detectable > 0 ? 100.0 * s.detected / s.detectable : 100.0, s.detected,
        s.detectable, s.steps, s.distance_m / 1000.0, s.episode_return,
        s.episodes > 0 ? s.decision_us / s.episodes : 0.0);
  }
  absl::StrAppend(&text,
                  "\nPer session:\n\n| dataset | threshold | session | method | detected / "
                  "detectable | steps |\n|---|---|---|---|---|---|\n");
  for (const NavEpisodeRow& row : result.rows) {
    absl::StrAppendFormat(&text, "| %s | %.1f | %s | %s | %d / %d | %d |\n", row.dataset,
                          row.threshold, row.session, row.method, row.detected, row.detectable,
                          row.steps);
  }
  absl::StrAppend(&text, "\n");
  for (const std::string& note : result.notes) absl::StrAppend(&text, "- ", note, "\n");
  for (const std::string& plot : result.plots) absl::StrAppend(&text, "- plot: ", plot, "\n");
  return text;
}

void AddNavCommand(CLI::App* app, std::function<int()>* run) {
  auto options = std::make_shared<NavExperimentOptions>();
  CLI::App* cmd = app->add_subcommand(
      "nav",
      "active navigation along a route (the paper's Supplementary D): pole recall, steps and "
      "distance per detection threshold, on the synthetic world and the NCLT 1 Hz routes");
  cmd->add_option("--out-dir", options->out_dir, "directory of summary.md and the SVG plots")
      ->capture_default_str();
  cmd->add_option("--thresholds", options->thresholds, "detection thresholds")
      ->delimiter(',')
      ->capture_default_str();
  cmd->add_option("--length-m", options->synthetic_length_m, "synthetic route length, metres")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cmd->add_option("--nclt-dir", options->nclt_dir, "folder of nclt_<date>_1hz.csv")
      ->capture_default_str();
  cmd->add_option("--dqn-episodes", options->dqn_episodes,
                  "FlatDQN training episodes per threshold (0: no FlatDQN)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--dm-episodes", options->dm_episodes,
                  "FlatDM's logged oracle episodes per threshold (0: no FlatDM)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--epochs", options->adapter_epochs,
                  "adapter training epochs on the training session (0: the identity adapter)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--pca-dim", options->pca_dim,
                  "the policies' PCA of the descriptors, fitted on the training session (0: none)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  cmd->add_option("--seed", options->seed, "training seed")->capture_default_str();
  cmd->add_flag("--skip-synthetic", options->skip_synthetic, "do not run the synthetic world");
  cmd->add_flag("--skip-nclt", options->skip_nclt, "do not run NCLT");
  cmd->callback([options, run]() {
    *run = [options]() {
      const auto start = std::chrono::steady_clock::now();
      absl::StatusOr<NavExperimentResult> result =
          RunNavExperiment(*options, [](const std::string& line) { std::cerr << line << "\n"; });
      if (!result.ok()) {
        std::cerr << "flatvpr-bench nav: " << result.status() << "\n";
        return 1;
      }
      std::cout << NavSummary(*result);
      std::cout << absl::StrFormat(
          "- total wall time %.1f s\n",
          std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
      return 0;
    };
  });
}

}  // namespace flatvpr::tools
