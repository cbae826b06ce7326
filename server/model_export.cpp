#include "model_export.h"

#include <variant>

namespace jointlab::server {

Result<deploy::Export> ExportStoredModel(const ModelOutput& m, const ModelExportRequest& r) {
  deploy::ExportOptions o;
  o.format = r.format;
  o.precision = r.precision;
  o.control_period_s = r.control_period_s;
  o.job_id = r.job_id;
  o.model_id = m.id;
  o.c_prefix = r.c_prefix;
  if (m.kind == "controller") {
    auto c = ControllerFromOutput(m);
    if (!c.ok()) return c.status();
    // Controllers stored since exports exist record their unit and loop period.
    if (m.scaling.is_object()) {
      const auto unit = m.scaling.find("unit");
      if (unit != m.scaling.end() && unit->is_string()) o.unit = unit->get<std::string>();
      const auto period = m.scaling.find("control_period_s");
      if (o.control_period_s == 0 && period != m.scaling.end() && period->is_number())
        o.control_period_s = period->get<double>();
    }
    return deploy::ExportController(*c, o);
  }
  if (m.kind == "rknn") {
    auto n = RknnFromOutput(m);
    if (!n.ok()) return n.status();
    return deploy::ExportRknn(*n, o);
  }
  if (m.kind == "linear_rknn") {
    Unit unit = Unit::kRad;
    auto t = TrainingModelFromOutput(m, unit);
    if (!t.ok()) return t.status();
    o.unit = UnitName(unit);
    return deploy::ExportLinearRknn(std::get<engine::LinearNeuralModel>(*t), o);
  }
  if (m.kind == "joint") {
    Unit unit = Unit::kRad;
    auto j = JointFromOutput(m, unit);
    if (!j.ok()) return j.status();
    o.unit = UnitName(unit);
    return deploy::ExportJoint(*j, o);
  }
  return Status::Invalid("kind", "is '" + m.kind +
                                     "': controller, rknn, linear_rknn and joint models can be "
                                     "exported");
}

std::string ExportDownloadName(const ModelOutput& m, const ModelExportRequest& r,
                               const deploy::Export& e) {
  std::string id;
  for (char ch : m.id)  // a header-safe name whatever the id holds
    if (std::isalnum(static_cast<unsigned char>(ch)) || ch == '-' || ch == '_') id += ch;
  const std::string kind = m.kind == "controller" ? "controller" : "model";
  const std::string base = (r.c_prefix.empty() ? kind : r.c_prefix) + (id.empty() ? "" : "-" + id);
  if (e.files.size() == 1) {
    const std::string& n = e.files[0].name;
    const size_t dot = n.rfind('.');
    return base + (r.precision == deploy::Precision::kFloat ? "-float" : "") +
           (dot == std::string::npos ? "" : n.substr(dot));
  }
  return base + "-" + deploy::FormatName(r.format) + "-" + deploy::PrecisionName(r.precision) +
         ".tar";
}

}  // namespace jointlab::server
