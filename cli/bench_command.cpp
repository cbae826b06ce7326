// `jointlab bench`: parses the options, runs the benchmarks of bench/ and prints their medians
// as a table or as JSON.
#include <cstdio>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench.h"
#include "commands.h"

namespace jointlab::cli {
namespace {

constexpr const char* kBenchHelp =
    "usage: jointlab bench [--json] [--filter REGEX] [--repetitions N] [--cpu K]\n"
    "Runs the engine benchmarks pinned to one core (K, default 0) and reports the median\n"
    "wall time per run over N repetitions (default 5).\n"
    "  --json   print {\"machine\", \"benchmarks\": [{\"name\", \"median_s\", \"iterations\", "
    "...}]}\n";

int BenchUsage(const std::string& msg) {
  std::fprintf(stderr, "jointlab bench: %s\n%s", msg.c_str(), kBenchHelp);
  return kExitUsage;
}

// A whole number of at most 9 digits; false otherwise.
bool ToCount(const std::string& v, int& out) {
  if (v.empty() || v.size() > 9 || v.find_first_not_of("0123456789") != std::string::npos)
    return false;
  out = std::stoi(v);
  return true;
}

void PrintJson(const bench::BenchReport& r) {
  nlohmann::json rows = nlohmann::json::array();
  for (const bench::BenchRow& b : r.rows)
    rows.push_back({{"name", b.name},
                    {"median_s", b.median_s},
                    {"min_s", b.min_s},
                    {"max_s", b.max_s},
                    {"iterations", b.iterations},
                    {"repetitions", b.repetitions}});
  const nlohmann::json doc = {{"machine", {{"cpu", r.cpu_model}, {"pinned_core", r.pinned_core}}},
                              {"benchmarks", rows}};
  std::printf("%s\n", doc.dump(2, ' ', false, nlohmann::json::error_handler_t::replace).c_str());
}

// Each row in ms, or in ns when its median is under 10 us (a controller call).
void PrintTable(const bench::BenchReport& r) {
  std::printf("%-28s %14s %14s %14s %12s\n", "benchmark", "median", "min", "max", "iterations");
  for (const bench::BenchRow& b : r.rows) {
    const bool ns = b.median_s < 1e-5;
    const double f = ns ? 1e9 : 1e3;
    const char* u = ns ? "ns" : "ms";
    std::printf("%-28s %12.*f %s %12.*f %s %12.*f %s %12lld\n", b.name.c_str(), ns ? 1 : 3,
                b.median_s * f, u, ns ? 1 : 3, b.min_s * f, u, ns ? 1 : 3, b.max_s * f, u,
                b.iterations);
  }
}

}  // namespace

int BenchCommand(const std::vector<std::string>& args) {
  bench::BenchOptions o;
  bool as_json = false;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--help" || a == "-h") {
      std::fputs(kBenchHelp, stdout);
      return kExitOk;
    }
    if (a == "--json") {
      as_json = true;
      continue;
    }
    if (a != "--filter" && a != "--repetitions" && a != "--cpu")
      return BenchUsage("unknown option " + a);
    if (i + 1 >= args.size()) return BenchUsage(a + " needs a value");
    const std::string& v = args[++i];
    if (a == "--filter") o.filter = v;
    if (a == "--repetitions" && !ToCount(v, o.repetitions))
      return BenchUsage("--repetitions must be a positive integer");
    if (a == "--cpu" && !ToCount(v, o.cpu)) return BenchUsage("--cpu must be a core number");
  }
  o.quiet = as_json;
  if (const Status st = o.Validate(); !st.ok()) return BenchUsage(st.ToString());
  if (!as_json) std::fprintf(stderr, "jointlab bench: pinning to core %d\n", o.cpu);
  auto report = bench::RunBenchmarks(o);
  if (!report.ok()) return BenchUsage(report.status().ToString());
  if (as_json) {
    PrintJson(*report);
  } else {
    PrintTable(*report);
    std::printf("machine: %s, %s\n", report->cpu_model.c_str(),
                report->pinned_core >= 0 ? ("core " + std::to_string(o.cpu)).c_str()
                                         : "not pinned (pinning failed)");
  }
  return kExitOk;
}

}  // namespace jointlab::cli
