#include "tools/bench/frontier.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <optional>
#include <ostream>
#include <set>
#include <utility>

#include <faiss/Index.h>
#include <faiss/IndexPQ.h>
#include <faiss/IndexPreTransform.h>
#include <faiss/VectorTransform.h>
#include <faiss/index_factory.h>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/common/float16.h"
#include "core/common/status_macros.h"
#include "core/io/svg_plot.h"
#include "core/map/anchor_selection.h"
#include "core/map/anchors.h"
#include "core/map/coded_map.h"
#include "core/map/map_codec.h"
#include "core/map/product_quantizer.h"
#include "core/map/route.h"
#include "core/map/sparse_map.h"
#include "core/query/exact_index.h"
#include "core/query/sequence_search.h"
#include "tools/bench/sequence_protocol.h"

namespace flatvpr::tools {
namespace {

using query::RetrievalMetrics;

// What every method needs of one evaluation season.
struct SeasonData {
  const Session* session = nullptr;
  std::vector<double> arc_length_m;
  std::vector<Eigen::Vector2d> positions;
};

SeasonData PrepareSeason(const Session& session) {
  SeasonData data;
  data.session = &session;
  data.arc_length_m = map::ArcLengths(session.poses);
  for (const Pose2& pose : session.poses) data.positions.emplace_back(pose.x_m, pose.y_m);
  return data;
}

DescriptorMatrix AsCompared(const DescriptorMatrix& m, map::Metric metric) {
  return metric == map::Metric::kCosine ? map::NormalizedRows(m) : m;
}

// A DB representation: its entries at the DB frames and its bytes.
struct DbMap {
  DescriptorMatrix entries;
  int64_t bytes = 0;
};

// The descriptors a method sees: the sessions' raw or adapted descriptors.
struct View {
  DescriptorMatrix training;
  std::vector<DescriptorMatrix> seasons;
};

using BuildFn = std::function<absl::StatusOr<DbMap>(const SeasonData& db,
                                                    const DescriptorMatrix& descriptors)>;

struct Method {
  FrontierRow row;
  int adapter = 0;  // 0: identity; else 1 + index into the trained adapters
  // Built once per view (e.g. codebooks trained on the training session),
  // then per DB season.
  std::function<absl::StatusOr<BuildFn>(const View& view)> prepare;
  std::optional<BuildFn> prepared;  // prepare's result, kept for the sequence stage
};

// Ranked DB positions → metrics, accumulated over pairs.
struct Accumulator {
  double mrr = 0.0, r1 = 0.0, r5 = 0.0, r10 = 0.0, r20 = 0.0;
  int pairs = 0, queries = 0;
  void Add(const RetrievalMetrics& m) {
    mrr += m.mrr, r1 += m.recall_at_1, r5 += m.recall_at_5, r10 += m.recall_at_10;
    r20 += m.recall_at_20, ++pairs, queries += m.num_queries;
  }
  RetrievalMetrics Mean() const {
    RetrievalMetrics m;
    if (pairs == 0) return m;
    m.num_queries = queries;
    m.mrr = mrr / pairs, m.recall_at_1 = r1 / pairs, m.recall_at_5 = r5 / pairs;
    m.recall_at_10 = r10 / pairs, m.recall_at_20 = r20 / pairs;
    return m;
  }
};

class Evaluator {
 public:
  Evaluator(const std::vector<SeasonData>& seasons, const FrontierOptions& options)
      : seasons_(seasons), options_(options) {
    for (const SeasonData& s : seasons_) {
      sequences_.push_back(ChooseSequences(*s.session, options_.table.sequences));
    }
  }

  int MeanEnds() const {
    double total = 0.0;
    for (const SequenceQueries& e : sequences_) total += static_cast<double>(e.ends.size());
    return static_cast<int>(std::lround(total / std::max<size_t>(1, sequences_.size())));
  }

