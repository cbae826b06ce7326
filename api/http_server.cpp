#include "http_server.h"

#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "errors.h"
#include "http_conn.h"
#include "http_head.h"

namespace jointlab::api {

using namespace http_detail;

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
  if (!std::isfinite(linger_seconds) || linger_seconds < 0 || linger_seconds > 600)
    return Status::Invalid("linger_seconds", "must be within 0..600");
  if (prebuffer_body_bytes > max_prebuffered_bytes)
    return Status::Invalid("prebuffer_body_bytes", "must be at most max_prebuffered_bytes");
  if (max_prebuffered_bytes > (size_t{1} << 34))
    return Status::Invalid("max_prebuffered_bytes", "must be at most 16 GiB");
  if (max_buffered_answer_bytes > (size_t{1} << 36))
    return Status::Invalid("max_buffered_answer_bytes", "must be at most 64 GiB");
  return Status::Ok();
}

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

void GuardedServer::Linger(Conn* c) {
  if (limits_.linger_seconds <= 0 || limits_.linger_bytes == 0 || stopping_.load()) {
    CloseConn(c);
    return;
  }
  ReleaseBuffers(c);
  c->pos = c->len = 0;  // what was read ahead of the answer is dropped as well
  // FIN after the answer: the peer sees the end of the answer, and the reset that close() would
  // send while its bytes are still arriving is put off until they have been read.
  ::shutdown(c->fd, SHUT_WR);
  c->linger = true;
  c->linger_until = Mono() + limits_.linger_seconds;
  c->linger_left = limits_.linger_bytes;
  {
    std::lock_guard<std::mutex> lock(mu_);
    returned_.push_back(c);
  }
  Wake();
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
    Linger(c);  // the guard answered before the body was read (or the socket failed)
    return;
  }
  const bool close = !ok || closed || last || c->close_after || stopping_.load() || c->eof;
  // Whatever is left to do (writing the rest of the answer, waiting for the next request, or
  // a pipelined request already buffered) is the poll thread's.
  c->close_when_flushed = close;
  if (c->out_pos == c->out.size()) {
    if (close) {
      Linger(c);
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
    Linger(c);
    return;
  }
  DropBrotli(c->buf.data() + c->pos, end + 4);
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

}  // namespace jointlab::api
