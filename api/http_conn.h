// The guarded server's connection layer, private to api/: one client connection, the
// non-blocking socket helpers the poll thread and the request threads share, and httplib's
// view of a connection (ConnStream). Nothing outside http_*.cpp includes this.
#pragma once

#include <poll.h>
#include <sys/socket.h>
#include <sys/types.h>

#include <atomic>
#include <cstddef>
#include <string>
#include <vector>

#include <httplib.h>

#include "http_server.h"

namespace jointlab::api {

struct GuardedServer::Conn {
  int fd = -1;
  std::string remote_ip, local_ip;
  int remote_port = -1, local_port = -1;
  std::vector<char> buf = std::vector<char>(16384);  // pending input is buf[pos, len)
  size_t pos = 0, len = 0;
  bool eof = false;
  int requests = 0;
  double idle_deadline = 0;
  double partial_since = 0;  // when the first byte of a still incomplete head arrived (0 = none)
  size_t scanned = 0;        // bytes of buf[pos, len) already searched for the end of the head
  // the request head being read
  bool in_head = false;
  size_t head_bytes = 0, line_bytes = 0, lines = 0;
  double head_deadline = 0;
  // the response being written
  bool dead = false;         // the guard answered, or the socket failed: no more I/O
  bool close_after = false;  // the response said Connection: close
  bool head_done = false;
  std::string resp_head;
  bool buffer_answer = false;  // the answer has a Content-Length: what waits goes to `out`
  // an answer's bytes the peer has not taken yet, written by the poll thread: out[out_pos, )
  std::string out;
  size_t out_pos = 0;
  size_t out_reserved = 0;  // bytes counted in the server's answer_bytes_
  double flush_since = 0;
  double flush_moved = 0;
  bool close_when_flushed = false;
  // a request body read ahead by the poll thread: dispatched once buf[pos, pos+need) is there
  size_t need = 0;
  size_t in_reserved = 0;  // bytes counted in the server's body_bytes_
  double body_since = 0;
  bool recheck = false;  // handed back with input already buffered: look at it at once
  // lingering close: written side shut down, the peer's bytes read and dropped until these run out
  bool linger = false;
  double linger_until = 0;
  size_t linger_left = 0;
};

namespace http_detail {

/// Seconds on the monotonic clock.
double Mono();
/// Seconds to poll() milliseconds, clamped to 0..2e9.
int Ms(double s);
/// Sets O_NONBLOCK; false on failure.
bool SetNonBlocking(int fd);
/// The numeric address and port of a socket address.
void AddrToString(const sockaddr_storage& ss, std::string& ip, int& port);
/// Writes all of data[0, n) within timeout_s seconds; false on error or timeout.
bool WriteAll(int fd, const char* data, size_t n, double timeout_s);
/// Sends what the socket takes now, never waiting; the bytes sent, or -1 when the socket failed.
ssize_t SendSome(int fd, const char* data, size_t n);
/// Adds n to a byte count unless that passes cap; true when added.
bool Reserve(std::atomic<size_t>& count, size_t n, size_t cap);
/// A whole HTTP/1.1 error answer with our JSON error body and "Connection: close".
std::string RawErrorResponse(int status, const char* code, const std::string& message);
/// True when a response head carries "Connection: close".
bool ContainsConnectionClose(const std::string& head);

enum class HeadRead { kComplete, kPartial, kClosed, kTooLarge };
/// Reads what the socket has (never blocks) into the connection's buffer, up to max_head bytes
/// of head.
HeadRead ReadHead(GuardedServer::Conn& c, size_t max_head);

enum class BodyRead { kComplete, kPartial, kClosed };
/// Reads what the socket has (never blocks) until buf[pos, pos + need) is there.
BodyRead ReadBody(GuardedServer::Conn& c);

/// A buffer that grew for a large request goes back to its usual size once it is read.
void ShrinkInput(GuardedServer::Conn& c);

/// httplib's view of a connection: buffered reads with the head limits, writes that notice
/// "Connection: close", answers the peer does not take at once left in the connection's `out`
/// for the poll thread (within the server's answer_bytes budget).
class ConnStream final : public httplib::Stream {
 public:
  ConnStream(GuardedServer::Conn& c, const HttpLimits& l, std::atomic<size_t>& answer_bytes);

  bool is_readable() const override;
  bool is_writable() const override;

  ssize_t read(char* ptr, size_t size) override;

  ssize_t write(const char* ptr, size_t size) override;

  void get_remote_ip_and_port(std::string& ip, int& port) const override;
  void get_local_ip_and_port(std::string& ip, int& port) const override;
  socket_t socket() const override;

 private:
  // Writes all of ptr[0, size), waiting on the peer within the slow-peer budget (a peer that
  // does not read its answer waits out that budget, not the request thread's life).
  bool WaitOut(const char* ptr, size_t size);

  // What this request may still wait on its peer, s: the grace plus the time the bytes moved so
  // far would take at the minimum rate, less the time already waited.
  double Budget() const;

  bool SlowBody();

  bool Fill();

  // Counts one byte of a request head; false (after answering) when a limit is passed.
  bool Track(char ch);

  bool Reject(int status, const char* code, const std::string& message);

  GuardedServer::Conn& c_;
  const HttpLimits& l_;
  std::atomic<size_t>& answer_bytes_;
  double moved_ = 0.0;   // body bytes read and answer bytes written, this request
  double waited_ = 0.0;  // s spent waiting on the peer for them
};

}  // namespace http_detail
}  // namespace jointlab::api
