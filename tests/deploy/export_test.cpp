// Exported models against the engine: the ONNX files pass Debian's onnx checker (python3-onnx)
// and ONNX Runtime (onnxruntime-web under Node) gives the engine's outputs; the C files compile
// with gcc -std=c99 -Wall -Wextra -Werror -O2 and give them too; the paper's plant driven period
// by period by the exported C controller runs as with the engine's; the tar archive reads back.
#include "jointlab/deploy/export.h"
#include "jointlab/engine/joint_model.h"
#include "jointlab/engine/reference.h"

#include <dlfcn.h>
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>

#include "emit.h"  // deploy/src: CLiteral
#include "jointlab/engine/linear_neural.h"
#include "jointlab/engine/plant.h"

namespace jointlab::deploy {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

constexpr int kWindows = 10000;

// A controller of the paper's size with weights of a trained one's magnitude.
engine::ControllerModel PaperSizeController(engine::ControllerForm form, uint64_t seed) {
  engine::ControllerModel c;
  c.preview = 40;
  c.hidden = 16;
  c.form = form;
  c.angle_scale = 0.01;
  c.step = 2e-3;
  c.theta.resize(c.Shape().ParameterCount());
  std::mt19937_64 g(seed);
  std::normal_distribution<double> n(0.0, 0.4);
  for (Eigen::Index i = 0; i < c.theta.size(); ++i) c.theta[i] = n(g);
  return c;
}

engine::RknnModel PaperSizeRknn(uint64_t seed) {
  engine::RknnModel m;  // the paper's shape (4 states, 16/8/8 hidden, N1 = N2 = 5)
  m.scaling = {0.01, 2e-3, 0.02};
  m.theta = engine::InitRknnParameters(m.shape, seed);
  return m;
}

class TempDir {
 public:
  TempDir() {
    char t[] = "/tmp/jointlab-deploy-XXXXXX";
    path_ = mkdtemp(t);
  }
  ~TempDir() {
    if (!std::getenv("JOINTLAB_KEEP_TEST_FILES")) fs::remove_all(path_);
  }
  fs::path operator/(const std::string& n) const { return path_ / n; }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

void Write(const fs::path& p, const std::string& bytes) {
  std::ofstream(p, std::ios::binary) << bytes;
}

std::string Read(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// Runs a shell command; returns its exit status and its output (stdout and stderr).
int Shell(const std::string& cmd, std::string* out = nullptr) {
  std::string text;
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return -1;
  char buf[4096];
  size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) text.append(buf, n);
  const int st = pclose(p);
  if (out) *out = text;
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

void WriteFiles(const Export& e, const TempDir& d) {
  for (const ExportedFile& f : e.files) Write(d / f.name, f.bytes);
}

// Debian's onnx checker (full check, shape inference included); returns the model's opset and
// metadata.
json PythonCheck(const fs::path& model) {
  const std::string script =
      "import json, sys, onnx\n"
      "m = onnx.load(sys.argv[1])\n"
      "onnx.checker.check_model(m, full_check=True)\n"
      "print(json.dumps({'opset': m.opset_import[0].version, 'ir': m.ir_version,\n"
      "  'meta': {p.key: p.value for p in m.metadata_props}}))\n";
  const std::string py = model.parent_path() / "check.py";
  Write(py, script);
  std::string out;
  const int rc = Shell(std::string(JOINTLAB_PYTHON_ONNX) + " " + py + " " + model.string(), &out);
  EXPECT_EQ(rc, 0) << "the onnx checker refused " << model << ":\n" << out;
  try {
    return json::parse(out.substr(out.find('{')));
  } catch (const std::exception&) {
    ADD_FAILURE() << out;
    return json::object();
  }
}

// ONNX Runtime on `inputs` (name -> (values, columns)), `rows` rows; returns the outputs.
std::map<std::string, std::vector<double>> OrtRun(
    const fs::path& model, Precision p,
    const std::map<std::string, std::pair<std::vector<double>, int>>& inputs, int rows,
    const std::vector<std::string>& outputs) {
  const fs::path dir = model.parent_path();
  json job = {{"model", model.string()},
              {"type", p == Precision::kDouble ? "float64" : "float32"},
              {"inputs", json::object()},
              {"outputs", json::object()}};
  for (const auto& [name, in] : inputs) {
    std::string raw;
    if (p == Precision::kDouble) {
      raw.assign(reinterpret_cast<const char*>(in.first.data()), in.first.size() * 8);
    } else {
      std::vector<float> f(in.first.begin(), in.first.end());
      raw.assign(reinterpret_cast<const char*>(f.data()), f.size() * 4);
    }
    Write(dir / (name + ".in"), raw);
    job["inputs"][name] = {{"file", (dir / (name + ".in")).string()}, {"dims", {rows, in.second}}};
  }
  for (const std::string& o : outputs) job["outputs"][o] = (dir / (o + ".out")).string();
  Write(dir / "job.json", job.dump());
  std::string out;
  const int rc =
      Shell(std::string(JOINTLAB_NODE) + " " + JOINTLAB_SOURCE_DIR + "/tests/deploy/onnx_run.mjs " +
                JOINTLAB_ORT_MODULE + " " + (dir / "job.json").string(),
            &out);
  EXPECT_EQ(rc, 0) << out;
  std::map<std::string, std::vector<double>> res;
  for (const std::string& o : outputs) {
    const std::string raw = Read(dir / (o + ".out"));
    std::vector<double>& v = res[o];
    if (p == Precision::kDouble) {
      v.resize(raw.size() / 8);
      std::memcpy(v.data(), raw.data(), v.size() * 8);
    } else {
      std::vector<float> f(raw.size() / 4);
      std::memcpy(f.data(), raw.data(), f.size() * 4);
      v.assign(f.begin(), f.end());
    }
  }
  return res;
}

// Compiles the export's .c into a shared object with the flags of the issue and opens it.
void* CompileC(const TempDir& d, const std::string& source) {
  const std::string so = (d / (source + ".so")).string();
  std::string out;
  const int rc =
      Shell(std::string(JOINTLAB_CC) + " -std=c99 -Wall -Wextra -Werror -O2 -fPIC -shared -o " +
                so + " " + (d / source).string() + " -lm",
            &out);
  EXPECT_EQ(rc, 0) << out;
  void* h = dlopen(so.c_str(), RTLD_NOW | RTLD_LOCAL);
  EXPECT_NE(h, nullptr) << dlerror();
  return h;
}

// max |a - b| / max(|b|, floor, RMS of b): relative, except for values far below the signal's
// own size (a command crossing zero); and the plain max difference.
struct Diff {
  double rel = 0.0, abs = 0.0;
};
Diff Compare(const std::vector<double>& got, const std::vector<double>& want, double floor) {
  Diff d;
  EXPECT_EQ(got.size(), want.size());
  double ss = 0.0;
  for (double v : want) ss += v * v;
  if (!want.empty()) floor = std::max(floor, std::sqrt(ss / static_cast<double>(want.size())));
  for (size_t i = 0; i < std::min(got.size(), want.size()); ++i) {
    const double e = std::abs(got[i] - want[i]);
    d.abs = std::max(d.abs, e);
    d.rel = std::max(d.rel, e / std::max(std::abs(want[i]), floor));
  }
  return d;
}

// A reference of iid samples in [-2a, 2a], and the engine's u for each of its first kWindows
// samples; the windows are r[k + j s], held at the end (the engine's rule).
struct ControllerCase {
  engine::ControllerModel c;
  std::vector<double> r, u;
  int stride = 2;
  double dt = 1e-3;
  std::vector<double> Windows() const {
    const int n = c.preview + 1;
    std::vector<double> w(static_cast<size_t>(kWindows) * n);
    for (int k = 0; k < kWindows; ++k)
      for (int j = 0; j < n; ++j)
        w[static_cast<size_t>(k) * n + j] =
            r[std::min(r.size() - 1, static_cast<size_t>(k + j * stride))];
    return w;
  }
};

ControllerCase MakeControllerCase(engine::ControllerForm form) {
  ControllerCase x;
  x.c = PaperSizeController(form, 7);
  std::mt19937_64 g(3);
  std::uniform_real_distribution<double> U(-2 * x.c.angle_scale, 2 * x.c.angle_scale);
  x.r.resize(kWindows + 40);  // the last windows run past the end: the hold is tested too
  for (double& v : x.r) v = U(g);
  x.u = x.c.Apply(x.r, x.dt, 0, kWindows);
  x.u.resize(kWindows);
  return x;
}

ExportOptions Options(Format f, Precision p, double period = 1e-3) {
  ExportOptions o;
  o.format = f;
  o.precision = p;
  o.control_period_s = period;
  o.job_id = "job-1";
  o.model_id = "model-2";
  return o;
}

class ControllerExportTest
    : public ::testing::TestWithParam<std::tuple<engine::ControllerForm, Precision>> {};

TEST_P(ControllerExportTest, OnnxRuntimeGivesTheEnginesOutputsOnTenThousandWindows) {
  const auto [form, precision] = GetParam();
  const ControllerCase x = MakeControllerCase(form);
  auto e = ExportController(x.c, Options(Format::kOnnx, precision));
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  ASSERT_EQ(e->files.size(), 1u);
  EXPECT_EQ(e->files[0].name, "controller.onnx");
  EXPECT_EQ(e->preview_samples, 41);
  EXPECT_EQ(e->preview_stride, 2);
  TempDir d;
  WriteFiles(*e, d);
  const json meta = PythonCheck(d / "controller.onnx");
  EXPECT_EQ(meta.value("opset", 0), 17);
  EXPECT_EQ(meta.value("ir", 0), 8);
  const json m = meta.value("meta", json::object());
  EXPECT_EQ(m.value("jointlab.job_id", ""), "job-1");
  EXPECT_EQ(m.value("jointlab.model_id", ""), "model-2");
  EXPECT_EQ(m.value("jointlab.preview_samples", ""), "41");
  EXPECT_EQ(m.value("jointlab.preview_stride", ""), "2");
  EXPECT_EQ(std::stod(m.value("jointlab.control_period_s", "0")), 1e-3);
  EXPECT_EQ(m.value("jointlab.unit", ""), "rad");
  EXPECT_FALSE(m.value("jointlab.version", "").empty());
  auto out =
      OrtRun(d / "controller.onnx", precision, {{"r_window", {x.Windows(), 41}}}, kWindows, {"u"});
  const Diff diff = Compare(out["u"], x.u, 1e-3 * x.c.angle_scale);
  const double tol = precision == Precision::kDouble ? 1e-12 : 1e-5;
  EXPECT_LT(diff.rel, tol) << "max abs " << diff.abs;
  std::printf(
      "[ measured ] ONNX Runtime controller (%s, %s): max relative %.3g, max abs %.3g rad\n",
      form == engine::ControllerForm::kResidual ? "residual" : "direct", PrecisionName(precision),
      diff.rel, diff.abs);
}

using StepFn = double (*)(const double*);
using StepFnF = float (*)(const float*);
using WindowFn = void (*)(const double*, long, long, double*);
using WindowFnF = void (*)(const float*, long, long, float*);

TEST_P(ControllerExportTest, TheCCompilesWithWerrorAndGivesTheEnginesOutputs) {
  const auto [form, precision] = GetParam();
  const ControllerCase x = MakeControllerCase(form);
  auto e = ExportController(x.c, Options(Format::kC, precision));
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  ASSERT_EQ(e->files.size(), 2u);
  EXPECT_EQ(e->files[0].name, "controller.h");
  EXPECT_EQ(e->files[1].name, "controller.c");
  // No heap, nothing from libm but tanh.
  for (const char* banned : {"malloc", "calloc", "free(", "exp(", "pow(", "sqrt("})
    EXPECT_EQ(e->files[1].bytes.find(banned), std::string::npos) << banned;
  TempDir d;
  WriteFiles(*e, d);
  void* h = CompileC(d, "controller.c");
  ASSERT_NE(h, nullptr);
  std::vector<double> got(kWindows);
  const int n = x.c.preview + 1;
  if (precision == Precision::kDouble) {
    auto step = reinterpret_cast<StepFn>(dlsym(h, "controller_step"));
    auto window = reinterpret_cast<WindowFn>(dlsym(h, "controller_window"));
    ASSERT_TRUE(step && window);
    std::vector<double> w(n);
    for (int k = 0; k < kWindows; ++k) {
      window(x.r.data(), static_cast<long>(x.r.size()), k, w.data());
      got[k] = step(w.data());
    }
  } else {
    auto step = reinterpret_cast<StepFnF>(dlsym(h, "controller_step"));
    auto window = reinterpret_cast<WindowFnF>(dlsym(h, "controller_window"));
    ASSERT_TRUE(step && window);
    std::vector<float> rf(x.r.begin(), x.r.end()), w(n);
    for (int k = 0; k < kWindows; ++k) {
      window(rf.data(), static_cast<long>(rf.size()), k, w.data());
      got[k] = step(w.data());
    }
  }
  dlclose(h);
  const Diff diff = Compare(got, x.u, 1e-3 * x.c.angle_scale);
  EXPECT_LT(diff.rel, precision == Precision::kDouble ? 1e-12 : 1e-5) << "max abs " << diff.abs;
  std::printf("[ measured ] C controller (%s, %s): max relative %.3g, max abs %.3g rad\n",
              form == engine::ControllerForm::kResidual ? "residual" : "direct",
              PrecisionName(precision), diff.rel, diff.abs);
}

INSTANTIATE_TEST_SUITE_P(
    FormsAndPrecisions, ControllerExportTest,
    ::testing::Combine(::testing::Values(engine::ControllerForm::kResidual,
                                         engine::ControllerForm::kDirect),
                       ::testing::Values(Precision::kDouble, Precision::kFloat)),
    [](const ::testing::TestParamInfo<ControllerExportTest::ParamType>& i) {
      const bool residual = std::get<0>(i.param) == engine::ControllerForm::kResidual;
      const bool dbl = std::get<1>(i.param) == Precision::kDouble;
      return std::string(residual ? "Residual" : "Direct") + (dbl ? "Double" : "Float");
    });

// The paper's joint run period by period with the exported C controller in the loop gives the
// run of the engine's controller (applied over the reference, then simulated).
TEST(ControllerExportTest, ThePaperPlantDrivenByTheExportedCRunsAsWithTheEngine) {
  auto plant = engine::Plant::Create(engine::PlantParams{}, engine::PlantOptions{});
  ASSERT_TRUE(plant.ok());
  const engine::ControllerModel c = PaperSizeController(engine::ControllerForm::kResidual, 11);
  const double dt = plant->options().control_period;
  std::vector<double> r(2500);
  for (size_t k = 0; k < r.size(); ++k)
    r[k] = 0.52 * M_PI / 180.0 * std::sin(2 * M_PI * static_cast<double>(k) * dt);
  const engine::PlantRun want = plant->Simulate(c.Apply(r, dt, 0, r.size()));
  for (Precision p : {Precision::kDouble, Precision::kFloat}) {
    auto e = ExportController(c, Options(Format::kC, p, dt));
    ASSERT_TRUE(e.ok()) << e.status().ToString();
    TempDir d;
    WriteFiles(*e, d);
    void* h = CompileC(d, "controller.c");
    ASSERT_NE(h, nullptr);
    engine::PlantState x;
    std::vector<double> phi, u;
    std::vector<float> rf(r.begin(), r.end());
    for (size_t k = 0; k < r.size(); ++k) {  // the 1 kHz loop: sample, command, advance
      phi.push_back(x.phi_A);
      double uk;
      if (p == Precision::kDouble) {
        double w[41];
        reinterpret_cast<WindowFn>(dlsym(h, "controller_window"))(r.data(), 2500, long(k), w);
        uk = reinterpret_cast<StepFn>(dlsym(h, "controller_step"))(w);
      } else {
        float w[41];
        reinterpret_cast<WindowFnF>(dlsym(h, "controller_window"))(rf.data(), 2500, long(k), w);
        uk = reinterpret_cast<StepFnF>(dlsym(h, "controller_step"))(w);
      }
      u.push_back(uk);
      x = plant->AdvancePeriod(x, uk, nullptr, static_cast<double>(k) * dt);
    }
    dlclose(h);
    const double peak = 0.52 * M_PI / 180.0;
    const Diff du = Compare(u, want.u, peak), dy = Compare(phi, want.phi_A, peak);
    const double tol = p == Precision::kDouble ? 1e-12 : 1e-5;
    EXPECT_LT(du.rel, tol);
    EXPECT_LT(dy.rel, tol);
    std::printf(
        "[ measured ] closed loop with the C controller (%s): max |du| %.3g rad, max "
        "|dphi_A| %.3g rad over %zu periods\n",
        PrecisionName(p), du.abs, dy.abs, r.size());
  }
}

// The engine's step of an RKNN: (x_k, u_k) -> (x_k+1, y_k) for a batch of states and inputs.
void EngineSteps(const engine::RknnModel& m, const std::vector<double>& X,
                 const std::vector<double>& u, std::vector<double>& next, std::vector<double>& y) {
  const int nx = m.shape.states, B = static_cast<int>(u.size());
  Eigen::MatrixXd X0 = Eigen::Map<const Eigen::MatrixXd>(X.data(), nx, B);
  std::vector<double> us(u.size());
  for (size_t b = 0; b < u.size(); ++b) us[b] = u[b] / m.scaling.angle;
  y.assign(u.size(), 0.0);
  engine::RknnRollout roll(m.shape);
  roll.ForwardBatch(m.theta.data(), m.scaling.ScaledStep(), X0, us.data(), 1, B, y.data());
  for (double& v : y) v *= m.scaling.angle;
  const Eigen::MatrixXd& Xn = roll.FinalStates();
  next.assign(Xn.data(), Xn.data() + Xn.size());
}

struct RknnCase {
  engine::RknnModel m = PaperSizeRknn(5);
  std::vector<double> X, u, Z, next, y, x0;
  RknnCase() {
    const int nx = m.shape.states, nz = m.shape.n1 + m.shape.n2;
    std::mt19937_64 g(9);
    std::uniform_real_distribution<double> S(-2, 2), A(-2 * m.scaling.angle, 2 * m.scaling.angle);
    X.resize(static_cast<size_t>(kWindows) * nx);
    for (double& v : X) v = S(g);
    u.resize(kWindows);
    for (double& v : u) v = A(g);
    Z.resize(static_cast<size_t>(kWindows) * nz);
    for (double& v : Z) v = A(g);
    EngineSteps(m, X, u, next, y);
    Eigen::VectorXd z(nz), x, gi;
    for (int k = 0; k < kWindows; ++k) {
      for (int j = 0; j < nz; ++j) z[j] = Z[static_cast<size_t>(k) * nz + j] / m.scaling.angle;
      engine::InitialForward(m.shape, m.theta.data(), z, x, gi);
      x0.insert(x0.end(), x.data(), x.data() + nx);
    }
  }
};

class RknnExportTest : public ::testing::TestWithParam<Precision> {};

TEST_P(RknnExportTest, OnnxRuntimeGivesTheEnginesStepAndInitialState) {
  const Precision p = GetParam();
  const RknnCase x;
  auto e = ExportRknn(x.m, Options(Format::kOnnx, p, 0.0));
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  ASSERT_EQ(e->files.size(), 2u);
  EXPECT_EQ(e->files[0].name, "model.onnx");
  EXPECT_EQ(e->files[1].name, "model_init.onnx");
  TempDir d;
  WriteFiles(*e, d);
  for (const char* f : {"model.onnx", "model_init.onnx"}) {
    const json meta = PythonCheck(d / f);
    EXPECT_EQ(meta.value("opset", 0), 17);
    EXPECT_EQ(meta["meta"].value("jointlab.model_id", ""), "model-2");
  }
  const double tol = p == Precision::kDouble ? 1e-12 : 1e-5;
  auto step = OrtRun(d / "model.onnx", p, {{"state", {x.X, 4}}, {"u", {x.u, 1}}}, kWindows,
                     {"next_state", "y"});
  const Diff dn = Compare(step["next_state"], x.next, 1e-3),
             dy = Compare(step["y"], x.y, 1e-3 * x.m.scaling.angle);
  EXPECT_LT(dn.rel, tol);
  EXPECT_LT(dy.rel, tol);
  auto init = OrtRun(d / "model_init.onnx", p, {{"z", {x.Z, 10}}}, kWindows, {"state"});
  const Diff d0 = Compare(init["state"], x.x0, 1e-3);
  EXPECT_LT(d0.rel, tol);
  std::printf(
      "[ measured ] ONNX Runtime RKNN (%s): next state %.3g, y %.3g, initial state %.3g "
      "(max relative)\n",
      PrecisionName(p), dn.rel, dy.rel, d0.rel);
}

using InitFn = void (*)(const double*, double*);
using ModelStepFn = double (*)(const double*, double, double*);
using InitFnF = void (*)(const float*, float*);
using ModelStepFnF = float (*)(const float*, float, float*);

TEST_P(RknnExportTest, TheCGivesTheEnginesStepAndRunsAsATwin) {
  const Precision p = GetParam();
  const RknnCase x;
  auto e = ExportRknn(x.m, Options(Format::kC, p, 0.0));
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  TempDir d;
  WriteFiles(*e, d);
  void* h = CompileC(d, "model.c");
  ASSERT_NE(h, nullptr);
  const int nx = 4, nz = 10;
  std::vector<double> next(x.X.size()), y(kWindows), x0(x.x0.size());
  // The twin: from measured history, sample by sample over a record, against Simulate.
  std::vector<double> ru(3000), ry(3000);
  for (size_t k = 0; k < ru.size(); ++k) {
    const double t = static_cast<double>(k) * 2e-3;
    ru[k] = 0.009 * std::sin(2 * M_PI * t) + 0.002 * std::sin(2 * M_PI * 7.3 * t);
    ry[k] = 0.9 * ru[k];
  }
  const size_t start = 5;
  const std::vector<double> want = x.m.Simulate(ru, ry, start, ru.size() - start);
  std::vector<double> twin;
  if (p == Precision::kDouble) {
    auto init = reinterpret_cast<InitFn>(dlsym(h, "model_init"));
    auto step = reinterpret_cast<ModelStepFn>(dlsym(h, "model_step"));
    ASSERT_TRUE(init && step);
    for (int k = 0; k < kWindows; ++k) {
      y[k] = step(&x.X[size_t(k) * nx], x.u[k], &next[size_t(k) * nx]);
      init(&x.Z[size_t(k) * nz], &x0[size_t(k) * nx]);
    }
    double z[10], s[4];
    for (int j = 0; j < 5; ++j) z[j] = ru[start - 5 + j], z[5 + j] = ry[start - 5 + j];
    init(z, s);
    for (size_t k = start; k < ru.size(); ++k) twin.push_back(step(s, ru[k], s));
  } else {
    auto init = reinterpret_cast<InitFnF>(dlsym(h, "model_init"));
    auto step = reinterpret_cast<ModelStepFnF>(dlsym(h, "model_step"));
    ASSERT_TRUE(init && step);
    float xf[4], nf[4], zf[10], s[4];
    for (int k = 0; k < kWindows; ++k) {
      for (int r = 0; r < nx; ++r) xf[r] = float(x.X[size_t(k) * nx + r]);
      y[k] = step(xf, float(x.u[k]), nf);
      for (int r = 0; r < nx; ++r) next[size_t(k) * nx + r] = nf[r];
      for (int j = 0; j < nz; ++j) zf[j] = float(x.Z[size_t(k) * nz + j]);
      init(zf, xf);
      for (int r = 0; r < nx; ++r) x0[size_t(k) * nx + r] = xf[r];
    }
    for (int j = 0; j < 5; ++j)
      zf[j] = float(ru[start - 5 + j]), zf[5 + j] = float(ry[start - 5 + j]);
    init(zf, s);
    for (size_t k = start; k < ru.size(); ++k) twin.push_back(step(s, float(ru[k]), s));
  }
  dlclose(h);
  const double tol = p == Precision::kDouble ? 1e-12 : 1e-5;
  const Diff dn = Compare(next, x.next, 1e-3), dy = Compare(y, x.y, 1e-3 * x.m.scaling.angle),
             d0 = Compare(x0, x.x0, 1e-3);
  EXPECT_LT(dn.rel, tol);
  EXPECT_LT(dy.rel, tol);
  EXPECT_LT(d0.rel, tol);
  // Over 2995 steps the float state drifts from the double one; the twin is compared on the
  // signal's peak (0.011 rad).
  const Diff dt = Compare(twin, want, 0.011);
  EXPECT_LT(dt.rel, p == Precision::kDouble ? 1e-11 : 1e-4);
  std::printf(
      "[ measured ] C RKNN (%s): step %.3g, y %.3g, init %.3g; twin over %zu steps %.3g "
      "of the peak\n",
      PrecisionName(p), dn.rel, dy.rel, d0.rel, twin.size(), dt.rel);
}

INSTANTIATE_TEST_SUITE_P(Precisions, RknnExportTest,
                         ::testing::Values(Precision::kDouble, Precision::kFloat),
                         [](const ::testing::TestParamInfo<Precision>& i) {
                           return std::string(i.param == Precision::kDouble ? "Double" : "Float");
                         });

// A linear + neural model of a measured record (the identification's default on real data):
// the linear part stable with poles `poles`, the neural correction an RKNN of `shape` (off when
// `active` is false), on a ball-screw-like record in metres at 1 kHz.
struct LinearRknnCase {
  const char* name;
  std::vector<double> poles;
  engine::RknnShape shape;
  bool active;
};

engine::LinearNeuralModel MakeLinearRknn(const LinearRknnCase& c, uint64_t seed) {
  engine::LinearNeuralModel m;
  const int n = static_cast<int>(c.poles.size());
  m.linear.order = n;
  m.linear.dt = 1e-3;
  std::vector<double> poly = {1.0};  // prod (z - p): 1, f_1, ..., f_n
  for (double pole : c.poles) {
    std::vector<double> next(poly.size() + 1, 0.0);
    for (size_t i = 0; i < poly.size(); ++i) {
      next[i] += poly[i];
      next[i + 1] -= pole * poly[i];
    }
    poly = next;
  }
  m.linear.f.assign(poly.begin() + 1, poly.end());
  double f1 = 1.0;
  for (double v : m.linear.f) f1 += v;
  std::mt19937_64 g(seed);
  std::uniform_real_distribution<double> share(0.2, 1.0);
  std::vector<double> w(static_cast<size_t>(n));
  double sum = 0.0;
  for (double& v : w) sum += (v = share(g));
  for (double& v : w) m.linear.b.push_back(v / sum * f1);  // unit DC gain
  m.neural.shape = c.shape;
  m.neural.scaling = {1.0, 1e-3, 0.02};
  m.neural.theta = engine::InitRknnParameters(c.shape, seed + 1);
  m.u_scale = 0.3;   // m/s
  m.e_scale = 2e-4;  // m
  m.neural_active = c.active;
  return m;
}

std::string Fmt(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3g", v);
  return b;
}

class LinearRknnExportTest
    : public ::testing::TestWithParam<std::tuple<LinearRknnCase, Precision>> {};

using TwinInitFn = void (*)(const double*, const double*, void*);
using TwinStepFn = double (*)(void*, double);
using TwinInitFnF = void (*)(const float*, const float*, void*);
using TwinStepFnF = float (*)(void*, float);

TEST_P(LinearRknnExportTest, TheCTwinRunsTheRecordAsTheEngineSimulatesIt) {
  const auto& [c, p] = GetParam();
  const engine::LinearNeuralModel m = MakeLinearRknn(c, 7);
  ExportOptions o = Options(Format::kC, p, 0.0);
  o.unit = "m";
  auto e = ExportLinearRknn(m, o);
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  EXPECT_EQ(e->period_s, 1e-3);
  TempDir d;
  WriteFiles(*e, d);
  ASSERT_EQ(e->files.size(), 2u);
  EXPECT_NE(e->files[0].bytes.find("#define MODEL_LEAD " + std::to_string(m.Lead())),
            std::string::npos);
  void* h = CompileC(d, "model.c");
  ASSERT_NE(h, nullptr);
  // Three seconds of a positioning move with a small dither, and a "measured" output.
  std::vector<double> u(3000), y(3000);
  for (size_t k = 0; k < u.size(); ++k) {
    const double t = static_cast<double>(k) * 1e-3;
    u[k] = 0.1 * std::sin(2 * M_PI * 0.5 * t) + 0.004 * std::sin(2 * M_PI * 13.0 * t);
    y[k] = 0.98 * u[k] + 1e-4 * std::cos(2 * M_PI * 3.0 * t);
  }
  const std::vector<double> all = m.Simulate(u, y);
  const size_t lead = static_cast<size_t>(m.Lead());
  const std::vector<double> want(all.begin() + static_cast<std::ptrdiff_t>(lead), all.end());
  alignas(16) unsigned char state[4096];
  std::vector<double> twin;
  if (p == Precision::kDouble) {
    auto init = reinterpret_cast<TwinInitFn>(dlsym(h, "model_init"));
    auto step = reinterpret_cast<TwinStepFn>(dlsym(h, "model_step"));
    ASSERT_TRUE(init && step);
    init(u.data(), y.data(), state);
    for (size_t k = lead; k < u.size(); ++k) twin.push_back(step(state, u[k]));
  } else {
    auto init = reinterpret_cast<TwinInitFnF>(dlsym(h, "model_init"));
    auto step = reinterpret_cast<TwinStepFnF>(dlsym(h, "model_step"));
    ASSERT_TRUE(init && step);
    std::vector<float> uf(u.begin(), u.end()), yf(y.begin(), y.end());
    init(uf.data(), yf.data(), state);
    for (size_t k = lead; k < u.size(); ++k) twin.push_back(step(state, uf[k]));
  }
  dlclose(h);
  // The correction must matter, or the comparison would not test it.
  if (c.active) {
    const std::vector<double> lin = m.SimulateLinear(u, y);
    double most = 0.0;
    for (size_t k = lead; k < u.size(); ++k) most = std::max(most, std::abs(all[k] - lin[k]));
    EXPECT_GT(most, 1e-6);
  }
  // Relative to the signal's peak (0.104 m). Over 2 990 steps a float state drifts, the more so
  // the higher the linear order (its coefficients rounded to float move the poles near 1): the
  // RKNN twin's bound.
  const Diff dt = Compare(twin, want, 0.104);
  EXPECT_LT(dt.rel, p == Precision::kDouble ? 1e-12 : 1e-4);
  std::printf("[ measured ] C linear + neural twin (%s, %s): %zu steps, %.3g of the peak\n", c.name,
              PrecisionName(p), twin.size(), dt.rel);
}

// The ONNX twin against the C twin in double (which runs a record as the engine simulates it,
// above): the step on 10 000 random (state, u) and the initial state on 10 000 random leads.
TEST_P(LinearRknnExportTest, OnnxRuntimeGivesTheCTwinsStepAndInitialState) {
  const auto& [c, p] = GetParam();
  const engine::LinearNeuralModel m = MakeLinearRknn(c, 11);
  ExportOptions o = Options(Format::kOnnx, p, 0.0);
  o.unit = "m";
  auto e = ExportLinearRknn(m, o);
  if (m.neural_active && m.Lead() < 2) {  // the first correction needs the input after the lead
    ASSERT_FALSE(e.ok());
    EXPECT_EQ(e.status().field(), "format");
    return;
  }
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  ASSERT_EQ(e->files.size(), 2u);
  TempDir d;
  WriteFiles(*e, d);
  for (const char* f : {"model.onnx", "model_init.onnx"}) {
    const json meta = PythonCheck(d / f);
    EXPECT_EQ(meta.value("opset", 0), 17);
    EXPECT_EQ(meta["meta"].value("jointlab.lead", ""), std::to_string(m.Lead()));
    EXPECT_EQ(meta["meta"].value("jointlab.unit", ""), "m");
  }
  auto ce = ExportLinearRknn(m, Options(Format::kC, Precision::kDouble, 0.0));
  ASSERT_TRUE(ce.ok());
  WriteFiles(*ce, d);
  void* h = CompileC(d, "model.c");
  ASSERT_NE(h, nullptr);
  auto init = reinterpret_cast<TwinInitFn>(dlsym(h, "model_init"));
  auto step = reinterpret_cast<TwinStepFn>(dlsym(h, "model_step"));
  ASSERT_TRUE(init && step);
  const int n = m.linear.order, L = m.Lead();
  const int S = 2 * n + (m.neural_active ? m.neural.shape.states : 0);  // the struct's doubles
  std::mt19937_64 g(13);
  std::uniform_real_distribution<double> pos(-0.1, 0.1), st(-2, 2), small(-1e-3, 1e-3);
  std::vector<double> X, U, next, Y, LU, LY, X0;
  for (int k = 0; k < kWindows; ++k) {
    std::vector<double> x(static_cast<size_t>(S));
    for (int i = 0; i < S; ++i) x[static_cast<size_t>(i)] = i < 2 * n ? pos(g) : st(g);
    const double u = x[0] + small(g);  // a step's move from the last input
    X.insert(X.end(), x.begin(), x.end());
    U.push_back(u);
    Y.push_back(step(x.data(), u));
    next.insert(next.end(), x.begin(), x.end());
    std::vector<double> lu(static_cast<size_t>(L)), ly(static_cast<size_t>(L));
    double walk = pos(g);
    for (int j = 0; j < L; ++j) {
      lu[static_cast<size_t>(j)] = (walk += small(g));
      ly[static_cast<size_t>(j)] = walk + small(g);
    }
    LU.insert(LU.end(), lu.begin(), lu.end());
    LY.insert(LY.end(), ly.begin(), ly.end());
    std::vector<double> x0(static_cast<size_t>(S));
    init(lu.data(), ly.data(), x0.data());
    X0.insert(X0.end(), x0.begin(), x0.end());
  }
  dlclose(h);
  auto ort = OrtRun(d / "model.onnx", p, {{"state", {X, S}}, {"u", {U, 1}}}, kWindows,
                    {"next_state", "y"});
  auto ort0 =
      OrtRun(d / "model_init.onnx", p, {{"u", {LU, L}}, {"y", {LY, L}}}, kWindows, {"state"});
  const double tol = p == Precision::kDouble ? 1e-12 : 1e-5;
  const Diff dn = Compare(ort["next_state"], next, 1e-3), dy = Compare(ort["y"], Y, 1e-3),
             d0 = Compare(ort0["state"], X0, 1e-3);
  EXPECT_LT(dn.rel, tol);
  EXPECT_LT(dy.rel, tol);
  // The correction's start reads the residual y - y_lin over e_scale (2e-4 m of a 0.1 m
  // signal): in float that costs digits whatever computes it, so the float graph is held to the
  // float C's own error on the same leads.
  double c_float = 0.0;
  if (p == Precision::kFloat) {
    TempDir fd;
    auto fe = ExportLinearRknn(m, Options(Format::kC, Precision::kFloat, 0.0));
    ASSERT_TRUE(fe.ok());
    WriteFiles(*fe, fd);
    void* fh = CompileC(fd, "model.c");
    ASSERT_NE(fh, nullptr);
    auto finit = reinterpret_cast<TwinInitFnF>(dlsym(fh, "model_init"));
    ASSERT_TRUE(finit);
    std::vector<float> lu(static_cast<size_t>(L)), ly(static_cast<size_t>(L)),
        x0(static_cast<size_t>(S));
    std::vector<double> got;
    for (int k = 0; k < kWindows; ++k) {
      for (int j = 0; j < L; ++j) {
        lu[static_cast<size_t>(j)] = static_cast<float>(LU[static_cast<size_t>(k * L + j)]);
        ly[static_cast<size_t>(j)] = static_cast<float>(LY[static_cast<size_t>(k * L + j)]);
      }
      finit(lu.data(), ly.data(), x0.data());
      got.insert(got.end(), x0.begin(), x0.end());
    }
    dlclose(fh);
    c_float = Compare(got, X0, 1e-3).rel;
  }
  EXPECT_LT(d0.rel, p == Precision::kDouble ? tol : std::max(tol, 2 * c_float));
  std::printf(
      "[ measured ] ONNX Runtime linear + neural twin (%s, %s): next state %.3g, y %.3g, state "
      "after the lead %.3g (max relative to the C twin in double%s)\n",
      c.name, PrecisionName(p), dn.rel, dy.rel, d0.rel,
      p == Precision::kFloat ? (", the float C's " + Fmt(c_float)).c_str() : "");
}

INSTANTIATE_TEST_SUITE_P(
    ShapesAndPrecisions, LinearRknnExportTest,
    ::testing::Combine(
        ::testing::Values(
            LinearRknnCase{"Order2", {0.95, 0.6}, {4, 16, 8, 8, 5, 5}, true},
            LinearRknnCase{"Order1Lead1", {0.9}, {3, 6, 4, 4, 1, 1}, true},
            LinearRknnCase{"Order4Lead4", {0.97, 0.9, 0.5, -0.3}, {2, 5, 3, 3, 4, 2}, true},
            LinearRknnCase{"Order3LinearAlone", {0.9, 0.8, 0.2}, {4, 16, 8, 8, 5, 5}, false}),
        ::testing::Values(Precision::kDouble, Precision::kFloat)),
    [](const ::testing::TestParamInfo<std::tuple<LinearRknnCase, Precision>>& i) {
      return std::string(std::get<0>(i.param).name) +
             (std::get<1>(i.param) == Precision::kDouble ? "Double" : "Float");
    });

TEST(LinearRknnExportTest, AnotherPeriodAndBadScalesAreRefusedNamingTheField) {
  const engine::LinearNeuralModel m =
      MakeLinearRknn(LinearRknnCase{"x", {0.9}, {4, 16, 8, 8, 5, 5}, true}, 3);
  auto period = ExportLinearRknn(m, Options(Format::kC, Precision::kDouble, 5e-4));
  ASSERT_FALSE(period.ok());
  EXPECT_EQ(period.status().field(), "control_period_s");
  engine::LinearNeuralModel bad = m;
  bad.e_scale = 0.0;
  auto scale = ExportLinearRknn(bad, Options(Format::kOnnx, Precision::kDouble, 0.0));
  ASSERT_FALSE(scale.ok());
  EXPECT_EQ(scale.status().field(), "model.e_scale");
  bad = m;
  bad.linear.b.pop_back();
  auto lin = ExportLinearRknn(bad, Options(Format::kC, Precision::kDouble, 0.0));
  ASSERT_FALSE(lin.ok());
  EXPECT_EQ(lin.status().field().rfind("model.linear", 0), 0u) << lin.status().ToString();
}

// Two controllers and a twin under prefixes of their own build into one program (every header
// included in one file, -Werror): no symbol or macro clashes, and each gives its own engine's u.
TEST(ControllerExportTest, SeveralExportsWithTheirOwnPrefixesLinkIntoOneProgram) {
  const ControllerCase a = MakeControllerCase(engine::ControllerForm::kResidual);
  ControllerCase b = a;
  b.c = PaperSizeController(engine::ControllerForm::kDirect, 8);
  b.u = b.c.Apply(b.r, b.dt, 0, kWindows);
  b.u.resize(kWindows);
  TempDir d;
  std::string sources;
  for (const auto& [prefix, x] :
       {std::pair<std::string, const ControllerCase*>{"axis1", &a}, {"axis2", &b}}) {
    ExportOptions o = Options(Format::kC, Precision::kDouble);
    o.c_prefix = prefix;
    auto e = ExportController(x->c, o);
    ASSERT_TRUE(e.ok()) << e.status().ToString();
    ASSERT_EQ(e->files[0].name, prefix + ".h");
    ASSERT_EQ(e->files[1].name, prefix + ".c");
    EXPECT_EQ(e->files[1].bytes.find("controller_"), std::string::npos);
    EXPECT_EQ(e->files[0].bytes.find("CONTROLLER_"), std::string::npos);
    WriteFiles(*e, d);
    sources += " " + (d / (prefix + ".c")).string();
  }
  ExportOptions o = Options(Format::kC, Precision::kDouble, 0.0);
  o.c_prefix = "twin1";
  auto twin = ExportRknn(PaperSizeRknn(5), o);
  ASSERT_TRUE(twin.ok());
  EXPECT_EQ(twin->files[1].name, "twin1.c");
  WriteFiles(*twin, d);
  Write(d / "all.c",
        "#include \"axis1.h\"\n#include \"axis2.h\"\n#include \"twin1.h\"\n"
        "double both(const double* w) { return axis1_step(w) + axis2_step(w); }\n"
        "int windows(void) { return AXIS1_WINDOW + AXIS2_WINDOW + TWIN1_STATES; }\n");
  const std::string so = (d / "all.so").string();
  std::string out;
  ASSERT_EQ(Shell(std::string(JOINTLAB_CC) +
                      " -std=c99 -Wall -Wextra -Werror -O2 -fPIC -shared -o " + so + sources + " " +
                      (d / "twin1.c").string() + " " + (d / "all.c").string() + " -lm",
                  &out),
            0)
      << out;
  void* h = dlopen(so.c_str(), RTLD_NOW | RTLD_LOCAL);
  ASSERT_NE(h, nullptr) << dlerror();
  auto s1 = reinterpret_cast<StepFn>(dlsym(h, "axis1_step"));
  auto s2 = reinterpret_cast<StepFn>(dlsym(h, "axis2_step"));
  auto n = reinterpret_cast<int (*)()>(dlsym(h, "windows"));
  ASSERT_TRUE(s1 && s2 && n && dlsym(h, "twin1_step") && dlsym(h, "twin1_init"));
  EXPECT_EQ(n(), 41 + 41 + 4);
  const std::vector<double> w = a.Windows();
  std::vector<double> u1(kWindows), u2(kWindows);
  for (int k = 0; k < kWindows; ++k) {
    u1[k] = s1(&w[static_cast<size_t>(k) * 41]);
    u2[k] = s2(&w[static_cast<size_t>(k) * 41]);
  }
  dlclose(h);
  EXPECT_LT(Compare(u1, a.u, 1e-5).rel, 1e-12);
  EXPECT_LT(Compare(u2, b.u, 1e-5).rel, 1e-12);
}

// The grey-box joint model as a C twin: a model fitted to the paper's joint, both drive sizes,
// runs a record as the engine simulates it (1e-12 of the peak in double).
// (drive states, precision, structure: 1 gravity, 2 lost motion, 3 both)
class JointExportTest : public ::testing::TestWithParam<std::tuple<int, Precision, int>> {};

std::string StructureName(bool gravity, bool lost_motion) {
  return std::string(gravity ? ", gravity" : "") + (lost_motion ? ", lost motion" : "");
}

TEST_P(JointExportTest, TheCTwinRunsTheRecordAsTheEngineSimulatesIt) {
  const auto& [nd, p, structure] = GetParam();
  const bool gravity = (structure & 1) != 0, lost_motion = (structure & 2) != 0;
  auto plant = engine::Plant::Create(engine::PlantParams{}, engine::PlantOptions{});
  ASSERT_TRUE(plant.ok());
  engine::ReferenceSpec rs;
  rs.duration = 1.0;
  const std::vector<double> r = *engine::SampleReference(rs, 1e-3);
  const engine::PlantRun run = plant->Simulate(r);
  engine::JointFitOptions fo;
  fo.drive_states = nd;
  fo.iterations = 200;
  fo.restarts = 2;
  fo.substeps = 2;
  fo.gravity = gravity;
  fo.lost_motion = lost_motion ? engine::JointLostMotion::kOn : engine::JointLostMotion::kOff;
  auto fit = engine::FitJointModel({{"window", 1e-3, run.u, run.phi_A}}, {}, 2e-3, 0.02, 0.0, fo);
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  const engine::JointModel& m = fit->model;
  ASSERT_EQ(m.lost_motion, lost_motion);
  auto e = ExportJoint(m, Options(Format::kC, p, 0.0));
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  EXPECT_EQ(e->period_s, 2e-3);
  TempDir d;
  WriteFiles(*e, d);
  void* h = CompileC(d, "model.c");
  ASSERT_NE(h, nullptr);
  const std::vector<double> u = engine::ResampleLinear(run.u, 1e-3, 2e-3);
  const std::vector<double> y = engine::ResampleLinear(run.phi_A, 1e-3, 2e-3);
  const std::vector<double> all = m.Simulate(u, y);
  const std::vector<double> want(all.begin() + 2, all.end());
  alignas(16) unsigned char state[256];
  std::vector<double> twin;
  if (p == Precision::kDouble) {
    auto init = reinterpret_cast<TwinInitFn>(dlsym(h, "model_init"));
    auto step = reinterpret_cast<TwinStepFn>(dlsym(h, "model_step"));
    ASSERT_TRUE(init && step);
    init(u.data(), y.data(), state);
    for (size_t k = 2; k < u.size(); ++k) twin.push_back(step(state, u[k]));
  } else {
    auto init = reinterpret_cast<TwinInitFnF>(dlsym(h, "model_init"));
    auto step = reinterpret_cast<TwinStepFnF>(dlsym(h, "model_step"));
    ASSERT_TRUE(init && step);
    std::vector<float> uf(u.begin(), u.end()), yf(y.begin(), y.end());
    init(uf.data(), yf.data(), state);
    for (size_t k = 2; k < u.size(); ++k) twin.push_back(step(state, uf[k]));
  }
  dlclose(h);
  double peak = 0.0;
  for (double v : y) peak = std::max(peak, std::abs(v));
  const Diff dt = Compare(twin, want, peak);
  EXPECT_LT(dt.rel, p == Precision::kDouble ? 1e-12 : 1e-4);
  std::printf("[ measured ] C grey-box twin (%d drive states%s, %s): %zu steps, %.3g of the peak\n",
              nd, StructureName(gravity, lost_motion).c_str(), PrecisionName(p), twin.size(),
              dt.rel);
  EXPECT_EQ(ExportJoint(m, Options(Format::kC, p, 1e-3)).status().field(), "control_period_s");
}

// The ONNX twin against the C twin in double (which runs a record as the engine simulates it,
// above): the step on 10 000 random (state, u) and the state after the lead on 10 000 leads.
TEST_P(JointExportTest, OnnxRuntimeGivesTheCTwinsStepAndInitialState) {
  const auto& [nd, p, structure] = GetParam();
  const bool gravity = (structure & 1) != 0, lost_motion = (structure & 2) != 0;
  engine::JointModel m;
  m.drive_states = nd;
  m.angle_scale = 0.009;
  m.gravity = gravity;
  m.lost_motion = lost_motion;
  m.radians_per_unit = 100.0;  // states of -1..1 turn the gravity angle by -0.9..0.9 rad
  m.theta = Eigen::VectorXd::Zero(engine::JointModel::ParameterCount(nd, gravity, lost_motion));
  std::mt19937_64 gen(21);
  std::uniform_real_distribution<double> raw(-0.5, 0.5);
  for (Eigen::Index i = 0; i < m.theta.size(); ++i) m.theta[i] = raw(gen);
  m.theta[0] = -1.4;               // a_vv
  m.theta[nd == 3 ? 2 : 1] = 1.0;  // a_ve
  auto e = ExportJoint(m, Options(Format::kOnnx, p, 0.0));
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  ASSERT_EQ(e->files.size(), 2u);
  TempDir d;
  WriteFiles(*e, d);
  for (const char* f : {"model.onnx", "model_init.onnx"}) {
    const json meta = PythonCheck(d / f);
    EXPECT_EQ(meta.value("opset", 0), 17);
    EXPECT_EQ(meta["meta"].value("jointlab.lead", ""), "2");
  }
  auto ce = ExportJoint(m, Options(Format::kC, Precision::kDouble, 0.0));
  ASSERT_TRUE(ce.ok());
  WriteFiles(*ce, d);
  void* h = CompileC(d, "model.c");
  ASSERT_NE(h, nullptr);
  auto init = reinterpret_cast<TwinInitFn>(dlsym(h, "model_init"));
  auto step = reinterpret_cast<TwinStepFn>(dlsym(h, "model_step"));
  ASSERT_TRUE(init && step);
  const int S = m.StateCount();
  std::uniform_real_distribution<double> pos(-1.0, 1.0), rate(-0.2, 0.2), small(-1e-4, 1e-4);
  std::vector<double> X, U, next, Y, LU, LY, X0;
  for (int k = 0; k < kWindows; ++k) {
    std::vector<double> x(static_cast<size_t>(S));
    for (int i = 0; i < S; ++i)
      x[static_cast<size_t>(i)] = i == 1 || i == S - 1 ? rate(gen) : pos(gen);
    const double u = x[static_cast<size_t>(nd)] * m.angle_scale + small(gen);
    X.insert(X.end(), x.begin(), x.end());
    U.push_back(u);
    Y.push_back(step(x.data(), u));
    next.insert(next.end(), x.begin(), x.end());
    const double y0 = 0.01 * pos(gen);
    const std::vector<double> lu = {y0 + small(gen), y0 + small(gen)}, ly = {y0, y0 + small(gen)};
    LU.insert(LU.end(), lu.begin(), lu.end());
    LY.insert(LY.end(), ly.begin(), ly.end());
    std::vector<double> x0(static_cast<size_t>(S));
    init(lu.data(), ly.data(), x0.data());
    X0.insert(X0.end(), x0.begin(), x0.end());
  }
  dlclose(h);
  auto ort = OrtRun(d / "model.onnx", p, {{"state", {X, S}}, {"u", {U, 1}}}, kWindows,
                    {"next_state", "y"});
  auto ort0 =
      OrtRun(d / "model_init.onnx", p, {{"u", {LU, 2}}, {"y", {LY, 2}}}, kWindows, {"state"});
  const double tol = p == Precision::kDouble ? 1e-12 : 1e-4;
  const Diff dn = Compare(ort["next_state"], next, 1e-3), dy = Compare(ort["y"], Y, 1e-3),
             d0 = Compare(ort0["state"], X0, 1e-3);
  EXPECT_LT(dn.rel, tol);
  EXPECT_LT(dy.rel, tol);
  EXPECT_LT(d0.rel, tol);
  std::printf(
      "[ measured ] ONNX Runtime grey-box twin (%d drive states%s, %s): next state %.3g, y "
      "%.3g, state after the lead %.3g (max relative to the C twin in double)\n",
      nd, StructureName(gravity, lost_motion).c_str(), PrecisionName(p), dn.rel, dy.rel, d0.rel);
}

INSTANTIATE_TEST_SUITE_P(Sizes, JointExportTest,
                         ::testing::Combine(::testing::Values(2, 3),
                                            ::testing::Values(Precision::kDouble,
                                                              Precision::kFloat),
                                            ::testing::Values(0, 1, 2, 3)),
                         [](const ::testing::TestParamInfo<std::tuple<int, Precision, int>>& i) {
                           const int s = std::get<2>(i.param);
                           return std::to_string(std::get<0>(i.param)) + "States" +
                                  (std::get<1>(i.param) == Precision::kDouble ? "Double"
                                                                              : "Float") +
                                  ((s & 1) ? "Gravity" : "") + ((s & 2) ? "LostMotion" : "");
                         });

TEST(ExportOptionsTest, BadRequestsNameTheField) {
  const engine::ControllerModel c = PaperSizeController(engine::ControllerForm::kResidual, 1);
  auto e = ExportController(c, Options(Format::kOnnx, Precision::kDouble, 3e-4));
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.status().field(), "control_period_s");
  EXPECT_NE(e.status().message().find("whole number"), std::string::npos);
  e = ExportController(c, Options(Format::kOnnx, Precision::kDouble, 4e-3));  // > the step
  EXPECT_EQ(e.status().field(), "control_period_s");
  e = ExportController(c, Options(Format::kOnnx, Precision::kDouble, -1));
  EXPECT_EQ(e.status().field(), "control_period_s");
  ExportOptions o = Options(Format::kC, Precision::kDouble);
  o.job_id = "a*/b";  // would close the C comment it goes into
  EXPECT_EQ(ExportController(c, o).status().field(), "job_id");
  engine::ControllerModel bad = c;
  bad.theta[3] = NAN;
  EXPECT_EQ(ExportController(bad, Options(Format::kC, Precision::kDouble)).status().field(),
            "model.theta");
  EXPECT_EQ(
      ExportRknn(PaperSizeRknn(1), Options(Format::kC, Precision::kDouble, 1e-3)).status().field(),
      "control_period_s");
  // Stride 1 at the model step; stride 4 at 0.5 ms.
  EXPECT_EQ(ExportController(c, Options(Format::kC, Precision::kDouble, 0))->preview_stride, 1);
  EXPECT_EQ(ExportController(c, Options(Format::kC, Precision::kDouble, 5e-4))->preview_stride, 4);
  for (const char* name : {"Axis", "1axis", "axis-1", "a b", "abcdefghijklmnopqrstuvwxyz0123456"}) {
    ExportOptions q = Options(Format::kC, Precision::kDouble);
    q.c_prefix = name;
    EXPECT_EQ(ExportController(c, q).status().field(), "c_prefix") << name;
  }
  ExportOptions onnx = Options(Format::kOnnx, Precision::kDouble);
  onnx.c_prefix = "axis1";
  EXPECT_EQ(ExportController(c, onnx).status().field(), "c_prefix");  // C only
  Format f;
  Precision p;
  EXPECT_TRUE(ParseFormat("c", f) && f == Format::kC);
  EXPECT_FALSE(ParseFormat("tflite", f));
  EXPECT_TRUE(ParsePrecision("float32", p) && p == Precision::kFloat);
  EXPECT_FALSE(ParsePrecision("half", p));
}

TEST(CLiteralTest, ReadsBackToTheSameValue) {
  std::mt19937_64 g(1);
  std::normal_distribution<double> n(0, 3);
  for (int i = 0; i < 2000; ++i) {
    const double v = n(g) * std::pow(10.0, i % 9 - 4);
    EXPECT_EQ(std::strtod(internal::CLiteral(v, Precision::kDouble).c_str(), nullptr), v);
    const std::string f = internal::CLiteral(v, Precision::kFloat);
    ASSERT_EQ(f.back(), 'f');
    EXPECT_EQ(std::strtof(f.c_str(), nullptr), static_cast<float>(v));
  }
  EXPECT_EQ(internal::CLiteral(3.0, Precision::kDouble), "3.0");
  EXPECT_EQ(internal::CLiteral(-2.0, Precision::kFloat), "-2.0f");
  EXPECT_EQ(internal::CLiteral(1e-5, Precision::kFloat), "1e-05f");
}

TEST(TarArchiveTest, TarListsAndExtractsTheFiles) {
  std::vector<ExportedFile> files = {{"controller.h", "text/x-c", "/* h */\n"},
                                     {"controller.c", "text/x-c", std::string(1500, 'x')},
                                     {"empty.txt", "text/plain", ""}};
  TempDir d;
  Write(d / "a.tar", TarArchive(files, 1765000000));
  std::string out;
  ASSERT_EQ(Shell("tar -tvf " + (d / "a.tar").string(), &out), 0) << out;
  EXPECT_NE(out.find("controller.h"), std::string::npos);
  EXPECT_NE(out.find("1500"), std::string::npos);
  ASSERT_EQ(Shell("tar -xf " + (d / "a.tar").string() + " -C " + d.path().string(), &out), 0)
      << out;
  for (const ExportedFile& f : files) EXPECT_EQ(Read(d / f.name), f.bytes) << f.name;
  EXPECT_EQ(TarArchive(files).size() % 512, 0u);
}

}  // namespace
}  // namespace jointlab::deploy
