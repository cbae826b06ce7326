// The subcommands that speak HTTP: `jointlab serve` (the server), `jointlab show` (a small
// client that prints a job's figures) and `jointlab submit` (the client for scripts and CI). Each
// returns the process exit status (interface.md).
#pragma once

#include <string>
#include <vector>

namespace jointlab::api {

/// `jointlab serve [--db PATH] [--listen HOST:PORT] [--workers N] [--token-file F] ...`
int ServeCommand(const std::vector<std::string>& args);

/// `jointlab show --server URL [--wait] [--json] [--token T] JOBID` (prints figures and links).
int ShowCommand(const std::vector<std::string>& args);

/// `jointlab submit --server URL SPEC.json [--wait] [--junit FILE] [--token T]`: submits, waits,
/// prints the figures, writes a JUnit report; exits 0/1/2/3 (interface.md).
int SubmitCommand(const std::vector<std::string>& args);

}  // namespace jointlab::api
