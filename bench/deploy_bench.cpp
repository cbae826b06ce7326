// The exported C (deploy room) per call, beside the 1 ms control period: the paper-size
// controller and RKNN step as bench_codegen wrote them at build time, compiled as C99 -O2.
#include <benchmark/benchmark.h>

#include <random>
#include <vector>

extern "C" {
double bench_c_double_controller_step(const double* window);
float bench_c_float_controller_step(const float* window);
double bench_c_double_model_step(const double* x, double u, double* x_next);
float bench_c_float_model_step(const float* x, float u, float* x_next);
}

namespace {

template <typename T>
std::vector<T> Window(size_t n, double scale) {
  std::mt19937_64 g(2);
  std::uniform_real_distribution<double> u(-scale, scale);
  std::vector<T> w(n);
  for (T& v : w) v = static_cast<T>(u(g));
  return w;
}

// One controller call on a 41-sample window (the window moves a little each call, as the
// reference does, so nothing is hoisted).
template <typename T, T (*Step)(const T*)>
void BM_controller_c(benchmark::State& state) {
  std::vector<T> w = Window<T>(41, 0.01);
  T acc = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(w.data());
    acc += Step(w.data());
    w[0] = static_cast<T>(w[0] + 1e-6);
    benchmark::ClobberMemory();
  }
  benchmark::DoNotOptimize(acc);
}
BENCHMARK_TEMPLATE(BM_controller_c, double, bench_c_double_controller_step)
    ->Name("controller_c_call_double")
    ->Unit(benchmark::kNanosecond);
BENCHMARK_TEMPLATE(BM_controller_c, float, bench_c_float_controller_step)
    ->Name("controller_c_call_float")
    ->Unit(benchmark::kNanosecond);

// One RKNN twin step (four evaluations of f, one of h) from the state it left.
template <typename T, T (*Step)(const T*, T, T*)>
void BM_model_c(benchmark::State& state) {
  std::vector<T> x = Window<T>(4, 0.5);
  T y = 0;
  for (auto _ : state) {
    y += Step(x.data(), static_cast<T>(0.005), x.data());
    benchmark::ClobberMemory();
  }
  benchmark::DoNotOptimize(y);
}
BENCHMARK_TEMPLATE(BM_model_c, double, bench_c_double_model_step)
    ->Name("rknn_c_step_double")
    ->Unit(benchmark::kNanosecond);
BENCHMARK_TEMPLATE(BM_model_c, float, bench_c_float_model_step)
    ->Name("rknn_c_step_float")
    ->Unit(benchmark::kNanosecond);

}  // namespace
