#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>

#include "errors.h"
#include "http_conn.h"
#include "http_head.h"

namespace jointlab::api::http_detail {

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

}  // namespace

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

}  // namespace jointlab::api::http_detail
