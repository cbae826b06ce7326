// An httplib::Server (cpp-httplib 0.11.4) with our own accept loop and connection streams, so
// that what 0.11.4 leaves unbounded is bounded before httplib sees it:
//   - a request head (request line and headers) is limited in line length, line count, bytes
//     and time; past a limit the client gets 414/431/408 JSON and the connection is closed;
//   - a response that says "Connection: close" really closes the connection, so a request
//     refused before its body was read never has that body parsed as the next request;
//   - idle keep-alive connections wait in one poll() thread, not in a worker thread each, and
//     a connection serves at most `keep_alive_max_requests` requests;
//   - a small request body (Content-Length up to `prebuffer_body_bytes`) is read by that poll()
//     thread before a request thread sees the request, and an answer with a Content-Length
//     that the peer does not take at once is handed back to it to be written: a slow client
//     holds buffered bytes (bounded in total), not a request thread;
//   - requests go to lanes: event streams to threads of their own, health and metrics probes
//     to the request threads or, when all are busy, to reserve threads, larger uploads to
//     upload threads, so that streams and slow uploads never take the threads others need;
//   - a connection the server ends after an answer is shut down for writing and read to its
//     end (bounded in bytes and time) before it is closed, so that a client still sending a
//     body it was refused reads the refusal instead of a connection reset;
//   - the peer address comes from accept(), never from a header.
// Routing, handlers and response writing stay httplib's (Server::process_request).
#pragma once

#include <atomic>
#include <condition_variable>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include <httplib.h>

#include "jointlab/status.h"
#include "request_lane.h"

namespace jointlab::api {

/// Limits of the connection layer.
struct HttpLimits {
  size_t max_line_bytes = 8192 + 2;    ///< request line or one header line, with its CRLF
  size_t max_header_lines = 100;       ///< header lines of one request
  size_t max_head_bytes = 64 * 1024;   ///< request line plus headers
  double head_timeout_seconds = 10.0;  ///< a started request head must be complete by then
  double io_timeout_seconds = 30.0;    ///< one read or write may wait this long
  double keep_alive_seconds = 5.0;     ///< an idle connection is closed after this
  int keep_alive_max_requests = 100;   ///< requests per connection
  int threads = 8;                     ///< request threads
  int stream_threads = 4;              ///< threads for RequestLane::kStream requests, 0..1024
  int reserve_threads = 1;             ///< threads for RequestLane::kProbe requests only, 0..64
  /// Threads for requests whose body is read by a request thread (larger than
  /// prebuffer_body_bytes, or past max_prebuffered_bytes); 0 = the request threads read them.
  int upload_threads = 8;
  int max_connections = 512;  ///< open connections; more are refused with 503
  /// Open connections from one peer address; more from it are refused with 503, so that one
  /// client cannot take every connection (loopback tools all count as 127.0.0.1).
  int max_connections_per_client = 128;
  /// A request may wait on its peer (for body bytes, or for room to write its answer) for this
  /// long, plus the time its bytes would take at min_bytes_per_second; past it the request is
  /// dropped (a slow body with 408). Peers that keep up never wait, however long they take.
  double slow_peer_grace_seconds = 10.0;
  double min_bytes_per_second = 16384.0;  ///< see slow_peer_grace_seconds, > 0
  /// A request body of at most this many bytes (by Content-Length) is read in full before a
  /// request thread takes the request; larger ones are read by the request thread.
  size_t prebuffer_body_bytes = 1u << 20;
  size_t max_prebuffered_bytes = 64u << 20;  ///< all bodies being read ahead, bytes
  /// Answer bytes waiting for slow peers, all connections together; past it a request thread
  /// writes the rest itself (within the slow-peer budget).
  size_t max_buffered_answer_bytes = 256u << 20;
  /// Lingering close: after an answer that ends the connection (a refusal sent before the body
  /// was read, say), the server stops writing and reads and discards what the peer still sends,
  /// for at most this long and this many bytes, before it closes. A client that sends its whole
  /// body before it reads (no Expect: 100-continue) then reads the answer instead of a reset.
  double linger_seconds = 5.0;
  size_t linger_bytes = 64u << 20;  ///< see linger_seconds

  /// Every field in range; the status names the first that is not.
  Status Validate() const;
};

/// See the top of this file.
class GuardedServer : public httplib::Server {
 public:
  explicit GuardedServer(const HttpLimits& limits);
  ~GuardedServer() override;
  GuardedServer(const GuardedServer&) = delete;
  GuardedServer& operator=(const GuardedServer&) = delete;

  /// Sets how requests are put in lanes (default: all kGeneral). Before Serve().
  void SetLaneClassifier(LaneClassifier classify) { classify_ = std::move(classify); }

  /// Binds and listens on host:port (port 0 = a free port); returns the port bound.
  Result<int> Bind(const std::string& host, int port);
  /// Serves until Stop(); returns when every request in flight has been answered.
  void Serve();
  /// Stops accepting at once, lets requests in flight finish, closes idle connections. Any
  /// thread; safe before Serve() too.
  void Stop();

  struct Conn;  ///< one client connection (defined in http_conn.h)

 private:
  enum class Role { kRequest, kStream, kReserve, kUpload };
  struct PollSet;  // the poll thread's connections (http_poll.cpp)
  void PollLoop();
  // The steps of one poll round, poll thread only (http_poll.cpp).
  bool DrainForStop(PollSet& p);                // true when the last connection is closed
  double BuildPollSet(PollSet& p, double now);  // the next deadline, monotonic s
  void AcceptAll(PollSet& p);
  const char* CountPeer(PollSet& p, const std::string& ip);  // nullptr, or why refused
  void ServiceIdle(PollSet& p);
  void ServiceBodies(PollSet& p);
  void ServiceFlushing(PollSet& p);
  void ServiceLingering(PollSet& p);
  void WorkLoop(Role role);
  bool HasWork(Role role) const;  // mu_ held
  void ServeRequest(Conn* c);
  void Admit(Conn* c, std::vector<Conn*>& bodies);  // poll thread: a complete head arrived
  void Dispatch(Conn* c, bool upload = false);      // to a lane's queue
  void ReleaseBuffers(Conn* c);
  void CloseConn(Conn* c);
  void Linger(Conn* c);  // any thread: closes after the lingering read (see HttpLimits)
  void Wake();

  HttpLimits limits_;
  LaneClassifier classify_;
  int listen_fd_ = -1;
  int wake_[2] = {-1, -1};
  std::atomic<bool> stopping_{false};

  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Conn*> ready_;      // kGeneral requests waiting for a request thread
  std::deque<Conn*> probes_;     // kProbe requests
  std::deque<Conn*> streams_;    // kStream requests, at most as many as idle stream threads
  std::deque<Conn*> uploads_;    // requests with a body a thread reads as it arrives
  std::vector<Conn*> returned_;  // connections handed back to the poller
  int open_conns_ = 0;
  std::map<std::string, int> conns_of_;  // open connections by peer address
  double accept_paused_until_ = 0;       // the open-file limit was hit: accept again after it
  int busy_ = 0;
  int idle_streams_ = 0;
  bool poller_done_ = false;
  std::atomic<size_t> answer_bytes_{0};  // answer bytes waiting in connections' buffers
  std::atomic<size_t> body_bytes_{0};    // request body bytes reserved for reading ahead
};

}  // namespace jointlab::api
