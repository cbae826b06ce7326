// The `jointlab` subcommands. Each returns the process exit status (interface.md):
// 0 success, 1 a threshold missed, 2 bad usage or input, 3 job failed.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace jointlab::server {

/// `jointlab run SPEC.json|- [--out DIR] [--json] | --preset paper`
int RunCommand(const std::vector<std::string>& args);

/// Prints the paper's figures beside an experiment's (a result or job document with "spec",
/// "metrics" and "timing"), with the windows they are measured on.
void PrintPaperTable(const nlohmann::json& doc);

/// Exit codes.
inline constexpr int kExitOk = 0;
inline constexpr int kExitThresholdMissed = 1;
inline constexpr int kExitUsage = 2;
inline constexpr int kExitJobFailed = 3;

}  // namespace jointlab::server