  // Evaluates `build` on every ordered pair: the single-frame metrics and
  // bytes, or (`sequences`) only the sequence MRR, keeping the rest of `row`.
  absl::Status Run(const View& view, const BuildFn& build, bool sequences, FrontierRow* row) {
    const map::Metric metric = options_.table.metric;
    std::vector<DescriptorMatrix> queries;
    for (const DescriptorMatrix& q : view.seasons) queries.push_back(AsCompared(q, metric));
    Accumulator single;
    std::vector<double> pair_mrr;
    std::map<int, Accumulator> by_length;
    double bytes = 0.0;
    for (size_t d = 0; d < seasons_.size(); ++d) {
      FLATVPR_ASSIGN_OR_RETURN(DbMap db, build(seasons_[d], view.seasons[d]));
      if (db.entries.rows() != seasons_[d].session->num_frames()) {
        return absl::InternalError("a DB representation has the wrong number of entries");
      }
      bytes += static_cast<double>(db.bytes);
      const DescriptorMatrix entries = AsCompared(db.entries, metric);
      for (size_t q = 0; q < seasons_.size() && sequences; ++q) {
        if (q == d) continue;
        FLATVPR_RETURN_IF_ERROR(
            RunSequences(entries, seasons_[d], queries[q], seasons_[q], sequences_[q], &by_length));
      }
      if (sequences) continue;
      FLATVPR_ASSIGN_OR_RETURN(query::ExactIndex index, query::ExactIndex::BuildView(entries));
      const std::vector<Eigen::Vector2d>& db_positions = seasons_[d].positions;
      for (size_t q = 0; q < seasons_.size(); ++q) {
        if (q == d) continue;
        FLATVPR_ASSIGN_OR_RETURN(auto neighbors,
                                 index.SearchBatch(queries[q], options_.table.evaluation.k_max));
        std::vector<std::vector<Eigen::Vector2d>> ranked(neighbors.size());
        for (size_t i = 0; i < neighbors.size(); ++i) {
          for (const query::Neighbor& n : neighbors[i]) ranked[i].push_back(db_positions[n.id]);
        }
        FLATVPR_ASSIGN_OR_RETURN(RetrievalMetrics m,
                                 query::EvaluateRankings(ranked, seasons_[q].positions,
                                                         options_.table.evaluation));
        single.Add(m);
        pair_mrr.push_back(m.mrr);
      }
    }
    if (sequences) {
      for (const auto& [length, acc] : by_length) row->sequence_mrr[length] = acc.Mean().mrr;
      return absl::OkStatus();
    }
    row->metrics = single.Mean();
    row->pair_mrr = std::move(pair_mrr);
    row->bytes_per_map = bytes / static_cast<double>(seasons_.size());
    return absl::OkStatus();
  }

 private:
  absl::Status RunSequences(const DescriptorMatrix& entries, const SeasonData& db,
                            const DescriptorMatrix& queries, const SeasonData& q,
                            const SequenceQueries& sequences,
                            std::map<int, Accumulator>* by_length) {
    FLATVPR_ASSIGN_OR_RETURN(
        auto by_l, EvaluateSequences(entries, db.arc_length_m, db.positions, queries, q.positions,
                                     sequences, options_.table.sequences,
                                     options_.table.evaluation));
    for (const auto& [length, m] : by_l) (*by_length)[length].Add(m);
    return absl::OkStatus();
  }

