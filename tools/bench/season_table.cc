#include "tools/bench/season_table.h"

#include <chrono>
#include <cstdio>
#include <map>
#include <ostream>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/float16.h"
#include "core/common/status_macros.h"
#include "core/map/anchor_selection.h"
#include "core/map/anchors.h"
#include "core/map/route.h"
#include "core/map/sparse_map.h"
#include "core/query/exact_index.h"
#include "core/query/place_search.h"

namespace flatvpr::tools {
namespace {

using query::RetrievalMetrics;

// What every method needs of one session, computed once.
struct PreparedSession {
  const Session* session = nullptr;
  std::vector<double> arc_length_m;
  std::vector<Eigen::Vector2d> positions;
  std::vector<int> anchors;
  DescriptorMatrix adapted;
};

absl::StatusOr<PreparedSession> Prepare(const Session& session, const learn::Adapter& adapter,
                                        const SeasonTableOptions& options) {
  PreparedSession prepared;
  prepared.session = &session;
  prepared.arc_length_m = map::ArcLengths(session.poses);
  prepared.positions.reserve(session.poses.size());
  for (const Pose2& pose : session.poses) prepared.positions.emplace_back(pose.x_m, pose.y_m);
  prepared.adapted = adapter.Forward(session.descriptors);
  if (options.select_anchors) {
    FLATVPR_ASSIGN_OR_RETURN(prepared.anchors,
                             options.select_anchors(prepared.adapted, prepared.arc_length_m));
  } else {
    FLATVPR_ASSIGN_OR_RETURN(prepared.anchors, map::SelectUniformAnchors(
                                                   prepared.arc_length_m, options.anchor_spacing_m));
  }
  return prepared;
}

// The sparse map of `descriptors` at the session's anchors: the anchor
// frames' own values, or the least-squares fit over every frame.
absl::StatusOr<map::SparseMap> MapOf(const PreparedSession& db, const DescriptorMatrix& descriptors,
                                     const SeasonTableOptions& options, bool float16) {
  return map::BuildAnchorMap(db.session->poses, descriptors, db.arc_length_m, db.anchors,
                             options.polyline_tolerance_m, options.fitted_anchors,
                             float16 ? FloatStorage::kFloat16 : FloatStorage::kFloat32);
}

absl::StatusOr<RetrievalMetrics> EvaluateDense(const query::ExactIndex& index,
                                               const std::vector<Eigen::Vector2d>& db_positions,
                                               const DescriptorMatrix& queries,
                                               const std::vector<Eigen::Vector2d>& truth,
                                               const query::EvaluationOptions& options) {
  FLATVPR_ASSIGN_OR_RETURN(auto neighbors, index.SearchBatch(queries, options.k_max));
  std::vector<std::vector<Eigen::Vector2d>> ranked(neighbors.size());
  for (size_t i = 0; i < neighbors.size(); ++i) {
    for (const query::Neighbor& n : neighbors[i]) ranked[i].push_back(db_positions[n.id]);
  }
  return query::EvaluateRankings(ranked, truth, options);
}

std::string Fmt(double value, int precision = 3) {
  return absl::StrFormat("%.*f", precision, value);
}
std::string Pct(double fraction) { return absl::StrFormat("%.1f", 100.0 * fraction); }

nlohmann::json MetricsToJson(const RetrievalMetrics& m) {
  return {{"num_queries", m.num_queries}, {"mrr", m.mrr},       {"recall_at_1", m.recall_at_1},
          {"recall_at_5", m.recall_at_5}, {"recall_at_10", m.recall_at_10},
          {"recall_at_20", m.recall_at_20}};
}

}  // namespace

RetrievalMetrics MeanOf(const std::vector<PairRow>& rows, RetrievalMetrics PairRow::*method) {
  RetrievalMetrics mean;
  if (rows.empty()) return mean;
  for (const PairRow& row : rows) {
    const RetrievalMetrics& m = row.*method;
    mean.num_queries += m.num_queries;
    mean.mrr += m.mrr;
    mean.recall_at_1 += m.recall_at_1;
    mean.recall_at_5 += m.recall_at_5;
    mean.recall_at_10 += m.recall_at_10;
    mean.recall_at_20 += m.recall_at_20;
  }
  const double n = static_cast<double>(rows.size());
  mean.mrr /= n;
  mean.recall_at_1 /= n;
  mean.recall_at_5 /= n;
  mean.recall_at_10 /= n;
  mean.recall_at_20 /= n;
  return mean;
}

double MeanSequenceMrr(const std::vector<PairRow>& rows,
                       std::map<int, RetrievalMetrics> PairRow::*method, int length) {
  double sum = 0.0;
  int n = 0;
  for (const PairRow& row : rows) {
    const auto it = (row.*method).find(length);
    if (it == (row.*method).end()) continue;
    sum += it->second.mrr;
    ++n;
  }
  return n > 0 ? sum / n : 0.0;
}

absl::Status TrainTableAdapter(const Session& training, const SeasonTableOptions& options,
                               const std::function<void(const std::string&)>& say,
                               SeasonTable* table) {
  learn::AdapterConfig adapter_config = options.adapter;
  adapter_config.descriptor_dim = training.descriptor_dim();
  FLATVPR_RETURN_IF_ERROR(adapter_config.Validate());
  learn::Adapter adapter = learn::Adapter::Initialize(adapter_config, options.adapter_seed);
  learn::TrainingSession train_set;
  train_set.descriptors = training.descriptors;
  train_set.arc_length_m = map::ArcLengths(training.poses);
  train_set.poses = training.poses;
  FLATVPR_ASSIGN_OR_RETURN(train_set.anchor_indices,
                           map::SelectUniformAnchors(train_set.arc_length_m,
                                                     options.anchor_spacing_m));
  say(absl::StrFormat("training the adapter on %s: %d frames, %d anchors, %d epochs",
                      training.name, training.num_frames(), train_set.anchor_indices.size(),
                      options.trainer.epochs));
  const int report_every = std::max(1, options.trainer.epochs / 10);
  auto on_epoch = [&](const learn::EpochStats& s) {
    if (s.epoch % report_every == 0 || s.epoch == s.epochs) {
      say(absl::StrFormat("  epoch %4d/%d  L=%.5f  flat=%.5f var=%.5f keep=%.5f tri=%.5f  %.1fs",
                          s.epoch, s.epochs, s.losses.total, s.losses.flat, s.losses.var,
                          s.losses.keep, s.losses.tri, s.elapsed_s));
    }
  };
  FLATVPR_ASSIGN_OR_RETURN(table->training,
                           learn::TrainAdapter({train_set}, options.trainer, &adapter, on_epoch));
  table->adapter_bytes = adapter.params().NumScalars() * static_cast<int64_t>(sizeof(float));
  table->adapter = std::move(adapter);
  return absl::OkStatus();
}

absl::StatusOr<SeasonTable> RunSeasonTable(const Session& training,
                                           const std::vector<Session>& seasons,
                                           const SeasonTableOptions& options,
                                           const ProgressLine& progress) {
  auto say = [&](const std::string& line) {
    if (progress) progress(line);
  };
  if (seasons.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("need at least 2 evaluation seasons, got ", seasons.size()));
  }
  FLATVPR_RETURN_IF_ERROR(options.evaluation.Validate());
  SeasonTable table;
  table.options = options;
  table.training_session = training.name;

