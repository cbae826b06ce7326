#include "jointlab/study/stats.h"

#include <cmath>
#include <limits>

#include <gtest/gtest.h>

namespace jointlab::study {
namespace {

TEST(StatsTest, IncompleteBetaMatchesClosedForms) {
  // I_x(2, 3) = sum_{j=2}^{4} C(4, j) x^j (1 - x)^(4 - j); at 1/2: 11/16.
  EXPECT_NEAR(IncompleteBeta(2, 3, 0.5), 0.6875, 1e-14);
  for (double x : {0.01, 0.2, 0.7, 0.99}) {
    const double closed = 6 * x * x * (1 - x) * (1 - x) + 4 * x * x * x * (1 - x) + x * x * x * x;
    EXPECT_NEAR(IncompleteBeta(2, 3, x), closed, 1e-13) << x;
    EXPECT_NEAR(IncompleteBeta(1, 1, x), x, 1e-14);  // uniform
  }
  EXPECT_EQ(IncompleteBeta(2, 3, 0), 0);
  EXPECT_EQ(IncompleteBeta(2, 3, 1), 1);
  EXPECT_TRUE(std::isnan(IncompleteBeta(-1, 3, 0.5)));
}

TEST(StatsTest, StudentTQuantilesMatchTheTables) {
  // Two-sided 95 % critical values (any statistics table).
  EXPECT_NEAR(StudentTQuantile(0.975, 1), 12.706204736, 1e-8);
  EXPECT_NEAR(StudentTQuantile(0.975, 2), 4.302652730, 1e-8);
  EXPECT_NEAR(StudentTQuantile(0.975, 4), 2.776445105, 1e-8);
  EXPECT_NEAR(StudentTQuantile(0.975, 11), 2.200985160, 1e-8);
  EXPECT_NEAR(StudentTQuantile(0.975, 30), 2.042272456, 1e-8);
  EXPECT_NEAR(StudentTQuantile(0.995, 9), 3.249835541, 1e-8);
  EXPECT_NEAR(StudentTQuantile(0.025, 4), -2.776445105, 1e-8);
  EXPECT_EQ(StudentTQuantile(0.5, 3), 0.0);
  // The Cauchy distribution (df 1) in closed form: F(t) = 1/2 + atan(t)/pi.
  for (double t : {-3.0, -0.5, 0.2, 7.0})
    EXPECT_NEAR(StudentTCdf(t, 1), 0.5 + std::atan(t) / M_PI, 1e-13) << t;
  EXPECT_TRUE(std::isnan(StudentTQuantile(1.0, 3)));
  EXPECT_TRUE(std::isnan(StudentTQuantile(0.5, 0)));
}

TEST(StatsTest, SummarizeUsesNMinusOneAndTheTInterval) {
  const Summary s = Summarize({1, 2, 3, 4});
  EXPECT_EQ(s.n, 4);
  EXPECT_DOUBLE_EQ(s.mean, 2.5);
  EXPECT_NEAR(s.std, std::sqrt(5.0 / 3.0), 1e-15);
  EXPECT_EQ(s.min, 1);
  EXPECT_EQ(s.max, 4);
  const double half = 3.182446305284263 * std::sqrt(5.0 / 3.0) / 2.0;
  EXPECT_NEAR(s.ci_low, 2.5 - half, 1e-9);
  EXPECT_NEAR(s.ci_high, 2.5 + half, 1e-9);
}

TEST(StatsTest, SummarizeLeavesNonFiniteValuesOutAndSaysWhatItCannotKnow) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const Summary s = Summarize({2.0, nan, std::numeric_limits<double>::infinity(), 4.0});
  EXPECT_EQ(s.n, 2);
  EXPECT_DOUBLE_EQ(s.mean, 3.0);
  EXPECT_NEAR(s.std, std::sqrt(2.0), 1e-15);
  const Summary one = Summarize({5.0});
  EXPECT_EQ(one.n, 1);
  EXPECT_EQ(one.mean, 5.0);
  EXPECT_TRUE(std::isnan(one.std));
  EXPECT_TRUE(std::isnan(one.ci_low));
  const Summary none = Summarize({});
  EXPECT_EQ(none.n, 0);
  EXPECT_TRUE(std::isnan(none.mean));
}

}  // namespace
}  // namespace jointlab::study
