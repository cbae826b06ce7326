#include <poll.h>
#include <sys/socket.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>

#include "errors.h"
#include "http_conn.h"
#include "http_head.h"

namespace jointlab::api::http_detail {

ConnStream::ConnStream(GuardedServer::Conn& c, const HttpLimits& l,
                       std::atomic<size_t>& answer_bytes)
    : c_(c), l_(l), answer_bytes_(answer_bytes) {}

bool ConnStream::is_readable() const {
  if (c_.pos < c_.len) return true;
  pollfd p = {c_.fd, POLLIN, 0};
  return ::poll(&p, 1, Ms(l_.io_timeout_seconds)) > 0;
}

bool ConnStream::is_writable() const {
  if (c_.dead) return false;
  pollfd p = {c_.fd, POLLOUT, 0};
  return ::poll(&p, 1, Ms(l_.io_timeout_seconds)) > 0;
}

ssize_t ConnStream::read(char* ptr, size_t size) {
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

ssize_t ConnStream::write(const char* ptr, size_t size) {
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

void ConnStream::get_remote_ip_and_port(std::string& ip, int& port) const {
  ip = c_.remote_ip;
  port = c_.remote_port;
}

void ConnStream::get_local_ip_and_port(std::string& ip, int& port) const {
  ip = c_.local_ip;
  port = c_.local_port;
}

socket_t ConnStream::socket() const {
  return c_.fd;
}

bool ConnStream::WaitOut(const char* ptr, size_t size) {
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

double ConnStream::Budget() const {
  return l_.slow_peer_grace_seconds + moved_ / l_.min_bytes_per_second - waited_;
}

bool ConnStream::SlowBody() {
  char msg[160];
  std::snprintf(msg, sizeof msg,
                "the request body arrives slower than %.0f bytes/s (after a %.0f s grace)",
                l_.min_bytes_per_second, l_.slow_peer_grace_seconds);
  return Reject(408, codes::kRequestTimeout, msg);
}

bool ConnStream::Fill() {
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

bool ConnStream::Track(char ch) {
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

bool ConnStream::Reject(int status, const char* code, const std::string& message) {
  if (!c_.dead) {
    const std::string r = RawErrorResponse(status, code, message);
    WriteAll(c_.fd, r.data(), r.size(), 2.0);
    c_.dead = true;
  }
  return false;
}

}  // namespace jointlab::api::http_detail
