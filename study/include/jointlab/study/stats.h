// Statistics of a metric over the seeds of one configuration: mean, standard deviation (n - 1),
// extremes and a two-sided interval of the mean from Student's t distribution.
#pragma once

#include <vector>

namespace jointlab::study {

/// A sample's summary. With n = 0 every figure is NaN; with n = 1 std and the interval are NaN.
struct Summary {
  int n = 0;        ///< finite values summarised
  double mean = 0;  ///< arithmetic mean
  double std = 0;   ///< sample standard deviation (divides by n - 1)
  double min = 0, max = 0;
  double ci_low = 0, ci_high = 0;  ///< mean -+ t(0.975, n - 1) std / sqrt(n): the 95 % interval
};

/// Summarises the finite values of `x` (NaN and infinities are left out of every figure).
Summary Summarize(const std::vector<double>& x, double confidence = 0.95);

/// The regularised incomplete beta function I_x(a, b), for a, b > 0 and 0 <= x <= 1.
double IncompleteBeta(double a, double b, double x);

/// P(T <= t) for Student's t with `df` > 0 degrees of freedom.
double StudentTCdf(double t, double df);

/// The quantile of Student's t: the t with StudentTCdf(t, df) = p, 0 < p < 1 (to 1e-12).
double StudentTQuantile(double p, double df);

}  // namespace jointlab::study
