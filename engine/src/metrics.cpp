#include "jointlab/engine/metrics.h"

#include <algorithm>
#include <cmath>

namespace jointlab::engine {

SampleWindow WindowOf(double from, double to, double dt, size_t n) {
  auto idx = [&](double t) -> size_t {
    if (!(t > 0.0)) return 0;
    const double s = std::ceil(t / dt - 1e-9);
    if (s >= static_cast<double>(n)) return n;
    return static_cast<size_t>(s);
  };
  SampleWindow w{idx(from), idx(to)};
  if (w.end < w.begin) w.end = w.begin;
  return w;
}

ErrorStats ErrorOver(const std::vector<double>& a, const std::vector<double>& b, SampleWindow w) {
  ErrorStats s;
  const size_t end = std::min({w.end, a.size(), b.size()});
  double sq = 0.0;
  for (size_t k = w.begin; k < end; ++k) {
    const double e = std::fabs(a[k] - b[k]);
    ++s.samples;
    if (!std::isfinite(e)) {
      if (s.nonfinite++ == 0) s.first_nonfinite = k;
      continue;
    }
    s.max_deg = std::max(s.max_deg, e);
    sq += e * e;
  }
  if (s.nonfinite > 0) {
    s.max_deg = s.rms_deg = std::nan("");
    return s;
  }
  s.max_deg *= kRadToDeg;
  s.rms_deg = s.samples ? std::sqrt(sq / static_cast<double>(s.samples)) * kRadToDeg : 0.0;
  return s;
}

double HalfPeakToPeakDeg(const std::vector<double>& v, SampleWindow w) {
  const size_t end = std::min(w.end, v.size());
  if (w.begin >= end) return 0.0;
  for (size_t k = w.begin; k < end; ++k)
    if (!std::isfinite(v[k])) return std::nan("");
  const auto [lo, hi] = std::minmax_element(v.begin() + static_cast<long>(w.begin),
                                            v.begin() + static_cast<long>(end));
  return 0.5 * (*hi - *lo) * kRadToDeg;
}

double FitPercent(const std::vector<double>& y, const std::vector<double>& yhat, SampleWindow w) {
  const size_t end = std::min({w.end, y.size(), yhat.size()});
  if (w.begin >= end) return 0.0;
  double mean = 0.0;
  for (size_t k = w.begin; k < end; ++k) mean += y[k];
  mean /= static_cast<double>(end - w.begin);
  double num = 0.0, den = 0.0;
  for (size_t k = w.begin; k < end; ++k) {
    num += (y[k] - yhat[k]) * (y[k] - yhat[k]);
    den += (y[k] - mean) * (y[k] - mean);
  }
  if (!std::isfinite(num) || !std::isfinite(den)) return std::nan("");
  if (den <= 0.0) return 0.0;
  return 100.0 * (1.0 - std::sqrt(num / den));
}

}  // namespace jointlab::engine
