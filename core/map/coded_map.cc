#include "core/map/coded_map.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/map/anchor_selection.h"

namespace flatvpr::map {

absl::StatusOr<std::vector<double>> KnotArcLengths(double start_m, double end_m,
                                                   double spacing_m) {
  if (!std::isfinite(spacing_m) || spacing_m <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("knot spacing must be finite and > 0, got ", spacing_m));
  }
  if (!std::isfinite(start_m) || !std::isfinite(end_m) || !(end_m > start_m)) {
    return absl::InvalidArgumentError(
        absl::StrCat("knots need an extent, got [", start_m, ", ", end_m, "] m"));
  }
  std::vector<double> knots;
  for (int64_t k = 0;; ++k) {
    const double s = start_m + static_cast<double>(k) * spacing_m;
    if (k > 0 && s >= end_m - 0.5 * spacing_m) break;
    knots.push_back(s);
  }
  knots.push_back(end_m);
  return knots;
}

absl::StatusOr<DescriptorMatrix> KnotResiduals(const DescriptorMatrix& frames,
                                               const std::vector<double>& frame_arc_length_m,
                                               const std::vector<double>& knots_m,
                                               const SparseMap* coarse) {
  FLATVPR_ASSIGN_OR_RETURN(DescriptorMatrix values,
                           FitKnotValues(frames, frame_arc_length_m, knots_m));
  if (coarse == nullptr) return values;
  if (coarse->descriptor_dim() != values.cols()) {
    return absl::InvalidArgumentError(
        absl::StrCat("knot residuals: the coarse map has dimension ", coarse->descriptor_dim(),
                     ", the frames ", values.cols()));
  }
  return DescriptorMatrix(values - coarse->ReconstructAt(knots_m));
}

absl::StatusOr<CodedKnots> EncodeKnots(const DescriptorMatrix& residuals, double spacing_m,
                                       const ProductQuantizer& pq) {
  if (!std::isfinite(spacing_m) || spacing_m <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("knot spacing must be finite and > 0, got ", spacing_m));
  }
  CodedKnots knots;
  knots.spacing_m = spacing_m;
  FLATVPR_ASSIGN_OR_RETURN(knots.codes, pq.Encode(residuals));
  return knots;
}

absl::StatusOr<SparseMap> DecodeKnots(const Route& polyline, const SparseMap* coarse,
                                      const CodedKnots& knots, const ProductQuantizer& pq) {
  // Guard before listing the knots: the polyline and the spacing come from a
  // file, and must not imply more knots than there are codes (KnotArcLengths
  // lists about extent / spacing + 1 of them).
  const double coded_knots =
      static_cast<double>(knots.codes.size() / static_cast<size_t>(pq.code_bytes()));
  const double extent_m = polyline.end_arc_length_m() - polyline.start_arc_length_m();
  if (!(extent_m / knots.spacing_m <= coded_knots + 1.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "coded knots: ", coded_knots, " knots cannot cover ", extent_m, " m of route every ",
        knots.spacing_m, " m"));
  }
  FLATVPR_ASSIGN_OR_RETURN(std::vector<double> knots_m,
                           KnotArcLengths(polyline.start_arc_length_m(),
                                          polyline.end_arc_length_m(), knots.spacing_m));
  if (knots.codes.size() != knots_m.size() * static_cast<size_t>(pq.code_bytes())) {
    return absl::InvalidArgumentError(absl::StrCat(
        "coded knots: ", knots.codes.size(), " code bytes for ", knots_m.size(), " knots of ",
        pq.code_bytes(), " bytes"));
  }
  if (coarse != nullptr && coarse->descriptor_dim() != pq.dim()) {
    return absl::InvalidArgumentError(
        absl::StrCat("coded knots: the coarse map has dimension ", coarse->descriptor_dim(),
                     ", the quantizer ", pq.dim()));
  }
  FLATVPR_ASSIGN_OR_RETURN(DescriptorMatrix values, pq.Decode(knots.codes));
  if (coarse != nullptr) values += coarse->ReconstructAt(knots_m);
  std::vector<Anchor> anchors;
  anchors.reserve(knots_m.size());
  for (const double s : knots_m) anchors.push_back({-1, polyline.PoseAtArcLength(s), s});
  return SparseMap::Create(std::move(anchors), std::move(values), polyline);
}

absl::StatusOr<ProductQuantizer> TrainKnotCodebook(const std::vector<KnotTrainingSession>& sessions,
                                                   double spacing_m,
                                                   const ProductQuantizerOptions& options) {
  if (sessions.empty()) return absl::InvalidArgumentError("a knot codebook needs a session");
  if (!std::isfinite(spacing_m) || spacing_m <= 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("knot spacing must be finite and > 0, got ", spacing_m));
  }
  const int phases = std::clamp(static_cast<int>(std::lround(spacing_m)), 1, 8);
  std::vector<DescriptorMatrix> parts;
  Eigen::Index rows = 0;
  for (const KnotTrainingSession& session : sessions) {
    if (session.frames == nullptr || session.frame_arc_length_m == nullptr ||
        session.frame_arc_length_m->empty()) {
      return absl::InvalidArgumentError("a knot training session without frames");
    }
    const std::vector<double>& arc = *session.frame_arc_length_m;
    for (int p = 0; p < phases; ++p) {
      const double offset = spacing_m * p / phases;
      if (arc.front() + offset >= arc.back()) break;
      FLATVPR_ASSIGN_OR_RETURN(std::vector<double> knots,
                               KnotArcLengths(arc.front() + offset, arc.back(), spacing_m));
      FLATVPR_ASSIGN_OR_RETURN(DescriptorMatrix r,
                               KnotResiduals(*session.frames, arc, knots, session.coarse));
      rows += r.rows();
      parts.push_back(std::move(r));
    }
  }
  if (parts.empty()) return absl::InvalidArgumentError("the knot training sessions have no length");
  DescriptorMatrix all(rows, parts.front().cols());
  Eigen::Index at = 0;
  for (const DescriptorMatrix& part : parts) {
    if (part.cols() != all.cols()) {
      return absl::InvalidArgumentError("knot training sessions of different dimensions");
    }
    all.middleRows(at, part.rows()) = part;
    at += part.rows();
  }
  return ProductQuantizer::Train(all, options);
}

int64_t CodedKnotsBytes(const CodedKnots& knots) {
  return static_cast<int64_t>(knots.codes.size()) + static_cast<int64_t>(sizeof(double));
}

}  // namespace flatvpr::map
