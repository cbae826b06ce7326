// The three-phase experiment: phases, figures, the guard, determinism.
#include "jointlab/engine/experiment.h"
#include "jointlab/engine/metrics.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <map>

#include "jointlab/engine/reference.h"

namespace jointlab::engine {
namespace {

std::map<std::string, double> Metrics(const ExperimentResult& x) {
  return {x.metrics.begin(), x.metrics.end()};
}

// The paper's reference over the 3.5 s run, rad at 1 ms.
std::vector<double> PaperReference() {
  ReferenceSpec ref;
  ref.duration = 3.5;
  return *SampleReference(ref, 1e-3);
}

TEST(ExperimentPhasesTest, OrderIsChecked) {
  ExperimentPhases p;
  EXPECT_TRUE(p.Validate(3.5).ok());
  p.measure_to = 2.0;
  EXPECT_EQ(p.Validate(3.5).field(), "apply_from");
  p = ExperimentPhases{};
  p.window_to = 1.2;
  EXPECT_EQ(p.Validate(3.5).field(), "window_to");
  p = ExperimentPhases{};
  EXPECT_EQ(p.Validate(2.0).field(), "window_to");
  p = ExperimentPhases{};
  p.settled_from = 1.0;
  EXPECT_EQ(p.Validate(3.5).field(), "settled_from");
  p = ExperimentPhases{};
  p.measure_from = 1.0;
  EXPECT_EQ(p.Validate(3.5).field(), "measure_to");
}

ExperimentOptions With(const IdentifyOptions& rknn, const ControllerOptions& c,
                       ExperimentStructure structure = ExperimentStructure::kAuto) {
  ExperimentOptions o;
  o.rknn = rknn;
  o.controller = c;
  o.structure = structure;
  return o;
}

// The paper's experiment (3.5 s of its sine, the preview past its end) with these options.
Result<ExperimentResult> RunPaper(const ExperimentOptions& o) {
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  if (!plant.ok()) return plant.status();
  ReferenceSpec ref;
  ref.duration = 3.6;
  const std::vector<double> r_long = *SampleReference(ref, 1e-3);
  const std::vector<double> r(r_long.begin(), r_long.begin() + 3500);
  const std::vector<double> pre(r_long.begin() + 3500, r_long.end());
  return RunExperiment(*plant, r, pre, nullptr, o);
}

class PaperExperimentTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    auto x = RunPaper(ExperimentOptions{});
    ASSERT_TRUE(x.ok()) << x.status().ToString();
    result_ = new ExperimentResult(std::move(*x));
  }
  static void TearDownTestSuite() { delete result_; }
  static ExperimentResult* result_;
};
ExperimentResult* PaperExperimentTest::result_ = nullptr;

TEST_F(PaperExperimentTest, BaselineFiguresMatchTheScenario) {
  auto m = Metrics(*result_);
  EXPECT_NEAR(m["baseline_max_error_whole_deg"], 0.1189, 5e-4);
  EXPECT_NEAR(m["baseline_max_error_deg"], 0.0813, 5e-4);
  EXPECT_NEAR(m["baseline_rmse_deg"], 0.0601, 5e-4);
  EXPECT_NEAR(m["baseline_settled_max_error_deg"], 0.0813, 5e-4);
  EXPECT_NEAR(m["switch_on_error_deg"], 0.0813, 5e-4);
  // The paper joint's error on u = r is periodic with its 1 Hz sine: nothing to warn about.
  EXPECT_NEAR(result_->reference_period_s, 1.0, 1e-6);
  EXPECT_LT(m["baseline_period_change_ratio"], 0.02);
  EXPECT_TRUE(result_->loop_warning.empty()) << result_->loop_warning;
  // Its model forgets a small input difference before the settled window: no gain warning.
  EXPECT_LT(m["model_input_gain"], 0.5);
  EXPECT_TRUE(result_->gain_warning.empty()) << result_->gain_warning;
}

// Twice the backlash, more lost motion, 1.5 x the Coulomb friction, half the gear stiffness.
PlantParams SoftGear() {
  PlantParams p;
  p.phi_B = 0.30e-3;
  p.phi_LM = 0.44e-3;
  p.tau_C0 = 750.0;
  p.c_G = 4.47e6;
  return p;
}

