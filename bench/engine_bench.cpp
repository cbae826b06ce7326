// Engine benchmarks: the plant (and later the RKNN gradient, identification, controller, pipeline).
#include <benchmark/benchmark.h>

#include <cmath>
#include <vector>

#include <algorithm>

#include "jointlab/engine/controller.h"
#include "jointlab/engine/experiment.h"
#include "jointlab/engine/identify.h"
#include "jointlab/engine/joint_model.h"
#include "jointlab/engine/plant.h"
#include "jointlab/engine/reference.h"

namespace {

using namespace jointlab::engine;

// The 2.5 s paper reference through the plant at the default steps (250 000 RK4 steps).
void BM_plant_paper_run(benchmark::State& state) {
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  ReferenceSpec ref;
  ref.duration = 2.5;
  const std::vector<double> r = *SampleReference(ref, 1e-3);
  for (auto _ : state) {
    PlantRun run = plant->Simulate(r);
    benchmark::DoNotOptimize(run.phi_A.data());
  }
}
BENCHMARK(BM_plant_paper_run)->Name("plant_paper_run")->Unit(benchmark::kMillisecond);

}  // namespace

namespace {

// The paper's measurement: 0..1 s of the plant on the paper sine, as (u, y).
struct PaperWindow {
  std::vector<double> u, y;
  PaperWindow() {
    auto plant = Plant::Create(PlantParams{}, PlantOptions{});
    ReferenceSpec ref;
    ref.duration = 1.0;
    u = *SampleReference(ref, 1e-3);
    y = plant->Simulate(u).phi_A;
  }
};

// One cost + gradient of the default identification cost on the paper window.
void BM_rknn_gradient(benchmark::State& state) {
  const PaperWindow w;
  const IdentifyOptions o;
  std::vector<double> u = ResampleLinear(w.u, 1e-3, o.step), y = ResampleLinear(w.y, 1e-3, o.step);
  double scale = 0;
  for (double v : y) scale = std::max(scale, std::fabs(v));
  for (double& v : u) v /= scale;
  for (double& v : y) v /= scale;
  const int n = static_cast<int>(u.size());
  RknnFitObjective obj(o.shape, o.step / o.time_scale, u, y, FitSequences(o, n, true), o.lambda1);
  const Eigen::VectorXd theta = InitRknnParameters(o.shape, 1);
  Eigen::VectorXd grad(theta.size());
  double f = 0;
  for (auto _ : state) {
    obj.Evaluate(theta, f, grad);
    benchmark::DoNotOptimize(grad.data());
  }
}
BENCHMARK(BM_rknn_gradient)->Name("rknn_gradient")->Unit(benchmark::kMillisecond);

// The paper's identification: 0..1 s window, 500 iterations, defaults.
void BM_identify_paper(benchmark::State& state) {
  const PaperWindow w;
  const IdentifyOptions o;
  for (auto _ : state) {
    auto r = Identify(w.u, w.y, 1e-3, o);
    benchmark::DoNotOptimize(r.ok());
  }
}
BENCHMARK(BM_identify_paper)->Name("identify_paper")->Unit(benchmark::kMillisecond)->Iterations(1);

// One cost + gradient (exact RK4 adjoint) of the grey-box joint model on the paper window.
void BM_joint_gradient(benchmark::State& state) {
  const PaperWindow w;
  JointModel m;
  const std::vector<double> u = ResampleLinear(w.u, 1e-3, m.step),
                            y = ResampleLinear(w.y, 1e-3, m.step);
  double scale = 0;
  for (double v : y) scale = std::max(scale, std::fabs(v));
  std::vector<double> us = u, ys = y;
  for (double& v : us) v /= scale;
  for (double& v : ys) v /= scale;
  JointFitObjective obj(m, {us}, {ys}, 30.0, 0.015);
  Eigen::VectorXd theta = Eigen::VectorXd::Zero(JointModel::ParameterCount(m.drive_states));
  theta[0] = -1.4;
  theta[2] = 1.0;
  Eigen::VectorXd grad(theta.size());
  double f = 0;
  for (auto _ : state) {
    obj.Evaluate(theta, f, grad);
    benchmark::DoNotOptimize(grad.data());
  }
}
BENCHMARK(BM_joint_gradient)->Name("joint_gradient")->Unit(benchmark::kMillisecond);

// The grey-box model's fit on the paper window with options `o`, once per benchmark iteration.
void FitPaperWindow(benchmark::State& state, const JointFitOptions& o) {
  const PaperWindow w;
  const MeasuredRecord rec{"window", 1e-3, w.u, w.y};
  for (auto _ : state) {
    auto r = FitJointModel({rec}, {}, 2e-3, 0.02, 0.0, o);
    benchmark::DoNotOptimize(r.ok());
  }
}

// Linear stage, 6 starts, full fit; 2 and 4 substeps: defaults but the spring without lost
// motion.
void BM_joint_fit_paper(benchmark::State& state) {
  JointFitOptions o;
  o.lost_motion = JointLostMotion::kOff;
  FitPaperWindow(state, o);
}
BENCHMARK(BM_joint_fit_paper)
    ->Name("joint_fit_paper")
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

// The spring with lost motion at 2 substeps (the experiment's third candidate: 3 starts, full
// fit).
void BM_joint_fit_paper_lost_motion(benchmark::State& state) {
  JointFitOptions o;
  o.lost_motion = JointLostMotion::kOn;
  o.substeps = 2;
  FitPaperWindow(state, o);
}
BENCHMARK(BM_joint_fit_paper_lost_motion)
    ->Name("joint_fit_paper_lost_motion")
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

}  // namespace

