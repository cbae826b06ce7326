// The deploy room's entry points: options, checks, and the dispatch to the emitters.
#include <cmath>
#include <cstring>
#include <sstream>

#include "emit.h"
#include "jointlab/engine/version.h"

namespace jointlab::deploy {

bool ParseFormat(const std::string& s, Format& f) {
  if (s == "onnx")
    f = Format::kOnnx;
  else if (s == "c")
    f = Format::kC;
  else
    return false;
  return true;
}

bool ParsePrecision(const std::string& s, Precision& p) {
  if (s == "double" || s == "float64")
    p = Precision::kDouble;
  else if (s == "float" || s == "float32")
    p = Precision::kFloat;
  else
    return false;
  return true;
}

const char* FormatName(Format f) {
  return f == Format::kOnnx ? "onnx" : "c";
}
const char* PrecisionName(Precision p) {
  return p == Precision::kDouble ? "double" : "float";
}

Status ExportOptions::Validate() const {
  if (!std::isfinite(control_period_s) || control_period_s < 0)
    return Status::Invalid("control_period_s",
                           "must be a finite number of seconds > 0 (or 0: "
                           "the model step)");
  if (unit.empty() || unit.size() > 16)
    return Status::Invalid("unit", "must be a unit name of 1 to 16 characters");
  for (const std::string* s : {&unit, &job_id, &model_id})
    for (char ch : *s)
      if (static_cast<unsigned char>(ch) < 0x20 || ch == '*' || ch == '/' || ch == '\\' ||
          ch == '"')
        return Status::Invalid(s == &unit     ? "unit"
                               : s == &job_id ? "job_id"
                                              : "model_id",
                               "holds a character that cannot go into a C comment or string");
  if (!c_prefix.empty()) {
    bool ok = c_prefix.size() <= 32 && c_prefix[0] >= 'a' && c_prefix[0] <= 'z';
    for (char ch : c_prefix)
      ok = ok && ((ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') || ch == '_');
    if (!ok)
      return Status::Invalid("c_prefix",
                             "must be a lowercase C name: a letter, then letters, "
                             "digits or _, at most 32 characters");
    if (format != Format::kC) return Status::Invalid("c_prefix", "applies to C exports only");
  }
  return Status::Ok();
}

namespace {

std::string Seconds(double s) {
  std::ostringstream o;
  o << s << " s";
  return o.str();
}

internal::Provenance ProvenanceOf(const ExportOptions& o, double period, int stride) {
  internal::Provenance p;
  p.version = engine::Versions().jointlab;
  p.job_id = o.job_id;
  p.model_id = o.model_id;
  p.unit = o.unit;
  p.period_s = period;
  p.stride = stride;
  p.precision = o.precision;
  p.c_prefix = o.c_prefix;
  return p;
}

// An RKNN that can be written: shape, scaling and finite weights that fit them; `at` names it
// in the field ("model", "model.neural").
Status CheckRknn(const engine::RknnModel& m, const std::string& at) {
  JL_RETURN_IF_ERROR(m.shape.Validate().WithFieldPrefix(at + ".shape"));
  JL_RETURN_IF_ERROR(m.scaling.Validate().WithFieldPrefix(at + ".scaling"));
  if (m.theta.size() != m.shape.ParameterCount())
    return Status::Invalid(at + ".theta", "has " + std::to_string(m.theta.size()) +
                                              " weights; the shape needs " +
                                              std::to_string(m.shape.ParameterCount()));
  for (Eigen::Index i = 0; i < m.theta.size(); ++i)
    if (!std::isfinite(m.theta[i])) return Status::Invalid(at + ".theta", "must be finite");
  return Status::Ok();
}

// `e` with the files of `format`: C (which cannot fail) or ONNX (checked, so it can).
template <typename Model, typename CFiles, typename OnnxFiles>
Result<Export> WithFiles(Export e, Format format, const Model& m, const internal::Provenance& p,
                         CFiles c_files, OnnxFiles onnx_files) {
  if (format == Format::kC) {
    e.files = c_files(m, p);
    return e;
  }
  auto f = onnx_files(m, p);
  if (!f.ok()) return f.status();
  e.files = std::move(*f);
  return e;
}

// A twin's files: it runs at its own step `step` (s), which a control period, when given, must
// equal.
template <typename Model, typename CFiles, typename OnnxFiles>
Result<Export> AtOwnStep(const Model& m, const ExportOptions& o, double step, CFiles c_files,
                         OnnxFiles onnx_files) {
  if (o.control_period_s > 0 && std::abs(o.control_period_s - step) > 1e-9 * step)
    return Status::Invalid("control_period_s", "the model runs at its own step, " + Seconds(step));
  Export e;
  e.period_s = step;
  return WithFiles(std::move(e), o.format, m, ProvenanceOf(o, step, 1), c_files, onnx_files);
}

}  // namespace

Result<Export> ExportController(const engine::ControllerModel& c, const ExportOptions& o) {
  JL_RETURN_IF_ERROR(o.Validate());
  JL_RETURN_IF_ERROR(c.Validate().WithFieldPrefix("model"));
  const double period = o.control_period_s > 0 ? o.control_period_s : c.step;
  // The window reads r at the model step; the loop gives r at its period: a whole number of
  // periods per step, or the window would need interpolated samples.
  const double ratio = c.step / period;
  const double stride = std::round(ratio);
  if (stride < 1 || std::abs(ratio - stride) > 1e-9 * ratio || stride * c.preview > 1e7)
    return Status::Invalid("control_period_s",
                           "the controller's preview step " + Seconds(c.step) +
                               " is not a whole number (1 or more) of control periods of " +
                               Seconds(period));
  const internal::Provenance p = ProvenanceOf(o, period, static_cast<int>(stride));
  Export e;
  e.preview_samples = c.preview + 1;
  e.preview_stride = p.stride;
  e.period_s = period;
  return WithFiles(std::move(e), o.format, c, p, internal::CController, internal::OnnxController);
}

Result<Export> ExportRknn(const engine::RknnModel& m, const ExportOptions& o) {
  JL_RETURN_IF_ERROR(o.Validate());
  JL_RETURN_IF_ERROR(CheckRknn(m, "model"));
  return AtOwnStep(m, o, m.scaling.step, internal::CRknn, internal::OnnxRknn);
}

Result<Export> ExportLinearRknn(const engine::LinearNeuralModel& m, const ExportOptions& o) {
  JL_RETURN_IF_ERROR(o.Validate());
  JL_RETURN_IF_ERROR(m.linear.Validate().WithFieldPrefix("model.linear"));
  if (m.neural_active) {
    JL_RETURN_IF_ERROR(CheckRknn(m.neural, "model.neural"));
    for (auto [name, v] : {std::pair{"model.u_scale", m.u_scale}, {"model.e_scale", m.e_scale}})
      if (!(v > 0.0) || !std::isfinite(v)) return Status::Invalid(name, "must be finite and > 0");
    if (std::abs(m.neural.scaling.step - m.linear.dt) > 1e-12 * m.linear.dt)
      return Status::Invalid("model.neural.scaling", "runs at another step than the linear part");
  }
  return AtOwnStep(m, o, m.linear.dt, internal::CLinearRknn, internal::OnnxLinearRknn);
}

Result<Export> ExportJoint(const engine::JointModel& m, const ExportOptions& o) {
  JL_RETURN_IF_ERROR(o.Validate());
  JL_RETURN_IF_ERROR(m.Validate().WithFieldPrefix("model"));
  return AtOwnStep(m, o, m.step, internal::CJoint, internal::OnnxJoint);
}

std::string TarArchive(const std::vector<ExportedFile>& files, int64_t mtime) {
  std::string out;
  auto octal = [](char* field, size_t width, uint64_t v) {  // width - 1 digits and a NUL
    for (size_t i = width - 1; i-- > 0;) {
      field[i] = static_cast<char>('0' + (v & 7u));
      v >>= 3;
    }
    field[width - 1] = '\0';
  };
  for (const ExportedFile& f : files) {
    char h[512];
    std::memset(h, 0, sizeof h);
    std::memcpy(h, f.name.data(), std::min<size_t>(f.name.size(), 99));
    octal(h + 100, 8, 0644);                                           // mode
    octal(h + 108, 8, 0);                                              // uid
    octal(h + 116, 8, 0);                                              // gid
    octal(h + 124, 12, f.bytes.size());                                // size
    octal(h + 136, 12, static_cast<uint64_t>(mtime < 0 ? 0 : mtime));  // mtime
    h[156] = '0';                                                      // a regular file
    std::memcpy(h + 257, "ustar", 6);                                  // magic with its NUL
    std::memcpy(h + 263, "00", 2);                                     // version
    std::memcpy(h + 265, "jointlab", 8);                               // uname
    std::memcpy(h + 297, "jointlab", 8);                               // gname
    std::memset(h + 148, ' ', 8);  // the checksum counts as spaces
    unsigned sum = 0;
    for (unsigned char ch : h) sum += ch;
    octal(h + 148, 7, sum);  // six digits, a NUL, then the space already there
    out.append(h, sizeof h);
    out += f.bytes;
    out.append((512 - f.bytes.size() % 512) % 512, '\0');
  }
  out.append(1024, '\0');  // two zero blocks end the archive
  return out;
}

}  // namespace jointlab::deploy
