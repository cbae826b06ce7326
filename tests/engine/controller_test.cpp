// Controller network: exact gradient through the RKNN (finite differences), pass-through start,
// online application consistent with training.
#include "jointlab/engine/controller.h"

#include <gtest/gtest.h>

#include <cmath>

namespace jointlab::engine {
namespace {

RknnModel SmallModel() {
  RknnModel m;
  m.shape.states = 3;
  m.shape.hidden_f = 5;
  m.shape.hidden_h = 4;
  m.shape.hidden_i = 3;
  m.shape.n1 = 2;
  m.shape.n2 = 2;
  m.scaling = {0.01, 2e-3, 0.02};
  m.theta = InitRknnParameters(m.shape, 11);
  return m;
}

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

TEST(ControllerModelTest, ValidateNamesTheFieldAndApplyDemandsIt) {
  ControllerModel m;
  m.theta = Eigen::VectorXd::Zero(m.Shape().ParameterCount());
  EXPECT_TRUE(m.Validate().ok());
  const std::vector<double> r(100, 0.01);
  EXPECT_EQ(m.Apply(r, 1e-3, 10, 100).size(), r.size());
  ControllerModel bad = m;
  bad.angle_scale = 0.0;
  EXPECT_EQ(bad.Validate().field(), "angle_scale");
  bad = m;
  bad.theta.resize(3);
  EXPECT_EQ(bad.Validate().field(), "theta");
  bad = m;
  bad.theta[0] = std::nan("");
  EXPECT_EQ(bad.Validate().field(), "theta");
  ControllerModel unscaled = m;
  unscaled.angle_scale = 0.0;
  EXPECT_DEATH((void)unscaled.Apply(r, 1e-3, 10, 100), "valid structure and weights");
  EXPECT_DEATH((void)m.Apply(r, 0.0, 10, 100), "spacing");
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
      Eigen::VectorXd g(theta.size()), tmp(theta.size());
      double f;
      ASSERT_TRUE(obj.Evaluate(theta, f, g));
      Eigen::VectorXd fd(theta.size());
      const double h = 1e-6;
      for (int i = 0; i < theta.size(); ++i) {
        Eigen::VectorXd xp = theta, xm = theta;
        xp[i] += h;
        xm[i] -= h;
        double fp, fm;
        obj.Evaluate(xp, fp, tmp);
        obj.Evaluate(xm, fm, tmp);
        fd[i] = (fp - fm) / (2 * h);
      }
      EXPECT_LT((g - fd).norm() / fd.norm(), 1e-6);
    }
}

TEST(ControllerTest, ResidualStartsAsPassThrough) {
  ControllerModel c;
  c.theta = InitControllerParameters(c, 1);
  std::vector<double> r(300);
  for (size_t k = 0; k < r.size(); ++k) r[k] = 0.009 * std::sin(0.0063 * static_cast<double>(k));
  const std::vector<double> u = c.Apply(r, 1e-3, 0, r.size());
  for (size_t k = 0; k < r.size(); ++k) EXPECT_EQ(u[k], r[k]);
}

TEST(ControllerTest, ApplyLeavesOutsideTheWindowAlone) {
  ControllerModel c;
  c.theta = InitControllerParameters(c, 1);
  SplitMix64 rng(2);
  for (int i = 0; i < c.theta.size(); ++i) c.theta[i] = 0.1 * rng.Normal();
  std::vector<double> r(200, 0.001);
  const std::vector<double> u = c.Apply(r, 1e-3, 50, 120);
  for (size_t k = 0; k < 50; ++k) EXPECT_EQ(u[k], r[k]);
  for (size_t k = 120; k < 200; ++k) EXPECT_EQ(u[k], r[k]);
  EXPECT_NE(u[60], r[60]);
}

TEST(ControllerTest, OptionsNameTheField) {
  ControllerOptions o;
  o.preview = 0;
  EXPECT_EQ(o.Validate().field(), "preview");
  o = ControllerOptions{};
  o.washout = 5.0;
  EXPECT_EQ(o.Validate().field(), "washout");
  o = ControllerOptions{};
  o.optimizer.max_iterations = -1;
  EXPECT_EQ(o.Validate().field(), "iterations");
  o = ControllerOptions{};
  o.emphasis = -1.0;
  EXPECT_EQ(o.Validate().field(), "emphasis");
  o = ControllerOptions{};
  o.emphasis_knee = 0.0;
  EXPECT_EQ(o.Validate().field(), "emphasis_knee");
}

}  // namespace
}  // namespace jointlab::engine
