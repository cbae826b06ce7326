#include "http_server.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>

#include "errors.h"
#include "http_head.h"

namespace jointlab::api {

Status HttpLimits::Validate() const {
  if (max_line_bytes < 256 || max_line_bytes > (1u << 20))
    return Status::Invalid("max_line_bytes", "must be within 256..1048576");
  if (max_header_lines < 8 || max_header_lines > 10000)
    return Status::Invalid("max_header_lines", "must be within 8..10000");
  if (max_head_bytes < max_line_bytes || max_head_bytes > (16u << 20))
    return Status::Invalid("max_head_bytes", "must be within max_line_bytes..16 MiB");
  auto positive = [](double v) { return std::isfinite(v) && v > 0 && v < 86400; };
  if (!positive(head_timeout_seconds))
    return Status::Invalid("head_timeout_seconds", "must be > 0");
  if (!positive(io_timeout_seconds)) return Status::Invalid("io_timeout_seconds", "must be > 0");
  if (!positive(keep_alive_seconds)) return Status::Invalid("keep_alive_seconds", "must be > 0");
  if (keep_alive_max_requests < 1 || keep_alive_max_requests > 100000)
    return Status::Invalid("keep_alive_max_requests", "must be within 1..100000");
  if (threads < 1 || threads > 1024) return Status::Invalid("threads", "must be within 1..1024");
  if (stream_threads < 0 || stream_threads > 1024)
    return Status::Invalid("stream_threads", "must be within 0..1024");
  if (reserve_threads < 0 || reserve_threads > 64)
    return Status::Invalid("reserve_threads", "must be within 0..64");
  if (upload_threads < 0 || upload_threads > 1024)
    return Status::Invalid("upload_threads", "must be within 0..1024");
  if (max_connections < 1 || max_connections > 100000)
    return Status::Invalid("max_connections", "must be within 1..100000");
  if (max_connections_per_client < 1 || max_connections_per_client > max_connections)
    return Status::Invalid("max_connections_per_client", "must be within 1..max_connections");
  if (!positive(slow_peer_grace_seconds))
    return Status::Invalid("slow_peer_grace_seconds", "must be > 0");
  if (!std::isfinite(min_bytes_per_second) || min_bytes_per_second <= 0)
    return Status::Invalid("min_bytes_per_second", "must be > 0");
  if (prebuffer_body_bytes > max_prebuffered_bytes)
    return Status::Invalid("prebuffer_body_bytes", "must be at most max_prebuffered_bytes");
  if (max_prebuffered_bytes > (size_t{1} << 34))
    return Status::Invalid("max_prebuffered_bytes", "must be at most 16 GiB");
  if (max_buffered_answer_bytes > (size_t{1} << 36))
    return Status::Invalid("max_buffered_answer_bytes", "must be at most 64 GiB");
  return Status::Ok();
}

namespace {

double Mono() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

int Ms(double s) {
  return static_cast<int>(std::clamp(s * 1000.0, 0.0, 2.0e9));
}

bool SetNonBlocking(int fd) {
  const int fl = ::fcntl(fd, F_GETFL);
  return fl >= 0 && ::fcntl(fd, F_SETFL, fl | O_NONBLOCK) == 0;
}

void AddrToString(const sockaddr_storage& ss, std::string& ip, int& port) {
  char buf[INET6_ADDRSTRLEN] = {0};
  if (ss.ss_family == AF_INET) {
    const auto* a = reinterpret_cast<const sockaddr_in*>(&ss);
    ::inet_ntop(AF_INET, &a->sin_addr, buf, sizeof buf);
    port = ntohs(a->sin_port);
  } else if (ss.ss_family == AF_INET6) {
    const auto* a = reinterpret_cast<const sockaddr_in6*>(&ss);
    ::inet_ntop(AF_INET6, &a->sin6_addr, buf, sizeof buf);
    port = ntohs(a->sin6_port);
  }
  ip = buf;
}

// Writes all of `data` within the timeout; false on error or timeout.
bool WriteAll(int fd, const char* data, size_t n, double timeout_s) {
  const double deadline = Mono() + timeout_s;
  while (n > 0) {
    const ssize_t w = ::send(fd, data, n, MSG_NOSIGNAL);
    if (w > 0) {
      data += w;
      n -= static_cast<size_t>(w);
      continue;
    }
    if (w < 0 && errno == EINTR) continue;
    if (w < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
      const double left = deadline - Mono();
      if (left <= 0) return false;
      pollfd p = {fd, POLLOUT, 0};
      if (::poll(&p, 1, Ms(left)) <= 0) return false;
      continue;
    }
    return false;
  }
  return true;
}

// Sends what the socket takes now, never waiting; the bytes sent, or -1 when the socket failed.
ssize_t SendSome(int fd, const char* data, size_t n) {
  size_t sent = 0;
  while (sent < n) {
    const ssize_t w = ::send(fd, data + sent, n - sent, MSG_NOSIGNAL);
    if (w > 0) {
      sent += static_cast<size_t>(w);
      continue;
    }
    if (w < 0 && errno == EINTR) continue;
    if (w < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) break;
    return -1;
  }
  return static_cast<ssize_t>(sent);
}

// Adds n to a byte count unless that passes cap; true when added.
bool Reserve(std::atomic<size_t>& count, size_t n, size_t cap) {
  size_t cur = count.load();
  do {
    if (n > cap || cur > cap - n) return false;
  } while (!count.compare_exchange_weak(cur, cur + n));
  return true;
}

std::string RawErrorResponse(int status, const char* code, const std::string& message) {
  ApiError e;
  e.status = status;
  e.code = code;
  e.message = message;
  const std::string body = e.Body();
  return "HTTP/1.1 " + std::to_string(status) + " " + StatusText(status) +
         "\r\nContent-Type: application/json\r\nContent-Length: " + std::to_string(body.size()) +
         "\r\nConnection: close\r\n\r\n" + body;
}

bool ContainsConnectionClose(const std::string& head) {
  return Lower(head).find("\r\nconnection: close\r\n") != std::string::npos;
}

}  // namespace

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
};

