#include "jointlab/engine/reference.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace jointlab::engine {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

bool Finite(double v) {
  return std::isfinite(v);
}

Status FiniteField(const char* name, double v) {
  if (!Finite(v)) return Status::Invalid(name, "must be a finite number");
  return Status::Ok();
}

}  // namespace

uint64_t SplitMix64::Next() {
  uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

double SplitMix64::Uniform() {
  return static_cast<double>(Next() >> 11) * 0x1.0p-53;
}

double SplitMix64::Normal() {
  double u1 = Uniform();
  while (u1 <= 0.0) u1 = Uniform();
  const double u2 = Uniform();
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * kPi * u2);
}

Status ReferenceSpec::Validate() const {
  JL_RETURN_IF_ERROR(FiniteField("offset_deg", offset_deg));
  if (kind != ReferenceKind::kSamples) {
    if (!Finite(duration) || duration <= 0.0)
      return Status::Invalid("duration", "must be > 0 (seconds)");
    if (duration > 3600.0) return Status::Invalid("duration", "must be <= 3600 s");
  }
  switch (kind) {
    case ReferenceKind::kSine:
      JL_RETURN_IF_ERROR(FiniteField("amplitude_deg", amplitude_deg));
      JL_RETURN_IF_ERROR(FiniteField("phase_deg", phase_deg));
      if (!Finite(frequency_hz) || frequency_hz < 0.0)
        return Status::Invalid("frequency_hz", "must be >= 0 (Hz)");
      break;
    case ReferenceKind::kMultisine:
      if (components.empty())
        return Status::Invalid("components", "must hold at least one component");
      if (components.size() > 1000) return Status::Invalid("components", "at most 1000 components");
      for (size_t i = 0; i < components.size(); ++i) {
        const std::string p = "components[" + std::to_string(i) + "]";
        const SineComponent& c = components[i];
        if (!Finite(c.amplitude_deg))
          return Status::Invalid(p + ".amplitude_deg", "must be a finite number");
        if (!Finite(c.phase_deg))
          return Status::Invalid(p + ".phase_deg", "must be a finite number");
        if (!Finite(c.frequency_hz) || c.frequency_hz < 0.0)
          return Status::Invalid(p + ".frequency_hz", "must be >= 0 (Hz)");
      }
      break;
    case ReferenceKind::kChirp:
      JL_RETURN_IF_ERROR(FiniteField("amplitude_deg", amplitude_deg));
      if (!Finite(f0_hz) || f0_hz < 0.0) return Status::Invalid("f0_hz", "must be >= 0 (Hz)");
      if (!Finite(f1_hz) || f1_hz < 0.0) return Status::Invalid("f1_hz", "must be >= 0 (Hz)");
      break;
    case ReferenceKind::kRandom:
      if (!Finite(amplitude_deg) || amplitude_deg < 0.0)
        return Status::Invalid("amplitude_deg", "must be >= 0 (deg)");
      if (!Finite(bandwidth_hz) || bandwidth_hz <= 0.0)
        return Status::Invalid("bandwidth_hz", "must be > 0 (Hz)");
      if (tones < 1 || tones > 256) return Status::Invalid("tones", "must be an integer in 1..256");
      if (!Finite(fade_in) || fade_in < 0.0)
        return Status::Invalid("fade_in", "must be >= 0 (seconds)");
      break;
    case ReferenceKind::kSamples:
      if (!Finite(dt) || dt <= 0.0) return Status::Invalid("dt", "must be > 0 (seconds)");
      if (values.empty()) return Status::Invalid("values", "must hold at least one sample");
      for (size_t i = 0; i < values.size(); ++i)
        if (!Finite(values[i]))
          return Status::Invalid("values[" + std::to_string(i) + "]", "must be a finite number");
      break;
  }
  return Status::Ok();
}

std::vector<double> ResampleLinear(const std::vector<double>& v, double dt_in, double dt_out) {
  if (v.empty()) return {};
  if (std::fabs(dt_in - dt_out) <= 1e-12 * dt_out) return v;
  const double span = static_cast<double>(v.size() - 1) * dt_in;
  const size_t n = static_cast<size_t>(std::floor(span / dt_out + 1e-9)) + 1;
  std::vector<double> out(n);
  for (size_t k = 0; k < n; ++k) {
    const double s = static_cast<double>(k) * dt_out / dt_in;
    size_t i = static_cast<size_t>(std::floor(s));
    if (i >= v.size() - 1) {
      out[k] = v.back();
      continue;
    }
    const double a = s - static_cast<double>(i);
    out[k] = (1.0 - a) * v[i] + a * v[i + 1];
  }
  return out;
}

