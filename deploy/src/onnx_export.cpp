// ONNX graphs of the controller and of the RKNN, written with the protobuf classes of Debian's
// onnx package (onnx-ml.proto) and checked by its checker before they leave.
#include <onnx/checker.h>
#include <onnx/onnx_pb.h>

#include <cstring>
#include <initializer_list>
#include <sstream>

#include "emit.h"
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
  const double* th = model.theta.data();
  const engine::MlpView f(s.f(), th + s.OffsetF());
  const engine::MlpView h(s.h(), th + s.OffsetH());
  const engine::MlpView in(s.i(), th + s.OffsetI());
  const double hs = model.scaling.ScaledStep();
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
    const std::string a = g.Scalar("angle_scale", model.scaling.angle);
    const std::string us = g.Node("Div", {"u", a}, "u_scaled");
    // f's first layer split: W_x on the state, the last column w_u on the input.
    Eigen::MatrixXd wx = f.Wh.leftCols(s.states), wu = f.Wh.rightCols(1);  // nf x nx, nf x 1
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
    auto F = [&](const std::string& x) {
      const std::string q = std::to_string(++stage);
      const std::string pre =
          g.Node("Add", {g.Node("MatMul", {x, wxn}, "f_mm" + q), base}, "f_pre" + q);
      const std::string act = g.Node("Tanh", {pre}, "f_act" + q);
      std::vector<double> wot(static_cast<size_t>(s.hidden_f * s.states));
      for (int c = 0; c < s.hidden_f; ++c)
        for (int r = 0; r < s.states; ++r) wot[static_cast<size_t>(c * s.states + r)] = f.Wo(r, c);
      if (stage == 1) {
        g.Constant("f_out_w", {s.hidden_f, s.states}, wot);
        g.Constant("f_out_b", {s.states}, {f.bo.data(), f.bo.data() + s.states});
      }
      return g.Node("Add", {g.Node("MatMul", {act, "f_out_w"}, "f_out_mm" + q), "f_out_b"},
                    "k" + q);
    };
    const std::string half = g.Scalar("half_step", 0.5 * hs), full = g.Scalar("step", hs);
    const std::string w1 = g.Scalar("w_outer", hs / 6.0), w2 = g.Scalar("w_inner", hs / 3.0);
    const std::string k1 = F("state");
    const std::string k2 = F(g.Node("Add", {"state", g.Node("Mul", {half, k1}, "d2")}, "s2"));
    const std::string k3 = F(g.Node("Add", {"state", g.Node("Mul", {half, k2}, "d3")}, "s3"));
    const std::string k4 = F(g.Node("Add", {"state", g.Node("Mul", {full, k3}, "d4")}, "s4"));
    std::string acc = g.Node("Mul", {w1, k1}, "acc1");
    acc = g.Node("Add", {acc, g.Node("Mul", {w2, k2}, "w_k2")}, "acc2");
    acc = g.Node("Add", {acc, g.Node("Mul", {w2, k3}, "w_k3")}, "acc3");
    acc = g.Node("Add", {acc, g.Node("Mul", {w1, k4}, "w_k4")}, "acc4");
    g.Node("Add", {"state", acc}, "next_state");
    const std::string hid =
        g.Node("Tanh", {g.Dense("h_hidden", "state", h.Wh, h.bh, "h_pre")}, "h_act");
    g.Dense("h_output", hid, h.Wo, h.bo, "y", model.scaling.angle);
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

}  // namespace jointlab::deploy::internal