namespace {

// True when buf[pos, len) holds a complete request head (it ends with an empty line), or a
// line that ends in a bare LF (refused at once by CheckHead rather than waited for).
bool HeadComplete(GuardedServer::Conn& c) {
  const char* b = c.buf.data() + c.pos;
  const size_t n = c.len - c.pos;
  size_t from = c.scanned >= 3 ? c.scanned - 3 : 0;
  for (size_t i = from; i < n; ++i) {
    if (b[i] == '\n' && (i == 0 || b[i - 1] != '\r')) return true;
    if (i + 3 < n && b[i] == '\r' && b[i + 1] == '\n' && b[i + 2] == '\r' && b[i + 3] == '\n')
      return true;
  }
  c.scanned = n;
  return false;
}

enum class HeadRead { kComplete, kPartial, kClosed, kTooLarge };

// Reads what the socket has (never blocks) into the connection's buffer, up to a head's limit.
HeadRead ReadHead(GuardedServer::Conn& c, size_t max_head) {
  for (;;) {
    if (HeadComplete(c)) return HeadRead::kComplete;
    if (c.len - c.pos > max_head) return HeadRead::kTooLarge;
    if (c.len == c.buf.size()) {
      if (c.pos > 0) {
        std::memmove(c.buf.data(), c.buf.data() + c.pos, c.len - c.pos);
        c.len -= c.pos;
        c.pos = 0;
      } else {
        c.buf.resize(std::min(c.buf.size() * 2, max_head + 16384));
        if (c.len == c.buf.size()) return HeadRead::kTooLarge;
      }
    }
    const ssize_t n = ::recv(c.fd, c.buf.data() + c.len, c.buf.size() - c.len, 0);
    if (n > 0) {
      if (c.len == c.pos) c.partial_since = Mono();
      c.len += static_cast<size_t>(n);
      continue;
    }
    if (n == 0) {
      c.eof = true;
      return c.len > c.pos ? HeadRead::kPartial : HeadRead::kClosed;
    }
    if (errno == EINTR) continue;
    if (errno == EAGAIN || errno == EWOULDBLOCK) return HeadRead::kPartial;
    return HeadRead::kClosed;
  }
}

}  // namespace

namespace {

// httplib's view of a connection: buffered reads with the head limits, writes that notice
// "Connection: close".
class ConnStream final : public httplib::Stream {
 public:
  ConnStream(GuardedServer::Conn& c, const HttpLimits& l, std::atomic<size_t>& answer_bytes)
      : c_(c), l_(l), answer_bytes_(answer_bytes) {}

  bool is_readable() const override {
    if (c_.pos < c_.len) return true;
    pollfd p = {c_.fd, POLLIN, 0};
    return ::poll(&p, 1, Ms(l_.io_timeout_seconds)) > 0;
  }
  bool is_writable() const override {
    if (c_.dead) return false;
    pollfd p = {c_.fd, POLLOUT, 0};
    return ::poll(&p, 1, Ms(l_.io_timeout_seconds)) > 0;
  }

  ssize_t read(char* ptr, size_t size) override {
    if (c_.dead || size == 0) return c_.dead ? -1 : 0;
    if (c_.pos == c_.len) {
      if (!Fill()) return c_.eof ? 0 : -1;
    }
    const size_t n = std::min(size, c_.len - c_.pos);
    std::memcpy(ptr, c_.buf.data() + c_.pos, n);
    c_.pos += n;
    if (!c_.in_head) moved_ += static_cast<double>(n);
    // httplib reads the request line and headers one byte at a time, bodies in blocks.
    if (size == 1 && !Track(*ptr)) return -1;
    return static_cast<ssize_t>(n);
  }

