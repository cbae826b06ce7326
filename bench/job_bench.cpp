// Whole jobs through the job runner (the path of `jointlab run` and of the server's workers):
// the paper experiment on every core of the machine (beside experiment_paper's one), and
// identify jobs at the sizes of real records, with the default structure choice (linear +
// neural, grey-box, and the paper's RKNN on a one-record job): EMPS-sized (24 841 samples at
// 1 kHz fitted, as many for validation) and KUKA-axis-sized (2 500 samples at 4 ms); and the
// paper experiment over 12 seeds as a study (examples/study-seeds.json), its children one after
// another on every core (as `jointlab run` runs a study).
#include <benchmark/benchmark.h>
#include <sched.h>

#include <nlohmann/json.hpp>
#include <thread>
#include <vector>

#include "jointlab/engine/plant.h"
#include "jointlab/engine/reference.h"
#include "spec.h"
#include "spec_runner.h"
#include "study_job.h"

namespace {

using jointlab::engine::Plant;
using jointlab::engine::PlantOptions;
using jointlab::engine::PlantParams;
using jointlab::engine::ReferenceKind;
using jointlab::engine::ReferenceSpec;
using nlohmann::json;

// The bench pins the process to one core; a job on all cores needs them back while it runs.
class AllCores {
 public:
  AllCores() {
    sched_getaffinity(0, sizeof saved_, &saved_);
    cpu_set_t all;
    CPU_ZERO(&all);
    const unsigned n = std::thread::hardware_concurrency();
    for (unsigned i = 0; i < n && i < CPU_SETSIZE; ++i) CPU_SET(i, &all);
    sched_setaffinity(0, sizeof all, &all);
  }
  ~AllCores() { sched_setaffinity(0, sizeof saved_, &saved_); }
  AllCores(const AllCores&) = delete;
  AllCores& operator=(const AllCores&) = delete;

