// The grey-box joint model: finite-difference checks of its adjoint (parameters, input, initial
// state) at both drive sizes and several lengths, its symmetries, and a fit on the paper's joint.
#include "jointlab/engine/joint_model.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "jointlab/check.h"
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
Eigen::VectorXd Busy(int nd, uint64_t seed, bool gravity = false, bool lost_motion = false) {
  const int np = JointModel::ParameterCount(nd, gravity, lost_motion);
  Eigen::VectorXd t(np);
  SplitMix64 rng(seed);
  for (int i = 0; i < np; ++i) t[i] = 0.6 * (rng.Uniform() - 0.5);
  const std::vector<std::string> names = JointModel::ParameterNames(nd, gravity, lost_motion);
  for (int i = 0; i < np; ++i) {
    if (names[static_cast<size_t>(i)] == "a_vv") t[i] = -1.4;
    if (names[static_cast<size_t>(i)] == "a_ve") t[i] = 1.0;
    if (names[static_cast<size_t>(i)] == "raw_gap") t[i] = std::log(std::expm1(0.05));
    if (names[static_cast<size_t>(i)] == "raw_smoothing") t[i] = std::log(std::expm1(0.02));
    if (names[static_cast<size_t>(i)] == "raw_coulomb") t[i] = std::log(std::expm1(0.05));
    if (names[static_cast<size_t>(i)] == "raw_eps") t[i] = std::log(std::expm1(0.01));
    if (names[static_cast<size_t>(i)] == "gravity_sin") t[i] = 0.4;
    if (names[static_cast<size_t>(i)] == "gravity_cos") t[i] = -0.3;
    // The wider dead zone inside the waves' gap excursions: both springs act.
    if (names[static_cast<size_t>(i)] == "raw_lost_motion") t[i] = std::log(std::expm1(0.1));
    if (names[static_cast<size_t>(i)] == "raw_stiffening") t[i] = std::log(std::expm1(2.0));
  }
  return t;
}

// (drive states, samples, substeps, gravity, lost motion)
class JointGradientTest : public ::testing::TestWithParam<std::tuple<int, int, int, bool, bool>> {};

TEST_P(JointGradientTest, ParametersInputAndInitialState) {
  const auto [nd, n, substeps, gravity, lost_motion] = GetParam();
  JointModel m;
  m.drive_states = nd;
  m.substeps = substeps;
  m.step = 2e-3;
  m.time_scale = 0.02;
  m.gravity = gravity;
  m.lost_motion = lost_motion;
  m.angle_scale = 0.5;  // the gravity angle turns by 0.5 rad per scaled unit
  const Eigen::VectorXd theta = Busy(nd, 7 + static_cast<uint64_t>(n), gravity, lost_motion);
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
    ::testing::Values(
        std::make_tuple(2, 5, 1, false, false), std::make_tuple(3, 5, 2, false, false),
        std::make_tuple(2, 60, 2, false, false), std::make_tuple(3, 60, 1, false, false),
        std::make_tuple(3, 300, 3, false, false), std::make_tuple(2, 5, 1, true, false),
        std::make_tuple(3, 60, 2, true, false), std::make_tuple(3, 300, 4, true, false),
        std::make_tuple(2, 5, 1, false, true), std::make_tuple(3, 60, 2, false, true),
        std::make_tuple(3, 300, 2, false, true), std::make_tuple(3, 60, 4, true, true)));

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
// The inverse along a smooth reference: the model driven by r + d follows r (10x better than on
// u = r here; checked at 5x), for both drive structures, with and without gravity; nothing for a
// too short reference or a smoothing factor below 1; and odd like the model (the inverse of -r is
// -d).
TEST(JointModelTest, ItsInverseCorrectionMakesItFollowTheReference) {
  auto isp = [](double y) { return std::log(std::expm1(y)); };
  for (int nd : {2, 3})
    for (int structure : {0, 1, 2}) {
      const bool gravity = structure == 1, lost_motion = structure == 2;
      JointModel m;
      m.drive_states = nd;
      m.gravity = gravity;
      m.lost_motion = lost_motion;
      m.angle_scale = 0.01;
      m.step = 2e-3;
      m.substeps = 4;
      // A stiff servo on a spring with a gap, Coulomb and viscous friction (scaled units).
      m.theta = Eigen::VectorXd::Zero(JointModel::ParameterCount(nd, gravity, lost_motion));
      const std::vector<std::string> names = JointModel::ParameterNames(nd, gravity, lost_motion);
      for (size_t i = 0; i < names.size(); ++i) {
        const std::string& n = names[i];
        double& t = m.theta[static_cast<Eigen::Index>(i)];
        if (n == "a_vv") t = -12.0;
        if (n == "a_ve") t = 60.0;
        if (n == "a_vg") t = -50.0;  // the servo mostly on the motor side: a stable loop
        if (n == "a_zz") t = -2.0;
        if (n == "a_ze") t = 1.0;
        if (n == "a_vz") t = 0.5;
        if (n == "raw_spring") t = isp(40.0);
        if (n == "raw_damper") t = isp(0.5);
        if (n == "raw_gap") t = isp(0.02);
        if (n == "raw_smoothing") t = isp(0.005);
        if (n == "raw_coulomb") t = isp(0.3);
        if (n == "raw_viscous") t = isp(0.05);
        if (n == "raw_eps") t = isp(0.01);
        if (n == "gravity_sin") t = 0.2;
        if (n == "gravity_cos") t = 0.1;
        if (n == "raw_stiffening") t = isp(120.0);
        if (n == "raw_lost_motion") t = isp(0.01);
      }
      ASSERT_TRUE(m.Validate().ok()) << m.Validate().ToString();
      std::vector<double> r(1500);
      for (size_t k = 0; k < r.size(); ++k) {
        const double t = static_cast<double>(k) * m.step;
        r[k] = 0.009 * (1.0 - std::cos(2.0 * 3.14159265358979 * t)) * std::min(1.0, t / 0.3);
      }
      const std::vector<double> d = m.InverseCorrection(r, 1.0);
      ASSERT_EQ(d.size(), r.size()) << nd << " " << structure;
      std::vector<double> u(r.size()), neg(r.size());
      for (size_t k = 0; k < r.size(); ++k) {
        u[k] = r[k] + d[k];
        neg[k] = -r[k];
      }
      const SampleWindow after{300, r.size()};
      const ErrorStats pass = ErrorOver(r, m.SimulateFromRest(r), after);
      const ErrorStats inverse = ErrorOver(r, m.SimulateFromRest(u), after);
      EXPECT_LT(inverse.max_deg, 0.2 * pass.max_deg)
          << nd << " states, structure " << structure << ": " << inverse.max_deg << " against "
          << pass.max_deg;
      std::printf(
          "# %d drive states, gravity %d, lost motion %d: max error %.3g deg with the inverse, "
          "%.3g on u = r\n",
          nd, gravity ? 1 : 0, lost_motion ? 1 : 0, inverse.max_deg, pass.max_deg);
      if (!gravity) {  // gravity depends on the absolute angle: not odd
        const std::vector<double> dn = m.InverseCorrection(neg, 1.0);
        ASSERT_EQ(dn.size(), d.size());
        for (size_t k = 0; k < d.size(); ++k) EXPECT_NEAR(dn[k], -d[k], 1e-12);
      }
      EXPECT_TRUE(m.InverseCorrection({0.0, 0.001}, 1.0).empty());
      EXPECT_TRUE(m.InverseCorrection(r, 0.5).empty());
    }
}

