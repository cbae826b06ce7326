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

double PeriodOf(const std::vector<double>& r, size_t from, size_t min_lag) {
  const size_t n = r.size();
  if (from >= n) return 0.0;
  double lo = r[from], hi = r[from];
  for (size_t k = from; k < n; ++k) {
    if (!std::isfinite(r[k])) return 0.0;
    lo = std::min(lo, r[k]);
    hi = std::max(hi, r[k]);
  }
  const double range = hi - lo;
  if (!(range > 0.0)) return 0.0;
  const double tol = 1e-3 * range;
  const size_t max_lag = static_cast<size_t>(static_cast<double>(n - from) / 1.5);
  for (size_t p = std::max<size_t>(min_lag, 1); p <= max_lag && from + p + 1 < n; ++p) {
    // r(k + p + d) = r(k) for some d in [0, 1]: |r(k + p) - r(k)| within one sample's step.
    bool near = true;
    double ms = 0.0, ss = 0.0;
    for (size_t k = from; k + p + 1 < n; ++k) {
      const double m = r[k + p] - r[k], step = r[k + p + 1] - r[k + p];
      if (std::fabs(m) > std::fabs(step) + tol) {
        near = false;
        break;
      }
      ms += m * step;
      ss += step * step;
    }
    if (!near) continue;
    const double d = ss > 0.0 ? std::clamp(-ms / ss, 0.0, 1.0) : 0.0;
    bool repeats = true;
    for (size_t k = from; k + p + 1 < n && repeats; ++k)
      repeats = std::fabs(r[k + p] + d * (r[k + p + 1] - r[k + p]) - r[k]) <= tol;
    if (repeats) return static_cast<double>(p) + d;
  }
  return 0.0;
}

double PeriodChangeMaxDeg(const std::vector<double>& a, const std::vector<double>& b, size_t from,
                          double period) {
  const size_t n = std::min(a.size(), b.size());
  if (!(period > 0.0)) return std::nan("");
  const auto p = static_cast<size_t>(period);
  const double d = period - static_cast<double>(p);
  double worst = 0.0;
  size_t compared = 0;
  for (size_t k = from; k + p + (d > 0.0 ? 1 : 0) < n; ++k) {
    const double e0 = a[k] - b[k];
    const double e1 = a[k + p] - b[k + p];
    const double later = d > 0.0 ? e1 + d * ((a[k + p + 1] - b[k + p + 1]) - e1) : e1;
    worst = MaxKeepNan(worst, std::fabs(later - e0));
    ++compared;
  }
  return compared == 0 ? std::nan("") : worst * kRadToDeg;
}

}  // namespace jointlab::engine
