#include "supervisor.h"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <thread>

#include "jointlab/storage/pg_store.h"
#include "jointlab/storage/sqlite_store.h"
#include "signals.h"
#include "stored_job.h"

namespace jointlab::server {
namespace {

// A worker's share of the machine's cores (at least 1): the threads a job gets when its spec
// leaves them to the runner, so that N workers together use the cores once.
int ThreadsPerWorker(int workers) {
  const unsigned cores = std::thread::hardware_concurrency();
  return std::max(1, static_cast<int>(cores > 0 ? cores : 1) / std::max(1, workers));
}

// The supervisor's own timing (cancel grace, restarts, lease watching): monotonic, so that a
// step of the wall clock neither fires nor delays any of it.
double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// The clock of lease deadlines in the store (the workers write them from theirs).
// This machine's name (for ids that must differ between machines sharing a store).
std::string HostName() {
  char buf[256] = {};
  if (::gethostname(buf, sizeof buf - 1) != 0 || buf[0] == '\0') return "host";
  return buf;
}

double WallNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// The name its lines start with ("jointlab serve", "jointlab worker"): one supervisor a process.
std::string& LogName() {
  static std::string name = "jointlab serve";
  return name;
}

void Log(const std::string& msg) {
  std::fprintf(stderr, "%s: %s\n", LogName().c_str(), msg.c_str());
}

std::string DescribeExit(const std::string& who, pid_t pid, int st) {
  const std::string w = who + " (pid " + std::to_string(pid) + ")";
  if (WIFSIGNALED(st)) {
    const int sig = WTERMSIG(st);
    const char* name = strsignal(sig);
    return w + " was killed by signal " + std::to_string(sig) +
           (name ? std::string(" (") + name + ")" : "");
  }
  if (WIFEXITED(st)) return w + " exited with status " + std::to_string(WEXITSTATUS(st));
  return w + " ended";
}

}  // namespace

Status SupervisorOptions::Validate() const {
  if (db_path.empty()) return Status::Invalid("db_path", "is empty");
  if (workers < 0 || workers > 256) return Status::Invalid("workers", "must be within 0..256");
  auto positive = [](double v) { return std::isfinite(v) && v > 0; };
  if (!positive(lease_seconds)) return Status::Invalid("lease_seconds", "must be > 0");
  if (!positive(cancel_grace_seconds))
    return Status::Invalid("cancel_grace_seconds", "must be > 0");
  if (!positive(shutdown_grace_seconds))
    return Status::Invalid("shutdown_grace_seconds", "must be > 0");
  if (!positive(requeue_expired_seconds))
    return Status::Invalid("requeue_expired_seconds", "must be > 0");
  if (exe.empty()) return Status::Invalid("exe", "is empty");
  if (!std::isfinite(worker_memory_mb) || worker_memory_mb < 0 ||
      (worker_memory_mb > 0 && worker_memory_mb < 512))
    return Status::Invalid("worker_memory_mb", "must be 0 (no limit) or at least 512 MiB");
  if (!std::isfinite(max_job_seconds) || max_job_seconds < 0)
    return Status::Invalid("max_job_seconds", "must be 0 (no limit) or > 0");
  if (!std::isfinite(hung_worker_seconds) || hung_worker_seconds < 3 * lease_seconds)
    return Status::Invalid("hung_worker_seconds", "must be at least 3 lease periods");
  if (!positive(watch_seconds) || watch_seconds > 60)
    return Status::Invalid("watch_seconds", "must be within (0, 60]");
  if (!std::isfinite(start_retry_seconds) || start_retry_seconds < 0 || start_retry_seconds > 3600)
    return Status::Invalid("start_retry_seconds", "must be within [0, 3600]");
  return Status::Ok();
}

Supervisor::Supervisor(const SupervisorOptions& options) : o_(options), self_(::getpid()) {}

Supervisor::~Supervisor() {
  stop_listening_.store(true);
  if (listener_.joinable()) listener_.join();
  for (Slot& s : slots_)
    if (s.wake_fd >= 0) ::close(s.wake_fd);
  if (poke_[0] >= 0) ::close(poke_[0]);
  if (poke_[1] >= 0) ::close(poke_[1]);
}

Result<std::unique_ptr<Supervisor>> Supervisor::Create(const SupervisorOptions& options) {
  JL_RETURN_IF_ERROR(options.Validate());
  LogName() = options.log_name;
  std::unique_ptr<Supervisor> s(new Supervisor(options));
  // The first to open the database (before the workers): converts an old one so that
  // deletions give their space back.
  storage::SqliteOptions so;
  so.convert_to_incremental_vacuum = true;
  so.on_warning = [](const std::string& w) {
    std::fprintf(stderr, "%s: %s\n", LogName().c_str(), w.c_str());
  };
  auto store = storage::OpenStore(options.db_path, so);
  if (!store.ok()) return store.status();
  s->store_ = std::move(*store);
  JL_RETURN_IF_ERROR(MakePipe(s->poke_, true, true));
  s->slots_.resize(static_cast<size_t>(options.workers));
  for (size_t i = 0; i < s->slots_.size(); ++i) s->slots_[i].index = static_cast<int>(i) + 1;
  return s;
}

Status Supervisor::Start() {
  // Alone on the store, every running job is an earlier server's; shared, only the jobs whose
  // lease expired are (the others' workers renew theirs).
  auto requeue = [&] {
    return o_.shared_store ? store_->RequeueExpired(WallNow(), {})
                           : store_->RequeueAllRunning("the server restarted; its worker was gone");
  };
  auto orphans = requeue();
  // A database restarting while the pool starts drops the connection the store was opened on:
  // the store opens a new one on its next call, so the requeue is tried again for a while.
  const auto retry_until =
      std::chrono::steady_clock::now() + std::chrono::milliseconds(static_cast<int64_t>(
                                             std::max(0.0, o_.start_retry_seconds) * 1000.0));
  while (!orphans.ok() && orphans.status().code() == StatusCode::kUnavailable &&
         std::chrono::steady_clock::now() < retry_until) {
    Log("the store is unavailable (" + orphans.status().message() + "); trying again");
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    orphans = requeue();
  }
  if (!orphans.ok()) return orphans.status();
  if (!orphans->empty())
    Log("returned " + std::to_string(orphans->size()) +
        " job(s) left running by an earlier server");
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (Slot& s : slots_) JL_RETURN_IF_ERROR(Spawn(s));
    last_expired_check_ = Now();
  }
  if (o_.shared_store && o_.workers > 0) listener_ = std::thread([this] { ListenLoop(); });
  return Status::Ok();
}

