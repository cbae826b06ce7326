#include "worker.h"

#include <poll.h>
#include <signal.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <mutex>
#include <thread>

#include <nlohmann/json.hpp>

#include "exit_codes.h"
#include "jointlab/render/renderer.h"
#include "jointlab/storage/pg_store.h"
#include "jointlab/storage/sqlite_store.h"
#include "plots.h"
#include "signals.h"
#include "stored_job.h"
#include "study_job.h"

namespace jointlab::server {

Status WorkerOptions::Validate() const {
  if (db_path.empty()) return Status::Invalid("db_path", "is empty");
  if (worker_id.empty() || worker_id.size() > 100)
    return Status::Invalid("worker_id", "must be 1..100 characters");
  auto positive = [](double v) { return std::isfinite(v) && v > 0; };
  if (!positive(lease_seconds)) return Status::Invalid("lease_seconds", "must be > 0");
  if (!positive(renew_seconds) || renew_seconds >= lease_seconds)
    return Status::Invalid("renew_seconds", "must be > 0 and shorter than the lease");
  if (!positive(progress_min_seconds))
    return Status::Invalid("progress_min_seconds", "must be > 0");
  if (!positive(progress_max_seconds) || progress_max_seconds < progress_min_seconds)
    return Status::Invalid("progress_max_seconds", "must be >= progress_min_seconds");
  if (!positive(idle_poll_seconds)) return Status::Invalid("idle_poll_seconds", "must be > 0");
  return Status::Ok();
}

namespace {

using nlohmann::json;
using SteadyClock = std::chrono::steady_clock;

double WallNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

double Mono() {
  return std::chrono::duration<double>(SteadyClock::now().time_since_epoch()).count();
}

int Millis(double s) {
  return static_cast<int>(std::lround(std::max(0.0, s) * 1000.0));
}

class Worker {
 public:
  Worker(WorkerOptions o, int signal_fd) : o_(std::move(o)), signal_fd_(signal_fd) {}

  int Run() {
    auto store = storage::OpenStore(o_.db_path);
    // An unavailable database (a restart, a failover) is waited for, once a second, until a
    // signal stops the worker.
    for (int waited = 0; !store.ok() && store.status().code() == StatusCode::kUnavailable;
         ++waited) {
      if (waited % 30 == 0)
        Log("the store is unavailable (" + store.status().ToString() + "); waiting for it");
      pollfd fd = {signal_fd_, POLLIN, 0};
      if (::poll(&fd, 1, 1000) > 0)
        for (int sig : DrainSignalPipe(signal_fd_))
          if (sig == SIGTERM || sig == SIGINT) return kExitOk;
      store = storage::OpenStore(o_.db_path);
    }
    if (!store.ok()) {
      Log("cannot open the store: " + store.status().ToString());
      return kExitUsage;
    }
    store_ = std::move(*store);
    const Status pipe = MakePipe(ctl_, true, true);
    if (!pipe.ok()) {
      Log(pipe.ToString());
      return kExitJobFailed;
    }
    control_ = std::thread([this] { ControlLoop(); });
    while (!stop_.load()) {
      auto claimed = store_->ClaimNextJob(o_.worker_id, o_.lease_seconds, WallNow(),
                                          storage::ClaimScope{{}, {kStudyType}});
      if (!claimed.ok()) {
        Log("claim failed: " + claimed.status().ToString());
        if (!WaitForWork()) break;
        continue;
      }
      if (!claimed->has_value()) {
        if (!WaitForWork()) break;
        continue;
      }
      RunOne(**claimed);
    }
    quit_.store(true);
    Poke();
    control_.join();
    ::close(ctl_[0]);
    ::close(ctl_[1]);
    return kExitOk;
  }

 private:
  void Log(const std::string& msg) const {
    std::fprintf(stderr, "jointlab worker %s: %s\n", o_.worker_id.c_str(), msg.c_str());
  }

  // Wakes the main thread's idle wait.
  void Poke() {
    const char b = 1;
    const ssize_t n = ::write(ctl_[1], &b, 1);
    (void)n;
  }

