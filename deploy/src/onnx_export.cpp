// ONNX graphs of the controller and of the RKNN, written with the protobuf classes of Debian's
// onnx package (onnx-ml.proto) and checked by its checker before they leave.
#include <onnx/checker.h>
#include <onnx/onnx_pb.h>

#include <cstring>
#include <initializer_list>
#include <sstream>

#include "emit.h"
#include "jointlab/engine/linear_neural.h"
#include "jointlab/engine/mlp.h"

namespace jointlab::deploy::internal {

namespace {

constexpr int kOpset = 17;     // the newest opset Debian 12's onnx 1.12 checks
constexpr int kIrVersion = 8;  // the IR version of opset 17

std::string Str(double v) {
  std::ostringstream s;
  s.precision(17);
  s << v;
  return s.str();
}

// Builds one graph: tensors in the precision asked for, nodes named in order.
class Graph {
 public:
  Graph(onnx::GraphProto* g, Precision p) : g_(g), p_(p) {}

  int ElemType() const {
    return p_ == Precision::kDouble ? onnx::TensorProto::DOUBLE : onnx::TensorProto::FLOAT;
  }

  // A constant tensor of `dims` from row-major values.
  std::string Constant(const std::string& name, const std::vector<int64_t>& dims,
                       const std::vector<double>& values) {
    onnx::TensorProto* t = g_->add_initializer();
    t->set_name(name);
    t->set_data_type(ElemType());
    for (int64_t d : dims) t->add_dims(d);
    std::string raw;  // little-endian, as ONNX raw_data is on every platform we build for
    if (p_ == Precision::kDouble) {
      raw.resize(values.size() * sizeof(double));
      std::memcpy(raw.data(), values.data(), raw.size());
    } else {
      std::vector<float> f(values.begin(), values.end());
      raw.resize(f.size() * sizeof(float));
      std::memcpy(raw.data(), f.data(), raw.size());
    }
    t->set_raw_data(raw);
    return name;
  }
  std::string Scalar(const std::string& name, double v) { return Constant(name, {}, {v}); }
  std::string Int64s(const std::string& name, const std::vector<int64_t>& v) {
    onnx::TensorProto* t = g_->add_initializer();
    t->set_name(name);
    t->set_data_type(onnx::TensorProto::INT64);
    t->add_dims(static_cast<int64_t>(v.size()));
    for (int64_t x : v) t->add_int64_data(x);
    return name;
  }

  // op(inputs) -> a new tensor named `out`.
  std::string Node(const std::string& op, std::initializer_list<std::string> inputs,
                   const std::string& out) {
    onnx::NodeProto* n = g_->add_node();
    n->set_op_type(op);
    n->set_name(op + "_" + std::to_string(++nodes_));
    for (const std::string& i : inputs) n->add_input(i);
    n->add_output(out);
    return out;
  }

  // Columns [begin, end) of a [batch, n] tensor.
  std::string Columns(const std::string& x, int64_t begin, int64_t end, const std::string& out) {
    return Node("Slice",
                {x, Int64s(out + "_start", {begin}), Int64s(out + "_end", {end}),
                 Int64s(out + "_axis", {1})},
                out);
  }
  // The tensors side by side along the columns.
  std::string Concat(const std::vector<std::string>& xs, const std::string& out) {
    onnx::NodeProto* n = g_->add_node();
    n->set_op_type("Concat");
    n->set_name("Concat_" + std::to_string(++nodes_));
    for (const std::string& i : xs) n->add_input(i);
    n->add_output(out);
    onnx::AttributeProto* a = n->add_attribute();
    a->set_name("axis");
    a->set_type(onnx::AttributeProto::INT);
    a->set_i(1);
    return out;
  }

  void Value(onnx::ValueInfoProto* v, const std::string& name, const std::string& doc,
             int64_t columns) {
    v->set_name(name);
    v->set_doc_string(doc);
    onnx::TypeProto_Tensor* t = v->mutable_type()->mutable_tensor_type();
    t->set_elem_type(ElemType());
    t->mutable_shape()->add_dim()->set_dim_param("batch");
    t->mutable_shape()->add_dim()->set_dim_value(columns);
  }
  void Input(const std::string& name, int64_t columns, const std::string& doc) {
    Value(g_->add_input(), name, doc, columns);
  }
  void Output(const std::string& name, int64_t columns, const std::string& doc) {
    Value(g_->add_output(), name, doc, columns);
  }

