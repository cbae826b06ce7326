// Every `jointlab` subcommand a user runs (the command-line room: it depends on the server, api
// and bench rooms, none of which depends on it). Each returns the process exit status
// (interface.md): 0 success, 1 a threshold missed, 2 bad usage or input, 3 job failed.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "exit_codes.h"

namespace jointlab::cli {

using server::kExitJobFailed;
using server::kExitOk;
using server::kExitThresholdMissed;
using server::kExitUsage;

/// `jointlab run SPEC.json|- [--out DIR] [--json] | --preset paper`: a job in this process.
int RunCommand(const std::vector<std::string>& args);

/// Prints the paper's figures beside an experiment's (a result or job document with "spec",
/// "metrics" and "timing"), with the windows they are measured on.
void PrintPaperTable(const nlohmann::json& doc);

/// Prints a finished study's ranking (a job or result document with "study"): the `top` best
/// configurations with their parameters, objective mean +- sd (n), 95 % interval and failures.
void PrintStudy(const nlohmann::json& doc, size_t top = 10);

/// `jointlab bench [--json] [--filter REGEX] [--repetitions N] [--cpu K]`: the benchmarks'
/// medians, pinned to one core.
int BenchCommand(const std::vector<std::string>& args);

/// `jointlab serve [--db PATH] [--listen HOST:PORT] [--workers N] [--token-file F] ...`
int ServeCommand(const std::vector<std::string>& args);

/// The exit status of a finished job's document (a job or result document): kExitJobFailed
/// unless it succeeded, kExitThresholdMissed when a threshold was missed, else kExitOk.
int JobExitStatus(const nlohmann::json& doc);

/// `jointlab show --server URL [--wait] [--json] [--token T] JOBID` (prints figures and links).
int ShowCommand(const std::vector<std::string>& args);

/// `jointlab submit --server URL SPEC.json [--wait] [--junit FILE] [--token T]`: submits, waits,
/// prints the figures, writes a JUnit report; exits 0/1/2/3 (interface.md).
int SubmitCommand(const std::vector<std::string>& args);

/// `jointlab worker --db URL [--workers N]`: a worker pool without the HTTP front end, on a
/// store that servers share; exits 0 after SIGTERM/SIGINT, 2 for bad usage.
int WorkerPoolCommand(const std::vector<std::string>& args);

/// `jointlab db copy SRC DST`: copies every dataset and job of one store into an empty other
/// (ids, times, results and plots kept) and compares the counts; exits 0, 2 usage, 3 failed.
int DbCommand(const std::vector<std::string>& args);

/// `jointlab export MODEL_FILE|MODEL_ID --out DIR [--format onnx|c] [--precision double|float]
/// [--period S] [--server URL]`: a controller or an RKNN as ONNX or C files; exits 0 or 2.
int ExportCommand(const std::vector<std::string>& args);

/// `jointlab gc --server URL (--keep N | --before DATE) [--dry-run]`: deletes old finished jobs
/// through the API, never what a kept job refers to; exits 0 done, 2 usage or transport error.
int GcCommand(const std::vector<std::string>& args);

/// `jointlab mat-import --memory-mb N --cpu-seconds S --file-bytes B --result-bytes R` (internal:
/// the API's child process of one MAT upload): a request frame on stdin, a result frame on stdout
/// (jointlab/matfile/mat_frame.h), under those limits.
int MatImportCommand(const std::vector<std::string>& args);

}  // namespace jointlab::cli