void Supervisor::ListenLoop() {
  std::unique_ptr<storage::Store> store;
  while (!stop_listening_.load()) {
    if (!store) {
      auto s = storage::OpenStore(o_.db_path);
      if (!s.ok()) {
        std::this_thread::sleep_for(std::chrono::seconds(1));
        continue;
      }
      store = std::move(*s);
    }
    auto queued = store->WaitForQueued(0.5);
    if (queued.ok()) {
      if (*queued) WakeWorkers();
      continue;
    }
    if (queued.status().code() == StatusCode::kFailedPrecondition) return;  // cannot tell
    store.reset();  // a lost connection: open a new one
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
}

Status Supervisor::Spawn(Slot& slot) {
  int wake[2];
  JL_RETURN_IF_ERROR(MakePipe(wake, true, true));
  slot.generation += 1;
  slot.id = "w" + std::to_string(slot.index) + "." + std::to_string(slot.generation) + "-" +
            std::to_string(self_) + (o_.shared_store ? "@" + HostName() : std::string());
  // Everything the child needs is built before fork: it may only make async-signal-safe calls.
  std::vector<std::string> args = {"jointlab",  "worker",
                                   "--db",      o_.db_path,
                                   "--id",      slot.id,
                                   "--wake-fd", "3",
                                   "--lease",   std::to_string(o_.lease_seconds),
                                   "--threads", std::to_string(ThreadsPerWorker(o_.workers))};
  std::vector<char*> argv;
  for (std::string& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  const char* exe = o_.exe.c_str();
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  const double memory_mb = 0.0;  // ASan and TSan reserve terabytes of shadow address space
#else
  const double memory_mb = o_.worker_memory_mb;
#endif
  rlimit memory{};
  memory.rlim_cur = memory.rlim_max = static_cast<rlim_t>(memory_mb * 1024.0 * 1024.0);
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) {
    const int err = errno;
    ::close(wake[0]);
    ::close(wake[1]);
    return Status(StatusCode::kUnavailable, std::string("fork failed: ") + std::strerror(err));
  }
  if (pid == 0) {
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);  // the worker dies with the server
    if (::getppid() != parent) ::_exit(111);
    sigset_t none;
    sigemptyset(&none);
    ::sigprocmask(SIG_SETMASK, &none, nullptr);
    if (wake[0] == 3) {
      ::fcntl(3, F_SETFD, 0);
    } else if (::dup2(wake[0], 3) != 3) {
      ::_exit(112);
    }
    ::close_range(4, ~0U, 0);  // no socket, database or pipe of the server leaks into a worker
    if (memory_mb > 0 && ::setrlimit(RLIMIT_AS, &memory) != 0) ::_exit(113);
    ::execv(exe, argv.data());
    ::_exit(127);
  }
  ::close(wake[0]);
  if (slot.wake_fd >= 0) ::close(slot.wake_fd);
  slot.wake_fd = wake[1];
  slot.pid = pid;
  slot.started = Now();
  slot.killed = KillReason::kNone;
  slot.killed_job.clear();
  slot.watch = Watch{};
  slot.stopping = false;
  return Status::Ok();
}

