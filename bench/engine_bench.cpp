// Engine benchmarks: the plant (and later the RKNN gradient, identification, controller, pipeline).
#include <benchmark/benchmark.h>

#include <cmath>
#include <vector>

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
