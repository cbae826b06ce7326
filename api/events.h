// Server-sent events of GET /api/v1/events: what happens to jobs, as it happens.
//
// The hub keeps the last events in a ring with increasing sequence numbers. Handlers publish
// what they do themselves (a job created, a queued job cancelled); one poller thread with its
// own store connection looks at the running jobs a few times a second, while anyone listens,
// and publishes their progress, their start, and their end (workers write those into the
// store from other processes). Every event's data is the job's summary (the list form).
//
// Each open stream holds an HTTP request thread, so their number is bounded (the caller gets
// none past the limit and answers 503), every stream ends after `max_stream_seconds` (the
// browser reconnects by itself), and Shutdown() ends them all at once.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "jointlab/status.h"
#include "jointlab/storage/records.h"
#include "jointlab/storage/store.h"

namespace jointlab::api {

/// How the event hub runs.
struct EventHubOptions {
  std::string db_path;         ///< the poller opens its own store connection
  double poll_seconds = 0.25;  ///< how often running jobs are looked at (while listened to)
  int max_streams = 4;         ///< open streams at most
  size_t ring_size = 4096;     ///< events kept for streams that fall behind, at most
  /// ... and at most this many bytes of them (name, id and data): the memory the ring holds is
  /// bounded whatever the events carry, and it is reached within minutes of a busy server, so
  /// that its filling is not read as growth later (a behind stream gets `resync`).
  size_t ring_bytes = 512u << 10;
  double keepalive_seconds = 1.0;   ///< a comment line when nothing happened for this long
  double max_stream_seconds = 600;  ///< a stream ends after this (the client reconnects)
  /// The summary JSON text of a job for an event's data (with its key figures when done),
  /// using the caller's store connection.
  std::function<std::string(const storage::JobRecord&, storage::Store&)> summarize;

  /// Every field in range; the status names the first that is not.
  Status Validate() const;
};

/// One event: a sequence number, its SSE name and the job it is about.
struct JobEvent {
  uint64_t seq = 0;
  std::string name;  ///< job_created, job_updated, job_progress, job_finished (or resync)
  std::string job_id;
  std::string data;  ///< JSON text (one line)
};

class EventHub;

/// One open stream. Destroying it frees its slot.
class EventStream {
 public:
  ~EventStream();
  EventStream(const EventStream&) = delete;
  EventStream& operator=(const EventStream&) = delete;

  /// Waits up to `timeout_seconds` for events after the last one returned (of this stream's
  /// job only when it has one) and returns them; empty on timeout. A stream that fell behind
  /// the ring gets one `resync` event (the client should fetch afresh). `ended` is set once
  /// the hub shuts down or the stream is older than max_stream_seconds.
  std::vector<JobEvent> Next(double timeout_seconds, bool& ended);

 private:
  friend class EventHub;
  EventStream(EventHub* hub, std::string job, uint64_t after, double deadline);
  EventHub* hub_;
  std::string job_;
  uint64_t after_;
  double deadline_;
};

/// See the top of this file. Thread-safe.
class EventHub {
 public:
  /// Validates the options and starts the poller thread.
  static Result<std::unique_ptr<EventHub>> Create(const EventHubOptions& options);
  /// Shuts down and joins the poller.
  ~EventHub();
  EventHub(const EventHub&) = delete;
  EventHub& operator=(const EventHub&) = delete;

  /// Publishes an event about `job` (any thread; `store` is the caller's connection, for the
  /// summary). A created job is also watched until it runs, so that a job that starts and
  /// ends between two polls still gets its job_finished.
  void Publish(const std::string& name, const storage::JobRecord& job, storage::Store& store);
  /// A new stream (only the events of `job_id` when it is not empty), or null when
  /// max_streams are open or the hub is shut down.
  std::unique_ptr<EventStream> Open(const std::string& job_id);
  /// Ends every stream and refuses new ones (server shutdown). Idempotent.
  void Shutdown();
  /// Streams open now.
  int OpenStreams() const;
  /// The limit of open streams.
  int MaxStreams() const { return o_.max_streams; }

 private:
  friend class EventStream;
  explicit EventHub(const EventHubOptions& options);
  void PollLoop();
  void PollOnce(storage::Store& store);
  void Emit(const std::string& name, const std::string& job_id, std::string data);

  EventHubOptions o_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<JobEvent> ring_;
  uint64_t seq_ = 0;
  size_t ring_bytes_ = 0;  // bytes of the events in ring_
  int open_ = 0;
  bool shutdown_ = false;
  // Jobs created here and not yet seen running (ids sort by creation time: oldest first).
  std::set<std::string> queued_;
  // The poller thread's own view of the running jobs: id -> fingerprint of what it shows.
  std::map<std::string, std::string> running_;
  std::map<std::string, std::string> progress_;
  std::thread poller_;
};

}  // namespace jointlab::api