void Supervisor::Poke() {
  const char b = 1;
  const ssize_t n = ::write(poke_[1], &b, 1);
  (void)n;
}

void Supervisor::WakeWorkers() {
  std::lock_guard<std::mutex> lock(mu_);
  const char b = 1;
  for (const Slot& s : slots_) {
    if (s.pid <= 0 || s.wake_fd < 0) continue;
    const ssize_t n = ::write(s.wake_fd, &b, 1);  // a full pipe: a wakeup is pending already
    (void)n;
  }
}

void Supervisor::CancelRunning(const std::string& job_id, const std::string& worker_id,
                               int attempt) {
  std::lock_guard<std::mutex> lock(mu_);
  for (const Slot& s : slots_) {
    if (s.pid > 0 && s.id == worker_id) {
      ::kill(s.pid, SIGUSR1);
      cancels_.push_back({job_id, worker_id, attempt, Now() + o_.cancel_grace_seconds});
      Poke();
      return;
    }
  }
}

std::vector<std::string> Supervisor::WorkerIds() const {
  std::lock_guard<std::mutex> lock(mu_);
  std::vector<std::string> ids;
  for (const Slot& s : slots_)
    if (s.pid > 0) ids.push_back(s.id);
  return ids;
}

void Supervisor::HandleExit(Slot& slot, int wait_status, bool shutting_down) {
  const std::string who = "worker " + std::to_string(slot.index);
  std::string reason = DescribeExit(who, slot.pid, wait_status);
  char limit[64];
  std::snprintf(limit, sizeof limit, "%g s",
                slot.killed == KillReason::kHung ? o_.hung_worker_seconds : o_.max_job_seconds);
  switch (slot.killed) {
    case KillReason::kCancel:
      reason = who + " was stopped with SIGKILL after a cancel request";
      break;
    case KillReason::kHung:
      reason = who + " was killed: its lease had not moved for " + limit;
      break;
    case KillReason::kTimeLimit:
    case KillReason::kNone:
      break;
  }
  if (shutting_down || slot.stopping) reason = "the server shut down before the job finished";
  const std::string id = slot.id;
  slot.pid = -1;
  if (slot.wake_fd >= 0) {
    ::close(slot.wake_fd);
    slot.wake_fd = -1;
  }
  if (slot.killed == KillReason::kTimeLimit && !shutting_down) {
    // Over its time: the job fails with the reason (running it again would take as long).
    auto job = store_->GetJob(slot.killed_job);
    const Status why(StatusCode::kDeadlineExceeded,
                     std::string("it ran longer than the time limit of ") + limit +
                         " (serve --max-job-seconds); its worker was stopped");
    const Status done =
        job.ok() ? store_->CompleteJob(slot.killed_job, slot.killed_attempt,
                                       UnsuccessfulOutcome(slot.killed_job, job->type, why))
                 : job.status();
    if (done.ok())
      Log("job " + slot.killed_job + " -> failed (" + why.message() + ")");
    else
      Log("job " + slot.killed_job + ": cannot record the time limit: " + done.ToString());
    reason = who + " was stopped: its job ran past the time limit of " + limit;
  }
  auto requeued = store_->RequeueWorkerJobs(id, reason);
  if (!requeued.ok()) {
    Log("cannot requeue the jobs of " + who + ": " + requeued.status().ToString() +
        " (their leases will expire)");
  } else {
    for (const storage::JobRecord& j : *requeued)
      Log("job " + j.id + " -> " + j.status + " (" + j.error + ")");
  }
  if (shutting_down) return;
  const bool clean = WIFEXITED(wait_status) && WEXITSTATUS(wait_status) == 0;
  if (!clean || !requeued.ok() || !requeued->empty()) Log(reason + "; restarting it");
  const double lived = Now() - slot.started;
  slot.quick_deaths = lived < 2.0 ? slot.quick_deaths + 1 : 0;
  const double delay =
      slot.quick_deaths == 0 ? 0.0 : std::min(10.0, 0.25 * std::pow(2.0, slot.quick_deaths));
  slot.restart_at = Now() + delay;
}

