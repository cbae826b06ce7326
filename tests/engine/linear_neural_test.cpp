#include "jointlab/engine/linear_neural.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

namespace jointlab::engine {
namespace {

// A position loop with Coulomb friction on its velocity: a second-order linear loop whose output
// lags by a friction term the linear model cannot represent. Input: smoothed random steps.
MeasuredRecord FrictionLoop(uint64_t seed, int n, double friction) {
  MeasuredRecord r;
  r.dt = 2e-3;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> target(-1.0, 1.0);
  double goal = 0.0, u = 0.0, y = 0.0, v = 0.0;
  for (int k = 0; k < n; ++k) {
    if (k % 150 == 0) goal = target(rng);
    u += 0.03 * (goal - u);
    const double a = 400.0 * (u - y) - 30.0 * v - friction * std::tanh(v / 0.05);
    v += r.dt * a;
    y += r.dt * v;
    r.u.push_back(u);
    r.y.push_back(y);
  }
  return r;
}

double Rms(const std::vector<double>& a, const std::vector<double>& b, size_t from) {
  double s = 0.0;
  for (size_t k = from; k < a.size(); ++k) s += (a[k] - b[k]) * (a[k] - b[k]);
  return std::sqrt(s / static_cast<double>(a.size() - from));
}

IdentifyOptions Small(int iterations) {
  IdentifyOptions o;
  o.optimizer.max_iterations = iterations;
  o.shooting_window = 50;
  return o;
}

TEST(LinearNeuralTest, StartsAtTheLinearModelAndNeverEndsAboveIt) {
  const MeasuredRecord fit = FrictionLoop(1, 1500, 20.0);
  const MeasuredRecord val = FrictionLoop(2, 1500, 20.0);
  LinearNeuralOptions lo;
  lo.check_every = 10;
  auto r = IdentifyLinearNeural({fit}, {val}, Small(60), lo);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const LinearNeuralReport& rep = r->report;
  ASSERT_FALSE(rep.checks.empty());
  EXPECT_EQ(rep.checks.front().first, 0);
  EXPECT_LE(rep.selection_rmse, rep.linear_selection_rmse);
  // The linear figure is the linear part's own error on the validation record.
  const std::vector<double> lin = r->model.SimulateLinear(val.u, val.y);
  EXPECT_NEAR(Rms(val.y, lin, static_cast<size_t>(r->model.Lead())), rep.linear_selection_rmse,
              1e-12 + 1e-9 * rep.linear_selection_rmse);
  EXPECT_TRUE(rep.selected_on_validation);
  // The returned model's validation error is the one reported.
  const std::vector<double> yhat = r->model.Simulate(val.u, val.y);
  EXPECT_NEAR(Rms(val.y, yhat, static_cast<size_t>(r->model.Lead())), rep.selection_rmse,
              1e-12 + 1e-9 * rep.selection_rmse);
  EXPECT_FALSE(rep.statement.empty());
}

TEST(LinearNeuralTest, TheCorrectionLowersTheFittedErrorTheLinearModelLeaves) {
  // Friction the linear model cannot represent: on the fitted record (the selection records when
  // there is no validation) the correction is kept and lowers the error.
  const MeasuredRecord fit = FrictionLoop(3, 2000, 40.0);
  auto r = IdentifyLinearNeural({fit}, {}, Small(200), LinearNeuralOptions{});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_TRUE(r->model.neural_active) << r->report.statement;
  EXPECT_LT(r->report.selection_rmse, 0.95 * r->report.linear_selection_rmse)
      << r->report.statement;
  EXPECT_GT(r->report.kept_iteration, 0);
}

TEST(LinearNeuralTest, NoValidationRecordEndsAboveTheLinearModel) {
  // Two validation records: one with the friction the correction learns, one without it, where
  // that correction does harm. No iteration that lowers the combined error at the second
  // record's expense is kept.
  const MeasuredRecord fit = FrictionLoop(3, 2000, 40.0);
  const std::vector<MeasuredRecord> val = {FrictionLoop(4, 3000, 40.0), FrictionLoop(5, 600, 0.0)};
  LinearNeuralOptions lo;
  lo.check_every = 10;
  lo.give_up_at = 0.0;  // every check, to see the ones the rule refuses
  auto r = IdentifyLinearNeural({fit}, val, Small(200), lo);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const size_t lead = static_cast<size_t>(r->model.Lead());
  for (const MeasuredRecord& v : val) {
    const double model = Rms(v.y, r->model.Simulate(v.u, v.y), lead);
    const double linear = Rms(v.y, r->model.SimulateLinear(v.u, v.y), lead);
    EXPECT_LE(model, linear * (1 + 1e-12)) << r->report.statement;
  }
  // The kept check is the best of those no worse on each record; every check with a lower
  // combined error was worse on some record (so the rule changed the choice here).
  const LinearNeuralReport& rep = r->report;
  ASSERT_EQ(rep.checks.size(), rep.check_no_worse_on_each.size());
  double kept_rmse = rep.linear_selection_rmse;
  int better_overall = 0;
  for (size_t i = 0; i < rep.checks.size(); ++i)
    if (rep.checks[i].first == rep.kept_iteration) kept_rmse = rep.checks[i].second;
  EXPECT_DOUBLE_EQ(kept_rmse, rep.selection_rmse);
  for (size_t i = 0; i < rep.checks.size(); ++i) {
    if (rep.check_no_worse_on_each[i]) {
      EXPECT_GE(rep.checks[i].second, kept_rmse);
    }
    if (rep.checks[i].second < kept_rmse) {
      EXPECT_FALSE(rep.check_no_worse_on_each[i]) << rep.checks[i].first;
      ++better_overall;
    }
  }
  EXPECT_GT(better_overall, 0) << rep.statement;
  EXPECT_GT(rep.checks_worse_on_a_record, 0) << rep.statement;
}

TEST(LinearNeuralTest, AZeroOutputLayerIsTheLinearModel) {
  // Training starts from the correction's output layer at zero: with it zero the neural part,
  // active, adds nothing, whatever its other weights.
  const MeasuredRecord fit = FrictionLoop(5, 800, 20.0);
  auto r = IdentifyLinearNeural({fit}, {}, Small(30), LinearNeuralOptions{});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_FALSE(r->report.selected_on_validation);
  LinearNeuralModel m = r->model;
  m.neural_active = true;
  m.neural.theta = InitRknnParameters(m.neural.shape, 77);
  const std::vector<double> lin = m.SimulateLinear(fit.u, fit.y);
  const std::vector<double> random = m.Simulate(fit.u, fit.y);
  double differs = 0.0;
  for (size_t k = 0; k < lin.size(); ++k)
    differs = std::max(differs, std::fabs(random[k] - lin[k]));
  EXPECT_GT(differs, 0.0);  // random output weights do change the output
  m.neural.theta.tail(m.neural.shape.hidden_h + 1).setZero();
  const std::vector<double> zero = m.Simulate(fit.u, fit.y);
  for (size_t k = 0; k < lin.size(); ++k) ASSERT_DOUBLE_EQ(zero[k], lin[k]) << k;
}

TEST(LinearNeuralTest, SeveralRecordsAreFittedTogether) {
  const MeasuredRecord a = FrictionLoop(6, 700, 20.0), b = FrictionLoop(7, 700, 20.0);
  auto r = IdentifyLinearNeural({a, b}, {}, Small(20), LinearNeuralOptions{});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_GT(r->report.linear.samples, 1400 - 10);
}

TEST(LinearNeuralTest, BadRecordsAreNamed) {
  MeasuredRecord shortr = FrictionLoop(8, 12, 0.0);
  const MeasuredRecord ok = FrictionLoop(9, 500, 0.0);
  auto r = IdentifyLinearNeural({ok, shortr}, {}, Small(5), LinearNeuralOptions{});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().field(), "data[1]");
  auto v = IdentifyLinearNeural({ok}, {shortr}, Small(5), LinearNeuralOptions{});
  ASSERT_FALSE(v.ok());
  EXPECT_EQ(v.status().field(), "validation[0]");
  EXPECT_FALSE(IdentifyLinearNeural({}, {}, Small(5), LinearNeuralOptions{}).ok());
  LinearNeuralOptions bad;
  bad.linear_order = 7;
  EXPECT_EQ(bad.Validate().field(), "linear_order");
}

TEST(LinearNeuralTest, ACorrectionIsKeptOnlyIfItGainsMinGain) {
  // The same friction loop: without a margin the correction is kept; with a margin above what it
  // gains, the linear model alone is returned and the statement says by how much it had to win.
  const MeasuredRecord fit = FrictionLoop(3, 2000, 40.0);
  LinearNeuralOptions lo;
  lo.min_gain = 0.0;
  auto free = IdentifyLinearNeural({fit}, {}, Small(200), lo);
  ASSERT_TRUE(free.ok());
  ASSERT_TRUE(free->model.neural_active);
  const double gain = 1.0 - free->report.selection_rmse / free->report.linear_selection_rmse;
  ASSERT_GT(gain, 0.0);
  ASSERT_LT(gain, 0.5);
  lo.min_gain = std::min(0.5, gain + 0.01);
  auto strict = IdentifyLinearNeural({fit}, {}, Small(200), lo);
  ASSERT_TRUE(strict.ok());
  EXPECT_FALSE(strict->model.neural_active) << strict->report.statement;
  EXPECT_EQ(strict->report.selection_rmse, strict->report.linear_selection_rmse);
  EXPECT_NE(strict->report.statement.find("by "), std::string::npos);
  lo.min_gain = 0.6;
  EXPECT_EQ(lo.Validate().field(), "min_gain");
}

// A correction that has not found half of min_gain by give_up_at of its iterations stops there
// ("stopped_early", not cancelled) and returns what the whole fit returns: on a loop without
// friction there is nothing for it to learn. On the friction loop it gains and runs on.
TEST(LinearNeuralTest, ACorrectionThatFindsNoGainGivesUpAndReturnsTheSameModel) {
  const MeasuredRecord fit = FrictionLoop(3, 2000, 0.0);
  const MeasuredRecord val = FrictionLoop(4, 2000, 0.0);
  LinearNeuralOptions lo;
  auto early = IdentifyLinearNeural({fit}, {val}, Small(200), lo);
  ASSERT_TRUE(early.ok()) << early.status().ToString();
  EXPECT_EQ(early->report.neural.termination, Termination::kStoppedEarly)
      << early->report.neural.status;
  EXPECT_FALSE(early->report.neural.cancelled);
  EXPECT_EQ(early->report.neural.iterations, 100);  // the first check at or past 0.4 x 200
  EXPECT_NE(early->report.neural.status.find("half the gain"), std::string::npos);
  lo.give_up_at = 0.0;
  auto whole = IdentifyLinearNeural({fit}, {val}, Small(200), lo);
  ASSERT_TRUE(whole.ok());
  EXPECT_EQ(whole->report.neural.iterations, 200);
  EXPECT_EQ(early->model.neural_active, whole->model.neural_active);
  EXPECT_FALSE(whole->model.neural_active) << whole->report.statement;
  EXPECT_EQ(early->report.selection_rmse, whole->report.selection_rmse);

  auto gains =
      IdentifyLinearNeural({FrictionLoop(3, 2000, 40.0)}, {}, Small(200), LinearNeuralOptions{});
  ASSERT_TRUE(gains.ok());
  EXPECT_NE(gains->report.neural.termination, Termination::kStoppedEarly);
  EXPECT_EQ(gains->report.neural.iterations, 200);
  lo.give_up_at = 1.5;
  EXPECT_EQ(lo.Validate().field(), "give_up_at");
}

}  // namespace
}  // namespace jointlab::engine