  // Waits for a wakeup from the supervisor, a stop, or the idle timeout. False: stop now.
  bool WaitForWork() {
    pollfd fds[2] = {{ctl_[0], POLLIN, 0}, {o_.wake_fd, POLLIN, 0}};
    const nfds_t n = o_.wake_fd >= 0 ? 2 : 1;
    const int rc = ::poll(fds, n, Millis(o_.idle_poll_seconds));
    if (rc > 0) {
      if (fds[0].revents) DrainFd(ctl_[0]);
      if (n == 2 && fds[1].revents) {
        const bool writer_alive = DrainFd(o_.wake_fd) && !(fds[1].revents & (POLLHUP | POLLERR));
        if (!writer_alive && o_.exit_when_orphaned) {
          Log("the server is gone; exiting");
          stop_.store(true);
        }
      }
    }
    return !stop_.load();
  }

  void RunOne(const storage::JobRecord& job) {
    const double t0 = Mono();
    {
      std::lock_guard<std::mutex> lock(job_mu_);
      active_ = true;
      job_id_ = job.id;
      attempt_ = job.attempt;
      last_progress_write_ = t0;  // a job shorter than progress_min_seconds writes none
      last_renew_ = t0;
      user_cancel_.store(false);
      lost_.store(false);
      completing_.store(false);
      cancel_.store(stop_.load());
      {
        std::lock_guard<std::mutex> plock(progress_mu_);
        latest_ = Progress{"starting", 0, 0.0, 0, ""};
        dirty_ = true;
      }
    }
    Poke();
    StoredJobHooks hooks;
    hooks.on_progress = [this](const Progress& p) {
      std::lock_guard<std::mutex> plock(progress_mu_);
      latest_ = p;
      dirty_ = true;
    };
    hooks.cancel = &cancel_;
    hooks.threads = o_.threads;
    hooks.render_plots = [this](const JobSpec& spec, const JobOutput& out) {
      return RenderPlots(spec, out);
    };
    bool stopped = false;
    storage::JobOutcome outcome = RunStoredJob(job, *store_, hooks, WallNow(), &stopped);
    // The control thread keeps renewing the lease until the outcome is stored (or given up):
    // a slow or locked store while completing must not let the lease lapse.
    struct EndWatch {
      Worker* w;
      void Done() {
        std::lock_guard<std::mutex> lock(w->job_mu_);  // waits for a control-thread write
        w->active_ = false;
      }
      ~EndWatch() { Done(); }
    } end_watch{this};
    char took[32];
    std::snprintf(took, sizeof took, "%.2f s", Mono() - t0);
    const std::string what = "job " + job.id + " attempt " + std::to_string(job.attempt);
    if (lost_.load()) {
      Log(what + ": no longer ours (requeued or finished elsewhere); outcome dropped");
      return;
    }
    if (stopped && stop_.load() && !user_cancel_.load()) {
      // Back to the queue without spending the attempt; if that fails the supervisor requeues
      // it as an orphan (which does count the attempt).
      const Status released =
          store_->ReleaseJob(job.id, job.attempt, o_.worker_id,
                             "the server shut down; requeued without counting the attempt");
      Log(what + ": stopped for shutdown after " + took +
          (released.ok() ? "; back in the queue, attempt not counted"
                         : "; left for the server to requeue (" + released.ToString() + ")"));
      return;
    }
    Status st;
    // From here a refused renewal or progress write is the completion's own doing (or a loss
    // that CompleteJob reports itself): the control thread stops writing without a word.
    completing_.store(true);
    for (int tries = 0; tries < 60; ++tries) {
      st = store_->CompleteJob(job.id, job.attempt, outcome);
      if (st.ok() || st.code() != StatusCode::kUnavailable) break;
      // Said once: a busy or full database is waited for (the lease is renewed meanwhile).
      if (tries == 0)
        Log(what + ": cannot store the outcome yet (" + st.ToString() + "); retrying");
      std::this_thread::sleep_for(std::chrono::milliseconds(500));
    }
    if (!st.ok() &&
        (st.code() == StatusCode::kInvalidArgument || st.code() == StatusCode::kInternal)) {
      // The outcome itself cannot be stored (a bug): the job fails with the reason rather than
      // running again and again.
      Log(what + ": outcome not stored: " + st.ToString() + "; failing the job");
      outcome = UnsuccessfulOutcome(
          job.id, job.type,
          Status(StatusCode::kInternal, "its result could not be stored: " + st.ToString()));
      st = store_->CompleteJob(job.id, job.attempt, outcome);
    }
    end_watch.Done();
    if (st.ok()) {
      Log(what + ": " + outcome.status + " in " + took +
          (outcome.error.empty() ? "" : " (" + outcome.error + ")"));
    } else {
      Log(what + ": outcome not stored: " + st.ToString());
    }
  }