// The paper experiment on the soft gear (the paper's sine, 3.5 s and its preview) with options o.
Result<ExperimentResult> SoftGearExperiment(const ExperimentOptions& o) {
  auto plant = Plant::Create(SoftGear(), PlantOptions{});
  if (!plant.ok()) return plant.status();
  ReferenceSpec ref;
  ref.duration = 3.6;
  const std::vector<double> r_long = *SampleReference(ref, 1e-3);
  const std::vector<double> r(r_long.begin(), r_long.begin() + 3500);
  const std::vector<double> pre(r_long.begin() + 3500, r_long.end());
  return RunExperiment(*plant, r, pre, nullptr, o);
}

// The soft gear in motion amplifies a small input difference (the plant 30 x, plant_test), and
// the grey-box model fitted to it says so on the input the controller applies (measured: 50 x;
// the paper's joint 0.02 x): the experiment warns that no feed-forward can be accurate there.
TEST(LoopWarningTest, AJointThatAmplifiesASmallInputDifferenceIsNamed) {
  ExperimentOptions o;
  o.structure = ExperimentStructure::kJoint;
  o.rknn.optimizer.max_iterations = 20;  // compared only
  o.threads = 2;
  // The gain is measured on the input the controller applies (on u = r this model's is 0.84).
  auto x = SoftGearExperiment(o);
  ASSERT_TRUE(x.ok()) << x.status().ToString();
  std::printf("# model_input_gain %.3g\n", x->model_input_gain);
  EXPECT_GT(Metrics(*x)["model_input_gain"], 2.0 * kInputGainWarning);
  EXPECT_NE(x->gain_warning.find("cannot be accurate"), std::string::npos) << x->gain_warning;
}

// A soft, lightly damped gear with wide backlash: its loop's own 7 Hz motion is not locked to
// the reference, so the error on u = r changes from one period to the next, and the experiment
// says that a feed-forward cannot cancel that part (the figures come from the baseline alone,
// so the cheapest training will do).
TEST(LoopWarningTest, AJointWhoseErrorIsNotPeriodicWithTheReferenceIsNamed) {
  ExperimentOptions o;
  o.structure = ExperimentStructure::kLinear;
  o.linear_order = 2;
  o.controller.training = ControllerTraining::kCost;
  o.controller.optimizer.max_iterations = 5;
  auto x = SoftGearExperiment(o);
  ASSERT_TRUE(x.ok()) << x.status().ToString();
  auto m = Metrics(*x);
  EXPECT_NEAR(x->reference_period_s, 1.0, 1e-6);
  EXPECT_GT(m["baseline_period_change_ratio"], 0.5);
  EXPECT_GT(m["baseline_period_change_deg"], 0.08);
  EXPECT_NE(x->loop_warning.find("cannot cancel"), std::string::npos) << x->loop_warning;
}

TEST_F(PaperExperimentTest, OneContinuousRunUntilSwitchOn) {
  // u = r and the same plant trajectory as the baseline before 1.5 s; the controller after.
  for (size_t k = 0; k < 1500; ++k) {
    ASSERT_EQ(result_->run.u[k], result_->r[k]);
    ASSERT_EQ(result_->run.phi_A[k], result_->baseline.phi_A[k]);
  }
  EXPECT_TRUE(result_->controller_applied) << result_->guard_reason;
  EXPECT_NE(result_->run.u[2000], result_->r[2000]);
}

TEST_F(PaperExperimentTest, IdentifiesAndCompensates) {
  auto m = Metrics(*result_);
  EXPECT_GE(m["rknn_accuracy"], 0.96);
  EXPECT_LE(m["rknn_extrapolation_max_error_deg"], 0.025);
  EXPECT_GE(m["improvement"], 0.6);  // settled max error cut by at least 60 %
  EXPECT_LT(m["tracking_settled_rmse_deg"], 0.5 * m["baseline_settled_rmse_deg"]);
  EXPECT_GT(m["improvement_vs_whole"], m["improvement"]);
  // The paper's figures on the settled window (0.012 / 0.0026 deg; measured 0.0057 / 0.0024).
  EXPECT_LE(m["tracking_settled_rmse_deg"], 0.0026);
  EXPECT_LE(m["tracking_settled_max_error_deg"], 0.012);
  EXPECT_EQ(m["controller_saturated_fraction"], 0.0);
  EXPECT_LT(m["guard_predicted_rmse_deg"], m["guard_predicted_passthrough_rmse_deg"]);
  // The model follows its input past the window: one identification was enough.
  EXPECT_EQ(m["rknn_attempts"], 1.0);
  EXPECT_LE(m["rknn_free_run_gap_deg"], result_->plausibility_limit_deg);
}

