// The guarded server's poll thread: accepts connections, reads request heads and small bodies,
// writes the rest of answers for slow peers, and expires what waits too long. One round of
// PollLoop() polls every connection it holds once.
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>

#include "errors.h"
#include "http_conn.h"
#include "http_server.h"

namespace jointlab::api {

using namespace http_detail;

/// What the poll thread holds between rounds.
struct GuardedServer::PollSet {
  std::vector<Conn*> idle;          ///< waiting for a request head
  std::vector<Conn*> accepted;      ///< accepted this round: idle from the next
  std::vector<Conn*> bodies;        ///< waiting for the rest of a small body
  std::vector<Conn*> fresh_bodies;  ///< heads complete this round: in `bodies` from the next
  std::vector<Conn*> flushing;      ///< writing the rest of an answer
  std::vector<Conn*> lingering;     ///< read to their end before they are closed
  /// [0] the wake pipe, [1] the listening socket, then idle, bodies, flushing and lingering in
  /// that order.
  std::vector<pollfd> fds;
  size_t at = 2;          ///< fds[at] belongs to the connection being looked at
  double stopped_at = 0;  ///< when Stop() was first seen (monotonic s; 0 = not yet)
  bool recheck = false;   ///< a connection has input buffered: poll without waiting

  /// The poll events of the next connection in fds order (nullptr: one evicted this round).
  short Events(const Conn* c) {
    const short ev = c && at < fds.size() && fds[at].fd == c->fd ? fds[at].revents : 0;
    ++at;
    return ev;
  }
};

void GuardedServer::PollLoop() {
  PollSet p;
  for (;;) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      for (Conn* c : returned_)
        (c->linger ? p.lingering : c->out_pos < c->out.size() ? p.flushing : p.idle).push_back(c);
      returned_.clear();
    }
    if (stopping_.load() && DrainForStop(p)) return;
    const double now = Mono();
    const double next = BuildPollSet(p, now);
    const int rc = ::poll(p.fds.data(), p.fds.size(), p.recheck ? 0 : Ms(next - now) + 1);
    if (rc < 0 && errno != EINTR) continue;
    if (p.fds[0].revents) {
      char buf[256];
      while (::read(wake_[0], buf, sizeof buf) > 0) {
      }
    }
    if (listen_fd_ >= 0 && (p.fds[1].revents & POLLIN)) AcceptAll(p);
    p.at = 2;
    ServiceIdle(p);
    ServiceBodies(p);
    ServiceFlushing(p);
    ServiceLingering(p);
  }
}

bool GuardedServer::DrainForStop(PollSet& p) {
  constexpr double kStopFlushSeconds = 3.0;
  if (listen_fd_ >= 0) {
    ::close(listen_fd_);
    listen_fd_ = -1;
  }
  // Answers being written are in flight: they get a few seconds to finish, not the whole
  // slow-peer budget (a client that does not read must not hold up a shutdown).
  if (p.stopped_at == 0) p.stopped_at = Mono();
  for (Conn* c : p.idle) CloseConn(c);
  p.idle.clear();
  for (Conn* c : p.bodies) CloseConn(c);
  p.bodies.clear();
  for (Conn* c : p.lingering) CloseConn(c);
  p.lingering.clear();
  if (Mono() - p.stopped_at > kStopFlushSeconds) {
    for (Conn* c : p.flushing) CloseConn(c);
    p.flushing.clear();
  }
  std::lock_guard<std::mutex> lock(mu_);
  return open_conns_ == 0;
}

