// C99 sources of the controller and of the RKNN: the weights as static const arrays, one
// function per network call, no heap, nothing from libm but tanh.
#include <cctype>
#include <charconv>
#include <cmath>
#include <sstream>

#include "emit.h"
#include "jointlab/engine/linear_neural.h"
#include "jointlab/engine/mlp.h"

namespace jointlab::deploy::internal {

std::string CLiteral(double v, Precision p) {
  char buf[64];
  std::to_chars_result r = p == Precision::kDouble
                               ? std::to_chars(buf, buf + sizeof buf, v)
                               : std::to_chars(buf, buf + sizeof buf, static_cast<float>(v));
  std::string s(buf, r.ptr);
  if (s.find_first_of(".e") == std::string::npos) s += ".0";  // "3" is an int literal
  if (p == Precision::kFloat) s += "f";
  return s;
}

namespace {

std::string Str(double v) {
  return CLiteral(v, Precision::kDouble);
}

// Writes one C file; `P` is the symbol prefix ("controller", "model"), `R` its real type.
class CWriter {
 public:
  CWriter(std::string prefix, Precision p) : P(std::move(prefix)), p_(p) {}
  std::ostringstream out;
  const std::string P;

  std::string Lit(double v) const { return CLiteral(v, p_); }
  std::string Real() const { return P + "_real"; }

  // static const R name[n] = {...};
  void Vector(const std::string& name, const double* v, int n, const std::string& comment) {
    out << "/* " << comment << " */\nstatic const " << Real() << " " << name << "[" << n << "] = {";
    for (int i = 0; i < n; ++i) out << (i % 4 == 0 ? "\n    " : " ") << Lit(v[i]) << ",";
    out << "\n};\n";
  }
  // static const R name[rows][cols] from the engine's column-major map.
  void Matrix(const std::string& name, const Eigen::Ref<const Eigen::MatrixXd>& W, int col0,
              int cols, const std::string& comment) {
    out << "/* " << comment << " */\nstatic const " << Real() << " " << name << "[" << W.rows()
        << "][" << cols << "] = {\n";
    for (Eigen::Index r = 0; r < W.rows(); ++r) {
      out << "    {";
      for (int c = 0; c < cols; ++c)
        out << (c == 0 ? "" : c % 4 == 0 ? ",\n     " : ", ") << Lit(W(r, col0 + c));
      out << "},\n";
    }
    out << "};\n";
  }

