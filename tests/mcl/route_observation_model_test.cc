#include "core/mcl/route_observation_model.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "tests/mcl/test_route.h"

namespace flatvpr::mcl {
namespace {

using testing::MakeThreeLegMap;

RouteObservationModel MakeModel(const map::SparseMap& map,
                                const RouteObservationModelOptions& options = {}) {
  absl::StatusOr<RouteObservationModel> model = RouteObservationModel::Create(map, options);
  EXPECT_TRUE(model.ok()) << model.status();
  return *std::move(model);
}

Eigen::VectorXf RandomObservation(int dim, uint32_t seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> normal;
  Eigen::VectorXf q(dim);
  for (int i = 0; i < dim; ++i) q[i] = normal(rng);
  return q.normalized();
}

// True when central differences with step h around x see one smooth piece:
// the same polyline segment, an interior projection, and one anchor segment.
bool SmoothAround(const RouteObservationModel& model, const Eigen::Vector2d& x, double h) {
  const RouteProjection centre = model.Project(x);
  if (centre.u < 1e-3 || centre.u > 1.0 - 1e-3) return false;
  for (const Eigen::Vector2d& offset : {Eigen::Vector2d(h, 0), Eigen::Vector2d(-h, 0),
                                        Eigen::Vector2d(0, h), Eigen::Vector2d(0, -h)}) {
    if (model.Project(x + offset).polyline_segment != centre.polyline_segment) return false;
  }
  const auto& anchors = model.map().anchors();
  for (const map::Anchor& anchor : anchors) {
    if (std::abs(anchor.arc_length_m - centre.arc_length_m) < 1e-2) return false;
  }
  return true;
}

TEST(RouteObservationModelOptions, ValidateNamesTheBadField) {
  RouteObservationModelOptions options;
  EXPECT_TRUE(options.Validate().ok());
  options.grid_cell_m = 0.0;
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(options.Validate().message().find("grid_cell_m"), std::string::npos);
  options = {};
  options.grid_padding_m = -1.0;
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
  options = {};
  options.grid_padding_m = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
  options = {};
  options.max_grid_cells = 0;
  EXPECT_EQ(options.Validate().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(RouteObservationModel::Create(MakeThreeLegMap(4, 1), options).status().code(),
            absl::StatusCode::kInvalidArgument);
}

TEST(RouteObservationModel, ProjectsOntoTheNearestLegWithItsArcLength) {
  const RouteObservationModel model = MakeModel(MakeThreeLegMap(8, 1));
  // Beside the first leg.
  RouteProjection p = model.Project({100.0, 5.0});
  EXPECT_EQ(p.polyline_segment, 0);
  EXPECT_NEAR(p.arc_length_m, 100.0, 1e-12);
  EXPECT_NEAR(p.distance_m, 5.0, 1e-12);
  EXPECT_NEAR(p.arc_length_gradient.x(), 1.0, 1e-12);
  EXPECT_NEAR(p.arc_length_gradient.y(), 0.0, 1e-12);
  // Right of the second leg: s = 200 + 50.
  p = model.Project({210.0, 50.0});
  EXPECT_EQ(p.polyline_segment, 1);
  EXPECT_NEAR(p.arc_length_m, 250.0, 1e-12);
  EXPECT_NEAR(p.distance_m, 10.0, 1e-12);
  EXPECT_NEAR(p.arc_length_gradient.x(), 0.0, 1e-12);
  EXPECT_NEAR(p.arc_length_gradient.y(), 1.0, 1e-12);
  // Third leg runs towards −x: s = 350 + (200 − 120).
  p = model.Project({120.0, 140.0});
  EXPECT_EQ(p.polyline_segment, 2);
  EXPECT_NEAR(p.arc_length_m, 430.0, 1e-12);
  EXPECT_NEAR(p.arc_length_gradient.x(), -1.0, 1e-12);
  // Beyond the outer corner (210, −10): the vertex, s constant, no gradient.
  p = model.Project({210.0, -10.0});
  EXPECT_NEAR(p.arc_length_m, 200.0, 1e-12);
  EXPECT_NEAR(p.distance_m, std::sqrt(200.0), 1e-12);
  EXPECT_EQ(p.arc_length_gradient, Eigen::Vector2d::Zero());
  // Before the start: clamped to s = 0.
  p = model.Project({-30.0, 0.0});
  EXPECT_NEAR(p.arc_length_m, 0.0, 1e-12);
  EXPECT_EQ(p.arc_length_gradient, Eigen::Vector2d::Zero());
}

TEST(RouteObservationModel, ArcLengthGradientCarriesTheArcLengthPerMetreOfThePolyline) {
  // Vertices keep 1.25× their geometric arc lengths (a simplified route):
  // ds/dx = (Δs/‖e‖²)·e, of norm 1.25.
  const RouteObservationModel model = MakeModel(MakeThreeLegMap(8, 1, 20.0, 1.25));
  const RouteProjection p = model.Project({100.0, -3.0});
  EXPECT_NEAR(p.arc_length_m, 125.0, 1e-12);
  EXPECT_NEAR(p.arc_length_gradient.x(), 1.25, 1e-12);
  EXPECT_NEAR(p.arc_length_gradient.y(), 0.0, 1e-12);
}

TEST(RouteObservationModel, GridProjectionMatchesAScanOfEverySegment) {
  // The same map with a grid of one cell (every segment a candidate) and a
  // fine grid; positions inside and outside the grid.
  const map::SparseMap map = MakeThreeLegMap(8, 1);
  RouteObservationModelOptions fine;
  fine.grid_cell_m = 1.0;
  fine.grid_padding_m = 10.0;
  RouteObservationModelOptions one_cell;
  one_cell.max_grid_cells = 1;
  const RouteObservationModel fine_model = MakeModel(map, fine);
  const RouteObservationModel scan_model = MakeModel(map, one_cell);
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> x(-60.0, 260.0);
  std::uniform_real_distribution<double> y(-60.0, 210.0);
  for (int i = 0; i < 20000; ++i) {
    const Eigen::Vector2d position(x(rng), y(rng));
    const RouteProjection a = fine_model.Project(position);
    const RouteProjection b = scan_model.Project(position);
    ASSERT_EQ(a.distance_m, b.distance_m) << position.transpose();
    ASSERT_EQ(a.arc_length_m, b.arc_length_m) << position.transpose();
  }
}

TEST(RouteObservationModel, PredictionOnTheRouteIsTheMapsInterpolation) {
  const map::SparseMap map = MakeThreeLegMap(16, 2);
  const RouteObservationModel model = MakeModel(map);
  for (const double s : {0.0, 7.5, 20.0, 199.0, 263.0, 549.0, 550.0}) {
    const Pose2 pose = map.PoseAt(s);
    const Eigen::VectorXd predicted = model.PredictDescriptor({pose.x_m, pose.y_m});
    const Eigen::VectorXd expected = map.InterpolateAt(s).cast<double>();
    EXPECT_LT((predicted - expected).cwiseAbs().maxCoeff(), 1e-6) << "s = " << s;
  }
}

TEST(RouteObservationModel, DescriptorJacobianMatchesCentralDifferences) {
  for (const double arc_scale : {1.0, 1.25}) {
    const RouteObservationModel model = MakeModel(MakeThreeLegMap(16, 3, 20.0, arc_scale));
    std::mt19937_64 rng(11);
    std::uniform_real_distribution<double> x(-20.0, 220.0);
    std::uniform_real_distribution<double> y(-20.0, 170.0);
    constexpr double kStep = 1e-5;
    int checked = 0;
    for (int i = 0; i < 400; ++i) {
      const Eigen::Vector2d position(x(rng), y(rng));
      if (!SmoothAround(model, position, kStep)) continue;
      Eigen::MatrixX2d jacobian;
      model.PredictDescriptor(position, &jacobian);
      ASSERT_EQ(jacobian.rows(), 16);
      for (int axis = 0; axis < 2; ++axis) {
        Eigen::Vector2d step = Eigen::Vector2d::Zero();
        step[axis] = kStep;
        const Eigen::VectorXd numeric =
            (model.PredictDescriptor(position + step) - model.PredictDescriptor(position - step)) /
            (2.0 * kStep);
        EXPECT_LT((numeric - jacobian.col(axis)).cwiseAbs().maxCoeff(), 1e-7)
            << "at " << position.transpose() << " axis " << axis;
      }
      ++checked;
    }
    EXPECT_GT(checked, 200);  // most random points are away from the kinks
  }
}

TEST(RouteObservationModel, ResidualEqualsTheMaterialisedOneAndItsGradientMatchesDifferences) {
  const RouteObservationModel model = MakeModel(MakeThreeLegMap(32, 4, 20.0, 1.1));
  const Eigen::VectorXf z_obs = RandomObservation(32, 99);
  absl::StatusOr<ObservationTerms> terms = model.PrepareObservation(z_obs);
  ASSERT_TRUE(terms.ok()) << terms.status();
  std::mt19937_64 rng(12);
  std::uniform_real_distribution<double> x(-20.0, 220.0);
  std::uniform_real_distribution<double> y(-20.0, 170.0);
  constexpr double kStep = 1e-5;
  constexpr double kSigmaObs = 0.2;
  int checked = 0;
  for (int i = 0; i < 400; ++i) {
    const Eigen::Vector2d position(x(rng), y(rng));
    Eigen::Vector2d gradient;
    const double residual_sq = model.SquaredResidual(*terms, position, &gradient);
    Eigen::MatrixX2d jacobian;
    const Eigen::VectorXd z_hat = model.PredictDescriptor(position, &jacobian);
    const Eigen::VectorXd r = z_obs.cast<double>() - z_hat;
    EXPECT_NEAR(residual_sq, r.squaredNorm(), 1e-12 * (1.0 + r.squaredNorm()));
    // The score of the header: −∇‖r‖²/(2σ²) = (1/σ²) rᵀ ∇ẑ.
    const Eigen::Vector2d score = jacobian.transpose() * r / (kSigmaObs * kSigmaObs);
    EXPECT_LT((-gradient / (2.0 * kSigmaObs * kSigmaObs) - score).cwiseAbs().maxCoeff(), 1e-10);
    if (!SmoothAround(model, position, kStep)) continue;
    for (int axis = 0; axis < 2; ++axis) {
      Eigen::Vector2d step = Eigen::Vector2d::Zero();
      step[axis] = kStep;
      const double numeric = (model.SquaredResidual(*terms, position + step) -
                              model.SquaredResidual(*terms, position - step)) /
                             (2.0 * kStep);
      EXPECT_NEAR(numeric, gradient[axis], 1e-7)
          << "at " << position.transpose() << " axis " << axis;
    }
    ++checked;
  }
  EXPECT_GT(checked, 200);
}

TEST(RouteObservationModel, ObservationOfTheWrongDimensionIsInvalid) {
  const RouteObservationModel model = MakeModel(MakeThreeLegMap(8, 1));
  absl::StatusOr<ObservationTerms> terms = model.PrepareObservation(Eigen::VectorXf::Zero(7));
  EXPECT_EQ(terms.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(terms.status().message().find("dimension 7"), std::string::npos);
}

TEST(RouteObservationModel, ObservationWithNanOrInfinityIsInvalid) {
  const RouteObservationModel model = MakeModel(MakeThreeLegMap(8, 1));
  Eigen::VectorXf z = Eigen::VectorXf::Zero(8);
  z[3] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_EQ(model.PrepareObservation(z).status().code(), absl::StatusCode::kInvalidArgument);
  z[3] = std::numeric_limits<float>::infinity();
  EXPECT_EQ(model.PrepareObservation(z).status().code(), absl::StatusCode::kInvalidArgument);
}

// Out and back on one street: east along y = 0 to x = 100, west along y = 3.
// Facing east on the street, a robot is seen with the eastbound pass's view;
// facing west, with the westbound's; facing west where only the eastbound
// pass runs (the far side of the hairpin is 3 m away, but beyond x = 100
// there is nothing), the map has no view: the route's mean residual.
TEST(RouteObservationModel, HeadingAwareEvaluateTakesTheViewOfAPassRunningTheRobotsWay) {
  absl::StatusOr<RouteObservationModel> model = RouteObservationModel::Create(testing::MakeMapAlong(
      {{0, 0, 0}, {100, 0, M_PI / 2}, {100, 3, M_PI}, {0, 3, M_PI}, {0, 60, M_PI / 2}}, 10.0, 16,
      8));
  ASSERT_TRUE(model.ok());
  const Eigen::VectorXf q = model->map().InterpolateAt(40.0);
  const ObservationTerms terms = *model->PrepareObservation(q);
  const Eigen::Vector2d east(1.0, 0.0), west(-1.0, 0.0), north(0.0, 1.0);
  // On the eastbound pass at x = 40 (s = 40); the westbound one (s = 163) is 3 m north.
  const Eigen::Vector2d here(40.0, 0.5);
  const double e_east = model->SquaredResidualAtArcLength(terms, 40.0);
  const double e_west = model->SquaredResidualAtArcLength(terms, 163.0);
  EXPECT_NEAR(model->Evaluate(terms, here, false, east, 5.0).residual_sq, e_east, 1e-9);
  EXPECT_NEAR(model->Evaluate(terms, here, false, west, 5.0).residual_sq, e_west, 1e-9);
  // The lateral term is the nearest segment's in every case.
  EXPECT_NEAR(model->Evaluate(terms, here, false, west, 5.0).lateral_sq_m2, 0.25, 1e-9);
  // Heading-blind: the nearest segment's view.
  EXPECT_NEAR(model->Evaluate(terms, here, false).residual_sq, e_east, 1e-9);
  // Facing south on the last leg (x = 0, northbound only): no view, no gradient.
  const PositionResidual none = model->Evaluate(terms, {0.5, 30.0}, true, -north, 5.0);
  EXPECT_EQ(none.residual_sq, terms.mean_residual_sq);
  EXPECT_EQ(none.residual_gradient, Eigen::Vector2d::Zero());
  EXPECT_NEAR(terms.mean_residual_sq, model->MeanSquaredResidual(terms), 1e-12);
  // A pass the robot's way farther than the radius beyond the nearest is not its view.
  EXPECT_EQ(model->Evaluate(terms, here, false, west, 1.0).residual_sq, terms.mean_residual_sq);
}

}  // namespace
}  // namespace flatvpr::mcl
