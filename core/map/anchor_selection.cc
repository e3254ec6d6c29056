#include "core/map/anchor_selection.h"

#include <algorithm>
#include <cmath>
#include <iterator>
#include <limits>
#include <set>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"

namespace flatvpr::map {
namespace {

absl::Status ValidateFrames(const DescriptorMatrix& z, const std::vector<double>& arc_length_m) {
  if (static_cast<size_t>(z.rows()) != arc_length_m.size()) {
    return absl::InvalidArgumentError(absl::StrCat("E-step: ", z.rows(), " descriptors but ",
                                                   arc_length_m.size(), " arc lengths"));
  }
  if (z.rows() < 2) return absl::InvalidArgumentError("E-step: needs at least 2 frames");
  for (size_t i = 1; i < arc_length_m.size(); ++i) {
    if (!(arc_length_m[i] >= arc_length_m[i - 1])) {
      return absl::InvalidArgumentError(
          absl::StrCat("E-step: arc length is not finite or decreases at frame ", i));
    }
  }
  return absl::OkStatus();
}

absl::Status ValidateAnchors(const std::vector<int>& anchors, int num_frames) {
  if (anchors.size() < 2 || anchors.front() != 0 || anchors.back() != num_frames - 1) {
    return absl::InvalidArgumentError(
        "E-step: anchors must include the first and the last frame");
  }
  for (size_t k = 1; k < anchors.size(); ++k) {
    if (anchors[k] <= anchors[k - 1]) {
      return absl::InvalidArgumentError(
          absl::StrCat("E-step: anchor frame indices not increasing at anchor ", k));
    }
  }
  return absl::OkStatus();
}

// The normal equations M Z = B of a least-squares fit of piecewise-linear
// values: M tridiagonal (diag, off = M(k, k+1)), B = rhs, one row per value.
struct NormalEquations {
  NormalEquations(int m, int dim)
      : diag(m, 0.0), off(m, 0.0), rhs(Eigen::MatrixXd::Zero(m, dim)) {}
  // A frame z_i at fraction t between values k and k + 1.
  void AddFrame(int k, double t, const Eigen::RowVectorXd& zi) {
    diag[k] += (1.0 - t) * (1.0 - t);
    diag[k + 1] += t * t;
    off[k] += t * (1.0 - t);
    rhs.row(k) += (1.0 - t) * zi;
    rhs.row(k + 1) += t * zi;
  }
  std::vector<double> diag, off;
  Eigen::MatrixXd rhs;
};

// Solves M X = B in place of `rhs` for the symmetric positive definite
// tridiagonal M = (diag, off: M(k, k+1)) by the Thomas algorithm (no
// pivoting needed).
void SolveTridiagonal(const std::vector<double>& diag, const std::vector<double>& off,
                      Eigen::MatrixXd* rhs) {
  const int m = static_cast<int>(diag.size());
  std::vector<double> c_prime(m, 0.0);
  double denom = diag[0];
  c_prime[0] = m > 1 ? off[0] / denom : 0.0;
  rhs->row(0) /= denom;
  for (int k = 1; k < m; ++k) {
    denom = diag[k] - off[k - 1] * c_prime[k - 1];
    c_prime[k] = (k + 1 < m) ? off[k] / denom : 0.0;
    rhs->row(k) = (rhs->row(k) - off[k - 1] * rhs->row(k - 1)) / denom;
  }
  for (int k = m - 2; k >= 0; --k) rhs->row(k) -= c_prime[k] * rhs->row(k + 1);
}

// Position of frame i within the segment of anchors a < b (the trainer's
// convention: by frame index when the segment has no length).
double SegmentT(const std::vector<double>& s, int a, int b, int i) {
  const double length = s[b] - s[a];
  if (length > 0.0) return (s[i] - s[a]) / length;
  return static_cast<double>(i - a) / static_cast<double>(b - a);
}

double FrameResidual(const DescriptorMatrix& z, const std::vector<double>& s, int a, int b, int i) {
  const float t = static_cast<float>(SegmentT(s, a, b, i));
  return static_cast<double>((z.row(i) - (1.0f - t) * z.row(a) - t * z.row(b)).squaredNorm());
}

// R over the frames strictly between anchors a and b, written into `r`;
// returns their sum.
double FillSegmentResiduals(const DescriptorMatrix& z, const std::vector<double>& s, int a, int b,
                            std::vector<double>* r) {
  double sum = 0.0;
  for (int i = a + 1; i < b; ++i) {
    (*r)[i] = FrameResidual(z, s, a, b, i);
    sum += (*r)[i];
  }
  return sum;
}

double SegmentResidualSum(const DescriptorMatrix& z, const std::vector<double>& s, int a, int b) {
  double sum = 0.0;
  for (int i = a + 1; i < b; ++i) sum += FrameResidual(z, s, a, b, i);
  return sum;
}

double MeanOrOne(const std::vector<double>& values) {
  if (values.empty()) return 1.0;
  double sum = 0.0;
  for (double v : values) sum += v;
  const double mean = sum / static_cast<double>(values.size());
  return mean > 0.0 ? mean : 1.0;
}

// The previous interior anchors worth keeping: the `count` whose removal
// would raise the interpolation residual most.
std::vector<int> MostValuableAnchors(const DescriptorMatrix& z, const std::vector<double>& s,
                                     const std::vector<int>& previous, int count) {
  std::vector<std::pair<double, int>> cost;  // (−removal cost, anchor) for a stable sort
  for (size_t k = 1; k + 1 < previous.size(); ++k) {
    const int p = previous[k - 1], a = previous[k], n = previous[k + 1];
    const double merged = SegmentResidualSum(z, s, p, n);
    const double split = SegmentResidualSum(z, s, p, a) + SegmentResidualSum(z, s, a, n);
    cost.emplace_back(-(merged - split), a);
  }
  std::sort(cost.begin(), cost.end());
  std::vector<int> kept;
  for (int k = 0; k < count && k < static_cast<int>(cost.size()); ++k) kept.push_back(cost[k].second);
  return kept;
}

}  // namespace

absl::Status EStepOptions::Validate() const {
  for (const auto& [name, w] : {std::pair{"linearity_weight", linearity_weight},
                                std::pair{"curvature_weight", curvature_weight},
                                std::pair{"robustness_weight", robustness_weight}}) {
    if (!std::isfinite(w) || w < 0.0) {
      return absl::InvalidArgumentError(absl::StrCat("E-step: ", name, " must be finite and ≥ 0"));
    }
  }
  if (linearity_weight == 0.0 && curvature_weight == 0.0) {
    return absl::InvalidArgumentError(
        "E-step: linearity_weight or curvature_weight must be > 0");
  }
  if (anchor_budget != 0 && anchor_budget < 2) {
    return absl::InvalidArgumentError("E-step: anchor_budget must be 0 (none) or ≥ 2");
  }
  if (!std::isfinite(target_mean_residual) || target_mean_residual < 0.0) {
    return absl::InvalidArgumentError("E-step: target_mean_residual must be finite and ≥ 0");
  }
  if (anchor_budget == 0 && target_mean_residual == 0.0) {
    return absl::InvalidArgumentError(
        "E-step: give an anchor_budget or a target_mean_residual");
  }
  if (!(keep_ratio >= 0.0 && keep_ratio <= 1.0)) {
    return absl::InvalidArgumentError("E-step: keep_ratio must be in [0, 1]");
  }
  if (!std::isfinite(min_separation_m) || min_separation_m < 0.0) {
    return absl::InvalidArgumentError("E-step: min_separation_m must be finite and ≥ 0");
  }
  if (!std::isfinite(curvature_window_m) || curvature_window_m <= 0.0) {
    return absl::InvalidArgumentError("E-step: curvature_window_m must be finite and > 0");
  }
  return absl::OkStatus();
}

absl::StatusOr<std::vector<double>> InterpolationResiduals(const DescriptorMatrix& z,
                                                           const std::vector<double>& arc_length_m,
                                                           const std::vector<int>& anchors) {
  FLATVPR_RETURN_IF_ERROR(ValidateFrames(z, arc_length_m));
  FLATVPR_RETURN_IF_ERROR(ValidateAnchors(anchors, static_cast<int>(z.rows())));
  std::vector<double> r(z.rows(), 0.0);
  for (size_t k = 0; k + 1 < anchors.size(); ++k) {
    FillSegmentResiduals(z, arc_length_m, anchors[k], anchors[k + 1], &r);
  }
  return r;
}

absl::StatusOr<std::vector<double>> CurvatureScores(const DescriptorMatrix& z,
                                                    const std::vector<double>& arc_length_m,
                                                    double window_m) {
  FLATVPR_RETURN_IF_ERROR(ValidateFrames(z, arc_length_m));
  if (!std::isfinite(window_m) || window_m <= 0.0) {
    return absl::InvalidArgumentError("E-step: curvature window must be finite and > 0");
  }
  const int n = static_cast<int>(z.rows());
  std::vector<double> c(n, 0.0);
  int lo = 0, hi = 0;  // lo: last frame with s ≤ s_i − h; hi: first with s ≥ s_i + h
  for (int i = 0; i < n; ++i) {
    while (lo + 1 <= i && arc_length_m[lo + 1] <= arc_length_m[i] - window_m) ++lo;
    hi = std::max(hi, i);
    while (hi < n - 1 && arc_length_m[hi] < arc_length_m[i] + window_m) ++hi;
    const double ds = arc_length_m[hi] - arc_length_m[lo];
    if (ds > 0.0) c[i] = static_cast<double>((z.row(hi) - z.row(lo)).norm()) / ds;
  }
  return c;
}

absl::StatusOr<std::vector<double>> AcrossTraversalVariance(
    const DescriptorMatrix& z, const std::vector<DescriptorMatrix>& aligned) {
  for (size_t k = 0; k < aligned.size(); ++k) {
    if (aligned[k].rows() != z.rows() || aligned[k].cols() != z.cols()) {
      return absl::InvalidArgumentError(absl::StrCat("E-step: aligned traversal ", k, " is ",
                                                     aligned[k].rows(), " x ", aligned[k].cols(),
                                                     ", expected ", z.rows(), " x ", z.cols()));
    }
  }
  std::vector<double> v(z.rows(), 0.0);
  if (aligned.empty()) return v;
  const float count = static_cast<float>(aligned.size() + 1);
  for (Eigen::Index i = 0; i < z.rows(); ++i) {
    Eigen::RowVectorXf mean = z.row(i);
    for (const DescriptorMatrix& other : aligned) mean += other.row(i);
    mean /= count;
    double spread = (z.row(i) - mean).squaredNorm();
    for (const DescriptorMatrix& other : aligned) spread += (other.row(i) - mean).squaredNorm();
    v[i] = spread / static_cast<double>(count);
  }
  return v;
}

absl::StatusOr<std::vector<int>> SelectAnchorsEStep(const DescriptorMatrix& z,
                                                    const std::vector<double>& arc_length_m,
                                                    const std::vector<int>& previous_anchors,
                                                    const std::vector<double>& variance,
                                                    const EStepOptions& options) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  FLATVPR_RETURN_IF_ERROR(ValidateFrames(z, arc_length_m));
  const int n = static_cast<int>(z.rows());
  FLATVPR_RETURN_IF_ERROR(ValidateAnchors(previous_anchors, n));
  if (!variance.empty() && static_cast<int>(variance.size()) != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("E-step: ", variance.size(), " variance scores for ", n, " frames"));
  }
  const std::vector<double>& s = arc_length_m;
  const int budget = options.anchor_budget > 0 ? std::min(options.anchor_budget, n) : n;

  // 1. The kept anchors.
  const int interior = static_cast<int>(previous_anchors.size()) - 2;
  const int keep = std::min(static_cast<int>(std::lround(options.keep_ratio * interior)),
                            std::max(0, budget - 2));
  std::set<int> anchors = {0, n - 1};
  for (int a : MostValuableAnchors(z, s, previous_anchors, keep)) anchors.insert(a);

  // The criteria and their normalisers, fixed for the step.
  std::vector<double> r(n, 0.0);
  for (auto it = anchors.begin(); std::next(it) != anchors.end(); ++it) {
    FillSegmentResiduals(z, s, *it, *std::next(it), &r);
  }
  std::vector<double> curvature;
  if (options.curvature_weight > 0.0) {
    FLATVPR_ASSIGN_OR_RETURN(curvature, CurvatureScores(z, s, options.curvature_window_m));
  }
  const bool use_variance = options.robustness_weight > 0.0 && !variance.empty();
  const double r_mean = MeanOrOne(r);
  const double c_mean = MeanOrOne(curvature);
  const double v_mean = use_variance ? MeanOrOne(variance) : 1.0;
  const double route_m = s.back() - s.front();
  const double spacing_ref_m =
      options.anchor_budget > 0 && route_m > 0.0 ? route_m / (options.anchor_budget - 1) : route_m;
  const auto mean_residual = [&r, n] {
    double sum = 0.0;
    for (double v : r) sum += v;
    return sum / n;
  };

  // Per frame: its segment's anchors (left, right).
  std::vector<int> left(n), right(n);
  for (auto it = anchors.begin(); std::next(it) != anchors.end(); ++it) {
    for (int i = *it; i <= *std::next(it); ++i) {
      left[i] = *it;
      right[i] = *std::next(it);
    }
  }

  // 2-3. Greedy additions.
  while (static_cast<int>(anchors.size()) < budget) {
    if (options.target_mean_residual > 0.0 && mean_residual() <= options.target_mean_residual) {
      break;
    }
    int best = -1;
    double best_score = -std::numeric_limits<double>::infinity();
    for (int i = 1; i < n - 1; ++i) {
      if (i == left[i] || i == right[i]) continue;  // an anchor
      if (!(s[i] > s[left[i]] && s[i] < s[right[i]])) continue;
      const double gap_m = std::min(s[i] - s[left[i]], s[right[i]] - s[i]);
      if (gap_m < options.min_separation_m) continue;
      double score = options.linearity_weight * r[i] / r_mean;
      if (!curvature.empty()) {
        score += options.curvature_weight * (curvature[i] / c_mean) *
                 std::min(1.0, spacing_ref_m > 0.0 ? gap_m / spacing_ref_m : 1.0);
      }
      if (use_variance) score -= options.robustness_weight * variance[i] / v_mean;
      if (score > best_score) {
        best_score = score;
        best = i;
      }
    }
    if (best < 0) break;  // nothing eligible
    const int a = left[best], b = right[best];
    anchors.insert(best);
    r[best] = 0.0;
    FillSegmentResiduals(z, s, a, best, &r);
    FillSegmentResiduals(z, s, best, b, &r);
    for (int i = a; i <= best; ++i) right[i] = best;
    for (int i = best; i <= b; ++i) left[i] = best;
    left[best] = best;
    right[best] = best;
  }
  return std::vector<int>(anchors.begin(), anchors.end());
}

