// Reference trajectories r(t) for the arm angle, sampled once per control period. Values are
// radians; fields ending in _deg are degrees.
#pragma once

#include <cstdint>
#include <vector>

#include "jointlab/status.h"

namespace jointlab::engine {

/// What kind of reference a ReferenceSpec describes.
enum class ReferenceKind { kSine, kMultisine, kChirp, kRandom, kSamples };

/// One sinusoid of a multisine.
struct SineComponent {
  double amplitude_deg = 0.52;  ///< deg
  double frequency_hz = 1.0;    ///< Hz, >= 0
  double phase_deg = 0.0;       ///< deg
};

/// A reference: its kind and the fields of that kind (the others are ignored).
struct ReferenceSpec {
  ReferenceKind kind = ReferenceKind::kSine;
  double duration = 3.5;    ///< s; samples k = 0 .. round(duration/period)-1 (not for `samples`)
  double offset_deg = 0.0;  ///< constant added to every sample, deg

  // sine: A sin(2 pi f t + phase)
  double amplitude_deg = 0.52;  ///< sine/chirp amplitude, random peak amplitude, deg
  double frequency_hz = 1.0;    ///< sine frequency, Hz
  double phase_deg = 0.0;       ///< sine phase, deg

  // multisine: the sum of its components
  std::vector<SineComponent> components;

  // chirp: A sin(2 pi (f0 t + (f1 - f0) t^2 / (2 T))), a linear sweep over the duration T
  double f0_hz = 0.5;  ///< chirp start frequency, Hz
  double f1_hz = 2.0;  ///< chirp end frequency, Hz

  // random: smooth, band-limited; a sum of `tones` sinusoids with seeded random frequencies in
  // [bandwidth/tones, bandwidth] and phases, scaled so that max |r| = amplitude_deg
  double bandwidth_hz = 2.0;  ///< highest frequency, Hz
  int tones = 16;             ///< number of sinusoids, 1..256
  uint64_t seed = 1;          ///< same seed, same samples
  double fade_in = 0.0;       ///< raised-cosine fade-in from 0, s (random only)

  // samples: explicit values (rad) at spacing dt, resampled linearly to the control period
  double dt = 1e-3;            ///< s
  std::vector<double> values;  ///< rad

  /// Checks the fields of the kind; the status names the field ("amplitude_deg").
  Status Validate() const;
};

/// Samples r_k = r(k * period) in radians. `samples` references cover n*dt seconds.
Result<std::vector<double>> SampleReference(const ReferenceSpec& spec, double period);

/// Deterministic random numbers (splitmix64), the same on every platform.
class SplitMix64 {
 public:
  explicit SplitMix64(uint64_t seed) : state_(seed) {}
  /// Next raw 64-bit value.
  uint64_t Next();
  /// Uniform in [0, 1).
  double Uniform();
  /// Standard normal (Box-Muller).
  double Normal();

 private:
  uint64_t state_;
};

/// Linear resampling of `values` at spacing `dt_in` onto spacing `dt_out`, covering the
/// same time span [0, (n-1)*dt_in]; the output has floor((n-1)*dt_in/dt_out + 1e-9) + 1 samples.
std::vector<double> ResampleLinear(const std::vector<double>& values, double dt_in, double dt_out);

}  // namespace jointlab::engine