void Supervisor::Reap(bool shutting_down) {
  // Only the workers' own pids: the process has other children (a MAT import's), whose
  // spawner collects them itself and needs their status.
  std::lock_guard<std::mutex> lock(mu_);
  for (Slot& s : slots_) {
    if (s.pid <= 0) continue;
    int st = 0;
    const pid_t pid = ::waitpid(s.pid, &st, WNOHANG);
    if (pid == s.pid) HandleExit(s, st, shutting_down);
  }
}

bool Supervisor::CompareAndKill(Slot& slot, const std::string& job_id, int attempt,
                                KillReason why) {
  if (slot.pid <= 0 || slot.killed != KillReason::kNone) return false;
  // Frozen, the worker cannot finish this job and claim another before the check below.
  if (::kill(slot.pid, SIGSTOP) != 0) return false;
  auto job = store_->GetJob(job_id);
  const bool still = job.ok() && job->status == storage::kStatusRunning &&
                     job->attempt == attempt && job->lease_owner == slot.id;
  if (!still) {
    ::kill(slot.pid, SIGCONT);
    return false;
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    slot.killed = why;
    slot.killed_job = job_id;
    slot.killed_attempt = attempt;
  }
  ::kill(slot.pid, SIGKILL);
  return true;
}

void Supervisor::EnforceCancels() {
  std::vector<PendingCancel> due;
  {
    std::lock_guard<std::mutex> lock(mu_);
    const double now = Now();
    auto it = std::partition(cancels_.begin(), cancels_.end(),
                             [now](const PendingCancel& c) { return c.deadline > now; });
    due.assign(it, cancels_.end());
    cancels_.erase(it, cancels_.end());
  }
  for (const PendingCancel& c : due) {
    for (Slot& s : slots_) {  // the Run thread is the only one that changes slots_
      if (s.pid <= 0 || s.id != c.worker_id) continue;
      if (CompareAndKill(s, c.job_id, c.attempt, KillReason::kCancel))
        Log("job " + c.job_id + " did not stop within " + std::to_string(o_.cancel_grace_seconds) +
            " s of its cancel; killed worker " + std::to_string(s.index));
    }
  }
}

