#include "events.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>

#include "jointlab/storage/pg_store.h"
#include "jointlab/storage/sqlite_store.h"

namespace jointlab::api {
namespace {

double Mono() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::chrono::microseconds Us(double s) {
  return std::chrono::microseconds(static_cast<long long>(std::max(0.0, s) * 1e6));
}

// What a running job shows, apart from its progress.
std::string StateOf(const storage::JobRecord& j) {
  return j.status + "|" + std::to_string(j.attempt) + "|" + (j.cancel_requested ? "c" : "-");
}

// The oldest queued jobs looked at on each poll: claims are oldest first, so a later one
// cannot run before them (cancelled ones are published by the handler that cancels).
constexpr size_t kWatchedPerPoll = 16;
constexpr size_t kMaxWatched = 10000;

}  // namespace

Status EventHubOptions::Validate() const {
  if (db_path.empty()) return Status::Invalid("db_path", "is empty");
  auto positive = [](double v) { return std::isfinite(v) && v > 0 && v <= 86400; };
  if (!positive(poll_seconds)) return Status::Invalid("poll_seconds", "must be within 0..86400");
  if (max_streams < 1 || max_streams > 1024)
    return Status::Invalid("max_streams", "must be within 1..1024");
  if (ring_size < 16 || ring_size > (1u << 20))
    return Status::Invalid("ring_size", "must be within 16..1048576");
  if (ring_bytes < (16u << 10) || ring_bytes > (1u << 30))
    return Status::Invalid("ring_bytes", "must be within 16 KiB..1 GiB");
  if (!positive(keepalive_seconds))
    return Status::Invalid("keepalive_seconds", "must be within 0..86400");
  if (!positive(max_stream_seconds))
    return Status::Invalid("max_stream_seconds", "must be within 0..86400");
  if (!summarize) return Status::Invalid("summarize", "is not set");
  return Status::Ok();
}

// --- Streams --------------------------------------------------------------------------------

EventStream::EventStream(EventHub* hub, std::string job, uint64_t after, double deadline)
    : hub_(hub), job_(std::move(job)), after_(after), deadline_(deadline) {}

EventStream::~EventStream() {
  std::lock_guard<std::mutex> lock(hub_->mu_);
  --hub_->open_;
}

std::vector<JobEvent> EventStream::Next(double timeout_seconds, bool& ended) {
  std::vector<JobEvent> out;
  std::unique_lock<std::mutex> lock(hub_->mu_);
  const double now = Mono();
  const double until = std::min(now + timeout_seconds, deadline_);
  auto collect = [&] {
    if (hub_->ring_.empty() || hub_->seq_ <= after_) return;
    if (hub_->ring_.front().seq > after_ + 1) {
      out.push_back(JobEvent{hub_->ring_.front().seq - 1, "resync", "", "{}"});
      after_ = hub_->ring_.front().seq - 1;
    }
    // The ring is sorted by seq: skip to the first event after after_.
    auto it = std::upper_bound(hub_->ring_.begin(), hub_->ring_.end(), after_,
                               [](uint64_t s, const JobEvent& e) { return s < e.seq; });
    for (; it != hub_->ring_.end(); ++it)
      if (job_.empty() || it->job_id == job_ || it->name == "resync") out.push_back(*it);
    after_ = hub_->seq_;
  };
  for (;;) {
    collect();
    ended = hub_->shutdown_ || Mono() >= deadline_;
    if (!out.empty() || ended) return out;
    const double left = until - Mono();
    if (left <= 0) return out;
    hub_->cv_.wait_for(lock, Us(left));
  }
}

// --- The hub --------------------------------------------------------------------------------

EventHub::EventHub(const EventHubOptions& options) : o_(options) {}

Result<std::unique_ptr<EventHub>> EventHub::Create(const EventHubOptions& options) {
  JL_RETURN_IF_ERROR(options.Validate());
  std::unique_ptr<EventHub> hub(new EventHub(options));
  EventHub* h = hub.get();
  hub->poller_ = std::thread([h] { h->PollLoop(); });
  return hub;
}

EventHub::~EventHub() {
  Shutdown();
  if (poller_.joinable()) poller_.join();
}

void EventHub::Shutdown() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    shutdown_ = true;
  }
  cv_.notify_all();
}

int EventHub::OpenStreams() const {
  std::lock_guard<std::mutex> lock(mu_);
  return open_;
}

std::unique_ptr<EventStream> EventHub::Open(const std::string& job_id) {
  std::lock_guard<std::mutex> lock(mu_);
  if (shutdown_ || open_ >= o_.max_streams) return nullptr;
  ++open_;
  return std::unique_ptr<EventStream>(
      new EventStream(this, job_id, seq_, Mono() + o_.max_stream_seconds));
}

