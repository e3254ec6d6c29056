#include "core/query/place_search.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include <Eigen/LU>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace flatvpr::query {

absl::Status PlaceSearchOptions::Validate() const {
  if (!std::isfinite(step_m) || step_m <= 0.0) {
    return absl::InvalidArgumentError(absl::StrCat("step_m must be finite and > 0, got ", step_m));
  }
  if (ann_min_size < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("ann_min_size must be >= 1, got ", ann_min_size));
  }
  FLATVPR_RETURN_IF_ERROR(hnsw.Validate());
  return exact.Validate();
}

PlaceSearcher::PlaceSearcher(map::SparseMap map, const PlaceSearchOptions& options)
    : map_(std::move(map)), options_(options) {}
PlaceSearcher::PlaceSearcher(PlaceSearcher&&) noexcept = default;
PlaceSearcher& PlaceSearcher::operator=(PlaceSearcher&&) noexcept = default;
PlaceSearcher::~PlaceSearcher() = default;

absl::StatusOr<PlaceSearcher> PlaceSearcher::Create(
    map::SparseMap map, const PlaceSearchOptions& options,
    std::optional<std::vector<double>> dense_arc_lengths_m) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  PlaceSearcher searcher(std::move(map), options);
  const map::SparseMap& m = searcher.map_;
  switch (options.mode) {
    case SearchMode::kDense: {
      if (dense_arc_lengths_m.has_value()) {
        for (size_t i = 0; i < dense_arc_lengths_m->size(); ++i) {
          const double s = (*dense_arc_lengths_m)[i];
          // A small tolerance: arc lengths recomputed from the same poses may
          // differ in the last bits.
          const double slack = 1e-6 * std::max(1.0, m.end_arc_length_m());
          if (!std::isfinite(s) || s < m.start_arc_length_m() - slack ||
              s > m.end_arc_length_m() + slack) {
            return absl::InvalidArgumentError(absl::StrCat(
                "dense arc length [", i, "] = ", s, " m is outside the map's [",
                m.start_arc_length_m(), ", ", m.end_arc_length_m(), "] m"));
          }
        }
        if (dense_arc_lengths_m->empty()) {
          return absl::InvalidArgumentError("dense arc lengths are empty");
        }
        searcher.entry_arc_length_m_ = std::move(*dense_arc_lengths_m);
        searcher.pseudo_descriptors_ = m.ReconstructAt(searcher.entry_arc_length_m_);
      } else {
        FLATVPR_ASSIGN_OR_RETURN(searcher.pseudo_descriptors_,
                                 m.ReconstructEvery(options.step_m, &searcher.entry_arc_length_m_));
      }
      if (options.metric == map::Metric::kCosine) {
        searcher.pseudo_descriptors_ = map::NormalizedRows(searcher.pseudo_descriptors_);
      }
      if (searcher.pseudo_descriptors_.rows() >= options.ann_min_size) {
        FLATVPR_ASSIGN_OR_RETURN(HnswIndex hnsw,
                                 HnswIndex::Build(searcher.pseudo_descriptors_, options.hnsw));
        searcher.hnsw_ = std::make_unique<HnswIndex>(std::move(hnsw));
      } else {
        FLATVPR_ASSIGN_OR_RETURN(ExactIndex exact,
                                 ExactIndex::BuildView(searcher.pseudo_descriptors_, options.exact));
        searcher.exact_ = std::make_unique<ExactIndex>(std::move(exact));
      }
      break;
    }
    case SearchMode::kAnchors: {
      for (const map::Anchor& anchor : m.anchors()) {
        searcher.entry_arc_length_m_.push_back(anchor.arc_length_m);
      }
      const DescriptorMatrix* indexed = &m.anchor_descriptors();
      if (options.metric == map::Metric::kCosine) {
        searcher.unit_anchors_ = map::NormalizedRows(m.anchor_descriptors());
        indexed = &searcher.unit_anchors_;
      }
      FLATVPR_ASSIGN_OR_RETURN(ExactIndex exact, ExactIndex::BuildView(*indexed, options.exact));
      searcher.exact_ = std::make_unique<ExactIndex>(std::move(exact));
      break;
    }
    case SearchMode::kSegment:
      break;  // searched in closed form, no index
  }
  if (options.mode != SearchMode::kSegment) {
    std::vector<Eigen::Vector2d> positions;
    positions.reserve(searcher.entry_arc_length_m_.size());
    for (const double s : searcher.entry_arc_length_m_) {
      const Pose2 pose = m.PoseAt(s);
      positions.emplace_back(pose.x_m, pose.y_m);
    }
    FLATVPR_ASSIGN_OR_RETURN(SpatialIndex spatial, SpatialIndex::Build(positions));
    searcher.entry_positions_ = std::make_unique<SpatialIndex>(std::move(spatial));
  }
  return searcher;
}

