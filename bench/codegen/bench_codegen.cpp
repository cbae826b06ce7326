// Build step of `jointlab bench`: writes the C export of a paper-size controller (N4 = 40,
// 16 hidden) and RKNN (4 states, 16/8/8 hidden), seeded weights of a trained model's size, in
// double and float, into OUT_DIR/{double,float}/. The bench times those files compiled as C.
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
  for (deploy::Precision p : {deploy::Precision::kDouble, deploy::Precision::kFloat}) {
    deploy::ExportOptions o;
    o.format = deploy::Format::kC;
    o.precision = p;
    o.control_period_s = 1e-3;
    o.model_id = "bench";
    auto ce = deploy::ExportController(c, o);
    o.control_period_s = 0;
    auto me = deploy::ExportRknn(m, o);
    if (!ce.ok() || !me.ok()) {
      std::fprintf(stderr, "bench_codegen: %s\n",
                   (ce.ok() ? me.status() : ce.status()).ToString().c_str());
      return 1;
    }
    const std::filesystem::path dir = std::filesystem::path(argv[1]) / deploy::PrecisionName(p);
    std::filesystem::create_directories(dir);
    for (const auto* e : {&*ce, &*me})
      for (const deploy::ExportedFile& f : e->files)
        std::ofstream(dir / f.name, std::ios::binary) << f.bytes;
  }
  return 0;
}