// The fits of phase 2a on two threads: every figure and every sample the same as on one (the
// suite's run), bit for bit.
TEST_F(PaperExperimentTest, TwoThreadsGiveTheSameRunBitForBit) {
  ExperimentOptions o;
  o.threads = 2;
  auto x = RunPaper(o);
  ASSERT_TRUE(x.ok()) << x.status().ToString();
  const auto a = Metrics(*result_), b = Metrics(*x);
  ASSERT_EQ(a.size(), b.size());
  for (const auto& [k, v] : a) {
    ASSERT_TRUE(b.count(k)) << k;
    EXPECT_EQ(std::memcmp(&v, &b.at(k), sizeof v), 0) << k << ": " << v << " vs " << b.at(k);
  }
  ASSERT_EQ(x->run.u.size(), result_->run.u.size());
  EXPECT_EQ(std::memcmp(x->run.u.data(), result_->run.u.data(), 8 * x->run.u.size()), 0);
  EXPECT_EQ(std::memcmp(x->run.phi_A.data(), result_->run.phi_A.data(), 8 * x->run.phi_A.size()),
            0);
  EXPECT_EQ(x->joint.model.theta, result_->joint.model.theta);
  ExperimentOptions bad;
  bad.threads = 0;
  EXPECT_EQ(bad.Validate(3.5).field(), "threads");
}

// The RKNN's race against the grey-box model (auto; off by default): at 4 it records the hold-out
// figure after each initialisation and the first stage and goes on (2.5x behind), every figure
// as without it (on two threads, bit for bit as the suite's run on one); held to 1x it stops
// after its first stage, the same on two threads, and the controller, trained through the
// grey-box model either way, drives the joint exactly as without the race.
TEST_F(PaperExperimentTest, AnRknnFarBehindTheGreyBoxModelIsStoppedAfterItsFirstStage) {
  EXPECT_TRUE(result_->rknn_race.empty());  // off by default
  EXPECT_EQ(result_->rknn_race_bar_deg, 0.0);
  ExperimentOptions o;
  o.rknn.race_factor = 4.0;
  o.threads = 2;
  auto w = RunPaper(o);
  ASSERT_TRUE(w.ok()) << w.status().ToString();
  ASSERT_EQ(w->rknn_race.size(), 4u);
  EXPECT_EQ(w->rknn_race[0].first, "restart 1");
  EXPECT_EQ(w->rknn_race[3].first, "first stage");
  EXPECT_TRUE(w->rknn_race_stop.empty()) << w->rknn_race_stop;
  EXPECT_EQ(w->rknn_race_bar_deg, 4.0 * w->joint_holdout_rmse_deg);
  EXPECT_LE(w->rknn_race[3].second, w->rknn_race_bar_deg);
  EXPECT_EQ(w->identification.report.iterations, 500);
  const auto base = Metrics(*result_), raced = Metrics(*w);
  for (const auto& [k, v] : base) EXPECT_EQ(std::memcmp(&v, &raced.at(k), sizeof v), 0) << k;

  o.rknn.race_factor = 1.0;
  o.threads = 1;
  auto x = RunPaper(o);
  ASSERT_TRUE(x.ok()) << x.status().ToString();
  EXPECT_NE(x->rknn_race_stop.find("stopped after its first stage"), std::string::npos)
      << x->rknn_race_stop;
  EXPECT_EQ(x->rknn_race_bar_deg, x->joint_holdout_rmse_deg);
  EXPECT_GT(x->rknn_race.back().second, x->rknn_race_bar_deg);
  EXPECT_EQ(x->identification.report.termination, Termination::kStoppedEarly);
  EXPECT_LT(x->identification.report.iterations, 500);
  EXPECT_EQ(x->identify_attempts, 1);  // a model stopped by the race is not identified again
  EXPECT_TRUE(x->through_joint);
  ASSERT_EQ(x->run.u.size(), result_->run.u.size());
  EXPECT_EQ(std::memcmp(x->run.u.data(), result_->run.u.data(), 8 * x->run.u.size()), 0);
  // Its figures are the stopped model's, worse than the whole fit's.
  EXPECT_GT(x->rknn_holdout_rmse_deg, result_->rknn_holdout_rmse_deg);

  o.threads = 2;
  auto y = RunPaper(o);
  ASSERT_TRUE(y.ok()) << y.status().ToString();
  const auto a = Metrics(*x), b = Metrics(*y);
  for (const auto& [k, v] : a) EXPECT_EQ(std::memcmp(&v, &b.at(k), sizeof v), 0) << k;
  EXPECT_EQ(y->rknn_race, x->rknn_race);

  IdentifyOptions bad;
  bad.race_factor = 0.5;
  EXPECT_EQ(bad.Validate().field(), "race_factor");
}

