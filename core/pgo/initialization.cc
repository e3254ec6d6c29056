#include "core/pgo/initialization.h"

#include <Eigen/Dense>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <cmath>
#include <queue>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/common/status_macros.h"
#include "core/map/route.h"
#include "core/pgo/se2.h"

namespace flatvpr::pgo {
namespace {

using SparseMatrix = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;
using Triplet = Eigen::Triplet<double, int>;

// Orientation and translation marginal information of an edge: 1/(Ω⁻¹)_θθ
// and ((Ω⁻¹)_tt)⁻¹, falling back to Ω's own blocks when Ω is singular.
struct MarginalInformation {
  double orientation = 0.0;
  Eigen::Matrix2d position;
};

MarginalInformation Marginals(const Eigen::Matrix3d& information) {
  MarginalInformation out;
  const Eigen::LDLT<Eigen::Matrix3d> ldlt(information);
  if (ldlt.isPositive() && ldlt.vectorD().minCoeff() > 0.0) {
    const Eigen::Matrix3d covariance = ldlt.solve(Eigen::Matrix3d::Identity());
    out.orientation = 1.0 / covariance(2, 2);
    out.position = covariance.topLeftCorner<2, 2>().inverse();
  } else {
    out.orientation = information(2, 2);
    out.position = information.topLeftCorner<2, 2>();
  }
  return out;
}

// OK when every node is reachable from node 0 through the edges.
absl::Status CheckConnected(const PoseGraph& graph) {
  const int num_nodes = graph.num_nodes();
  std::vector<std::vector<int>> neighbours(num_nodes);
  for (const PoseGraphEdge& edge : graph.edges) {
    neighbours[edge.from].push_back(edge.to);
    neighbours[edge.to].push_back(edge.from);
  }
  std::vector<bool> reached(num_nodes, false);
  std::queue<int> frontier;
  reached[0] = true;
  frontier.push(0);
  while (!frontier.empty()) {
    const int node = frontier.front();
    frontier.pop();
    for (int other : neighbours[node]) {
      if (!reached[other]) {
        reached[other] = true;
        frontier.push(other);
      }
    }
  }
  for (int i = 0; i < num_nodes; ++i) {
    if (!reached[i]) {
      return absl::InvalidArgumentError(
          absl::StrCat("rotation-first initialization: node ", i, " is not connected to node 0"));
    }
  }
  return absl::OkStatus();
}

// Solves the SPD system given as upper/lower-complete triplets.
absl::StatusOr<Eigen::VectorXd> SolveSpd(int size, const std::vector<Triplet>& triplets,
                                         const Eigen::VectorXd& rhs, absl::string_view what) {
  SparseMatrix matrix(size, size);
  matrix.setFromTriplets(triplets.begin(), triplets.end());
  Eigen::SimplicialLDLT<SparseMatrix> ldlt(matrix);
  if (ldlt.info() != Eigen::Success) {
    return absl::InternalError(
        absl::StrCat("rotation-first initialization: the ", what, " system is singular"));
  }
  return ldlt.solve(rhs);
}

// Chordal relaxation of the orientations: r_i = (cos θ_i, sin θ_i) ∈ R²
// unconstrained, R(θ_b) = R(θ_a) R(θ_z) written linearly as
// r_b − M_z r_a = 0 with M_z = R(θ_z) acting on (c, s), weighted by w,
// r_0 fixed; θ_i = atan2(r_i). No 2π ambiguity.
absl::StatusOr<std::vector<double>> SolveChordalOrientations(
    const PoseGraph& graph, const std::vector<MarginalInformation>& marginals, double theta0_rad) {
  const int num_nodes = graph.num_nodes();
  const int num_free = num_nodes - 1;
  std::vector<double> theta(num_nodes, theta0_rad);
  if (num_free == 0) return theta;
  const Eigen::Vector2d r0(std::cos(theta0_rad), std::sin(theta0_rad));
  std::vector<Triplet> triplets;
  Eigen::VectorXd rhs = Eigen::VectorXd::Zero(2 * num_free);
  for (int i = 0; i < 2 * num_free; ++i) triplets.emplace_back(i, i, 0.0);
  for (int k = 0; k < graph.num_edges(); ++k) {
    const PoseGraphEdge& edge = graph.edges[k];
    const Eigen::Matrix2d M = SE2(0.0, 0.0, edge.measurement.theta_rad).rotation();
    const double w = marginals[k].orientation;
    // w ‖r_b − M r_a‖²: blocks w I (b,b), w MᵀM = w I (a,a), −w M (b,a).
    const int a = edge.from - 1;
    const int b = edge.to - 1;
    for (int r = 0; r < 2; ++r) {
      if (a >= 0) triplets.emplace_back(2 * a + r, 2 * a + r, w);
      if (b >= 0) triplets.emplace_back(2 * b + r, 2 * b + r, w);
      for (int c = 0; c < 2; ++c) {
        if (a >= 0 && b >= 0) {
          triplets.emplace_back(2 * b + r, 2 * a + c, -w * M(r, c));
          triplets.emplace_back(2 * a + c, 2 * b + r, -w * M(r, c));
        }
      }
    }
    if (a < 0 && b >= 0) rhs.segment<2>(2 * b) += w * M * r0;
    if (b < 0 && a >= 0) rhs.segment<2>(2 * a) += w * M.transpose() * r0;
  }
  FLATVPR_ASSIGN_OR_RETURN(const Eigen::VectorXd solution,
                           SolveSpd(2 * num_free, triplets, rhs, "chordal orientation"));
  for (int i = 1; i < num_nodes; ++i) {
    theta[i] = std::atan2(solution(2 * (i - 1) + 1), solution(2 * (i - 1)));
  }
  return theta;
}

}  // namespace

absl::Status InitializeRotationFirst(ResidualConvention convention, PoseGraph* graph) {
  FLATVPR_RETURN_IF_ERROR(ValidatePoseGraph(*graph));
  const int num_nodes = graph->num_nodes();
  const Pose2 origin = graph->poses_initialized ? graph->poses[0] : Pose2{};
  FLATVPR_RETURN_IF_ERROR(CheckConnected(*graph));
  std::vector<MarginalInformation> marginals;
  marginals.reserve(graph->edges.size());
  for (const PoseGraphEdge& edge : graph->edges) marginals.push_back(Marginals(edge.information));

  // 1. Orientations.
  FLATVPR_ASSIGN_OR_RETURN(const std::vector<double> theta,
                           SolveChordalOrientations(*graph, marginals, origin.theta_rad));

  // 2. Positions: unknowns t_1 … t_{N−1} (t_0 fixed), index 2 (i − 1).
  const int num_free = num_nodes - 1;
  std::vector<Eigen::Vector2d> position(num_nodes, Eigen::Vector2d(origin.x_m, origin.y_m));
  if (num_free > 0) {
    std::vector<Triplet> triplets;
    Eigen::VectorXd rhs = Eigen::VectorXd::Zero(2 * num_free);
    for (int i = 0; i < 2 * num_free; ++i) triplets.emplace_back(i, i, 0.0);
    const Eigen::Vector2d t0(origin.x_m, origin.y_m);
    for (size_t k = 0; k < graph->edges.size(); ++k) {
      const PoseGraphEdge& edge = graph->edges[k];
      const SE2 measurement(edge.measurement);
      const Eigen::Matrix2d rotation_a = SE2(0.0, 0.0, theta[edge.from]).rotation();
      Eigen::Matrix2d A;
      Eigen::Vector2d c;
      if (convention == ResidualConvention::kG2o) {
        A = (rotation_a * measurement.rotation()).transpose();
        c = measurement.rotation().transpose() * measurement.translation();
      } else {
        A = rotation_a.transpose();
        c = measurement.translation();
      }
      // (A (t_b − t_a) − c)ᵀ W (…): M = AᵀWA, m = AᵀWc.
      const Eigen::Matrix2d M = A.transpose() * marginals[k].position * A;
      const Eigen::Vector2d m = A.transpose() * marginals[k].position * c;
      const int a = edge.from - 1;
      const int b = edge.to - 1;
      for (int r = 0; r < 2; ++r) {
        for (int s = 0; s < 2; ++s) {
          if (a >= 0) triplets.emplace_back(2 * a + r, 2 * a + s, M(r, s));
          if (b >= 0) triplets.emplace_back(2 * b + r, 2 * b + s, M(r, s));
          if (a >= 0 && b >= 0) {
            triplets.emplace_back(2 * a + r, 2 * b + s, -M(r, s));
            triplets.emplace_back(2 * b + r, 2 * a + s, -M(r, s));
          }
        }
      }
      // Gradient terms: ∂/∂t_b = M (t_b − t_a) − m, ∂/∂t_a = −(…).
      if (b >= 0)
        rhs.segment<2>(2 * b) += m + (a < 0 ? Eigen::Vector2d(M * t0) : Eigen::Vector2d::Zero());
      if (a >= 0)
        rhs.segment<2>(2 * a) -= m - (b < 0 ? Eigen::Vector2d(M * t0) : Eigen::Vector2d::Zero());
    }
    FLATVPR_ASSIGN_OR_RETURN(const Eigen::VectorXd solution,
                             SolveSpd(2 * num_free, triplets, rhs, "position"));
    for (int i = 1; i < num_nodes; ++i) position[i] = solution.segment<2>(2 * (i - 1));
  }

  for (int i = 0; i < num_nodes; ++i) {
    graph->poses[i] = Pose2{position[i].x(), position[i].y(), map::NormalizeAngle(theta[i])};
  }
  graph->poses[0] = origin;
  graph->poses_initialized = true;
  return absl::OkStatus();
}

}  // namespace flatvpr::pgo
