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
// The twin's state is a struct of its reals (10 here); the bench keeps it in a buffer.
void bench_c_double_twin_init(const double* u, const double* y, void* s);
double bench_c_double_twin_step(void* s, double u);
void bench_c_float_twin_init(const float* u, const float* y, void* s);
float bench_c_float_twin_step(void* s, float u);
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

// One step of the linear + neural twin (order 3, the RKNN's size for the correction): the
// linear recursion, the input's rate and an RKNN step, from the state it left.
template <typename T, void (*Init)(const T*, const T*, void*), T (*Step)(void*, T)>
void BM_twin_c(benchmark::State& state) {
  alignas(16) unsigned char s[256];
  std::vector<T> u = Window<T>(5, 0.1), y = Window<T>(5, 0.1);
  Init(u.data(), y.data(), s);
  T acc = 0, in = u[4];
  for (auto _ : state) {
    acc += Step(s, in);
    in = static_cast<T>(in + 1e-5);
    benchmark::ClobberMemory();
  }
  benchmark::DoNotOptimize(acc);
}
BENCHMARK_TEMPLATE(BM_twin_c, double, bench_c_double_twin_init, bench_c_double_twin_step)
    ->Name("linear_rknn_c_step_double")
    ->Unit(benchmark::kNanosecond);
BENCHMARK_TEMPLATE(BM_twin_c, float, bench_c_float_twin_init, bench_c_float_twin_step)
    ->Name("linear_rknn_c_step_float")
    ->Unit(benchmark::kNanosecond);

}  // namespace