TEST_F(PaperExperimentTest, ChoosesTheGreyBoxModelOnTheHoldout) {
  // Backlash and friction: neither the linear model nor the RKNN predicts the hold-out as the
  // grey-box joint model does, and its fitted Coulomb friction is the plant's (tau_C0 / J_A).
  auto m = Metrics(*result_);
  EXPECT_TRUE(result_->through_joint) << result_->model_statement;
  EXPECT_FALSE(result_->through_linear);
  EXPECT_EQ(m["controller_through_joint"], 1.0);
  EXPECT_LT(m["joint_holdout_rmse_deg"], m["rknn_holdout_rmse_deg"]);
  EXPECT_LT(m["rknn_holdout_rmse_deg"], m["linear_holdout_rmse_deg"]);
  EXPECT_GE(m["linear_order"], 1.0);
  EXPECT_LE(m["linear_order"], 4.0);
  EXPECT_EQ(result_->linear.order_holdout_rmse.size(), 4u);  // chosen on the hold-out
  EXPECT_GT(m["linear_rmse_deg"], 0.0);
  double coulomb = 0.0;
  for (const auto& [name, v] : result_->joint.model.Physical())
    if (name == "coulomb_per_inertia") coulomb = v;
  EXPECT_NEAR(coulomb, PlantParams{}.tau_C0 / PlantParams{}.J_A, 0.15 * 500.0 / 1092.0);  // 0.505
  EXPECT_NE(result_->model_statement.find("grey-box joint model"), std::string::npos);
  EXPECT_NE(result_->guard_reason.find("grey-box joint model's error"), std::string::npos);
  EXPECT_TRUE(result_->guard.applied && result_->guard.fit_ok && result_->guard.track_ok &&
              result_->guard.prediction_ok);
  // The training went through its three stages, each predicted better than u = r.
  ASSERT_EQ(result_->controller.stages.size(), 3u);
  EXPECT_EQ(result_->controller.stages[0].name, "optimal_input");
  EXPECT_EQ(result_->controller.stages[1].name, "distilled");
  EXPECT_EQ(result_->controller.stages[2].name, "fine_tuned");
  for (const ControllerStage& st : result_->controller.stages)
    EXPECT_LT(st.predicted_max_error, 0.5 * result_->controller.passthrough_max_error) << st.name;
}

TEST(ExperimentTest, AnRknnThatDoesNotPredictTheHoldoutGivesWayToTheLinearModel) {
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  const std::vector<double> r = PaperReference();
  IdentifyOptions bad;  // far too little training: the RKNN cannot hold past its window
  bad.optimizer.max_iterations = 4;
  bad.restarts = 1;
  ControllerOptions c;
  c.optimizer.max_iterations = 20;
  ExperimentOptions xo = With(bad, c);
  xo.joint.linear_iterations = 0;  // and the grey-box model left at its generic start
  xo.joint.iterations = 1;
  xo.joint.restarts = 1;
  auto x = RunExperiment(*plant, r, {}, nullptr, xo);
  ASSERT_TRUE(x.ok()) << x.status().ToString();
  EXPECT_TRUE(x->through_linear) << x->model_statement;
  EXPECT_LT(x->linear_holdout_rmse_deg, x->joint_holdout_rmse_deg);
  EXPECT_LT(x->linear_holdout_rmse_deg, x->rknn_holdout_rmse_deg);
  EXPECT_NE(x->model_statement.find("linear OE model"), std::string::npos);
  EXPECT_NE(x->guard_reason.find("linear model's error"), std::string::npos);
  EXPECT_EQ(x->guard.holdout_max_deg, x->linear_holdout_max_deg);
  EXPECT_FALSE(x->linear.model.neural_active);
  // The controller was trained through the linear model: its prediction is that model's.
  EXPECT_GT(x->controller.passthrough_rmse, 0.0);
  // Forcing the RKNN gives the other model (and the guard then refuses it: see below).
  xo.structure = ExperimentStructure::kRknn;
  auto y = RunExperiment(*plant, r, {}, nullptr, xo);
  ASSERT_TRUE(y.ok());
  EXPECT_FALSE(y->through_linear);
  EXPECT_FALSE(y->through_joint);
  EXPECT_EQ(y->linear_holdout_rmse_deg, x->linear_holdout_rmse_deg);  // reported either way
}