  // M-step: one adapter, trained on the training session only.
  if (options.pretrained.has_value()) {
    table.adapter = *options.pretrained;
    table.adapter_bytes =
        table.adapter.is_identity()
            ? 0
            : table.adapter.params().NumScalars() * static_cast<int64_t>(sizeof(float));
  } else {
    FLATVPR_RETURN_IF_ERROR(TrainTableAdapter(training, options, say, &table));
  }
  const learn::Adapter& adapter = table.adapter;


  // E-side: every season's anchors, adapted descriptors and positions.
  const auto eval_start = std::chrono::steady_clock::now();
  std::vector<PreparedSession> prepared;
  for (const Session& season : seasons) {
    if (season.descriptor_dim() != adapter.descriptor_dim()) {
      return absl::InvalidArgumentError(
          absl::StrCat("session ", season.name, " has descriptor dimension ",
                       season.descriptor_dim(), ", the adapter ", adapter.descriptor_dim()));
    }
    FLATVPR_ASSIGN_OR_RETURN(PreparedSession p,
                             Prepare(season, adapter, options));
    table.seasons.push_back(season.name);
    prepared.push_back(std::move(p));
  }

  query::PlaceSearchOptions dense_options;
  dense_options.mode = query::SearchMode::kDense;
  dense_options.metric = options.metric;
  query::PlaceSearchOptions segment_options = dense_options;
  segment_options.mode = query::SearchMode::kSegment;
  query::PlaceSearchOptions anchor_options = dense_options;
  anchor_options.mode = query::SearchMode::kAnchors;
  const bool cosine = options.metric == map::Metric::kCosine;
  auto compared = [cosine](const DescriptorMatrix& m) {
    return cosine ? map::NormalizedRows(m) : m;
  };
  std::vector<SequenceQueries> sequences;
  if (options.sequence_methods) {
    FLATVPR_RETURN_IF_ERROR(options.sequences.Validate());
    for (const PreparedSession& p : prepared) {
      sequences.push_back(ChooseSequences(*p.session, options.sequences));
    }
  }

