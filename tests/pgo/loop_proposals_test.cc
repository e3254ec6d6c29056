// Loop-closure proposals on the synthetic world: a session queried against a
// map of itself finds true revisits and never proposes temporal neighbours;
// verified proposals join the odometry graph as loop edges with their Ω.
#include "core/pgo/loop_proposals.h"

#include <cmath>
#include <iostream>

#include "core/map/anchors.h"
#include "core/map/route.h"
#include "core/map/sparse_map.h"
#include "core/pgo/pose_graph_solver.h"
#include "core/pgo/trajectory_error.h"
#include "core/sim/world.h"
#include "gtest/gtest.h"

namespace flatvpr::pgo {
namespace {

constexpr double kTrueRevisitM = 10.0;  // a proposal is true when its frames are this close

struct Fixture {
  sim::World world;
  std::vector<double> odometry_arc_m;  // frame k's arc length by its odometry
  std::optional<query::PlaceSearcher> searcher;
};

const Fixture& SharedFixture() {
  static const Fixture* fixture = [] {
    auto* f = new Fixture;
    sim::WorldOptions options;
    options.route_length_m = 3000.0;
    options.num_sessions = 1;
    options.num_sessions_with_gap = 0;
    absl::StatusOr<sim::World> world = sim::GenerateWorld(options);
    EXPECT_TRUE(world.ok()) << world.status();
    f->world = *std::move(world);
    const Session& session = f->world.sessions[0];
    f->odometry_arc_m.assign(session.num_frames(), 0.0);
    for (int k = 1; k < session.num_frames(); ++k) {
      f->odometry_arc_m[k] = f->odometry_arc_m[k - 1] +
                             std::hypot(session.odometry[k].x_m, session.odometry[k].y_m);
    }
    // A map of the session itself: uniform 100 m anchors, raw descriptors
    // (identity adapter).
    const std::vector<double> arc = map::ArcLengths(session.poses);
    absl::StatusOr<std::vector<int>> anchors = map::SelectUniformAnchors(arc, 100.0);
    EXPECT_TRUE(anchors.ok()) << anchors.status();
    absl::StatusOr<map::SparseMap> sparse =
        map::BuildSparseMap(session.poses, session.descriptors, *anchors, 0.25);
    EXPECT_TRUE(sparse.ok()) << sparse.status();
    query::PlaceSearchOptions search;
    search.mode = query::SearchMode::kSegment;
    absl::StatusOr<query::PlaceSearcher> searcher =
        query::PlaceSearcher::Create(*std::move(sparse), search);
    EXPECT_TRUE(searcher.ok()) << searcher.status();
    f->searcher.emplace(*std::move(searcher));
    return f;
  }();
  return *fixture;
}

double TrueDistance(const Session& session, int a, int b) {
  return std::hypot(session.poses[a].x_m - session.poses[b].x_m,
                    session.poses[a].y_m - session.poses[b].y_m);
}

// The odometry chain of `session`, with the world's noise model as Ω.
PoseGraph OdometryGraph(const Session& session) {
  PoseGraph graph;
  graph.poses.assign(session.num_frames(), Pose2{});
  graph.poses[0] = session.poses[0];
  for (int k = 1; k < session.num_frames(); ++k) {
    const double d = std::max(std::hypot(session.odometry[k].x_m, session.odometry[k].y_m), 0.01);
    const double sigma_t = 0.02, sigma_theta = 0.5 * M_PI / 180.0;
    const Eigen::Matrix3d information =
        Eigen::Vector3d(1.0 / (sigma_t * sigma_t * d), 1.0 / (sigma_t * sigma_t * d),
                        1.0 / (sigma_theta * sigma_theta * d))
            .asDiagonal();
    graph.edges.push_back(
        PoseGraphEdge{k - 1, k, session.odometry[k], information, EdgeClass::kOdometry});
  }
  EXPECT_TRUE(InitializeFromOdometry(&graph).ok());
  return graph;
}

TEST(ProposeLoopClosures, FindsTrueRevisitsAndNeverProposesTemporalNeighbours) {
  const Fixture& f = SharedFixture();
  const Session& session = f.world.sessions[0];
  std::cout << "revisited_fraction " << f.world.revisited_fraction << ", frames "
            << session.num_frames() << "\n";
  ASSERT_GT(f.world.revisited_fraction, 0.0);  // the route does revisit places

  const LoopProposalOptions options;
  absl::StatusOr<LoopProposalResult> result =
      ProposeLoopClosures(*f.searcher, session.descriptors, f.odometry_arc_m, options);
  ASSERT_TRUE(result.ok()) << result.status();
  EXPECT_EQ(result->num_queries, session.num_frames());

  int num_true = 0;
  for (const LoopProposal& proposal : result->proposals) {
    const int j = proposal.candidate.from, i = proposal.candidate.to;
    EXPECT_LT(j, i);
    EXPECT_GE(i - j, options.min_frame_separation);
    EXPECT_GE(f.odometry_arc_m[i] - f.odometry_arc_m[j], options.min_arc_separation_m);
    if (TrueDistance(session, i, j) <= kTrueRevisitM) ++num_true;
  }
  // Frames that truly revisit an earlier stretch (≥ 100 m of arc before,
  // within 5 m), and how many of them got a true proposal.
  int num_revisit_frames = 0;
  const std::vector<double> arc = map::ArcLengths(session.poses);
  for (int i = 0; i < session.num_frames(); ++i) {
    for (int j = 0; j < i && arc[j] <= arc[i] - 100.0; ++j) {
      if (TrueDistance(session, i, j) <= 5.0) {
        ++num_revisit_frames;
        break;
      }
    }
  }
  int num_same_direction = 0;
  for (int i = 0; i < session.num_frames(); ++i) {
    for (int j = 0; j < i && arc[j] <= arc[i] - 100.0; ++j) {
      const double dtheta = std::remainder(session.poses[i].theta_rad - session.poses[j].theta_rad, 2 * M_PI);
      if (TrueDistance(session, i, j) <= 5.0 && std::abs(dtheta) < 0.5) {
        ++num_same_direction;
        break;
      }
    }
  }
  std::cout << "same-direction revisit frames " << num_same_direction << "\n";
  const int num_proposed = static_cast<int>(result->proposals.size());
  std::cout << "proposed " << num_proposed << ", true " << num_true << ", inconsistent " << result->num_inconsistent_rejected << ", revisit frames "
            << num_revisit_frames << ", temporal places dropped " << result->num_temporal_rejected
            << ", indistinct " << result->num_indistinct_rejected << "\n";
  ASSERT_GT(num_revisit_frames, 0);
  EXPECT_GT(num_true, 0);
  // The own place is among the top k for (almost) every frame.
  EXPECT_GE(result->num_temporal_rejected, result->num_queries);
}

TEST(ProposeLoopClosures, ZeroExclusionWouldProposeNeighboursButDefaultsDoNot) {
  const Fixture& f = SharedFixture();
  const Session& session = f.world.sessions[0];
  LoopProposalOptions options;
  options.min_arc_separation_m = 0.0;
  options.min_frame_separation = 1;
  absl::StatusOr<LoopProposalResult> loose =
      ProposeLoopClosures(*f.searcher, session.descriptors, f.odometry_arc_m, options);
  ASSERT_TRUE(loose.ok()) << loose.status();
  int num_neighbours = 0;
  for (const LoopProposal& proposal : loose->proposals) {
    if (proposal.candidate.to - proposal.candidate.from < 100) ++num_neighbours;
  }
  std::cout << "without exclusion: " << loose->proposals.size() << " proposals, "
            << num_neighbours << " of them < 100 frames apart\n";
  EXPECT_GT(num_neighbours, 0);
}

TEST(ProposeAndVerifyLoopClosures, AddsAcceptedProposalsAsLoopEdgesWithTheirInformation) {
  const Fixture& f = SharedFixture();
  const Session& session = f.world.sessions[0];
  PoseGraph graph = OdometryGraph(session);
  const int num_odometry_edges = graph.num_edges();
  absl::StatusOr<TrajectoryError> before =
      AbsoluteTrajectoryError(graph.poses, session.poses, TrajectoryAlignment::kRigid);
  ASSERT_TRUE(before.ok());

  absl::StatusOr<LoopProposalVerification> verified = ProposeAndVerifyLoopClosures(
      *f.searcher, session.descriptors, f.odometry_arc_m, LoopProposalOptions{}, &graph);
  ASSERT_TRUE(verified.ok()) << verified.status();
  const int num_added = verified->verification.num_added;
  EXPECT_EQ(graph.num_edges(), num_odometry_edges + num_added);
  int num_true_added = 0;
  for (size_t k = 0; k < verified->proposals.proposals.size(); ++k) {
    if (!verified->verification.accepted[k]) continue;
    const LoopClosureCandidate& c = verified->proposals.proposals[k].candidate;
    if (TrueDistance(session, c.from, c.to) <= kTrueRevisitM) ++num_true_added;
  }
  for (int e = num_odometry_edges; e < graph.num_edges(); ++e) {
    EXPECT_EQ(graph.edges[e].edge_class, EdgeClass::kLoop);
    EXPECT_DOUBLE_EQ(graph.edges[e].information(0, 0), 1.0 / 9.0);  // σ_along = 3 m
  }

  PoseGraphSolverOptions solver;
  solver.max_iterations = 30;
  absl::StatusOr<PoseGraphSummary> summary = SolvePoseGraph(solver, &graph);
  ASSERT_TRUE(summary.ok()) << summary.status();
  absl::StatusOr<TrajectoryError> after =
      AbsoluteTrajectoryError(graph.poses, session.poses, TrajectoryAlignment::kRigid);
  ASSERT_TRUE(after.ok());
  std::cout << "added " << num_added << " (" << num_true_added << " true) of "
            << verified->proposals.proposals.size() << "; " << summary->BriefReport()
            << "\nATE mean " << before->mean_m << " -> " << after->mean_m << " m, max "
            << before->max_m << " -> " << after->max_m << " m\n";
  EXPECT_GT(num_added, 0);
  EXPECT_TRUE(std::isfinite(after->mean_m));
  // Measured (issue 5 report): on RAW descriptors (identity adapter) the
  // segment-mode proposals are mostly false (8 true of 471 proposed, 4 of
  // 155 accepted by the drift-widened gate) and the ATE grows, 59.4 → 68.7 m
  // mean. Not asserted either way: this test pins the mechanics (edges,
  // classes, information), the numbers are printed.
}

TEST(LoopProposalOptions, ValidateNamesTheBadField) {
  LoopProposalOptions options;
  EXPECT_TRUE(options.Validate().ok());
  options.places_per_query = 0;
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
  options = {};
  options.sigma_lateral_m = -1.0;
  EXPECT_NE(options.Validate().message().find("sigma_lateral_m"), std::string::npos);
  options = {};
  options.min_arc_separation_m = std::nan("");
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
}

TEST(ProposeLoopClosures, RejectsMismatchedSizesAndDecreasingArcLengths) {
  const Fixture& f = SharedFixture();
  const Session& session = f.world.sessions[0];
  std::vector<double> short_arc(f.odometry_arc_m.begin(), f.odometry_arc_m.end() - 1);
  EXPECT_EQ(ProposeLoopClosures(*f.searcher, session.descriptors, short_arc, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
  std::vector<double> decreasing = f.odometry_arc_m;
  decreasing[10] = decreasing[9] - 1.0;
  EXPECT_EQ(ProposeLoopClosures(*f.searcher, session.descriptors, decreasing, {}).status().code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::pgo
