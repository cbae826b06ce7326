// Identification on the paper scenario: accuracy, drift past the window, determinism, bad input.
#include "jointlab/engine/identify.h"

#include <gtest/gtest.h>

#include <cmath>

#include "jointlab/engine/plant.h"
#include "jointlab/engine/reference.h"

namespace jointlab::engine {
namespace {

struct PaperData {
  std::vector<double> r, y;
  PaperData() {
    auto plant = Plant::Create(PlantParams{}, PlantOptions{});
    ReferenceSpec ref;
    ref.duration = 2.5;
    r = *SampleReference(ref, 1e-3);
    y = plant->Simulate(r).phi_A;
  }
  std::vector<double> U(size_t n) const { return {r.begin(), r.begin() + static_cast<long>(n)}; }
  std::vector<double> Y(size_t n) const { return {y.begin(), y.begin() + static_cast<long>(n)}; }
};

const PaperData& Data() {
  static const PaperData d;
  return d;
}

TEST(IdentifyTest, PaperAccuracyAndDrift) {
  const PaperData& d = Data();
  auto id = Identify(d.U(1000), d.Y(1000), 1e-3, IdentifyOptions{});
  ASSERT_TRUE(id.ok()) << id.status().ToString();
  EXPECT_EQ(id->report.iterations, 500);
  auto fit = EvaluateModel(id->model, d.U(1000), d.Y(1000), 1e-3);
  ASSERT_TRUE(fit.ok());
  EXPECT_GE(fit->accuracy, 0.96) << "max error " << fit->max_error_deg;
  // Run on past the window on the same sine, 1.0 .. 2.5 s.
  auto ex = EvaluateModel(id->model, d.r, d.y, 1e-3, 1.0);
  ASSERT_TRUE(ex.ok());
  EXPECT_LE(ex->max_error_deg, 0.025);
  // The objective history starts at the first-stage start and falls.
  ASSERT_FALSE(id->report.objective_history.empty());
  EXPECT_LT(id->report.final_objective, id->report.objective_history.front());
}

TEST(IdentifyTest, SameSeedSameModel) {
  const PaperData& d = Data();
  IdentifyOptions o;
  o.optimizer.max_iterations = 40;
  auto a = Identify(d.U(600), d.Y(600), 1e-3, o);
  auto b = Identify(d.U(600), d.Y(600), 1e-3, o);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->model.theta, b->model.theta);
  o.seed = 2;
  auto c = Identify(d.U(600), d.Y(600), 1e-3, o);
  ASSERT_TRUE(c.ok());
  EXPECT_NE(a->model.theta, c->model.theta);
}

// The first stage's initialisations on two and on three threads: the same model bit for bit, the
// same checks in the same order, a progress count that never steps back and ends where the serial
// one does; a stop request reaches every initialisation.
TEST(IdentifyTest, ThreadsGiveTheSameModelAndProgressNeverStepsBack) {
  const PaperData& d = Data();
  IdentifyOptions o;
  o.optimizer.max_iterations = 60;
  std::vector<std::string> serial_checks;
  auto serial =
      Identify(d.U(600), d.Y(600), 1e-3, o, {}, [&](const std::string& stage, const RknnModel& m) {
        serial_checks.push_back(stage + " " + std::to_string(m.theta.sum()));
        return std::string();
      });
  ASSERT_TRUE(serial.ok());
  ASSERT_EQ(serial_checks.size(), 4u);  // 3 initialisations and the first stage
  for (int threads : {2, 3}) {
    o.threads = threads;
    int last = -1, steps_back = 0;
    std::vector<std::string> checks;
    auto par = Identify(
        d.U(600), d.Y(600), 1e-3, o,
        [&](int it, double) {
          if (it < last) ++steps_back;
          last = it;
          return true;
        },
        [&](const std::string& stage, const RknnModel& m) {
          checks.push_back(stage + " " + std::to_string(m.theta.sum()));
          return std::string();
        });
    ASSERT_TRUE(par.ok()) << threads;
    EXPECT_EQ(par->model.theta, serial->model.theta) << threads;
    EXPECT_EQ(par->report.final_objective, serial->report.final_objective);
    EXPECT_EQ(checks, serial_checks);
    EXPECT_EQ(steps_back, 0);
    EXPECT_EQ(last, o.optimizer.max_iterations);
    int calls = 0;
    auto cancelled =
        Identify(d.U(600), d.Y(600), 1e-3, o, [&](int, double) { return ++calls < 5; });
    ASSERT_TRUE(cancelled.ok());
    EXPECT_TRUE(cancelled->report.cancelled);
    EXPECT_EQ(calls, 5);  // the others stop at their next iteration without reporting
  }
  o.threads = 0;
  EXPECT_EQ(o.Validate().field(), "threads");
}

TEST(IdentifyTest, ShortRestartsThenTheBestContinues) {
  // restart_iterations: every initialisation gets 5 first-stage iterations, the best continues
  // the first stage (to 20) alone, then the second stage runs the remaining 20.
  const PaperData& d = Data();
  IdentifyOptions o;
  o.optimizer.max_iterations = 40;
  o.restart_iterations = 5;
  int calls = 0, last = -1, steps_back = 0;
  auto id = Identify(d.U(600), d.Y(600), 1e-3, o, [&](int it, double) {
    ++calls;
    if (it < last) ++steps_back;
    last = it;
    return true;
  });
  ASSERT_TRUE(id.ok()) << id.status().ToString();
  EXPECT_EQ(id->report.iterations, 40);
  EXPECT_EQ(id->report.objective_history.size(), 41u);
  EXPECT_EQ(steps_back, 0);  // progress runs over every initialisation without stepping back
  EXPECT_EQ(last, 40);
  EXPECT_LT(id->report.final_objective, id->report.initial_objective);
  // The same as a whole first stage for each initialisation when restart_iterations covers it.
  IdentifyOptions whole = o;
  whole.restart_iterations = 20;
  IdentifyOptions zero = o;
  zero.restart_iterations = 0;
  auto a = Identify(d.U(600), d.Y(600), 1e-3, whole);
  last = -1;
  steps_back = 0;
  auto b = Identify(d.U(600), d.Y(600), 1e-3, zero, [&](int it, double) {
    if (it < last) ++steps_back;
    last = it;
    return true;
  });
  EXPECT_EQ(steps_back, 0);  // also with whole first stages for every initialisation
  EXPECT_EQ(last, 40);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_EQ(a->model.theta, b->model.theta);
}

TEST(IdentifyTest, SingleRolloutOptionAndIpopt) {
  const PaperData& d = Data();
  IdentifyOptions o;
  o.cost = FitCost::kSingleRollout;
  o.mirror = false;
  o.optimizer.max_iterations = 15;
  o.optimizer.method = OptimizerMethod::kIpopt;
  auto id = Identify(d.U(400), d.Y(400), 1e-3, o);
  ASSERT_TRUE(id.ok()) << id.status().ToString();
  EXPECT_EQ(id->report.iterations, 15);
  EXPECT_EQ(id->report.status, "iteration limit reached");
  EXPECT_EQ(id->report.termination, Termination::kIterationLimit);
  EXPECT_EQ(id->report.method, OptimizerMethod::kIpopt);
  EXPECT_LT(id->report.final_objective, id->report.initial_objective);
  EXPECT_GT(id->report.evaluations, 0);
}

TEST(IdentifyTest, CancelStopsWithinAnIteration) {
  const PaperData& d = Data();
  int calls = 0;
  auto id = Identify(d.U(500), d.Y(500), 1e-3, IdentifyOptions{},
                     [&](int, double) { return ++calls < 5; });
  ASSERT_TRUE(id.ok());
  EXPECT_TRUE(id->report.cancelled);
  EXPECT_EQ(id->report.termination, Termination::kCancelled);
  EXPECT_EQ(calls, 5);
}

TEST(IdentifyTest, ResamplesToTheModelStep) {
  const PaperData& d = Data();
  IdentifyOptions o;
  o.optimizer.max_iterations = 3;
  o.step = 4e-3;
  auto id = Identify(d.U(1000), d.Y(1000), 1e-3, o);
  ASSERT_TRUE(id.ok());
  EXPECT_EQ(id->u.size(), 250u);
  EXPECT_DOUBLE_EQ(id->u[10], d.r[40]);
  EXPECT_DOUBLE_EQ(id->dt, 4e-3);
}

TEST(IdentifyTest, BadInputNamesTheField) {
  const PaperData& d = Data();
  IdentifyOptions o;
  EXPECT_EQ(Identify(d.U(8), d.Y(8), 1e-3, o).status().field(), "data");
  std::vector<double> u = d.U(300), y = d.Y(300);
  y[17] = std::nan("");
  EXPECT_EQ(Identify(u, y, 1e-3, o).status().field(), "data.y[17]");
  EXPECT_EQ(Identify(u, d.Y(200), 1e-3, o).status().field(), "data");
  o.shape.hidden_f = 0;
  EXPECT_EQ(Identify(d.U(300), d.Y(300), 1e-3, o).status().field(), "hidden_f");
  o = IdentifyOptions{};
  o.restarts = 0;
  EXPECT_EQ(Identify(d.U(300), d.Y(300), 1e-3, o).status().field(), "restarts");
  o = IdentifyOptions{};
  o.restart_iterations = -1;
  EXPECT_EQ(Identify(d.U(300), d.Y(300), 1e-3, o).status().field(), "restart_iterations");
  o = IdentifyOptions{};
  o.attempts = 0;
  EXPECT_EQ(Identify(d.U(300), d.Y(300), 1e-3, o).status().field(), "attempts");
  o = IdentifyOptions{};
  o.plausibility_factor = 0.0;
  EXPECT_EQ(Identify(d.U(300), d.Y(300), 1e-3, o).status().field(), "plausibility_factor");
  EXPECT_EQ(Identify(std::vector<double>(300, 0.0), std::vector<double>(300, 0.0), 1e-3,
                     IdentifyOptions{})
                .status()
                .field(),
            "data");
}

}  // namespace
}  // namespace jointlab::engine