  for (size_t d = 0; d < prepared.size(); ++d) {
    const PreparedSession& db = prepared[d];
    const Session& db_session = *db.session;
    FLATVPR_ASSIGN_OR_RETURN(map::SparseMap raw_map,
                             MapOf(db, db_session.descriptors, options, /*float16=*/false));
    FLATVPR_ASSIGN_OR_RETURN(map::SparseMap adapted_map,
                             MapOf(db, db.adapted, options, options.float16_anchors));
    table.storage.push_back(
        {db_session.name, db_session.num_frames(), adapted_map.num_anchors(),
         adapted_map.StorageBytes(),
         map::SparseMap::DenseStorageBytes(db_session.num_frames(), db_session.descriptor_dim())});

    FLATVPR_ASSIGN_OR_RETURN(auto baseline,
                             query::PlaceSearcher::Create(raw_map, dense_options, db.arc_length_m));
    FLATVPR_ASSIGN_OR_RETURN(
        auto flatvpr, query::PlaceSearcher::Create(adapted_map, dense_options, db.arc_length_m));
    std::optional<query::PlaceSearcher> nearest, segment;
    std::optional<query::ExactIndex> dense_raw;
    const DescriptorMatrix dense_entries = compared(db_session.descriptors);
    // Sequences run on the entries dense mode searches: the map
    // reconstructed at the DB frames, as compared.
    const DescriptorMatrix flatvpr_entries =
        options.sequence_methods ? compared(adapted_map.ReconstructAt(db.arc_length_m))
                                 : DescriptorMatrix();
    if (options.reference_methods) {
      FLATVPR_ASSIGN_OR_RETURN(nearest, query::PlaceSearcher::Create(raw_map, anchor_options));
      FLATVPR_ASSIGN_OR_RETURN(segment, query::PlaceSearcher::Create(adapted_map, segment_options));
      FLATVPR_ASSIGN_OR_RETURN(dense_raw, query::ExactIndex::BuildView(dense_entries));
    }

    for (size_t q = 0; q < prepared.size(); ++q) {
      if (q == d) continue;
      const PreparedSession& qs = prepared[q];
      const DescriptorMatrix& raw_queries = qs.session->descriptors;
      PairRow row;
      row.db_session = db_session.name;
      row.query_session = qs.session->name;
      const auto& eval = options.evaluation;
      FLATVPR_ASSIGN_OR_RETURN(row.baseline,
                               query::EvaluateSearcher(baseline, raw_queries, qs.positions, eval));
      FLATVPR_ASSIGN_OR_RETURN(row.flatvpr,
                               query::EvaluateSearcher(flatvpr, qs.adapted, qs.positions, eval));
      if (options.reference_methods) {
        FLATVPR_ASSIGN_OR_RETURN(row.flatvpr_segment, query::EvaluateSearcher(
                                                          *segment, qs.adapted, qs.positions, eval));
        FLATVPR_ASSIGN_OR_RETURN(row.nearest_anchor, query::EvaluateSearcher(
                                                         *nearest, raw_queries, qs.positions, eval));
        FLATVPR_ASSIGN_OR_RETURN(
            row.dense_raw,
            EvaluateDense(*dense_raw, db.positions, compared(raw_queries), qs.positions, eval));
      }
      if (options.sequence_methods) {
        FLATVPR_ASSIGN_OR_RETURN(
            row.flatvpr_sequence,
            EvaluateSequences(flatvpr_entries, db.arc_length_m, db.positions, compared(qs.adapted),
                              qs.positions, sequences[q], options.sequences, eval));
        FLATVPR_ASSIGN_OR_RETURN(
            row.dense_raw_sequence,
            EvaluateSequences(dense_entries, db.arc_length_m, db.positions, compared(raw_queries),
                              qs.positions, sequences[q], options.sequences, eval));
      }
      table.pairs.push_back(std::move(row));
    }
    const auto& last = table.pairs.end() - static_cast<long>(prepared.size() - 1);
    std::vector<PairRow> db_rows(last, table.pairs.end());
    say(absl::StrFormat("  DB %-12s  baseline MRR %.3f  FlatVPR MRR %.3f  (%zu/%zu)",
                        db_session.name, MeanOf(db_rows, &PairRow::baseline).mrr,
                        MeanOf(db_rows, &PairRow::flatvpr).mrr, d + 1, prepared.size()));
  }
  table.evaluation_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - eval_start).count();
  return table;
}

