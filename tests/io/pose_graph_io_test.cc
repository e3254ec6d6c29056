#include "core/io/pose_graph_io.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

#include "core/io/binary_file.h"
#include "gtest/gtest.h"

namespace flatvpr::io {
namespace {

constexpr char kG2oText[] =
    "# a comment\n"
    "VERTEX_SE2 10 0 0 0\n"
    "VERTEX_SE2 11 1.0 0.5 0.25\n"
    "VERTEX_SE2 12 2.0 1.0 -3.0\n"
    "\n"
    "FIX 10\n"
    "EDGE_SE2 10 11 1.0 0.5 0.25 100 1 2 200 3 300\n"
    "EDGE_SE2 12 10 -2.0 -1.0 3.0 10 0 0 10 0 20\n";

TEST(ParseG2o, ReadsVerticesEdgesFullInformationAndFix) {
  absl::StatusOr<pgo::PoseGraph> graph = ParseG2o(kG2oText, "test.g2o");
  ASSERT_TRUE(graph.ok()) << graph.status();
  EXPECT_TRUE(graph->poses_initialized);
  ASSERT_EQ(graph->num_nodes(), 3);
  EXPECT_EQ(graph->node_ids, (std::vector<int64_t>{10, 11, 12}));
  EXPECT_EQ(graph->poses[1].y_m, 0.5);
  EXPECT_EQ(graph->poses[2].theta_rad, -3.0);
  EXPECT_EQ(graph->fixed_nodes, (std::vector<int>{0}));
  ASSERT_EQ(graph->num_edges(), 2);
  const pgo::PoseGraphEdge& edge = graph->edges[0];
  EXPECT_EQ(edge.from, 0);
  EXPECT_EQ(edge.to, 1);
  EXPECT_EQ(edge.edge_class, pgo::EdgeClass::kOdometry);
  Eigen::Matrix3d expected;
  expected << 100, 1, 2, 1, 200, 3, 2, 3, 300;  // I11 I12 I13 I22 I23 I33
  EXPECT_EQ(edge.information, expected);
  EXPECT_EQ(graph->edges[1].from, 2);
  EXPECT_EQ(graph->edges[1].to, 0);
  EXPECT_EQ(graph->edges[1].edge_class, pgo::EdgeClass::kLoop);
}

TEST(ParseToro, UsesToroInformationOrder) {
  absl::StatusOr<pgo::PoseGraph> graph = ParseToro(
      "VERTEX2 0 0 0 0\nVERTEX2 1 1 0 0\nEDGE2 0 1 1 0 0 100 1 200 300 2 3\n", "test.graph");
  ASSERT_TRUE(graph.ok()) << graph.status();
  Eigen::Matrix3d expected;
  expected << 100, 1, 2, 1, 200, 3, 2, 3, 300;  // I11 I12 I22 I33 I13 I23
  EXPECT_EQ(graph->edges[0].information, expected);
}

TEST(ParseG2o, WithoutVerticesLeavesPosesUninitializedOnePerEdgeEndpoint) {
  absl::StatusOr<pgo::PoseGraph> graph =
      ParseG2o("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n", "edges.g2o");
  ASSERT_TRUE(graph.ok()) << graph.status();
  EXPECT_FALSE(graph->poses_initialized);
  EXPECT_EQ(graph->num_nodes(), 3);
  ASSERT_TRUE(pgo::InitializeFromOdometry(&*graph).ok());
  EXPECT_NEAR(graph->poses[2].x_m, 2.0, 1e-15);
}

void ExpectInvalidAtLine(const absl::Status& status, absl::string_view line) {
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << status;
  EXPECT_NE(status.message().find(line), absl::string_view::npos) << status;
}

TEST(ParseG2o, MalformedLinesAreInvalidArgumentNamingTheLine) {
  const std::string vertices = "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\n";
  ExpectInvalidAtLine(ParseG2o(vertices + "EDGE_SE2 0 1 1 0 0 1 0 0 1 0\n", "f").status(),
                      "line 3");
  ExpectInvalidAtLine(ParseG2o(vertices + "EDGE_SE2 0 1 1 0 x 1 0 0 1 0 1\n", "f").status(),
                      "line 3");
  ExpectInvalidAtLine(ParseG2o(vertices + "EDGE_SE2 0 1 1 0 nan 1 0 0 1 0 1\n", "f").status(),
                      "line 3");
  ExpectInvalidAtLine(ParseG2o("VERTEX_SE2 0.5 0 0 0\n", "f").status(), "line 1");
  ExpectInvalidAtLine(ParseG2o("VERTEX_SE2 0 0 0\n", "f").status(), "line 1");
  ExpectInvalidAtLine(ParseG2o(vertices + "VERTEX_SE2 1 2 0 0\n", "f").status(), "line 3");
  ExpectInvalidAtLine(ParseG2o(vertices + "EDGE_SE2 0 0 1 0 0 1 0 0 1 0 1\n", "f").status(),
                      "line 3");
  // An edge to a vertex the file does not have.
  ExpectInvalidAtLine(ParseG2o(vertices + "\nEDGE_SE2 0 7 1 0 0 1 0 0 1 0 1\n", "f").status(),
                      "line 4");
  ExpectInvalidAtLine(ParseG2o(vertices + "FIX 9\n", "f").status(), "line 3");
  // Other tags are rejected, not skipped.
  const absl::Status landmark = ParseG2o(vertices + "LANDMARK2 3 1 2\n", "f").status();
  ExpectInvalidAtLine(landmark, "line 3");
  EXPECT_NE(landmark.message().find("LANDMARK2"), absl::string_view::npos) << landmark;
  ExpectInvalidAtLine(ParseToro("VERTEX2 0 0 0 0\nFIX 0\n", "t").status(), "line 2");
  EXPECT_EQ(ParseG2o("# nothing\n", "f").status().code(), absl::StatusCode::kInvalidArgument);
}

TEST(FormatG2o, RoundTripsBitIdentically) {
  absl::StatusOr<pgo::PoseGraph> graph = ParseG2o(kG2oText, "test.g2o");
  ASSERT_TRUE(graph.ok());
  graph->poses[1].x_m = 0.1 + 0.2;  // not a short decimal
  graph->edges[0].information(0, 1) = graph->edges[0].information(1, 0) = 1.0 / 3.0;
  for (const bool toro : {false, true}) {
    const std::string text = toro ? FormatToro(*graph) : FormatG2o(*graph);
    absl::StatusOr<pgo::PoseGraph> back = toro ? ParseToro(text, "t") : ParseG2o(text, "t");
    ASSERT_TRUE(back.ok()) << back.status() << "\n" << text;
    EXPECT_EQ(back->node_ids, graph->node_ids);
    EXPECT_EQ(back->poses[1].x_m, graph->poses[1].x_m);
    EXPECT_EQ(back->poses[2].theta_rad, graph->poses[2].theta_rad);
    EXPECT_EQ(back->fixed_nodes, toro ? std::vector<int>{} : graph->fixed_nodes);
    ASSERT_EQ(back->num_edges(), graph->num_edges());
    for (int k = 0; k < graph->num_edges(); ++k) {
      EXPECT_EQ(back->edges[k].from, graph->edges[k].from);
      EXPECT_EQ(back->edges[k].to, graph->edges[k].to);
      EXPECT_EQ(back->edges[k].measurement.theta_rad, graph->edges[k].measurement.theta_rad);
      EXPECT_EQ(back->edges[k].information, graph->edges[k].information);
    }
  }
}

TEST(WriteG2o, WritesAFileThatReadsBack) {
  const std::string path =
      (std::filesystem::temp_directory_path() / "flatvpr_pose_graph_io_test.g2o").string();
  absl::StatusOr<pgo::PoseGraph> graph = ParseG2o(kG2oText, "test.g2o");
  ASSERT_TRUE(graph.ok());
  ASSERT_TRUE(WriteG2o(path, *graph).ok());
  absl::StatusOr<pgo::PoseGraph> back = ReadG2o(path);
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->num_edges(), 2);
  std::filesystem::remove(path);
  EXPECT_EQ(ReadG2o(path).status().code(), absl::StatusCode::kNotFound);
}

TEST(FormatTumTrajectory, WritesPlanarPosesAsQuaternionsAboutZ) {
  const std::string text =
      FormatTumTrajectory({}, {Pose2{1.0, 2.0, 0.0}, Pose2{3.0, 4.0, M_PI / 2}});
  // Line 2: t = 1, q = (0, 0, sin π/4, cos π/4).
  const std::string second = text.substr(text.find('\n') + 1);
  double t, x, y, z, qx, qy, qz, qw;
  ASSERT_EQ(std::sscanf(second.c_str(), "%lf %lf %lf %lf %lf %lf %lf %lf", &t, &x, &y, &z, &qx, &qy,
                        &qz, &qw),
            8);
  EXPECT_EQ(t, 1.0);
  EXPECT_EQ(x, 3.0);
  EXPECT_EQ(y, 4.0);
  EXPECT_EQ(z, 0.0);
  EXPECT_EQ(qx, 0.0);
  EXPECT_NEAR(qz, std::sqrt(0.5), 1e-15);
  EXPECT_NEAR(qw, std::sqrt(0.5), 1e-15);
  EXPECT_EQ(text.substr(0, text.find('\n')), "0 1 2 0 0 0 0 1");
  EXPECT_EQ(WriteTumTrajectory("/tmp/unused.tum", {1.0}, {Pose2{}, Pose2{}}).code(),
            absl::StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace flatvpr::io
