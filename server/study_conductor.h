// The study conductor: one thread of the server that runs studies. Studies are jobs of their
// own type, which workers never claim; the conductor claims them (lease owner "study-PID"),
// queues their children as ordinary jobs (parent = the study) a plan step at a time, follows
// them, and completes the study once every child has ended. It keeps no state of its own that
// the store does not have: a study it claims again (after a server restart) is rebuilt from
// its children. A cancel of the study cancels every child still queued or running, then ends it.
//
// Threads: Start, Wake and Stop may be called from any thread; the store connection belongs to
// the conductor's own thread.
#pragma once

#include <atomic>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "jointlab/status.h"
#include "jointlab/storage/store.h"
#include "study_job.h"

namespace jointlab::server {

/// How the conductor runs.
struct StudyConductorOptions {
  std::string db_path;          ///< the conductor opens its own store connection
  double lease_seconds = 10.0;  ///< lease taken on a study, renewed every renew_seconds
  double renew_seconds = 2.0;
  double tick_seconds = 0.5;           ///< how often owned studies are looked at (also on Wake)
  int child_max_attempts = 3;          ///< NewJob::max_attempts of the children, 1..100
  std::function<void()> wake_workers;  ///< children were queued; may be empty
  /// Children were queued: announce them (the event stream's job_created), with the
  /// conductor's store connection, on its thread; may be empty.
  std::function<void(const std::vector<storage::JobRecord>&, storage::Store&)> on_queued;
  /// A cancel was requested for a running child (tell its worker); may be empty.
  std::function<void(const storage::JobRecord&)> cancel_running;
  PlotDrawer draw;  ///< the study's plots; empty: none

  /// Every field in range; the status names the first that is not.
  Status Validate() const;
};

/// What the conductor did, for logs and tests.
struct StudyConductorReport {
  int64_t claimed = 0;     ///< studies claimed (again after a restart too)
  int64_t children = 0;    ///< children queued
  int64_t completed = 0;   ///< studies ended (any status)
  std::string last_error;  ///< the last store error seen, or ""
};

/// See the top of this file.
class StudyConductor {
 public:
  static Result<std::unique_ptr<StudyConductor>> Create(const StudyConductorOptions& options);
  ~StudyConductor();  ///< Stop()
  StudyConductor(const StudyConductor&) = delete;
  StudyConductor& operator=(const StudyConductor&) = delete;

  /// Starts the thread (once).
  void Start();
  /// Looks at the studies now (a study was submitted or cancelled). Any thread.
  void Wake();
  /// Ends the thread; owned studies stay running in the store (their leases lapse, the next
  /// server claims them again). Idempotent.
  void Stop();
  /// The lease owner of the studies this conductor runs.
  const std::string& owner_id() const { return owner_; }
  /// What it did so far.
  StudyConductorReport Report() const;

 private:
  struct Owned;
  explicit StudyConductor(const StudyConductorOptions& options);
  void Loop();
  void ClaimStudies(storage::Store& store, std::vector<Owned>& owned);
  /// False when the study is no longer this conductor's (ended, or taken from it).
  bool Advance(storage::Store& store, Owned& s);
  bool Complete(storage::Store& store, Owned& s, const std::vector<study::ConfigState>& configs,
                bool cancelled);
  void Note(const Status& st);

  StudyConductorOptions o_;
  std::string owner_;
  std::thread thread_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  bool woken_ = false, stop_ = false, started_ = false;
  StudyConductorReport report_;
};

}  // namespace jointlab::server
