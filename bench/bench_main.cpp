#include <benchmark/benchmark.h>
#include <sched.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "bench.h"

namespace jointlab::bench {
namespace {

constexpr const char* kHelp =
    "usage: jointlab bench [--json] [--filter REGEX] [--repetitions N] [--cpu K]\n"
    "Runs the engine benchmarks pinned to one core (K, default 0) and reports the median\n"
    "wall time per run over N repetitions (default 5).\n"
    "  --json   print {\"benchmarks\": [{\"name\", \"median_s\", \"iterations\", ...}]}\n";

// Collects the per-repetition times of every benchmark and prints medians.
class MedianReporter : public benchmark::BenchmarkReporter {
 public:
  explicit MedianReporter(bool quiet) : quiet_(quiet) {}
  bool ReportContext(const Context&) override { return true; }
  void ReportRuns(const std::vector<Run>& runs) override {
    for (const Run& r : runs) {
      if (r.run_type != Run::RT_Iteration || r.iterations == 0) continue;
      const std::string name = r.run_name.function_name;
      if (!times_.count(name)) order_.push_back(name);
      times_[name].push_back(r.real_accumulated_time / static_cast<double>(r.iterations));
      iterations_[name] += r.iterations;
      if (!quiet_) {
        std::fprintf(stderr, "  %-28s %12.6f s  (%lld iterations)\n", name.c_str(),
                     r.real_accumulated_time / static_cast<double>(r.iterations),
                     static_cast<long long>(r.iterations));
      }
    }
  }
  void Finalize() override {}

  struct Row {
    std::string name;
    double median_s, min_s, max_s;
    long long iterations;
    size_t repetitions;
  };
  std::vector<Row> Rows() const {
    std::vector<Row> rows;
    for (const std::string& n : order_) {
      std::vector<double> t = times_.at(n);
      std::sort(t.begin(), t.end());
      const size_t m = t.size();
      const double med = m % 2 ? t[m / 2] : 0.5 * (t[m / 2 - 1] + t[m / 2]);
      rows.push_back({n, med, t.front(), t.back(), static_cast<long long>(iterations_.at(n)), m});
    }
    return rows;
  }

 private:
  bool quiet_;
  std::vector<std::string> order_;
  std::map<std::string, std::vector<double>> times_;
  std::map<std::string, int64_t> iterations_;
};

std::string CpuModel() {
  std::ifstream f("/proc/cpuinfo");
  std::string line;
  while (std::getline(f, line))
    if (line.rfind("model name", 0) == 0) {
      const auto c = line.find(':');
      return c == std::string::npos ? line : line.substr(c + 2);
    }
  return "unknown";
}

std::string JsonEscape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    if (static_cast<unsigned char>(c) >= 0x20) o += c;
  }
  return o;
}

}  // namespace

int BenchCommand(const std::vector<std::string>& args) {
  bool as_json = false;
  std::string filter = ".", reps = "5";
  int cpu = 0;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&](std::string& dst) {
      if (i + 1 >= args.size()) return false;
      dst = args[++i];
      return true;
    };
    std::string v;
    if (a == "--help" || a == "-h") {
      std::fputs(kHelp, stdout);
      return 0;
    } else if (a == "--json") {
      as_json = true;
    } else if (a == "--filter" && value(filter)) {
    } else if (a == "--repetitions" && value(reps)) {
      if (reps.find_first_not_of("0123456789") != std::string::npos || reps.empty() ||
          std::stoi(reps) < 1) {
        std::fprintf(stderr, "jointlab bench: --repetitions must be a positive integer\n");
        return 2;
      }
    } else if (a == "--cpu" && value(v)) {
      if (v.find_first_not_of("0123456789") != std::string::npos || v.empty()) {
        std::fprintf(stderr, "jointlab bench: --cpu must be a core number\n");
        return 2;
      }
      cpu = std::stoi(v);
    } else {
      std::fprintf(stderr, "jointlab bench: unknown or incomplete option %s\n%s", a.c_str(), kHelp);
      return 2;
    }
  }
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  const bool pinned = sched_setaffinity(0, sizeof set, &set) == 0;

  std::vector<std::string> store = {"jointlab-bench", "--benchmark_filter=" + filter,
                                    "--benchmark_repetitions=" + reps};
  std::vector<char*> argv;
  for (std::string& s : store) argv.push_back(s.data());
  int argc = static_cast<int>(argv.size());
  benchmark::Initialize(&argc, argv.data());
  MedianReporter reporter(as_json);
  if (!as_json)
    std::fprintf(stderr, "jointlab bench: %s, pinned to core %d%s\n", CpuModel().c_str(), cpu,
                 pinned ? "" : " (pinning failed)");
  benchmark::RunSpecifiedBenchmarks(&reporter);
  const auto rows = reporter.Rows();
  if (as_json) {
    std::printf("{\"machine\": {\"cpu\": \"%s\", \"pinned_core\": %d}, \"benchmarks\": [",
                JsonEscape(CpuModel()).c_str(), pinned ? cpu : -1);
    for (size_t i = 0; i < rows.size(); ++i) {
      const auto& r = rows[i];
      std::printf(
          "%s\n  {\"name\": \"%s\", \"median_s\": %.9g, \"min_s\": %.9g, \"max_s\": %.9g, "
          "\"iterations\": %lld, \"repetitions\": %zu}",
          i ? "," : "", r.name.c_str(), r.median_s, r.min_s, r.max_s, r.iterations, r.repetitions);
    }
    std::printf("\n]}\n");
  } else {
    std::printf("%-28s %14s %14s %14s %12s\n", "benchmark", "median", "min", "max", "iterations");
    for (const auto& r : rows)
      std::printf("%-28s %12.3f ms %12.3f ms %12.3f ms %12lld\n", r.name.c_str(), r.median_s * 1e3,
                  r.min_s * 1e3, r.max_s * 1e3, r.iterations);
  }
  benchmark::Shutdown();
  return 0;
}

}  // namespace jointlab::bench