double Jaccard(const std::vector<int>& a, const std::vector<int>& b) {
  const std::set<int> sa(a.begin(), a.end()), sb(b.begin(), b.end());
  std::vector<int> common;
  std::set_intersection(sa.begin(), sa.end(), sb.begin(), sb.end(), std::back_inserter(common));
  const size_t together = sa.size() + sb.size() - common.size();
  return together == 0 ? 1.0 : static_cast<double>(common.size()) / static_cast<double>(together);
}

absl::StatusOr<DescriptorMatrix> FitAnchorDescriptors(const DescriptorMatrix& z,
                                                      const std::vector<double>& arc_length_m,
                                                      const std::vector<int>& anchors) {
  FLATVPR_RETURN_IF_ERROR(ValidateFrames(z, arc_length_m));
  const int n = static_cast<int>(z.rows());
  FLATVPR_RETURN_IF_ERROR(ValidateAnchors(anchors, n));
  const int m = static_cast<int>(anchors.size());
  const int dim = static_cast<int>(z.cols());
  NormalEquations eq(m, dim);
  for (int k = 0; k + 1 < m; ++k) {
    const int a = anchors[k], b = anchors[k + 1];
    const int last = (k + 2 == m) ? b : b - 1;  // each frame in exactly one segment
    for (int i = a; i <= last; ++i) {
      eq.AddFrame(k, SegmentT(arc_length_m, a, b, i), z.row(i).cast<double>());
    }
  }
  // M is symmetric positive definite: every anchor's own frame puts 1 on its
  // diagonal.
  SolveTridiagonal(eq.diag, eq.off, &eq.rhs);
  return DescriptorMatrix(eq.rhs.cast<float>());
}