  const std::vector<SeasonData>& seasons_;
  const FrontierOptions& options_;
  std::vector<SequenceQueries> sequences_;
};

// ---------------------------------------------------------------- methods

std::string Meters(double m) { return absl::StrFormat("%g m", m); }

// Faiss PQ or OPQ+PQ of `code_bytes`, trained on the training view.
Method FaissMethod(bool opq, int code_bytes) {
  Method method;
  method.row.family = opq ? "dense OPQ" : "dense PQ";
  method.row.label = absl::StrCat(opq ? "OPQ" : "PQ", code_bytes);
  method.prepare = [opq, code_bytes](const View& view) -> absl::StatusOr<BuildFn> {
    const int dim = static_cast<int>(view.training.cols());
    // "np": no polysemous training (it only reorders codes for Hamming
    // filtering, which exact search on decoded vectors does not use).
    const std::string key = opq ? absl::StrCat("OPQ", code_bytes, ",PQ", code_bytes, "np")
                                : absl::StrCat("PQ", code_bytes, "np");
    std::shared_ptr<faiss::Index> index(faiss::index_factory(dim, key.c_str()));
    // A training session has fewer than 39 frames per centroid; Faiss warns
    // about it on every sub-quantizer. The codebooks are what a user gets.
    faiss::ProductQuantizer opq_training_pq(dim, code_bytes, 8);
    opq_training_pq.cp.min_points_per_centroid = 1;
    faiss::OPQMatrix* opq_matrix = nullptr;
    if (auto* pre = dynamic_cast<faiss::IndexPreTransform*>(index.get())) {
      if (auto* pq = dynamic_cast<faiss::IndexPQ*>(pre->index)) pq->pq.cp.min_points_per_centroid = 1;
      for (faiss::VectorTransform* t : pre->chain) {
        if (auto* m = dynamic_cast<faiss::OPQMatrix*>(t)) opq_matrix = m;
      }
    } else if (auto* pq = dynamic_cast<faiss::IndexPQ*>(index.get())) {
      pq->pq.cp.min_points_per_centroid = 1;
    }
    if (opq_matrix != nullptr) opq_matrix->pq = &opq_training_pq;
    index->train(view.training.rows(), view.training.data());
    if (opq_matrix != nullptr) opq_matrix->pq = nullptr;  // it pointed at a local
    if (index->sa_code_size() != static_cast<size_t>(code_bytes)) {
      return absl::InternalError(absl::StrCat(key, " codes are ", index->sa_code_size(), " bytes"));
    }
    return BuildFn([index, code_bytes](const SeasonData&,
                                       const DescriptorMatrix& descriptors) -> absl::StatusOr<DbMap> {
      const faiss::Index::idx_t n = descriptors.rows();
      std::vector<uint8_t> codes(static_cast<size_t>(n) * index->sa_code_size());
      index->sa_encode(n, descriptors.data(), codes.data());
      DbMap db;
      db.entries.resize(n, descriptors.cols());
      index->sa_decode(n, codes.data(), db.entries.data());
      db.bytes = DensePqBytes(n, code_bytes);
      return db;
    });
  };
  return method;
}

// FlatVPR at `spacing_m`: sampled or fitted values, float32 or float16.
BuildFn FlatVprBuild(double spacing_m, bool fitted, bool float16, double tolerance_m) {
  return [=](const SeasonData& db, const DescriptorMatrix& descriptors) -> absl::StatusOr<DbMap> {
    FLATVPR_ASSIGN_OR_RETURN(std::vector<int> anchors,
                             map::SelectUniformAnchors(db.arc_length_m, spacing_m));
    const FloatStorage storage = float16 ? FloatStorage::kFloat16 : FloatStorage::kFloat32;
    FLATVPR_ASSIGN_OR_RETURN(map::SparseMap m,
                             map::BuildAnchorMap(db.session->poses, descriptors, db.arc_length_m,
                                                 anchors, tolerance_m, fitted, storage));
    DbMap out;
    out.entries = m.ReconstructAt(db.arc_length_m);
    out.bytes = map::SparseMapStorageBytes(m, storage);
    return out;
  };
}

// The coarse map of a coded map: fitted, float16 (null for none).
absl::StatusOr<std::optional<map::SparseMap>> CoarseMap(const std::vector<Pose2>& poses,
                                                        const std::vector<double>& arc_length_m,
                                                        const DescriptorMatrix& descriptors,
                                                        double spacing_m, double tolerance_m,
                                                        map::Route* polyline_out) {
  const bool coarse = spacing_m > 0.0;
  FLATVPR_ASSIGN_OR_RETURN(std::vector<int> anchors,
                           map::SelectUniformAnchors(arc_length_m, coarse ? spacing_m : 1e9));
  FLATVPR_ASSIGN_OR_RETURN(
      map::SparseMap m,
      map::BuildAnchorMap(poses, descriptors, arc_length_m, anchors, tolerance_m, coarse,
                          coarse ? FloatStorage::kFloat16 : FloatStorage::kFloat32));
  *polyline_out = m.polyline();
  if (!coarse) return std::optional<map::SparseMap>();
  return std::optional<map::SparseMap>(std::move(m));
}

Method CodedMethod(double coarse_m, double knot_m, int code_bytes, int adapter,
                   const std::string& adapter_label, const Session& training,
                   double tolerance_m, uint64_t seed) {
  Method method;
  method.row.family = "FlatVPR coded";
  method.row.label = absl::StrCat(coarse_m > 0 ? absl::StrCat("coarse ", Meters(coarse_m), " + ")
                                               : std::string(),
                                  "knots ", Meters(knot_m), " PQ", code_bytes, " ", adapter_label);
  method.adapter = adapter;
  const Session* train = &training;
  method.prepare = [=](const View& view) -> absl::StatusOr<BuildFn> {
    // The residual codebook, from the training session's knots at every
    // phase of the knot grid (more rows of the same distribution).
    const std::vector<double> arc = map::ArcLengths(train->poses);
    map::Route polyline = *map::Route::Create({Pose2{}, Pose2{1, 0, 0}});
    FLATVPR_ASSIGN_OR_RETURN(std::optional<map::SparseMap> coarse,
                             CoarseMap(train->poses, arc, view.training, coarse_m, tolerance_m,
                                       &polyline));
    map::ProductQuantizerOptions pq_options;
    pq_options.num_subspaces = code_bytes;
    pq_options.seed = seed;
    FLATVPR_ASSIGN_OR_RETURN(
        map::ProductQuantizer trained,
        map::TrainKnotCodebook({{&view.training, &arc, coarse ? &*coarse : nullptr}}, knot_m,
                               pq_options));
    auto pq = std::make_shared<const map::ProductQuantizer>(std::move(trained));
    return BuildFn([=](const SeasonData& db,
                       const DescriptorMatrix& descriptors) -> absl::StatusOr<DbMap> {
      map::Route db_polyline = *map::Route::Create({Pose2{}, Pose2{1, 0, 0}});
      FLATVPR_ASSIGN_OR_RETURN(std::optional<map::SparseMap> db_coarse,
                               CoarseMap(db.session->poses, db.arc_length_m, descriptors,
                                         coarse_m, tolerance_m, &db_polyline));
      const map::SparseMap* c = db_coarse ? &*db_coarse : nullptr;
      FLATVPR_ASSIGN_OR_RETURN(std::vector<double> knots,
                               map::KnotArcLengths(db_polyline.start_arc_length_m(),
                                                   db_polyline.end_arc_length_m(), knot_m));
      FLATVPR_ASSIGN_OR_RETURN(DescriptorMatrix residuals,
                               map::KnotResiduals(descriptors, db.arc_length_m, knots, c));
      FLATVPR_ASSIGN_OR_RETURN(map::CodedKnots coded, map::EncodeKnots(residuals, knot_m, *pq));
      FLATVPR_ASSIGN_OR_RETURN(map::SparseMap decoded,
                               map::DecodeKnots(db_polyline, c, coded, *pq));
      DbMap out;
      out.entries = decoded.ReconstructAt(db.arc_length_m);
      const int64_t base = c != nullptr
                               ? map::SparseMapStorageBytes(*c, FloatStorage::kFloat16)
                               : static_cast<int64_t>(db_polyline.num_vertices()) * 32;
      out.bytes = base + map::CodedKnotsBytes(coded);
      return out;
    });
  };
  return method;
}

}  // namespace

absl::StatusOr<Frontier> RunFrontier(const Session& training, const std::vector<Session>& seasons,
                                     const FrontierOptions& options,
                                     const ProgressLine& progress) {
  const auto start = std::chrono::steady_clock::now();
  auto say = [&](const std::string& line) {
    if (progress) progress(line);
  };
  if (seasons.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("need at least 2 evaluation seasons, got ", seasons.size()));
  }
  FLATVPR_RETURN_IF_ERROR(options.table.evaluation.Validate());
  FLATVPR_RETURN_IF_ERROR(options.table.sequences.Validate());
  const int dim = training.descriptor_dim();
  for (const Session& s : seasons) {
    if (s.descriptor_dim() != dim) {
      return absl::InvalidArgumentError(absl::StrCat("session ", s.name, " has dimension ",
                                                     s.descriptor_dim(), ", training ", dim));
    }
  }
  Frontier frontier;
  frontier.options = options;
  std::vector<SeasonData> data;
  double dense = 0.0;
  for (const Session& s : seasons) {
    data.push_back(PrepareSeason(s));
    dense += static_cast<double>(s.num_frames()) * 4.0 * dim;
  }
  frontier.dense_bytes_per_map = dense / static_cast<double>(seasons.size());
  frontier.num_pairs = static_cast<int>(seasons.size() * (seasons.size() - 1));