  // y = x W^T + b for the dense layer W (rows x cols, the engine's column-major map), x of
  // shape [batch, cols]: initializers `name`_w (cols x rows) and `name`_b.
  // `scale` multiplies W and b: an output scaling folded into the layer (ONNX Runtime's
  // extended optimisations fuse a trailing Mul by a constant into a Gemm's float `alpha`, which
  // would round the scale to float32 in a float64 graph).
  std::string Dense(const std::string& name, const std::string& x,
                    const Eigen::Map<const Eigen::MatrixXd>& W,
                    const Eigen::Map<const Eigen::VectorXd>& b, const std::string& out,
                    double scale = 1.0) {
    std::vector<double> wt(static_cast<size_t>(W.size()));
    for (Eigen::Index c = 0; c < W.cols(); ++c)
      for (Eigen::Index r = 0; r < W.rows(); ++r)
        wt[static_cast<size_t>(c * W.rows() + r)] = scale * W(r, c);  // row-major: W^T
    std::vector<double> bv(b.data(), b.data() + b.size());
    for (double& v : bv) v *= scale;
    const std::string w = Constant(name + "_w", {W.cols(), W.rows()}, wt);
    const std::string bb = Constant(name + "_b", {b.size()}, bv);
    return Node("Add", {Node("MatMul", {x, w}, out + "_mm"), bb}, out);
  }

