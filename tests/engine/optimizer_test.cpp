#include "jointlab/engine/optimizer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <string>

namespace jointlab::engine {
namespace {

// The extended Rosenbrock function (minimum 0 at x = 1), optionally with a gradient of the
// wrong sign (no step along its "descent" direction lowers f) or undefined beyond |x| > limit.
class Rosenbrock : public Objective {
 public:
  explicit Rosenbrock(int n, bool wrong_gradient = false, double limit = 1e300)
      : n_(n), wrong_(wrong_gradient), limit_(limit) {}
  int Dimension() const override { return n_; }
  bool Evaluate(const Eigen::VectorXd& x, double& f, Eigen::VectorXd& g) override {
    if (x.cwiseAbs().maxCoeff() > limit_) return false;
    f = 0.0;
    g.setZero(n_);
    for (int i = 0; i + 1 < n_; ++i) {
      const double a = x[i + 1] - x[i] * x[i], b = 1.0 - x[i];
      f += 100.0 * a * a + b * b;
      g[i] += -400.0 * a * x[i] - 2.0 * b;
      g[i + 1] += 200.0 * a;
    }
    if (wrong_) g = -g;
    return true;
  }

 private:
  int n_;
  bool wrong_;
  double limit_;
};

Eigen::VectorXd Start(int n) {
  Eigen::VectorXd x(n);
  for (int i = 0; i < n; ++i) x[i] = i % 2 ? 1.0 : -1.2;
  return x;
}

OptimizerOptions With(OptimizerMethod m, int iterations) {
  OptimizerOptions o;
  o.method = m;
  o.max_iterations = iterations;
  return o;
}

class OptimizerTest : public ::testing::TestWithParam<OptimizerMethod> {};

TEST_P(OptimizerTest, ConvergesOnRosenbrockAndSaysSo) {
  Rosenbrock f(6);
  Eigen::VectorXd x = Start(6);
  auto r = Minimize(f, x, With(GetParam(), 2000));
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->termination, Termination::kConverged) << r->BriefReport();
  EXPECT_TRUE(r->converged);
  EXPECT_FALSE(r->cancelled);
  EXPECT_EQ(r->method, GetParam());
  EXPECT_LT(r->final_objective, 1e-8);
  EXPECT_LT((x - Eigen::VectorXd::Ones(6)).norm(), 1e-3);
  EXPECT_GT(r->initial_objective, r->final_objective);
  const std::string brief = r->BriefReport();
  EXPECT_NE(brief.find(GetParam() == OptimizerMethod::kIpopt ? "Ipopt: converged"
                                                             : "L-BFGS: "
                                                               "converged"),
            std::string::npos)
      << brief;
  EXPECT_NE(brief.find(std::to_string(r->iterations) + " iterations"), std::string::npos);
  const std::string full = r->FullReport();
  EXPECT_EQ(full.rfind(brief, 0), 0u);
  EXPECT_NE(full.find("in objective evaluations"), std::string::npos);
  EXPECT_NE(full.find("last "), std::string::npos);
}

TEST_P(OptimizerTest, StopsAtTheIterationLimit) {
  Rosenbrock f(6);
  Eigen::VectorXd x = Start(6);
  auto r = Minimize(f, x, With(GetParam(), 3));
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->termination, Termination::kIterationLimit) << r->BriefReport();
  EXPECT_FALSE(r->converged);
  EXPECT_LE(r->iterations, 3);
  EXPECT_NE(r->BriefReport().find("iteration_limit"), std::string::npos);
}

TEST_P(OptimizerTest, StopsWhenTheCallbackSaysSo) {
  Rosenbrock f(6);
  Eigen::VectorXd x = Start(6);
  int seen = 0;
  auto r = Minimize(f, x, With(GetParam(), 500), [&](int it, double) {
    seen = it;
    return it < 2;
  });
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->termination, Termination::kCancelled) << r->BriefReport();
  EXPECT_TRUE(r->cancelled);
  EXPECT_FALSE(r->converged);
  EXPECT_EQ(seen, 2);
}

TEST_P(OptimizerTest, ZeroIterationsEvaluatesTheStartOnly) {
  Rosenbrock f(4);
  Eigen::VectorXd x = Start(4);
  const Eigen::VectorXd x0 = x;
  auto r = Minimize(f, x, With(GetParam(), 0));
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->termination, Termination::kNotRun);
  EXPECT_EQ(r->iterations, 0);
  EXPECT_EQ(r->initial_objective, r->final_objective);
  EXPECT_EQ(x, x0);
}

INSTANTIATE_TEST_SUITE_P(BothBackEnds, OptimizerTest,
                         ::testing::Values(OptimizerMethod::kLbfgs, OptimizerMethod::kIpopt),
                         [](const auto& p) {
                           return std::string(p.param == OptimizerMethod::kIpopt ? "Ipopt"
                                                                                 : "Lbfgs");
                         });

TEST(OptimizerTest, AGradientThatPointsUphillEndsWithoutProgress) {
  // No step along the "descent" direction lowers f: the line search fails, the start is kept.
  // (L-BFGS used to take the step it had shrunk to zero and call it "converged".)
  Rosenbrock f(4, /*wrong_gradient=*/true);
  Eigen::VectorXd x = Start(4);
  const Eigen::VectorXd x0 = x;
  auto r = Minimize(f, x, With(OptimizerMethod::kLbfgs, 100));
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->termination, Termination::kNoProgress) << r->BriefReport();
  EXPECT_EQ(r->iterations, 0);
  EXPECT_EQ(x, x0);
}

TEST(OptimizerTest, AnObjectiveUndefinedAtTheStartIsAnError) {
  Rosenbrock f(4, false, /*limit=*/0.5);
  Eigen::VectorXd x = Start(4);
  EXPECT_FALSE(Minimize(f, x, With(OptimizerMethod::kLbfgs, 10)).ok());
}

TEST(OptimizerTest, EveryTerminationHasAName) {
  for (Termination t :
       {Termination::kNotRun, Termination::kConverged, Termination::kIterationLimit,
        Termination::kNoProgress, Termination::kCancelled, Termination::kNumericalFailure})
    EXPECT_GT(std::string(TerminationName(t)).size(), 3u);
  EXPECT_STREQ(TerminationName(Termination::kIterationLimit), "iteration_limit");
}

TEST(OptimizerTest, OptionsNameTheBadField) {
  OptimizerOptions o;
  EXPECT_TRUE(o.Validate().ok());
  o.max_iterations = -1;
  EXPECT_EQ(o.Validate().field(), "iterations");
  o = OptimizerOptions{};
  o.tolerance = 0.0;
  EXPECT_EQ(o.Validate().field(), "tolerance");
  o = OptimizerOptions{};
  o.lbfgs_memory = 0;
  EXPECT_EQ(o.Validate().field(), "lbfgs_memory");
}

}  // namespace
}  // namespace jointlab::engine