void EventHub::Emit(const std::string& name, const std::string& job_id, std::string data) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    auto bytes = [](const JobEvent& e) {
      return sizeof(JobEvent) + e.name.size() + e.job_id.size() + e.data.size();
    };
    ring_.push_back(JobEvent{++seq_, name, job_id, std::move(data)});
    ring_bytes_ += bytes(ring_.back());
    // The newest event always stays, however large.
    while (ring_.size() > 1 && (ring_.size() > o_.ring_size || ring_bytes_ > o_.ring_bytes)) {
      ring_bytes_ -= bytes(ring_.front());
      ring_.pop_front();
    }
  }
  cv_.notify_all();
}

void EventHub::Publish(const std::string& name, const storage::JobRecord& job,
                       storage::Store& store) {
  std::string data = o_.summarize(job, store);
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (name == "job_created" && queued_.size() < kMaxWatched) queued_.insert(job.id);
    if (name == "job_finished") queued_.erase(job.id);
  }
  Emit(name, job.id, std::move(data));
}

void EventHub::PollLoop() {
  std::unique_ptr<storage::Store> store;
  double next_open = 0;
  for (;;) {
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait_for(lock, Us(o_.poll_seconds), [this] { return shutdown_; });
      if (shutdown_) return;
    }
    if (!store) {
      if (Mono() < next_open) continue;
      storage::SqliteOptions so;
      so.cache_kib = 256;  // the poller reads a few rows per poll
      auto s = storage::OpenStore(o_.db_path, so);
      if (!s.ok()) {
        std::fprintf(stderr, "jointlab serve: events: cannot open the store: %s\n",
                     s.status().ToString().c_str());
        next_open = Mono() + 5.0;
        continue;
      }
      store = std::move(*s);
    }
    try {
      PollOnce(*store);
    } catch (...) {
      // An allocation failure: the next poll tries again.
    }
  }
}

void EventHub::PollOnce(storage::Store& store) {
  storage::JobFilter f;
  f.status = storage::kStatusRunning;
  f.limit = 1000;
  f.documents = false;
  auto page = store.ListJobs(f);
  if (!page.ok()) return;  // busy: the next poll sees the same changes
  std::map<std::string, std::string> now_running, now_progress;
  bool listened;
  {
    std::lock_guard<std::mutex> lock(mu_);
    listened = open_ > 0;
  }
  if (!listened) {
    // Nobody listens (a stream starts at the events after it opens): keep what runs and what
    // it last reported, so that the first stream sees only changes, without reading every
    // job that changed (the queued jobs stay watched). A front end of a busy shared store
    // spends one query a poll on events then.
    for (const storage::JobRecord& j : page->jobs) {
      now_running[j.id] = StateOf(j);
      now_progress[j.id] = j.progress_json;
    }
    running_.swap(now_running);
    progress_.swap(now_progress);
    return;
  }
  for (const storage::JobRecord& j : page->jobs) {
    const std::string state = StateOf(j);
    now_running[j.id] = state;
    now_progress[j.id] = j.progress_json;
    const auto was = running_.find(j.id);
    if (was == running_.end() || was->second != state) {
      Publish("job_updated", j, store);  // started, or cancel requested, or a new attempt
    } else if (progress_[j.id] != j.progress_json) {
      Emit("job_progress", j.id, o_.summarize(j, store));
    }
  }
  // Jobs that were running and are not any more: finished, or back in the queue.
  for (const auto& [id, state] : running_) {
    if (now_running.count(id)) continue;
    auto j = store.GetJob(id);
    if (!j.ok()) continue;
    Publish(storage::IsTerminalJobStatus(j->status) ? "job_finished" : "job_updated", *j, store);
    if (j->status == storage::kStatusQueued) {
      std::lock_guard<std::mutex> lock(mu_);
      queued_.insert(id);
    }
  }
  // The oldest watched queued jobs: one that started is running (seen above, or next time);
  // one that already ended, between two polls, is finished.
  std::vector<std::string> watch;
  {
    std::lock_guard<std::mutex> lock(mu_);
    for (auto it = queued_.begin(); it != queued_.end() && watch.size() < kWatchedPerPoll; ++it)
      watch.push_back(*it);
  }
  for (const std::string& id : watch) {
    const bool seen_running = now_running.count(id) > 0;
    bool drop = seen_running;
    if (!seen_running) {
      auto j = store.GetJob(id);
      if (!j.ok()) {
        drop = j.status().code() == StatusCode::kNotFound;
      } else if (storage::IsTerminalJobStatus(j->status)) {
        if (!running_.count(id)) Publish("job_finished", *j, store);
        drop = true;
      } else if (j->status == storage::kStatusRunning) {
        drop = true;  // the next poll lists it as running
      }
    }
    if (drop) {
      std::lock_guard<std::mutex> lock(mu_);
      queued_.erase(id);
    }
  }
  running_.swap(now_running);
  progress_.swap(now_progress);
}

}  // namespace jointlab::api