  // The standard plots of a finished run, drawn with this process's one renderer (created at
  // the first job that needs it and kept: a context costs about 60 ms). A plot that cannot be
  // drawn is left out and logged; the job's result does not depend on it.
  std::vector<RenderedPlot> RenderPlots(const JobSpec& spec, const JobOutput& out) {
    std::vector<RenderedPlot> done;
    if (!renderer_ && !renderer_failed_) {
      auto r = render::Renderer::Create();
      if (r.ok()) {
        renderer_ = std::move(*r);
      } else {
        renderer_failed_ = true;
        Log("no plots: the renderer cannot start: " + r.status().ToString());
      }
    }
    if (!renderer_) return done;
    for (StandardPlot& p : StandardPlots(spec, out)) {
      auto png = renderer_->RenderPng(p.spec);
      if (!png.ok()) {
        Log("plot " + p.name + " not drawn: " + png.status().ToString());
        continue;
      }
      done.push_back(RenderedPlot{p.name, p.title, p.spec.width, p.spec.height, std::move(*png)});
    }
    return done;
  }

  // The second thread: signals, progress, lease and cancel, with its own store connection.
  void ControlLoop() {
    auto opened = storage::OpenStore(o_.db_path);
    if (!opened.ok()) Log("control thread: cannot open the store: " + opened.status().ToString());
    std::unique_ptr<storage::Store> store = opened.ok() ? std::move(*opened) : nullptr;
    bool check_now = false;
    while (!quit_.load()) {
      pollfd fd = {signal_fd_, POLLIN, 0};
      const int rc = ::poll(&fd, 1, 100);
      if (rc > 0) {
        for (int sig : DrainSignalPipe(signal_fd_)) {
          if (sig == SIGTERM) {
            stop_.store(true);
            cancel_.store(true);
            Poke();
          } else if (sig == SIGUSR1) {
            check_now = true;
          }
        }
      }
      if (!store) continue;
      std::lock_guard<std::mutex> lock(job_mu_);
      if (!active_) {
        check_now = false;
        continue;
      }
      const double now = Mono();
      bool dirty;
      Progress p;
      {
        std::lock_guard<std::mutex> plock(progress_mu_);
        dirty = dirty_;
        p = latest_;
      }
      const double since = now - last_progress_write_;
      if (check_now || since >= o_.progress_max_seconds ||
          (dirty && since >= o_.progress_min_seconds)) {
        check_now = false;
        json pj = {{"phase", p.phase}, {"iteration", p.iteration}, {"updated_at", WallNow()}};
        pj["objective"] = std::isfinite(p.objective) ? json(p.objective) : json(nullptr);
        if (p.total > 0) pj["total"] = p.total;
        if (!p.stage.empty()) pj["stage"] = p.stage;
        auto r = store->UpdateProgress(job_id_, attempt_, pj.dump());
        last_progress_write_ = now;
        if (r.ok()) {
          {
            std::lock_guard<std::mutex> plock(progress_mu_);
            dirty_ = false;
          }
          if (*r && !user_cancel_.load()) {
            user_cancel_.store(true);
            cancel_.store(true);
            Log("job " + job_id_ + ": cancel requested; stopping at the next iteration");
          }
        } else if (r.status().code() == StatusCode::kFailedPrecondition) {
          LoseJob(r.status());
        }
      }
      if (now - last_renew_ >= o_.renew_seconds && !lost_.load()) {
        const Status st =
            store->RenewLease(job_id_, attempt_, o_.worker_id, WallNow() + o_.lease_seconds);
        if (st.ok()) {
          last_renew_ = now;
        } else if (st.code() == StatusCode::kFailedPrecondition) {
          LoseJob(st);
        } else {
          Log("lease renewal failed (will retry): " + st.ToString());
        }
      }
    }
  }

