// Always-on invariant checks (not compiled out in release builds, unlike assert): a broken
// invariant is a bug, and stopping at once with its place beats computing on garbage.
#pragma once

#include <cstdio>
#include <cstdlib>

namespace jointlab::internal {

/// Prints "file:line: invariant `cond` broken: what" and aborts. For JL_DEMAND only.
[[noreturn]] inline void DemandFailed(const char* file, int line, const char* cond,
                                      const char* what) {
  std::fprintf(stderr, "%s:%d: invariant `%s` broken: %s\n", file, line, cond, what);
  std::fflush(stderr);
  std::abort();
}

}  // namespace jointlab::internal

/// Checks `cond` in every build; on failure prints where and `what` (a string literal) and
/// aborts. For conditions that only a bug can break, never for bad input (that is a Status).
#define JL_DEMAND(cond, what)                                                         \
  do {                                                                                \
    if (!(cond)) ::jointlab::internal::DemandFailed(__FILE__, __LINE__, #cond, what); \
  } while (0)
