#include "jointlab/study/bayes.h"

#include <cmath>

#include <gtest/gtest.h>

namespace jointlab::study {
namespace {

using nlohmann::json;

TEST(GaussianProcessTest, InterpolatesItsPointsAndIsUnsureFarFromThem) {
  Eigen::MatrixXd x(4, 1);
  x << 0.0, 0.3, 0.6, 1.0;
  Eigen::VectorXd y(4);
  for (int i = 0; i < 4; ++i) y(i) = std::sin(3 * x(i, 0));
  const GaussianProcess gp = GaussianProcess::Fit(x, y);
  for (int i = 0; i < 4; ++i) {
    double m = 0, sd = 0;
    gp.Predict(x.row(i), m, sd);
    EXPECT_NEAR(m, y(i), 0.05) << i;
  }
  double m_near = 0, sd_near = 0, m_mid = 0, sd_mid = 0;
  Eigen::RowVectorXd p(1);
  p << 0.31;
  gp.Predict(p, m_near, sd_near);
  p << 0.8;
  gp.Predict(p, m_mid, sd_mid);
  EXPECT_LT(sd_near, sd_mid);
}

TEST(GaussianProcessTest, PredictingManyAtOnceEqualsPredictingEachAndFitWithKeepsTheGridsChoice) {
  Eigen::MatrixXd x(30, 2);
  Eigen::VectorXd y(30);
  for (int i = 0; i < 30; ++i) {
    x(i, 0) = std::fmod(0.37 * i, 1.0);
    x(i, 1) = std::fmod(0.61 * i + 0.1, 1.0);
    y(i) = std::sin(4 * x(i, 0)) + x(i, 1) * x(i, 1);
  }
  const GaussianProcess gp = GaussianProcess::Fit(x, y);
  Eigen::MatrixXd p(50, 2);
  for (int j = 0; j < 50; ++j) {
    p(j, 0) = std::fmod(0.13 * j + 0.05, 1.0);
    p(j, 1) = std::fmod(0.29 * j, 1.0);
  }
  Eigen::VectorXd mean, sd;
  gp.PredictMany(p, mean, sd);
  ASSERT_EQ(mean.size(), 50);
  ASSERT_EQ(sd.size(), 50);
  for (int j = 0; j < 50; ++j) {
    double m = 0, s = 0;
    gp.Predict(p.row(j), m, s);
    EXPECT_NEAR(mean(j), m, 1e-10 * (1 + std::fabs(m))) << j;
    EXPECT_NEAR(sd(j), s, 1e-7 * (1 + s)) << j;
  }
  // The same hyperparameters given: the same predictions.
  const GaussianProcess again = GaussianProcess::FitWith(x, y, gp.length_scale(), gp.noise());
  Eigen::VectorXd mean2, sd2;
  again.PredictMany(p, mean2, sd2);
  EXPECT_LT((mean2 - mean).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((sd2 - sd).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(GaussianProcessTest, ExpectedImprovementGrowsWithUncertaintyAndWithAMeanBelowTheBest) {
  EXPECT_NEAR(ExpectedImprovement(1.0, 0.0, 2.0), 1.0, 1e-15);
  EXPECT_EQ(ExpectedImprovement(3.0, 0.0, 2.0), 0.0);
  EXPECT_GT(ExpectedImprovement(2.0, 1.0, 2.0), ExpectedImprovement(2.0, 0.5, 2.0));
  EXPECT_GT(ExpectedImprovement(1.0, 0.5, 2.0), ExpectedImprovement(1.5, 0.5, 2.0));
  // At mean = best: sd * phi(0).
  EXPECT_NEAR(ExpectedImprovement(2.0, 1.0, 2.0), 1.0 / std::sqrt(2 * M_PI), 1e-15);
}

// A 2-parameter grid (9 x 9 = 81 points) of a smooth bowl with its minimum off-centre: the
// Bayesian method, one configuration at a time after 5 random ones, finds the grid's best in at
// most half of its points.
TEST(BayesianSearchTest, FindsTheGridsBestInAtMostHalfTheJobs) {
  const json doc = {{"type", "study"},
                    {"base", {{"type", "identify"}}},
                    {"parameters",
                     {{"a", {{"range", {0, 8}}, {"count", 9}}},
                      {"b", {{"range", {1e-3, 1e1}}, {"count", 9}, {"log", true}}}}},
                    {"method", "bayesian"},
                    {"budget", 40},
                    {"initial", 5},
                    {"objective", {{"metric", "f"}}}};
  auto s = ParseStudySpec(doc, [](const std::string&) { return false; });
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  const auto f = [](const Configuration& c) {
    const double a = c.values[0].get<double>(), b = std::log10(c.values[1].get<double>());
    return (a - 5.0) * (a - 5.0) / 4.0 + (b + 1.5) * (b + 1.5) + 0.3 * std::sin(a);
  };
  double grid_best = 1e300;
  for (const Configuration& c : GridConfigurations(*s)) grid_best = std::min(grid_best, f(c));
  std::vector<ConfigState> configs;
  int reached_at = -1;
  for (int round = 0; round < 100; ++round) {
    const StudyStep step = PlanStudy(*s, configs);
    if (step.done) break;
    for (const Configuration& c : step.add) {
      configs.push_back({c, {{"j", 0, "succeeded", "", {{"f", f(c)}}}}});
      if (reached_at < 0 && f(c) <= grid_best) reached_at = static_cast<int>(configs.size());
    }
  }
  EXPECT_EQ(configs.size(), 40u);
  ASSERT_GT(reached_at, 0) << "never reached the grid's best";
  EXPECT_LE(reached_at, 40) << "more than half of the grid's 81 jobs";
  std::printf("# bayesian reached the 81-point grid's best after %d configurations\n", reached_at);
}

TEST(BayesianSearchTest, ContinuousSpacesAndBatchesGiveDistinctProposalsInRange) {
  const json doc = {
      {"type", "study"},
      {"base", {{"type", "identify"}}},
      {"parameters", {{"a", {{"uniform", {-2, 2}}}}, {"b", {{"log_uniform", {1e-4, 1}}}}}},
      {"method", "bayesian"},
      {"budget", 12},
      {"initial", 4},
      {"batch", 3},
      {"objective", {{"metric", "f"}}}};
  auto s = ParseStudySpec(doc, [](const std::string&) { return false; });
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  std::vector<Configuration> obs = RandomConfigurations(*s, 4, 3);
  std::vector<double> means;
  for (const Configuration& c : obs)
    means.push_back(c.values[0].get<double>() * c.values[0].get<double>());
  const auto next = ProposeBayesian(*s, obs, means, {}, 3, 11);
  ASSERT_EQ(next.size(), 3u);
  for (size_t i = 0; i < next.size(); ++i) {
    EXPECT_GE(next[i].values[0].get<double>(), -2);
    EXPECT_LE(next[i].values[0].get<double>(), 2);
    EXPECT_GE(next[i].values[1].get<double>(), 1e-4);
    for (size_t j = 0; j < i; ++j) EXPECT_FALSE(next[i] == next[j]);
  }
}

// A caller that stops (a server shutting down, a cancelled study) is asked between proposals
// and between blocks of candidates, and gets what was proposed so far, marked interrupted.
TEST(BayesianSearchTest, AKeepGoingThatSaysStopEndsTheProposalsEarlyAndSaysSo) {
  const json doc = {{"type", "study"},
                    {"base", {{"type", "identify"}}},
                    {"parameters", {{"a", {{"uniform", {-2, 2}}}}, {"b", {{"uniform", {0, 1}}}}}},
                    {"method", "bayesian"},
                    {"budget", 40},
                    {"initial", 20},
                    {"batch", 8},
                    {"objective", {{"metric", "f"}}}};
  auto s = ParseStudySpec(doc, [](const std::string&) { return false; });
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  std::vector<Configuration> obs = RandomConfigurations(*s, 20, 5);
  std::vector<double> means;
  for (const Configuration& c : obs) means.push_back(std::fabs(c.values[0].get<double>()));
  // Uninterrupted: 8 proposals, keep_going asked before each and between candidate blocks
  // (5 000 continuous candidates: 5 blocks of 1 024).
  int asked = 0;
  bool interrupted = true;
  auto all = ProposeBayesian(
      *s, obs, means, {}, 8, 3, [&] { return ++asked > 0; }, &interrupted);
  EXPECT_EQ(all.size(), 8u);
  EXPECT_FALSE(interrupted);
  EXPECT_EQ(asked, 8 * 5);
  // Stopped after the third proposal's first block: two proposals, interrupted.
  int left = 2 * 5 + 1;
  auto part = ProposeBayesian(
      *s, obs, means, {}, 8, 3, [&] { return left-- > 0; }, &interrupted);
  EXPECT_TRUE(interrupted);
  ASSERT_EQ(part.size(), 2u);
  EXPECT_TRUE(part[0] == all[0]);
  EXPECT_TRUE(part[1] == all[1]);
  // A plan step that was interrupted is never the study's last.
  std::vector<ConfigState> configs;
  for (size_t i = 0; i < obs.size(); ++i) {
    ConfigState c;
    c.config = obs[i];
    ChildState ch;
    ch.id = "c" + std::to_string(i);
    ch.status = "succeeded";
    ch.metrics["f"] = means[i];
    c.children.push_back(ch);
    configs.push_back(c);
  }
  const StudyStep stopped = PlanStudy(*s, configs, [] { return false; });
  EXPECT_TRUE(stopped.interrupted);
  EXPECT_TRUE(stopped.add.empty());
  EXPECT_FALSE(stopped.done);
  const StudyStep step = PlanStudy(*s, configs);
  EXPECT_FALSE(step.interrupted);
  EXPECT_EQ(step.add.size(), 8u);
}

}  // namespace
}  // namespace jointlab::study
