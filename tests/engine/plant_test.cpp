// Plant: check values of paper-scenario.md section 1, RK4 order, branch boundaries, validation.
#include "jointlab/engine/plant.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "jointlab/engine/metrics.h"
#include "jointlab/engine/reference.h"
#include "jointlab/engine/rk4.h"

namespace jointlab::engine {
namespace {

constexpr double kPi = 3.14159265358979323846;

std::vector<double> PaperSine(size_t n) {
  std::vector<double> r(n);
  for (size_t k = 0; k < n; ++k)
    r[k] = 0.52 * kPi / 180.0 * std::sin(2.0 * kPi * 1.0 * static_cast<double>(k) * 1e-3);
  return r;
}

TEST(PlantTest, PaperCheckValues) {
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  ASSERT_TRUE(plant.ok());
  const std::vector<double> r = PaperSine(2500);
  const PlantRun run = plant->Simulate(r);
  ASSERT_EQ(run.size(), 2500u);
  const ErrorStats whole = ErrorOver(r, run.phi_A, WindowOf(0.0, 2.5, 1e-3, 2500));
  const ErrorStats late = ErrorOver(r, run.phi_A, WindowOf(1.5, 2.5, 1e-3, 2500));
  EXPECT_EQ(whole.samples, 2500u);
  EXPECT_EQ(late.samples, 1000u);
  EXPECT_NEAR(whole.max_deg, 0.1189, 5e-4);
  EXPECT_NEAR(whole.rms_deg, 0.0602, 5e-4);
  EXPECT_NEAR(late.max_deg, 0.0813, 5e-4);
  EXPECT_NEAR(late.rms_deg, 0.0601, 5e-4);
}

TEST(PlantTest, ConvergedInTheInternalStep) {
  PlantOptions fine;
  fine.internal_step = 2e-6;
  auto a = Plant::Create(PlantParams{}, PlantOptions{});
  auto b = Plant::Create(PlantParams{}, fine);
  ASSERT_TRUE(a.ok() && b.ok());
  const std::vector<double> r = PaperSine(2500);
  const PlantRun ra = a->Simulate(r), rb = b->Simulate(r);
  const ErrorStats d = ErrorOver(ra.phi_A, rb.phi_A, WindowOf(0, 2.5, 1e-3, 2500));
  EXPECT_LT(d.max_deg, 2e-4);
}

// dx/dt = A x for the undamped oscillator: x(t) = [cos t, -sin t] from [1, 0].
struct Vec2 {
  double a, b;
};
Vec2 operator+(Vec2 x, Vec2 y) {
  return {x.a + y.a, x.b + y.b};
}
Vec2 operator*(double s, Vec2 x) {
  return {s * x.a, s * x.b};
}

double Rk4Error(double h) {
  const auto f = [](Vec2 x) { return Vec2{x.b, -x.a}; };
  Vec2 x{1.0, 0.0};
  const int n = static_cast<int>(std::lround(2.0 / h));
  for (int i = 0; i < n; ++i) x = Rk4Step(f, x, h);
  return std::hypot(x.a - std::cos(2.0), x.b + std::sin(2.0));
}

TEST(Rk4Test, FourthOrder) {
  const double e1 = Rk4Error(0.1), e2 = Rk4Error(0.05), e3 = Rk4Error(0.025);
  EXPECT_NEAR(e1 / e2, 16.0, 1.0);
  EXPECT_NEAR(e2 / e3, 16.0, 0.5);
}

TEST(PlantTest, ContinuousStiffnessBranches) {
  PlantParams p;
  const double eps = 1e-12;
  EXPECT_EQ(StiffnessTorque(p, 0.0), 0.0);
  EXPECT_EQ(StiffnessTorque(p, p.phi_B), 0.0);
  EXPECT_EQ(StiffnessTorque(p, -p.phi_B), 0.0);
  EXPECT_NEAR(StiffnessTorque(p, p.phi_B + eps), p.c_LM * eps, 1e-9);
  // Lost motion to full contact: continuous in the default reading.
  const double at = p.c_LM * (p.phi_LM - p.phi_B);
  EXPECT_NEAR(StiffnessTorque(p, p.phi_LM), at, 1e-9);
  EXPECT_NEAR(StiffnessTorque(p, p.phi_LM + eps), p.tau_E0 + p.c_G * eps, 1e-6);
  EXPECT_NEAR(StiffnessTorque(p, -(p.phi_LM + 1e-4)), -(p.tau_E0 + p.c_G * 1e-4), 1e-9);
  EXPECT_NEAR(StiffnessTorque(p, -(p.phi_B + 1e-5)), -p.c_LM * 1e-5, 1e-9);
}

TEST(PlantTest, PrintedStiffnessBranches) {
  PlantParams p;
  p.stiffness = StiffnessModel::kPrinted;
  EXPECT_EQ(StiffnessTorque(p, p.phi_B), 0.0);
  const double d = 0.2e-3;
  EXPECT_DOUBLE_EQ(StiffnessTorque(p, d), p.c_LM * d - p.c_LM * p.phi_B / 2.0);
  EXPECT_DOUBLE_EQ(StiffnessTorque(p, -d), -p.c_LM * d + p.c_LM * p.phi_B / 2.0);
  EXPECT_DOUBLE_EQ(StiffnessTorque(p, p.phi_LM), p.c_LM * p.phi_LM - p.c_LM * p.phi_B / 2.0);
  const double d2 = 0.5e-3;
  EXPECT_DOUBLE_EQ(StiffnessTorque(p, d2), p.c_G * d2 + p.tau_E0);
  EXPECT_DOUBLE_EQ(StiffnessTorque(p, -d2), -p.c_G * d2 - p.tau_E0);
  // The printed reading jumps at phi_LM (by about 2.5 kNm with Table 1).
  const double jump = StiffnessTorque(p, p.phi_LM + 1e-15) - StiffnessTorque(p, p.phi_LM);
  EXPECT_NEAR(jump, p.c_G * p.phi_LM + p.tau_E0 - p.c_LM * (p.phi_LM - p.phi_B / 2), 1e-6);
  EXPECT_GT(jump, 2.0e3);
}

TEST(PlantTest, FrictionBranches) {
  PlantParams p;
  EXPECT_EQ(FrictionTorque(p, 0.0), 0.0);
  EXPECT_DOUBLE_EQ(FrictionTorque(p, 1e-9), p.R_G * 1e-9 + p.tau_C0);
  EXPECT_DOUBLE_EQ(FrictionTorque(p, -1e-9), -p.R_G * 1e-9 - p.tau_C0);
  EXPECT_DOUBLE_EQ(FrictionTorque(p, 0.01), p.R_G * 0.01 + p.tau_C0);
}

TEST(PlantTest, AtRestStaysAtRest) {
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  ASSERT_TRUE(plant.ok());
  const PlantRun run = plant->Simulate(std::vector<double>(100, 0.0));
  for (double y : run.phi_A) EXPECT_EQ(y, 0.0);
}

TEST(PlantTest, SymmetricUnderSignFlip) {
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  ASSERT_TRUE(plant.ok());
  std::vector<double> r = PaperSine(800), m(800);
  for (size_t k = 0; k < r.size(); ++k) m[k] = -r[k];
  const PlantRun a = plant->Simulate(r), b = plant->Simulate(m);
  for (size_t k = 0; k < r.size(); ++k) EXPECT_NEAR(a.phi_A[k], -b.phi_A[k], 1e-15);
}

// The README's reason a feed-forward cannot be accurate on the soft gear: in motion it amplifies
// a small input difference (here a 20 ms bump of 1e-5 deg at 1.5 .. 1.8 s, its largest effect in
// the settled window 2.5 .. 3.5 s; measured 30 x), where the paper's joint damps it (0.10 x).
double SettledGainOfAnInputBump(const PlantParams& params) {
  auto plant = Plant::Create(params, PlantOptions{});
  EXPECT_TRUE(plant.ok());
  const std::vector<double> r = PaperSine(3500);
  const PlantRun base = plant->Simulate(r);
  const double bump = 1e-5 * kPi / 180.0;
  double gain = 0.0;
  for (size_t start : {1500u, 1600u, 1700u, 1800u}) {
    std::vector<double> u = r;
    for (size_t k = start; k < start + 20; ++k) u[k] += bump;
    const PlantRun run = plant->Simulate(u);
    for (size_t k = 2500; k < r.size(); ++k)
      gain = std::fmax(gain, std::fabs(run.phi_A[k] - base.phi_A[k]) / bump);
  }
  return gain;
}

TEST(PlantTest, ASoftGearInMotionAmplifiesAnInputBumpThePapersJointDampsIt) {
  PlantParams soft;
  soft.phi_B = 0.30e-3;
  soft.phi_LM = 0.44e-3;
  soft.tau_C0 = 750.0;
  soft.c_G = 4.47e6;
  EXPECT_GT(SettledGainOfAnInputBump(soft), 10.0);
  EXPECT_LT(SettledGainOfAnInputBump(PlantParams{}), 0.5);
}

TEST(PlantTest, LoadTorqueDeflectsTheArm) {
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  ASSERT_TRUE(plant.ok());
  HeldSignal load{1e-3, std::vector<double>(1000, 2000.0)};
  ASSERT_TRUE(load.Validate().ok());
  const PlantRun run = plant->Simulate(std::vector<double>(1000, 0.0), &load);
  // A constant load is rejected by the integral action; the arm moves against it first.
  double min_y = 0.0;
  for (double y : run.phi_A) min_y = std::min(min_y, y);
  EXPECT_LT(min_y, -1e-6);
  EXPECT_LT(std::fabs(run.phi_A.back()), std::fabs(min_y));
}

TEST(PlantTest, AdvancePeriodMatchesSimulate) {
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  ASSERT_TRUE(plant.ok());
  const std::vector<double> r = PaperSine(50);
  const PlantRun run = plant->Simulate(r);
  PlantState x;
  for (size_t k = 0; k < r.size(); ++k) {
    EXPECT_EQ(x.phi_A, run.phi_A[k]);
    x = plant->AdvancePeriod(x, r[k], nullptr, static_cast<double>(k) * 1e-3);
  }
}

TEST(PlantTest, TheDerivativeIsTheModelsEquationsAndTheOneSimulateRuns) {
  const PlantParams p;
  // States in every branch: backlash, lost motion, gear stiffness; friction of either sign.
  const double th = p.phi_B * 0.5, lm = 0.5 * (p.phi_B + p.phi_LM), gear = p.phi_LM * 3.0;
  for (const PlantState& x :
       {PlantState{th * p.u_G, 0.1, 0.0, 0.0, 1e-5}, PlantState{lm * p.u_G, -2.0, 1e-5, 0.3, -2e-6},
        PlantState{gear * p.u_G + 1e-3, 5.0, 1e-3, -0.7, 3e-4}}) {
    for (double tau_L : {0.0, 2.5}) {
      const double phi_R = 2e-3;
      const PlantState d = Derivative(p, x, phi_R, tau_L);
      // Eqs. (8)-(13) written out from the model's parts.
      const double e = p.P_2 * (phi_R - x.phi_A) - x.w_M;
      const double tau_M = MotorTorque(p, x, phi_R);
      const double tau_E = StiffnessTorque(p, x.phi_M / p.u_G - x.phi_A);
      const double tau_F = FrictionTorque(p, x.w_A);
      const double want[5] = {x.w_M, (tau_M - tau_E / p.u_G) / p.J_M, x.w_A,
                              (tau_E - tau_L - tau_F) / p.J_A, e};
      const double got[5] = {d.phi_M, d.w_M, d.phi_A, d.w_A, d.z};
      for (int i = 0; i < 5; ++i)
        EXPECT_NEAR(got[i], want[i], 1e-12 * (1.0 + std::fabs(want[i]))) << "component " << i;
    }
  }
  // One RK4 step of the public derivative is, bit for bit, the plant's own period (one step).
  PlantOptions one;
  one.internal_step = one.control_period;
  auto plant = Plant::Create(p, one);
  ASSERT_TRUE(plant.ok());
  const PlantState x0{1e-3, 0.2, 5e-5, 0.01, 1e-6};
  const double phi_R = 1e-3;
  const PlantState a = plant->AdvancePeriod(x0, phi_R, nullptr, 0.0);
  const PlantState b = Rk4Step([&](const PlantState& s) { return Derivative(p, s, phi_R, 0.0); },
                               x0, one.internal_step);
  EXPECT_EQ(a.phi_M, b.phi_M);
  EXPECT_EQ(a.w_M, b.w_M);
  EXPECT_EQ(a.phi_A, b.phi_A);
  EXPECT_EQ(a.w_A, b.w_A);
  EXPECT_EQ(a.z, b.z);
}

TEST(PlantTest, ValidationNamesTheField) {
  PlantParams p;
  p.J_A = 0.0;
  EXPECT_EQ(p.Validate().field(), "J_A");
  p = PlantParams{};
  p.phi_B = 0.5e-3;
  EXPECT_EQ(p.Validate().field(), "phi_LM");
  p = PlantParams{};
  p.c_G = std::nan("");
  EXPECT_EQ(p.Validate().field(), "c_G");
  PlantOptions o;
  o.control_period = 1.5e-5;
  EXPECT_EQ(o.Validate().field(), "control_period");
  o = PlantOptions{};
  o.internal_step = -1;
  EXPECT_EQ(o.Validate().field(), "internal_step");
  EXPECT_FALSE(Plant::Create(PlantParams{}, o).ok());
}

}  // namespace
}  // namespace jointlab::engine
