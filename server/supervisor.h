// The supervisor: keeps `workers` worker processes alive (fork + exec of `jointlab worker`),
// wakes them when a job is queued, returns the jobs of dead workers to the queue, and enforces
// cancellation with SIGKILL when a worker does not stop within the grace period.
//
// It watches the leases of its own workers' jobs on its monotonic clock: a job that runs past
// `max_job_seconds` fails with that reason and its worker is replaced; a worker whose lease has
// not moved for `hung_worker_seconds` is replaced and its job requeued. An expired lease of a
// live worker is never requeued from under it (a locked database or a wall-clock step delays
// renewals without ending the job), only leases of workers that are gone. Every kill is
// compare-and-kill: the worker is stopped (SIGSTOP), its job checked in the store, and only
// then killed, so a worker that moved on to its next job in between is left alone.
//
// Threads: Start, Run and Shutdown belong to one thread (the one that forks: the workers are
// tied to it by PR_SET_PDEATHSIG); WakeWorkers and CancelRunning may be called from any thread.
#pragma once

#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <sys/types.h>

#include "jointlab/status.h"
#include "jointlab/storage/store.h"

namespace jointlab::server {

/// How the supervisor runs its workers.
struct SupervisorOptions {
  std::string db_path;  ///< the store every process opens for itself
  int workers = 1;      ///< worker processes, 0..256 (0: a front end alone)
  /// Other servers or worker pools use the store too (PostgreSQL, `jointlab worker`): at start
  /// only expired leases are recovered (never the running jobs of the others), and worker ids
  /// name this host.
  bool shared_store = false;
  std::string log_name = "jointlab serve";  ///< what its log lines start with
  double lease_seconds = 10.0;              ///< lease the workers take and renew
  double cancel_grace_seconds = 5.0;        ///< a cancelled job still running after this: SIGKILL
  double shutdown_grace_seconds = 10.0;     ///< on shutdown, SIGKILL workers still alive after this
  double requeue_expired_seconds = 5.0;     ///< how often expired leases are looked for
  /// Start() retries a store that answers "unavailable" (a connection lost to a database
  /// restart while the pool starts) for this long, s, before it gives up.
  double start_retry_seconds = 30.0;
  std::string exe = "/proc/self/exe";  ///< the jointlab binary the workers run
  /// Address space of each worker, MiB (RLIMIT_AS): a job that needs more fails with "out of
  /// memory" instead of taking the machine's. 0 = no limit (also in sanitizer builds, whose
  /// shadow memory needs terabytes of address space).
  double worker_memory_mb = 8192;
  /// A job running longer than this, s, fails with the reason and its worker is replaced.
  /// 0 = no limit.
  double max_job_seconds = 6 * 3600;
  /// A live worker whose lease has not moved for this long, s, is hung: replaced, its job
  /// requeued. At least 3 lease periods.
  double hung_worker_seconds = 60;
  double watch_seconds = 1.0;  ///< how often the running jobs' leases are looked at

  /// Every field in range; the status names the first that is not.
  Status Validate() const;
};

/// The worker pool of one server process.
class Supervisor {
 public:
  /// Opens the supervisor's own store connection. Starts nothing yet.
  static Result<std::unique_ptr<Supervisor>> Create(const SupervisorOptions& options);
  ~Supervisor();
  Supervisor(const Supervisor&) = delete;
  Supervisor& operator=(const Supervisor&) = delete;

  /// Returns the jobs left running by an earlier server to the queue and starts the workers.
  Status Start();
  /// Wakes every idle worker to look at the queue (a byte on its wake pipe). Any thread.
  void WakeWorkers();
  /// A cancel was requested for a running job leased to `worker_id` as `attempt`: tells that
  /// worker to look now (SIGUSR1) and SIGKILLs it if the job still runs after the grace period.
  /// Any thread.
  void CancelRunning(const std::string& job_id, const std::string& worker_id, int attempt);
  /// Supervises until SIGTERM or SIGINT arrives on `signal_fd` (a pipe from InstallSignalPipe
  /// that also carries SIGCHLD); returns that signal.
  int Run(int signal_fd);
  /// Graceful stop: SIGTERM to every worker (they stop at a safe point), SIGKILL after the
  /// grace period, every unfinished job back to the queue.
  void Shutdown();

  /// Worker ids of the live workers (for status pages and tests).
  std::vector<std::string> WorkerIds() const;

 private:
  /// Why the supervisor killed a worker.
  enum class KillReason { kNone, kCancel, kTimeLimit, kHung };
  /// What the supervisor has seen of a worker's current job (monotonic times).
  struct Watch {
    std::string job_id;
    int attempt = 0;
    double lease_deadline = 0;
    double first_seen = 0;  ///< when this attempt was first seen running
    double moved_at = 0;    ///< when its lease deadline last changed
  };
  struct Slot {
    int index = 0;
    int generation = 0;
    pid_t pid = -1;
    int wake_fd = -1;  // write end of the worker's wake pipe
    std::string id;
    double started = 0;
    double restart_at = 0;
    int quick_deaths = 0;
    bool stopping = false;
    KillReason killed = KillReason::kNone;
    std::string killed_job;  ///< the job it was killed over, and its attempt
    int killed_attempt = 0;
    Watch watch;
  };
  struct PendingCancel {
    std::string job_id, worker_id;
    int attempt = 0;
    double deadline = 0;
  };

  explicit Supervisor(const SupervisorOptions& options);
  Status Spawn(Slot& slot);
  void Reap(bool shutting_down);
  void HandleExit(Slot& slot, int wait_status, bool shutting_down);
  void EnforceCancels();
  void WatchLeases();
  /// Stops the worker, checks that it still runs `job_id` as `attempt`, and kills it if so;
  /// true when killed. Run thread only.
  bool CompareAndKill(Slot& slot, const std::string& job_id, int attempt, KillReason why);
  void Poke();
  /// Shared stores that can tell (PostgreSQL): wakes the workers when any process queues a job.
  void ListenLoop();

  SupervisorOptions o_;
  std::thread listener_;
  std::atomic<bool> stop_listening_{false};
  std::unique_ptr<storage::Store> store_;
  int poke_[2] = {-1, -1};
  pid_t self_ = 0;
  double last_expired_check_ = 0;
  double last_watch_ = 0;

  mutable std::mutex mu_;  // guards slots_ and cancels_
  std::vector<Slot> slots_;
  std::vector<PendingCancel> cancels_;
};

}  // namespace jointlab::server
