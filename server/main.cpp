// jointlab: one binary, several subcommands (interface.md).
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "../bench/bench.h"
#include "cli.h"

namespace {

constexpr const char* kHelp =
    "usage: jointlab <command> [options]\n"
    "commands:\n"
    "  run SPEC.json [--out DIR] [--json]   run one job spec in this process (also --preset paper)\n"
    "  bench [--json] [--filter REGEX]      engine benchmarks (medians)\n"
    "Each command has --help.\n";

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fputs(kHelp, stderr);
    return jointlab::server::kExitUsage;
  }
  const std::string cmd = argv[1];
  std::vector<std::string> args(argv + 2, argv + argc);
  if (cmd == "--help" || cmd == "-h" || cmd == "help") {
    std::fputs(kHelp, stdout);
    return 0;
  }
  if (cmd == "run") return jointlab::server::RunCommand(args);
  if (cmd == "bench") return jointlab::bench::BenchCommand(args);
  std::fprintf(stderr, "jointlab: unknown command '%s'\n%s", cmd.c_str(), kHelp);
  return jointlab::server::kExitUsage;
}
