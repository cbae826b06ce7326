// The rule a record's time column keeps, whatever brought it (a CSV, JSON or MAT-file upload):
// uniform samples, each within 1% of the step of its place on the grid. A logger's
// single-precision stamps jitter about their grid by far less (EMPS: 3.2e-8 s at 1 ms).
#pragma once

#include <cmath>
#include <cstddef>
#include <vector>

namespace jointlab {

/// The step a time column gives by itself, s: its mean spacing (t.back() - t.front()) / (n - 1);
/// 0 for fewer than two samples. Not positive when t does not increase overall.
inline double MeanTimeStep(const double* t, size_t n) {
  if (n < 2) return 0.0;
  return (t[n - 1] - t[0]) / static_cast<double>(n - 1);
}
/// The same for a vector.
inline double MeanTimeStep(const std::vector<double>& t) {
  return MeanTimeStep(t.data(), t.size());
}

/// True when every t[k] lies within 1% of `dt` (s, > 0) of t[0] + k * dt; otherwise false, with
/// the zero-based index of the first sample that does not in `bad`.
inline bool OnUniformTimeGrid(const double* t, size_t n, double dt, size_t& bad) {
  for (size_t k = 0; k < n; ++k) {
    const double expect = t[0] + static_cast<double>(k) * dt;
    if (!(std::fabs(t[k] - expect) <= 0.01 * dt)) {
      bad = k;
      return false;
    }
  }
  return true;
}
/// The same for a vector.
inline bool OnUniformTimeGrid(const std::vector<double>& t, double dt, size_t& bad) {
  return OnUniformTimeGrid(t.data(), t.size(), dt, bad);
}

}  // namespace jointlab
