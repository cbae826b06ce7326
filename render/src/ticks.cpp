// Nice linear ticks (1, 2, 5 x 10^k), decade ticks, tick label text.
#include "jointlab/render/ticks.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

namespace jointlab::render {
namespace {

// 10^k, exact for |k| <= 22 (and correctly rounded for negative k in that range).
double Pow10(int k) {
  if (k < -300 || k > 300) return std::pow(10.0, k);
  double p = 1.0;
  const int n = k < 0 ? -k : k;
  for (int i = 0; i < n; ++i) p *= 10.0;
  return k < 0 ? 1.0 / p : p;
}

// m * i * 10^e as the nearest double to the exact decimal.
double Scaled(double i_times_m, int e) {
  return e >= 0 ? i_times_m * Pow10(e) : i_times_m / Pow10(-e);
}

struct StepChoice {
  double m = 0.0;  // mantissa 1, 2 or 5
  int e = 0;       // decimal exponent
  double step() const { return Scaled(m, e); }
};

// First and last index i of multiples i*step inside [lo, hi] (with a relative tolerance).
void IndexRange(double lo, double hi, double step, double* first, double* last) {
  *first = std::ceil(lo / step - 1e-9);
  *last = std::floor(hi / step + 1e-9);
}

bool ChooseStep(double lo, double hi, int target_count, StepChoice* out) {
  if (!std::isfinite(lo) || !std::isfinite(hi) || !(lo < hi)) return false;
  const int target = target_count < 1 ? 1 : target_count;
  const double span = hi - lo;
  if (!std::isfinite(span) || span <= 0.0) return false;
  const double raw = span / target;
  const int k = static_cast<int>(std::floor(std::log10(raw)));
  static constexpr double kMantissas[] = {1.0, 2.0, 5.0};
  bool found = false;
  double best_err = 0.0;
  for (int e = k - 1; e <= k + 1; ++e) {
    for (double m : kMantissas) {
      const StepChoice c{m, e};
      const double s = c.step();
      if (!(s > 0.0) || !std::isfinite(s)) continue;
      double first = 0.0, last = 0.0;
      IndexRange(lo, hi, s, &first, &last);
      const double count = last - first + 1.0;
      // Fewer than two ticks do not show a scale: only if nothing else is possible.
      const double err = std::fabs(count - target) + (count < 2.0 ? 1000.0 : 0.0);
      // Ties go to the smaller step (candidates come in ascending order).
      if (!found || err < best_err) {
        best_err = err;
        *out = c;
        found = true;
      }
    }
  }
  return found;
}

// Smallest number of decimals (0..15) that writes `v` (> 0) to within 1e-6 relative.
int DecimalsFor(double v) {
  for (int d = 0; d < 15; ++d) {
    const double scaled = v * Pow10(d);
    if (std::fabs(scaled - std::round(scaled)) <= 1e-6 * scaled) return d;
  }
  return 15;
}

// "2.50e-06" -> "2.5e-6", "1.0e+07" -> "1e7".
std::string TidyScientific(const std::string& s) {
  const size_t epos = s.find_first_of("eE");
  if (epos == std::string::npos) return s;
  std::string mant = s.substr(0, epos);
  if (mant.find('.') != std::string::npos) {
    while (!mant.empty() && mant.back() == '0') mant.pop_back();
    if (!mant.empty() && mant.back() == '.') mant.pop_back();
  }
  const int exp = std::atoi(s.c_str() + epos + 1);
  return mant + "e" + std::to_string(exp);
}

std::string Superscript(int k) {
  static const char* const kDigits[] = {"\u2070", "\u00b9", "\u00b2", "\u00b3", "\u2074",
                                        "\u2075", "\u2076", "\u2077", "\u2078", "\u2079"};
  std::string out;
  if (k < 0) out += "\u207b";
  const std::string digits = std::to_string(k < 0 ? -k : k);
  for (char c : digits) out += kDigits[c - '0'];
  return out;
}

}  // namespace

double NiceStep(double lo, double hi, int target_count) {
  StepChoice c;
  if (!ChooseStep(lo, hi, target_count, &c)) return 0.0;
  return c.step();
}

std::vector<double> NiceTicks(double lo, double hi, int target_count) {
  std::vector<double> ticks;
  StepChoice c;
  if (!ChooseStep(lo, hi, target_count, &c)) return ticks;
  double first = 0.0, last = 0.0;
  IndexRange(lo, hi, c.step(), &first, &last);
  if (!(last >= first) || last - first > 10000.0) return ticks;
  // Counted, not `i += 1` on the double: past 2^53 that would not advance.
  const int n = static_cast<int>(last - first);
  for (int k = 0; k <= n; ++k) {
    const double v = Scaled((first + k) * c.m, c.e) + 0.0;
    if (ticks.empty() || v > ticks.back()) ticks.push_back(v);
  }
  return ticks;
}

std::string FormatTick(double value, double step) {
  if (std::isnan(value)) return "nan";
  if (std::isinf(value)) return value > 0 ? "inf" : "-inf";
  const double av = std::fabs(value);
  if (!(step > 0.0) || !std::isfinite(step)) step = av > 0.0 ? av : 1.0;
  if (av < step * 1e-9) return "0";
  char buf[64];
  if (av >= 1e6 || step < 1e-4) {
    const int ev = static_cast<int>(std::floor(std::log10(av) + 1e-9));
    const int es = static_cast<int>(std::floor(std::log10(step) + 1e-9));
    int d = ev - es;
    if (d < 0) d = 0;
    if (d > 12) d = 12;
    std::snprintf(buf, sizeof buf, "%.*e", d, value);
    return TidyScientific(buf);
  }
  std::snprintf(buf, sizeof buf, "%.*f", DecimalsFor(step), value);
  return buf;
}

std::vector<double> LogTicks(double lo, double hi, int target_count) {
  std::vector<double> ticks;
  if (!std::isfinite(lo) || !std::isfinite(hi) || !(lo > 0.0) || !(lo < hi)) return ticks;
  const int target = target_count < 2 ? 2 : target_count;
  const int k0 = static_cast<int>(std::ceil(std::log10(lo) - 1e-9));
  const int k1 = static_cast<int>(std::floor(std::log10(hi) + 1e-9));
  const int n = k1 - k0 + 1;
  if (n >= 2) {
    // The smallest stride (in decades) whose multiples give at most `target` ticks, but at
    // least two; exponents are multiples of the stride so that the labels look regular.
    auto count = [k0, k1](int stride) {
      const int first = static_cast<int>(std::ceil(static_cast<double>(k0) / stride));
      const int last = static_cast<int>(std::floor(static_cast<double>(k1) / stride));
      return last - first + 1;
    };
    int stride = 1;
    while (count(stride) > target) {
      if (count(stride + 1) < 2) break;
      ++stride;
    }
    for (int k = k0; k <= k1; ++k) {
      if (((k % stride) + stride) % stride == 0) ticks.push_back(Pow10(k));
    }
    return ticks;
  }
  static constexpr double kMantissas[] = {1.0, 2.0, 5.0};
  for (int k = k0 - 1; k <= k1; ++k) {
    for (double m : kMantissas) {
      const double v = Scaled(m, k);
      if (v >= lo * (1.0 - 1e-9) && v <= hi * (1.0 + 1e-9)) ticks.push_back(v);
    }
  }
  if (ticks.size() >= 2) return ticks;
  return NiceTicks(lo, hi, target);
}

std::string FormatLogTick(double value) {
  if (!(value > 0.0) || !std::isfinite(value)) return FormatTick(value, 1.0);
  const int k = static_cast<int>(std::lround(std::log10(value)));
  if (std::fabs(value - Pow10(k)) <= 1e-9 * value) return "10" + Superscript(k);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.3g", value);
  return TidyScientific(buf);
}

}  // namespace jointlab::render
