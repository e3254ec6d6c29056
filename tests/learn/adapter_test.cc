#include "core/learn/adapter.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <string>
#include <unsupported/Eigen/SpecialFunctions>
#include <vector>

#include "gtest/gtest.h"

namespace flatvpr::learn {
namespace {

template <typename Scalar>
RowMatrix<Scalar> RandomBatch(int rows, int cols, uint64_t seed, double stddev = 1.0) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> normal(0.0, stddev);
  RowMatrix<Scalar> m(rows, cols);
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) m(r, c) = static_cast<Scalar>(normal(rng));
  }
  return m;
}

AdapterConfig SmallConfig() {
  AdapterConfig config;
  config.descriptor_dim = 6;
  config.hidden_dim = 8;
  config.residual_scale = 0.1;
  config.last_layer_init_scale = 1.0;  // so that gradients are not tiny
  return config;
}

// A small double adapter whose LayerNorm gains and biases are moved away from
// 1 and 0, so that every gradient term is exercised.
AdapterD GenericSmallAdapter() {
  AdapterD adapter = AdapterD::Initialize(SmallConfig(), 7);
  std::mt19937_64 rng(99);
  std::uniform_real_distribution<double> jitter(-0.5, 0.5);
  AdapterD::Params& p = adapter.mutable_params();
  for (auto* v : {&p.ln1_gain, &p.ln1_bias, &p.ln2_gain, &p.ln2_bias}) {
    for (Eigen::Index i = 0; i < v->size(); ++i) (*v)(i) += jitter(rng);
  }
  return adapter;
}

// L = Σ c_ij z_ij.
double Loss(const AdapterD& adapter, const DescriptorMatrixD& f, const DescriptorMatrixD& c) {
  return (adapter.Forward(f).array() * c.array()).sum();
}

// ‖a − b‖ / max(‖a‖, ‖b‖, tiny).
double RelativeError(const Eigen::VectorXd& a, const Eigen::VectorXd& b) {
  const double scale = std::max({a.norm(), b.norm(), 1e-30});
  return (a - b).norm() / scale;
}

TEST(AdapterGradient, EveryParameterTensorMatchesCentralDifferences) {
  AdapterD adapter = GenericSmallAdapter();
  const DescriptorMatrixD f = RandomBatch<double>(5, 6, 1);
  const DescriptorMatrixD c = RandomBatch<double>(5, 6, 2);

  AdapterD::Workspace workspace;
  DescriptorMatrixD z;
  adapter.ForwardTrain(f, &z, &workspace);
  AdapterD::Gradients grads = AdapterD::Params::Zero(adapter.config());
  adapter.Backward(workspace, c, &grads);  // dL/dz = c

  std::vector<Eigen::VectorXd> analytic;
  std::vector<std::string> names;
  grads.ForEach([&](const char* name, const double* data, int64_t size) {
    names.push_back(name);
    analytic.push_back(Eigen::Map<const Eigen::VectorXd>(data, size));
  });

  constexpr double kStep = 1e-6;
  int tensor = 0;
  adapter.mutable_params().ForEach([&](const char* name, double* data, int64_t size) {
    Eigen::VectorXd numeric(size);
    for (int64_t i = 0; i < size; ++i) {
      const double saved = data[i];
      data[i] = saved + kStep;
      const double plus = Loss(adapter, f, c);
      data[i] = saved - kStep;
      const double minus = Loss(adapter, f, c);
      data[i] = saved;
      numeric(i) = (plus - minus) / (2 * kStep);
    }
    const Eigen::VectorXd& a = analytic[tensor];
    EXPECT_EQ(names[tensor], name);
    EXPECT_GT(numeric.norm(), 1e-6) << name << ": gradient unexpectedly zero";
    EXPECT_LT(RelativeError(a, numeric), 1e-6) << name;
    for (int64_t i = 0; i < size; ++i) {
      EXPECT_NEAR(a(i), numeric(i), 1e-3 * numeric.norm() + 1e-8) << name << "[" << i << "]";
    }
    ++tensor;
  });
  EXPECT_EQ(tensor, 10);
}

