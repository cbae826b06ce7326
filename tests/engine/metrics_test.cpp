// Error figures: values on known signals, windows, and non-finite samples that never vanish.
#include "jointlab/engine/metrics.h"

#include <cmath>
#include <limits>
#include <vector>

#include <gtest/gtest.h>

namespace jointlab::engine {
namespace {

constexpr double kNan = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

TEST(MetricsTest, ErrorOverGivesMaxAndRmsInDegrees) {
  const std::vector<double> a = {0.0, 0.0, 0.0, 0.0};
  const std::vector<double> b = {0.01, -0.02, 0.0, 0.03};
  const ErrorStats all = ErrorOver(a, b, {0, 4});
  EXPECT_EQ(all.samples, 4u);
  EXPECT_EQ(all.nonfinite, 0u);
  EXPECT_NEAR(all.max_deg, 0.03 * kRadToDeg, 1e-12);
  EXPECT_NEAR(all.rms_deg, std::sqrt((1e-4 + 4e-4 + 9e-4) / 4) * kRadToDeg, 1e-12);
  const ErrorStats part = ErrorOver(a, b, {1, 3});  // [1, 3)
  EXPECT_EQ(part.samples, 2u);
  EXPECT_NEAR(part.max_deg, 0.02 * kRadToDeg, 1e-12);
  const ErrorStats empty = ErrorOver(a, b, {3, 3});
  EXPECT_EQ(empty.samples, 0u);
  EXPECT_EQ(empty.max_deg, 0.0);
  EXPECT_EQ(empty.rms_deg, 0.0);
}

TEST(MetricsTest, ANonFiniteSampleMakesTheFiguresNaNAndIsCounted) {
  // The reproduction of the review: one NaN among small errors used to leave a finite maximum.
  std::vector<double> y(100, 0.0), yhat(100, 1e-4);
  yhat[40] = kNan;
  yhat[70] = kInf;
  const ErrorStats e = ErrorOver(y, yhat, {0, 100});
  EXPECT_TRUE(std::isnan(e.max_deg));
  EXPECT_TRUE(std::isnan(e.rms_deg));
  EXPECT_EQ(e.nonfinite, 2u);
  EXPECT_EQ(e.first_nonfinite, 40u);
  EXPECT_EQ(e.samples, 100u);
  // Outside the window it does not count.
  const ErrorStats before = ErrorOver(y, yhat, {0, 40});
  EXPECT_EQ(before.nonfinite, 0u);
  EXPECT_NEAR(before.max_deg, 1e-4 * kRadToDeg, 1e-12);
  // A NaN maximum fails the comparisons a guard or threshold makes, both ways.
  EXPECT_FALSE(e.max_deg <= 1.0);
  EXPECT_FALSE(e.max_deg >= 0.0);
}

TEST(MetricsTest, PeakToPeakAndFitPercentAreNaNOnNonFiniteSamples) {
  std::vector<double> y = {0.0, 1.0, -1.0, 0.5};
  EXPECT_NEAR(HalfPeakToPeakDeg(y, {0, 4}), 1.0 * kRadToDeg, 1e-12);
  std::vector<double> yhat = y;
  EXPECT_NEAR(FitPercent(y, yhat, {0, 4}), 100.0, 1e-12);
  yhat[2] = -0.5;
  const double fp = FitPercent(y, yhat, {0, 4});
  EXPECT_GT(fp, 0.0);
  EXPECT_LT(fp, 100.0);
  yhat[1] = kNan;
  EXPECT_TRUE(std::isnan(FitPercent(y, yhat, {0, 4})));
  y[3] = kInf;
  EXPECT_TRUE(std::isnan(HalfPeakToPeakDeg(y, {0, 4})));
  EXPECT_NEAR(HalfPeakToPeakDeg(y, {0, 3}), 1.0 * kRadToDeg, 1e-12);
}

TEST(MetricsTest, MaxKeepNanKeepsANaNOnceSeen) {
  double m = 0.0;
  for (double e : {0.1, kNan, 0.5, 0.2}) m = MaxKeepNan(m, e);
  EXPECT_TRUE(std::isnan(m));
  EXPECT_EQ(MaxKeepNan(0.1, 0.3), 0.3);
  EXPECT_EQ(MaxKeepNan(0.3, 0.1), 0.3);
  EXPECT_TRUE(std::isnan(MaxKeepNan(kNan, 1.0)));
}

TEST(MetricsTest, WindowOfClampsToTheSamples) {
  const SampleWindow w = WindowOf(0.5, 1.0, 0.1, 100);
  EXPECT_EQ(w.begin, 5u);
  EXPECT_EQ(w.end, 10u);
  const SampleWindow past = WindowOf(5.0, 20.0, 0.1, 100);
  EXPECT_EQ(past.begin, 50u);
  EXPECT_EQ(past.end, 100u);
  const SampleWindow reversed = WindowOf(2.0, 1.0, 0.1, 100);
  EXPECT_EQ(reversed.begin, reversed.end);
}

}  // namespace

// The reference's period, whole or fractional in samples, and none for a random or a constant
// one; the change of an error from one period to the next: 0 for one locked to the reference,
// the amplitude's order for an oscillation of its own.
TEST(MetricsTest, PeriodOfAReferenceAndTheChangeOfAnErrorOverIt) {
  const double dt = 1e-3;
  auto sine = [&](double f, size_t n) {
    std::vector<double> r(n);
    for (size_t k = 0; k < n; ++k)
      r[k] = 0.01 * std::sin(2 * M_PI * f * static_cast<double>(k) * dt);
    return r;
  };
  EXPECT_NEAR(PeriodOf(sine(1.0, 3000), 1500, 50), 1000.0, 1e-6);
  EXPECT_NEAR(PeriodOf(sine(0.6, 6000), 1000, 50), 1000.0 / 0.6, 0.01);
  EXPECT_NEAR(PeriodOf(sine(7.0, 3000), 0, 50), 1000.0 / 7.0, 0.01);
  EXPECT_EQ(PeriodOf(sine(1.0, 2000), 1500, 50), 0.0);  // half a period: cannot tell
  EXPECT_EQ(PeriodOf(std::vector<double>(3000, 0.2), 0, 50), 0.0);
  std::vector<double> noise(3000);
  uint64_t s = 12345;
  for (double& v : noise) {
    s = s * 6364136223846793005ULL + 1442695040888963407ULL;
    v = static_cast<double>(s >> 11) / 9007199254740992.0;
  }
  EXPECT_EQ(PeriodOf(noise, 0, 50), 0.0);
  std::vector<double> nan_ref = sine(1.0, 3000);
  nan_ref[2000] = std::nan("");
  EXPECT_EQ(PeriodOf(nan_ref, 0, 50), 0.0);

  // y = r lagging by a fixed phase: periodic error; plus a 7 Hz oscillation of 1e-3 rad.
  const std::vector<double> r = sine(1.0, 3000);
  std::vector<double> locked(3000), own(3000);
  for (size_t k = 0; k < 3000; ++k) {
    const double t = static_cast<double>(k) * dt;
    locked[k] = 0.0098 * std::sin(2 * M_PI * t - 0.05);
    own[k] = locked[k] + 1e-3 * std::sin(2 * M_PI * 7.3 * t);
  }
  EXPECT_LT(PeriodChangeMaxDeg(r, locked, 1500, 1000.0), 1e-9);
  EXPECT_NEAR(PeriodChangeMaxDeg(r, own, 1500, 1000.0), 2e-3 * std::sin(M_PI * 0.3) * kRadToDeg,
              2e-4 * kRadToDeg);
  EXPECT_LT(PeriodChangeMaxDeg(sine(0.6, 6000), sine(0.6, 6000), 1000, 1000.0 / 0.6), 1e-12);
  EXPECT_TRUE(std::isnan(PeriodChangeMaxDeg(r, own, 1500, 0.0)));
  EXPECT_TRUE(std::isnan(PeriodChangeMaxDeg(r, own, 2500, 1000.0)));
}

}  // namespace jointlab::engine
