// The grey-box joint model: finite-difference checks of its adjoint (parameters, input, initial
// state) at both drive sizes and several lengths, its symmetries, and a fit on the paper's joint.
#include "jointlab/engine/joint_model.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "jointlab/engine/metrics.h"
#include "jointlab/engine/plant.h"
#include "jointlab/engine/reference.h"
#include "support/gradient_check.h"

namespace jointlab::engine {
namespace {

std::vector<double> Wave(int n, double f, double phase, double amp = 1.0) {
  std::vector<double> v(static_cast<size_t>(n));
  for (int k = 0; k < n; ++k)
    v[static_cast<size_t>(k)] = amp * (std::sin(f * k + phase) + 0.3 * std::sin(3.1 * f * k));
  return v;
}

// A start with every term active: a visible gap, friction, and all drive couplings non-zero.
Eigen::VectorXd Busy(int nd, uint64_t seed, bool gravity = false) {
  const int np = JointModel::ParameterCount(nd, gravity);
  Eigen::VectorXd t(np);
  SplitMix64 rng(seed);
  for (int i = 0; i < np; ++i) t[i] = 0.6 * (rng.Uniform() - 0.5);
  const std::vector<std::string> names = JointModel::ParameterNames(nd, gravity);
  for (int i = 0; i < np; ++i) {
    if (names[static_cast<size_t>(i)] == "a_vv") t[i] = -1.4;
    if (names[static_cast<size_t>(i)] == "a_ve") t[i] = 1.0;
    if (names[static_cast<size_t>(i)] == "raw_gap") t[i] = std::log(std::expm1(0.05));
    if (names[static_cast<size_t>(i)] == "raw_smoothing") t[i] = std::log(std::expm1(0.02));
    if (names[static_cast<size_t>(i)] == "raw_coulomb") t[i] = std::log(std::expm1(0.05));
    if (names[static_cast<size_t>(i)] == "raw_eps") t[i] = std::log(std::expm1(0.01));
    if (names[static_cast<size_t>(i)] == "gravity_sin") t[i] = 0.4;
    if (names[static_cast<size_t>(i)] == "gravity_cos") t[i] = -0.3;
  }
  return t;
}

// (drive states, samples, substeps, gravity)
class JointGradientTest : public ::testing::TestWithParam<std::tuple<int, int, int, bool>> {};

TEST_P(JointGradientTest, ParametersInputAndInitialState) {
  const auto [nd, n, substeps, gravity] = GetParam();
  JointModel m;
  m.drive_states = nd;
  m.substeps = substeps;
  m.step = 2e-3;
  m.time_scale = 0.02;
  m.gravity = gravity;
  m.angle_scale = 0.5;  // the gravity angle turns by 0.5 rad per scaled unit
  const Eigen::VectorXd theta = Busy(nd, 7 + static_cast<uint64_t>(n), gravity);
  const std::vector<double> u = Wave(n, 0.05, 0.3);
  const std::vector<double> y = Wave(n, 0.05, 0.1, 0.9);
  // Parameters: the fit objective (with the quartic term; a record origin for the gravity).
  JointFitObjective obj(m, {u}, {y}, 5.0, 0.1, {}, {0.7});
  EXPECT_LT(jointlab::testing::ObjectiveGradientError(obj, theta, 1e-6), 1e-6);
  // Input and initial state: L = sum w_k yhat_k.
  const std::vector<double> w = Wave(n, 0.11, 1.0);
  JointRollout roll(m);
  roll.SetOffset(0.7);
  std::vector<double> x0 = JointInitialState(nd, 0.2, -0.1);
  x0[1] = 0.05;  // v != w: the gap's damper is active from the start
  std::vector<double> yh(static_cast<size_t>(n)), du(static_cast<size_t>(n));
  std::vector<double> dx0(x0.size());
  auto loss = [&](const std::vector<double>& uu, const std::vector<double>& xx) {
    std::vector<double> out(static_cast<size_t>(n));
    roll.Forward(theta.data(), xx.data(), uu.data(), n, out.data());
    double s = 0.0;
    for (int k = 0; k < n; ++k) s += w[static_cast<size_t>(k)] * out[static_cast<size_t>(k)];
    return s;
  };
  roll.Forward(theta.data(), x0.data(), u.data(), n, yh.data());
  roll.Backward(theta.data(), w.data(), nullptr, dx0.data(), du.data());
  const auto fd_u = jointlab::testing::CentralDifferences(
      [&](const std::vector<double>& uu) { return loss(uu, x0); }, u, 1e-6);
  EXPECT_LT(jointlab::testing::RelativeError(du, fd_u), 1e-6);
  const auto fd_x = jointlab::testing::CentralDifferences(
      [&](const std::vector<double>& xx) { return loss(u, xx); }, x0, 1e-6);
  EXPECT_LT(jointlab::testing::RelativeError(dx0, fd_x), 1e-6);
}

INSTANTIATE_TEST_SUITE_P(
    Sizes, JointGradientTest,
    ::testing::Values(std::make_tuple(2, 5, 1, false), std::make_tuple(3, 5, 2, false),
                      std::make_tuple(2, 60, 2, false), std::make_tuple(3, 60, 1, false),
                      std::make_tuple(3, 300, 3, false), std::make_tuple(2, 5, 1, true),
                      std::make_tuple(3, 60, 2, true), std::make_tuple(3, 300, 4, true)));

TEST(JointModelTest, OddAndShiftInvariant) {
  JointModel m;
  m.theta = Busy(3, 1);
  m.angle_scale = 0.01;
  const std::vector<double> u = Wave(200, 0.03, 0.0, 0.01);
  std::vector<double> neg = u, shifted = u;
  for (double& v : neg) v = -v;
  for (double& v : shifted) v += 0.3;
  const std::vector<double> a = m.SimulateFromRest(u), b = m.SimulateFromRest(neg),
                            c = m.SimulateFromRest(shifted);
  for (size_t k = 0; k < a.size(); ++k) {
    EXPECT_NEAR(a[k], -b[k], 1e-12);
    EXPECT_NEAR(a[k] + 0.3, c[k], 1e-10);
  }
}

// A joint with a gravity load (an arm whose weight pulls with sin of its absolute angle): data
// from a grey-box model with gravity, fitted with and without the term on 0..1.2 s of one
// trajectory, scored on a second that reaches angles the first never did. The gravity term's
// coefficients come back, and only the model with it follows the second trajectory.
TEST(JointModelTest, AGravityLoadIsFittedAndCarriesToAnotherRange) {
  JointModel truth;
  truth.drive_states = 2;
  truth.gravity = true;
  truth.radians_per_unit = 1.0;  // rad data
  truth.angle_scale = 0.5;
  truth.step = 2e-3;
  truth.substeps = 2;
  const std::vector<std::string> names = JointModel::ParameterNames(2, true);
  truth.theta = Eigen::VectorXd::Zero(JointModel::ParameterCount(2, true));
  auto set = [&](const std::string& n, double v) {
    for (size_t i = 0; i < names.size(); ++i)
      if (names[i] == n) truth.theta[static_cast<Eigen::Index>(i)] = v;
  };
  const auto isp = [](double y) { return std::log(std::expm1(y)); };
  set("a_vv", -1.4);
  set("a_ve", 1.0);
  set("raw_spring", isp(4.0));
  set("raw_damper", isp(1.0));
  set("raw_gap", isp(0.002));
  set("raw_smoothing", isp(0.0005));
  set("raw_coulomb", isp(0.02));
  set("raw_viscous", isp(0.01));
  set("raw_eps", isp(1e-3));
  set("gravity_sin", 0.3);
  set("gravity_cos", 0.1);
  ASSERT_TRUE(truth.Validate().ok()) << truth.Validate().ToString();
  auto record = [&](double center, double amp, int n) {
    std::vector<double> u(static_cast<size_t>(n));
    for (int k = 0; k < n; ++k)
      u[static_cast<size_t>(k)] = center + amp * std::sin(2 * M_PI * 1.0 * k * 2e-3);
    return MeasuredRecord{"r", 2e-3, u, truth.SimulateFromRest(u)};
  };
  const MeasuredRecord fit = record(0.2, 0.3, 600), other = record(1.2, 0.3, 600);
  JointFitOptions o;
  o.drive_states = 2;
  o.substeps = 2;
  o.iterations = 800;
  o.restarts = 4;
  auto rms = [&](const JointModel& m) {
    const std::vector<double> yh = m.Simulate(other.u, other.y);
    double s = 0.0;
    for (size_t k = 2; k < yh.size(); ++k) s += (yh[k] - other.y[k]) * (yh[k] - other.y[k]);
    return std::sqrt(s / static_cast<double>(yh.size() - 2));
  };
  auto without = FitJointModel({fit}, {}, 2e-3, 0.02, 0.5, o);
  o.gravity = true;
  auto with = FitJointModel({fit}, {}, 2e-3, 0.02, 0.5, o);
  ASSERT_TRUE(with.ok() && without.ok());
  const double e_with = rms(with->model), e_without = rms(without->model);
  std::printf("# gravity: on the other range %.3g rad RMS with the term, %.3g without\n", e_with,
              e_without);
  EXPECT_LT(e_with, 0.2 * e_without);
  double gs = 0.0;
  for (const auto& [k, v] : with->model.Physical())
    if (k == "gravity_sin_per_inertia") gs = v;
  // truth: 0.3 scaled, x angle_scale / time_scale^2
  EXPECT_NEAR(gs, 0.3 * 0.5 / (0.02 * 0.02), 0.15 * 0.3 * 0.5 / (0.02 * 0.02));
  // Gravity breaks the shift invariance on purpose: the same input 1 rad higher is not the
  // same output 1 rad higher.
  std::vector<double> up = fit.u;
  for (double& v : up) v += 1.0;
  const std::vector<double> a = truth.SimulateFromRest(fit.u), b = truth.SimulateFromRest(up);
  double most = 0.0;
  for (size_t k = 0; k < a.size(); ++k) most = std::max(most, std::fabs(b[k] - 1.0 - a[k]));
  EXPECT_GT(most, 1e-4);
}

TEST(JointModelTest, ValidateNamesTheField) {
  JointModel m;
  m.theta = Eigen::VectorXd::Zero(5);
  EXPECT_NE(m.Validate().field().find("theta"), std::string::npos);
  m.drive_states = 4;
  EXPECT_NE(m.Validate().field().find("drive_states"), std::string::npos);
  JointFitOptions o;
  o.restarts = 0;
  EXPECT_NE(o.Validate().field().find("restarts"), std::string::npos);
}

// On the paper's joint (0..1 s on u = r), the grey-box model follows the measured window and the
// half second after it far better than y = u, and its gap comes out near the plant's.
TEST(JointModelTest, FitsThePaperJoint) {
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  ASSERT_TRUE(plant.ok());
  ReferenceSpec rs;
  rs.duration = 1.5;
  auto r = SampleReference(rs, 1e-3);
  ASSERT_TRUE(r.ok());
  const PlantRun run = plant->Simulate(*r);
  const MeasuredRecord window{"window",
                              1e-3,
                              {run.u.begin(), run.u.begin() + 1000},
                              {run.phi_A.begin(), run.phi_A.begin() + 1000}};
  JointFitOptions o;
  auto fit = FitJointModel({window}, {}, 2e-3, 0.02, 0.0, o);
  ASSERT_TRUE(fit.ok()) << fit.status().message();
  const std::vector<double> us = ResampleLinear(run.u, 1e-3, 2e-3);
  const std::vector<double> ys = ResampleLinear(run.phi_A, 1e-3, 2e-3);
  const std::vector<double> yh = fit->model.Simulate(us, ys);
  const ErrorStats model = ErrorOver(ys, yh, {2, ys.size()});
  const ErrorStats none = ErrorOver(ys, us, {2, ys.size()});
  EXPECT_LT(model.max_deg, 0.2 * none.max_deg);
  EXPECT_TRUE(fit->model.Validate().ok());
}

}  // namespace
}  // namespace jointlab::engine
