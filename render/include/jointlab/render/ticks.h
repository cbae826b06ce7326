// Axis tick choice and tick label text, exposed for tests and for callers that draw their own.
#pragma once

#include <string>
#include <vector>

namespace jointlab::render {

/// Step of "nice" ticks over [lo, hi]: m * 10^k with m in {1, 2, 5}, chosen so that about
/// `target_count` ticks fall into the interval. Returns 0 when lo, hi are not finite or lo >= hi.
double NiceStep(double lo, double hi, int target_count);

/// The multiples of NiceStep(lo, hi, target_count) inside [lo, hi] (a tiny tolerance included),
/// ascending; values are rounded decimals (0.3, not 0.30000000000000004). Empty when lo, hi
/// are not finite or lo >= hi.
std::vector<double> NiceTicks(double lo, double hi, int target_count);

/// Label for a linear tick `value` on a grid of spacing `step`: as many decimals as the step
/// needs ("0.25", "-3", "0"), scientific ("2.5e-6", "1.2e7") for very small steps or values of
/// magnitude >= 1e6.
std::string FormatTick(double value, double step);

/// Ticks of a log axis over [lo, hi] (0 < lo < hi, data units, not log10): the decades 10^k
/// inside it, every n-th decade when there are more than `target_count`; when fewer than two
/// decades fall inside, the values 1, 2, 5 x 10^k inside it; when still fewer than two, NiceTicks.
std::vector<double> LogTicks(double lo, double hi, int target_count);

/// Label for a log tick: "10⁻³" (Unicode superscripts) for a power of ten, else a compact decimal
/// ("20", "0.05", "2.5e-7").
std::string FormatLogTick(double value);

}  // namespace jointlab::render
