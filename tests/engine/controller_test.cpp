// Controller network and its training: validation, pass-through start, online application
// consistent with training, the optimal-input stages (the objectives' gradients are in
// controller_objectives_test.cpp).
#include "jointlab/engine/controller.h"
#include "jointlab/engine/mlp.h"

#include <gtest/gtest.h>

#include <Eigen/Eigenvalues>

#include <algorithm>
#include <cmath>

#include "support/gradient_check.h"
#include "support/small_controller_models.h"

namespace jointlab::engine {
namespace {

using test_models::SmallLinearNeural;
using test_models::SmallModel;

struct Progress {
  int last = -1, steps_back = 0;
  IterationCallback Callback() {
    return [this](int it, double) {
      if (it < last) ++steps_back;
      last = it;
      return true;
    };
  }
};

TEST(ControllerModelTest, ValidateNamesTheFieldAndApplyDemandsIt) {
  ControllerModel m;
  m.theta = Eigen::VectorXd::Zero(m.Shape().ParameterCount());
  EXPECT_TRUE(m.Validate().ok());
  const std::vector<double> r(100, 0.01);
  EXPECT_EQ(m.Apply(r, 1e-3, 10, 100).size(), r.size());
  ControllerModel bad = m;
  bad.angle_scale = 0.0;
  EXPECT_EQ(bad.Validate().field(), "angle_scale");
  bad = m;
  bad.theta.resize(3);
  EXPECT_EQ(bad.Validate().field(), "theta");
  bad = m;
  bad.theta[0] = std::nan("");
  EXPECT_EQ(bad.Validate().field(), "theta");
  ControllerModel unscaled = m;
  unscaled.angle_scale = 0.0;
  EXPECT_DEATH((void)unscaled.Apply(r, 1e-3, 10, 100), "valid structure and weights");
  EXPECT_DEATH((void)m.Apply(r, 0.0, 10, 100), "spacing");
}

TEST(ControllerTest, TrainedThroughTheLinearNeuralModelItTracksBetterThanPassThrough) {
  const LinearNeuralModel m = SmallLinearNeural(true);
  const double dt = 1e-3;
  std::vector<double> r(3000);
  for (size_t k = 0; k < r.size(); ++k)
    r[k] = 0.2 + 0.05 * std::sin(2.0 * 3.14159265358979 * 1.5 * static_cast<double>(k) * dt);
  ControllerOptions o;
  o.preview = 20;
  o.random_trajectories = 1;
  o.training = ControllerTraining::kCost;  // cost (7) from u = r: 0 iterations is u = r
  o.optimizer.max_iterations = 0;
  auto before = TrainController(m, r, dt, o, {}, 0.0);
  ASSERT_TRUE(before.ok()) << before.status().ToString();
  o.optimizer.max_iterations = 60;
  auto after = TrainController(m, r, dt, o, {}, 0.0);
  ASSERT_TRUE(after.ok()) << after.status().ToString();
  // The controller's scale is the reference's peak, in the model's unit.
  EXPECT_DOUBLE_EQ(after->controller.angle_scale, 0.25);
  EXPECT_DOUBLE_EQ(after->controller.step, m.Step());
  EXPECT_GT(before->predicted_rmse, 0.0);
  EXPECT_LT(after->predicted_rmse, 0.5 * before->predicted_rmse);
  // An angle given for a model of a linear axis is refused, naming the field.
  o.random_amplitude_deg = 1.0;
  EXPECT_EQ(TrainController(m, r, dt, o, {}, 0.0).status().field(), "random_amplitude_deg");
}

TEST(ControllerTest, ResidualStartsAsPassThrough) {
  ControllerModel c;
  c.theta = InitControllerParameters(c, 1);
  std::vector<double> r(300);
  for (size_t k = 0; k < r.size(); ++k) r[k] = 0.009 * std::sin(0.0063 * static_cast<double>(k));
  const std::vector<double> u = c.Apply(r, 1e-3, 0, r.size());
  for (size_t k = 0; k < r.size(); ++k) EXPECT_EQ(u[k], r[k]);
}

TEST(ControllerTest, ApplyLeavesOutsideTheWindowAlone) {
  ControllerModel c;
  c.theta = InitControllerParameters(c, 1);
  SplitMix64 rng(2);
  for (int i = 0; i < c.theta.size(); ++i) c.theta[i] = 0.1 * rng.Normal();
  std::vector<double> r(200, 0.001);
  const std::vector<double> u = c.Apply(r, 1e-3, 50, 120);
  for (size_t k = 0; k < 50; ++k) EXPECT_EQ(u[k], r[k]);
  for (size_t k = 120; k < 200; ++k) EXPECT_EQ(u[k], r[k]);
  EXPECT_NE(u[60], r[60]);
}

TEST(ControllerTest, OptionsNameTheField) {
  ControllerOptions o;
  o.preview = 0;
  EXPECT_EQ(o.Validate().field(), "preview");
  o = ControllerOptions{};
  o.washout = 5.0;
  EXPECT_EQ(o.Validate().field(), "washout");
  o = ControllerOptions{};
  o.optimizer.max_iterations = -1;
  EXPECT_EQ(o.Validate().field(), "iterations");
  o = ControllerOptions{};
  o.emphasis = -1.0;
  EXPECT_EQ(o.Validate().field(), "emphasis");
  o = ControllerOptions{};
  o.emphasis_knee = 0.0;
  EXPECT_EQ(o.Validate().field(), "emphasis_knee");
}

JointModel StableJoint() {
  auto isp = [](double y) { return std::log(std::expm1(y)); };
  JointModel m;
  m.drive_states = 3;
  m.angle_scale = 0.01;
  m.step = 2e-3;
  m.theta.resize(17);
  m.theta << -1.4, 0.0, 1.0, 0.0, 0.0, 0.0, -0.2, 0.2, 0.0, 0.0, isp(4.0), isp(1.0), isp(0.02),
      isp(0.005), isp(0.02), isp(0.01), isp(1e-3);
  return m;
}

// 2.5 s of a 1 Hz sine of 0.009 (the StableJoint's scale), at 1 ms.
std::vector<double> SlowSine() {
  std::vector<double> r(2500);
  for (size_t k = 0; k < r.size(); ++k)
    r[k] = 0.009 * std::sin(2.0 * 3.14159265358979 * static_cast<double>(k) * 1e-3);
  return r;
}

TEST(OptimalInputTest, StagesImproveAndTheBoundHolds) {
  const JointModel m = StableJoint();
  const std::vector<double> r = SlowSine();
  ControllerOptions o;
  o.optimal_iterations = 80;
  o.distill_iterations = 80;
  o.fine_tune_iterations = 20;
  auto free = TrainController(m, r, 1e-3, o);
  ASSERT_TRUE(free.ok()) << free.status().ToString();
  ASSERT_EQ(free->stages.size(), 3u);
  for (const ControllerStage& st : free->stages)
    EXPECT_LT(st.predicted_rmse, 0.5 * free->passthrough_rmse) << st.name;
  double largest = 0.0;
  for (size_t k = 0; k < free->optimal_u.size(); ++k)
    largest = std::max(largest, std::fabs(free->optimal_u[k] - free->r[k]));
  ASSERT_GT(largest, 0.0);
  o.max_correction = 0.5 * largest;
  auto bounded = TrainController(m, r, 1e-3, o);
  ASSERT_TRUE(bounded.ok());
  for (size_t k = 0; k < bounded->optimal_u.size(); ++k)
    EXPECT_LE(std::fabs(bounded->optimal_u[k] - bounded->r[k]), o.max_correction * (1 + 1e-12));
  size_t saturated = 0;
  const std::vector<double> u = bounded->controller.Apply(r, 1e-3, 100, r.size(), &saturated);
  for (size_t k = 0; k < r.size(); ++k)
    EXPECT_LE(std::fabs(u[k] - r[k]), o.max_correction * (1 + 1e-12)) << k;
  // A tighter bound than the network's output must saturate somewhere.
  ControllerModel tight = bounded->controller;
  tight.max_correction = 0.1 * o.max_correction;
  tight.Apply(r, 1e-3, 100, r.size(), &saturated);
  EXPECT_GT(saturated, 0u);
}

// A slower reference gets a longer training trajectory: 1.5 of its periods after the washout
// (what the paper's 2 s hold of its 1 Hz sine, which keeps its 2 s), within the reference and
// kTrajectoryStretch x trajectory_duration; trajectory_periods 0 keeps trajectory_duration.
TEST(OptimalInputTest, ASlowReferenceIsTrainedOnAsManyOfItsPeriodsAsThePapers) {
  const JointModel m = StableJoint();
  auto sine = [](double f, double seconds) {
    std::vector<double> r(static_cast<size_t>(seconds * 1000.0));
    for (size_t k = 0; k < r.size(); ++k)
      r[k] = 0.009 * std::sin(2.0 * 3.14159265358979 * f * static_cast<double>(k) * 1e-3);
    return r;
  };
  ControllerOptions o;
  o.optimal_iterations = 2;
  o.distill_iterations = 2;
  o.distill_starts = 1;
  o.fine_tune_iterations = 0;
  auto length = [&](double f, double seconds, const ControllerOptions& opt) {
    auto c = TrainController(m, sine(f, seconds), 1e-3, opt);
    EXPECT_TRUE(c.ok()) << c.status().ToString();
    return c.ok() ? c->trajectory_s : -1.0;
  };
  EXPECT_NEAR(length(1.0, 3.5, o), 2.0, 1e-9);  // the paper's
  EXPECT_NEAR(length(0.5, 5.0, o), 3.5, 0.02);  // 0.5 s + 1.5 periods of 2 s
  EXPECT_NEAR(length(0.8, 5.0, o), 2.375, 0.02);
  EXPECT_NEAR(length(0.5, 2.5, o), 2.5 - 0.002 * (o.preview + 1), 1e-9);  // the reference ends
  EXPECT_NEAR(length(0.05, 60.0, o), kTrajectoryStretch * o.trajectory_duration, 1e-9);
  ControllerOptions off = o;
  off.trajectory_periods = 0.0;
  EXPECT_NEAR(length(0.5, 5.0, off), 2.0, 1e-9);
  off.trajectory_periods = 101.0;
  EXPECT_EQ(off.Validate().field(), "trajectory_periods");
}

// Through a grey-box model the optimal input starts from the model's inverse, which scores far
// better than the zero start after the same iterations; the stage says where it started, and the
// bound holds from the start.
TEST(OptimalInputTest, TheInverseStartReachesALowerCostThanZero) {
  const JointModel m = StableJoint();
  const std::vector<double> r = SlowSine();
  ControllerOptions o;
  o.optimal_iterations = 10;
  o.distill_iterations = 5;
  o.fine_tune_iterations = 0;
  o.optimal_continuation = 1.0;  // the start alone (the continuation helps the zero start too)
  o.optimal_inverse_start = true;
  auto inverse = TrainController(m, r, 1e-3, o);
  ASSERT_TRUE(inverse.ok()) << inverse.status().ToString();
  o.optimal_inverse_start = false;
  auto zero = TrainController(m, r, 1e-3, o);
  ASSERT_TRUE(zero.ok()) << zero.status().ToString();
  ASSERT_FALSE(inverse->stages.empty());
  ASSERT_FALSE(zero->stages.empty());
  EXPECT_EQ(inverse->stages[0].start.rfind("inverse", 0), 0u) << inverse->stages[0].start;
  EXPECT_EQ(zero->stages[0].start, "zero");
  EXPECT_LT(inverse->stages[0].predicted_rmse, 0.5 * zero->stages[0].predicted_rmse);
  o.optimal_inverse_start = true;
  o.max_correction = 1e-5;
  auto bounded = TrainController(m, r, 1e-3, o);
  ASSERT_TRUE(bounded.ok());
  for (size_t k = 0; k < bounded->optimal_u.size(); ++k)
    EXPECT_LE(std::fabs(bounded->optimal_u[k] - bounded->r[k]), o.max_correction * (1 + 1e-12));
}

// The continuation of stage 1 through smoothed copies of a grey-box model: Smoothed widens the
// friction's and the gap's smoothing by exactly its factor and nothing else; on a joint whose
// arm sticks (strong Coulomb friction, sharp) the continued stage 1 ends lower than the plain
// one with the same last pass; optimal_continuation 1 runs no smoothed pass; progress never
// steps back and ends at the stage's optimal_iterations.
TEST(OptimalInputTest, TheContinuationThroughSmoothedModelsGetsPastASticking) {
  auto isp = [](double y) { return std::log(std::expm1(y)); };
  JointModel m = StableJoint();
  m.theta[14] = isp(0.6);   // Coulomb friction well above what the spring gives at small gaps
  m.theta[16] = isp(1e-4);  // a sharp tanh
  const std::vector<double> a = m.ScaledCoefficients(), b = m.Smoothed(7.0).ScaledCoefficients();
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    const double want = i == 13 || i == 16 ? 7.0 * a[i] : a[i];  // s and eps
    EXPECT_NEAR(b[i], want, 1e-12 * std::fabs(want)) << i;
  }
  const std::vector<double> r = SlowSine();
  ControllerOptions o;
  o.optimal_iterations = 40;
  o.distill_iterations = 5;
  o.distill_starts = 1;
  o.fine_tune_iterations = 0;
  o.optimal_continuation = 1.0;
  auto plain = TrainController(m, r, 1e-3, o);
  ASSERT_TRUE(plain.ok()) << plain.status().ToString();
  o.optimal_continuation = 30.0;
  o.optimal_continuation_iterations = 40;
  Progress progress;
  auto continued = TrainController(m, r, 1e-3, o, progress.Callback());
  ASSERT_TRUE(continued.ok()) << continued.status().ToString();
  std::printf("# stage 1 objective: %.4g plain, %.4g continued; settled RMS %.3g / %.3g deg\n",
              plain->stages[0].report.final_objective, continued->stages[0].report.final_objective,
              plain->stages[0].predicted_rmse * 57.29577951308232,
              continued->stages[0].predicted_rmse * 57.29577951308232);
  EXPECT_LT(continued->stages[0].report.final_objective, plain->stages[0].report.final_objective);
  EXPECT_EQ(progress.steps_back, 0);
  EXPECT_EQ(progress.last, o.optimal_iterations + o.distill_iterations);
  o.optimal_continuation = 0.5;
  EXPECT_EQ(TrainController(m, r, 1e-3, o).status().field(), "optimal_continuation");
}

// Several seeded starts of the network's fit: the one kept fits the optimal input at least as
// well as the first start alone (the single-start run), it is not always the first, and
// progress counts every start's iterations without stepping back.
TEST(OptimalInputTest, TheKeptDistillationStartFitsAtLeastAsWellAsTheFirst) {
  const JointModel m = StableJoint();
  const std::vector<double> r = SlowSine();
  ControllerOptions o;
  o.optimal_iterations = 40;
  o.distill_iterations = 30;
  o.fine_tune_iterations = 0;
  o.distill_starts = 1;
  auto one = TrainController(m, r, 1e-3, o);
  ASSERT_TRUE(one.ok()) << one.status().ToString();
  o.distill_starts = 4;
  Progress progress;
  auto four = TrainController(m, r, 1e-3, o, progress.Callback());
  ASSERT_TRUE(four.ok()) << four.status().ToString();
  ASSERT_EQ(one->stages.size(), 2u);
  ASSERT_EQ(four->stages.size(), 2u);
  EXPECT_EQ(four->stages[1].name, "distilled");
  EXPECT_LE(four->stages[1].report.final_objective, one->stages[1].report.final_objective);
  EXPECT_NE(four->controller.theta, one->controller.theta) << "the first start was kept";
  EXPECT_EQ(progress.steps_back, 0);
  EXPECT_EQ(progress.last, o.optimal_iterations + 4 * o.distill_iterations);
  o.distill_starts = 17;
  EXPECT_EQ(TrainController(m, r, 1e-3, o).status().field(), "distill_starts");
}

// The sharpened refit runs only where the fine-tuned network's predicted maximum exceeds
// sharpen_factor x the model's error: never without a model error, never when that error is
// larger than the figure reached; where it runs, its two stages are reported with the reason,
// the network kept is the refit only if the model predicts it tracks better, and progress never
// steps back and ends at ProgressTotal().
TEST(OptimalInputTest, TheSharpenedRefitRunsOnlyWhereTheNetworkLimitsTheTracking) {
  const JointModel m = StableJoint();
  const std::vector<double> r = SlowSine();
  ControllerOptions o;
  o.optimal_iterations = 40;
  o.distill_iterations = 30;
  o.distill_starts = 1;
  o.fine_tune_iterations = 20;
  auto plain = TrainController(m, r, 1e-3, o);  // model_error 0: unknown
  ASSERT_TRUE(plain.ok()) << plain.status().ToString();
  ASSERT_EQ(plain->stages.size(), 3u);
  const double reached = plain->stages.back().predicted_max_error;
  ASSERT_GT(reached, 0.0);
  o.model_error = reached;  // the network is within 2x of the model: no refit
  auto near = TrainController(m, r, 1e-3, o);
  ASSERT_TRUE(near.ok());
  EXPECT_EQ(near->stages.size(), 3u);
  EXPECT_EQ(near->controller.theta, plain->controller.theta);
  o.model_error = 0.1 * reached;
  Progress progress;
  auto sharp = TrainController(m, r, 1e-3, o, progress.Callback());
  ASSERT_TRUE(sharp.ok()) << sharp.status().ToString();
  ASSERT_EQ(sharp->stages.size(), 5u);
  EXPECT_EQ(sharp->stages[3].name, "sharpened_fit");
  EXPECT_EQ(sharp->stages[4].name, "sharpened");
  const std::string& note = sharp->stages[4].start;
  const bool kept = note.rfind("kept", 0) == 0;
  EXPECT_TRUE(kept || note.rfind("not kept", 0) == 0) << note;
  if (kept) {
    EXPECT_LT(sharp->stages[4].predicted_max_error, reached);
    EXPECT_NE(sharp->controller.theta, plain->controller.theta);
  } else {
    EXPECT_EQ(sharp->controller.theta, plain->controller.theta);
  }
  EXPECT_NEAR(sharp->predicted_max_error, kept ? sharp->stages[4].predicted_max_error : reached,
              1e-12);
  EXPECT_EQ(progress.steps_back, 0);
  EXPECT_EQ(progress.last, o.ProgressTotal());
  o.sharpen_factor = -1.0;
  EXPECT_EQ(TrainController(m, r, 1e-3, o).status().field(), "sharpen_factor");
}

TEST(ControllerTest, ApplyLimitsTheCorrectionsRate) {
  ControllerModel c;
  c.theta = InitControllerParameters(c, 1);
  SplitMix64 rng(4);
  for (int i = 0; i < c.theta.size(); ++i) c.theta[i] = 0.5 * rng.Normal();
  std::vector<double> r(400);
  for (size_t k = 0; k < r.size(); ++k) r[k] = 0.01 * std::sin(0.03 * static_cast<double>(k));
  c.max_rate = 0.05;  // unit / s: at most 5e-5 per 1 ms sample
  size_t saturated = 0;
  const std::vector<double> u = c.Apply(r, 1e-3, 10, r.size(), &saturated);
  double prev = 0.0;
  for (size_t k = 10; k < r.size(); ++k) {
    EXPECT_LE(std::fabs((u[k] - r[k]) - prev), 0.05 * 1e-3 * (1 + 1e-9)) << k;
    prev = u[k] - r[k];
  }
  EXPECT_GT(saturated, 0u);
}

}  // namespace
}  // namespace jointlab::engine