// One case per reference kind (long on purpose: each is a few lines of its formula).
Result<std::vector<double>> SampleReference(const ReferenceSpec& spec, double period) {
  JL_RETURN_IF_ERROR(spec.Validate());
  if (!Finite(period) || period <= 0.0) return Status::Invalid("period", "must be > 0");
  const double offset = spec.offset_deg * kDeg;
  if (spec.kind == ReferenceKind::kSamples) {
    // n samples at dt cover n*dt seconds; sample k at t = k*period interpolates linearly.
    std::vector<double> out;
    const size_t n = static_cast<size_t>(
        std::llround(static_cast<double>(spec.values.size()) * spec.dt / period));
    if (n == 0) return Status::Invalid("values", "cover less than one control period");
    out.resize(n);
    for (size_t k = 0; k < n; ++k) {
      const double s = static_cast<double>(k) * period / spec.dt;
      size_t i = static_cast<size_t>(std::floor(s + 1e-9));
      double v;
      if (i + 1 >= spec.values.size()) {
        v = spec.values.back();
      } else {
        const double a = std::max(0.0, s - static_cast<double>(i));
        v = (1.0 - a) * spec.values[i] + a * spec.values[i + 1];
      }
      out[k] = v + offset;
    }
    return out;
  }
  const size_t n = static_cast<size_t>(std::llround(spec.duration / period));
  if (n == 0) return Status::Invalid("duration", "is shorter than one control period");
  if (n > 50'000'000) return Status::Invalid("duration", "gives more than 5e7 samples");
  std::vector<double> out(n);
  const double T = spec.duration;
  switch (spec.kind) {
    case ReferenceKind::kSine: {
      const double A = spec.amplitude_deg * kDeg, w = 2.0 * kPi * spec.frequency_hz,
                   ph = spec.phase_deg * kDeg;
      for (size_t k = 0; k < n; ++k)
        out[k] = A * std::sin(w * static_cast<double>(k) * period + ph);
      break;
    }
    case ReferenceKind::kMultisine:
      for (size_t k = 0; k < n; ++k) {
        const double t = static_cast<double>(k) * period;
        double s = 0.0;
        for (const SineComponent& c : spec.components)
          s += c.amplitude_deg * kDeg *
               std::sin(2.0 * kPi * c.frequency_hz * t + c.phase_deg * kDeg);
        out[k] = s;
      }
      break;
    case ReferenceKind::kChirp: {
      const double A = spec.amplitude_deg * kDeg;
      for (size_t k = 0; k < n; ++k) {
        const double t = static_cast<double>(k) * period;
        out[k] = A * std::sin(2.0 * kPi *
                              (spec.f0_hz * t + (spec.f1_hz - spec.f0_hz) * t * t / (2.0 * T)));
      }
      break;
    }
    case ReferenceKind::kRandom: {
      SplitMix64 rng(spec.seed);
      const int m = spec.tones;
      std::vector<double> f(m), a(m), ph(m);
      const double fmin = spec.bandwidth_hz / m;
      for (int i = 0; i < m; ++i) {
        f[i] = fmin + (spec.bandwidth_hz - fmin) * rng.Uniform();
        ph[i] = 2.0 * kPi * rng.Uniform();
        a[i] = rng.Normal() / std::max(1.0, f[i] / fmin);  // more weight on slow tones
      }
      double peak = 0.0;
      for (size_t k = 0; k < n; ++k) {
        const double t = static_cast<double>(k) * period;
        double s = 0.0;
        for (int i = 0; i < m; ++i) s += a[i] * std::sin(2.0 * kPi * f[i] * t + ph[i]);
        if (spec.fade_in > 0.0 && t < spec.fade_in)
          s *= 0.5 - 0.5 * std::cos(kPi * t / spec.fade_in);
        out[k] = s;
        peak = std::max(peak, std::fabs(s));
      }
      const double scale = peak > 0.0 ? spec.amplitude_deg * kDeg / peak : 0.0;
      for (double& v : out) v *= scale;
      break;
    }
    case ReferenceKind::kSamples:
      break;
  }
  for (double& v : out) v += offset;
  return out;
}

}  // namespace jointlab::engine
