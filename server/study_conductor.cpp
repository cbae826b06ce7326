#include "study_conductor.h"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <set>

#include "jointlab/storage/pg_store.h"
#include "jointlab/storage/sqlite_store.h"
#include "jointlab/study/table.h"

namespace jointlab::server {

using nlohmann::json;

namespace {

double WallNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

double MonoNow() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

const storage::ClaimScope kStudies{{kStudyType}, {}};

std::string HostName() {
  char buf[256] = {};
  if (::gethostname(buf, sizeof buf - 1) != 0 || buf[0] == '\0') return "host";
  return buf;
}

}  // namespace

struct StudyConductor::Owned {
  storage::JobRecord rec;
  PreparedStudy study;
  ChildCache cache;
  double renewed_at = 0;            // monotonic
  std::set<std::string> cancelled;  // children a cancel was sent to
  std::string progress;             // the last progress written
};

Status StudyConductorOptions::Validate() const {
  if (db_path.empty()) return Status::Invalid("db_path", "is empty");
  if (!(lease_seconds >= 1 && lease_seconds <= 3600))
    return Status::Invalid("lease_seconds", "must be within 1..3600");
  if (!(renew_seconds > 0 && renew_seconds * 3 <= lease_seconds))
    return Status::Invalid("renew_seconds", "must be > 0 and at most a third of lease_seconds");
  if (!(tick_seconds >= 0.01 && tick_seconds <= 60))
    return Status::Invalid("tick_seconds", "must be within 0.01..60");
  if (child_max_attempts < 1 || child_max_attempts > 100)
    return Status::Invalid("child_max_attempts", "must be within 1..100");
  return Status::Ok();
}

Result<std::unique_ptr<StudyConductor>> StudyConductor::Create(const StudyConductorOptions& o) {
  JL_RETURN_IF_ERROR(o.Validate());
  return std::unique_ptr<StudyConductor>(new StudyConductor(o));
}

StudyConductor::StudyConductor(const StudyConductorOptions& o)
    : o_(o), owner_("study-" + std::to_string(::getpid()) + "@" + HostName()) {}

StudyConductor::~StudyConductor() {
  Stop();
}

void StudyConductor::Start() {
  std::lock_guard<std::mutex> lock(mu_);
  if (started_) return;
  started_ = true;
  thread_ = std::thread([this] { Loop(); });
}

void StudyConductor::Wake() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    woken_ = true;
  }
  cv_.notify_all();
}

void StudyConductor::Stop() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  if (thread_.joinable()) thread_.join();
}

StudyConductorReport StudyConductor::Report() const {
  std::lock_guard<std::mutex> lock(mu_);
  return report_;
}

void StudyConductor::Note(const Status& st) {
  if (st.ok()) return;
  std::lock_guard<std::mutex> lock(mu_);
  report_.last_error = st.ToString();
}

void StudyConductor::Loop() {
  std::unique_ptr<storage::Store> store;
  std::vector<Owned> owned;
  for (;;) {
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait_for(lock, std::chrono::duration<double>(o_.tick_seconds),
                   [this] { return stop_ || woken_; });
      if (stop_) return;
      woken_ = false;
    }
    if (!store) {
      auto s = storage::OpenStore(o_.db_path);
      if (!s.ok()) {
        Note(s.status());
        continue;
      }
      store = std::move(*s);
    }
    ClaimStudies(*store, owned);
    for (size_t i = 0; i < owned.size();) {
      if (Advance(*store, owned[i]))
        ++i;
      else
        owned.erase(owned.begin() + static_cast<long>(i));
    }
  }
}

void StudyConductor::ClaimStudies(storage::Store& store, std::vector<Owned>& owned) {
  for (int k = 0; k < 100; ++k) {
    auto c = store.ClaimNextJob(owner_, o_.lease_seconds, WallNow(), kStudies);
    if (!c.ok()) {
      Note(c.status());
      return;
    }
    if (!c->has_value()) return;
    Owned s;
    s.rec = **c;
    s.renewed_at = MonoNow();
    {
      std::lock_guard<std::mutex> lock(mu_);
      ++report_.claimed;
    }
    auto study = LoadStudy(s.rec.spec_json);
    if (!study.ok()) {
      storage::JobOutcome o;
      o.status = storage::kStatusFailed;
      o.error = study.status().ToString();
      o.error_code = "internal";
      o.result_json = json{{"id", s.rec.id},
                           {"type", kStudyType},
                           {"status", o.status},
                           {"error", {{"code", o.error_code}, {"message", o.error}}}}
                          .dump();
      Note(store.CompleteJob(s.rec.id, s.rec.attempt, o));
      continue;
    }
    s.study = std::move(*study);
    owned.push_back(std::move(s));
  }
}

bool StudyConductor::Complete(storage::Store& store, Owned& s,
                              const std::vector<study::ConfigState>& configs, bool cancelled) {
  const storage::JobOutcome o = StudyOutcome(s.rec.id, s.study, configs, cancelled, o_.draw);
  const Status st = store.CompleteJob(s.rec.id, s.rec.attempt, o);
  if (!st.ok() && st.code() != StatusCode::kFailedPrecondition) {
    Note(st);
    return true;  // tried again at the next tick
  }
  std::lock_guard<std::mutex> lock(mu_);
  ++report_.completed;
  return false;
}