  ssize_t write(const char* ptr, size_t size) override {
    if (c_.dead) return -1;
    const size_t whole = size;
    if (!c_.head_done) {
      const size_t take =
          std::min(size, static_cast<size_t>(65536) - std::min<size_t>(65536, c_.resp_head.size()));
      c_.resp_head.append(ptr, take);
      if (c_.resp_head.find("\r\n\r\n") != std::string::npos || c_.resp_head.size() >= 65536) {
        if (c_.resp_head.compare(0, 10, "HTTP/1.1 1") == 0) {
          c_.resp_head.clear();  // an interim "100 Continue": the real head follows
        } else {
          c_.head_done = true;
          const std::string lower = Lower(c_.resp_head);
          if (ContainsConnectionClose(c_.resp_head)) c_.close_after = true;
          // A streamed (chunked) answer is written as it is made; a whole one may wait.
          c_.buffer_answer = lower.find("\r\ncontent-length:") != std::string::npos &&
                             lower.find("\r\ntransfer-encoding:") == std::string::npos;
        }
      }
    }
    if (c_.head_done && c_.buffer_answer) {
      if (c_.out_pos == c_.out.size()) {
        const ssize_t sent = SendSome(c_.fd, ptr, size);
        if (sent < 0) {
          c_.dead = true;
          return -1;
        }
        moved_ += static_cast<double>(sent);
        ptr += sent;
        size -= static_cast<size_t>(sent);
        if (size == 0) return static_cast<ssize_t>(whole);
      }
      // The peer has not taken it yet: the poll thread writes it, unless the server's buffer
      // for such answers is full; then this thread waits on the peer (within the budget).
      if (Reserve(answer_bytes_, size, l_.max_buffered_answer_bytes)) {
        c_.out.append(ptr, size);
        c_.out_reserved += size;
        return static_cast<ssize_t>(whole);
      }
      if (!WaitOut(c_.out.data() + c_.out_pos, c_.out.size() - c_.out_pos)) return -1;
      answer_bytes_ -= c_.out_reserved;
      c_.out_reserved = c_.out_pos = 0;
      std::string().swap(c_.out);
    }
    if (!WaitOut(ptr, size)) return -1;
    return static_cast<ssize_t>(whole);
  }

  void get_remote_ip_and_port(std::string& ip, int& port) const override {
    ip = c_.remote_ip;
    port = c_.remote_port;
  }
  void get_local_ip_and_port(std::string& ip, int& port) const override {
    ip = c_.local_ip;
    port = c_.local_port;
  }
  socket_t socket() const override { return c_.fd; }

 private:
  // Writes all of ptr[0, size), waiting on the peer within the slow-peer budget (a peer that
  // does not read its answer waits out that budget, not the request thread's life).
  bool WaitOut(const char* ptr, size_t size) {
    if (size == 0) return true;
    const double budget = Budget();
    const double t0 = Mono();
    const bool sent =
        budget > 0 && WriteAll(c_.fd, ptr, size, std::min(l_.io_timeout_seconds, budget));
    waited_ += Mono() - t0;
    if (!sent) {
      c_.dead = true;
      return false;
    }
    moved_ += static_cast<double>(size);
    return true;
  }

  // What this request may still wait on its peer, s: the grace plus the time the bytes moved so
  // far would take at the minimum rate, less the time already waited.
  double Budget() const {
    return l_.slow_peer_grace_seconds + moved_ / l_.min_bytes_per_second - waited_;
  }

  bool SlowBody() {
    char msg[160];
    std::snprintf(msg, sizeof msg,
                  "the request body arrives slower than %.0f bytes/s (after a %.0f s grace)",
                  l_.min_bytes_per_second, l_.slow_peer_grace_seconds);
    return Reject(408, codes::kRequestTimeout, msg);
  }

  bool Fill() {
    for (;;) {
      double wait = l_.io_timeout_seconds;
      bool budget_bound = false;  // the wait ends where the slow-peer budget does
      if (c_.in_head) {
        const double left = c_.head_deadline - Mono();
        if (left <= 0)
          return Reject(408, codes::kRequestTimeout, "the request head did not arrive in time");
        wait = std::min(wait, left);
      } else {
        const double left = Budget();
        if (left <= 0) return SlowBody();
        budget_bound = left <= wait;
        wait = std::min(wait, left);
      }
      pollfd p = {c_.fd, POLLIN, 0};
      const double t0 = Mono();
      const int rc = ::poll(&p, 1, Ms(wait));
      if (!c_.in_head) waited_ += Mono() - t0;
      if (rc < 0 && errno == EINTR) continue;
      if (rc == 0) {
        if (c_.in_head && Mono() >= c_.head_deadline)
          return Reject(408, codes::kRequestTimeout, "the request head did not arrive in time");
        // The poll's millisecond rounding may end it just before the budget: it is spent.
        if (!c_.in_head && (budget_bound || Budget() <= 0)) return SlowBody();
        return false;
      }
      if (rc < 0) return false;
      c_.pos = c_.len = c_.scanned = 0;
      const ssize_t n = ::recv(c_.fd, c_.buf.data(), c_.buf.size(), 0);
      if (n > 0) {
        c_.len = static_cast<size_t>(n);
        return true;
      }
      if (n == 0) {
        c_.eof = true;
        return false;
      }
      if (errno == EINTR || errno == EAGAIN || errno == EWOULDBLOCK) continue;
      return false;
    }
  }