  // Adapters: the identity, and one trained at each anchor spacing (and at
  // the coded maps' spacing).
  std::vector<double> trained_spacings;
  if (options.table.trainer.epochs > 0) {
    std::set<double> spacings(options.anchor_spacings_m.begin(), options.anchor_spacings_m.end());
    spacings.insert(options.table.anchor_spacing_m);
    trained_spacings.assign(spacings.begin(), spacings.end());
  }
  std::vector<learn::Adapter> adapters;
  for (const double spacing : trained_spacings) {
    SeasonTableOptions table_options = options.table;
    table_options.anchor_spacing_m = spacing;
    SeasonTable table;
    FLATVPR_RETURN_IF_ERROR(TrainTableAdapter(training, table_options, say, &table));
    adapters.push_back(std::move(table.adapter));
  }
  auto adapter_index = [&](double spacing) {
    for (size_t i = 0; i < trained_spacings.size(); ++i) {
      if (trained_spacings[i] == spacing) return static_cast<int>(i) + 1;
    }
    return 0;
  };

  // The methods.
  std::vector<Method> methods;
  {
    Method raw;
    raw.row.family = "dense raw";
    raw.row.label = "dense raw fp32";
    raw.prepare = [](const View&) -> absl::StatusOr<BuildFn> {
      return BuildFn([](const SeasonData&, const DescriptorMatrix& d) -> absl::StatusOr<DbMap> {
        return DbMap{d, static_cast<int64_t>(d.size()) * 4};
      });
    };
    methods.push_back(std::move(raw));
  }
  if (options.faiss) {
    for (const bool opq : {false, true}) {
      for (const int m : options.pq_bytes) {
        if (dim % m == 0) methods.push_back(FaissMethod(opq, m));
      }
    }
  }
  const double tolerance = options.table.polyline_tolerance_m;
  for (const double spacing : options.anchor_spacings_m) {
    for (const int adapter : {0, adapter_index(spacing)}) {
      for (const bool fitted : {false, true}) {
        for (const bool half : {false, true}) {
          Method m;
          m.row.family = "FlatVPR";
          m.row.label = absl::StrCat(Meters(spacing), fitted ? " fitted" : " sampled",
                                     half ? " fp16" : " fp32", adapter ? " trained" : " identity");
          m.adapter = adapter;
          const BuildFn build = FlatVprBuild(spacing, fitted, half, tolerance);
          m.prepare = [build](const View&) -> absl::StatusOr<BuildFn> { return build; };
          methods.push_back(std::move(m));
        }
      }
      if (adapter_index(spacing) == 0) break;  // no trained adapter
    }
  }
  const int coded_adapter = adapter_index(options.table.anchor_spacing_m);
  for (const int adapter : {0, coded_adapter}) {
    const std::string label = adapter ? "trained" : "identity";
    for (const double coarse : options.coarse_spacings_m) {
      for (const double knot : options.knot_spacings_m) {
        for (const int bytes : options.knot_bytes) {
          if (dim % bytes != 0) continue;
          methods.push_back(CodedMethod(coarse, knot, bytes, adapter, label, training, tolerance,
                                        options.table.trainer.seed));
        }
      }
    }
    if (coded_adapter == 0) break;
  }

