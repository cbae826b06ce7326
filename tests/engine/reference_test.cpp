// References: each kind sampled against its formula, seeds, offsets, resampling, validation.
#include "jointlab/engine/reference.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace jointlab::engine {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

TEST(ReferenceTest, TheSineIsItsFormulaWithTheOffset) {
  ReferenceSpec s;
  s.duration = 1.0;
  s.amplitude_deg = 0.5;
  s.frequency_hz = 2.0;
  s.phase_deg = 30.0;
  s.offset_deg = 1.0;
  auto r = SampleReference(s, 1e-3);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_EQ(r->size(), 1000u);
  for (size_t k = 0; k < r->size(); k += 37) {
    const double t = static_cast<double>(k) * 1e-3;
    EXPECT_NEAR((*r)[k], 1.0 * kDeg + 0.5 * kDeg * std::sin(2 * kPi * 2.0 * t + 30.0 * kDeg), 1e-15)
        << k;
  }
}

TEST(ReferenceTest, AChirpSweepsFromF0ToF1) {
  ReferenceSpec s;
  s.kind = ReferenceKind::kChirp;
  s.duration = 2.0;
  s.f0_hz = 0.5;
  s.f1_hz = 3.0;
  auto r = SampleReference(s, 1e-3);
  ASSERT_TRUE(r.ok());
  for (size_t k = 0; k < r->size(); k += 101) {
    const double t = static_cast<double>(k) * 1e-3;
    const double phase = 2 * kPi * (0.5 * t + (3.0 - 0.5) * t * t / (2 * 2.0));
    EXPECT_NEAR((*r)[k], s.amplitude_deg * kDeg * std::sin(phase), 1e-12) << k;
  }
}

TEST(ReferenceTest, AMultisineIsTheSumOfItsComponents) {
  ReferenceSpec s;
  s.kind = ReferenceKind::kMultisine;
  s.duration = 0.5;
  s.components = {{0.2, 1.0, 0.0}, {0.1, 7.0, 90.0}};
  auto r = SampleReference(s, 2e-3);
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(r->size(), 250u);
  for (size_t k = 0; k < r->size(); k += 13) {
    const double t = static_cast<double>(k) * 2e-3;
    const double want =
        0.2 * kDeg * std::sin(2 * kPi * t) + 0.1 * kDeg * std::sin(2 * kPi * 7.0 * t + kPi / 2);
    EXPECT_NEAR((*r)[k], want, 1e-15) << k;
  }
}

TEST(ReferenceTest, ARandomReferenceIsSeededAndScaledToItsPeak) {
  ReferenceSpec s;
  s.kind = ReferenceKind::kRandom;
  s.duration = 3.0;
  s.amplitude_deg = 0.8;
  auto a = SampleReference(s, 1e-3), b = SampleReference(s, 1e-3);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(*a, *b);  // same seed, same samples
  double peak = 0.0;
  for (double v : *a) peak = std::max(peak, std::fabs(v));
  EXPECT_NEAR(peak, 0.8 * kDeg, 1e-12);
  s.seed = 2;
  auto c = SampleReference(s, 1e-3);
  ASSERT_TRUE(c.ok());
  EXPECT_NE(*a, *c);
  // A fade-in starts it from zero.
  s.fade_in = 0.5;
  auto f = SampleReference(s, 1e-3);
  ASSERT_TRUE(f.ok());
  EXPECT_EQ((*f)[0], 0.0);
}

TEST(ReferenceTest, SamplesAreResampledToThePeriod) {
  ReferenceSpec s;
  s.kind = ReferenceKind::kSamples;
  s.dt = 2e-3;
  s.values = {0.0, 1.0, 3.0, 3.0};  // 6 ms
  auto r = SampleReference(s, 1e-3);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  ASSERT_GE(r->size(), 7u);
  EXPECT_DOUBLE_EQ((*r)[0], 0.0);
  EXPECT_DOUBLE_EQ((*r)[1], 0.5);
  EXPECT_DOUBLE_EQ((*r)[2], 1.0);
  EXPECT_DOUBLE_EQ((*r)[3], 2.0);
  EXPECT_DOUBLE_EQ((*r)[6], 3.0);
}

TEST(ReferenceTest, ResampleLinearCoversTheSameSpan) {
  const std::vector<double> v = {0.0, 2.0, 4.0, 6.0, 8.0};  // 4 steps of 1 ms
  const std::vector<double> half = ResampleLinear(v, 1e-3, 2e-3);
  EXPECT_EQ(half, (std::vector<double>{0.0, 4.0, 8.0}));
  const std::vector<double> fine = ResampleLinear(v, 1e-3, 0.5e-3);
  ASSERT_EQ(fine.size(), 9u);
  for (size_t k = 0; k < fine.size(); ++k) EXPECT_NEAR(fine[k], static_cast<double>(k), 1e-12);
  EXPECT_EQ(ResampleLinear(v, 1e-3, 1e-3), v);
}

TEST(ReferenceTest, ValidationNamesTheField) {
  ReferenceSpec s;
  s.duration = 0.0;
  EXPECT_EQ(s.Validate().field(), "duration");
  s = ReferenceSpec{};
  s.frequency_hz = -1.0;
  EXPECT_EQ(s.Validate().field(), "frequency_hz");
  s = ReferenceSpec{};
  s.kind = ReferenceKind::kRandom;
  s.tones = 0;
  EXPECT_EQ(s.Validate().field(), "tones");
  s = ReferenceSpec{};
  s.kind = ReferenceKind::kSamples;
  EXPECT_EQ(s.Validate().field(), "values");
  s.values = {0.0, std::nan("")};
  EXPECT_FALSE(s.Validate().ok());
  EXPECT_FALSE(SampleReference(s, 1e-3).ok());
  EXPECT_TRUE(ReferenceSpec{}.Validate().ok());
}

}  // namespace
}  // namespace jointlab::engine