 private:
  cpu_set_t saved_;
};

int Cores() {
  return static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
}

void RunSpec(benchmark::State& state, const json& doc, int threads) {
  auto spec = jointlab::server::ParseJobSpec(doc);
  if (!spec.ok()) {
    state.SkipWithError(spec.status().ToString().c_str());
    return;
  }
  jointlab::server::RunContext ctx;
  ctx.threads = threads;
  for (auto _ : state) {
    auto out = jointlab::server::RunJob(*spec, ctx);
    if (!out.ok()) {
      state.SkipWithError(out.status().ToString().c_str());
      return;
    }
    benchmark::DoNotOptimize(out->metrics.size());
  }
  state.counters["threads"] = threads;
}

void BM_experiment_paper_all_cores(benchmark::State& state) {
  const AllCores cores;
  RunSpec(state, json{{"type", "experiment"}, {"plots", false}}, Cores());
}
BENCHMARK(BM_experiment_paper_all_cores)
    ->Name("experiment_paper_all_cores")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(1);

// A record of the paper's joint on a smooth random reference: n samples at dt, in rad.
json Record(int n, double dt, uint64_t seed) {
  auto plant = Plant::Create(PlantParams{}, PlantOptions{});
  ReferenceSpec rs;
  rs.kind = ReferenceKind::kRandom;
  rs.duration = n * dt;  // n samples at dt (was n ms: a 4 ms record had a quarter of its n)
  rs.amplitude_deg = 0.5;
  rs.bandwidth_hz = 1.5;
  rs.seed = seed;
  const std::vector<double> u = *jointlab::engine::SampleReference(rs, 1e-3);
  const jointlab::engine::PlantRun run = plant->Simulate(u);
  const int every = static_cast<int>(dt / 1e-3 + 0.5);
  json uu = json::array(), yy = json::array();
  for (size_t k = 0; k < u.size() && static_cast<int>(uu.size()) < n; k += every) {
    uu.push_back(u[k]);
    yy.push_back(run.phi_A[k]);
  }
  return {{"kind", "samples"}, {"dt", dt}, {"u", uu}, {"y", yy}};
}

void Identify(benchmark::State& state, int n, double dt, int threads) {
  const json doc = {{"type", "identify"},
                    {"plots", false},
                    {"data", {Record(n, dt, 1)}},
                    {"validation", {Record(n, dt, 2)}}};
  RunSpec(state, doc, threads);
}

void BM_identify_emps_sized(benchmark::State& state) {
  Identify(state, 24841, 1e-3, 1);
}
BENCHMARK(BM_identify_emps_sized)
    ->Name("identify_emps_sized")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(1);

void BM_identify_emps_sized_all_cores(benchmark::State& state) {
  const AllCores cores;
  Identify(state, 24841, 1e-3, Cores());
}
BENCHMARK(BM_identify_emps_sized_all_cores)
    ->Name("identify_emps_sized_all_cores")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(1);

void BM_identify_kuka_sized(benchmark::State& state) {
  Identify(state, 2500, 4e-3, 1);
}
BENCHMARK(BM_identify_kuka_sized)
    ->Name("identify_kuka_sized")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(1);

// An identify job of the paper's RKNN alone (rknn.structure "rknn") on the paper's window with
// a chirp to validate (examples/identify.json): its first stage's initialisations use the
// threads given.
void IdentifyRknnPaper(benchmark::State& state, int threads) {
  const json doc = {
      {"type", "identify"},
      {"plots", false},
      {"reference",
       {{"kind", "sine"}, {"amplitude_deg", 0.52}, {"frequency_hz", 1.0}, {"duration", 2.5}}},
      {"data", {{"kind", "plant"}, {"from", 0.0}, {"to", 1.0}}},
      {"rknn", {{"structure", "rknn"}}},
      {"validation",
       {{"kind", "reference"},
        {"reference",
         {{"kind", "chirp"},
          {"amplitude_deg", 0.5},
          {"f0_hz", 0.5},
          {"f1_hz", 1.5},
          {"duration", 2.0}}}}}};
  RunSpec(state, doc, threads);
}

void BM_identify_rknn_paper(benchmark::State& state) {
  IdentifyRknnPaper(state, 1);
}
BENCHMARK(BM_identify_rknn_paper)
    ->Name("identify_rknn_paper")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(1);

void BM_identify_rknn_paper_all_cores(benchmark::State& state) {
  const AllCores cores;
  IdentifyRknnPaper(state, Cores());
}
BENCHMARK(BM_identify_rknn_paper_all_cores)
    ->Name("identify_rknn_paper_all_cores")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(1);

void BM_study_seeds_12_all_cores(benchmark::State& state) {
  const AllCores cores;
  const json doc = {{"type", "study"},
                    {"name", "paper over 12 seeds"},
                    {"base", {{"type", "experiment"}, {"name", "paper"}, {"plots", false}}},
                    {"seeds", 12},
                    {"objective", {{"metric", "tracking_settled_max_error_deg"}, {"goal", "min"}}}};
  auto study = jointlab::server::PrepareStudy(doc);
  if (!study.ok()) {
    state.SkipWithError(study.status().ToString().c_str());
    return;
  }
  jointlab::server::RunContext ctx;
  ctx.threads = Cores();
  const auto run_child = [&ctx](const json& child) {
    jointlab::study::ChildState r;
    auto spec = jointlab::server::ParseJobSpec(child);
    auto out = spec.ok() ? jointlab::server::RunJob(*spec, ctx)
                         : jointlab::Result<jointlab::server::JobOutput>(spec.status());
    r.status = out.ok() ? "succeeded" : "failed";
    return r;
  };
  for (auto _ : state) {
    const auto configs = jointlab::server::RunStudyInProcess(*study, run_child, {});
    int ok = 0;
    for (const auto& c : configs)
      for (const auto& ch : c.children) ok += ch.status == "succeeded" ? 1 : 0;
    if (ok != 12) {
      state.SkipWithError("a child of the study failed");
      return;
    }
  }
  state.counters["threads"] = Cores();
}
BENCHMARK(BM_study_seeds_12_all_cores)
    ->Name("study_seeds_12_all_cores")
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime()
    ->Iterations(1);

}  // namespace