  // Counts one byte of a request head; false (after answering) when a limit is passed.
  bool Track(char ch) {
    if (!c_.in_head) {
      c_.in_head = true;
      c_.head_bytes = c_.line_bytes = c_.lines = 0;
      c_.head_deadline = Mono() + l_.head_timeout_seconds;
    }
    ++c_.head_bytes;
    ++c_.line_bytes;
    if (c_.line_bytes > l_.max_line_bytes) {
      if (c_.lines == 0)
        return Reject(
            414, codes::kUriTooLong,
            "the request line is longer than " + std::to_string(l_.max_line_bytes) + " bytes");
      return Reject(431, codes::kHeadersTooLarge,
                    "a header line is longer than " + std::to_string(l_.max_line_bytes) + " bytes");
    }
    if (c_.head_bytes > l_.max_head_bytes)
      return Reject(
          431, codes::kHeadersTooLarge,
          "the request head is larger than " + std::to_string(l_.max_head_bytes) + " bytes");
    if (ch == '\n') {
      if (c_.line_bytes <= 2 && c_.lines > 0) {
        c_.in_head = false;  // the blank line: the head is complete
      } else if (++c_.lines > l_.max_header_lines + 1) {
        return Reject(431, codes::kHeadersTooLarge,
                      "more than " + std::to_string(l_.max_header_lines) + " header lines");
      }
      c_.line_bytes = 0;
    }
    return true;
  }

  bool Reject(int status, const char* code, const std::string& message) {
    if (!c_.dead) {
      const std::string r = RawErrorResponse(status, code, message);
      WriteAll(c_.fd, r.data(), r.size(), 2.0);
      c_.dead = true;
    }
    return false;
  }

  GuardedServer::Conn& c_;
  const HttpLimits& l_;
  std::atomic<size_t>& answer_bytes_;
  double moved_ = 0.0;   // body bytes read and answer bytes written, this request
  double waited_ = 0.0;  // s spent waiting on the peer for them
};

}  // namespace

GuardedServer::GuardedServer(const HttpLimits& limits) : limits_(limits) {
  if (::pipe(wake_) == 0) {
    for (int fd : wake_) {
      ::fcntl(fd, F_SETFD, FD_CLOEXEC);
      SetNonBlocking(fd);
    }
  }
  set_keep_alive_max_count(static_cast<size_t>(limits_.keep_alive_max_requests));
  set_keep_alive_timeout(static_cast<time_t>(std::ceil(limits_.keep_alive_seconds)));
}

GuardedServer::~GuardedServer() {
  if (listen_fd_ >= 0) ::close(listen_fd_);
  for (int fd : wake_)
    if (fd >= 0) ::close(fd);
}

Result<int> GuardedServer::Bind(const std::string& host, int port) {
  if (port < 0 || port > 65535) return Status::Invalid("port", "must be within 0..65535");
  addrinfo hints;
  std::memset(&hints, 0, sizeof hints);
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
  addrinfo* res = nullptr;
  const std::string service = std::to_string(port);
  const int gai = ::getaddrinfo(host.c_str(), service.c_str(), &hints, &res);
  if (gai != 0)
    return Status::Invalid("listen", "cannot resolve '" + host + "': " + ::gai_strerror(gai));
  std::string last_error = "no address";
  for (addrinfo* ai = res; ai; ai = ai->ai_next) {
    const int fd =
        ::socket(ai->ai_family, ai->ai_socktype | SOCK_CLOEXEC | SOCK_NONBLOCK, ai->ai_protocol);
    if (fd < 0) continue;
    const int one = 1;
    ::setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
    if (::bind(fd, ai->ai_addr, ai->ai_addrlen) != 0 || ::listen(fd, 512) != 0) {
      last_error = std::strerror(errno);
      ::close(fd);
      continue;
    }
    sockaddr_storage ss;
    socklen_t sl = sizeof ss;
    ::getsockname(fd, reinterpret_cast<sockaddr*>(&ss), &sl);
    std::string ip;
    int bound = 0;
    AddrToString(ss, ip, bound);
    ::freeaddrinfo(res);
    listen_fd_ = fd;
    // httplib's streamed responses (content providers) run while svr_sock_ is valid: they
    // end when Stop() invalidates it. Never used for I/O here: the socket is ours.
    svr_sock_ = fd;
    return bound;
  }
  ::freeaddrinfo(res);
  return Status(StatusCode::kUnavailable,
                "cannot listen on " + host + ":" + service + ": " + last_error, "listen");
}

void GuardedServer::Wake() {
  const char b = 1;
  const ssize_t n = ::write(wake_[1], &b, 1);
  (void)n;
}