// 1.5 s of the paper's sine through a plant (1 ms samples).
PlantRun SineRun(const PlantParams& params) {
  auto plant = Plant::Create(params, PlantOptions{});
  JL_DEMAND(plant.ok(), "the test's plant parameters are valid");
  ReferenceSpec rs;
  rs.duration = 1.5;
  auto r = SampleReference(rs, 1e-3);
  JL_DEMAND(r.ok(), "the test's reference is valid");
  return plant->Simulate(*r);
}

// Samples [from, to) of a run as a measured record.
MeasuredRecord Slice(const PlantRun& run, size_t from, size_t to, const char* name) {
  const auto a = static_cast<std::ptrdiff_t>(from), b = static_cast<std::ptrdiff_t>(to);
  return {name,
          1e-3,
          {run.u.begin() + a, run.u.begin() + b},
          {run.phi_A.begin() + a, run.phi_A.begin() + b}};
}

TEST(JointModelTest, FitsThePaperJoint) {
  const PlantRun run = SineRun(PlantParams{});
  const MeasuredRecord window = Slice(run, 0, 1000, "window");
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

// A joint whose spring is soft past the backlash and stiff only beyond its lost motion (the
// paper's structure with half the Coulomb friction and offset torque): fitted on 0..1 s with
// and without lost motion, scored on 1..1.5 s that neither saw. The spring with lost motion
// predicts the hold-out better (measured: 0.0076 against 0.0117 deg RMS at 2 substeps), and
// "auto" keeps it, judged on the hold-out given as the selection record.
TEST(JointModelTest, LostMotionIsFittedWhereTheJointHasIt) {
  PlantParams pp;
  pp.tau_C0 = 250.0;
  pp.tau_E0 = 100.0;
  const PlantRun run = SineRun(pp);
  const MeasuredRecord window = Slice(run, 0, 1000, "window");
  const MeasuredRecord holdout = Slice(run, 1000, run.u.size(), "holdout");
  const std::vector<double> us = ResampleLinear(holdout.u, 1e-3, 2e-3);
  const std::vector<double> ys = ResampleLinear(holdout.y, 1e-3, 2e-3);
  double err[2] = {0.0, 0.0};
  for (int lm = 0; lm < 2; ++lm) {
    JointFitOptions o;
    o.substeps = 2;
    o.lost_motion = lm ? JointLostMotion::kOn : JointLostMotion::kOff;
    auto fit = FitJointModel({window}, {}, 2e-3, 0.02, 0.0, o);
    ASSERT_TRUE(fit.ok()) << fit.status().message();
    EXPECT_EQ(fit->model.lost_motion, lm == 1);
    EXPECT_EQ(static_cast<int>(fit->model.theta.size()), lm ? 19 : 17);
    err[lm] = ErrorOver(ys, fit->model.Simulate(us, ys), {2, ys.size()}).rms_deg;
  }
  std::printf("# hold-out RMS: %.4g deg without lost motion, %.4g deg with it\n", err[0], err[1]);
  EXPECT_LT(err[1], 0.7 * err[0]);
  JointFitOptions o;
  o.substeps = 2;  // (auto's default)
  auto fit = FitJointModel({window}, {holdout}, 2e-3, 0.02, 0.0, o);
  ASSERT_TRUE(fit.ok()) << fit.status().message();
  EXPECT_TRUE(fit->model.lost_motion) << fit->report.statement;
  EXPECT_NE(fit->report.statement.find("kept the spring with lost motion"), std::string::npos)
      << fit->report.statement;
}

}  // namespace
}  // namespace jointlab::engine
