// The offline reproduction of the paper's Table I (DESIGN.md §5): train one
// adapter on ONE training session, build the sparse map of every DB season
// from its uniform anchors, and evaluate every ordered (DB, query) pair of
// the evaluation seasons with:
//
//   baseline        the same anchors, raw features interpolated (identity adapter)
//   flatvpr         the same anchors, adapted features interpolated (dense mode)
//   flatvpr_segment the adapted map searched in segment mode (beyond the paper)
//   nearest_anchor  raw anchors only, no interpolation
//   dense_raw       every DB frame's raw descriptor (the reference a sparse map gives up)
//
// The training session is never an evaluation season unless the caller puts
// it among them.
#ifndef FLATVPR_TOOLS_BENCH_SEASON_TABLE_H_
#define FLATVPR_TOOLS_BENCH_SEASON_TABLE_H_

#include <cstdint>
#include <functional>
#include <iosfwd>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/learn/trainer.h"
#include "core/map/metric.h"
#include "core/query/evaluation.h"
#include "tools/bench/sequence_protocol.h"

namespace flatvpr::tools {

// Chooses a DB season's anchors from its adapted descriptors and arc lengths.
using AnchorSelectorFn = std::function<absl::StatusOr<std::vector<int>>(
    const DescriptorMatrix& adapted, const std::vector<double>& arc_length_m)>;

struct SeasonTableOptions {
  double anchor_spacing_m = 100.0;  // Δ, uniform anchors
  double polyline_tolerance_m = 0.25;
  learn::AdapterConfig adapter;
  learn::TrainerOptions trainer;
  uint64_t adapter_seed = 1;
  query::EvaluationOptions evaluation;  // τ, k_max
  // An adapter trained elsewhere (e.g. by the EM loop): no training here.
  std::optional<learn::Adapter> pretrained;
  // The DB seasons' anchors; empty: uniform every anchor_spacing_m. The
  // baseline uses the same anchors as FlatVPR.
  AnchorSelectorFn select_anchors;
  // Anchor values by least squares over every DB frame (map::FitAnchorDescriptors)
  // instead of the anchor frames' own descriptors: for FlatVPR on the adapted
  // descriptors, for the baseline on the raw ones. The default (issue 14):
  // the strongest honest baseline uses them too.
  bool fitted_anchors = true;
  // How every method ranks (issue 14): cosine (queries, pseudo-descriptors
  // and dense frames renormalised; segment mode's closed-form maximiser) or
  // squared L2 on unnormalised vectors (the tables before issue 14).
  map::Metric metric = map::Metric::kCosine;
  // Also run segment mode, nearest anchor and the dense raw map (the dense
  // raw map dominates the evaluation time).
  bool reference_methods = true;
  // The adapted anchors are rounded to float16 before searching (what a
  // float16 map file gives back).
  bool float16_anchors = false;
  // The sequence protocol (sequence_protocol.h): Table I's sequence columns
  // when sequence_methods (FlatVPR dense and the dense raw map, MRR per L),
  // and the frontier's sequence rows.
  SequenceProtocol sequences;
  bool sequence_methods = false;
};

// Metrics of every method on one (DB, query) pair.
struct PairRow {
  std::string db_session;
  std::string query_session;
  query::RetrievalMetrics baseline;
  query::RetrievalMetrics flatvpr;
  query::RetrievalMetrics flatvpr_segment;
  query::RetrievalMetrics nearest_anchor;
  query::RetrievalMetrics dense_raw;
  // With sequence_methods: L → metrics of FlatVPR dense and of the dense raw map.
  std::map<int, query::RetrievalMetrics> flatvpr_sequence;
  std::map<int, query::RetrievalMetrics> dense_raw_sequence;
};

struct MapStorage {
  std::string session;
  int num_frames = 0;
  int num_anchors = 0;
  int64_t sparse_bytes = 0;  // anchors + polyline (SparseMap::StorageBytes)
  int64_t dense_bytes = 0;   // every frame (SparseMap::DenseStorageBytes)
};

struct SeasonTable {
  std::string training_session;
  std::vector<std::string> seasons;  // evaluation seasons, DB and query
  std::vector<PairRow> pairs;        // every ordered pair, DB-major
  std::vector<MapStorage> storage;   // one per DB season
  int64_t adapter_bytes = 0;         // float32 parameters, shared by all maps
  learn::Adapter adapter;            // the trained adapter
  learn::TrainingSummary training;
  double evaluation_s = 0.0;
  SeasonTableOptions options;
};

using ProgressLine = std::function<void(const std::string&)>;

// Runs the protocol. `training` is the adapter's session; `seasons` are the
// evaluation sessions (at least 2). Progress lines go to `progress`.
absl::StatusOr<SeasonTable> RunSeasonTable(const Session& training,
                                           const std::vector<Session>& seasons,
                                           const SeasonTableOptions& options,
                                           const ProgressLine& progress = {});

// Trains the table's adapter on `training` (uniform anchors every
// options.anchor_spacing_m) into table->adapter, table->adapter_bytes and
// table->training; progress lines to `say`.
absl::Status TrainTableAdapter(const Session& training, const SeasonTableOptions& options,
                               const std::function<void(const std::string&)>& say,
                               SeasonTable* table);

// Means over `rows` of one method's metrics.
query::RetrievalMetrics MeanOf(const std::vector<PairRow>& rows,
                               query::RetrievalMetrics PairRow::*method);

// Mean over `rows` of one method's sequence MRR at L = `length` (rows
// without it are skipped; 0 when none has it).
double MeanSequenceMrr(const std::vector<PairRow>& rows,
                       std::map<int, query::RetrievalMetrics> PairRow::*method, int length);

// The paper's Table I layout, plus the reference columns and storage.
void PrintSeasonTable(const SeasonTable& table, std::ostream& out);
nlohmann::json SeasonTableToJson(const SeasonTable& table);

}  // namespace flatvpr::tools

#endif  // FLATVPR_TOOLS_BENCH_SEASON_TABLE_H_
