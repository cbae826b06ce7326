// Error figures of a tracking or identification run, in degrees. A figure over samples of
// which any is NaN or infinite is NaN: a non-finite sample never vanishes from a maximum, and
// NaN fails every comparison a guard or a threshold makes.
#pragma once

#include <cmath>
#include <cstddef>
#include <vector>

namespace jointlab::engine {

/// Max and RMS of |a - b| over a window of samples, degrees; `samples` is 0 for an empty window.
/// Both are NaN when any sample of the window is not finite (`nonfinite` > 0).
struct ErrorStats {
  double max_deg = 0.0;
  double rms_deg = 0.0;
  size_t samples = 0;
  size_t nonfinite = 0;        ///< samples where a - b is NaN or infinite
  size_t first_nonfinite = 0;  ///< index of the first of them (when nonfinite > 0)
};

/// max(m, e) that keeps a NaN: once either is NaN, the result is NaN.
inline double MaxKeepNan(double m, double e) {
  return (std::isnan(m) || std::isnan(e)) ? std::nan("") : (e > m ? e : m);
}

/// Index range [begin, end) of the samples k with t_k = k*dt in [from, to), clamped to n.
struct SampleWindow {
  size_t begin = 0;
  size_t end = 0;
};
SampleWindow WindowOf(double from, double to, double dt, size_t n);

/// Error statistics of a - b (both radians) over samples [w.begin, w.end).
ErrorStats ErrorOver(const std::vector<double>& a, const std::vector<double>& b, SampleWindow w);

/// Half the peak-to-peak of `v` over the window, degrees; NaN if a sample is not finite.
double HalfPeakToPeakDeg(const std::vector<double>& v, SampleWindow w);

/// 100 * (1 - ||y - yhat|| / ||y - mean(y)||) over the window (the "fit percent"); NaN if a
/// sample is not finite.
double FitPercent(const std::vector<double>& y, const std::vector<double>& yhat, SampleWindow w);

/// The period of `r` on samples [from, n), in samples (fractional: 0.6 Hz at 1 ms is 1666.67):
/// the smallest lag of at least `min_lag` samples over which r repeats to 1e-4 of its range
/// (linear interpolation between samples). 0 when r is constant or not finite, or does not
/// repeat within (n - from) / 1.5 samples (a random reference, or a single shot).
double PeriodOf(const std::vector<double>& r, size_t from, size_t min_lag);

/// How much the error e = a - b changes from one period to the next: max over k in
/// [from, n - period) of |e(k + period) - e(k)|, degrees (e interpolated linearly at a
/// fractional lag). Zero for an error that is periodic with the reference; NaN when
/// period <= 0, no sample is compared, or one is not finite.
double PeriodChangeMaxDeg(const std::vector<double>& a, const std::vector<double>& b, size_t from,
                          double period);

/// Radians to degrees.
constexpr double kRadToDeg = 57.29577951308232;

}  // namespace jointlab::engine