  Evaluator evaluator(data, options);
  frontier.num_sequence_ends = evaluator.MeanEnds();
  auto view_of = [&](int adapter) {
    View view;
    if (adapter == 0) {
      view.training = training.descriptors;
      for (const Session& s : seasons) view.seasons.push_back(s.descriptors);
    } else {
      const learn::Adapter& a = adapters[adapter - 1];
      view.training = a.Forward(training.descriptors);
      for (const Session& s : seasons) view.seasons.push_back(a.Forward(s.descriptors));
    }
    return view;
  };
  auto run_all = [&](const std::vector<int>& which, bool sequences) -> absl::Status {
    for (int adapter = 0; adapter <= static_cast<int>(adapters.size()); ++adapter) {
      std::vector<int> mine;
      for (const int i : which) {
        if (methods[i].adapter == adapter) mine.push_back(i);
      }
      if (mine.empty()) continue;
      const View view = view_of(adapter);
      for (const int i : mine) {
        const auto method_start = std::chrono::steady_clock::now();
        if (!methods[i].prepared.has_value()) {
          FLATVPR_ASSIGN_OR_RETURN(methods[i].prepared, methods[i].prepare(view));
        }
        FLATVPR_RETURN_IF_ERROR(evaluator.Run(view, *methods[i].prepared, sequences, &methods[i].row));
        FrontierRow& row = methods[i].row;
        row.fraction_of_dense = row.bytes_per_map / frontier.dense_bytes_per_map;
        std::string seq;
        for (const auto& [l, mrr] : row.sequence_mrr) seq += absl::StrFormat("  L=%d %.3f", l, mrr);
        say(absl::StrFormat("  %-14s %-44s %9.0f B %6.2f%%  MRR %.3f  R@1 %5.1f%s  (%.0f s)",
                            row.family, row.label, row.bytes_per_map,
                            100.0 * row.fraction_of_dense, row.metrics.mrr,
                            100.0 * row.metrics.recall_at_1, seq,
                            std::chrono::duration<double>(std::chrono::steady_clock::now() -
                                                          method_start)
                                .count()));
      }
    }
    return absl::OkStatus();
  };
  std::vector<int> everything(methods.size());
  for (size_t i = 0; i < methods.size(); ++i) everything[i] = static_cast<int>(i);
  say(absl::StrFormat("evaluating %zu methods on %d pairs (%s)", methods.size(),
                      frontier.num_pairs, map::MetricName(options.table.metric)));
  FLATVPR_RETURN_IF_ERROR(run_all(everything, /*sequences=*/false));

