// The accuracy-per-byte frontier (issue 14): MRR and R@1 against bytes per
// map, on the pairs of Table I (every ordered pair of the evaluation seasons,
// τ, k_max), for
//
//   dense raw        every DB frame's float32 descriptor
//   dense PQ / OPQ   every DB frame as a Faiss 1.7.3 PQ or OPQ+PQ code of
//                    M bytes (codebooks trained on the training session and
//                    shared, like the adapter, not counted); the codes are
//                    decoded and searched exactly, which ranks as Faiss's
//                    ADC scan does (ADC is exact on the decoded vectors)
//   FlatVPR          anchors every Δ m, sampled or fitted values, float32 or
//                    float16, identity or trained adapter (trained at Δ)
//   FlatVPR coded    knots every Δ_k m coded as PQ residuals against a
//                    coarse fitted float16 map (or none) — coded_map.h —
//                    identity or trained adapter, codebooks trained on the
//                    training session's residuals (shared, not counted)
//
// Every DB representation is searched at the DB frames (a FlatVPR map is
// reconstructed at their arc lengths, as in Table I) under one metric
// (cosine: entries and queries renormalised). Bytes: dense and PQ count the
// descriptors (or codes) only, frames × 4D or frames × M — the frames' poses
// are NOT charged to them, which favours the dense baselines; FlatVPR maps
// count anchors, polyline and codes as stored (map_codec.h).
//
// Sequences: for selected rows, MRR of QueryPlaceSequence-style matching at
// each L (table.sequences, sequence_protocol.h).
#ifndef FLATVPR_TOOLS_BENCH_FRONTIER_H_
#define FLATVPR_TOOLS_BENCH_FRONTIER_H_

#include <functional>
#include <iosfwd>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "absl/status/statusor.h"
#include "core/common/types.h"
#include "core/map/metric.h"
#include "core/query/evaluation.h"
#include "tools/bench/season_table.h"

namespace flatvpr::tools {

struct FrontierOptions {
  // Adapter, trainer, τ and k_max, polyline tolerance, the metric;
  // anchor_spacing_m is the spacing of the adapter the coded maps use.
  SeasonTableOptions table;
  // 2 bytes too (below the 4–128): on a world where coarse codes
  // rank best, PQ2/OPQ2 is what a user would pick at the smallest budgets.
  std::vector<int> pq_bytes = {2, 4, 8, 16, 32, 64, 128};
  bool faiss = true;                                            // PQ and OPQ rows
  std::vector<double> anchor_spacings_m = {25, 50, 100, 200, 400};
  std::vector<double> coarse_spacings_m = {0, 100};  // 0: no coarse map
  std::vector<double> knot_spacings_m = {2, 4, 8};
  std::vector<int> knot_bytes = {2, 4, 8, 16, 32, 64};
  // Rows whose label contains one of these also get the sequence columns.
  std::vector<std::string> sequence_rows = {"dense raw", "PQ16", "OPQ16"};
  // Besides those, the best coded and best FlatVPR row at about 1 % of dense.
  bool sequences_for_best = true;
};

struct FrontierRow {
  std::string family;  // dense raw | dense PQ | dense OPQ | FlatVPR | FlatVPR coded
  std::string label;   // e.g. "OPQ16", "100 m fitted fp16 trained", "coarse 100 m + knots 4 m PQ32"
  double bytes_per_map = 0.0;   // mean over the DB maps
  double fraction_of_dense = 0.0;  // bytes / (frames × 4D)
  query::RetrievalMetrics metrics;  // mean over the pairs
  std::vector<double> pair_mrr;     // each pair's MRR, in one fixed pair order for every row
  std::map<int, double> sequence_mrr;  // L → MRR (rows with sequences)
};

struct Frontier {
  std::vector<FrontierRow> rows;
  double dense_bytes_per_map = 0.0;
  int num_pairs = 0;
  int num_sequence_ends = 0;  // per pair, mean
  double wall_s = 0.0;
  FrontierOptions options;
};

// Runs the frontier on `training` (adapters and codebooks) and `seasons`
// (at least 2). Progress lines go to `progress`.
absl::StatusOr<Frontier> RunFrontier(const Session& training, const std::vector<Session>& seasons,
                                     const FrontierOptions& options,
                                     const ProgressLine& progress = {});

// The rows, the comparison at each budget and the sequence table.
void PrintFrontier(const Frontier& frontier, std::ostream& out);
nlohmann::json FrontierToJson(const Frontier& frontier);
// MRR against bytes per map (log axis): each family's Pareto front.
std::string FrontierSvg(const Frontier& frontier);

// `a` against `b` pair by pair (rows of one run): the mean of the paired
// MRR differences a − b, its standard error, and the pairs `a` wins / ties.
struct PairedDelta {
  double mean = 0.0;
  double standard_error = 0.0;
  int wins = 0, ties = 0, pairs = 0;
};
PairedDelta ComparePairs(const FrontierRow& a, const FrontierRow& b);

// Bytes of a dense PQ map: codes × frames (what the frontier charges).
inline int64_t DensePqBytes(int64_t frames, int code_bytes) { return frames * code_bytes; }

}  // namespace flatvpr::tools

#endif  // FLATVPR_TOOLS_BENCH_FRONTIER_H_