absl::Status PlacePrior::Validate() const {
  if (!center.allFinite()) return absl::InvalidArgumentError("prior center is not finite");
  const bool disc = radius_m != 0.0;
  if (disc == covariance.has_value()) {
    return absl::InvalidArgumentError(
        "a prior is either a disc (radius_m > 0) or a Gaussian (a covariance), exactly one");
  }
  if (disc) {
    if (!std::isfinite(radius_m) || radius_m < 0.0) {
      return absl::InvalidArgumentError(
          absl::StrCat("prior radius_m must be finite and > 0, got ", radius_m));
    }
    return absl::OkStatus();
  }
  const Eigen::Matrix2d& c = *covariance;
  if (!c.allFinite() || c(0, 1) != c(1, 0) || c(0, 0) <= 0.0 || c.determinant() <= 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "prior covariance [[", c(0, 0), ", ", c(0, 1), "], [", c(1, 0), ", ", c(1, 1),
        "]] m^2 is not finite, symmetric and positive definite"));
  }
  if (!std::isfinite(gate_sigma) || gate_sigma <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("prior gate_sigma must be finite and > 0, got ", gate_sigma));
  }
  if (!descriptor_log_likelihood) {
    return absl::InvalidArgumentError("a Gaussian prior needs the descriptor log-likelihood");
  }
  return absl::OkStatus();
}

int PlaceSearcher::num_entries() const {
  if (options_.mode == SearchMode::kSegment) return map_.num_segments();
  return static_cast<int>(entry_arc_length_m_.size());
}

Place PlaceSearcher::PlaceAtArcLength(double s_m, float distance_sq) const {
  const map::SegmentCoordinate coordinate = map_.SegmentAt(s_m);
  Place place;
  place.pose = map_.PoseAt(s_m);
  place.arc_length_m = s_m;
  place.segment = coordinate.segment;
  place.t = coordinate.t;
  place.distance_sq = distance_sq;
  return place;
}

std::vector<Place> PlaceSearcher::ToPlaces(const std::vector<Neighbor>& neighbors) const {
  std::vector<Place> places;
  places.reserve(neighbors.size());
  for (const Neighbor& n : neighbors) {
    places.push_back(PlaceAtArcLength(entry_arc_length_m_[n.id], n.distance_sq));
  }
  return places;
}

