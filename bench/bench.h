// `jointlab bench`: the engine benchmarks (Google Benchmark underneath), reporting medians.
#pragma once

#include <string>
#include <vector>

namespace jointlab::bench {

/// `jointlab bench [--json] [--filter REGEX] [--repetitions N] [--cpu K]`; returns the exit status.
int BenchCommand(const std::vector<std::string>& args);

}  // namespace jointlab::bench