 private:
  onnx::GraphProto* g_;
  Precision p_;
  int nodes_ = 0;
};

void Meta(onnx::ModelProto& m, const std::string& key, const std::string& value) {
  onnx::StringStringEntryProto* e = m.add_metadata_props();
  e->set_key(key);
  e->set_value(value);
}

onnx::ModelProto NewModel(const Provenance& p, const std::string& kind, const std::string& doc) {
  onnx::ModelProto m;
  m.set_ir_version(kIrVersion);
  m.set_producer_name("jointlab");
  m.set_producer_version(p.version);
  m.set_domain("org.jointlab");
  m.set_model_version(1);
  m.set_doc_string(doc);
  onnx::OperatorSetIdProto* op = m.add_opset_import();
  op->set_domain("");
  op->set_version(kOpset);
  Meta(m, "jointlab.version", p.version);
  Meta(m, "jointlab.job_id", p.job_id);
  Meta(m, "jointlab.model_id", p.model_id);
  Meta(m, "jointlab.kind", kind);
  Meta(m, "jointlab.unit", p.unit);
  Meta(m, "jointlab.precision", PrecisionName(p.precision));
  return m;
}

Result<ExportedFile> Finish(const onnx::ModelProto& m, const std::string& name) {
  try {
    onnx::checker::check_model(m);
  } catch (const std::exception& e) {  // onnx::checker::ValidationError and what it wraps
    return Status(StatusCode::kInternal,
                  std::string("the ONNX checker refused ") + name + ": " + e.what());
  }
  ExportedFile f;
  f.name = name;
  f.content_type = "application/onnx";
  if (!m.SerializeToString(&f.bytes))
    return Status(StatusCode::kInternal, "could not serialise " + name);
  return f;
}

// One RK4 step of eq. (4) in `g`, u held over it: from the state `x` [batch, states] and the
// input `u` [batch, 1] (data unit), the tensors `next_state` and `y` = y_scale a h(x).
// `u_divisor` > 0: u is divided by it and by a inside f's input weights instead (no scalar Div
// before a MatMul: ONNX Runtime would fuse it into the MatMul's float alpha).
void RknnStep(Graph& g, const engine::RknnModel& model, const std::string& x, const std::string& u,
              const std::string& next_state, const std::string& y, double y_scale = 1.0,
              double u_divisor = 0.0) {
  const engine::RknnShape& s = model.shape;
  const double* th = model.theta.data();
  const engine::MlpView f(s.f(), th + s.OffsetF());
  const engine::MlpView h(s.h(), th + s.OffsetH());
  const double hs = model.scaling.ScaledStep();
  // f's first layer split: W_x on the state, the last column w_u on the input.
  Eigen::MatrixXd wx = f.Wh.leftCols(s.states), wu = f.Wh.rightCols(1);  // nf x nx, nf x 1
  if (u_divisor > 0) wu /= u_divisor * model.scaling.angle;
  const std::string us =
      u_divisor > 0 ? u
                    : g.Node("Div", {u, g.Scalar("angle_scale", model.scaling.angle)}, "u_scaled");
  const Eigen::Map<const Eigen::MatrixXd> Wx(wx.data(), wx.rows(), wx.cols());
  const Eigen::Map<const Eigen::MatrixXd> Wu(wu.data(), wu.rows(), wu.cols());
  const std::string base = g.Dense("f_input", us, Wu, f.bh, "f_base");  // u w_u + b_h
  const std::string wxn = g.Constant("f_state_w", {s.states, s.hidden_f}, [&] {
    std::vector<double> t(static_cast<size_t>(s.states * s.hidden_f));
    for (int c = 0; c < s.states; ++c)
      for (int r = 0; r < s.hidden_f; ++r) t[static_cast<size_t>(c * s.hidden_f + r)] = Wx(r, c);
    return t;
  }());
  int stage = 0;
  auto F = [&](const std::string& at) {
    const std::string q = std::to_string(++stage);
    const std::string pre =
        g.Node("Add", {g.Node("MatMul", {at, wxn}, "f_mm" + q), base}, "f_pre" + q);
    const std::string act = g.Node("Tanh", {pre}, "f_act" + q);
    std::vector<double> wot(static_cast<size_t>(s.hidden_f * s.states));
    for (int c = 0; c < s.hidden_f; ++c)
      for (int r = 0; r < s.states; ++r) wot[static_cast<size_t>(c * s.states + r)] = f.Wo(r, c);
    if (stage == 1) {
      g.Constant("f_out_w", {s.hidden_f, s.states}, wot);
      g.Constant("f_out_b", {s.states}, {f.bo.data(), f.bo.data() + s.states});
    }
    return g.Node("Add", {g.Node("MatMul", {act, "f_out_w"}, "f_out_mm" + q), "f_out_b"}, "k" + q);
  };
  const std::string half = g.Scalar("half_step", 0.5 * hs), full = g.Scalar("step", hs);
  const std::string w1 = g.Scalar("w_outer", hs / 6.0), w2 = g.Scalar("w_inner", hs / 3.0);
  const std::string k1 = F(x);
  const std::string k2 = F(g.Node("Add", {x, g.Node("Mul", {half, k1}, "d2")}, "s2"));
  const std::string k3 = F(g.Node("Add", {x, g.Node("Mul", {half, k2}, "d3")}, "s3"));
  const std::string k4 = F(g.Node("Add", {x, g.Node("Mul", {full, k3}, "d4")}, "s4"));
  std::string acc = g.Node("Mul", {w1, k1}, "acc1");
  acc = g.Node("Add", {acc, g.Node("Mul", {w2, k2}, "w_k2")}, "acc2");
  acc = g.Node("Add", {acc, g.Node("Mul", {w2, k3}, "w_k3")}, "acc3");
  acc = g.Node("Add", {acc, g.Node("Mul", {w1, k4}, "w_k4")}, "acc4");
  g.Node("Add", {x, acc}, next_state);
  const std::string hid = g.Node("Tanh", {g.Dense("h_hidden", x, h.Wh, h.bh, "h_pre")}, "h_act");
  g.Dense("h_output", hid, h.Wo, h.bo, y, model.scaling.angle * y_scale);
}

}  // namespace

Result<std::vector<ExportedFile>> OnnxController(const engine::ControllerModel& c,
                                                 const Provenance& p) {
  const engine::MlpShape s = c.Shape();
  const engine::MlpView v(s, c.theta.data());
  const bool residual = c.form == engine::ControllerForm::kResidual;
  onnx::ModelProto m = NewModel(
      p, "controller",
      std::string("jointlab feed-forward controller (") + (residual ? "residual" : "direct") +
          " form): u = " + (residual ? "r_k + " : "") +
          "a * (W_o tanh(W_h r_window / a + b_h) + b_o), a = " + Str(c.angle_scale) + " " + p.unit +
          "; r_window = r_k, r_k+s, ..., r_k+N4*s with s = " + std::to_string(p.stride) +
          " control periods of " + Str(p.period_s) + " s");
  Meta(m, "jointlab.control_period_s", Str(p.period_s));
  Meta(m, "jointlab.preview_samples", std::to_string(s.inputs));
  Meta(m, "jointlab.preview_stride", std::to_string(p.stride));
  Meta(m, "jointlab.model_step_s", Str(c.step));
  Meta(m, "jointlab.form", residual ? "residual" : "direct");
  Meta(m, "jointlab.angle_scale", Str(c.angle_scale));
  onnx::GraphProto* gp = m.mutable_graph();
  gp->set_name("jointlab_controller");
  Graph g(gp, p.precision);
  g.Input("r_window", s.inputs,
          "reference samples r_k, r_k+s, ..., r_k+N4*s in " + p.unit + " (s = preview stride)");
  const std::string a = g.Scalar("angle_scale", c.angle_scale);
  const std::string x = g.Node("Div", {"r_window", a}, "r_scaled");
  const std::string hid = g.Node("Tanh", {g.Dense("hidden", x, v.Wh, v.bh, "hidden_in")}, "hidden");
  const std::string out =
      g.Dense("output", hid, v.Wo, v.bo, residual ? "correction" : "u", c.angle_scale);
  if (residual) {
    const std::string r0 = g.Node("Slice",
                                  {"r_window", g.Int64s("r_k_start", {0}), g.Int64s("r_k_end", {1}),
                                   g.Int64s("r_k_axis", {1})},
                                  "r_k");
    g.Node("Add", {r0, out}, "u");
  }
  g.Output("u", 1, "the joint's command u_k in " + p.unit);
  auto f = Finish(m, "controller.onnx");
  if (!f.ok()) return f.status();
  return std::vector<ExportedFile>{std::move(*f)};
}

Result<std::vector<ExportedFile>> OnnxRknn(const engine::RknnModel& model, const Provenance& p) {
  const engine::RknnShape& s = model.shape;
  const engine::MlpView in(s.i(), model.theta.data() + s.OffsetI());
  std::vector<ExportedFile> files;

  {  // One RK4 step of eq. (4), u held over it.
    onnx::ModelProto m =
        NewModel(p, "rknn_step",
                 "jointlab RKNN, one step at " + Str(model.scaling.step) +
                     " s: y_k = a h(x_k), x_k+1 = x_k + RK4 of f(x, u_k / a), a = " +
                     Str(model.scaling.angle) + " " + p.unit +
                     "; start from the state model_init.onnx gives");
    Meta(m, "jointlab.step_s", Str(model.scaling.step));
    Meta(m, "jointlab.states", std::to_string(s.states));
    Meta(m, "jointlab.angle_scale", Str(model.scaling.angle));
    onnx::GraphProto* gp = m.mutable_graph();
    gp->set_name("jointlab_rknn_step");
    Graph g(gp, p.precision);
    g.Input("state", s.states, "model state x_k (scaled, no unit)");
    g.Input("u", 1, "input u_k in " + p.unit);
    RknnStep(g, model, "state", "u", "next_state", "y");
    g.Output("next_state", s.states, "model state x_k+1");
    g.Output("y", 1, "model output y_k = a h(x_k) in " + p.unit);
    auto file = Finish(m, "model.onnx");
    if (!file.ok()) return file.status();
    files.push_back(std::move(*file));
  }
  {  // The initial state x_0 = i(z), eq. (3).
    onnx::ModelProto m = NewModel(
        p, "rknn_init",
        "jointlab RKNN initial state x_0 = i(z / a), z = [u_k-N1 .. u_k-1, y_k-N2 .. y_k-1] in " +
            p.unit + "; then run model.onnx from sample k");
    Meta(m, "jointlab.n1", std::to_string(s.n1));
    Meta(m, "jointlab.n2", std::to_string(s.n2));
    onnx::GraphProto* gp = m.mutable_graph();
    gp->set_name("jointlab_rknn_init");
    Graph g(gp, p.precision);
    g.Input("z", s.n1 + s.n2,
            "the N1 inputs then the N2 outputs before the first step, oldest first, in " + p.unit);
    const std::string a = g.Scalar("angle_scale", model.scaling.angle);
    const std::string zs = g.Node("Div", {"z", a}, "z_scaled");
    const std::string hid =
        g.Node("Tanh", {g.Dense("i_hidden", zs, in.Wh, in.bh, "i_pre")}, "i_act");
    g.Dense("i_output", hid, in.Wo, in.bo, "state");
    g.Output("state", s.states, "model state x_0");
    auto file = Finish(m, "model_init.onnx");
    if (!file.ok()) return file.status();
    files.push_back(std::move(*file));
  }
  return files;
}

Result<std::vector<ExportedFile>> OnnxLinearRknn(const engine::LinearNeuralModel& model,
                                                 const Provenance& p) {
  const engine::RknnShape& s = model.neural.shape;
  const int n = model.linear.order, L = model.Lead();
  const bool net = model.neural_active;
  if (net && L < 2)
    return Status::Invalid("format",
                           "a linear_rknn model with a lead of 1 sample exports as C only (its "
                           "first correction needs the input after the lead)");
  const int S = 2 * n + (net ? s.states : 0);  // [u_k-1 .. u_k-n, y_lin_k-1 .. y_lin_k-n, x]
  const std::vector<double>& b = model.linear.b;
  const std::vector<double>& f = model.linear.f;
  const std::string layout = "[u_k-1 .. u_k-" + std::to_string(n) + ", y_lin_k-1 .. y_lin_k-" +
                             std::to_string(n) + (net ? ", x (the correction's RKNN state)" : "") +
                             "]";
  auto meta = [&](onnx::ModelProto& m) {
    Meta(m, "jointlab.step_s", Str(model.Step()));
    Meta(m, "jointlab.linear_order", std::to_string(n));
    Meta(m, "jointlab.lead", std::to_string(L));
    Meta(m, "jointlab.state_size", std::to_string(S));
    Meta(m, "jointlab.neural_active", net ? "true" : "false");
  };
  std::vector<ExportedFile> files;
  {  // One step: y_hat_k = y_lin_k + e_k from the state, then the state of k + 1.
    onnx::ModelProto m = NewModel(
        p, "linear_rknn_step",
        "jointlab linear + neural twin, one step at " + Str(model.Step()) +
            " s: y_hat_k = y_lin_k + e_scale h(x_k), y_lin the order " + std::to_string(n) +
            " output-error model, x the RKNN on du/dt / u_scale; state " + layout +
            "; start from the state model_init.onnx gives");
    meta(m);
    onnx::GraphProto* gp = m.mutable_graph();
    gp->set_name("jointlab_linear_rknn_step");
    Graph g(gp, p.precision);
    g.Input("state", S, "twin state " + layout + ", signals in " + p.unit);
    g.Input("u", 1, "input u_k in " + p.unit);
    const std::string in = g.Concat({"state", "u"}, "state_u");
    std::vector<double> lin(static_cast<size_t>(S + 1), 0.0),
        shift(static_cast<size_t>(S + 1) * 2 * n, 0.0);
    for (int i = 0; i < n; ++i) {
      lin[static_cast<size_t>(i)] = b[static_cast<size_t>(i)];
      lin[static_cast<size_t>(n + i)] = -f[static_cast<size_t>(i)];
    }
    auto at = [&](int row, int col) -> double& {
      return shift[static_cast<size_t>(row * 2 * n + col)];
    };
    at(S, 0) = 1.0;  // u_k becomes the newest past input
    for (int i = 1; i < n; ++i) {
      at(i - 1, i) = 1.0;          // u_k-i
      at(n + i - 1, n + i) = 1.0;  // y_lin_k-i
    }
    const std::string y_lin = g.Node("MatMul", {in, g.Constant("lin_w", {S + 1, 1}, lin)}, "y_lin");
    std::vector<double> newest(static_cast<size_t>(2 * n), 0.0);
    newest[static_cast<size_t>(n)] = 1.0;
    const std::string hist = g.Node(
        "Add",
        {g.Node("MatMul", {in, g.Constant("shift_w", {S + 1, 2 * n}, shift)}, "hist_shifted"),
         g.Node("Mul", {y_lin, g.Constant("newest_y_lin", {1, 2 * n}, newest)}, "hist_y_lin")},
        "next_history");
    if (net) {
      // The correction's input, the rate ((u_k - u_k-1) / step) / u_scale, its scale in f's
      // input weights.
      const std::string du = g.Node("Sub", {"u", g.Columns("state", 0, 1, "u_prev")}, "du");
      RknnStep(g, model.neural, g.Columns("state", 2 * n, S, "x"), du, "next_x", "e", model.e_scale,
               model.Step() * model.u_scale);
      g.Node("Add", {y_lin, "e"}, "y");
      g.Concat({hist, "next_x"}, "next_state");
    } else {
      g.Node("Identity", {y_lin}, "y");
      g.Node("Identity", {hist}, "next_state");
    }
    g.Output("next_state", S, "twin state of k + 1");
    g.Output("y", 1, "y_hat_k in " + p.unit);
    auto file = Finish(m, "model.onnx");
    if (!file.ok()) return file.status();
    files.push_back(std::move(*file));
  }
  {  // The state after the lead, from its measured u and y: linear maps and the RKNN's i(z).
    onnx::ModelProto m = NewModel(
        p, "linear_rknn_init",
        "jointlab linear + neural twin, the state after the first " + std::to_string(L) +
            " measured samples u, y (oldest first, in " + p.unit + "); then run model.onnx");
    meta(m);
    onnx::GraphProto* gp = m.mutable_graph();
    gp->set_name("jointlab_linear_rknn_init");
    Graph g(gp, p.precision);
    g.Input("u", L, "the first " + std::to_string(L) + " inputs, oldest first, in " + p.unit);
    g.Input("y", L, "the first " + std::to_string(L) + " outputs, oldest first, in " + p.unit);
    const std::string in = g.Concat({"u", "y"}, "u_y");
    // y_lin over the lead as a linear map of [u, y]: y_lin_k = y_k for k < n, then the recursion.
    const int W = 2 * L;
    std::vector<std::vector<double>> yl(static_cast<size_t>(L),
                                        std::vector<double>(static_cast<size_t>(W), 0.0));
    for (int k = 0; k < L; ++k) {
      if (k < n) {
        yl[static_cast<size_t>(k)][static_cast<size_t>(L + k)] = 1.0;
        continue;
      }
      for (int i = 1; i <= n; ++i)
        for (int c = 0; c < W; ++c)
          yl[static_cast<size_t>(k)][static_cast<size_t>(c)] -=
              f[static_cast<size_t>(i - 1)] *
              yl[static_cast<size_t>(k - i)][static_cast<size_t>(c)];
      for (int i = 1; i <= n; ++i)
        yl[static_cast<size_t>(k)][static_cast<size_t>(k - i)] += b[static_cast<size_t>(i - 1)];
    }
    auto columns = [&](int cols, auto fill) {  // a [W, cols] map, row-major
      std::vector<double> w(static_cast<size_t>(W * cols), 0.0);
      for (int c = 0; c < cols; ++c)
        for (int r = 0; r < W; ++r) w[static_cast<size_t>(r * cols + c)] = fill(r, c);
      return w;
    };
    const std::string hist =
        g.Node("MatMul",
               {in, g.Constant("history_w", {W, 2 * n},
                               columns(2 * n,
                                       [&](int r, int c) {
                                         return c < n ? (r == L - 1 - c ? 1.0 : 0.0)
                                                      : yl[static_cast<size_t>(L - 1 - (c - n))]
                                                          [static_cast<size_t>(r)];
                                       }))},
               "history");
    if (net) {
      const std::string du =
          g.Node("MatMul",
                 {in, g.Constant("du_w", {W, s.n1},
                                 columns(s.n1,
                                         [&](int r, int c) {
                                           const int j = L - s.n1 + c,
                                                     q = j > 0 ? j : 1;  // rate_0 = rate_1
                                           return r == q ? 1.0 : r == q - 1 ? -1.0 : 0.0;
                                         }))},
                 "du");
      const std::string ys = g.Node(
          "MatMul",
          {in,
           g.Constant(
               "y_w", {W, s.n2},
               columns(s.n2, [&](int r, int c) { return r == L + (L - s.n2 + c) ? 1.0 : 0.0; }))},
          "y_window");
      const std::string yls = g.Node(
          "MatMul",
          {in, g.Constant(
                   "y_lin_w", {W, s.n2},
                   columns(s.n2,
                           [&](int r, int c) {
                             return yl[static_cast<size_t>(L - s.n2 + c)][static_cast<size_t>(r)];
                           }))},
          "y_lin_window");
      const std::string res = g.Node("Sub", {ys, yls}, "residual");
      // z = [rates, residuals / e_scale] / a into i's first layer, the scales in its weights
      // (a scalar Div before a MatMul would become ONNX Runtime's float alpha).
      const engine::MlpView iv(s.i(), model.neural.theta.data() + s.OffsetI());
      const double a = model.neural.scaling.angle;
      auto part = [&](const std::string& name, int col0, int cols, double divisor) {
        std::vector<double> w(static_cast<size_t>(cols * s.hidden_i));
        for (int c = 0; c < cols; ++c)
          for (int r = 0; r < s.hidden_i; ++r)
            w[static_cast<size_t>(c * s.hidden_i + r)] = iv.Wh(r, col0 + c) / divisor;
        return g.Constant(name, {cols, s.hidden_i}, w);
      };
      const std::string rates = g.Node(
          "MatMul", {du, part("i_rate_w", 0, s.n1, model.Step() * model.u_scale * a)}, "i_rate");
      const std::string resid = g.Node(
          "MatMul", {res, part("i_residual_w", s.n1, s.n2, model.e_scale * a)}, "i_residual");
      const std::string pre = g.Node(
          "Add",
          {g.Node("Add", {rates, resid}, "i_mm"),
           g.Constant("i_hidden_b", {s.hidden_i}, {iv.bh.data(), iv.bh.data() + s.hidden_i})},
          "i_pre");
      const std::string hid = g.Node("Tanh", {pre}, "i_act");
      g.Dense("i_output", hid, iv.Wo, iv.bo, "x0");
      g.Concat({hist, "x0"}, "state");
    } else {
      g.Node("Identity", {hist}, "state");
    }
    g.Output("state", S, "twin state " + layout + " after the lead");
    auto file = Finish(m, "model_init.onnx");
    if (!file.ok()) return file.status();
    files.push_back(std::move(*file));
  }
  return files;
}

namespace {

// The grey-box joint model's arithmetic in a graph, column by column ([batch, 1] tensors), in
// the engine's order of operations.
class JointGraph {
 public:
  JointGraph(Graph& g, const engine::JointModel& m) : g_(g), nd_(m.drive_states) {
    const std::vector<double> a = m.ScaledCoefficients();
    for (size_t i = 0; i < a.size(); ++i) a_.push_back(g.Scalar("a" + std::to_string(i), a[i]));
    const double h = m.ScaledSubstep();
    half_s_ = g.Scalar("half_smoothing", 0.5 * a[13]);
    half_h_ = g.Scalar("half_h", 0.5 * h);
    h_ = g.Scalar("h", h);
    h6_ = g.Scalar("h_over_6", h / 6.0);
    two_ = g.Scalar("two", 2.0);
    one_ = g.Scalar("one", 1.0);
    substeps_ = m.substeps;
    gravity_ = m.gravity;
    if (gravity_) g_angle_ = g.Scalar("gravity_angle", m.GravityAngle());
    lost_motion_ = m.lost_motion;
    if (lost_motion_) lm_width_ = g.Scalar("lost_motion_half_width", a[12] + a[20]);
  }
  int States() const { return nd_ + 2; }