absl::StatusOr<DescriptorMatrix> FitKnotValues(const DescriptorMatrix& z,
                                               const std::vector<double>& arc_length_m,
                                               const std::vector<double>& knots_m,
                                               double smoothness) {
  FLATVPR_RETURN_IF_ERROR(ValidateFrames(z, arc_length_m));
  const int m = static_cast<int>(knots_m.size());
  if (m < 2) return absl::InvalidArgumentError("knot fit: needs at least 2 knots");
  for (int k = 0; k < m; ++k) {
    if (!std::isfinite(knots_m[k]) || (k > 0 && knots_m[k] <= knots_m[k - 1])) {
      return absl::InvalidArgumentError(
          absl::StrCat("knot fit: knot arc lengths must be finite and strictly increasing (knot ",
                       k, ")"));
    }
  }
  if (!(smoothness > 0.0) || !std::isfinite(smoothness)) {
    return absl::InvalidArgumentError(
        absl::StrCat("knot fit: smoothness must be finite and > 0, got ", smoothness));
  }
  const int dim = static_cast<int>(z.cols());
  NormalEquations eq(m, dim);
  int k = 0;
  for (Eigen::Index i = 0; i < z.rows(); ++i) {
    const double s = std::clamp(arc_length_m[i], knots_m.front(), knots_m.back());
    while (k + 2 < m && s >= knots_m[k + 1]) ++k;
    eq.AddFrame(k, (s - knots_m[k]) / (knots_m[k + 1] - knots_m[k]), z.row(i).cast<double>());
  }
  // + smoothness · Σ‖g_{k+1} − g_k‖²: keeps M tridiagonal and positive
  // definite where a knot has no frame nearby.
  for (int j = 0; j + 1 < m; ++j) {
    eq.diag[j] += smoothness;
    eq.diag[j + 1] += smoothness;
    eq.off[j] -= smoothness;
  }
  SolveTridiagonal(eq.diag, eq.off, &eq.rhs);
  return DescriptorMatrix(eq.rhs.cast<float>());
}

absl::StatusOr<SparseMap> BuildAnchorMap(const std::vector<Pose2>& poses,
                                         const DescriptorMatrix& descriptors,
                                         const std::vector<double>& arc_length_m,
                                         const std::vector<int>& anchors,
                                         double polyline_tolerance_m, bool fitted,
                                         FloatStorage storage) {
  FLATVPR_ASSIGN_OR_RETURN(SparseMap sampled,
                           BuildSparseMap(poses, descriptors, anchors, polyline_tolerance_m));
  const bool float16 = storage == FloatStorage::kFloat16;
  if (!fitted && !float16) return sampled;
  DescriptorMatrix values = sampled.anchor_descriptors();
  if (fitted) {
    FLATVPR_ASSIGN_OR_RETURN(values, FitAnchorDescriptors(descriptors, arc_length_m, anchors));
  }
  if (float16) values = values.unaryExpr([](float v) { return RoundTripFloat16(v); }).eval();
  return SparseMap::Create(sampled.anchors(), std::move(values), sampled.polyline());
}

}  // namespace flatvpr::map