double GuardedServer::BuildPollSet(PollSet& p, double now) {
  const double grace = limits_.slow_peer_grace_seconds;
  const double rate = limits_.min_bytes_per_second;
  double next = now + 1.0;
  p.fds.clear();
  p.fds.push_back({wake_[0], POLLIN, 0});
  const bool accepting = listen_fd_ >= 0 && now >= accept_paused_until_;
  if (listen_fd_ >= 0 && !accepting) next = std::min(next, accept_paused_until_);
  p.fds.push_back({listen_fd_, static_cast<short>(accepting ? POLLIN : 0), 0});
  p.recheck = false;
  for (const Conn* c : p.idle) {
    p.fds.push_back({c->fd, POLLIN, 0});
    p.recheck = p.recheck || c->recheck;
    next = std::min(next, c->partial_since > 0 ? c->partial_since + limits_.head_timeout_seconds
                                               : c->idle_deadline);
  }
  for (const Conn* c : p.bodies) {
    p.fds.push_back({c->fd, POLLIN, 0});
    next = std::min(next, c->body_since + grace + static_cast<double>(c->len - c->pos) / rate);
  }
  for (const Conn* c : p.flushing) {
    p.fds.push_back({c->fd, POLLOUT, 0});
    next = std::min(next, c->flush_since + grace + c->flush_moved / rate);
  }
  for (const Conn* c : p.lingering) {
    p.fds.push_back({c->fd, POLLIN, 0});
    next = std::min(next, c->linger_until);
  }
  return next;
}