  // softplus(x) = max(x, 0) + log(1 + exp(-|x|)), finite for any x in float and double.
  std::string Softplus(const std::string& x, const std::string& o) {
    const std::string e = g_.Node(
        "Exp", {g_.Node("Neg", {g_.Node("Abs", {x}, o + "_abs")}, o + "_nabs")}, o + "_exp");
    return g_.Node("Add",
                   {g_.Node("Relu", {x}, o + "_relu"),
                    g_.Node("Log", {g_.Node("Add", {one_, e}, o + "_1pe")}, o + "_log")},
                   o);
  }
  // dx/dt at the state x [batch, States()] and input u [batch, 1] (scaled), as Concat.
  std::string Rhs(const std::string& x, const std::string& u, const std::string& o) {
    auto col = [&](int i, const char* n) { return g_.Columns(x, i, i + 1, o + "_" + n); };
    auto mul = [&](const std::string& a, const std::string& b, const std::string& n) {
      return g_.Node("Mul", {a, b}, o + "_" + n);
    };
    auto add = [&](const std::string& a, const std::string& b, const std::string& n) {
      return g_.Node("Add", {a, b}, o + "_" + n);
    };
    auto sub = [&](const std::string& a, const std::string& b, const std::string& n) {
      return g_.Node("Sub", {a, b}, o + "_" + n);
    };
    const std::string p = col(0, "p"), v = col(1, "v"), q = col(nd_, "q"), w = col(nd_ + 1, "w");
    const std::string z = nd_ == 3 ? col(2, "z") : "";
    const std::string e = sub(u, q, "e"), gap = sub(p, q, "g");
    const std::string a1 = g_.Node("Div", {sub(gap, a_[12], "gb"), a_[13]}, o + "_a1");
    const std::string a2 =
        g_.Node("Div", {sub(g_.Node("Neg", {gap}, o + "_ng"), a_[12], "ngb"), a_[13]}, o + "_a2");
    const std::string dz =
        mul(half_s_, sub(Softplus(a1, o + "_sp1"), Softplus(a2, o + "_sp2"), "spd"), "dz");
    std::string tau = add(mul(a_[10], dz, "kd"), mul(a_[11], sub(v, w, "vw"), "cvw"),
                          lost_motion_ ? "tau0" : "tau");
    if (lost_motion_) {  // the stiffening beyond the wider dead zone
      const std::string c1 = g_.Node("Div", {sub(gap, lm_width_, "gb2"), a_[13]}, o + "_c1");
      const std::string c2 = g_.Node(
          "Div", {sub(g_.Node("Neg", {gap}, o + "_ng2"), lm_width_, "ngb2"), a_[13]}, o + "_c2");
      const std::string dz2 =
          mul(half_s_, sub(Softplus(c1, o + "_sq1"), Softplus(c2, o + "_sq2"), "sqd"), "dz2");
      tau = add(tau, mul(a_[19], dz2, "k2d"), "tau");
    }
    auto row = [&](int base, const std::string& n) {
      std::string acc = mul(a_[static_cast<size_t>(base)], v, n + "0");
      if (nd_ == 3) acc = add(acc, mul(a_[static_cast<size_t>(base + 1)], z, n + "1"), n + "s1");
      acc = add(acc, mul(a_[static_cast<size_t>(base + 2)], e, n + "2"), n + "s2");
      acc = add(acc, mul(a_[static_cast<size_t>(base + 3)], gap, n + "3"), n + "s3");
      return add(acc, mul(a_[static_cast<size_t>(base + 4)], tau, n + "4"), n + "s4");
    };
    const std::string dv = row(0, "dv");
    const std::string fr =
        mul(a_[14], g_.Node("Tanh", {g_.Node("Div", {w, a_[16]}, o + "_we")}, o + "_th"), "fr");
    std::string dw = sub(sub(tau, fr, "tf"), mul(a_[15], w, "rw"), gravity_ ? "dw0" : "dw");
    if (gravity_) {
      const std::string th = mul(q, g_angle_, "gth");
      const std::string load = add(mul(a_[17], g_.Node("Sin", {th}, o + "_sin"), "gs"),
                                   mul(a_[18], g_.Node("Cos", {th}, o + "_cos"), "gc"), "load");
      dw = sub(dw, load, "dw");
    }
    std::vector<std::string> parts = {v, dv};
    if (nd_ == 3) parts.push_back(row(5, "dzr"));
    parts.push_back(w);
    parts.push_back(dw);
    return g_.Concat(parts, o);
  }
  // One model step: `substeps` RK4 steps with u held.
  std::string Advance(const std::string& x0, const std::string& u, const std::string& o) {
    std::string x = x0;
    for (int j = 0; j < substeps_; ++j) {
      const std::string t = o + "_s" + std::to_string(j);
      const std::string k1 = Rhs(x, u, t + "k1");
      const std::string k2 =
          Rhs(g_.Node("Add", {x, g_.Node("Mul", {half_h_, k1}, t + "m1")}, t + "x2"), u, t + "k2");
      const std::string k3 =
          Rhs(g_.Node("Add", {x, g_.Node("Mul", {half_h_, k2}, t + "m2")}, t + "x3"), u, t + "k3");
      const std::string k4 =
          Rhs(g_.Node("Add", {x, g_.Node("Mul", {h_, k3}, t + "m3")}, t + "x4"), u, t + "k4");
      std::string sum = g_.Node("Add", {k1, g_.Node("Mul", {two_, k2}, t + "2k2")}, t + "s12");
      sum = g_.Node("Add", {sum, g_.Node("Mul", {two_, k3}, t + "2k3")}, t + "s123");
      sum = g_.Node("Add", {sum, k4}, t + "s1234");
      x = g_.Node("Add", {x, g_.Node("Mul", {h6_, sum}, t + "inc")},
                  j + 1 == substeps_ ? o : t + "x");
    }
    return x;
  }

