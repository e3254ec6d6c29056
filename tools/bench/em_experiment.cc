#include "tools/bench/em_experiment.h"

#include <algorithm>
#include <cmath>
#include <ostream>
#include <string>

#include "absl/strings/str_format.h"
#include "core/common/float16.h"
#include "core/common/status_macros.h"
#include "core/map/route.h"

namespace flatvpr::tools {
namespace {

using query::RetrievalMetrics;

struct Overall {
  RetrievalMetrics baseline;
  RetrievalMetrics flatvpr;
  double win_rate = 0.0;
  int anchors = 0;
  int64_t sparse_bytes = 0;
  int64_t dense_bytes = 0;
};

Overall Summarize(const SeasonTable& table) {
  Overall o;
  o.baseline = MeanOf(table.pairs, &PairRow::baseline);
  o.flatvpr = MeanOf(table.pairs, &PairRow::flatvpr);
  int wins = 0;
  for (const PairRow& r : table.pairs) wins += r.flatvpr.mrr > r.baseline.mrr ? 1 : 0;
  o.win_rate = table.pairs.empty() ? 0.0 : static_cast<double>(wins) / table.pairs.size();
  for (const MapStorage& s : table.storage) {
    o.anchors += s.num_anchors;
    o.sparse_bytes += s.sparse_bytes;
    o.dense_bytes += s.dense_bytes;
  }
  return o;
}

nlohmann::json ToJson(const Overall& o) {
  return {{"baseline_mrr", o.baseline.mrr},
          {"baseline_recall_at_1", o.baseline.recall_at_1},
          {"flatvpr_mrr", o.flatvpr.mrr},
          {"flatvpr_recall_at_1", o.flatvpr.recall_at_1},
          {"delta_mrr", o.flatvpr.mrr - o.baseline.mrr},
          {"win_rate", o.win_rate},
          {"anchors", o.anchors},
          {"sparse_bytes", o.sparse_bytes},
          {"dense_bytes", o.dense_bytes}};
}

void PrintOverallRow(std::ostream& out, const std::string& name, const Overall& o) {
  out << absl::StrFormat("  %-44s | %.3f %5.1f | %.3f %5.1f | %+.3f | %5.1f%% | %5d\n", name,
                         o.baseline.mrr, 100 * o.baseline.recall_at_1, o.flatvpr.mrr,
                         100 * o.flatvpr.recall_at_1, o.flatvpr.mrr - o.baseline.mrr,
                         100 * o.win_rate, o.anchors);
}

learn::Adapter Float16Adapter(learn::Adapter adapter) {
  adapter.mutable_params().ForEach([](const char*, float* data, int64_t size) {
    for (int64_t i = 0; i < size; ++i) data[i] = RoundTripFloat16(data[i]);
  });
  return adapter;
}

}  // namespace

absl::StatusOr<nlohmann::json> RunEmExperiment(const Session& training,
                                               const std::vector<Session>& seasons,
                                               const EmExperimentOptions& options,
                                               std::ostream& out, const ProgressLine& progress) {
  const auto say = [&progress](const std::string& line) {
    if (progress) progress(line);
  };
  nlohmann::json result;
  const SeasonTableOptions& base = options.table;

  // 1. Uniform Table I.
  say("[1/7] uniform anchors: training and Table I");
  FLATVPR_ASSIGN_OR_RETURN(SeasonTable uniform, RunSeasonTable(training, seasons, base, progress));
  PrintSeasonTable(uniform, out);
  result["uniform_table"] = SeasonTableToJson(uniform);
  const Overall uniform_overall = Summarize(uniform);

  // 2. The EM loop on the training session.
  say("[2/7] EM on the training session");
  learn::AdapterConfig config = base.adapter;
  config.descriptor_dim = training.descriptor_dim();
  em::EmOptions em_options = options.em;
  em_options.anchor_spacing_m = base.anchor_spacing_m;
  em_options.initial_training = base.trainer;
  em_options.validation = base.evaluation;
  em_options.polyline_tolerance_m = base.polyline_tolerance_m;
  em::EmCallbacks callbacks;
  const int report_every = std::max(1, base.trainer.epochs / 5);
  callbacks.on_epoch = [&](int iteration, const learn::EpochStats& s) {
    if (s.epoch % report_every == 0 || s.epoch == s.epochs) {
      say(absl::StrFormat("  iteration %d epoch %d/%d flat=%.5f %.1fs", iteration, s.epoch,
                          s.epochs, s.losses.flat, s.elapsed_s));
    }
  };
  FLATVPR_ASSIGN_OR_RETURN(
      em::EmResult em_result,
      em::RunEm({training}, em_options, learn::Adapter::Initialize(config, base.adapter_seed),
                callbacks));
  out << absl::StrFormat(
      "\nEM iterations on %s (validation: every %dth frame held out, %d frames; "
      "budget %d anchors; keep ratio %.2f; E-step weights linearity %.2f curvature %.2f)\n",
      training.name, em_options.validation_stride, em_result.summary.num_validation_frames,
      em_result.summary.iterations.front().num_anchors, em_options.e_step.keep_ratio,
      em_options.e_step.linearity_weight, em_options.e_step.curvature_weight);
  out << absl::StrFormat("  %-9s | %9s | %11s | %7s | %8s | %6s | %7s | %8s | %6s\n", "iteration",
                         "L_flat", "mean R", "Jaccard", "val MRR", "val R1", "anchors", "bytes",
                         "wall s");
  nlohmann::json iterations = nlohmann::json::array();
  for (const em::EmIteration& row : em_result.summary.iterations) {
    const std::string name =
        row.iteration == em::kIdentityIteration ? "identity" : std::to_string(row.iteration);
    out << absl::StrFormat("  %-9s | %9s | %11.5f | %7.3f | %8.4f | %5.1f%% | %7d | %8lld | %6.1f\n",
                           name,
                           std::isnan(row.flat_loss) ? "-" : absl::StrFormat("%.5f", row.flat_loss),
                           row.mean_residual, row.jaccard, row.validation_mrr,
                           100 * row.validation_recall_at_1, row.num_anchors,
                           static_cast<long long>(row.storage_bytes), row.wall_s);
    iterations.push_back({{"iteration", row.iteration},
                          {"flat_loss", std::isnan(row.flat_loss) ? nlohmann::json(nullptr)
                                                                  : nlohmann::json(row.flat_loss)},
                          {"mean_residual", row.mean_residual},
                          {"jaccard", row.jaccard},
                          {"validation_mrr", row.validation_mrr},
                          {"validation_recall_at_1", row.validation_recall_at_1},
                          {"anchors", row.num_anchors},
                          {"storage_bytes", row.storage_bytes},
                          {"wall_s", row.wall_s}});
  }
  out << absl::StrFormat("  best: %s%s\n",
                         em_result.summary.best_iteration == em::kIdentityIteration
                             ? "identity"
                             : "iteration " + std::to_string(em_result.summary.best_iteration),
                         em_result.summary.fell_back_to_identity
                             ? " (fell back: no trained adapter validated better than raw features)"
                             : "");
  result["em_iterations"] = iterations;
  result["em_best_iteration"] = em_result.summary.best_iteration;
  result["em_fell_back_to_identity"] = em_result.summary.fell_back_to_identity;

  // 3-5. Table I variants at the same budget, without the reference methods.
  const auto variant = [&](const std::string& name, const learn::Adapter& adapter, bool em_anchors,
                           bool fitted, bool float16) -> absl::StatusOr<Overall> {
    say("  Table I variant: " + name);
    SeasonTableOptions o = base;
    o.pretrained = adapter;
    o.reference_methods = false;
    o.fitted_anchors = fitted;
    o.float16_anchors = float16;
    if (em_anchors) {
      o.select_anchors = [&em_options](const DescriptorMatrix& adapted,
                                       const std::vector<double>& arc_length_m) {
        return em::SelectAnchorsForMap(adapted, arc_length_m, em_options);
      };
    }
    FLATVPR_ASSIGN_OR_RETURN(SeasonTable t, RunSeasonTable(training, seasons, o, {}));
    if (em_anchors || fitted) {  // the Table I layout of the variants that change anchors
      out << "\n=== " << name << " ===";
      PrintSeasonTable(t, out);
    }
    return Summarize(t);
  };
  say("[3-5/7] Table I variants");
  struct Row {
    std::string name;
    Overall overall;
  };
  std::vector<Row> rows = {{"uniform anchors, uniform adapter (Table I)", uniform_overall}};
  const learn::Adapter& em_adapter = em_result.adapter;
  const struct {
    const char* name;
    const learn::Adapter* adapter;
    bool em_anchors, fitted, float16;
  } variants[] = {
      {"E-step anchors, EM adapter", &em_adapter, true, false, false},
      {"uniform anchors, EM adapter", &em_adapter, false, false, false},
      {"uniform anchors fitted, uniform adapter", &uniform.adapter, false, true, false},
      {"E-step anchors fitted, EM adapter", &em_adapter, true, true, false},
      {"uniform, float16 anchors", &uniform.adapter, false, false, true},
  };
  for (const auto& v : variants) {
    FLATVPR_ASSIGN_OR_RETURN(Overall o, variant(v.name, *v.adapter, v.em_anchors, v.fitted,
                                                v.float16));
    rows.push_back({v.name, o});
  }
  const learn::Adapter half_adapter = Float16Adapter(uniform.adapter);
  FLATVPR_ASSIGN_OR_RETURN(Overall half,
                           variant("uniform, float16 adapter + anchors", half_adapter, false,
                                   false, true));
  rows.push_back({"uniform, float16 adapter + float16 anchors", half});
  out << absl::StrFormat("\nOverall means over %zu ordered pairs (same anchor budget per season)\n",
                         uniform.pairs.size());
  out << absl::StrFormat("  %-44s | %-11s | %-11s | %-6s | %-6s | %s\n", "variant",
                         "baseline", "FlatVPR", "dMRR", "wins", "anchors");
  out << absl::StrFormat("  %-44s | %-11s | %-11s |\n", "", "MRR   R@1", "MRR   R@1");
  nlohmann::json variants_json = nlohmann::json::array();
  for (const Row& row : rows) {
    PrintOverallRow(out, row.name, row.overall);
    nlohmann::json j = ToJson(row.overall);
    j["variant"] = row.name;
    variants_json.push_back(j);
  }
  result["variants"] = variants_json;

  // 6. Accuracy-storage curve.
  say("[6/7] accuracy-storage curve");
  out << "\nAccuracy-storage curve (adapter trained and maps built at each interval)\n";
  out << absl::StrFormat("  %10s | %13s | %12s | %7s | %9s | %s\n", "interval m", "baseline MRR",
                         "FlatVPR MRR", "dMRR", "anchors", "storage / dense");
  nlohmann::json curve = nlohmann::json::array();
  for (double spacing_m : options.curve_spacings_m) {
    Overall o;
    if (spacing_m == base.anchor_spacing_m) {
      o = uniform_overall;
    } else {
      say(absl::StrFormat("  interval %.0f m", spacing_m));
      SeasonTableOptions t = base;
      t.anchor_spacing_m = spacing_m;
      t.reference_methods = false;
      FLATVPR_ASSIGN_OR_RETURN(SeasonTable table, RunSeasonTable(training, seasons, t, {}));
      o = Summarize(table);
    }
    const double ratio = o.dense_bytes > 0 ? static_cast<double>(o.sparse_bytes) / o.dense_bytes : 0;
    out << absl::StrFormat("  %10.0f | %13.3f | %12.3f | %+7.3f | %9d | %6.2f%%\n", spacing_m,
                           o.baseline.mrr, o.flatvpr.mrr, o.flatvpr.mrr - o.baseline.mrr,
                           o.anchors, 100 * ratio);
    nlohmann::json j = ToJson(o);
    j["spacing_m"] = spacing_m;
    j["storage_ratio"] = ratio;
    curve.push_back(j);
  }
  result["curve"] = curve;

  // 7. Bytes per km.
  double length_m = options.route_length_m;
  if (length_m <= 0.0) {
    double total = 0.0;
    for (const Session& s : seasons) total += map::ArcLengths(s.poses).back();
    length_m = total / static_cast<double>(seasons.size());
  }
  const double km = length_m / 1000.0;
  const double maps = static_cast<double>(uniform.storage.size());
  const double map_bytes = uniform_overall.sparse_bytes / maps;
  const double dense_map_bytes = uniform_overall.dense_bytes / maps;
  const double adapter_bytes = static_cast<double>(uniform.adapter_bytes);
  const double per_km = map_bytes / km;
  out << absl::StrFormat(
      "\nMap size at %.0f m (mean of %zu maps, route %.2f km): %.0f B = %.2f%% of the dense map "
      "(%.0f B)\n  per km: %.1f kB without the adapter; with the %.0f kB fp32 adapter amortized "
      "over 5 km of routes %.1f kB/km, over 100 km %.1f kB/km; dense %.1f kB/km\n",
      base.anchor_spacing_m, uniform.storage.size(), km, map_bytes,
      100 * map_bytes / dense_map_bytes, dense_map_bytes, per_km / 1000, adapter_bytes / 1000,
      (per_km + adapter_bytes / 5.0) / 1000, (per_km + adapter_bytes / 100.0) / 1000,
      dense_map_bytes / km / 1000);
  result["bytes"] = {{"map_bytes_mean", map_bytes},
                     {"dense_bytes_mean", dense_map_bytes},
                     {"ratio", map_bytes / dense_map_bytes},
                     {"route_km", km},
                     {"per_km_without_adapter", per_km},
                     {"adapter_bytes_fp32", adapter_bytes},
                     {"per_km_adapter_over_5km", per_km + adapter_bytes / 5.0},
                     {"per_km_adapter_over_100km", per_km + adapter_bytes / 100.0}};
  return result;
}

}  // namespace flatvpr::tools