TEST(AdapterGradient, InputGradientMatchesCentralDifferences) {
  const AdapterD adapter = GenericSmallAdapter();
  DescriptorMatrixD f = RandomBatch<double>(5, 6, 3);
  const DescriptorMatrixD c = RandomBatch<double>(5, 6, 4);
  AdapterD::Workspace workspace;
  DescriptorMatrixD z;
  adapter.ForwardTrain(f, &z, &workspace);
  AdapterD::Gradients grads = AdapterD::Params::Zero(adapter.config());
  DescriptorMatrixD dloss_df;
  adapter.Backward(workspace, c, &grads, &dloss_df);

  constexpr double kStep = 1e-6;
  DescriptorMatrixD numeric(f.rows(), f.cols());
  for (Eigen::Index r = 0; r < f.rows(); ++r) {
    for (Eigen::Index col = 0; col < f.cols(); ++col) {
      const double saved = f(r, col);
      f(r, col) = saved + kStep;
      const double plus = Loss(adapter, f, c);
      f(r, col) = saved - kStep;
      const double minus = Loss(adapter, f, c);
      f(r, col) = saved;
      numeric(r, col) = (plus - minus) / (2 * kStep);
    }
  }
  EXPECT_LT((dloss_df - numeric).norm() / numeric.norm(), 1e-6);
}

TEST(AdapterGradient, BackwardAccumulatesIntoGradients) {
  const AdapterD adapter = GenericSmallAdapter();
  const DescriptorMatrixD f = RandomBatch<double>(5, 6, 5);
  const DescriptorMatrixD c = RandomBatch<double>(5, 6, 6);
  AdapterD::Workspace workspace;
  DescriptorMatrixD z;
  adapter.ForwardTrain(f, &z, &workspace);
  AdapterD::Gradients once = AdapterD::Params::Zero(adapter.config());
  adapter.Backward(workspace, c, &once);
  AdapterD::Gradients twice = AdapterD::Params::Zero(adapter.config());
  adapter.Backward(workspace, c, &twice);
  adapter.Backward(workspace, c, &twice);

  std::vector<Eigen::VectorXd> single;
  once.ForEach([&](const char*, const double* data, int64_t size) {
    single.push_back(Eigen::Map<const Eigen::VectorXd>(data, size));
  });
  int tensor = 0;
  twice.ForEach([&](const char* name, const double* data, int64_t size) {
    const Eigen::Map<const Eigen::VectorXd> doubled(data, size);
    EXPECT_LT(RelativeError(doubled, 2.0 * single[tensor]), 1e-14) << name;
    ++tensor;
  });
}

TEST(AdapterGradient, FloatGradientsAgreeWithDouble) {
  // The trainer runs in float: its gradients must agree with the checked
  // double ones to float precision.
  AdapterConfig config;
  config.descriptor_dim = 32;
  config.hidden_dim = 48;
  config.last_layer_init_scale = 1.0;
  const Adapter adapter_f = Adapter::Initialize(config, 11);
  const AdapterD adapter_d = adapter_f.Cast<double>();
  const DescriptorMatrixD f = RandomBatch<double>(100, 32, 7);
  const DescriptorMatrixD c = RandomBatch<double>(100, 32, 8);

  Adapter::Workspace ws_f;
  DescriptorMatrix z_f;
  adapter_f.ForwardTrain(f.cast<float>(), &z_f, &ws_f);
  Adapter::Gradients g_f = Adapter::Params::Zero(config);
  adapter_f.Backward(ws_f, c.cast<float>(), &g_f);

  AdapterD::Workspace ws_d;
  DescriptorMatrixD z_d;
  adapter_d.ForwardTrain(f, &z_d, &ws_d);
  AdapterD::Gradients g_d = AdapterD::Params::Zero(config);
  adapter_d.Backward(ws_d, c, &g_d);

  EXPECT_LT((z_f.cast<double>() - z_d).norm() / z_d.norm(), 1e-6);
  std::vector<Eigen::VectorXd> reference;
  g_d.ForEach([&](const char*, const double* data, int64_t size) {
    reference.push_back(Eigen::Map<const Eigen::VectorXd>(data, size));
  });
  int tensor = 0;
  g_f.ForEach([&](const char* name, const float* data, int64_t size) {
    const Eigen::VectorXd as_double = Eigen::Map<const Eigen::VectorXf>(data, size).cast<double>();
    EXPECT_LT(RelativeError(as_double, reference[tensor]), 1e-4) << name;
    ++tensor;
  });
}

TEST(AdapterGelu, FloatErfIsAccurateToFloatPrecision) {
  // GELU's float path uses Eigen's vectorised erf; bound its error against
  // the double-precision std::erf over the range that matters.
  constexpr int kSamples = 200001;
  Eigen::ArrayXf x = Eigen::ArrayXf::LinSpaced(kSamples, -8.0f, 8.0f);
  const Eigen::ArrayXf fast = x.erf();
  double max_abs_error = 0.0;
  for (int i = 0; i < kSamples; ++i) {
    const double exact = std::erf(static_cast<double>(x(i)));
    max_abs_error = std::max(max_abs_error, std::abs(fast(i) - exact));
  }
  EXPECT_LT(max_abs_error, 4.0 * std::numeric_limits<float>::epsilon());
}