// Segment mode for a batch, with the distances expanded so that the work is
// two GEMMs (Q·Z_Aᵀ and Q·Dᵀ):
//   ‖q − z_A − t d‖² = ‖q‖² − 2 q·z_A + ‖z_A‖² − 2t (q·d − z_A·d) + t² ‖d‖².
std::vector<std::vector<Place>> PlaceSearcher::SearchSegments(const DescriptorMatrix& queries,
                                                              int k) const {
  const int num_segments = map_.num_segments();
  const DescriptorMatrix& anchors = map_.anchor_descriptors();
  const DescriptorMatrix z_a = anchors.topRows(num_segments);
  const DescriptorMatrix delta = anchors.bottomRows(num_segments) - z_a;
  const Eigen::VectorXf z_a_sq = z_a.rowwise().squaredNorm();
  const Eigen::VectorXf delta_sq = delta.rowwise().squaredNorm();
  const Eigen::VectorXf z_a_dot_delta = z_a.cwiseProduct(delta).rowwise().sum();
  const RowMatrix<float> q_dot_za = queries * z_a.transpose();
  const RowMatrix<float> q_dot_delta = queries * delta.transpose();
  const Eigen::VectorXf q_sq = queries.rowwise().squaredNorm();

  const int keep = std::min(k, num_segments);
  const bool cosine = options_.metric == map::Metric::kCosine;
  std::vector<std::vector<Place>> results(queries.rows());
  std::vector<std::pair<float, int>> scored(num_segments);
  std::vector<double> t_of(num_segments);
  for (Eigen::Index m = 0; m < queries.rows(); ++m) {
    for (int j = 0; j < num_segments; ++j) {
      if (cosine) {
        // The queries are unit vectors (Prepared): see the header for t0.
        const double a = q_dot_za(m, j), b = q_dot_delta(m, j);
        const double c = z_a_sq[j], e = z_a_dot_delta[j], g = delta_sq[j];
        const auto cos_at = [&](double t) {
          const double norm_sq = c + 2.0 * e * t + g * t * t;
          return norm_sq > 0.0 ? (a + b * t) / std::sqrt(norm_sq) : -1.0;
        };
        double best_t = 0.0;
        double best = cos_at(0.0);
        if (const double at_one = cos_at(1.0); at_one > best) best = at_one, best_t = 1.0;
        const double denominator = b * e - a * g;
        if (denominator != 0.0) {
          const double t0 = (a * e - b * c) / denominator;
          if (t0 > 0.0 && t0 < 1.0) {
            if (const double at_t0 = cos_at(t0); at_t0 > best) best = at_t0, best_t = t0;
          }
        }
        scored[j] = {static_cast<float>(std::max(0.0, 2.0 - 2.0 * best)), j};
        t_of[j] = best_t;
        continue;
      }
      const float projection = q_dot_delta(m, j) - z_a_dot_delta[j];
      const float t = delta_sq[j] > 0.0f ? std::clamp(projection / delta_sq[j], 0.0f, 1.0f) : 0.0f;
      const float dist = q_sq[m] - 2.0f * q_dot_za(m, j) + z_a_sq[j] - 2.0f * t * projection +
                         t * t * delta_sq[j];
      scored[j] = {std::max(dist, 0.0f), j};
      t_of[j] = t;
    }
    std::partial_sort(scored.begin(), scored.begin() + keep, scored.end());
    std::vector<Place>& places = results[m];
    places.reserve(keep);
    for (int r = 0; r < keep; ++r) {
      const int j = scored[r].second;
      const map::Anchor& a = map_.anchors()[j];
      const map::Anchor& b = map_.anchors()[j + 1];
      Place place;
      place.arc_length_m = a.arc_length_m + t_of[j] * (b.arc_length_m - a.arc_length_m);
      place.pose = map_.PoseAt(place.arc_length_m);
      place.segment = j;
      place.t = t_of[j];
      place.distance_sq = scored[r].first;
      places.push_back(place);
    }
  }
  return results;
}

const DescriptorMatrix& PlaceSearcher::IndexedRows() const {
  if (options_.mode == SearchMode::kDense) return pseudo_descriptors_;
  return options_.metric == map::Metric::kCosine ? unit_anchors_ : map_.anchor_descriptors();
}