void PrintSeasonTable(const SeasonTable& table, std::ostream& out) {
  const auto& eval = table.options.evaluation;
  out << absl::StrFormat(
      "\nTable I (synthetic reproduction): adapter trained on %s; %zu seasons, %zu ordered pairs;"
      " anchors %s%.0f m%s%s; tau = %.0f m; metric %s\n\n",
      table.training_session, table.seasons.size(), table.pairs.size(),
      table.options.select_anchors ? "chosen by the caller at the budget of every " : "every ",
      table.options.anchor_spacing_m, table.options.fitted_anchors ? ", fitted values" : ", sampled values",
      table.options.float16_anchors ? ", float16" : "", eval.tau_m,
      map::MetricName(table.options.metric));
  out << absl::StrFormat("%-14s | %-27s | %-27s | %-7s | %s\n", "", "Baseline (raw, interp.)",
                         "FlatVPR (adapted, interp.)", "", "");
  out << absl::StrFormat("%-14s | %6s %6s %6s %6s | %6s %6s %6s %6s | %7s | %s\n", "DB season",
                         "MRR", "R@1", "R@5", "R@10", "MRR", "R@1", "R@5", "R@10", "dMRR", "wins");
  out << std::string(100, '-') << "\n";
  auto print_row = [&](const std::string& name, const std::vector<PairRow>& rows) {
    const RetrievalMetrics b = MeanOf(rows, &PairRow::baseline);
    const RetrievalMetrics f = MeanOf(rows, &PairRow::flatvpr);
    int wins = 0;
    for (const PairRow& r : rows) wins += r.flatvpr.mrr > r.baseline.mrr ? 1 : 0;
    out << absl::StrFormat("%-14s | %6s %6s %6s %6s | %6s %6s %6s %6s | %+7.3f | %d/%zu\n", name,
                           Fmt(b.mrr), Pct(b.recall_at_1), Pct(b.recall_at_5),
                           Pct(b.recall_at_10), Fmt(f.mrr), Pct(f.recall_at_1),
                           Pct(f.recall_at_5), Pct(f.recall_at_10), f.mrr - b.mrr, wins,
                           rows.size());
  };
  std::map<std::string, std::vector<PairRow>> by_db;
  for (const PairRow& row : table.pairs) by_db[row.db_session].push_back(row);
  for (const std::string& season : table.seasons) print_row(season, by_db[season]);
  out << std::string(100, '-') << "\n";
  print_row("Average", table.pairs);

  if (!table.options.reference_methods) {
    out << "\n(reference methods not run)\n";
  } else {
    out << "\nReference methods (overall means over all pairs; R@k in %):\n";
  }
  auto print_ref = [&](const char* name, RetrievalMetrics PairRow::*method) {
    const RetrievalMetrics m = MeanOf(table.pairs, method);
    out << absl::StrFormat("  %-36s MRR %s  R@1 %5s  R@5 %5s  R@10 %5s  R@20 %5s\n", name,
                           Fmt(m.mrr), Pct(m.recall_at_1), Pct(m.recall_at_5),
                           Pct(m.recall_at_10), Pct(m.recall_at_20));
  };
  if (table.options.reference_methods) {
    print_ref("nearest anchor only (raw)", &PairRow::nearest_anchor);
    print_ref("baseline: raw anchors interpolated", &PairRow::baseline);
    print_ref("FlatVPR dense pseudo-descriptors", &PairRow::flatvpr);
    print_ref("FlatVPR segment mode", &PairRow::flatvpr_segment);
    print_ref("dense raw map (every DB frame)", &PairRow::dense_raw);
  }
  if (table.options.sequence_methods) {
    const SequenceProtocol& p = table.options.sequences;
    out << absl::StrFormat(
        "\nSequences (QueryPlaceSequence matching; MRR, mean over pairs; a sequence ends every"
        " %d-th query frame, its frames %.0f m apart by odometry):\n  %-36s",
        p.end_stride, p.spacing_m, "");
    for (const int l : p.lengths) out << absl::StrFormat(" %6s", absl::StrCat("L=", l));
    out << "\n";
    auto print_seq = [&](const char* name,
                         std::map<int, RetrievalMetrics> PairRow::*method) {
      out << absl::StrFormat("  %-36s", name);
      for (const int l : p.lengths) {
        out << absl::StrFormat(" %6s", Fmt(MeanSequenceMrr(table.pairs, method, l)));
      }
      out << "\n";
    };
    print_seq("FlatVPR dense pseudo-descriptors", &PairRow::flatvpr_sequence);
    print_seq("dense raw map (every DB frame)", &PairRow::dense_raw_sequence);
  }

  int64_t sparse = 0, dense = 0;
  int anchors = 0, frames = 0;
  for (const MapStorage& s : table.storage) {
    sparse += s.sparse_bytes;
    dense += s.dense_bytes;
    anchors += s.num_anchors;
    frames += s.num_frames;
  }
  int wins = 0;
  for (const PairRow& r : table.pairs) wins += r.flatvpr.mrr > r.baseline.mrr ? 1 : 0;
  out << absl::StrFormat("\nWin rate (FlatVPR MRR > baseline MRR): %d/%zu pairs = %.1f%%\n", wins,
                         table.pairs.size(),
                         table.pairs.empty() ? 0.0 : 100.0 * wins / table.pairs.size());
  out << absl::StrFormat("Storage: %d anchors for %d frames; sparse maps %lld B vs dense %lld B"
                         " = %.2f%% (adapter %lld B, shared by all %zu maps, not included)\n",
                         anchors, frames, static_cast<long long>(sparse),
                         static_cast<long long>(dense), dense > 0 ? 100.0 * sparse / dense : 0.0,
                         static_cast<long long>(table.adapter_bytes), table.storage.size());
  out << absl::StrFormat(
      "Training: %d epochs in %.1f s (%.1f GFLOP/s); evaluation of %zu pairs: %.1f s\n",
      table.training.epochs_run, table.training.wall_s, table.training.gflops_per_s,
      table.pairs.size(), table.evaluation_s);

  out << "\ndMRR matrix (FlatVPR - baseline), rows = DB season, columns = query season:\n";
  out << absl::StrFormat("%-12s", "");
  for (size_t j = 0; j < table.seasons.size(); ++j) out << absl::StrFormat(" %6zu", j);
  out << "\n";
  std::map<std::pair<std::string, std::string>, double> delta;
  for (const PairRow& r : table.pairs) {
    delta[{r.db_session, r.query_session}] = r.flatvpr.mrr - r.baseline.mrr;
  }
  for (size_t i = 0; i < table.seasons.size(); ++i) {
    out << absl::StrFormat("%2zu %-9s", i, table.seasons[i].substr(0, 9));
    for (size_t j = 0; j < table.seasons.size(); ++j) {
      if (i == j) {
        out << absl::StrFormat(" %6s", "-");
      } else {
        out << absl::StrFormat(" %+6.3f", delta[{table.seasons[i], table.seasons[j]}]);
      }
    }
    out << "\n";
  }
}

