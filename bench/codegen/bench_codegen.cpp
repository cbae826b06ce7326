// Build step of `jointlab bench`: writes the C export of a paper-size controller (N4 = 40,
// 16 hidden) and RKNN (4 states, 16/8/8 hidden), and of a linear + neural twin (order 3 with a
// correction of the RKNN's size, as the identification of measured records keeps; prefix
// "twin"), seeded weights of a trained model's size, in double and float, into
// OUT_DIR/{double,float}/. The bench times those files compiled as C.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>

#include "jointlab/deploy/export.h"

int main(int argc, char** argv) {
  using namespace jointlab;
  if (argc != 2) {
    std::fprintf(stderr, "usage: bench_codegen OUT_DIR\n");
    return 2;
  }
  engine::ControllerModel c;  // the paper's sizes: preview 40, 16 hidden, step 2 ms
  c.theta.resize(c.Shape().ParameterCount());
  std::mt19937_64 g(1);
  std::normal_distribution<double> n(0.0, 0.4);
  for (Eigen::Index i = 0; i < c.theta.size(); ++i) c.theta[i] = n(g);
  engine::RknnModel m;
  m.theta = engine::InitRknnParameters(m.shape, 1);
  engine::LinearNeuralModel t;  // poles 0.95, 0.9, 0.5 at 2 ms, unit DC gain
  t.linear.order = 3;
  t.linear.dt = 2e-3;
  t.linear.f = {-2.35, 1.78, -0.4275};
  t.linear.b = {0.001, 0.00075, 0.00075};
  t.neural.scaling = {1.0, 2e-3, 0.02};
  t.neural.theta = engine::InitRknnParameters(t.neural.shape, 2);
  t.u_scale = 0.3;
  t.e_scale = 2e-4;
  for (deploy::Precision p : {deploy::Precision::kDouble, deploy::Precision::kFloat}) {
    deploy::ExportOptions o;
    o.format = deploy::Format::kC;
    o.precision = p;
    o.control_period_s = 1e-3;
    o.model_id = "bench";
    auto ce = deploy::ExportController(c, o);
    o.control_period_s = 0;
    auto me = deploy::ExportRknn(m, o);
    o.c_prefix = "twin";
    auto te = deploy::ExportLinearRknn(t, o);
    for (const auto* r : {&ce, &me, &te})
      if (!r->ok()) {
        std::fprintf(stderr, "bench_codegen: %s\n", r->status().ToString().c_str());
        return 1;
      }
    const std::filesystem::path dir = std::filesystem::path(argv[1]) / deploy::PrecisionName(p);
    std::filesystem::create_directories(dir);
    for (const auto* e : {&*ce, &*me, &*te})
      for (const deploy::ExportedFile& f : e->files)
        std::ofstream(dir / f.name, std::ios::binary) << f.bytes;
  }
  return 0;
}