void GuardedServer::Stop() {
  stopping_.store(true);
  svr_sock_ = INVALID_SOCKET;  // streamed responses stop at their next chunk
  Wake();
}

void GuardedServer::ReleaseBuffers(Conn* c) {
  if (c->out_reserved > 0) answer_bytes_ -= c->out_reserved;
  c->out_reserved = c->out_pos = 0;
  std::string().swap(c->out);
  if (c->in_reserved > 0) body_bytes_ -= c->in_reserved;
  c->in_reserved = 0;
  c->need = 0;
}

void GuardedServer::CloseConn(Conn* c) {
  ReleaseBuffers(c);
  ::close(c->fd);
  const std::string peer = c->remote_ip;
  delete c;
  std::lock_guard<std::mutex> lock(mu_);
  --open_conns_;
  if (auto it = conns_of_.find(peer); it != conns_of_.end() && --it->second <= 0)
    conns_of_.erase(it);
  if (stopping_.load()) Wake();
}

void GuardedServer::Serve() {
  std::vector<std::thread> threads;
  for (int i = 0; i < limits_.threads; ++i)
    threads.emplace_back([this] { WorkLoop(Role::kRequest); });
  for (int i = 0; i < limits_.stream_threads; ++i)
    threads.emplace_back([this] { WorkLoop(Role::kStream); });
  for (int i = 0; i < limits_.reserve_threads; ++i)
    threads.emplace_back([this] { WorkLoop(Role::kReserve); });
  for (int i = 0; i < limits_.upload_threads; ++i)
    threads.emplace_back([this] { WorkLoop(Role::kUpload); });
  PollLoop();
  {
    std::lock_guard<std::mutex> lock(mu_);
    poller_done_ = true;
  }
  cv_.notify_all();
  for (std::thread& t : threads) t.join();
}

namespace {

// A buffer that grew for a large request goes back to its usual size once it is read.
void ShrinkInput(GuardedServer::Conn& c) {
  constexpr size_t kUsual = 16384;
  if (c.buf.size() <= kUsual || c.len - c.pos > kUsual) return;
  std::memmove(c.buf.data(), c.buf.data() + c.pos, c.len - c.pos);
  c.len -= c.pos;
  c.pos = 0;
  std::vector<char> fresh(kUsual);
  std::memcpy(fresh.data(), c.buf.data(), c.len);
  c.buf.swap(fresh);
}

}  // namespace

void GuardedServer::ServeRequest(Conn* c) {
  ConnStream s(*c, limits_, answer_bytes_);
  c->resp_head.clear();
  c->head_done = false;
  c->close_after = false;
  c->buffer_answer = false;
  const bool last = c->requests + 1 >= limits_.keep_alive_max_requests || stopping_.load();
  bool closed = false;
  bool ok = false;
  try {
    ok = process_request(s, last, closed, nullptr);
  } catch (...) {
    ok = false;  // an allocation failure inside httplib: drop the connection
  }
  ++c->requests;
  if (c->in_reserved > 0) body_bytes_ -= c->in_reserved;
  c->in_reserved = 0;
  c->need = 0;
  ShrinkInput(*c);
  if (c->dead) {
    CloseConn(c);
    return;
  }
  const bool close = !ok || closed || last || c->close_after || stopping_.load() || c->eof;
  // Whatever is left to do (writing the rest of the answer, waiting for the next request, or
  // a pipelined request already buffered) is the poll thread's.
  c->close_when_flushed = close;
  if (c->out_pos == c->out.size()) {
    if (close) {
      CloseConn(c);
      return;
    }
    c->recheck = c->pos < c->len;
  } else {
    c->flush_since = Mono();
    c->flush_moved = 0;
  }
  c->scanned = 0;
  if (c->pos == c->len) {
    c->pos = c->len = 0;
    c->partial_since = 0;
  } else {
    c->partial_since = Mono();
  }
  c->idle_deadline = Mono() + limits_.keep_alive_seconds;
  {
    std::lock_guard<std::mutex> lock(mu_);
    returned_.push_back(c);
  }
  Wake();
}

bool GuardedServer::HasWork(Role role) const {
  switch (role) {
    case Role::kRequest:
      return !probes_.empty() || !ready_.empty();
    case Role::kStream:
      return !streams_.empty();
    case Role::kReserve:
      return !probes_.empty();
    case Role::kUpload:
      return !uploads_.empty();
  }
  return false;
}

void GuardedServer::WorkLoop(Role role) {
  for (;;) {
    Conn* c = nullptr;
    {
      std::unique_lock<std::mutex> lock(mu_);
      if (role == Role::kStream) ++idle_streams_;
      cv_.wait(lock, [&] { return HasWork(role) || poller_done_; });
      if (role == Role::kStream) --idle_streams_;
      if (!HasWork(role)) return;
      std::deque<Conn*>& q = role == Role::kStream   ? streams_
                             : role == Role::kUpload ? uploads_
                             : !probes_.empty()      ? probes_
                                                     : ready_;
      c = q.front();
      q.pop_front();
      ++busy_;
    }
    ServeRequest(c);
    std::lock_guard<std::mutex> lock(mu_);
    --busy_;
  }
}

