// Speed of one MCL update (issue 15 target: motion + 3 Langevin steps +
// weighting + resampling of 2,000 particles with the 3-D state, the corridor
// and the calibrated likelihood on a 5 km map, anchors every 100 m, D = 384,
// ≤ 0.5 ms), classical and diffusion, reported as particles·updates per
// second; and of one route-grid update (≤ 0.2 ms on the same map). Every
// update includes the estimate (modes and state) the service answers with.
//
// The map is session 0 of the default synthetic world (core/sim, 5 km,
// D = 384), anchors every 100 m, polyline simplified at 0.25 m as in
// tools/bench/season_table.cc. Descriptors are the raw ones (an adapter does
// not change the cost). Frames are replayed in order (odometry + descriptor
// per update), from a uniform start ("global": particles spread over the map)
// or from a prior at the true pose ("tracking").
//
//   build/bench/mcl/bench_mcl --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <cmath>
#include <memory>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "core/map/anchors.h"
#include "core/map/route.h"
#include "core/map/sparse_map.h"
#include "core/mcl/monte_carlo_localizer.h"
#include "core/mcl/observation_likelihood.h"
#include "core/mcl/random.h"
#include "core/mcl/resampling.h"
#include "core/mcl/route_grid_filter.h"
#include "core/mcl/route_observation_model.h"
#include "core/query/spatial_index.h"
#include "core/sim/world.h"