absl::StatusOr<std::vector<std::vector<Place>>> PlaceSearcher::SearchBatchNear(
    const DescriptorMatrix& queries, int k, const PlacePrior& prior) const {
  FLATVPR_RETURN_IF_ERROR(internal::CheckQueries(queries, map_.descriptor_dim(), k));
  FLATVPR_RETURN_IF_ERROR(prior.Validate());
  // The region: a disc, or the gate's ellipse inside the disc of radius
  // gate·sqrt(λ_max(Σ)); m² = dᵀ Σ⁻¹ d of a position's offset d.
  double reach_m = prior.radius_m;
  Eigen::Matrix2d information = Eigen::Matrix2d::Zero();
  if (prior.covariance.has_value()) {
    const Eigen::Matrix2d& c = *prior.covariance;
    const double half_trace = 0.5 * (c(0, 0) + c(1, 1));
    const double lambda_max = half_trace + std::sqrt(std::max(
                                               0.0, half_trace * half_trace - c.determinant()));
    reach_m = prior.gate_sigma * std::sqrt(lambda_max);
    information = c.inverse();
  }
  const double gate_sq = prior.gate_sigma * prior.gate_sigma;
  // The prior's log term of a position, or nothing outside the region.
  const auto prior_term = [&](double x_m, double y_m) -> std::optional<double> {
    const Eigen::Vector2d d(x_m - prior.center.x(), y_m - prior.center.y());
    if (!prior.covariance.has_value()) {
      if (d.squaredNorm() > reach_m * reach_m) return std::nullopt;
      return 0.0;
    }
    const double m_sq = d.dot(information * d);
    if (m_sq > gate_sq) return std::nullopt;
    return -0.5 * m_sq;
  };
  // Ranked by score (higher first), then by descriptor distance.
  const auto rank = [&](std::vector<Place>& candidates) {
    if (prior.covariance.has_value()) {
      for (Place& p : candidates) {
        p.score += prior.descriptor_log_likelihood(p.distance_sq);
      }
    }
    const auto better = [](const Place& a, const Place& b) {
      return a.score != b.score ? a.score > b.score : a.distance_sq < b.distance_sq;
    };
    const size_t keep = std::min<size_t>(k, candidates.size());
    std::partial_sort(candidates.begin(), candidates.begin() + keep, candidates.end(), better);
    candidates.resize(keep);
  };

  const DescriptorMatrix prepared = Prepared(queries);
  std::vector<std::vector<Place>> results(queries.rows());
  if (options_.mode == SearchMode::kSegment) {
    std::vector<std::vector<Place>> all = SearchSegments(prepared, map_.num_segments());
    for (Eigen::Index q = 0; q < queries.rows(); ++q) {
      for (Place& place : all[q]) {
        if (const auto term = prior_term(place.pose.x_m, place.pose.y_m)) {
          place.score = *term;
          results[q].push_back(place);
        }
      }
      rank(results[q]);
    }
    return results;
  }
  FLATVPR_ASSIGN_OR_RETURN(
      std::vector<PointNeighbor> nearby,
      entry_positions_->Radius(prior.center.x(), prior.center.y(), reach_m));
  // The region's entries as places (pose, segment, prior term), once for
  // every query; each query fills in its distances.
  std::vector<int> ids;
  std::vector<Place> in_region;
  for (const PointNeighbor& n : nearby) {
    Place place = PlaceAtArcLength(entry_arc_length_m_[n.id], 0.0f);
    if (const auto term = prior_term(place.pose.x_m, place.pose.y_m)) {
      place.score = *term;
      ids.push_back(n.id);
      in_region.push_back(place);
    }
  }
  const DescriptorMatrix& rows = IndexedRows();
  for (Eigen::Index q = 0; q < queries.rows(); ++q) {
    std::vector<Place>& candidates = results[q];
    candidates = in_region;
    for (size_t i = 0; i < ids.size(); ++i) {
      candidates[i].distance_sq = (rows.row(ids[i]) - prepared.row(q)).squaredNorm();
    }
    rank(candidates);
  }
  return results;
}

DescriptorMatrix PlaceSearcher::Prepared(const DescriptorMatrix& queries) const {
  return options_.metric == map::Metric::kCosine ? map::NormalizedRows(queries) : queries;
}

absl::StatusOr<std::vector<Place>> PlaceSearcher::Search(absl::Span<const float> query,
                                                         int k) const {
  FLATVPR_RETURN_IF_ERROR(internal::CheckQuery(query, map_.descriptor_dim(), k));
  if (options_.mode == SearchMode::kSegment || options_.metric == map::Metric::kCosine) {
    const DescriptorMatrix q =
        Prepared(Eigen::Map<const DescriptorMatrix>(query.data(), 1, query.size()));
    if (options_.mode == SearchMode::kSegment) return std::move(SearchSegments(q, k).front());
    const absl::Span<const float> unit(q.data(), static_cast<size_t>(q.size()));
    FLATVPR_ASSIGN_OR_RETURN(std::vector<Neighbor> neighbors,
                             hnsw_ != nullptr ? hnsw_->Search(unit, k) : exact_->Search(unit, k));
    return ToPlaces(neighbors);
  }
  if (hnsw_ != nullptr) {
    FLATVPR_ASSIGN_OR_RETURN(std::vector<Neighbor> neighbors, hnsw_->Search(query, k));
    return ToPlaces(neighbors);
  }
  FLATVPR_ASSIGN_OR_RETURN(std::vector<Neighbor> neighbors, exact_->Search(query, k));
  return ToPlaces(neighbors);
}