TEST(ExperimentTest, TheLinearModelCanBeChosenAndItsOrderFixed) {
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  const std::vector<double> r = PaperReference();
  IdentifyOptions o;
  o.optimizer.max_iterations = 5;
  o.restarts = 1;
  ControllerOptions c;
  c.optimizer.max_iterations = 5;
  ExperimentOptions xo = With(o, c, ExperimentStructure::kLinear);
  xo.linear_order = 3;
  auto x = RunExperiment(*plant, r, {}, nullptr, xo);
  ASSERT_TRUE(x.ok()) << x.status().ToString();
  EXPECT_TRUE(x->through_linear);
  EXPECT_EQ(x->linear.model.linear.order, 3);
  EXPECT_TRUE(x->linear.order_holdout_rmse.empty());
  EXPECT_NE(x->model_statement.find("rknn.structure"), std::string::npos);
  xo.linear_order = 5;
  EXPECT_EQ(RunExperiment(*plant, r, {}, nullptr, xo).status().field(), "linear_order");
  xo.linear_order = 2;
  xo.phases.measure_to = 0.0;
  EXPECT_EQ(RunExperiment(*plant, r, {}, nullptr, xo).status().field(), "phases.measure_to");
}

TEST(ExperimentTest, GuardKeepsPassThroughWhenTheModelFailsItsHoldout) {
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  const std::vector<double> r = PaperReference();
  IdentifyOptions bad;  // far too little training: the model cannot hold past its window
  bad.optimizer.max_iterations = 4;
  bad.restarts = 1;
  ControllerOptions c;
  c.optimizer.max_iterations = 5;
  auto x = RunExperiment(*plant, r, {}, nullptr, With(bad, c, ExperimentStructure::kRknn));
  ASSERT_TRUE(x.ok());
  EXPECT_FALSE(x->through_linear);
  EXPECT_FALSE(x->controller_applied) << x->guard_reason;
  EXPECT_FALSE(x->guard.fit_ok && x->guard.track_ok) << x->guard_reason;
  auto m = Metrics(*x);
  EXPECT_EQ(m["tracking_settled_max_error_deg"], m["baseline_settled_max_error_deg"]);
  EXPECT_EQ(m["improvement"], 0.0);
}

TEST(ExperimentTest, AModelThatWandersOffItsInputIsIdentifiedAgain) {
  // A limit no model can meet: every attempt is run (seeds 1, 2), and the one whose free run
  // stays closest to its input is kept.
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  const std::vector<double> r = PaperReference();
  IdentifyOptions o;
  o.optimizer.max_iterations = 60;
  o.restarts = 1;
  o.attempts = 2;
  o.plausibility_factor = 1e-9;
  ControllerOptions c;
  c.optimizer.max_iterations = 2;
  auto x = RunExperiment(*plant, r, {}, nullptr, With(o, c));
  ASSERT_TRUE(x.ok()) << x.status().ToString();
  EXPECT_EQ(Metrics(*x)["rknn_attempts"], 2.0);
  double gaps[2];
  for (int a = 0; a < 2; ++a) {
    IdentifyOptions one = o;
    one.attempts = 1;
    one.seed = o.seed + static_cast<uint64_t>(a);
    auto y = RunExperiment(*plant, r, {}, nullptr, With(one, c));
    ASSERT_TRUE(y.ok());
    gaps[a] = y->plausibility_gap_deg;
  }
  EXPECT_NE(gaps[0], gaps[1]);
  EXPECT_EQ(x->plausibility_gap_deg, std::min(gaps[0], gaps[1]));
  // With a limit the first model meets, it is the only one.
  o.plausibility_factor = 1e9;
  auto z = RunExperiment(*plant, r, {}, nullptr, With(o, c));
  ASSERT_TRUE(z.ok());
  EXPECT_EQ(Metrics(*z)["rknn_attempts"], 1.0);
  EXPECT_EQ(z->plausibility_gap_deg, gaps[0]);
}