 private:
  Graph& g_;
  int nd_;
  int substeps_ = 1;
  bool gravity_ = false;
  bool lost_motion_ = false;
  std::vector<std::string> a_;
  std::string half_s_, half_h_, h_, h6_, two_, one_, g_angle_, lm_width_;
};

}  // namespace

Result<std::vector<ExportedFile>> OnnxJoint(const engine::JointModel& model, const Provenance& p) {
  std::vector<ExportedFile> files;
  const int S = model.StateCount();
  const std::string layout = model.drive_states == 3 ? "[p, v, z, q, w]" : "[p, v, q, w]";
  {  // One model step.
    onnx::ModelProto m = NewModel(p, "joint_step",
                                  "jointlab grey-box joint model, one step at " + Str(model.step) +
                                      " s (" + std::to_string(model.substeps) +
                                      " RK4 substeps, u held): y_k = a q_k, state " + layout +
                                      " scaled by a = " + Str(model.angle_scale) + " " + p.unit +
                                      "; start from the state model_init.onnx gives");
    Meta(m, "jointlab.step_s", Str(model.step));
    Meta(m, "jointlab.states", std::to_string(S));
    Meta(m, "jointlab.lead", "2");
    onnx::GraphProto* gp = m.mutable_graph();
    gp->set_name("jointlab_joint_step");
    Graph g(gp, p.precision);
    JointGraph j(g, model);
    g.Input("state", S, "model state " + layout + " at sample k (scaled)");
    g.Input("u", 1, "input u_k in " + p.unit);
    const std::string inv = g.Scalar("inv_scale", 1.0 / model.angle_scale);
    const std::string scale = g.Scalar("scale", model.angle_scale);
    g.Node("Mul", {g.Columns("state", model.drive_states, model.drive_states + 1, "q_k"), scale},
           "y");
    j.Advance("state", g.Node("Mul", {"u", inv}, "u_scaled"), "next_state");
    g.Output("next_state", S, "model state at sample k + 1");
    g.Output("y", 1, "model output y_k = a q_k in " + p.unit);
    auto file = Finish(m, "model.onnx");
    if (!file.ok()) return file.status();
    files.push_back(std::move(*file));
  }
  {  // The state after the first two samples.
    onnx::ModelProto m = NewModel(
        p, "joint_init",
        "jointlab grey-box joint model: the state at sample 2 from u_0, u_1 and y_0, y_1 in " +
            p.unit + " (p = q = y_0, v = w = the slope, then two steps); then run model.onnx");
    Meta(m, "jointlab.lead", "2");
    onnx::GraphProto* gp = m.mutable_graph();
    gp->set_name("jointlab_joint_init");
    Graph g(gp, p.precision);
    JointGraph j(g, model);
    g.Input("u", 2, "u_0, u_1 in " + p.unit);
    g.Input("y", 2, "y_0, y_1 in " + p.unit);
    const std::string inv = g.Scalar("inv_scale", 1.0 / model.angle_scale);
    const std::string slope_factor = g.Scalar("slope_factor", model.time_scale / model.step);
    const std::string y0raw = g.Columns("y", 0, 1, "y0raw"), y1raw = g.Columns("y", 1, 2, "y1raw");
    const std::string y0 = g.Node("Mul", {y0raw, inv}, "y0");
    const std::string slope = g.Node(
        "Mul", {g.Node("Mul", {g.Node("Sub", {y1raw, y0raw}, "dy"), inv}, "dys"), slope_factor},
        "slope");
    std::vector<std::string> parts = {y0, slope};
    if (model.drive_states == 3) parts.push_back(g.Node("Sub", {y0, y0}, "z0"));
    parts.push_back(y0);
    parts.push_back(slope);
    const std::string x0 = g.Concat(parts, "x0");
    const std::string u0 = g.Node("Mul", {g.Columns("u", 0, 1, "u0raw"), inv}, "u0");
    const std::string u1 = g.Node("Mul", {g.Columns("u", 1, 2, "u1raw"), inv}, "u1");
    j.Advance(j.Advance(x0, u0, "x1"), u1, "state");
    g.Output("state", S, "model state " + layout + " at sample 2 (scaled)");
    auto file = Finish(m, "model_init.onnx");
    if (!file.ok()) return file.status();
    files.push_back(std::move(*file));
  }
  return files;
}

}  // namespace jointlab::deploy::internal