  // Sequences: the named rows and the best FlatVPR and coded rows at ~1 %.
  std::set<int> chosen;
  for (size_t i = 0; i < methods.size(); ++i) {
    for (const std::string& name : options.sequence_rows) {
      if (methods[i].row.label == name || methods[i].row.label == name + " fp32") chosen.insert(i);
    }
  }
  if (options.sequences_for_best) {
    for (const char* family : {"FlatVPR", "FlatVPR coded"}) {
      int best = -1;
      for (size_t i = 0; i < methods.size(); ++i) {
        const FrontierRow& r = methods[i].row;
        if (r.family != family || r.fraction_of_dense > 0.0105) continue;
        if (best < 0 || r.metrics.mrr > methods[best].row.metrics.mrr) best = static_cast<int>(i);
      }
      if (best >= 0) chosen.insert(best);
    }
  }
  if (!chosen.empty() && frontier.num_sequence_ends > 0) {
    say(absl::StrFormat("sequences (L = %zu lengths, %d ends per query season) on %zu rows",
                        options.table.sequences.lengths.size(), frontier.num_sequence_ends,
                        chosen.size()));
    FLATVPR_RETURN_IF_ERROR(
        run_all(std::vector<int>(chosen.begin(), chosen.end()), /*sequences=*/true));
  }
  for (Method& m : methods) frontier.rows.push_back(std::move(m.row));
  frontier.wall_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return frontier;
}

namespace {

bool IsFlatVpr(const FrontierRow& r) { return r.family == "FlatVPR" || r.family == "FlatVPR coded"; }
bool IsPq(const FrontierRow& r) { return r.family == "dense PQ" || r.family == "dense OPQ"; }

// The row of highest MRR among `keep` within `fraction` of dense bytes.
const FrontierRow* BestWithin(const Frontier& f, double fraction,
                              const std::function<bool(const FrontierRow&)>& keep) {
  const FrontierRow* best = nullptr;
  for (const FrontierRow& r : f.rows) {
    if (!keep(r) || r.fraction_of_dense > fraction) continue;
    if (best == nullptr || r.metrics.mrr > best->metrics.mrr) best = &r;
  }
  return best;
}

}  // namespace