  void LoseJob(const Status& why) {
    // While the outcome is being stored, "no longer running" is that outcome (a renewal that
    // raced the completion's commit); CompleteJob's own answer says whether the job was ours.
    if (completing_.load()) return;
    if (lost_.exchange(true)) return;
    cancel_.store(true);
    Log("job " + job_id_ + ": " + why.message() + "; stopping it");
  }

  WorkerOptions o_;
  int signal_fd_;
  int ctl_[2] = {-1, -1};
  std::unique_ptr<storage::Store> store_;
  std::unique_ptr<render::Renderer> renderer_;  // main thread only
  bool renderer_failed_ = false;
  std::thread control_;
  std::atomic<bool> stop_{false};    // SIGTERM or orphaned: leave after this job
  std::atomic<bool> quit_{false};    // the control thread ends
  std::atomic<bool> cancel_{false};  // the running job stops at its next safe point
  std::atomic<bool> user_cancel_{false};
  std::atomic<bool> lost_{false};

  std::mutex job_mu_;  // the job the control thread looks after
  bool active_ = false;
  std::atomic<bool> completing_{false};  // RunOne is storing the outcome
  std::string job_id_;
  int attempt_ = 0;
  double last_progress_write_ = 0;
  double last_renew_ = 0;

  std::mutex progress_mu_;
  Progress latest_;
  bool dirty_ = false;
};

constexpr const char* kWorkerHelp =
    "usage: jointlab worker --db PATH --id WORKER_ID [--wake-fd FD] [--lease SECONDS]\n"
    "                       [--threads N]\n"
    "Internal: a worker process of `jointlab serve`, started by its supervisor.\n";

bool ParseDouble(const std::string& s, double& v) {
  char* end = nullptr;
  v = std::strtod(s.c_str(), &end);
  return !s.empty() && end && *end == '\0' && std::isfinite(v);
}

}  // namespace

int RunWorker(const WorkerOptions& options) {
  const Status valid = options.Validate();
  if (!valid.ok()) {
    std::fprintf(stderr, "jointlab worker: %s\n", valid.ToString().c_str());
    return kExitUsage;
  }
  ::signal(SIGINT, SIG_IGN);
  ::signal(SIGXFSZ, SIG_IGN);  // past a file size limit a write fails (an error), not the worker
  auto sig = InstallSignalPipe({SIGTERM, SIGUSR1});
  if (!sig.ok()) {
    std::fprintf(stderr, "jointlab worker: %s\n", sig.status().ToString().c_str());
    return kExitJobFailed;
  }
  Worker w(options, *sig);
  return w.Run();
}

int WorkerCommand(const std::vector<std::string>& args) {
  WorkerOptions o;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--help" || a == "-h") {
      std::fputs(kWorkerHelp, stdout);
      return kExitOk;
    }
    if (i + 1 >= args.size() ||
        (a != "--db" && a != "--id" && a != "--wake-fd" && a != "--lease" && a != "--threads")) {
      std::fprintf(stderr, "jointlab worker: unknown or incomplete option %s\n%s", a.c_str(),
                   kWorkerHelp);
      return kExitUsage;
    }
    const std::string& v = args[++i];
    double d = 0;
    if (a == "--db") {
      o.db_path = v;
    } else if (a == "--id") {
      o.worker_id = v;
    } else if (a == "--wake-fd") {
      if (!ParseDouble(v, d) || d < 0 || d > 65535 || d != std::floor(d)) {
        std::fprintf(stderr, "jointlab worker: --wake-fd: not a file descriptor: %s\n", v.c_str());
        return kExitUsage;
      }
      o.wake_fd = static_cast<int>(d);
    } else if (a == "--threads") {
      if (!ParseDouble(v, d) || d < 1 || d > 64 || d != std::floor(d)) {
        std::fprintf(stderr, "jointlab worker: --threads: not 1..64: %s\n", v.c_str());
        return kExitUsage;
      }
      o.threads = static_cast<int>(d);
    } else {
      if (!ParseDouble(v, d)) {
        std::fprintf(stderr, "jointlab worker: --lease: not a number: %s\n", v.c_str());
        return kExitUsage;
      }
      o.lease_seconds = d;
      o.renew_seconds = std::min(o.renew_seconds, d / 4);
    }
  }
  return RunWorker(o);
}

}  // namespace jointlab::server