TEST(AdapterForward, BatchEqualsRowByRow) {
  AdapterConfig config;
  config.descriptor_dim = 24;
  config.hidden_dim = 40;
  const Adapter adapter = Adapter::Initialize(config, 3);
  // 80 rows: enough for the multi-threaded element-wise path.
  const DescriptorMatrix f = RandomBatch<float>(80, 24, 9);
  const DescriptorMatrix z = adapter.Forward(f);
  ASSERT_EQ(z.rows(), 80);
  ASSERT_EQ(z.cols(), 24);
  for (int r = 0; r < f.rows(); ++r) {
    const Eigen::VectorXf single = adapter.Forward(Eigen::VectorXf(f.row(r).transpose()));
    EXPECT_LT((single - z.row(r).transpose()).norm(), 1e-5f * single.norm()) << "row " << r;
  }
}

TEST(AdapterForward, ForwardTrainMatchesForwardAcrossReusedWorkspace) {
  AdapterConfig config;
  config.descriptor_dim = 16;
  config.hidden_dim = 20;
  const Adapter adapter = Adapter::Initialize(config, 5);
  Adapter::Workspace workspace;
  DescriptorMatrix z;
  for (int rows : {70, 3, 70, 1}) {
    const DescriptorMatrix f = RandomBatch<float>(rows, 16, 100 + rows);
    adapter.ForwardTrain(f, &z, &workspace);
    EXPECT_EQ((z - adapter.Forward(f)).cwiseAbs().maxCoeff(), 0.0f) << rows << " rows";
  }
}

TEST(AdapterInitialize, SameSeedGivesIdenticalParameters) {
  AdapterConfig config;
  config.descriptor_dim = 12;
  config.hidden_dim = 10;
  const Adapter a = Adapter::Initialize(config, 42);
  const Adapter b = Adapter::Initialize(config, 42);
  const Adapter c = Adapter::Initialize(config, 43);
  std::vector<std::vector<float>> pa, pb, pc;
  auto collect = [](const Adapter& adapter, std::vector<std::vector<float>>* out) {
    adapter.params().ForEach([out](const char*, const float* data, int64_t size) {
      out->emplace_back(data, data + size);
    });
  };
  collect(a, &pa);
  collect(b, &pb);
  collect(c, &pc);
  EXPECT_EQ(pa, pb);
  EXPECT_NE(pa[0], pc[0]);  // w1
  EXPECT_NE(pa[8], pc[8]);  // w3
}

TEST(AdapterInitialize, FollowsPyTorchDefaultsAndLastLayerScale) {
  AdapterConfig config;
  config.descriptor_dim = 64;
  config.hidden_dim = 100;
  config.last_layer_init_scale = 0.01;
  const AdapterD adapter = AdapterD::Initialize(config, 1);
  const AdapterD::Params& p = adapter.params();
  const double bound_in = 1.0 / std::sqrt(64.0);
  const double bound_hidden = 1.0 / std::sqrt(100.0);
  EXPECT_LE(p.w1.cwiseAbs().maxCoeff(), bound_in);
  EXPECT_GT(p.w1.cwiseAbs().maxCoeff(), 0.9 * bound_in);
  EXPECT_LE(p.b1.cwiseAbs().maxCoeff(), bound_in);
  EXPECT_LE(p.w2.cwiseAbs().maxCoeff(), bound_hidden);
  EXPECT_GT(p.w2.cwiseAbs().maxCoeff(), 0.9 * bound_hidden);
  EXPECT_LE(p.w3.cwiseAbs().maxCoeff(), 0.01 * bound_hidden);
  EXPECT_GT(p.w3.cwiseAbs().maxCoeff(), 0.009 * bound_hidden);
  EXPECT_LE(p.b3.cwiseAbs().maxCoeff(), bound_hidden);  // the bias is not scaled
  EXPECT_TRUE(p.ln1_gain.isOnes());
  EXPECT_TRUE(p.ln2_gain.isOnes());
  EXPECT_TRUE(p.ln1_bias.isZero());
  EXPECT_TRUE(p.ln2_bias.isZero());
  // Uniform on ±bound: the mean of |w| is bound / 2.
  EXPECT_NEAR(p.w2.cwiseAbs().mean(), bound_hidden / 2, 0.02 * bound_hidden);
  EXPECT_EQ(p.NumScalars(), 2 * 64 * 100 + 100 * 100 + 6 * 100 + 64);
}

