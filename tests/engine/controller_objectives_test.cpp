// The controller's objectives: the exact gradients of cost (7) through the RKNN, the linear +
// neural and the grey-box model, of the optimal input's cost and of the network's fit (finite
// differences), and the whitening of the preview windows.
#include "jointlab/engine/controller.h"
#include "jointlab/engine/mlp.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>

#include "support/gradient_check.h"
#include "support/small_controller_models.h"

namespace jointlab::engine {
namespace {

using test_models::SmallLinearNeural;
using test_models::SmallModel;

std::vector<ControllerTrajectory> Set(int preview) {
  std::vector<ControllerTrajectory> set;
  for (int j = 0; j < 2; ++j) {
    ControllerTrajectory t;
    t.length = 40;
    t.washout = 5;
    t.weight = j ? 0.5 : 1.0;
    for (int k = 0; k < t.length + preview; ++k) t.r.push_back(std::sin(0.05 * k * (j + 1)));
    set.push_back(t);
  }
  return set;
}

// A training's progress as its callback reports it: the last count and how often it stepped
// back.

// A small grey-box joint model with every term active.
JointModel SmallJoint() {
  JointModel m;
  m.drive_states = 3;
  m.angle_scale = 0.01;
  m.step = 2e-3;
  m.theta = Eigen::VectorXd::Zero(JointModel::ParameterCount(3));
  SplitMix64 rng(5);
  for (int i = 0; i < m.theta.size(); ++i) m.theta[i] = 0.4 * (rng.Uniform() - 0.5);
  m.theta[0] = -1.4;  // a_vv
  m.theta[2] = 1.0;   // a_ve
  return m;
}

// A stable servo on a spring with a gap and friction (scaled units, time_scale 0.02 s).

std::vector<ControllerTrajectory> SmallSet(int L, int preview) {
  std::vector<ControllerTrajectory> set;
  for (int i = 0; i < 2; ++i) {
    ControllerTrajectory t;
    t.length = L;
    t.washout = 5;
    t.weight = i == 0 ? 1.0 : 0.5;
    for (int k = 0; k < L + preview; ++k) t.r.push_back(std::sin(0.07 * k + i) * (1.0 + 0.3 * i));
    set.push_back(std::move(t));
  }
  return set;
}

TEST(ControllerGradientTest, MatchesFiniteDifferences) {
  for (ControllerForm form : {ControllerForm::kResidual, ControllerForm::kDirect})
    for (double emphasis : {0.0, 0.05}) {
      SCOPED_TRACE(emphasis);
      ControllerModel c;
      c.preview = 4;
      c.hidden = 3;
      c.form = form;
      ControllerOptions o;
      o.lambda2 = 1e-3;
      o.lambda3 = 0.3;
      o.lambda_u = 0.2;
      o.emphasis = emphasis;  // the quartic peak term: comparable to the squared term here
      o.emphasis_knee = 0.5;
      ControllerObjective obj(SmallModel(), c, Set(c.preview), o);
      Eigen::VectorXd theta = InitControllerParameters(c, 5);
      SplitMix64 rng(3);
      for (int i = 0; i < theta.size(); ++i)
        theta[i] += 0.3 * rng.Normal();  // off the zero output weights
      EXPECT_LT(jointlab::testing::ObjectiveGradientError(obj, theta), 1e-6);
      // The weight term pulled toward an anchor (the sharpened refit's fine-tuning).
      Eigen::VectorXd anchor = theta;
      for (int i = 0; i < anchor.size(); ++i) anchor[i] += 0.2 * rng.Normal();
      obj.SetAnchor(anchor);
      EXPECT_LT(jointlab::testing::ObjectiveGradientError(obj, theta), 1e-6) << "anchored";
    }
}

// A linear + neural model of a lagging position loop (data unit: m): OE(2) with unit DC gain and
// a random correction network on the input's rate.

TEST(ControllerGradientTest, ThroughTheLinearNeuralModelMatchesFiniteDifferences) {
  for (bool active : {false, true}) {
    SCOPED_TRACE(active);
    ControllerModel c;
    c.preview = 4;
    c.hidden = 3;
    c.angle_scale = 0.05;  // m; the trajectories below are scaled by it
    ControllerOptions o;
    o.lambda2 = 1e-3;
    o.lambda3 = 0.3;
    o.lambda_u = 0.2;
    std::vector<ControllerTrajectory> set = Set(c.preview);
    for (ControllerTrajectory& t : set)
      for (double& v : t.r) v += 0.7;  // a position loop away from zero: the held past matters
    ControllerObjective obj(TrainingModel(SmallLinearNeural(active)), c, set, o);
    Eigen::VectorXd theta = InitControllerParameters(c, 5);
    SplitMix64 rng(3);
    for (int i = 0; i < theta.size(); ++i) theta[i] += 0.3 * rng.Normal();
    EXPECT_LT(jointlab::testing::ObjectiveGradientError(obj, theta), 1e-6);
  }
}

TEST(OptimalInputTest, GradientOfTheCorrectionsCostMatchesFiniteDifferences) {
  ControllerOptions o;
  o.emphasis = 2.0;
  o.emphasis_knee = 0.3;
  for (double max_step : {0.0, 0.01}) {
    for (const TrainingModel& model :
         {TrainingModel(SmallJoint()), TrainingModel(SmallLinearNeural(true))}) {
      OptimalInputObjective obj(model, 0.01, SmallSet(40, 4), o, max_step);
      SplitMix64 rng(3);
      Eigen::VectorXd d(obj.Dimension());
      for (int i = 0; i < d.size(); ++i) d[i] = 0.05 * (rng.Uniform() - 0.5);
      EXPECT_LT(jointlab::testing::ObjectiveGradientError(obj, d), 1e-6) << max_step;
    }
  }
}

TEST(OptimalInputTest, GradientOfTheDistillationMatchesFiniteDifferences) {
  ControllerModel c;
  c.preview = 4;
  c.hidden = 3;
  const std::vector<ControllerTrajectory> set = SmallSet(30, 4);
  std::vector<std::vector<double>> targets;
  for (const ControllerTrajectory& t : set) {
    targets.emplace_back();
    for (int k = 0; k < t.length; ++k) targets.back().push_back(0.1 * std::cos(0.2 * k));
  }
  DistillObjective obj(c, set, targets, 1e-3, 4);
  SplitMix64 rng(9);
  Eigen::VectorXd theta(c.Shape().ParameterCount());
  for (int i = 0; i < theta.size(); ++i) theta[i] = rng.Uniform() - 0.5;
  EXPECT_LT(jointlab::testing::ObjectiveGradientError(obj, theta), 1e-6);
}

// Through a grey-box model, the optimal input path beats the pass-through by far at every
// stage, and max_correction bounds the optimal input and the applied controller.

// The whitening makes the preview windows' covariance the identity, and a network trained on
// whitened windows, folded back, is the same function of the raw windows (the paper's network).
TEST(OptimalInputTest, WhiteningAndItsFoldKeepTheNetworksFunction) {
  const std::vector<ControllerTrajectory> set = SmallSet(60, 6);
  Eigen::MatrixXd T;
  Eigen::VectorXd mu;
  WhiteningOf(set, 6, 6, T, mu);
  ASSERT_EQ(T.rows(), 7);
  Eigen::MatrixXd cov = Eigen::MatrixXd::Zero(7, 7);
  double n = 0;
  for (const ControllerTrajectory& t : set)
    for (int k = t.washout; k < t.length - 6; ++k) {
      Eigen::VectorXd s(7);
      for (int j = 0; j < 7; ++j) s[j] = t.r[static_cast<size_t>(k + j)];
      const Eigen::VectorXd z = T * (s - mu);
      cov += z * z.transpose();
      n += 1;
    }
  cov /= n;
  // Each direction has unit variance, or (below the 1e-9 floor: these windows of a sinusoid span
  // two directions) is not blown up from nothing.
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(cov);
  int unit = 0;
  for (int i = 0; i < 7; ++i) {
    const double l = es.eigenvalues()[i];
    EXPECT_TRUE(std::fabs(l - 1.0) < 1e-6 || l < 1e-3) << l;
    unit += std::fabs(l - 1.0) < 1e-6 ? 1 : 0;
  }
  EXPECT_EQ(unit, 2);
  ControllerModel c;
  c.preview = 6;
  c.hidden = 4;
  Eigen::VectorXd theta(c.Shape().ParameterCount());
  SplitMix64 rng(11);
  for (int i = 0; i < theta.size(); ++i) theta[i] = rng.Uniform() - 0.5;
  Eigen::VectorXd folded = theta;
  FoldInputTransform(c.Shape(), T, mu, folded);
  const MlpView a(c.Shape(), theta.data()), b(c.Shape(), folded.data());
  const ControllerTrajectory& t = set[0];
  for (int k = 0; k < 20; ++k) {
    Eigen::VectorXd s(7);
    for (int j = 0; j < 7; ++j) s[j] = t.r[static_cast<size_t>(k + j)];
    const Eigen::VectorXd ga = (a.Wh * (T * (s - mu)) + a.bh).array().tanh().matrix();
    const Eigen::VectorXd gb = (b.Wh * s + b.bh).array().tanh().matrix();
    EXPECT_NEAR(a.Wo.row(0).dot(ga) + a.bo[0], b.Wo.row(0).dot(gb) + b.bo[0], 1e-9);
  }
  // The distillation's gradient in whitened coordinates.
  std::vector<std::vector<double>> targets;
  for (const ControllerTrajectory& tr : set) {
    targets.emplace_back();
    for (int k = 0; k < tr.length; ++k) targets.back().push_back(0.1 * std::sin(0.3 * k));
  }
  DistillObjective obj(c, set, targets, 1e-3, 6, T, mu);
  EXPECT_LT(jointlab::testing::ObjectiveGradientError(obj, 0.3 * theta), 1e-6);
}

}  // namespace
}  // namespace jointlab::engine
