// Linear OE models: exact recovery, OE against ARX under noise, the sensitivity Jacobian and the
// adjoint against finite differences, several records, the stability guard, order selection and
// bad input.
#include "jointlab/engine/linear_oe.h"

#include <gtest/gtest.h>

#include <Eigen/QR>

#include <cmath>
#include <complex>
#include <cstdint>
#include <vector>

#include "support/gradient_check.h"

namespace jointlab::engine {
namespace {

// Deterministic pseudo-random numbers in [-1, 1), the same on every platform (SplitMix64: streams
// of different seeds are independent, unlike those of a plain LCG).
class Random {
 public:
  explicit Random(uint64_t seed) : s_(seed) {}
  double Next() {
    uint64_t z = (s_ += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    z ^= z >> 31;
    return static_cast<double>(z >> 11) * 0x1.0p-52 - 1.0;
  }

 private:
  uint64_t s_;
};

// A random-ish input: random levels held for 1..20 samples, plus a little white noise.
std::vector<double> Excitation(size_t n, uint64_t seed) {
  Random r(seed);
  std::vector<double> u(n);
  double level = 0.0;
  size_t left = 0;
  for (size_t k = 0; k < n; ++k) {
    if (left == 0) {
      level = r.Next();
      left = 1 + static_cast<size_t>(10.0 * (r.Next() + 1.0));
    }
    --left;
    u[k] = level + 0.1 * r.Next();
  }
  return u;
}

// Monic polynomial z^n + f_1 z^(n-1) + ... + f_n with the given roots (conjugate pairs).
std::vector<double> FromRoots(const std::vector<std::complex<double>>& roots) {
  std::vector<std::complex<double>> c(roots.size() + 1, 0.0);
  c[0] = 1.0;
  for (size_t j = 0; j < roots.size(); ++j)
    for (size_t i = j + 1; i > 0; --i) c[i] -= roots[j] * c[i - 1];
  std::vector<double> f;
  for (size_t i = 1; i < c.size(); ++i) f.push_back(c[i].real());
  return f;
}

LinearOeModel Model(std::vector<double> b, std::vector<double> f, double dt = 1e-3) {
  LinearOeModel m;
  m.order = static_cast<int>(b.size());
  m.b = std::move(b);
  m.f = std::move(f);
  m.dt = dt;
  return m;
}

double Rms(const std::vector<double>& a, const std::vector<double>& b) {
  double s = 0.0;
  for (size_t k = 0; k < a.size(); ++k) s += (a[k] - b[k]) * (a[k] - b[k]);
  return std::sqrt(s / static_cast<double>(a.size()));
}

std::vector<double> WithNoise(std::vector<double> y, double sigma, uint64_t seed) {
  Random r(seed);
  for (double& v : y) v += sigma * r.Next();
  return y;
}

// The second-order system most tests use: poles 0.9 +- 0.2i, DC gain 6.
const LinearOeModel& Second() {
  static const LinearOeModel m = Model({0.2, 0.1}, FromRoots({{0.9, 0.2}, {0.9, -0.2}}));
  return m;
}

TEST(LinearOeTest, RecoversSecondOrderExactly) {
  const std::vector<double> u = Excitation(1500, 1);
  const std::vector<double> y = Second().SimulateFromPast(u);
  auto fit = FitLinearOe({{&u, &y}}, 1e-3, LinearOeOptions{});
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  const LinearOeModel& m = fit->model;
  ASSERT_EQ(m.order, 2);
  EXPECT_EQ(m.dt, 1e-3);
  for (size_t i = 0; i < 2; ++i) {
    EXPECT_NEAR(m.b[i], Second().b[i], 1e-10);
    EXPECT_NEAR(m.f[i], Second().f[i], 1e-10);
  }
  EXPECT_TRUE(fit->report.converged) << fit->report.status;
  EXPECT_LT(fit->report.rmse, 1e-10);
  EXPECT_NEAR(m.DcGain(), 6.0, 1e-9);
}

TEST(LinearOeTest, RecoversFourthOrderExactly) {
  const LinearOeModel truth = Model(
      {0.1, -0.05, 0.08, 0.02}, FromRoots({{0.95, 0.15}, {0.95, -0.15}, {0.6, 0.3}, {0.6, -0.3}}));
  const std::vector<double> u = Excitation(3000, 2);
  const std::vector<double> y = truth.SimulateFromPast(u);
  LinearOeOptions o;
  o.order = 4;
  auto fit = FitLinearOe({{&u, &y}}, 1e-3, o);
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_NEAR(fit->model.b[i], truth.b[i], 1e-8) << i;
    EXPECT_NEAR(fit->model.f[i], truth.f[i], 1e-8) << i;
  }
  EXPECT_LT(fit->report.rmse, 1e-9);
}

TEST(LinearOeTest, WithNoiseOeBeatsArxInSimulation) {
  const LinearOeModel truth = Model({0.02, 0.015}, FromRoots({{0.95, 0.1}, {0.95, -0.1}}));
  const std::vector<double> u = Excitation(4000, 3);
  const std::vector<double> clean = truth.SimulateFromPast(u);
  const std::vector<double> y = WithNoise(clean, 0.3 * Rms(clean, std::vector<double>(4000)), 4);
  auto fit = FitLinearOe({{&u, &y}}, 1e-3, LinearOeOptions{});
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  // ARX: least squares of y_k on [u_{k-1}, u_{k-2}, -y_{k-1}, -y_{k-2}].
  Eigen::MatrixXd phi(3998, 4);
  Eigen::VectorXd target(3998);
  for (int k = 2; k < 4000; ++k) {
    const size_t s = static_cast<size_t>(k);
    phi.row(k - 2) << u[s - 1], u[s - 2], -y[s - 1], -y[s - 2];
    target[k - 2] = y[s];
  }
  const Eigen::VectorXd th = phi.colPivHouseholderQr().solve(target);
  const LinearOeModel arx = Model({th[0], th[1]}, {th[2], th[3]});
  const double oe_rmse = Rms(fit->model.Simulate(u, y), y);
  const double arx_rmse = Rms(arx.Simulate(u, y), y);
  EXPECT_NEAR(oe_rmse, fit->report.rmse, 1e-12);
  EXPECT_LT(oe_rmse, arx_rmse);
  // Against the noise-free output, OE is much closer too (ARX is biased by the output noise).
  EXPECT_LT(Rms(fit->model.Simulate(u, clean), clean), 0.5 * Rms(arx.Simulate(u, clean), clean));
  EXPECT_NEAR(fit->model.f[0], truth.f[0], 0.02);
  EXPECT_NEAR(fit->model.f[1], truth.f[1], 0.02);
  EXPECT_NEAR(fit->model.DcGain(), truth.DcGain(), 0.05 * truth.DcGain());
  EXPECT_LT(fit->report.final_cost, fit->report.initial_cost);
}

TEST(LinearOeTest, JacobianMatchesCentralDifferences) {
  const LinearOeModel m =
      Model({0.3, -0.1, 0.05}, FromRoots({{0.8, 0.3}, {0.8, -0.3}, {0.5, 0.0}}));
  const std::vector<double> u = Excitation(300, 5);
  const std::vector<double> y = WithNoise(std::vector<double>(300, 0.2), 1.0, 6);
  const Eigen::MatrixXd J = m.SimulateJacobian(u, y);
  ASSERT_EQ(J.rows(), 300);
  ASSERT_EQ(J.cols(), 6);
  EXPECT_EQ(J.topRows(3).norm(), 0.0);  // the lead does not depend on the coefficients
  // Column c of J is d yhat / d theta_c, theta = (b, f): central differences of each sample.
  Eigen::MatrixXd Jfd(300, 6);
  Eigen::VectorXd theta(6);
  for (int c = 0; c < 6; ++c)
    theta[c] = c < 3 ? m.b[static_cast<size_t>(c)] : m.f[static_cast<size_t>(c - 3)];
  auto sample = [&](int k) {
    return [&, k](const Eigen::VectorXd& t) {
      LinearOeModel p = m;
      for (int c = 0; c < 3; ++c) {
        p.b[static_cast<size_t>(c)] = t[c];
        p.f[static_cast<size_t>(c)] = t[c + 3];
      }
      return p.Simulate(u, y)[static_cast<size_t>(k)];
    };
  };
  for (int k = 0; k < 300; ++k)
    Jfd.row(k) = jointlab::testing::CentralDifferences(sample(k), theta).transpose();
  EXPECT_LT((J - Jfd).norm() / J.norm(), 1e-6);
  for (int c = 0; c < 6; ++c)
    EXPECT_LT((J.col(c) - Jfd.col(c)).norm() / J.col(c).norm(), 1e-6) << "column " << c;
}

TEST(LinearOeTest, AdjointsMatchCentralDifferences) {
  for (int order : {2, 4}) {
    const LinearOeModel m =
        order == 2 ? Second()
                   : Model({0.1, -0.05, 0.08, 0.02},
                           FromRoots({{0.95, 0.15}, {0.95, -0.15}, {0.6, 0.3}, {0.6, -0.3}}));
    const size_t n = 80;
    const std::vector<double> u = Excitation(n, 7);
    const std::vector<double> y = WithNoise(std::vector<double>(n, 0.0), 1.0, 8);
    const std::vector<double> g = WithNoise(std::vector<double>(n, 0.0), 1.0, 9);
    const std::vector<double> u_past = {0.3, -0.2, 0.1}, y_past = {0.5, 0.4};
    auto loss = [&](const std::vector<double>& v, bool past) {
      const std::vector<double> yh =
          past ? m.SimulateFromPast(v, u_past, y_past) : m.Simulate(v, y);
      double l = 0.0;
      for (size_t k = 0; k < n; ++k) l += g[k] * yh[k];
      return l;
    };
    for (bool past : {false, true}) {
      const std::vector<double> du = past ? m.SimulateFromPastAdjoint(g) : m.SimulateAdjoint(g);
      ASSERT_EQ(du.size(), n);
      const std::vector<double> fd = jointlab::testing::CentralDifferences(
          [&](const std::vector<double>& v) { return loss(v, past); }, u, 1e-4);
      EXPECT_LT(jointlab::testing::RelativeError(du, fd), 1e-6)
          << "order " << order << (past ? " from past" : "");
      EXPECT_EQ(du.back(), 0.0);  // yhat never depends on the last input (nk = 1)
    }
  }
}

TEST(LinearOeTest, SimulationConventions) {
  const LinearOeModel& m = Second();
  const std::vector<double> u = Excitation(50, 10);
  const std::vector<double> y = WithNoise(std::vector<double>(50, 0.0), 1.0, 11);
  const std::vector<double> yh = m.Simulate(u, y);
  ASSERT_EQ(yh.size(), 50u);
  EXPECT_EQ(yh[0], y[0]);  // the lead is the measurement
  EXPECT_EQ(yh[1], y[1]);
  EXPECT_DOUBLE_EQ(yh[2], 0.2 * u[1] + 0.1 * u[0] - m.f[0] * y[1] - m.f[1] * y[0]);
  EXPECT_DOUBLE_EQ(yh[3], 0.2 * u[2] + 0.1 * u[1] - m.f[0] * yh[2] - m.f[1] * y[1]);
  // From the past: the values before sample 0 in time order, missing ones zero.
  const std::vector<double> yp = m.SimulateFromPast(u, {7.0, 0.5}, {0.25});
  EXPECT_DOUBLE_EQ(yp[0], 0.2 * 0.5 + 0.1 * 7.0 - m.f[0] * 0.25);
  EXPECT_DOUBLE_EQ(yp[1], 0.2 * u[0] + 0.1 * 0.5 - m.f[0] * yp[0] - m.f[1] * 0.25);
  // Held: a unit-gain model on a constant input stays at it.
  const LinearOeModel unit = Model({0.06, 0.01}, {-1.6, 0.67});
  EXPECT_NEAR(unit.DcGain(), 1.0, 1e-12);
  for (double v : unit.SimulateHeld(std::vector<double>(30, 0.7))) EXPECT_NEAR(v, 0.7, 1e-12);
  // Poles, gain, stability.
  const auto p = m.Poles();
  ASSERT_EQ(p.size(), 2u);
  EXPECT_NEAR(std::abs(p[0] - std::complex<double>(0.9, 0.2)) *
                  std::abs(p[1] - std::complex<double>(0.9, 0.2)),
              0.0, 1e-12);
  EXPECT_NEAR(std::abs(p[0]), std::sqrt(0.85), 1e-12);
  EXPECT_TRUE(m.Stable());
  EXPECT_FALSE(Model({1.0}, {-1.0}).Stable());  // an integrator: pole at 1
  EXPECT_FALSE(Model({1.0, 0.0}, {-2.1, 1.1}).Stable());
  EXPECT_TRUE(m.Validate().ok());
  // The default model is empty and simulates to zero.
  const LinearOeModel empty;
  EXPECT_EQ(empty.Simulate(u, y), std::vector<double>(50, 0.0));
  EXPECT_TRUE(empty.Poles().empty());
}

TEST(LinearOeTest, RecordsFittedTogether) {
  // Two noise-free records of one system, of different inputs and lengths: the joint fit is it.
  const std::vector<double> u1 = Excitation(700, 12), u2 = Excitation(1100, 13);
  const std::vector<double> y1 = Second().SimulateFromPast(u1);
  const std::vector<double> y2 = Second().SimulateFromPast(u2, {0.5, 0.5}, {1.0, 1.0});
  auto both = FitLinearOe({{&u1, &y1}, {&u2, &y2}}, 1e-3, LinearOeOptions{});
  ASSERT_TRUE(both.ok()) << both.status().ToString();
  for (size_t i = 0; i < 2; ++i) {
    EXPECT_NEAR(both->model.b[i], Second().b[i], 1e-10);
    EXPECT_NEAR(both->model.f[i], Second().f[i], 1e-10);
  }
  EXPECT_EQ(both->report.samples, 1800);
  // A noisy record fitted once or twice over: the same model, twice the cost.
  const std::vector<double> yn = WithNoise(y1, 0.2, 14);
  auto once = FitLinearOe({{&u1, &yn}}, 1e-3, LinearOeOptions{});
  auto twice = FitLinearOe({{&u1, &yn}, {&u1, &yn}}, 1e-3, LinearOeOptions{});
  ASSERT_TRUE(once.ok() && twice.ok());
  for (size_t i = 0; i < 2; ++i) {
    EXPECT_NEAR(twice->model.b[i], once->model.b[i], 1e-8);
    EXPECT_NEAR(twice->model.f[i], once->model.f[i], 1e-8);
  }
  EXPECT_NEAR(twice->report.final_cost, 2.0 * once->report.final_cost,
              1e-9 * once->report.final_cost);
  EXPECT_NEAR(twice->report.rmse, once->report.rmse, 1e-9 * once->report.rmse);
  auto rmse = LinearOeRmse(once->model, {{&u1, &yn}});
  ASSERT_TRUE(rmse.ok());
  EXPECT_NEAR(*rmse, once->report.rmse, 1e-12);
}

TEST(LinearOeTest, PolesStayInsideTheUnitCircle) {
  // Noise-free data of an unstable system: the ARX start is exact, so unstable, and is
  // reflected; the fit keeps every pole inside.
  const LinearOeModel unstable = Model({0.05, 0.02}, FromRoots({{1.004, 0.0}, {0.6, 0.0}}));
  const std::vector<double> u = Excitation(600, 15);
  const std::vector<double> y = unstable.SimulateFromPast(u);
  auto fit = FitLinearOe({{&u, &y}}, 1e-3, LinearOeOptions{});
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  EXPECT_TRUE(fit->report.start_reflected);
  EXPECT_TRUE(fit->model.Stable());
  EXPECT_LT(fit->report.max_pole_radius, 1.0);
  for (const auto& z : fit->model.Poles()) EXPECT_LT(std::abs(z), 1.0);
  EXPECT_LE(fit->report.final_cost, fit->report.initial_cost);
  // A noisy near-integrator (pole 0.9995) whose unconstrained fit may well cross |z| = 1.
  const LinearOeModel slow = Model({0.0005, 0.0}, FromRoots({{0.9995, 0.0}, {0.7, 0.0}}));
  const std::vector<double> u2 = Excitation(3000, 16);
  const std::vector<double> y2 = WithNoise(slow.SimulateFromPast(u2), 0.05, 17);
  auto fit2 = FitLinearOe({{&u2, &y2}}, 1e-3, LinearOeOptions{});
  ASSERT_TRUE(fit2.ok()) << fit2.status().ToString();
  EXPECT_TRUE(fit2->model.Stable());
  EXPECT_LT(fit2->report.max_pole_radius, 1.0);
  EXPECT_LT(fit2->report.final_cost, fit2->report.initial_cost);
}

TEST(LinearOeTest, OrderSelectionPicksTheTrueOrder) {
  // A well-damped system, so that the noise of the lead (the first measured samples every
  // simulation starts from) leaves no long transient a higher order could learn to damp.
  const LinearOeModel truth = Model({0.5, 0.3}, FromRoots({{0.6, 0.3}, {0.6, -0.3}}));
  const std::vector<double> u1 = Excitation(3000, 18), u2 = Excitation(3000, 19);
  const std::vector<double> c1 = truth.SimulateFromPast(u1), c2 = truth.SimulateFromPast(u2);
  const double sigma = 0.1 * Rms(c1, std::vector<double>(3000));
  const std::vector<double> y1 = WithNoise(c1, sigma, 20), y2 = WithNoise(c2, sigma, 21);
  auto sel = SelectLinearOe({{&u1, &y1}}, {{&u2, &y2}}, 1e-3, LinearOeOptions{});
  ASSERT_TRUE(sel.ok()) << sel.status().ToString();
  ASSERT_EQ(sel->fits.size(), 4u);
  ASSERT_EQ(sel->validation_rmse.size(), 4u);
  ASSERT_EQ(sel->fit_rmse.size(), 4u);
  EXPECT_TRUE(sel->chosen_on_validation);
  EXPECT_EQ(sel->chosen.model.order, 2);
  EXPECT_GT(sel->validation_rmse[0], 1.5 * sel->validation_rmse[1]);  // order 1 is too low
  for (int n = 1; n <= 4; ++n) {
    EXPECT_EQ(sel->fits[static_cast<size_t>(n - 1)].model.order, n);
    EXPECT_TRUE(sel->fits[static_cast<size_t>(n - 1)].model.Stable());
  }
  // No validation records: options.order.
  LinearOeOptions o;
  o.order = 3;
  o.max_order = 3;
  auto fixed = SelectLinearOe({{&u1, &y1}}, {}, 1e-3, o);
  ASSERT_TRUE(fixed.ok());
  EXPECT_FALSE(fixed->chosen_on_validation);
  EXPECT_EQ(fixed->chosen.model.order, 3);
  EXPECT_TRUE(fixed->validation_rmse.empty());
  EXPECT_EQ(fixed->fits.size(), 3u);
  o.order = 4;
  EXPECT_EQ(SelectLinearOe({{&u1, &y1}}, {}, 1e-3, o).status().field(), "order");
}

TEST(LinearOeTest, ValidateNamesFields) {
  EXPECT_TRUE(LinearOeOptions{}.Validate().ok());
  auto field = [](auto change) {
    LinearOeOptions o;
    change(o);
    return o.Validate().field();
  };
  EXPECT_EQ(field([](LinearOeOptions& o) { o.order = 0; }), "order");
  EXPECT_EQ(field([](LinearOeOptions& o) { o.order = 5; }), "order");
  EXPECT_EQ(field([](LinearOeOptions& o) { o.max_iterations = 0; }), "max_iterations");
  EXPECT_EQ(field([](LinearOeOptions& o) { o.max_iterations = 10001; }), "max_iterations");
  EXPECT_EQ(field([](LinearOeOptions& o) { o.tolerance = -1.0; }), "tolerance");
  EXPECT_EQ(field([](LinearOeOptions& o) { o.tolerance = std::nan(""); }), "tolerance");
  EXPECT_EQ(field([](LinearOeOptions& o) { o.max_order = 0; }), "max_order");
  EXPECT_EQ(field([](LinearOeOptions& o) { o.selection_margin = 1.0; }), "selection_margin");
  EXPECT_EQ(LinearOeOptions{}.Validate().code(), StatusCode::kOk);
  LinearOeOptions bad;
  bad.order = 7;
  EXPECT_EQ(bad.Validate().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(bad.Validate().ToString(), "order: must be an integer in 1..4");

  EXPECT_EQ(Model({0.1}, {0.1, 0.2}).Validate().field(), "f");
  EXPECT_EQ(Model({0.1, NAN}, {0.1, 0.2}).Validate().field(), "b[1]");
  EXPECT_EQ(Model({0.1}, {0.1}, 0.0).Validate().field(), "dt");
  EXPECT_EQ(LinearOeModel{}.Validate().field(), "order");
}

TEST(LinearOeTest, BadRecordsNamedByIndex) {
  const std::vector<double> u = Excitation(100, 22), y = Second().SimulateFromPast(u);
  const std::vector<double> shorter(99, 0.0), tiny(3, 0.0);
  std::vector<double> with_nan = y;
  with_nan[40] = NAN;
  const LinearOeOptions o;
  auto field = [&](const std::vector<LinearOeRecord>& recs, double dt = 1e-3) {
    auto r = FitLinearOe(recs, dt, o);
    EXPECT_FALSE(r.ok());
    return r.ok() ? std::string() : r.status().field();
  };
  EXPECT_EQ(field({}), "records");
  EXPECT_EQ(field({{&u, &y}, {&u, &shorter}}), "records[1].y");
  EXPECT_EQ(field({{&u, &y}, {&u, &y}, {&u, &with_nan}}), "records[2].y[40]");
  EXPECT_EQ(field({{&with_nan, &y}}), "records[0].u[40]");
  EXPECT_EQ(field({{&u, &y}, {&tiny, &tiny}}), "records[1]");  // needs more than order + 1
  EXPECT_EQ(field({{&u, nullptr}}), "records[0].y");
  EXPECT_EQ(field({{&u, &y}}, 0.0), "dt");
  const std::vector<double> zeros(100, 0.0);
  EXPECT_EQ(field({{&zeros, &zeros}}), "records");
  LinearOeOptions bad;
  bad.order = 9;
  EXPECT_EQ(FitLinearOe({{&u, &y}}, 1e-3, bad).status().field(), "order");
  EXPECT_EQ(SelectLinearOe({{&u, &y}}, {{&u, &shorter}}, 1e-3, o).status().field(),
            "validation[0].y");
  EXPECT_EQ(LinearOeRmse(Second(), {{&u, &shorter}}).status().field(), "records[0].y");
  EXPECT_EQ(LinearOeRmse(LinearOeModel{}, {{&u, &y}}).status().field(), "model.order");
}

}  // namespace
}  // namespace jointlab::engine