void Supervisor::WatchLeases() {
  auto leases = store_->RunningLeases();
  if (!leases.ok()) return;  // a locked or failing store decides nothing
  const double now = Now();
  for (Slot& s : slots_) {
    if (s.pid <= 0 || s.killed != KillReason::kNone) continue;
    const auto it = std::find_if(leases->begin(), leases->end(),
                                 [&](const storage::Lease& l) { return l.owner == s.id; });
    if (it == leases->end()) {
      s.watch = Watch{};
      continue;
    }
    Watch& w = s.watch;
    if (w.job_id != it->job_id || w.attempt != it->attempt) {
      w = Watch{it->job_id, it->attempt, it->deadline, now, now};
    } else if (w.lease_deadline != it->deadline) {
      w.lease_deadline = it->deadline;
      w.moved_at = now;
    }
    if (o_.max_job_seconds > 0 && now - w.first_seen > o_.max_job_seconds) {
      if (CompareAndKill(s, w.job_id, w.attempt, KillReason::kTimeLimit))
        Log("job " + w.job_id + " ran past the time limit; killed worker " +
            std::to_string(s.index));
    } else if (now - w.moved_at > o_.hung_worker_seconds) {
      if (CompareAndKill(s, w.job_id, w.attempt, KillReason::kHung))
        Log("worker " + std::to_string(s.index) + " has not renewed the lease of job " + w.job_id +
            " for " + std::to_string(static_cast<int>(now - w.moved_at)) + " s; killed it");
    }
  }
}

int Supervisor::Run(int signal_fd) {
  for (;;) {
    double next = Now() + 0.5;
    {
      std::lock_guard<std::mutex> lock(mu_);
      for (const PendingCancel& c : cancels_) next = std::min(next, c.deadline);
      for (const Slot& s : slots_)
        if (s.pid <= 0) next = std::min(next, s.restart_at);
    }
    const int timeout = static_cast<int>(std::clamp((next - Now()) * 1000.0, 0.0, 500.0)) + 1;
    pollfd fds[2] = {{signal_fd, POLLIN, 0}, {poke_[0], POLLIN, 0}};
    const int rc = ::poll(fds, 2, timeout);
    if (rc > 0 && fds[1].revents) DrainFd(poke_[0]);
    if (rc > 0 && fds[0].revents) {
      for (int sig : DrainSignalPipe(signal_fd))
        if (sig == SIGTERM || sig == SIGINT) return sig;
    }
    Reap(false);
    EnforceCancels();
    if (Now() - last_watch_ >= o_.watch_seconds) {
      last_watch_ = Now();
      WatchLeases();
    }
    bool spawned = false;
    {
      std::lock_guard<std::mutex> lock(mu_);
      const double now = Now();
      for (Slot& s : slots_) {
        if (s.pid > 0 || s.restart_at > now) continue;
        const Status st = Spawn(s);
        if (!st.ok()) {
          Log("cannot start worker " + std::to_string(s.index) + ": " + st.ToString());
          s.restart_at = now + 1.0;
        } else {
          spawned = true;
        }
      }
    }
    if (Now() - last_expired_check_ >= o_.requeue_expired_seconds) {
      last_expired_check_ = Now();
      // Only the leases of workers that are gone: a live worker's end is seen by Reap, and
      // its stalled lease by WatchLeases.
      auto expired = store_->RequeueExpired(WallNow(), WorkerIds());
      if (expired.ok() && !expired->empty()) {
        for (const storage::JobRecord& j : *expired)
          Log("job " + j.id + " -> " + j.status + " (" + j.error + ")");
        spawned = true;
      }
    }
    if (spawned) WakeWorkers();
  }
}

void Supervisor::Shutdown() {
  stop_listening_.store(true);
  if (listener_.joinable()) listener_.join();
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (Slot& s : slots_) {
      if (s.pid <= 0) continue;
      s.stopping = true;
      ::kill(s.pid, SIGTERM);
    }
  }
  const double deadline = Now() + o_.shutdown_grace_seconds;
  auto alive = [this] {
    std::lock_guard<std::mutex> lock(mu_);
    return std::any_of(slots_.begin(), slots_.end(), [](const Slot& s) { return s.pid > 0; });
  };
  while (alive() && Now() < deadline) {
    Reap(true);
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  if (alive()) {
    std::lock_guard<std::mutex> lock(mu_);
    for (Slot& s : slots_)
      if (s.pid > 0) {
        Log("worker " + std::to_string(s.index) + " did not stop in time; killing it");
        ::kill(s.pid, SIGKILL);
      }
  }
  while (alive()) {
    Reap(true);
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

}  // namespace jointlab::server
