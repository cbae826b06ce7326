// The allowed values of options' fields, kept beside the options (in the engine) and read by
// whoever checks or describes them: the options' own Validate(), the job spec parser, and the
// OpenAPI document. One table per options struct, so a range is written once.
#pragma once

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <string>
#include <vector>

#include "jointlab/status.h"

namespace jointlab {

/// Inclusive/exclusive numeric range of a field: [lo, hi], or (lo, hi] when lo_open; always
/// finite.
struct Range {
  double lo = -std::numeric_limits<double>::infinity();
  double hi = std::numeric_limits<double>::infinity();
  bool lo_open = false;  ///< lo itself is not allowed
  static Range Positive() { return {0.0, std::numeric_limits<double>::infinity(), true}; }
  static Range NonNegative() { return {0.0, std::numeric_limits<double>::infinity(), false}; }
  static Range Between(double a, double b) { return {a, b, false}; }

  /// True for a finite value inside the range.
  bool Contains(double v) const {
    return std::isfinite(v) && v >= lo && !(lo_open && v == lo) && v <= hi;
  }
  /// "in 0..1", "> 0 and <= 1", "> 0", ">= 0", "<= 5" or "finite", as messages say it after
  /// "must be ".
  std::string Text() const {
    const bool has_lo = std::isfinite(lo), has_hi = std::isfinite(hi);
    if (has_lo && has_hi && lo_open) return "> " + Format(lo) + " and <= " + Format(hi);
    if (has_lo && has_hi) return "in " + Format(lo) + ".." + Format(hi);
    if (has_lo) return (lo_open ? "> " : ">= ") + Format(lo);
    if (has_hi) return "<= " + Format(hi);
    return "finite";
  }
  /// A number as the messages print it (%g).
  static std::string Format(double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%g", v);
    return buf;
  }
};

/// A real field of the options struct T: its name (as a job spec spells it), the member, its
/// range, and a short note on its unit or meaning for messages ("s", "0 = automatic"; may be "").
template <typename T>
struct NumField {
  const char* name;
  double T::*member;
  Range range;
  const char* note = "";
};

/// An integer field of T: name, member, inclusive bounds.
template <typename T>
struct IntField {
  const char* name;
  int T::*member;
  int lo, hi;
};

/// The checked fields of an options struct T, in the order a job spec lists them.
template <typename T>
struct FieldTable {
  std::vector<NumField<T>> nums;
  std::vector<IntField<T>> ints;

  /// The range of the real field `name`; an unknown name is a programming error (aborts).
  const Range& RangeOf(const char* name) const {
    for (const NumField<T>& f : nums)
      if (std::string(f.name) == name) return f.range;
    std::fprintf(stderr, "FieldTable::RangeOf: no field %s\n", name);
    std::abort();
  }
  /// The bounds of the integer field `name` (aborts on an unknown name).
  const IntField<T>& IntOf(const char* name) const {
    for (const IntField<T>& f : ints)
      if (std::string(f.name) == name) return f;
    std::fprintf(stderr, "FieldTable::IntOf: no field %s\n", name);
    std::abort();
  }
  /// Every field of `v` in its range; the status names the first that is not.
  Status Check(const T& v) const {
    for (const IntField<T>& f : ints) {
      const int x = v.*f.member;
      if (x < f.lo || x > f.hi)
        return Status::Invalid(
            f.name, "must be an integer in " + std::to_string(f.lo) + ".." + std::to_string(f.hi));
    }
    for (const NumField<T>& f : nums)
      if (!f.range.Contains(v.*f.member))
        return Status::Invalid(f.name, "must be " + f.range.Text() +
                                           (f.note[0] ? std::string(" (") + f.note + ")" : ""));
    return Status::Ok();
  }
};

}  // namespace jointlab