 private:
  Precision p_;
};

// The header's common opening: the real type and the tanh it uses, by macro.
std::string HeaderTop(const std::string& P, const std::string& guard, const std::string& doc,
                      Precision p) {
  std::string U = P;
  for (char& ch : U) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
  const bool dbl = p == Precision::kDouble;
  std::ostringstream h;
  h << doc << "#ifndef " << guard << "\n#define " << guard << "\n\n"
    << "/* The arithmetic: " << (dbl ? "double" : "float") << " as exported; define " << U
    << "_REAL (and " << U << "_TANH) before including to change it. */\n"
    << "#ifndef " << U << "_REAL\n#define " << U << "_REAL " << (dbl ? "double" : "float")
    << "\n#endif\n#ifndef " << U << "_TANH\n#define " << U << "_TANH " << (dbl ? "tanh" : "tanhf")
    << "\n#endif\ntypedef " << U << "_REAL " << P << "_real;\n\n";
  return h.str();
}

std::string Origin(const Provenance& p) {
  std::string s = "jointlab " + p.version;
  if (!p.model_id.empty()) s += ", model " + p.model_id;
  if (!p.job_id.empty()) s += " of job " + p.job_id;
  return s;
}

// The files of a C export under another prefix: `from` ("controller") becomes `to` in the
// file names, the include, every symbol (from_...) and every macro (FROM_...). Words of the
// comments stay (no generated text holds `from` followed by _ or . but those names).
std::vector<ExportedFile> Renamed(std::vector<ExportedFile> files, const std::string& from,
                                  const std::string& to) {
  if (to.empty() || to == from) return files;
  std::string FROM = from, TO = to;
  for (char& ch : FROM) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
  for (char& ch : TO) ch = static_cast<char>(std::toupper(static_cast<unsigned char>(ch)));
  auto swap = [](std::string& s, const std::string& a, const std::string& b) {
    for (size_t at = 0; (at = s.find(a, at)) != std::string::npos; at += b.size())
      s.replace(at, a.size(), b);
  };
  for (ExportedFile& f : files) {
    swap(f.name, from + ".", to + ".");
    for (const char* tail : {"_", ".h", ".c"}) swap(f.bytes, from + tail, to + tail);
    swap(f.bytes, FROM + "_", TO + "_");
  }
  return files;
}

// The RKNN's weights and functions in `w`: its hidden sizes as macros, the initial-state network
// as `void INIT(z, x)` and one step as `model_real STEP(x, u, x_next)` returning y = h(x),
// `qualifier` before each ("static " inside a twin's file).
void RknnSource(CWriter& w, const engine::RknnModel& m, const std::string& qualifier,
                const std::string& init, const std::string& step) {
  const engine::RknnShape& s = m.shape;
  const double* th = m.theta.data();
  const engine::MlpView f(s.f(), th + s.OffsetF());
  const engine::MlpView hn(s.h(), th + s.OffsetH());
  const engine::MlpView in(s.i(), th + s.OffsetI());
  const double hs = m.scaling.ScaledStep();
  w.out << "#define F_HIDDEN " << s.hidden_f << "\n#define H_HIDDEN " << s.hidden_h
        << "\n#define I_HIDDEN " << s.hidden_i << "\n\n";
  w.Matrix("f_wx", f.Wh, 0, s.states, "f: first layer on the state");
  w.Matrix("f_wu", f.Wh, s.states, 1, "f: first layer on the input");
  w.Vector("f_b", f.bh.data(), s.hidden_f, "f: first bias");
  w.Matrix("f_wo", f.Wo, 0, s.hidden_f, "f: output layer, states x hidden");
  w.Vector("f_bo", f.bo.data(), s.states, "f: output bias");
  w.Matrix("h_w", hn.Wh, 0, s.states, "h: first layer");
  w.Vector("h_b", hn.bh.data(), s.hidden_h, "h: first bias");
  w.Vector("h_wo", hn.Wo.data(), s.hidden_h, "h: output layer");
  w.Matrix("i_w", in.Wh, 0, s.n1 + s.n2, "i: first layer on z");
  w.Vector("i_b", in.bh.data(), s.hidden_i, "i: first bias");
  w.Matrix("i_wo", in.Wo, 0, s.hidden_i, "i: output layer, states x hidden");
  w.Vector("i_bo", in.bo.data(), s.states, "i: output bias");
  w.out << "static const model_real h_bo = " << w.Lit(hn.bo[0]) << ";\n"
        << "static const model_real angle_scale = " << w.Lit(m.scaling.angle) << ";\n"
        << "static const model_real half_step = " << w.Lit(0.5 * hs) << ";\n"
        << "static const model_real full_step = " << w.Lit(hs) << ";\n"
        << "static const model_real w_outer = " << w.Lit(hs / 6.0) << ";\n"
        << "static const model_real w_inner = " << w.Lit(hs / 3.0) << ";\n\n"
        << "/* k = f(s, u): base holds the input's share of the first layer. */\n"
        << "static void f_eval(const model_real s[MODEL_STATES], const model_real base[F_HIDDEN],\n"
        << "                   model_real k[MODEL_STATES]) {\n"
        << "  model_real g[F_HIDDEN];\n"
        << "  int i, r;\n"
        << "  for (i = 0; i < F_HIDDEN; ++i) {\n"
        << "    model_real a = base[i];\n"
        << "    for (r = 0; r < MODEL_STATES; ++r) a += f_wx[i][r] * s[r];\n"
        << "    g[i] = MODEL_TANH(a);\n"
        << "  }\n"
        << "  for (r = 0; r < MODEL_STATES; ++r) {\n"
        << "    model_real a = f_bo[r];\n"
        << "    for (i = 0; i < F_HIDDEN; ++i) a += f_wo[r][i] * g[i];\n"
        << "    k[r] = a;\n"
        << "  }\n"
        << "}\n\n"
        << qualifier << "void " << init
        << "(const model_real z[MODEL_HISTORY], model_real x[MODEL_STATES]) {\n"
        << "  model_real g[I_HIDDEN];\n"
        << "  int i, j, r;\n"
        << "  for (i = 0; i < I_HIDDEN; ++i) {\n"
        << "    model_real a = i_b[i];\n"
        << "    for (j = 0; j < MODEL_HISTORY; ++j) a += i_w[i][j] * (z[j] / angle_scale);\n"
        << "    g[i] = MODEL_TANH(a);\n"
        << "  }\n"
        << "  for (r = 0; r < MODEL_STATES; ++r) {\n"
        << "    model_real a = i_bo[r];\n"
        << "    for (i = 0; i < I_HIDDEN; ++i) a += i_wo[r][i] * g[i];\n"
        << "    x[r] = a;\n"
        << "  }\n"
        << "}\n\n"
        << qualifier << "model_real " << step
        << "(const model_real x[MODEL_STATES], model_real u, model_real x_next[MODEL_STATES]) {\n"
        << "  model_real base[F_HIDDEN], k1[MODEL_STATES], k2[MODEL_STATES], k3[MODEL_STATES],\n"
        << "      k4[MODEL_STATES], st[MODEL_STATES];\n"
        << "  const model_real us = u / angle_scale;\n"
        << "  model_real y = h_bo;\n"
        << "  int i, r;\n"
        << "  for (i = 0; i < H_HIDDEN; ++i) {\n"
        << "    model_real a = h_b[i];\n"
        << "    for (r = 0; r < MODEL_STATES; ++r) a += h_w[i][r] * x[r];\n"
        << "    y += h_wo[i] * MODEL_TANH(a);\n"
        << "  }\n"
        << "  for (i = 0; i < F_HIDDEN; ++i) base[i] = f_b[i] + f_wu[i][0] * us;\n"
        << "  f_eval(x, base, k1);\n"
        << "  for (r = 0; r < MODEL_STATES; ++r) st[r] = x[r] + half_step * k1[r];\n"
        << "  f_eval(st, base, k2);\n"
        << "  for (r = 0; r < MODEL_STATES; ++r) st[r] = x[r] + half_step * k2[r];\n"
        << "  f_eval(st, base, k3);\n"
        << "  for (r = 0; r < MODEL_STATES; ++r) st[r] = x[r] + full_step * k3[r];\n"
        << "  f_eval(st, base, k4);\n"
        << "  for (r = 0; r < MODEL_STATES; ++r)\n"
        << "    x_next[r] = x[r] + (((w_outer * k1[r] + w_inner * k2[r]) + w_inner * k3[r]) +\n"
        << "                        w_outer * k4[r]);\n"
        << "  return y * angle_scale;\n"
        << "}\n";
}

}  // namespace

std::vector<ExportedFile> CController(const engine::ControllerModel& c, const Provenance& p) {
  const engine::MlpShape s = c.Shape();
  const engine::MlpView v(s, c.theta.data());
  const bool residual = c.form == engine::ControllerForm::kResidual;
  std::ostringstream doc;
  doc << "/* controller.h: a feed-forward controller exported by jointlab.\n"
      << " * From " << Origin(p) << ".\n"
      << " * Generated; C99, no heap, no libm but tanh.\n"
      << " * u = " << (residual ? "r_k + " : "")
      << "a (W_o tanh(W_h w / a + b_h) + b_o), a = " << Str(c.angle_scale) << " " << p.unit << ".\n"
      << " *\n"
      << " * Call it once per control period (" << Str(p.period_s) << " s) with the window of\n"
      << " * the planned reference w = r_k, r_k+s, ..., r_k+" << c.preview << "*s, s = " << p.stride
      << " periods, in " << p.unit << ":\n"
      << " *\n"
      << " *     controller_real w[CONTROLLER_WINDOW];\n"
      << " *     controller_window(r, n, k, w);   r: the reference, n samples, one per period\n"
      << " *     u = controller_step(w);          the command of period k, in " << p.unit
      << "\n *\n"
      << " * Build: cc -std=c99 -O2 -c controller.c, link with -lm. Both functions are\n"
      << " * reentrant and take " << s.hidden << " x " << s.inputs << " multiply-adds a call.\n"
      << " */\n";
  std::ostringstream h;
  h << HeaderTop("controller", "JOINTLAB_CONTROLLER_H", doc.str(), p.precision)
    << "#define CONTROLLER_WINDOW " << s.inputs << " /* N4 + 1 reference samples */\n"
    << "#define CONTROLLER_STRIDE " << p.stride << " /* control periods between them */\n"
    << "#define CONTROLLER_PERIOD_S " << Str(p.period_s) << " /* s, the control period */\n"
    << "#define CONTROLLER_HIDDEN " << s.hidden << "\n\n"
    << "#ifdef __cplusplus\nextern \"C\" {\n#endif\n\n"
    << "/* u_k (" << p.unit << ") for the window r_k, r_k+s, ..., r_k+N4*s (" << p.unit << "). */\n"
    << "controller_real controller_step(const controller_real r_window[CONTROLLER_WINDOW]);\n\n"
    << "/* Fills w with r[k], r[k+s], ..., r[k+N4*s] of a reference of n > 0 samples at the\n"
    << " * control period, holding r[n-1] past its end (what the engine does); 0 <= k < n. */\n"
    << "void controller_window(const controller_real* r, long n, long k,\n"
    << "                       controller_real w[CONTROLLER_WINDOW]);\n\n"
    << "#ifdef __cplusplus\n}\n#endif\n\n#endif\n";

  CWriter w("controller", p.precision);
  w.out << "/* controller.c: generated by " << Origin(p) << "; see controller.h. */\n"
        << "#include \"controller.h\"\n\n#include <math.h>\n\n";
  w.Matrix("hidden_w", v.Wh, 0, s.inputs, "W_h, hidden x window");
  w.Vector("hidden_b", v.bh.data(), s.hidden, "b_h");
  w.Vector("output_w", v.Wo.data(), s.hidden, "W_o");
  w.out << "static const controller_real output_b = " << w.Lit(v.bo[0]) << "; /* b_o */\n"
        << "static const controller_real angle_scale = " << w.Lit(c.angle_scale) << "; /* a, "
        << p.unit << " */\n\n"
        << "controller_real controller_step(const controller_real r_window[CONTROLLER_WINDOW]) {\n"
        << "  controller_real x[CONTROLLER_WINDOW];\n"
        << "  controller_real out = 0;\n"
        << "  int i, j;\n"
        << "  for (j = 0; j < CONTROLLER_WINDOW; ++j) x[j] = r_window[j] / angle_scale;\n"
        << "  for (i = 0; i < CONTROLLER_HIDDEN; ++i) {\n"
        << "    controller_real a = hidden_b[i];\n"
        << "    for (j = 0; j < CONTROLLER_WINDOW; ++j) a += hidden_w[i][j] * x[j];\n"
        << "    out += output_w[i] * CONTROLLER_TANH(a);\n"
        << "  }\n"
        << "  return " << (residual ? "r_window[0] + " : "") << "(out + output_b) * angle_scale;\n"
        << "}\n\n"
        << "void controller_window(const controller_real* r, long n, long k,\n"
        << "                       controller_real w[CONTROLLER_WINDOW]) {\n"
        << "  int j;\n"
        << "  for (j = 0; j < CONTROLLER_WINDOW; ++j) {\n"
        << "    const long i = k + (long)j * CONTROLLER_STRIDE;\n"
        << "    w[j] = r[i < n ? i : n - 1];\n"
        << "  }\n"
        << "}\n";
  return Renamed({{"controller.h", "text/x-c", h.str()}, {"controller.c", "text/x-c", w.out.str()}},
                 "controller", p.c_prefix);
}

std::vector<ExportedFile> CRknn(const engine::RknnModel& m, const Provenance& p) {
  const engine::RknnShape& s = m.shape;
  std::ostringstream doc;
  doc << "/* model.h: an identified RKNN exported by jointlab, as a twin run sample by\n"
      << " * sample at its step (" << Str(m.scaling.step) << " s). From " << Origin(p) << ".\n"
      << " * Generated; C99, no heap, no libm but tanh.\n"
      << " * Signals in " << p.unit << "; the state is the model's own (scaled, no unit).\n"
      << " *\n"
      << " *     model_real z[MODEL_HISTORY], x[MODEL_STATES];\n"
      << " *     z = u[k-N1] .. u[k-1], then y[k-N2] .. y[k-1]: measured, oldest first\n"
      << " *     model_init(z, x);\n"
      << " *     for each step k: y_hat = model_step(x, u[k], x);   y_hat = y(k)\n"
      << " *\n"
      << " * Build: cc -std=c99 -O2 -c model.c, link with -lm.\n"
      << " */\n";
  std::ostringstream h;
  h << HeaderTop("model", "JOINTLAB_MODEL_H", doc.str(), p.precision) << "#define MODEL_STATES "
    << s.states << "\n"
    << "#define MODEL_N1 " << s.n1 << " /* past inputs in z */\n"
    << "#define MODEL_N2 " << s.n2 << " /* past outputs in z */\n"
    << "#define MODEL_HISTORY " << s.n1 + s.n2 << "\n"
    << "#define MODEL_STEP_S " << Str(m.scaling.step) << " /* s */\n\n"
    << "#ifdef __cplusplus\nextern \"C\" {\n#endif\n\n"
    << "/* The initial state x_0 = i(z) from the N1 inputs and N2 outputs before it. */\n"
    << "void model_init(const model_real z[MODEL_HISTORY], model_real x[MODEL_STATES]);\n\n"
    << "/* One step: returns y_k = h(x_k) and writes x_k+1 (an RK4 step with u_k held) to\n"
    << " * x_next, which may be x itself. */\n"
    << "model_real model_step(const model_real x[MODEL_STATES], model_real u,\n"
    << "                      model_real x_next[MODEL_STATES]);\n\n"
    << "#ifdef __cplusplus\n}\n#endif\n\n#endif\n";

  CWriter w("model", p.precision);
  w.out << "/* model.c: generated by " << Origin(p) << "; see model.h. */\n"
        << "#include \"model.h\"\n\n#include <math.h>\n\n";
  RknnSource(w, m, "", "model_init", "model_step");
  return Renamed({{"model.h", "text/x-c", h.str()}, {"model.c", "text/x-c", w.out.str()}}, "model",
                 p.c_prefix);
}

namespace {

// The end of a twin's model.h: model_init from the first MODEL_LEAD samples and model_step, in
// an extern "C" block, and the include guard's #endif.
std::string TwinFunctions() {
  return "#ifdef __cplusplus\nextern \"C\" {\n#endif\n\n"
         "/* The state after the first MODEL_LEAD samples of a record, u and y oldest first. */\n"
         "void model_init(const model_real u[MODEL_LEAD], const model_real y[MODEL_LEAD],\n"
         "                model_state* s);\n\n"
         "/* One step: returns y_hat_k for the input u_k and moves s on to k + 1. */\n"
         "model_real model_step(model_state* s, model_real u);\n\n"
         "#ifdef __cplusplus\n}\n#endif\n\n#endif\n";
}

}  // namespace

std::vector<ExportedFile> CLinearRknn(const engine::LinearNeuralModel& m, const Provenance& p) {
  const engine::RknnShape& s = m.neural.shape;
  const int n = m.linear.order, lead = m.Lead();
  const bool net = m.neural_active;
  const bool pending = net && lead < 2;  // z's first rate needs the first input after the lead
  std::ostringstream doc;
  doc << "/* model.h: an identified linear + neural model exported by jointlab, as a twin run\n"
      << " * sample by sample at its step (" << Str(m.Step()) << " s). From " << Origin(p) << ".\n"
      << " * Generated; C99, no heap, no libm but tanh. Signals in " << p.unit << ".\n"
      << " * y_hat = y_lin + e (order " << n << " output-error model y_lin, "
      << (net ? "neural correction e: an RKNN on du/dt" : "no neural correction: it was not kept")
      << ").\n"
      << " *\n"
      << " *     model_state s;\n"
      << " *     model_init(u, y, &s);               the first MODEL_LEAD measured u, y\n"
      << " *     for each k >= MODEL_LEAD: y_hat = model_step(&s, u[k]);   y_hat = y(k)\n"
      << " *\n"
      << " * Build: cc -std=c99 -O2 -c model.c, link with -lm.\n"
      << " */\n";
  std::ostringstream h;
  h << HeaderTop("model", "JOINTLAB_MODEL_H", doc.str(), p.precision) << "#define MODEL_ORDER " << n
    << " /* of the linear part */\n"
    << "#define MODEL_LEAD " << lead << " /* measured samples model_init reads */\n"
    << "#define MODEL_STEP_S " << Str(m.Step()) << " /* s */\n";
  if (net)
    h << "#define MODEL_STATES " << s.states << "\n"
      << "#define MODEL_N1 " << s.n1 << " /* past input rates in the correction's z */\n"
      << "#define MODEL_N2 " << s.n2 << " /* past residuals in z */\n"
      << "#define MODEL_HISTORY " << s.n1 + s.n2 << "\n";
  h << "\n/* What the twin remembers between steps. */\n"
    << "typedef struct {\n"
    << "  model_real u[MODEL_ORDER];     /* u_k-1, u_k-2, ...: newest first */\n"
    << "  model_real y_lin[MODEL_ORDER]; /* the linear part's outputs, newest first */\n";
  if (net) h << "  model_real x[MODEL_STATES];    /* the correction's state */\n";
  if (pending)
    h << "  model_real z[MODEL_HISTORY];   /* the correction's z until the first step */\n"
      << "  int started;\n";
  h << "} model_state;\n\n" << TwinFunctions();

  CWriter w("model", p.precision);
  w.out << "/* model.c: generated by " << Origin(p) << "; see model.h. */\n"
        << "#include \"model.h\"\n\n#include <math.h>\n\n";
  w.Vector("lin_b", m.linear.b.data(), n, "linear part: b_1..b_n");
  w.Vector("lin_f", m.linear.f.data(), n, "linear part: f_1..f_n");
  if (net) {
    w.out << "static const model_real step = " << w.Lit(m.Step()) << "; /* s */\n"
          << "static const model_real u_scale = " << w.Lit(m.u_scale) << "; /* of du/dt, " << p.unit
          << "/s */\n"
          << "static const model_real e_scale = " << w.Lit(m.e_scale) << "; /* " << p.unit
          << " */\n\n";
    RknnSource(w, m.neural, "static ", "net_init", "net_step");
    w.out << "\n";
  }
  // The linear recursion of the engine: acc += b_i u_k-i - f_i y_k-i, i = 1..n.
  w.out << "void model_init(const model_real u[MODEL_LEAD], const model_real y[MODEL_LEAD],\n"
        << "                model_state* s) {\n"
        << "  model_real yl[MODEL_LEAD];\n";
  if (net) w.out << "  model_real z[MODEL_HISTORY];\n";
  w.out << "  int k, i;\n"
        << "  for (k = 0; k < MODEL_LEAD; ++k) {\n"
        << "    model_real acc = 0;\n"
        << "    if (k < MODEL_ORDER) {\n"
        << "      yl[k] = y[k];\n"
        << "      continue;\n"
        << "    }\n"
        << "    for (i = 1; i <= MODEL_ORDER; ++i) acc += lin_b[i - 1] * u[k - i] - lin_f[i - 1] * "
           "yl[k - i];\n"
        << "    yl[k] = acc;\n"
        << "  }\n"
        << "  for (i = 0; i < MODEL_ORDER; ++i) {\n"
        << "    s->u[i] = u[MODEL_LEAD - 1 - i];\n"
        << "    s->y_lin[i] = yl[MODEL_LEAD - 1 - i];\n"
        << "  }\n";
  if (net) {
    if (pending)  // N1 = 1: the one rate in z is that of u_0, which is that of u_1
      w.out << "  z[0] = 0; /* set at the first step, from u_1 */\n";
    else
      w.out << "  for (i = 0; i < MODEL_N1; ++i) {\n"
            << "    const int j = MODEL_LEAD - MODEL_N1 + i;\n"
            << "    const int r = j > 0 ? j : 1; /* the rate of u_0 is that of u_1 */\n"
            << "    z[i] = ((u[r] - u[r - 1]) / step) / u_scale;\n"
            << "  }\n";
    w.out << "  for (i = 0; i < MODEL_N2; ++i) {\n"
          << "    const int j = MODEL_LEAD - MODEL_N2 + i;\n"
          << "    z[MODEL_N1 + i] = (y[j] - yl[j]) / e_scale;\n"
          << "  }\n";
    if (pending)
      w.out << "  for (i = 0; i < MODEL_HISTORY; ++i) s->z[i] = z[i];\n"
            << "  s->started = 0;\n";
    else
      w.out << "  net_init(z, s->x);\n";
  }
  w.out << "}\n\n"
        << "model_real model_step(model_state* s, model_real u) {\n"
        << "  model_real y_lin = 0, y_hat;\n";
  if (net) w.out << "  const model_real rate = ((u - s->u[0]) / step) / u_scale;\n";
  w.out << "  int i;\n"
        << "  for (i = 1; i <= MODEL_ORDER; ++i)\n"
        << "    y_lin += lin_b[i - 1] * s->u[i - 1] - lin_f[i - 1] * s->y_lin[i - 1];\n";
  if (pending)
    w.out << "  if (!s->started) {\n"
          << "    s->z[0] = rate;\n"
          << "    net_init(s->z, s->x);\n"
          << "    s->started = 1;\n"
          << "  }\n";
  if (net)
    w.out << "  y_hat = y_lin + e_scale * net_step(s->x, rate, s->x);\n";
  else
    w.out << "  y_hat = y_lin;\n";
  w.out << "  for (i = MODEL_ORDER - 1; i > 0; --i) {\n"
        << "    s->u[i] = s->u[i - 1];\n"
        << "    s->y_lin[i] = s->y_lin[i - 1];\n"
        << "  }\n"
        << "  s->u[0] = u;\n"
        << "  s->y_lin[0] = y_lin;\n"
        << "  return y_hat;\n"
        << "}\n";
  return Renamed({{"model.h", "text/x-c", h.str()}, {"model.c", "text/x-c", w.out.str()}}, "model",
                 p.c_prefix);
}

std::vector<ExportedFile> CJoint(const engine::JointModel& m, const Provenance& p) {
  const int nd = m.drive_states, nx = nd + 2;
  const std::vector<double> a = m.ScaledCoefficients();
  std::ostringstream doc;
  doc << "/* model.h: a grey-box joint model exported by jointlab, as a twin run sample by sample\n"
      << " * at its step (" << Str(m.step) << " s, " << m.substeps << " RK4 substeps). From "
      << Origin(p) << ".\n"
      << " * Generated; C99, no heap; libm's exp, log1p, tanh" << (m.gravity ? ", sin, cos" : "")
      << ". Signals in " << p.unit << ".\n"
      << " * A servo drive of " << nd << " states on u - q, a spring and damper through a smooth\n"
      << " * dead zone on the drive-arm gap"
      << (m.lost_motion ? " (stiffening beyond a wider one: lost motion)" : "")
      << ", an arm with Coulomb and viscous friction"
      << (m.gravity
              ? ",\n * and a gravity load a sin(angle) + b cos(angle) of the absolute angle (rad)"
              : "")
      << ".\n"
      << " *\n"
      << " *     model_state s;\n"
      << " *     model_init(u, y, &s);               the first MODEL_LEAD measured u, y\n"
      << " *     for each k >= MODEL_LEAD: y_hat = model_step(&s, u[k]);   y_hat = y(k)\n"
      << " *\n"
      << " * Build: cc -std=c99 -O2 -c model.c, link with -lm.\n"
      << " */\n";
  std::ostringstream h;
  h << HeaderTop("model", "JOINTLAB_MODEL_H", doc.str(), p.precision)
    << "#define MODEL_LEAD 2 /* measured samples model_init reads */\n"
    << "#define MODEL_STEP_S " << Str(m.step) << " /* s */\n"
    << "#define MODEL_STATES " << nx << " /* p, v, " << (nd == 3 ? "z, " : "")
    << "q, w (scaled) */\n\n"
    << "/* What the twin remembers between steps. */\n"
    << "typedef struct {\n"
    << "  model_real x[MODEL_STATES];\n"
    << "} model_state;\n\n"
    << TwinFunctions();

  CWriter w("model", p.precision);
  w.out << "/* model.c: generated by " << Origin(p) << "; see model.h. */\n"
        << "#include \"model.h\"\n\n#include <math.h>\n\n";
  const std::string names = std::string("a_vv a_vz a_ve a_vg a_vt, a_zv a_zz a_ze a_zg a_zt, ") +
                            "spring damper gap smoothing coulomb viscous eps" +
                            (m.gravity || m.lost_motion ? ", gravity sin cos" : "") +
                            (m.lost_motion ? ", stiffening lost-motion width" : "") + " (scaled)";
  w.Vector("a", a.data(), static_cast<int>(a.size()), names.c_str());
  if (m.gravity)
    w.out << "static const model_real gravity_angle = " << w.Lit(m.GravityAngle())
          << "; /* rad per scaled angle */\n";
  w.out << "static const model_real scale = " << w.Lit(m.angle_scale) << "; /* " << p.unit
        << " */\n"
        << "static const model_real inv_scale = " << w.Lit(1.0 / m.angle_scale) << ";\n"
        << "static const model_real slope_factor = " << w.Lit(m.time_scale / m.step)
        << "; /* time_scale / step */\n"
        << "static const model_real h = " << w.Lit(m.ScaledSubstep()) << "; /* scaled substep */\n"
        << "#define SUBSTEPS " << m.substeps << "\n\n"
        << "static model_real softplus(model_real x) { return x > 30.0 ? x : log1p(exp(x)); }\n\n"
        << "static void rhs(const model_real* x, model_real u, model_real* dx) {\n"
        << "  const model_real p = x[0], v = x[1], z = " << (nd == 3 ? "x[2]" : "0.0") << ", q = x["
        << nd << "], w = x[" << nd + 1 << "];\n"
        << "  const model_real e = u - q, g = p - q;\n"
        << "  const model_real a1 = (g - a[12]) / a[13], a2 = (-g - a[12]) / a[13];\n"
        << "  const model_real dz = 0.5 * a[13] * (softplus(a1) - softplus(a2));\n"
        << "  " << (m.lost_motion ? "" : "const ")
        << "model_real tau = a[10] * dz + a[11] * (v - w);\n";
  if (m.lost_motion)
    w.out << "  const model_real b2 = a[12] + a[20];\n"
          << "  const model_real c1 = (g - b2) / a[13], c2 = (-g - b2) / a[13];\n"
          << "  tau += a[19] * (0.5 * a[13] * (softplus(c1) - softplus(c2)));\n";
  w.out << "  dx[0] = v;\n"
        << "  dx[1] = a[0] * v + a[1] * z + a[2] * e + a[3] * g + a[4] * tau;\n";
  if (nd == 3) w.out << "  dx[2] = a[5] * v + a[6] * z + a[7] * e + a[8] * g + a[9] * tau;\n";
  w.out << "  dx[" << nd << "] = w;\n"
        << "  dx[" << nd + 1 << "] = tau - a[14] * tanh(w / a[16]) - a[15] * w;\n";
  if (m.gravity)
    w.out << "  dx[" << nd + 1
          << "] -= a[17] * sin(q * gravity_angle) + a[18] * cos(q * gravity_angle);\n";
  w.out << "}\n\n"
        << "/* One model step: SUBSTEPS classic RK4 steps with u held. */\n"
        << "static void advance(model_real* x, model_real u) {\n"
        << "  model_real k1[MODEL_STATES], k2[MODEL_STATES], k3[MODEL_STATES], k4[MODEL_STATES],\n"
        << "      t[MODEL_STATES];\n"
        << "  int j, i;\n"
        << "  for (j = 0; j < SUBSTEPS; ++j) {\n"
        << "    rhs(x, u, k1);\n"
        << "    for (i = 0; i < MODEL_STATES; ++i) t[i] = x[i] + 0.5 * h * k1[i];\n"
        << "    rhs(t, u, k2);\n"
        << "    for (i = 0; i < MODEL_STATES; ++i) t[i] = x[i] + 0.5 * h * k2[i];\n"
        << "    rhs(t, u, k3);\n"
        << "    for (i = 0; i < MODEL_STATES; ++i) t[i] = x[i] + h * k3[i];\n"
        << "    rhs(t, u, k4);\n"
        << "    for (i = 0; i < MODEL_STATES; ++i)\n"
        << "      x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);\n"
        << "  }\n"
        << "}\n\n"
        << "void model_init(const model_real u[MODEL_LEAD], const model_real y[MODEL_LEAD],\n"
        << "                model_state* s) {\n"
        << "  const model_real y0 = y[0] * inv_scale;\n"
        << "  const model_real slope = (y[1] - y[0]) * inv_scale * slope_factor;\n"
        << "  int i;\n"
        << "  for (i = 0; i < MODEL_STATES; ++i) s->x[i] = 0;\n"
        << "  s->x[0] = y0;\n"
        << "  s->x[1] = slope;\n"
        << "  s->x[" << nd << "] = y0;\n"
        << "  s->x[" << nd + 1 << "] = slope;\n"
        << "  advance(s->x, u[0] * inv_scale);\n"
        << "  advance(s->x, u[1] * inv_scale);\n"
        << "}\n\n"
        << "model_real model_step(model_state* s, model_real u) {\n"
        << "  const model_real y_hat = s->x[" << nd << "] * scale;\n"
        << "  advance(s->x, u * inv_scale);\n"
        << "  return y_hat;\n"
        << "}\n";
  return Renamed({{"model.h", "text/x-c", h.str()}, {"model.c", "text/x-c", w.out.str()}}, "model",
                 p.c_prefix);
}

}  // namespace jointlab::deploy::internal
