// `jointlab worker --db URL [--workers N]`: a pool of worker processes on any machine, without
// the HTTP front end, taking jobs from a store that servers share (PostgreSQL). Stops at SIGTERM
// or SIGINT as a server does: the workers stop at a safe point, their jobs go back to the queue.
#include <poll.h>
#include <signal.h>

#include <cstdio>
#include <string>
#include <thread>

#include "commands.h"
#include "jointlab/storage/pg_store.h"
#include "signals.h"
#include "supervisor.h"
#include "worker.h"

namespace jointlab::cli {

namespace {

constexpr const char* kPoolHelp =
    "usage: jointlab worker --db URL [--workers N] [--cancel-grace S] [--shutdown-grace S]\n"
    "                       [--worker-memory-mb N] [--max-job-seconds S] [--db-wait S]\n"
    "A pool of worker processes without the HTTP front end: it takes jobs from the store that\n"
    "`jointlab serve` front ends share, so that the workers can run on other machines.\n"
    "  --db URL            postgresql://USER@HOST:PORT/DB (the password from PGPASSFILE or\n"
    "                      PGPASSWORD, never the command line); a SQLite path works on the\n"
    "                      server's own machine\n"
    "  --workers N         worker processes, 1..256; default: the number of cores\n"
    "  --db-wait S         how long to wait for a database that is not up at start (the same\n"
    "                      boot, a restart, a failover), 0..86400 s; default 60; past it, exit 2\n"
    "  --cancel-grace S, --shutdown-grace S, --worker-memory-mb N, --max-job-seconds S\n"
    "                      as for jointlab serve\n";

bool Number(const std::string& s, double& v) {
  char* end = nullptr;
  v = std::strtod(s.c_str(), &end);
  return !s.empty() && end && *end == '\0';
}

}  // namespace

int WorkerPoolCommand(const std::vector<std::string>& args) {
  server::SupervisorOptions so;
  const unsigned cores = std::thread::hardware_concurrency();
  so.workers = cores > 0 ? static_cast<int>(std::min(cores, 256u)) : 1;
  so.shared_store = true;  // beside servers by definition
  so.log_name = "jointlab worker";
  double db_wait = 60.0;  // s
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--help" || a == "-h") {
      std::fputs(kPoolHelp, stdout);
      return kExitOk;
    }
    if (i + 1 >= args.size()) {
      std::fprintf(stderr, "jointlab worker: %s needs a value\n%s", a.c_str(), kPoolHelp);
      return kExitUsage;
    }
    const std::string& v = args[++i];
    double d = 0;
    if (a == "--db") {
      so.db_path = v;
      continue;
    }
    if (!Number(v, d)) {
      std::fprintf(stderr, "jointlab worker: %s: not a number: %s\n", a.c_str(), v.c_str());
      return kExitUsage;
    }
    if (a == "--workers" && d == static_cast<int>(d))
      so.workers = static_cast<int>(d);
    else if (a == "--cancel-grace")
      so.cancel_grace_seconds = d;
    else if (a == "--shutdown-grace")
      so.shutdown_grace_seconds = d;
    else if (a == "--worker-memory-mb")
      so.worker_memory_mb = d;
    else if (a == "--max-job-seconds")
      so.max_job_seconds = d;
    else if (a == "--db-wait" && d >= 0 && d <= 86400)
      db_wait = d;
    else {
      std::fprintf(stderr, "jointlab worker: unknown option %s\n%s", a.c_str(), kPoolHelp);
      return kExitUsage;
    }
  }
  if (so.db_path.empty()) {
    std::fprintf(stderr, "jointlab worker: --db is required\n%s", kPoolHelp);
    return kExitUsage;
  }
  if (so.workers < 1) {
    std::fprintf(stderr, "jointlab worker: --workers must be within 1..256\n");
    return kExitUsage;
  }
  if (const Status pw = storage::CheckNoPassword(so.db_path, "--db"); !pw.ok()) {
    std::fprintf(stderr, "jointlab worker: %s\n", pw.ToString().c_str());
    return kExitUsage;
  }
  const Status valid = so.Validate();
  if (!valid.ok()) {
    std::fprintf(stderr, "jointlab worker: %s\n", valid.ToString().c_str());
    return kExitUsage;
  }
  auto sig = server::InstallSignalPipe({SIGTERM, SIGINT, SIGCHLD});
  if (!sig.ok()) {
    std::fprintf(stderr, "jointlab worker: %s\n", sig.status().ToString().c_str());
    return kExitJobFailed;
  }
  ::signal(SIGPIPE, SIG_IGN);
  // A database that is not there yet (started in the same boot, restarting, failing over) is
  // waited for, once a second, up to --db-wait or a signal; any other refusal ends it.
  auto sup = server::Supervisor::Create(so);
  for (int waited = 0; !sup.ok() && sup.status().code() == StatusCode::kUnavailable &&
                       waited < static_cast<int>(db_wait);
       ++waited) {
    if (waited % 30 == 0)
      std::fprintf(stderr, "jointlab worker: the store %s is unavailable (%s); waiting for it\n",
                   so.db_path.c_str(), sup.status().ToString().c_str());
    pollfd p = {*sig, POLLIN, 0};
    if (::poll(&p, 1, 1000) > 0) {
      for (int s : server::DrainSignalPipe(*sig))
        if (s == SIGTERM || s == SIGINT) {
          std::fprintf(stderr, "jointlab worker: stopped while waiting for the store\n");
          return kExitOk;
        }
    }
    sup = server::Supervisor::Create(so);
  }
  if (!sup.ok()) {
    std::fprintf(stderr, "jointlab worker: cannot open the store %s: %s\n", so.db_path.c_str(),
                 sup.status().ToString().c_str());
    return kExitUsage;
  }
  const Status started = (*sup)->Start();
  if (!started.ok()) {
    std::fprintf(stderr, "jointlab worker: cannot start the workers: %s\n",
                 started.ToString().c_str());
    (*sup)->Shutdown();
    return kExitJobFailed;
  }
  std::fprintf(stderr, "jointlab worker: %d worker%s on %s\n", so.workers,
               so.workers == 1 ? "" : "s", so.db_path.c_str());
  const int stop = (*sup)->Run(*sig);
  std::fprintf(stderr, "jointlab worker: %s: stopping (jobs stop at a safe point)\n",
               stop == SIGINT ? "SIGINT" : "SIGTERM");
  (*sup)->Shutdown();
  std::fprintf(stderr, "jointlab worker: stopped\n");
  return kExitOk;
}

}  // namespace jointlab::cli