void GuardedServer::AcceptAll(PollSet& p) {
  for (;;) {
    sockaddr_storage ss;
    socklen_t sl = sizeof ss;
    const int fd =
        ::accept4(listen_fd_, reinterpret_cast<sockaddr*>(&ss), &sl, SOCK_NONBLOCK | SOCK_CLOEXEC);
    if (fd < 0) {
      // Out of file descriptors: the pending connection stays in the backlog and the
      // listening socket stays readable; look again in 100 ms instead of spinning.
      if (errno == EMFILE || errno == ENFILE || errno == ENOBUFS || errno == ENOMEM)
        accept_paused_until_ = Mono() + 0.1;
      return;
    }
    std::string ip;
    int port = -1;
    AddrToString(ss, ip, port);
    if (const char* refused = CountPeer(p, ip)) {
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
    p.accepted.push_back(c);
  }
}

const char* GuardedServer::CountPeer(PollSet& p, const std::string& ip) {
  // An address at its limit makes room first by closing its longest-idle connection (one
  // waiting for a request, keep-alive or a stalled head): a new request from it, a health check
  // say, is served; only an address whose connections are all busy is refused.
  bool at_limit = false;
  {
    std::lock_guard<std::mutex> lock(mu_);
    const auto it = conns_of_.find(ip);
    at_limit = it != conns_of_.end() && it->second >= limits_.max_connections_per_client;
  }
  if (at_limit) {
    auto oldest = p.idle.end();
    for (auto i = p.idle.begin(); i != p.idle.end(); ++i)
      if (*i && (*i)->remote_ip == ip &&
          (oldest == p.idle.end() || (*i)->idle_deadline < (*oldest)->idle_deadline))
        oldest = i;
    // Accepted this round and not polled yet: older than anything accepted after them, and
    // (not in this round's poll set) removed outright.
    auto young = p.accepted.end();
    for (auto i = p.accepted.begin(); i != p.accepted.end(); ++i)
      if ((*i)->remote_ip == ip &&
          (young == p.accepted.end() || (*i)->idle_deadline < (*young)->idle_deadline))
        young = i;
    if (oldest != p.idle.end()) {
      CloseConn(*oldest);
      *oldest = nullptr;  // its poll entry is skipped by ServiceIdle
    } else if (young != p.accepted.end()) {
      CloseConn(*young);
      p.accepted.erase(young);
    }
  }
  const char* refused = nullptr;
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
  return refused;
}

void GuardedServer::ServiceIdle(PollSet& p) {
  // Idle connections: read what arrived; a complete head goes to a request thread (or is read
  // on to its body first), so that a client that sends half a request never holds one.
  // Expired ones are closed.
  std::vector<Conn*> still;
  for (Conn* c : p.idle) {
    const short ev = p.Events(c);
    if (!c) continue;
    if ((ev & (POLLIN | POLLHUP | POLLERR)) || c->recheck) {
      c->recheck = false;
      const HeadRead r = ReadHead(*c, limits_.max_head_bytes);
      if (r == HeadRead::kComplete) {
        Admit(c, p.fresh_bodies);
        continue;
      }
      if (r == HeadRead::kTooLarge) {
        const std::string resp = RawErrorResponse(
            431, codes::kHeadersTooLarge,
            "the request head is larger than " + std::to_string(limits_.max_head_bytes) + " bytes");
        WriteAll(c->fd, resp.data(), resp.size(), 2.0);
        Linger(c);
        continue;
      }
      if (r == HeadRead::kClosed || c->eof) {
        CloseConn(c);
        continue;
      }
    }
    const bool partial = c->partial_since > 0;
    const double deadline =
        partial ? c->partial_since + limits_.head_timeout_seconds : c->idle_deadline;
    if (Mono() >= deadline) {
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
  p.idle.swap(still);
  p.idle.insert(p.idle.end(), p.accepted.begin(), p.accepted.end());  // polled from the next
  p.accepted.clear();
}

void GuardedServer::ServiceBodies(PollSet& p) {
  // Small bodies being read ahead: within the slow-peer budget, or 408.
  const double grace = limits_.slow_peer_grace_seconds;
  const double rate = limits_.min_bytes_per_second;
  std::vector<Conn*> still;
  for (Conn* c : p.bodies) {
    const short ev = p.Events(c);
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
  p.bodies.swap(still);
  p.bodies.insert(p.bodies.end(), p.fresh_bodies.begin(), p.fresh_bodies.end());
  p.fresh_bodies.clear();
}

void GuardedServer::ServiceFlushing(PollSet& p) {
  // Answers being written for slow peers: within the slow-peer budget, or dropped.
  const double grace = limits_.slow_peer_grace_seconds;
  const double rate = limits_.min_bytes_per_second;
  std::vector<Conn*> still;
  for (Conn* c : p.flushing) {
    const short ev = p.Events(c);
    if (ev & (POLLOUT | POLLHUP | POLLERR)) {
      const ssize_t sent = SendSome(c->fd, c->out.data() + c->out_pos, c->out.size() - c->out_pos);
      if (sent < 0) {
        CloseConn(c);
        continue;
      }
      c->out_pos += static_cast<size_t>(sent);
      c->flush_moved += static_cast<double>(sent);
      if (c->out_pos == c->out.size()) {
        ReleaseBuffers(c);
        if (stopping_.load()) {
          CloseConn(c);
        } else if (c->close_when_flushed) {
          Linger(c);
        } else {
          c->recheck = c->pos < c->len;
          c->idle_deadline = Mono() + limits_.keep_alive_seconds;
          p.idle.push_back(c);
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
  p.flushing.swap(still);
}

void GuardedServer::ServiceLingering(PollSet& p) {
  // Connections closed after their answer: what the peer still sends is read and dropped, until
  // it closes its side, the byte or time budget runs out, or the socket fails.
  std::vector<Conn*> still;
  const double now = Mono();
  for (Conn* c : p.lingering) {
    const short ev = p.Events(c);
    bool done = now >= c->linger_until;
    if (!done && (ev & (POLLIN | POLLHUP | POLLERR))) {
      char buf[65536];
      for (;;) {
        const ssize_t n = ::recv(c->fd, buf, sizeof buf, 0);
        if (n > 0) {
          const size_t got = static_cast<size_t>(n);
          if (got >= c->linger_left) {
            done = true;
            break;
          }
          c->linger_left -= got;
          continue;
        }
        if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) break;
        if (n < 0 && errno == EINTR) continue;
        done = true;  // the peer's end (0) or an error
        break;
      }
    }
    if (done)
      CloseConn(c);
    else
      still.push_back(c);
  }
  p.lingering.swap(still);
}

}  // namespace jointlab::api
