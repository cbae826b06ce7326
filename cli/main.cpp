// jointlab: one binary, several subcommands (interface.md). This file is the composition root:
// it is the one place that knows both the server room and the API room.
#include <algorithm>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "commands.h"
#include "worker.h"

namespace {

constexpr const char* kHelp =
    "usage: jointlab <command> [options]\n"
    "commands:\n"
    "  serve [--db PATH|URL] [--listen HOST:PORT] [--workers N] [--token-file F]\n"
    "                                       the server: REST API, job queue, worker processes\n"
    "  worker --db URL [--workers N]        a worker pool without the front end (other machines)\n"
    "  run SPEC.json [--out DIR] [--json]   run one job spec in this process (also --preset "
    "paper)\n"
    "  show --server URL [--wait] JOBID     print a server job's figures and result links\n"
    "  submit --server URL SPEC.json [--wait] [--junit FILE] [--token T]\n"
    "                                       submit a spec (CI): exit 0 passed, 1 a threshold "
    "missed,\n"
    "                                       2 usage/transport/refused spec, 3 the job failed\n"
    "  gc --server URL --keep N | --before DATE [--dry-run]\n"
    "                                       delete old finished jobs, never what kept ones need\n"
    "  export MODEL --out DIR [--format onnx|c] [--precision double|float]\n"
    "                                       a controller or RKNN as ONNX or C99 files\n"
    "  db copy SRC DST                      copy a store (SQLite -> PostgreSQL) and check it\n"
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
  if (cmd == "run") return jointlab::cli::RunCommand(args);
  if (cmd == "bench") return jointlab::cli::BenchCommand(args);
  if (cmd == "serve") return jointlab::cli::ServeCommand(args);
  if (cmd == "show") return jointlab::cli::ShowCommand(args);
  if (cmd == "submit") return jointlab::cli::SubmitCommand(args);
  if (cmd == "gc") return jointlab::cli::GcCommand(args);
  if (cmd == "db") return jointlab::cli::DbCommand(args);
  if (cmd == "export") return jointlab::cli::ExportCommand(args);
  // Internal: one MAT upload's import, spawned by the API (not in the help).
  if (cmd == "mat-import") return jointlab::cli::MatImportCommand(args);
  if (cmd == "worker") {
    // With --id: one worker process of a supervisor (internal); without: a pool of them.
    const bool one = std::find(args.begin(), args.end(), "--id") != args.end();
    return one ? jointlab::server::WorkerCommand(args) : jointlab::cli::WorkerPoolCommand(args);
  }
  std::fprintf(stderr, "jointlab: unknown command '%s'\n%s", cmd.c_str(), kHelp);
  return jointlab::server::kExitUsage;
}