namespace {

// The paper's controller training: 100 iterations through a model identified on the paper window.
void BM_controller_paper(benchmark::State& state) {
  const PaperWindow w;
  auto id = Identify(w.u, w.y, 1e-3, IdentifyOptions{});
  ReferenceSpec ref;
  ref.duration = 3.6;
  const std::vector<double> r = *SampleReference(ref, 1e-3);
  for (auto _ : state) {
    auto c = TrainController(id->model, r, 1e-3, ControllerOptions{});
    benchmark::DoNotOptimize(c.ok());
  }
}
BENCHMARK(BM_controller_paper)
    ->Name("controller_paper")
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

// The default training (optimal input, fitted network, fine-tuning) through the grey-box model of
// the paper window, and the paper's cost (7) through the same model beside it.
void ControllerThroughJoint(benchmark::State& state, ControllerTraining training) {
  const PaperWindow w;
  const MeasuredRecord rec{"window", 1e-3, w.u, w.y};
  auto fit = FitJointModel({rec}, {}, 2e-3, 0.02, 0.0, JointFitOptions{});
  ReferenceSpec ref;
  ref.duration = 3.6;
  const std::vector<double> r = *SampleReference(ref, 1e-3);
  ControllerOptions o;
  o.training = training;
  for (auto _ : state) {
    auto c = TrainController(fit->model, r, 1e-3, o);
    benchmark::DoNotOptimize(c.ok());
  }
}
void BM_controller_joint_optimal(benchmark::State& state) {
  ControllerThroughJoint(state, ControllerTraining::kOptimalInput);
}
void BM_controller_joint_cost(benchmark::State& state) {
  ControllerThroughJoint(state, ControllerTraining::kCost);
}
BENCHMARK(BM_controller_joint_optimal)
    ->Name("controller_joint_optimal_input")
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);
BENCHMARK(BM_controller_joint_cost)
    ->Name("controller_joint_cost")
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

// The whole three-phase experiment with its baseline, at the defaults.
void BM_experiment_paper(benchmark::State& state) {
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  ReferenceSpec ref;
  ref.duration = 3.6;
  const std::vector<double> r_long = *SampleReference(ref, 1e-3);
  const std::vector<double> r(r_long.begin(), r_long.begin() + 3500),
      pre(r_long.begin() + 3500, r_long.end());
  for (auto _ : state) {
    auto x = RunExperiment(*plant, r, pre, nullptr, ExperimentOptions{});
    benchmark::DoNotOptimize(x.ok());
  }
}
BENCHMARK(BM_experiment_paper)
    ->Name("experiment_paper")
    ->Unit(benchmark::kMillisecond)
    ->Iterations(1);

}  // namespace
