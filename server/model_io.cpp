#include "model_io.h"

#include <climits>
#include <stdexcept>

namespace jointlab::server {

using nlohmann::json;

namespace {

// An integer field of a stored model: a JSON integer within int's range (a number such as 1e46
// or 2.5 is refused, never converted).
int IntOf(const json& v) {
  if (!v.is_number_integer() || v.get<int64_t>() < INT_MIN || v.get<int64_t>() > INT_MAX)
    throw std::invalid_argument(v.dump().substr(0, 40) + " is not an integer");
  return static_cast<int>(v.get<int64_t>());
}

}  // namespace

ModelOutput ControllerToOutput(const engine::ControllerModel& c, Unit unit, double control_period) {
  ModelOutput o;
  o.kind = "controller";
  o.structure = {{"preview", c.preview},
                 {"hidden", c.hidden},
                 {"form", c.form == engine::ControllerForm::kResidual ? "residual" : "direct"},
                 {"layout", "MLP [W_h (column-major, hidden x (preview+1)), b_h, W_o, b_o]"}};
  // angle_rad keeps its name for stored models; it is in `unit` (rad for the paper's joint).
  o.scaling = {{"angle_rad", c.angle_scale},
               {"step_s", c.step},
               {"unit", UnitName(unit)},
               {"control_period_s", control_period},
               {"max_correction", c.max_correction},
               {"max_rate_per_s", c.max_rate}};
  o.weights.assign(c.theta.data(), c.theta.data() + c.theta.size());
  return o;
}

ModelOutput JointToOutput(const engine::JointModel& m, Unit unit) {
  ModelOutput o;
  o.kind = "joint";
  json physical = json::object();
  for (const auto& [name, v] : m.Physical()) physical[name] = v;
  o.structure = {
      {"drive_states", m.drive_states},
      {"substeps", m.substeps},
      {"parameters", engine::JointModel::ParameterNames(m.drive_states, m.gravity, m.lost_motion)},
      {"physical", physical},
      {"gravity", m.gravity},
      {"lost_motion", m.lost_motion},
      {"form", std::string("grey-box joint: linear drive on u - q, spring and damper "
                           "through a smooth dead zone on the gap") +
                   (m.lost_motion ? ", the spring stiffening beyond a wider one (lost "
                                    "motion)"
                                  : "") +
                   ", arm with Coulomb and viscous friction" +
                   (m.gravity ? " and a gravity load a sin(angle) + b cos(angle) of "
                                "the absolute angle"
                              : "")}};
  o.scaling = {{"unit", UnitName(unit)},
               {"angle_scale", m.angle_scale},
               {"step_s", m.step},
               {"time_scale_s", m.time_scale}};
  if (m.gravity) o.scaling["radians_per_unit"] = m.radians_per_unit;
  o.weights.assign(m.theta.data(), m.theta.data() + m.theta.size());
  return o;
}

Result<engine::JointModel> JointFromOutput(const ModelOutput& m, Unit& unit) {
  if (m.kind != "joint") return Status::Invalid("kind", "is '" + m.kind + "', not a joint model");
  engine::JointModel j;
  try {
    if (!ParseUnit(m.scaling.at("unit").get<std::string>(), unit))
      return Status::Invalid("scaling.unit", "is not one of rad, deg, m, mm");
    j.drive_states = IntOf(m.structure.at("drive_states"));
    j.substeps = IntOf(m.structure.at("substeps"));
    j.angle_scale = m.scaling.at("angle_scale").get<double>();
    j.step = m.scaling.at("step_s").get<double>();
    j.time_scale = m.scaling.at("time_scale_s").get<double>();
    // Models stored before the gravity term have none.
    j.gravity = m.structure.value("gravity", false);
    if (j.gravity) j.radians_per_unit = m.scaling.at("radians_per_unit").get<double>();
    // ... and before the lost motion none of it.
    j.lost_motion = m.structure.value("lost_motion", false);
  } catch (const std::exception& e) {  // json::exception or a field IntOf refused
    return Status::Invalid("structure", std::string("malformed joint model: ") + e.what());
  }
  j.theta = Eigen::Map<const Eigen::VectorXd>(m.weights.data(),
                                              static_cast<Eigen::Index>(m.weights.size()));
  JL_RETURN_IF_ERROR(j.Validate());
  return j;
}

ModelOutput RknnToOutput(const engine::RknnModel& m) {
  ModelOutput o;
  o.kind = "rknn";
  o.structure = {
      {"states", m.shape.states},
      {"hidden", {{"f", m.shape.hidden_f}, {"h", m.shape.hidden_h}, {"i", m.shape.hidden_i}}},
      {"n1", m.shape.n1},
      {"n2", m.shape.n2},
      {"layout", "[i, f, h]; each MLP [W_h (column-major), b_h, W_o (column-major), b_o]"}};
  o.scaling = {{"angle_rad", m.scaling.angle},
               {"step_s", m.scaling.step},
               {"time_scale_s", m.scaling.time_scale}};
  o.weights.assign(m.theta.data(), m.theta.data() + m.theta.size());
  return o;
}

ModelOutput LinearNeuralToOutput(const engine::LinearNeuralModel& m, Unit unit) {
  ModelOutput o = RknnToOutput(m.neural);
  o.kind = "linear_rknn";
  o.structure["linear"] = {{"order", m.linear.order},
                           {"b", m.linear.b},
                           {"f", m.linear.f},
                           {"form", "yhat_k = sum b_i u_(k-i) - sum f_i yhat_(k-i)"}};
  o.structure["neural_active"] = m.neural_active;
  o.structure["form"] = "yhat = y_lin + e_scale * rknn(du/dt / u_scale)";
  o.scaling = {{"unit", UnitName(unit)},
               {"u_scale", m.u_scale},
               {"e_scale", m.e_scale},
               {"step_s", m.neural.scaling.step},
               {"time_scale_s", m.neural.scaling.time_scale}};
  return o;
}

Result<engine::RknnModel> RknnFromOutput(const ModelOutput& m) {
  if (m.kind != "rknn") return Status::Invalid("kind", "is '" + m.kind + "', not an RKNN model");
  engine::RknnModel r;
  try {
    r.shape.states = IntOf(m.structure.at("states"));
    r.shape.hidden_f = IntOf(m.structure.at("hidden").at("f"));
    r.shape.hidden_h = IntOf(m.structure.at("hidden").at("h"));
    r.shape.hidden_i = IntOf(m.structure.at("hidden").at("i"));
    r.shape.n1 = IntOf(m.structure.at("n1"));
    r.shape.n2 = IntOf(m.structure.at("n2"));
    r.scaling.angle = m.scaling.at("angle_rad").get<double>();
    r.scaling.step = m.scaling.at("step_s").get<double>();
    r.scaling.time_scale = m.scaling.at("time_scale_s").get<double>();
  } catch (const std::exception& e) {  // json::exception or a field IntOf refused
    return Status::Invalid("structure", std::string("malformed RKNN model: ") + e.what());
  }
  JL_RETURN_IF_ERROR(r.shape.Validate().WithFieldPrefix("structure"));
  JL_RETURN_IF_ERROR(r.scaling.Validate().WithFieldPrefix("scaling"));
  if (static_cast<int>(m.weights.size()) != r.shape.ParameterCount())
    return Status::Invalid("weights", "has " + std::to_string(m.weights.size()) +
                                          " values; the structure needs " +
                                          std::to_string(r.shape.ParameterCount()));
  r.theta = Eigen::Map<const Eigen::VectorXd>(m.weights.data(),
                                              static_cast<Eigen::Index>(m.weights.size()));
  return r;
}

Result<engine::TrainingModel> TrainingModelFromOutput(const ModelOutput& m, Unit& unit) {
  if (m.kind == "rknn") {
    unit = Unit::kRad;
    auto r = RknnFromOutput(m);
    if (!r.ok()) return r.status();
    return engine::TrainingModel(std::move(*r));
  }
  if (m.kind == "joint") {
    auto j = JointFromOutput(m, unit);
    if (!j.ok()) return j.status();
    return engine::TrainingModel(std::move(*j));
  }
  if (m.kind != "linear_rknn")
    return Status::Invalid("kind", "is '" + m.kind +
                                       "': a controller is trained through an rknn, a "
                                       "linear_rknn or a joint model");
  engine::LinearNeuralModel ln;
  // The neural part is stored as an RKNN document with the linear fields beside it.
  ModelOutput neural = m;
  neural.kind = "rknn";
  try {
    if (!ParseUnit(m.scaling.at("unit").get<std::string>(), unit))
      return Status::Invalid("scaling.unit", "is not one of rad, deg, m, mm");
    ln.u_scale = m.scaling.at("u_scale").get<double>();
    ln.e_scale = m.scaling.at("e_scale").get<double>();
    ln.neural_active = m.structure.at("neural_active").get<bool>();
    const json& lin = m.structure.at("linear");
    ln.linear.order = IntOf(lin.at("order"));
    ln.linear.b = lin.at("b").get<std::vector<double>>();
    ln.linear.f = lin.at("f").get<std::vector<double>>();
    ln.linear.dt = m.scaling.at("step_s").get<double>();
    neural.scaling = {{"angle_rad", 1.0},
                      {"step_s", ln.linear.dt},
                      {"time_scale_s", m.scaling.at("time_scale_s").get<double>()}};
  } catch (const std::exception& e) {  // json::exception or a field IntOf refused
    return Status::Invalid("structure", std::string("malformed linear_rknn model: ") + e.what());
  }
  JL_RETURN_IF_ERROR(ln.linear.Validate().WithFieldPrefix("structure.linear"));
  for (auto [name, v] : {std::pair{"scaling.u_scale", ln.u_scale}, {"scaling.e_scale", ln.e_scale}})
    if (!(v > 0.0) || !std::isfinite(v)) return Status::Invalid(name, "must be finite and > 0");
  auto r = RknnFromOutput(neural);
  if (!r.ok()) return r.status();
  ln.neural = std::move(*r);
  return engine::TrainingModel(std::move(ln));
}

Result<engine::ControllerModel> ControllerFromOutput(const ModelOutput& m) {
  if (m.kind != "controller")
    return Status::Invalid("kind", "is '" + m.kind + "', not a controller model");
  engine::ControllerModel c;
  try {
    c.preview = IntOf(m.structure.at("preview"));
    c.hidden = IntOf(m.structure.at("hidden"));
    const std::string form = m.structure.at("form").get<std::string>();
    if (form != "residual" && form != "direct")
      return Status::Invalid("structure.form", "must be residual or direct");
    c.form =
        form == "residual" ? engine::ControllerForm::kResidual : engine::ControllerForm::kDirect;
    c.angle_scale = m.scaling.at("angle_rad").get<double>();
    c.step = m.scaling.at("step_s").get<double>();
    // Bounds came with the optimal-input training; older documents have none.
    c.max_correction = m.scaling.value("max_correction", 0.0);
    c.max_rate = m.scaling.value("max_rate_per_s", 0.0);
  } catch (const std::exception& e) {  // json::exception or a field IntOf refused
    return Status::Invalid("structure", std::string("malformed controller model: ") + e.what());
  }
  if (c.preview < 1 || c.preview > 1000 || c.hidden < 1 || c.hidden > 512)
    return Status::Invalid("structure", "preview or hidden out of range");
  if (!(c.angle_scale > 0) || !(c.step > 0)) return Status::Invalid("scaling", "must be positive");
  if (!(c.max_correction >= 0) || !std::isfinite(c.max_correction))
    return Status::Invalid("scaling.max_correction", "must be finite and >= 0");
  if (!(c.max_rate >= 0) || !std::isfinite(c.max_rate))
    return Status::Invalid("scaling.max_rate_per_s", "must be finite and >= 0");
  if (static_cast<int>(m.weights.size()) != c.Shape().ParameterCount())
    return Status::Invalid("weights", "has " + std::to_string(m.weights.size()) +
                                          " values; the structure needs " +
                                          std::to_string(c.Shape().ParameterCount()));
  c.theta = Eigen::Map<const Eigen::VectorXd>(m.weights.data(),
                                              static_cast<Eigen::Index>(m.weights.size()));
  return c;
}

json ModelToJson(const ModelOutput& m) {
  return {{"id", m.id},
          {"kind", m.kind},
          {"structure", m.structure},
          {"scaling", m.scaling},
          {"weights", m.weights}};
}

Result<ModelOutput> ModelFromJson(const json& j) {
  ModelOutput m;
  try {
    m.id = j.value("id", "");
    m.kind = j.at("kind").get<std::string>();
    m.structure = j.at("structure");
    m.scaling = j.at("scaling");
    m.weights = j.at("weights").get<std::vector<double>>();
  } catch (const json::exception& e) {
    return Status::Invalid("", std::string("not a jointlab model document: ") + e.what());
  }
  for (double w : m.weights)
    if (!std::isfinite(w)) return Status::Invalid("weights", "must be finite numbers");
  return m;
}

}  // namespace jointlab::server