bool StudyConductor::Advance(storage::Store& store, Owned& s) {
  if (MonoNow() - s.renewed_at >= o_.renew_seconds) {
    const Status r =
        store.RenewLease(s.rec.id, s.rec.attempt, owner_, WallNow() + o_.lease_seconds);
    if (r.code() == StatusCode::kFailedPrecondition) return false;  // no longer ours
    if (r.ok()) s.renewed_at = MonoNow();
    Note(r);
  }
  auto rec = store.GetJob(s.rec.id);
  if (!rec.ok()) {
    Note(rec.status());
    return rec.status().code() != StatusCode::kNotFound;
  }
  if (rec->status != storage::kStatusRunning || rec->attempt != s.rec.attempt ||
      rec->lease_owner != owner_)
    return false;
  auto configs = ReadChildren(store, s.study, s.rec.id, &s.cache);
  if (!configs.ok()) {
    Note(configs.status());
    return true;
  }
  if (rec->cancel_requested) {
    // Cancel every child still queued or running, once; the study ends when they all have.
    bool all_ended = true;
    for (const study::ConfigState& c : *configs)
      for (const study::ChildState& ch : c.children) {
        if (storage::IsTerminalJobStatus(ch.status)) continue;
        all_ended = false;
        if (!s.cancelled.insert(ch.id).second) continue;
        auto after = store.RequestCancel(ch.id);
        if (after.ok() && after->status == storage::kStatusRunning && o_.cancel_running)
          o_.cancel_running(*after);
      }
    return all_ended ? Complete(store, s, *configs, true) : true;
  }
  // A Bayesian step may compute for a while: it keeps the lease, and it gives way to a stop, a
  // cancel or a lost lease within a block of candidates.
  double looked_at = MonoNow();
  auto keep_going = [&]() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (stop_) return false;
    }
    const double now = MonoNow();
    if (now - s.renewed_at >= o_.renew_seconds) {
      const Status r =
          store.RenewLease(s.rec.id, s.rec.attempt, owner_, WallNow() + o_.lease_seconds);
      if (r.code() == StatusCode::kFailedPrecondition) return false;  // no longer ours
      if (r.ok()) s.renewed_at = MonoNow();
      Note(r);
    }
    if (now - looked_at >= o_.renew_seconds) {
      looked_at = now;
      auto j = store.GetJob(s.rec.id);
      if (j.ok() && (j->cancel_requested || j->status != storage::kStatusRunning)) return false;
    }
    return true;
  };
  const study::StudyStep step = study::PlanStudy(s.study.spec, *configs, keep_going);
  if (step.interrupted) return true;  // stopping, cancelled or lost: the next tick sees which
  if (!step.add.empty()) {
    auto jobs = ChildJobs(s.study, s.rec.id, step.add, static_cast<int>(configs->size()),
                          o_.child_max_attempts);
    if (!jobs.ok()) {
      // A proposal no child can run (never for a checked grid): the study says why and ends.
      storage::JobOutcome o = StudyOutcome(s.rec.id, s.study, *configs, false, {});
      o.status = storage::kStatusFailed;
      o.error = jobs.status().ToString();
      o.error_code = "invalid_argument";
      Note(store.CompleteJob(s.rec.id, s.rec.attempt, o));
      return false;
    }
    auto made = store.CreateJobs(*jobs);
    if (!made.ok()) {
      Note(made.status());
      return true;
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      report_.children += static_cast<int64_t>(made->size());
    }
    if (o_.wake_workers) o_.wake_workers();
    if (o_.on_queued) o_.on_queued(*made, store);
    return true;  // the next tick reads them back
  }
  // Progress: children ended of those the study will run.
  int64_t ended = 0, queued = 0;
  for (const study::ConfigState& c : *configs)
    for (const study::ChildState& ch : c.children) {
      ++queued;
      ended += storage::IsTerminalJobStatus(ch.status) ? 1 : 0;
    }
  const std::vector<int> rank = study::Ranking(s.study.spec, *configs);
  const double best = rank.empty() ? NAN
                                   : study::MetricSummary((*configs)[static_cast<size_t>(rank[0])],
                                                          s.study.spec.objective)
                                         .mean;
  json pj = {{"phase", "study"},
             {"iteration", ended},
             {"total", std::max<int64_t>(queued, s.study.spec.Jobs())},
             {"objective", std::isfinite(best) ? json(best) : json(nullptr)}};
  const std::string text = pj.dump();
  if (text != s.progress) {
    pj["updated_at"] = WallNow();
    auto cancel = store.UpdateProgress(s.rec.id, s.rec.attempt, pj.dump());
    if (cancel.ok()) s.progress = text;
    if (!cancel.ok() && cancel.status().code() == StatusCode::kFailedPrecondition) return false;
    if (cancel.ok() && *cancel) return true;  // the next tick cascades the cancel
  }
  if (step.done) return Complete(store, s, *configs, false);
  return true;
}

}  // namespace jointlab::server