void GuardedServer::Dispatch(Conn* c, bool upload) {
  RequestLane lane = RequestLane::kGeneral;
  if (classify_ && !upload) {
    // The request line: METHOD SP TARGET SP VERSION; the path is the target before any '?'.
    const std::string_view head(c->buf.data() + c->pos, c->len - c->pos);
    const std::string_view line = head.substr(0, head.find("\r\n"));
    const size_t sp1 = line.find(' ');
    const size_t sp2 = sp1 == std::string_view::npos ? sp1 : line.find(' ', sp1 + 1);
    if (sp2 != std::string_view::npos) {
      std::string_view target = line.substr(sp1 + 1, sp2 - sp1 - 1);
      target = target.substr(0, target.find('?'));
      lane = classify_(line.substr(0, sp1), target);
    }
  }
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (upload && limits_.upload_threads > 0)
      uploads_.push_back(c);
    else if (lane == RequestLane::kStream && idle_streams_ > static_cast<int>(streams_.size()))
      streams_.push_back(c);
    else if (lane == RequestLane::kProbe)
      probes_.push_back(c);
    else
      ready_.push_back(c);
  }
  cv_.notify_all();
}

void GuardedServer::Admit(Conn* c, std::vector<Conn*>& bodies) {
  const std::string_view raw(c->buf.data() + c->pos, c->len - c->pos);
  const size_t end = raw.find("\r\n\r\n");
  const HeadIssue issue =
      CheckHead(raw.substr(0, end == std::string_view::npos ? raw.size() : end + 4));
  if (issue.status != 0 || end == std::string_view::npos) {
    const std::string resp =
        RawErrorResponse(issue.status ? issue.status : 400, codes::kBadRequest,
                         issue.status ? issue.message : "the request head is not valid HTTP");
    WriteAll(c->fd, resp.data(), resp.size(), 2.0);
    CloseConn(c);
    return;
  }
  // A small body announced by one Content-Length (and nothing that makes the client wait for
  // us first) is read here; anything else goes to a request thread as it is.
  const size_t head_len = end + 4;
  const std::string lower = Lower(raw.substr(0, head_len));
  int n_length = 0, n_te = 0, n_expect = 0;
  const std::string length = HeaderValue(lower, "content-length:", n_length);
  HeaderValue(lower, "transfer-encoding:", n_te);
  HeaderValue(lower, "expect:", n_expect);
  size_t body = 0;
  const bool sized =
      n_length == 1 && n_te == 0 && !length.empty() && length.size() <= 12 &&
      std::all_of(length.begin(), length.end(), [](char ch) { return ch >= '0' && ch <= '9'; });
  if (sized) body = static_cast<size_t>(std::stoull(length));
  const bool plain = sized && n_expect == 0;
  if (plain && body > 0 && body <= std::min(limits_.prebuffer_body_bytes, payload_max_length_) &&
      head_len + body > raw.size() &&
      Reserve(body_bytes_, head_len + body, limits_.max_prebuffered_bytes)) {
    c->in_reserved = head_len + body;
    c->need = head_len + body;
    c->body_since = Mono();
    if (c->pos > 0) {
      std::memmove(c->buf.data(), c->buf.data() + c->pos, c->len - c->pos);
      c->len -= c->pos;
      c->pos = 0;
    }
    if (c->buf.size() < c->need) c->buf.resize(c->need);
    bodies.push_back(c);
    return;
  }
  // A body a request thread will wait for (too large to read ahead, or past the read-ahead
  // budget) goes to the upload threads: slow uploads never take the threads other requests
  // need. Bodies over the limit are refused without being read: any thread.
  Dispatch(c, sized && body > 0 && body <= payload_max_length_ && head_len + body > raw.size());
}

namespace {

enum class BodyRead { kComplete, kPartial, kClosed };

// Reads what the socket has (never blocks) until buf[pos, pos + need) is there.
BodyRead ReadBody(GuardedServer::Conn& c) {
  while (c.len - c.pos < c.need) {
    const ssize_t n = ::recv(c.fd, c.buf.data() + c.len, c.pos + c.need - c.len, 0);
    if (n > 0) {
      c.len += static_cast<size_t>(n);
      continue;
    }
    if (n == 0) return BodyRead::kClosed;
    if (errno == EINTR) continue;
    if (errno == EAGAIN || errno == EWOULDBLOCK) return BodyRead::kPartial;
    return BodyRead::kClosed;
  }
  return BodyRead::kComplete;
}

}  // namespace