PairedDelta ComparePairs(const FrontierRow& a, const FrontierRow& b) {
  PairedDelta out;
  const size_t n = std::min(a.pair_mrr.size(), b.pair_mrr.size());
  if (n == 0 || a.pair_mrr.size() != b.pair_mrr.size()) return out;
  out.pairs = static_cast<int>(n);
  double sum = 0.0, sum_sq = 0.0;
  for (size_t i = 0; i < n; ++i) {
    const double d = a.pair_mrr[i] - b.pair_mrr[i];
    sum += d, sum_sq += d * d;
    out.wins += d > 0.0;
    out.ties += d == 0.0;
  }
  out.mean = sum / static_cast<double>(n);
  if (n > 1) {
    const double variance =
        std::max(0.0, (sum_sq - sum * out.mean) / static_cast<double>(n - 1));
    out.standard_error = std::sqrt(variance / static_cast<double>(n));
  }
  return out;
}

void PrintFrontier(const Frontier& f, std::ostream& out) {
  const auto& eval = f.options.table.evaluation;
  out << absl::StrFormat(
      "\nFrontier: MRR against bytes per map; %d ordered pairs, tau = %.0f m, metric %s; dense = "
      "%.0f B per map (frames x 4D; poses not charged to dense or PQ)\n\n",
      f.num_pairs, eval.tau_m, map::MetricName(f.options.table.metric), f.dense_bytes_per_map);
  std::string seq_head;
  for (const int l : f.options.table.sequences.lengths) seq_head += absl::StrFormat(" %6s", absl::StrCat("L=", l));
  out << absl::StrFormat("%-14s %-46s %10s %7s %6s %6s |%s\n", "family", "variant", "B/map",
                         "% dense", "MRR", "R@1", seq_head);
  out << std::string(96 + seq_head.size(), '-') << "\n";
  for (const FrontierRow& r : f.rows) {
    std::string seq;
    for (const int l : f.options.table.sequences.lengths) {
      const auto it = r.sequence_mrr.find(l);
      seq += it == r.sequence_mrr.end() ? absl::StrFormat(" %6s", "") : absl::StrFormat(" %6.3f", it->second);
    }
    out << absl::StrFormat("%-14s %-46s %10.0f %6.2f%% %6.3f %5.1f%% |%s\n", r.family, r.label,
                           r.bytes_per_map, 100.0 * r.fraction_of_dense, r.metrics.mrr,
                           100.0 * r.metrics.recall_at_1, seq);
  }
  const FrontierRow* dense_raw = BestWithin(f, 10.0, [](const FrontierRow& r) {
    return r.family == "dense raw";
  });
  out << "\nAt a budget (best row within it; PQ/OPQ = the better Faiss quantizer; delta paired "
         "over the pairs: mean +- standard error, pairs won):\n";
  out << absl::StrFormat("%8s | %-46s %6s | %-10s %6s | %-22s | %s\n", "budget", "best FlatVPR",
                         "MRR", "best PQ", "MRR", "delta", "of dense raw");
  for (const double budget : {0.005, 0.0075, 0.01, 0.015, 0.02, 0.03, 0.04}) {
    const FrontierRow* ours = BestWithin(f, budget, IsFlatVpr);
    const FrontierRow* theirs = BestWithin(f, budget, IsPq);
    std::string delta = "-";
    if (ours && theirs) {
      const PairedDelta paired = ComparePairs(*ours, *theirs);
      delta = absl::StrFormat("%+.3f +- %.3f %d/%d", paired.mean, paired.standard_error,
                              paired.wins, paired.pairs);
    }
    out << absl::StrFormat(
        "%7.2f%% | %-46s %6s | %-10s %6s | %-22s | %s\n", 100.0 * budget,
        ours ? ours->label : "-", ours ? absl::StrFormat("%.3f", ours->metrics.mrr) : "-",
        theirs ? theirs->label : "-", theirs ? absl::StrFormat("%.3f", theirs->metrics.mrr) : "-",
        delta,
        ours && dense_raw ? absl::StrFormat("%.2fx", ours->metrics.mrr / dense_raw->metrics.mrr)
                          : "-");
  }
  out << absl::StrFormat("\nSequence columns: %d query ends per query season (every %d-th frame with "
                         "enough history), frames %.0f m apart by odometry.\n",
                         f.num_sequence_ends, f.options.table.sequences.end_stride,
                         f.options.table.sequences.spacing_m);
  out << absl::StrFormat("Wall time: %.1f s\n", f.wall_s);
}

