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

}  // namespace

Status BenchOptions::Validate() const {
  if (filter.empty()) return Status::Invalid("filter", "must not be empty");
  if (repetitions < 1 || repetitions > 1000)
    return Status::Invalid("repetitions", "must be an integer in 1..1000");
  if (cpu < 0 || cpu > 1023) return Status::Invalid("cpu", "must be a core number in 0..1023");
  return Status::Ok();
}

Result<BenchReport> RunBenchmarks(const BenchOptions& o) {
  JL_RETURN_IF_ERROR(o.Validate());
  BenchReport report;
  report.cpu_model = CpuModel();
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(o.cpu, &set);
  report.pinned_core = sched_setaffinity(0, sizeof set, &set) == 0 ? o.cpu : -1;

  std::vector<std::string> store = {"jointlab-bench", "--benchmark_filter=" + o.filter,
                                    "--benchmark_repetitions=" + std::to_string(o.repetitions)};
  std::vector<char*> argv;
  for (std::string& s : store) argv.push_back(s.data());
  int argc = static_cast<int>(argv.size());
  benchmark::Initialize(&argc, argv.data());
  MedianReporter reporter(o.quiet);
  benchmark::RunSpecifiedBenchmarks(&reporter);
  for (const auto& r : reporter.Rows())
    report.rows.push_back({r.name, r.median_s, r.min_s, r.max_s, r.iterations, r.repetitions});
  benchmark::Shutdown();
  return report;
}

}  // namespace jointlab::bench