TEST(ExperimentTest, GuardRefusesAControllerTheModelPredictsToBeWorse) {
  // A good model, but a controller that has barely trained in the direct form (u = c(s), a
  // random network): the model predicts it tracks far worse than u = r, so it is not applied.
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  const std::vector<double> r = PaperReference();
  ControllerOptions c;
  c.form = ControllerForm::kDirect;
  c.training = ControllerTraining::kCost;
  c.optimizer.max_iterations = 1;
  auto x = RunExperiment(*plant, r, {}, nullptr, With(IdentifyOptions{}, c));
  ASSERT_TRUE(x.ok());
  EXPECT_FALSE(x->controller_applied) << x->guard_reason;
  auto m = Metrics(*x);
  EXPECT_GT(m["guard_predicted_rmse_deg"], m["guard_predicted_passthrough_rmse_deg"]);
  EXPECT_LT(m["rknn_holdout_max_error_deg"], 0.03);  // the model itself passed its checks
  EXPECT_EQ(m["tracking_settled_max_error_deg"], m["baseline_settled_max_error_deg"]);
  EXPECT_NE(x->guard_reason.find("with the controller"), std::string::npos);
  // The same controller with the check switched off goes on, and makes the joint worse.
  c.guard_prediction = false;
  auto y = RunExperiment(*plant, r, {}, nullptr, With(IdentifyOptions{}, c));
  ASSERT_TRUE(y.ok());
  EXPECT_TRUE(y->controller_applied) << y->guard_reason;
  auto my = Metrics(*y);
  EXPECT_GT(my["tracking_settled_max_error_deg"], my["baseline_settled_max_error_deg"]);
}

TEST(ExperimentTest, TheCorrectionBoundHoldsOnTheJoint) {
  // 0.05 deg is less than the correction the joint needs (about 0.08): the controller saturates,
  // and the applied |u - r| never exceeds the bound, in degrees as a user reads it.
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  const std::vector<double> r = PaperReference();
  ExperimentOptions xo;
  xo.controller.max_correction = 0.05 / kRadToDeg;
  auto x = RunExperiment(*plant, r, {}, nullptr, xo);
  ASSERT_TRUE(x.ok()) << x.status().ToString();
  double largest = 0.0;
  for (size_t k = 0; k < r.size(); ++k)
    largest = std::max(largest, std::fabs(x->run.u[k] - r[k]) * kRadToDeg);
  EXPECT_LE(largest, 0.05);
  EXPECT_GT(largest, 0.0499);
  auto m = Metrics(*x);
  EXPECT_GT(m["controller_saturated_fraction"], 0.0);
  EXPECT_LE(m["controller_saturated_fraction"], 1.0);
}

TEST(ExperimentTest, AControllerTheGuardRefusesGivesWayToTheNextModel) {
  // Twice the backlash, more lost motion and friction, a softer gear: the grey-box model predicts
  // the hold-out best, but no input through it tracks (the guard refuses its controller); auto
  // then trains through the next model on the hold-out, forcing the grey-box model does not.
  auto plant = Plant::Create(SoftGear(), PlantOptions{});
  ASSERT_TRUE(plant.ok());
  const std::vector<double> r = PaperReference();
  ExperimentOptions xo;
  xo.structure = ExperimentStructure::kJoint;
  auto forced = RunExperiment(*plant, r, {}, nullptr, xo);
  ASSERT_TRUE(forced.ok()) << forced.status().ToString();
  EXPECT_EQ(forced->controller_attempts, 1);
  ASSERT_FALSE(forced->controller_applied) << forced->guard_reason;
  xo.structure = ExperimentStructure::kAuto;
  auto x = RunExperiment(*plant, r, {}, nullptr, xo);
  ASSERT_TRUE(x.ok()) << x.status().ToString();
  EXPECT_LT(x->joint_holdout_rmse_deg, x->rknn_holdout_rmse_deg);
  EXPECT_GE(x->controller_attempts, 2);
  EXPECT_NE(x->model_statement.find("grey-box joint model's controller was refused"),
            std::string::npos)
      << x->model_statement;
  if (x->controller_applied) {
    EXPECT_FALSE(x->through_joint);
    auto m = Metrics(*x);
    EXPECT_LT(m["tracking_settled_max_error_deg"], m["baseline_settled_max_error_deg"]);
  }
}

}  // namespace
}  // namespace jointlab::engine