TEST(AdapterInitialize, DefaultAdapterStartsNearIdentity) {
  const AdapterConfig config;  // D = 384, H = 512, α = 0.1, last-layer scale 0.01
  const Adapter adapter = Adapter::Initialize(config, 2024);
  const DescriptorMatrix f = RandomBatch<float>(16, config.descriptor_dim, 10);
  const DescriptorMatrix z = adapter.Forward(f);
  EXPECT_LT((z - f).norm(), 0.01 * f.norm());
  // Without the (unscaled) last bias, the residual is 100× smaller again.
  DescriptorMatrix residual = z - f;
  residual.rowwise() -= static_cast<float>(config.residual_scale) * adapter.params().b3.transpose();
  EXPECT_LT(residual.norm(), 1e-3 * f.norm());
}

TEST(AdapterIdentity, ReturnsInputExactly) {
  const Adapter identity = Adapter::Identity(7);
  EXPECT_TRUE(identity.is_identity());
  EXPECT_EQ(identity.descriptor_dim(), 7);
  EXPECT_EQ(identity.params().NumScalars(), 0);
  const DescriptorMatrix f = RandomBatch<float>(4, 7, 11);
  EXPECT_EQ(identity.Forward(f), f);
  const Eigen::VectorXf v = f.row(2).transpose();
  EXPECT_EQ(identity.Forward(v), v);
  Adapter::Workspace workspace;
  DescriptorMatrix z;
  identity.ForwardTrain(f, &z, &workspace);
  EXPECT_EQ(z, f);
  EXPECT_FALSE(Adapter::Initialize(SmallConfig(), 1).is_identity());
}

TEST(AdapterCast, DoubleThenFloatRoundTripsExactly) {
  const Adapter original = Adapter::Initialize(SmallConfig(), 8);
  const Adapter back = original.Cast<double>().Cast<float>();
  EXPECT_FALSE(back.is_identity());
  EXPECT_EQ(back.config().hidden_dim, original.config().hidden_dim);
  std::vector<std::vector<float>> a, b;
  original.params().ForEach(
      [&a](const char*, const float* data, int64_t size) { a.emplace_back(data, data + size); });
  back.params().ForEach(
      [&b](const char*, const float* data, int64_t size) { b.emplace_back(data, data + size); });
  EXPECT_EQ(a, b);
  EXPECT_TRUE(Adapter::Identity(5).Cast<double>().is_identity());
}

TEST(AdapterConfig, ValidateAcceptsDefaults) { EXPECT_TRUE(AdapterConfig().Validate().ok()); }

TEST(AdapterConfig, ValidateRejectsBadFieldsNamingThem) {
  struct Case {
    AdapterConfig config;
    std::string field;
  };
  std::vector<Case> cases;
  AdapterConfig c;
  c.descriptor_dim = 0;
  cases.push_back({c, "descriptor_dim"});
  c = AdapterConfig();
  c.descriptor_dim = -3;
  cases.push_back({c, "descriptor_dim"});
  c = AdapterConfig();
  c.hidden_dim = 0;
  cases.push_back({c, "hidden_dim"});
  c = AdapterConfig();
  c.hidden_dim = 1 << 20;
  cases.push_back({c, "hidden_dim"});
  c = AdapterConfig();
  c.residual_scale = 0.0;
  cases.push_back({c, "residual_scale"});
  c = AdapterConfig();
  c.residual_scale = std::nan("");
  cases.push_back({c, "residual_scale"});
  c = AdapterConfig();
  c.residual_scale = INFINITY;
  cases.push_back({c, "residual_scale"});
  c = AdapterConfig();
  c.last_layer_init_scale = -0.01;
  cases.push_back({c, "last_layer_init_scale"});
  c = AdapterConfig();
  c.last_layer_init_scale = INFINITY;
  cases.push_back({c, "last_layer_init_scale"});
  for (const Case& bad : cases) {
    const absl::Status status = bad.config.Validate();
    EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << bad.field;
    EXPECT_NE(status.message().find(bad.field), std::string::npos) << status.message();
  }
}

TEST(AdapterParams, ForEachVisitsTensorsInFileOrder) {
  Adapter::Params p = Adapter::Params::Zero(SmallConfig());
  std::vector<std::string> names;
  std::vector<int64_t> sizes;
  p.ForEach([&](const char* name, float*, int64_t size) {
    names.push_back(name);
    sizes.push_back(size);
  });
  EXPECT_EQ(names, (std::vector<std::string>{"w1", "b1", "ln1_gain", "ln1_bias", "w2", "b2",
                                             "ln2_gain", "ln2_bias", "w3", "b3"}));
  EXPECT_EQ(sizes, (std::vector<int64_t>{48, 8, 8, 8, 64, 8, 8, 8, 48, 6}));
  EXPECT_EQ(p.NumScalars(), 214);
}

}  // namespace
}  // namespace flatvpr::learn
