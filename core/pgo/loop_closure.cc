#include "core/pgo/loop_closure.h"

#include <cmath>
#include <cstdlib>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/pgo/se2.h"

namespace flatvpr::pgo {

absl::Status LoopClosureGateOptions::Validate() const {
  if (!(std::isfinite(chi2_threshold) && chi2_threshold > 0.0)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "loop closure gate: chi2_threshold must be finite and > 0, got ", chi2_threshold));
  }
  if (min_index_separation < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "loop closure gate: min_index_separation must be >= 1, got ", min_index_separation));
  }
  return absl::OkStatus();
}

absl::StatusOr<LoopClosureVerification> VerifyAndAddLoopClosures(
    const std::vector<LoopClosureCandidate>& candidates, const LoopClosureGateOptions& options,
    PoseGraph* graph) {
  FLATVPR_RETURN_IF_ERROR(options.Validate());
  FLATVPR_RETURN_IF_ERROR(ValidatePoseGraph(*graph));
  if (!graph->poses_initialized) {
    return absl::InvalidArgumentError("loop closure gate: poses are not initialized");
  }
  // Validate all candidates first, so that an error adds nothing.
  PoseGraph probe;
  probe.poses = graph->poses;
  for (size_t k = 0; k < candidates.size(); ++k) {
    const LoopClosureCandidate& candidate = candidates[k];
    probe.edges = {PoseGraphEdge{candidate.from, candidate.to, candidate.measurement,
                                 candidate.information, EdgeClass::kLoop}};
    const absl::Status status = ValidatePoseGraph(probe);
    if (!status.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("loop closure candidate ", k, ": ", status.message()));
    }
  }
  LoopClosureVerification result;
  result.chi2.reserve(candidates.size());
  result.accepted.reserve(candidates.size());
  for (const LoopClosureCandidate& candidate : candidates) {
    const Eigen::Vector3d e =
        GeometricResidual(options.convention, SE2(graph->poses[candidate.from]),
                          SE2(graph->poses[candidate.to]), SE2(candidate.measurement));
    const double chi2 = e.dot(candidate.information * e);
    const bool accepted = chi2 <= options.chi2_threshold &&
                          std::abs(candidate.to - candidate.from) >= options.min_index_separation;
    result.chi2.push_back(chi2);
    result.accepted.push_back(accepted);
    if (accepted) {
      graph->edges.push_back(PoseGraphEdge{candidate.from, candidate.to, candidate.measurement,
                                           candidate.information, EdgeClass::kLoop});
      ++result.num_added;
    }
  }
  return result;
}

}  // namespace flatvpr::pgo
