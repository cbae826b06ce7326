// The engine and render benchmarks (Google Benchmark underneath), run pinned to one core and
// reported as medians over repetitions. The `jointlab bench` command (cli/) parses its options
// and prints the report; this room only runs them.
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "jointlab/status.h"

namespace jointlab::bench {

/// What to run.
struct BenchOptions {
  std::string filter = ".";  ///< benchmarks whose name matches this regular expression
  int repetitions = 5;       ///< runs of each, 1..1000; the median is over these
  int cpu = 0;               ///< the core to pin to, 0..1023
  bool quiet = false;        ///< no per-repetition lines on standard error
  /// Every field in range; the status names the first that is not.
  Status Validate() const;
};

/// One benchmark's times per run, s.
struct BenchRow {
  std::string name;
  double median_s = 0, min_s = 0, max_s = 0;
  long long iterations = 0;  ///< runs timed, over every repetition
  size_t repetitions = 0;
};

/// How a benchmark session went and what it measured.
struct BenchReport {
  std::string cpu_model;       ///< /proc/cpuinfo's model name
  int pinned_core = -1;        ///< the core the runs were pinned to; -1 when pinning failed
  std::vector<BenchRow> rows;  ///< in registration order
};

/// Runs the benchmarks matching the options (none matching: an empty report).
Result<BenchReport> RunBenchmarks(const BenchOptions& options);

}  // namespace jointlab::bench