nlohmann::json FrontierToJson(const Frontier& f) {
  nlohmann::json j;
  j["metric"] = map::MetricName(f.options.table.metric);
  j["tau_m"] = f.options.table.evaluation.tau_m;
  j["k_max"] = f.options.table.evaluation.k_max;
  j["epochs"] = f.options.table.trainer.epochs;
  j["num_pairs"] = f.num_pairs;
  j["dense_bytes_per_map"] = f.dense_bytes_per_map;
  j["sequence_ends_per_query_season"] = f.num_sequence_ends;
  j["sequence_spacing_m"] = f.options.table.sequences.spacing_m;
  j["wall_s"] = f.wall_s;
  nlohmann::json rows = nlohmann::json::array();
  for (const FrontierRow& r : f.rows) {
    nlohmann::json row = {{"family", r.family},
                          {"label", r.label},
                          {"bytes_per_map", r.bytes_per_map},
                          {"fraction_of_dense", r.fraction_of_dense},
                          {"mrr", r.metrics.mrr},
                          {"recall_at_1", r.metrics.recall_at_1},
                          {"recall_at_5", r.metrics.recall_at_5},
                          {"recall_at_10", r.metrics.recall_at_10}};
    nlohmann::json seq = nlohmann::json::object();
    for (const auto& [l, mrr] : r.sequence_mrr) seq[std::to_string(l)] = mrr;
    row["sequence_mrr"] = seq;
    row["pair_mrr"] = r.pair_mrr;
    rows.push_back(row);
  }
  j["rows"] = rows;
  return j;
}

std::string FrontierSvg(const Frontier& f) {
  double min_bytes = 1e18, max_bytes = 1.0;
  for (const FrontierRow& r : f.rows) {
    min_bytes = std::min(min_bytes, r.bytes_per_map);
    max_bytes = std::max(max_bytes, r.bytes_per_map);
  }
  io::SvgPlot plot(absl::StrFormat("MRR against bytes per map (%s, tau %.0f m)",
                                   map::MetricName(f.options.table.metric),
                                   f.options.table.evaluation.tau_m),
                   {std::pow(10.0, std::floor(std::log10(min_bytes))),
                    std::pow(10.0, std::ceil(std::log10(max_bytes))), true, "bytes per map"},
                   {0.0, 1.0, false, "MRR"});
  const std::vector<std::pair<std::string, std::string>> families = {
      {"dense PQ", "#1f77b4"}, {"dense OPQ", "#17becf"}, {"FlatVPR", "#ff7f0e"},
      {"FlatVPR coded", "#d62728"}, {"dense raw", "#2ca02c"}};
  for (const auto& [family, colour] : families) {
    std::vector<const FrontierRow*> rows;
    for (const FrontierRow& r : f.rows) {
      if (r.family == family) rows.push_back(&r);
    }
    std::sort(rows.begin(), rows.end(), [](const FrontierRow* a, const FrontierRow* b) {
      return a->bytes_per_map < b->bytes_per_map;
    });
    io::PlotSeries series;
    series.colour = colour;
    series.width = 2.0;
    series.label = family == "dense raw" ? "dense raw (fp32)" : family + " (Pareto front)";
    double best = -1.0;
    for (const FrontierRow* r : rows) {
      if (r->metrics.mrr <= best) continue;  // dominated by a smaller row
      best = r->metrics.mrr;
      series.points.emplace_back(r->bytes_per_map, r->metrics.mrr);
    }
    if (series.points.size() == 1) {  // a single point: a short tick
      const auto p = series.points.front();
      series.points = {{p.first * 0.93, p.second}, {p.first * 1.07, p.second}};
    }
    if (!series.points.empty()) plot.Add(std::move(series));
  }
  return plot.Render();
}

}  // namespace flatvpr::tools