void GuardedServer::PollLoop() {
  std::vector<Conn*> idle;      // waiting for a request head
  std::vector<Conn*> accepted;  // accepted this round: idle from the next
  std::vector<Conn*> bodies;    // waiting for the rest of a small body
  std::vector<Conn*> flushing;  // writing the rest of an answer
  std::vector<pollfd> fds;
  double stopped_at = 0;  // when Stop() was first seen
  constexpr double kStopFlushSeconds = 3.0;
  const double grace = limits_.slow_peer_grace_seconds;
  const double rate = limits_.min_bytes_per_second;
  for (;;) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      for (Conn* c : returned_) (c->out_pos < c->out.size() ? flushing : idle).push_back(c);
      returned_.clear();
    }
    if (stopping_.load()) {
      if (listen_fd_ >= 0) {
        ::close(listen_fd_);
        listen_fd_ = -1;
      }
      // Answers being written are in flight: they get a few seconds to finish, not the whole
      // slow-peer budget (a client that does not read must not hold up a shutdown).
      if (stopped_at == 0) stopped_at = Mono();
      for (Conn* c : idle) CloseConn(c);
      idle.clear();
      for (Conn* c : bodies) CloseConn(c);
      bodies.clear();
      if (Mono() - stopped_at > kStopFlushSeconds) {
        for (Conn* c : flushing) CloseConn(c);
        flushing.clear();
      }
      std::lock_guard<std::mutex> lock(mu_);
      if (open_conns_ == 0) return;
    }
    const double now = Mono();
    double next = now + 1.0;
    fds.clear();
    fds.push_back({wake_[0], POLLIN, 0});
    const bool accepting = listen_fd_ >= 0 && now >= accept_paused_until_;
    if (listen_fd_ >= 0 && !accepting) next = std::min(next, accept_paused_until_);
    fds.push_back({listen_fd_, static_cast<short>(accepting ? POLLIN : 0), 0});
    bool recheck = false;
    for (Conn* c : idle) {
      fds.push_back({c->fd, POLLIN, 0});
      recheck = recheck || c->recheck;
      next = std::min(next, c->partial_since > 0 ? c->partial_since + limits_.head_timeout_seconds
                                                 : c->idle_deadline);
    }
    for (Conn* c : bodies) {
      fds.push_back({c->fd, POLLIN, 0});
      next = std::min(next, c->body_since + grace + static_cast<double>(c->len - c->pos) / rate);
    }
    for (Conn* c : flushing) {
      fds.push_back({c->fd, POLLOUT, 0});
      next = std::min(next, c->flush_since + grace + c->flush_moved / rate);
    }
    const int rc = ::poll(fds.data(), fds.size(), recheck ? 0 : Ms(next - now) + 1);
    if (rc < 0 && errno != EINTR) continue;
    if (fds[0].revents) {
      char buf[256];
      while (::read(wake_[0], buf, sizeof buf) > 0) {
      }
    }
    if (listen_fd_ >= 0 && (fds[1].revents & POLLIN)) {
      for (;;) {
        sockaddr_storage ss;
        socklen_t sl = sizeof ss;
        const int fd = ::accept4(listen_fd_, reinterpret_cast<sockaddr*>(&ss), &sl,
                                 SOCK_NONBLOCK | SOCK_CLOEXEC);
        if (fd < 0) {
          // Out of file descriptors: the pending connection stays in the backlog and the
          // listening socket stays readable; look again in 100 ms instead of spinning.
          if (errno == EMFILE || errno == ENFILE || errno == ENOBUFS || errno == ENOMEM)
            accept_paused_until_ = Mono() + 0.1;
          break;
        }
        std::string ip;
        int port = -1;
        AddrToString(ss, ip, port);
        // An address at its limit makes room first by closing its longest-idle connection
        // (one waiting for a request, keep-alive or a stalled head): a new request from it, a
        // health check say, is served; only an address whose connections are all busy is
        // refused.
        bool at_limit = false;
        {
          std::lock_guard<std::mutex> lock(mu_);
          const auto it = conns_of_.find(ip);
          at_limit = it != conns_of_.end() && it->second >= limits_.max_connections_per_client;
        }
        if (at_limit) {
          auto oldest = idle.end();
          for (auto i = idle.begin(); i != idle.end(); ++i)
            if (*i && (*i)->remote_ip == ip &&
                (oldest == idle.end() || (*i)->idle_deadline < (*oldest)->idle_deadline))
              oldest = i;
          if (oldest != idle.end()) {
            CloseConn(*oldest);
            *oldest = nullptr;  // its poll entry is skipped below
          }
        }
        const char* refused = nullptr;
        {
          std::lock_guard<std::mutex> lock(mu_);
          if (open_conns_ >= limits_.max_connections) {
            refused = "too many connections; retry";
          } else if (conns_of_[ip] >= limits_.max_connections_per_client) {
            refused = "too many busy connections from this address; retry";
          } else {
            ++open_conns_;
            ++conns_of_[ip];
          }
          if (refused && conns_of_[ip] == 0) conns_of_.erase(ip);
        }
        if (refused) {
          const std::string r = RawErrorResponse(503, codes::kUnavailable, refused);
          WriteAll(fd, r.data(), r.size(), 0.1);
          ::close(fd);
          continue;
        }
        const int one = 1;
        ::setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
        Conn* c = new Conn;
        c->fd = fd;
        c->remote_ip = ip;
        c->remote_port = port;
        sockaddr_storage ls;
        socklen_t ll = sizeof ls;
        if (::getsockname(fd, reinterpret_cast<sockaddr*>(&ls), &ll) == 0)
          AddrToString(ls, c->local_ip, c->local_port);
        c->idle_deadline = Mono() + limits_.keep_alive_seconds;
        accepted.push_back(c);
      }
    }
    size_t at = 2;  // fds[at] belongs to the connection being looked at (nullptr: evicted)
    auto events = [&](Conn* c) -> short {
      const short ev = c && at < fds.size() && fds[at].fd == c->fd ? fds[at].revents : 0;
      ++at;
      return ev;
    };
    // Idle connections: read what arrived; a complete head goes to a request thread (or is
    // read on to its body first), so that a client that sends half a request never holds
    // one. Expired ones are closed.
    std::vector<Conn*> still, new_bodies;
    for (Conn* c : idle) {
      const short ev = events(c);
      if (!c) continue;
      if ((ev & (POLLIN | POLLHUP | POLLERR)) || c->recheck) {
        c->recheck = false;
        const HeadRead r = ReadHead(*c, limits_.max_head_bytes);
        if (r == HeadRead::kComplete) {
          Admit(c, new_bodies);
          continue;
        }
        if (r == HeadRead::kTooLarge) {
          const std::string resp =
              RawErrorResponse(431, codes::kHeadersTooLarge,
                               "the request head is larger than " +
                                   std::to_string(limits_.max_head_bytes) + " bytes");
          WriteAll(c->fd, resp.data(), resp.size(), 2.0);
          CloseConn(c);
          continue;
        }
        if (r == HeadRead::kClosed || c->eof) {
          CloseConn(c);
          continue;
        }
      }
      const double after = Mono();
      const bool partial = c->partial_since > 0;
      const double deadline =
          partial ? c->partial_since + limits_.head_timeout_seconds : c->idle_deadline;
      if (after >= deadline) {
        if (partial) {
          const std::string resp = RawErrorResponse(408, codes::kRequestTimeout,
                                                    "the request head did not arrive in time");
          WriteAll(c->fd, resp.data(), resp.size(), 0.5);
        }
        CloseConn(c);
      } else {
        still.push_back(c);
      }
    }
    idle.swap(still);
    idle.insert(idle.end(), accepted.begin(), accepted.end());  // polled from the next round
    accepted.clear();
    // Small bodies being read ahead: within the slow-peer budget, or 408.
    still.clear();
    for (Conn* c : bodies) {
      const short ev = events(c);
      if (ev & (POLLIN | POLLHUP | POLLERR)) {
        const BodyRead r = ReadBody(*c);
        if (r == BodyRead::kComplete) {
          Dispatch(c);
          continue;
        }
        if (r == BodyRead::kClosed) {
          CloseConn(c);
          continue;
        }
      }
      const double allowed = grace + static_cast<double>(c->len - c->pos) / rate;
      if (Mono() - c->body_since >= allowed) {
        char msg[160];
        std::snprintf(msg, sizeof msg,
                      "the request body arrives slower than %.0f bytes/s (after a %.0f s grace)",
                      rate, grace);
        const std::string resp = RawErrorResponse(408, codes::kRequestTimeout, msg);
        WriteAll(c->fd, resp.data(), resp.size(), 0.5);
        CloseConn(c);
      } else {
        still.push_back(c);
      }
    }
    bodies.swap(still);
    bodies.insert(bodies.end(), new_bodies.begin(), new_bodies.end());
    // Answers being written for slow peers: within the slow-peer budget, or dropped.
    still.clear();
    for (Conn* c : flushing) {
      const short ev = events(c);
      if (ev & (POLLOUT | POLLHUP | POLLERR)) {
        const ssize_t sent =
            SendSome(c->fd, c->out.data() + c->out_pos, c->out.size() - c->out_pos);
        if (sent < 0) {
          CloseConn(c);
          continue;
        }
        c->out_pos += static_cast<size_t>(sent);
        c->flush_moved += static_cast<double>(sent);
        if (c->out_pos == c->out.size()) {
          ReleaseBuffers(c);
          if (c->close_when_flushed || stopping_.load()) {
            CloseConn(c);
          } else {
            c->recheck = c->pos < c->len;
            c->idle_deadline = Mono() + limits_.keep_alive_seconds;
            idle.push_back(c);
          }
          continue;
        }
      }
      if (Mono() - c->flush_since >= grace + c->flush_moved / rate) {
        CloseConn(c);  // the peer does not read its answer
      } else {
        still.push_back(c);
      }
    }
    flushing.swap(still);
  }
}

}  // namespace jointlab::api
