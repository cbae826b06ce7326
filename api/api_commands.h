// The subcommands that speak HTTP: `jointlab serve` (the server) and `jointlab show` (a small
// client that prints a job's figures). Each returns the process exit status (interface.md).
#pragma once

#include <string>
#include <vector>

namespace jointlab::api {

/// `jointlab serve [--db PATH] [--listen HOST:PORT] [--workers N] [--token-file F] ...`
int ServeCommand(const std::vector<std::string>& args);

/// `jointlab show --server URL [--wait] [--json] [--token T] JOBID` (prints figures and links).
int ShowCommand(const std::vector<std::string>& args);

}  // namespace jointlab::api
