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

}  // namespace
}  // namespace jointlab::study