nlohmann::json SeasonTableToJson(const SeasonTable& table) {
  nlohmann::json j;
  j["training_session"] = table.training_session;
  j["seasons"] = table.seasons;
  j["anchor_spacing_m"] = table.options.anchor_spacing_m;
  j["tau_m"] = table.options.evaluation.tau_m;
  j["metric"] = map::MetricName(table.options.metric);
  j["anchor_values"] = table.options.fitted_anchors ? "fitted" : "sampled";
  j["k_max"] = table.options.evaluation.k_max;
  j["epochs"] = table.options.trainer.epochs;
  j["training_wall_s"] = table.training.wall_s;
  j["training_gflops_per_s"] = table.training.gflops_per_s;
  j["evaluation_s"] = table.evaluation_s;
  j["adapter_bytes"] = table.adapter_bytes;
  int wins = 0;
  for (const PairRow& r : table.pairs) wins += r.flatvpr.mrr > r.baseline.mrr ? 1 : 0;
  j["win_rate"] = table.pairs.empty() ? 0.0 : static_cast<double>(wins) / table.pairs.size();
  nlohmann::json overall;
  overall["baseline"] = MetricsToJson(MeanOf(table.pairs, &PairRow::baseline));
  overall["flatvpr"] = MetricsToJson(MeanOf(table.pairs, &PairRow::flatvpr));
  overall["flatvpr_segment"] = MetricsToJson(MeanOf(table.pairs, &PairRow::flatvpr_segment));
  overall["nearest_anchor"] = MetricsToJson(MeanOf(table.pairs, &PairRow::nearest_anchor));
  overall["dense_raw"] = MetricsToJson(MeanOf(table.pairs, &PairRow::dense_raw));
  if (table.options.sequence_methods) {
    nlohmann::json sequences;
    for (const int l : table.options.sequences.lengths) {
      const std::string key = absl::StrCat("L", l);
      sequences["flatvpr"][key] = MeanSequenceMrr(table.pairs, &PairRow::flatvpr_sequence, l);
      sequences["dense_raw"][key] = MeanSequenceMrr(table.pairs, &PairRow::dense_raw_sequence, l);
    }
    sequences["spacing_m"] = table.options.sequences.spacing_m;
    sequences["end_stride"] = table.options.sequences.end_stride;
    overall["sequence_mrr"] = sequences;
  }
  j["overall"] = overall;
  nlohmann::json pairs = nlohmann::json::array();
  for (const PairRow& r : table.pairs) {
    pairs.push_back({{"db", r.db_session},
                     {"query", r.query_session},
                     {"baseline", MetricsToJson(r.baseline)},
                     {"flatvpr", MetricsToJson(r.flatvpr)},
                     {"flatvpr_segment", MetricsToJson(r.flatvpr_segment)},
                     {"nearest_anchor", MetricsToJson(r.nearest_anchor)},
                     {"dense_raw", MetricsToJson(r.dense_raw)}});
  }
  j["pairs"] = pairs;
  nlohmann::json storage = nlohmann::json::array();
  for (const MapStorage& s : table.storage) {
    storage.push_back({{"session", s.session},
                       {"frames", s.num_frames},
                       {"anchors", s.num_anchors},
                       {"sparse_bytes", s.sparse_bytes},
                       {"dense_bytes", s.dense_bytes}});
  }
  j["storage"] = storage;
  return j;
}

}  // namespace flatvpr::tools
