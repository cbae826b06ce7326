// A worker process: claims one job at a time from the store, runs it with the engine, renews its
// lease and reports progress from a second thread, and writes the outcome in one transaction
// keyed by the attempt. Started by the supervisor (`jointlab worker ...`), never by a person.
//
// Signals: SIGTERM stops at the next safe point (the job is left running for the supervisor to
// requeue); SIGUSR1 asks it to look for a cancel request of its job now; SIGINT is ignored (the
// server handles Ctrl-C for the whole group).
#pragma once

#include <string>
#include <vector>

#include "jointlab/status.h"

namespace jointlab::server {

/// How a worker runs.
struct WorkerOptions {
  std::string db_path;                 ///< the store, opened by this process alone
  std::string worker_id;               ///< lease owner; unique per worker process
  int wake_fd = -1;                    ///< read end of the supervisor's wake pipe; -1 = none
  double lease_seconds = 10.0;         ///< lease length granted at claim and on each renewal
  double renew_seconds = 2.0;          ///< lease renewal period
  double progress_min_seconds = 0.25;  ///< progress writes at most this often...
  double progress_max_seconds = 1.0;   ///< ...and at least this often while a job runs
  double idle_poll_seconds = 1.0;      ///< look at the queue this often without a wakeup
  bool exit_when_orphaned = true;      ///< exit when the wake pipe's writer (the server) is gone
  int threads = 1;  ///< threads of a job that leaves them to the runner (its share of the cores)

  /// Every field in range; the status names the first that is not.
  Status Validate() const;
};

/// Runs the worker loop until SIGTERM or until the server is gone; returns the exit status.
int RunWorker(const WorkerOptions& options);

/// `jointlab worker --db PATH --id ID [--wake-fd FD] [--lease S]` (internal).
int WorkerCommand(const std::vector<std::string>& args);

}  // namespace jointlab::server