namespace flatvpr::mcl {
namespace {

struct Fixture {
  Session session;
  std::shared_ptr<const RouteObservationModel> model;
  ObservationCalibration calibration;
};

const Fixture& GetFixture() {
  static const Fixture* const fixture = [] {
    sim::WorldOptions world_options;
    world_options.num_sessions = 1;
    world_options.num_sessions_with_gap = 0;
    sim::World world = *sim::GenerateWorld(world_options);
    auto* f = new Fixture;
    f->session = std::move(world.sessions[0]);
    const std::vector<int> anchors =
        *map::SelectUniformAnchors(map::ArcLengths(f->session.poses), 100.0);
    map::SparseMap sparse =
        *map::BuildSparseMap(f->session.poses, f->session.descriptors, anchors, 0.25);
    f->model = std::make_shared<const RouteObservationModel>(
        *RouteObservationModel::Create(std::move(sparse)));
    f->calibration =
        *CalibrateObservations(*f->model, {{&f->session.poses, &f->session.descriptors}});
    return f;
  }();
  return *fixture;
}

// range(0): 0 classical, 1 diffusion; range(1): 0 global start, 1 tracking;
// range(2): 1 the defaults, 0 without the local regularisation after each
// resampling (its cost: the kernel itself, and particles that no longer share
// positions); range(3): 1 the corridor mixture with ε = 0.11 (NCLT's
// calibration; the map session here fits ε = 0, the Gaussian corridor).
void BM_Update(benchmark::State& state) {
  const Fixture& fixture = GetFixture();
  MclOptions options;
  options.mode = state.range(0) == 0 ? MclMode::kClassical : MclMode::kDiffusion;
  options.likelihood = Calibrated(options.likelihood, fixture.calibration);
  options.residual_ratio_near = fixture.calibration.residual_ratio_near;
  if (state.range(2) == 0) options.regularization_cell_m = 0.0;
  if (state.range(3) == 1) options.likelihood.corridor_outlier_fraction = 0.11;
  MonteCarloLocalizer filter = *MonteCarloLocalizer::Create(fixture.model, options);
  const Session& session = fixture.session;
  const auto start = [&] {
    if (state.range(1) == 0) {
      filter.InitializeGlobal(session.poses[0].theta_rad);
    } else {
      (void)filter.InitializeGaussian(session.poses[0], Eigen::Matrix3d::Identity());
    }
  };
  start();
  int frame = 1;
  int64_t resampled = 0;
  for (auto _ : state) {
    absl::StatusOr<MclUpdateStats> stats =
        filter.Update(session.odometry[frame], session.descriptors.row(frame).transpose());
    resampled += stats->resampled;
    if (++frame == session.num_frames()) {
      state.PauseTiming();
      start();
      frame = 1;
      state.ResumeTiming();
    }
  }
  state.counters["particle_updates_per_s"] = benchmark::Counter(
      static_cast<double>(state.iterations()) * options.num_particles, benchmark::Counter::kIsRate);
  state.counters["resampled_fraction"] =
      static_cast<double>(resampled) / static_cast<double>(state.iterations());
  state.SetLabel(absl::StrCat(state.range(0) == 0 ? "classical" : "diffusion", "/",
                              state.range(1) == 0 ? "global" : "tracking", ", ",
                              fixture.model->map().num_anchors(), " anchors, ",
                              fixture.model->map().polyline().num_vertices(), " vertices"));
}
BENCHMARK(BM_Update)
    ->ArgsProduct({{0, 1}, {0, 1}, {0, 1}, {0, 1}})
    ->ArgNames({"diffusion", "tracking", "reg", "mixture"})
    ->Unit(benchmark::kMicrosecond);

// The local kernel regularisation after a resampling (resampling.h), 2,000
// positions: a tracking cloud (std 5 × 1 m, stacked 10 copies deep, as a
// resampling leaves it) and a global one (spread over 5 km of a street grid).
void BM_RegularizeLocally(benchmark::State& state) {
  Rng rng(7);
  std::vector<double> x0(2000), y0(2000);
  for (int i = 0; i < 2000; i += 10) {
    const double px = state.range(0) == 0 ? 5.0 * rng.Normal() : rng.Uniform(0.0, 1000.0);
    const double py =
        state.range(0) == 0 ? rng.Normal() : 200.0 * std::floor(rng.Uniform(0.0, 5.0));
    for (int c = 0; c < 10; ++c) x0[i + c] = px, y0[i + c] = py;
  }
  std::vector<double> x, y;
  for (auto _ : state) {
    x = x0, y = y0;
    RegularizeLocally(20.0, &rng, &x, &y);
    benchmark::DoNotOptimize(x.data());
  }
  state.SetLabel(state.range(0) == 0 ? "tracking cloud" : "global cloud");
}
BENCHMARK(BM_RegularizeLocally)->Arg(0)->Arg(1)->ArgName("global")->Unit(benchmark::kMicrosecond);

// One route-grid update (Predict + Correct, 1 m cells × 2 directions over
// 5 km); range(0): 0 global start, 1 tracking (a prior at the true pose).
void BM_RouteGridUpdate(benchmark::State& state) {
  const Fixture& fixture = GetFixture();
  RouteGridOptions options;
  options.likelihood = Calibrated(options.likelihood, fixture.calibration);
  options.residual_ratio_near = fixture.calibration.residual_ratio_near;
  RouteGridFilter filter = *RouteGridFilter::Create(fixture.model, options);
  const Session& session = fixture.session;
  const auto start = [&] {
    if (state.range(0) == 0) {
      filter.InitializeGlobal();
    } else {
      (void)filter.InitializeGaussian(session.poses[0], Eigen::Matrix3d::Identity());
    }
  };
  start();
  int frame = 1;
  for (auto _ : state) {
    absl::StatusOr<RouteGridUpdateStats> stats =
        filter.Update(session.odometry[frame], session.descriptors.row(frame).transpose());
    benchmark::DoNotOptimize(stats->estimate.pose.x_m);
    if (++frame == session.num_frames()) {
      state.PauseTiming();
      start();
      frame = 1;
      state.ResumeTiming();
    }
  }
  state.SetLabel(absl::StrCat(state.range(0) == 0 ? "global" : "tracking", ", ",
                              filter.num_cells(), " cells x 2"));
}
BENCHMARK(BM_RouteGridUpdate)->Arg(0)->Arg(1)->ArgName("tracking")->Unit(benchmark::kMicrosecond);

// The per-observation precomputation alone (N_a·D).
void BM_PrepareObservation(benchmark::State& state) {
  const Fixture& fixture = GetFixture();
  const Eigen::VectorXf z = fixture.session.descriptors.row(100).transpose();
  for (auto _ : state) {
    absl::StatusOr<ObservationTerms> terms = fixture.model->PrepareObservation(z);
    benchmark::DoNotOptimize(terms->a.data());
  }
}
BENCHMARK(BM_PrepareObservation)->Unit(benchmark::kMicrosecond);

// One residual and gradient (projection + anchor look-up) at 2000 positions
// uniform over the map's extent; range(0) = grid cell edge in decimetres.
void BM_SquaredResidualWithGradient(benchmark::State& state) {
  const Fixture& fixture = GetFixture();
  RouteObservationModelOptions model_options;
  model_options.grid_cell_m = 0.1 * static_cast<double>(state.range(0));
  const RouteObservationModel model =
      *RouteObservationModel::Create(fixture.model->map(), model_options);
  const ObservationTerms terms =
      *model.PrepareObservation(fixture.session.descriptors.row(100).transpose());
  Rng rng(3);
  std::vector<Eigen::Vector2d> positions(2000);
  for (Eigen::Vector2d& p : positions) {
    p = {rng.Uniform(model.extent_min_m().x(), model.extent_max_m().x()),
         rng.Uniform(model.extent_min_m().y(), model.extent_max_m().y())};
  }
  for (auto _ : state) {
    double sum = 0.0;
    for (const Eigen::Vector2d& p : positions) {
      Eigen::Vector2d gradient;
      sum += model.SquaredResidual(terms, p, &gradient) + gradient.x();
    }
    benchmark::DoNotOptimize(sum);
  }
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(positions.size()));
}
BENCHMARK(BM_SquaredResidualWithGradient)->Arg(20)->Arg(40)->Arg(80)->Unit(benchmark::kMicrosecond);

// For comparison with the grid: FLANN's exact kd-tree (core/query) asked for
// the one nearest polyline vertex at the same positions — a lower bound on
// what a kd-tree-based projection would cost (it would still have to test
// the segments around that vertex).
void BM_SpatialIndexNearestVertex(benchmark::State& state) {
  const Fixture& fixture = GetFixture();
  const query::SpatialIndex index =
      *query::SpatialIndex::BuildFromPoses(fixture.model->map().polyline().vertices());
  Rng rng(3);
  std::vector<Eigen::Vector2d> positions(2000);
  for (Eigen::Vector2d& p : positions) {
    p = {rng.Uniform(fixture.model->extent_min_m().x(), fixture.model->extent_max_m().x()),
         rng.Uniform(fixture.model->extent_min_m().y(), fixture.model->extent_max_m().y())};
  }
  for (auto _ : state) {
    int sum = 0;
    for (const Eigen::Vector2d& p : positions) sum += index.Nearest(p.x(), p.y(), 1)->front().id;
    benchmark::DoNotOptimize(sum);
  }
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(positions.size()));
}
BENCHMARK(BM_SpatialIndexNearestVertex)->Unit(benchmark::kMicrosecond);

// Building the model (grid of candidate segments), once per map.
void BM_CreateModel(benchmark::State& state) {
  const Fixture& fixture = GetFixture();
  for (auto _ : state) {
    absl::StatusOr<RouteObservationModel> model =
        RouteObservationModel::Create(fixture.model->map());
    benchmark::DoNotOptimize(&model);
  }
}
BENCHMARK(BM_CreateModel)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace flatvpr::mcl

BENCHMARK_MAIN();
