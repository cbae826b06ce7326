// RKNN: finite-difference checks of the exact gradient through the RK4 rollout.
#include "jointlab/engine/rknn.h"

#include <gtest/gtest.h>

#include <cmath>

#include "jointlab/engine/identify.h"
#include "support/gradient_check.h"

namespace jointlab::engine {
namespace {

// Relative error of the analytic gradient against central differences, over every `stride`-th
// parameter (the one checker of tests/support).
double GradientError(Objective& obj, const Eigen::VectorXd& x0, double h = 1e-6, int stride = 1) {
  return jointlab::testing::ObjectiveGradientError(obj, x0, h, stride);
}

std::vector<double> Wave(int n, double f, double phase) {
  std::vector<double> v(static_cast<size_t>(n));
  for (int k = 0; k < n; ++k)
    v[static_cast<size_t>(k)] = std::sin(f * k + phase) + 0.3 * std::sin(3.1 * f * k);
  return v;
}

TEST(RknnGradientTest, SmallSizes) {
  RknnShape s;
  s.states = 2;
  s.hidden_f = 3;
  s.hidden_h = 2;
  s.hidden_i = 3;
  s.n1 = 2;
  s.n2 = 3;
  IdentifyOptions o;
  o.shape = s;
  o.shooting_window = 7;
  const int n = 40;
  RknnFitObjective obj(s, 0.1, Wave(n, 0.2, 0.0), Wave(n, 0.2, -0.4), FitSequences(o, n), 1e-3);
  const Eigen::VectorXd theta = InitRknnParameters(s, 3);
  EXPECT_LT(GradientError(obj, theta), 1e-6);
  // With the quartic emphasis term, and the single rollout without mirror.
  RknnFitObjective quartic(s, 0.1, Wave(n, 0.2, 0.0), Wave(n, 0.2, -0.4), FitSequences(o, n), 1e-3,
                           2.0, 0.05);
  EXPECT_LT(GradientError(quartic, theta), 1e-6);
  o.cost = FitCost::kSingleRollout;
  o.mirror = false;
  RknnFitObjective single(s, 0.1, Wave(n, 0.2, 0.0), Wave(n, 0.2, -0.4), FitSequences(o, n), 1e-3);
  EXPECT_LT(GradientError(single, theta), 1e-6);
}

TEST(RknnGradientTest, DefaultSizesPaperLength) {
  IdentifyOptions o;
  const int n = 500;
  RknnFitObjective obj(o.shape, 0.1, Wave(n, 0.0126, 0.0), Wave(n, 0.0126, -0.15),
                       FitSequences(o, n), 1e-7);
  const Eigen::VectorXd theta = InitRknnParameters(o.shape, 1);
  EXPECT_LT(GradientError(obj, theta, 1e-5, 5), 1e-6);
}

TEST(RknnGradientTest, InputGradientOfTheRollout) {
  RknnShape s;
  s.states = 3;
  s.hidden_f = 5;
  s.hidden_h = 4;
  const Eigen::VectorXd theta = InitRknnParameters(s, 7);
  RknnRollout roll(s);
  const int n = 30;
  std::vector<double> u = Wave(n, 0.3, 0.1), y(n), dy(n), du(n);
  Eigen::VectorXd x0 = Eigen::VectorXd::Constant(3, 0.2), dx0;
  for (int k = 0; k < n; ++k) dy[static_cast<size_t>(k)] = std::cos(0.7 * k);
  // L = sum dy_k * yhat_k; check dL/du and dL/dx0.
  auto loss = [&](const std::vector<double>& uu, const Eigen::VectorXd& xx) {
    roll.Forward(theta.data(), 0.2, xx, uu.data(), n, y.data());
    double l = 0;
    for (int k = 0; k < n; ++k) l += dy[static_cast<size_t>(k)] * y[static_cast<size_t>(k)];
    return l;
  };
  loss(u, x0);
  Eigen::VectorXd grad = Eigen::VectorXd::Zero(theta.size());
  roll.Backward(theta.data(), 0.2, dy.data(), grad.data(), dx0, du.data());
  const std::vector<double> fdu = jointlab::testing::CentralDifferences(
      [&](const std::vector<double>& uu) { return loss(uu, x0); }, u, 1e-6, 3);
  EXPECT_LT(jointlab::testing::RelativeError(du, fdu, 3), 1e-6);
  const Eigen::VectorXd fdx = jointlab::testing::CentralDifferences(
      [&](const Eigen::VectorXd& xx) { return loss(u, xx); }, x0);
  EXPECT_LT(jointlab::testing::RelativeError(dx0, fdx), 1e-6);
}

}  // namespace
}  // namespace jointlab::engine