absl::StatusOr<std::vector<Place>> PlaceSearcher::SearchSequence(
    const DescriptorMatrix& queries, const std::vector<double>& step_m, int k,
    const SequenceOptions& sequence) const {
  if (options_.mode != SearchMode::kDense) {
    return absl::InvalidArgumentError("sequence search runs on dense mode's entries");
  }
  FLATVPR_RETURN_IF_ERROR(internal::CheckQueries(queries, map_.descriptor_dim(), k));
  FLATVPR_ASSIGN_OR_RETURN(
      std::vector<double> costs,
      SequenceCosts(SquaredDistances(Prepared(queries), pseudo_descriptors_), entry_arc_length_m_,
                    step_m, sequence));
  std::vector<Place> places;
  const double frames = static_cast<double>(queries.rows());
  for (const int n : LowestCosts(costs, k)) {
    places.push_back(PlaceAtArcLength(entry_arc_length_m_[n], static_cast<float>(costs[n] / frames)));
  }
  return places;
}

absl::StatusOr<std::vector<std::vector<Place>>> PlaceSearcher::SearchBatch(
    const DescriptorMatrix& queries, int k) const {
  FLATVPR_RETURN_IF_ERROR(internal::CheckQueries(queries, map_.descriptor_dim(), k));
  if (options_.mode == SearchMode::kSegment) return SearchSegments(Prepared(queries), k);
  const DescriptorMatrix unit =
      options_.metric == map::Metric::kCosine ? Prepared(queries) : DescriptorMatrix();
  const DescriptorMatrix& searched = options_.metric == map::Metric::kCosine ? unit : queries;
  std::vector<std::vector<Neighbor>> neighbors;
  if (hnsw_ != nullptr) {
    FLATVPR_ASSIGN_OR_RETURN(neighbors, hnsw_->SearchBatch(searched, k));
  } else {
    FLATVPR_ASSIGN_OR_RETURN(neighbors, exact_->SearchBatch(searched, k));
  }
  std::vector<std::vector<Place>> results;
  results.reserve(neighbors.size());
  for (const std::vector<Neighbor>& row : neighbors) results.push_back(ToPlaces(row));
  return results;
}

absl::StatusOr<RetrievalMetrics> EvaluateSearcher(const PlaceSearcher& searcher,
                                                  const DescriptorMatrix& rectified_queries,
                                                  const std::vector<Eigen::Vector2d>& query_truth,
                                                  const EvaluationOptions& options,
                                                  const std::function<bool()>& should_stop) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  if (static_cast<size_t>(rectified_queries.rows()) != query_truth.size()) {
    return absl::InvalidArgumentError(absl::StrCat("queries have ", rectified_queries.rows(),
                                                   " rows but ", query_truth.size(),
                                                   " true positions"));
  }
  const int64_t num_queries = rectified_queries.rows();
  std::vector<std::vector<Eigen::Vector2d>> ranked(num_queries);
  for (int64_t first = 0; first < num_queries; first += kEvaluationBlockRows) {
    if (should_stop && should_stop()) {
      return absl::CancelledError(absl::StrCat("evaluation stopped after ", first, " of ",
                                               num_queries, " queries"));
    }
    const int64_t rows = std::min<int64_t>(kEvaluationBlockRows, num_queries - first);
    FLATVPR_ASSIGN_OR_RETURN(
        std::vector<std::vector<Place>> results,
        searcher.SearchBatch(rectified_queries.middleRows(first, rows), options.k_max));
    for (int64_t i = 0; i < rows; ++i) {
      ranked[first + i].reserve(results[i].size());
      for (const Place& place : results[i]) {
        ranked[first + i].emplace_back(place.pose.x_m, place.pose.y_m);
      }
    }
  }
  return EvaluateRankings(ranked, query_truth, options);
}

}  // namespace flatvpr::query
