// PlotSpec::Validate: every field checked, the status names the field at fault.
#include <algorithm>
#include <cmath>
#include <string>

#include "jointlab/render/plot.h"

namespace jointlab::render {
namespace {

constexpr int kMinSize = 64;
constexpr int kMaxSize = 4096;
constexpr size_t kMaxPanels = 16;
constexpr size_t kMaxPointsPerSeries = 10'000'000;

std::string Indexed(const std::string& name, size_t i) {
  return name + "[" + std::to_string(i) + "]";
}

Status CheckRange(const AxisRange& r, bool log, const std::string& field) {
  if (!std::isfinite(r.lo)) return Status::Invalid(field + ".lo", "must be finite");
  if (!std::isfinite(r.hi)) return Status::Invalid(field + ".hi", "must be finite");
  if (!(r.lo < r.hi)) return Status::Invalid(field + ".hi", "must be greater than lo");
  if (!std::isfinite(r.hi - r.lo)) return Status::Invalid(field, "must span a finite width");
  if (r.hi - r.lo <= 1e-9 * std::max(std::fabs(r.lo), std::fabs(r.hi))) {
    return Status::Invalid(field + ".hi", "must exceed lo by more than 1e-9 of their magnitude");
  }
  if (log && !(r.lo > 0.0)) return Status::Invalid(field + ".lo", "must be > 0 with log_y");
  return Status::Ok();
}

Status CheckPanel(const Panel& p) {
  if (p.x_range) JL_RETURN_IF_ERROR(CheckRange(*p.x_range, false, "x_range"));
  if (p.y_range) JL_RETURN_IF_ERROR(CheckRange(*p.y_range, p.log_y, "y_range"));
  bool any_finite_y = false;
  bool any_positive_y = false;
  for (size_t i = 0; i < p.series.size(); ++i) {
    const Series& s = p.series[i];
    const std::string f = Indexed("series", i);
    if (s.y.size() != s.x.size()) {
      return Status::Invalid(f + ".y", "must have as many values as x (x has " +
                                           std::to_string(s.x.size()) + ", y has " +
                                           std::to_string(s.y.size()) + ")");
    }
    if (s.x.size() > kMaxPointsPerSeries) {
      return Status::Invalid(
          f + ".x", "must have at most " + std::to_string(kMaxPointsPerSeries) + " values");
    }
    if (!(s.width_px > 0.0f && s.width_px <= 20.0f)) {
      return Status::Invalid(f + ".width_px", "must be in (0, 20]");
    }
    for (size_t k = 0; k < s.y.size(); ++k) {
      if (std::isfinite(s.y[k]) && std::isfinite(s.x[k])) {
        any_finite_y = true;
        if (s.y[k] > 0.0) any_positive_y = true;
      }
    }
  }
  if (p.log_y && any_finite_y && !any_positive_y) {
    return Status::Invalid("log_y", "needs positive y values, the series have none");
  }
  for (size_t i = 0; i < p.bands.size(); ++i) {
    const Band& b = p.bands[i];
    const std::string f = Indexed("bands", i);
    if (!std::isfinite(b.x0)) return Status::Invalid(f + ".x0", "must be finite");
    if (!std::isfinite(b.x1)) return Status::Invalid(f + ".x1", "must be finite");
    if (!(b.x0 < b.x1)) return Status::Invalid(f + ".x1", "must be greater than x0");
  }
  return Status::Ok();
}

}  // namespace

Status PlotSpec::Validate() const {
  const std::string size_msg =
      "must be in " + std::to_string(kMinSize) + ".." + std::to_string(kMaxSize);
  if (width < kMinSize || width > kMaxSize) {
    return Status::Invalid("width", size_msg + " (got " + std::to_string(width) + ")");
  }
  if (height < kMinSize || height > kMaxSize) {
    return Status::Invalid("height", size_msg + " (got " + std::to_string(height) + ")");
  }
  if (panels.empty()) return Status::Invalid("panels", "must have at least one panel");
  if (panels.size() > kMaxPanels) {
    return Status::Invalid("panels", "must have at most " + std::to_string(kMaxPanels) + " panels");
  }
  for (size_t i = 0; i < panels.size(); ++i) {
    JL_RETURN_IF_ERROR(CheckPanel(panels[i]).WithFieldPrefix(Indexed("panels", i)));
  }
  return Status::Ok();
}

}  // namespace jointlab::render
