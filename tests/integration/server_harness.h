// Test helpers: the real `jointlab serve` on a free loopback port with a temporary database,
// an HTTP client for it, raw sockets for hostile requests, and waiting without timing asserts.
#pragma once

#include <arpa/inet.h>
#include <dirent.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <httplib.h>
#include <nlohmann/json.hpp>

#include "../support/temp_dir.h"

namespace jltest {

namespace fs = std::filesystem;
using nlohmann::json;

/// Generous: these wait for things to happen, they never assert how fast.
inline constexpr double kWaitSeconds = 120.0;

inline double Now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

/// A ThreadSanitizer build: a process's memory figures include the sanitizer's shadow memory, and
/// workers run without their address-space limit (supervisor.cpp); tests of either skip that part.
#if defined(__SANITIZE_THREAD__)
inline constexpr bool kThreadSanitizer = true;
#else
inline constexpr bool kThreadSanitizer = false;
#endif

/// Peak resident memory of a process, kB (VmHWM); -1 when it cannot be read.
inline long PeakRssKb(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::stol(line.substr(6));
  return -1;
}

/// Deadlines are multiplied by JOINTLAB_TEST_TIME_FACTOR (default 1; the ThreadSanitizer run
/// of CI sets it, as everything runs 5-15x slower there).
inline double TimeFactor() {
  const char* v = std::getenv("JOINTLAB_TEST_TIME_FACTOR");
  const double f = v ? std::atof(v) : 1.0;
  return f >= 1.0 ? f : 1.0;
}

/// Polls `pred` every 20 ms until it holds or `timeout` (x TimeFactor()) seconds pass.
inline bool WaitFor(const std::function<bool()>& pred, double timeout = kWaitSeconds) {
  const double end = Now() + timeout * TimeFactor();
  while (Now() < end) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  return pred();
}

/// Checks `pred` every `step` seconds (at most 1) for `seconds`: true if it held at every look,
/// false at the first look where it did not. For "this must not happen for a while", instead of
/// one long sleep.
inline bool HoldsFor(double seconds, const std::function<bool()>& pred, double step = 0.25) {
  const double end = Now() + seconds;
  while (Now() < end) {
    if (!pred()) return false;
    std::this_thread::sleep_for(std::chrono::duration<double>(std::min(step, 1.0)));
  }
  return pred();
}

/// Options of a server started by a test.
struct ServerOptions {
  int workers = 1;
  std::vector<std::string> extra;  ///< more command-line arguments
  int max_open_files = 0;          ///< RLIMIT_NOFILE of the server (0: inherited)
  /// Soft RLIMIT_FSIZE of the server and its workers, bytes (0: inherited); the hard limit is
  /// left unlimited, so that SetFileSizeLimit can give the space back.
  long long max_file_bytes = 0;
  /// More environment variables of the server (and so of its workers): "NAME=value".
  std::vector<std::string> env = {};
};

/// `jointlab serve` as a child process. The destructor SIGKILLs it if it still runs (its workers
/// follow it, by PR_SET_PDEATHSIG).
class Server {
 public:
  /// Starts a server on `dir`/jointlab.db (the directory is reused by restarts).
  static std::unique_ptr<Server> Start(const std::string& dir, const ServerOptions& o = {}) {
    auto s = std::unique_ptr<Server>(new Server);
    s->dir_ = dir;
    const std::string port_file = dir + "/port";
    std::error_code ec;
    fs::remove(port_file, ec);
    std::vector<std::string> args = {
        JOINTLAB_BINARY, "serve",       "--db",    dir + "/jointlab.db", "--listen",
        "127.0.0.1:0",   "--port-file", port_file, "--workers",          std::to_string(o.workers)};
    args.insert(args.end(), o.extra.begin(), o.extra.end());
    s->pid_ = Spawn(args, dir + "/server.log", o.max_open_files, o.max_file_bytes, o.env);
    if (!WaitFor([&] { return fs::exists(port_file) || !s->Alive(); }, 60)) return nullptr;
    if (!s->Alive()) return nullptr;
    std::ifstream(port_file) >> s->port_;
    httplib::Client cli("127.0.0.1", s->port_);
    if (!WaitFor(
            [&] {
              auto r = cli.Get("/healthz");
              return r && r->status == 200;
            },
            60))
      return nullptr;
    return s;
  }

  ~Server() {
    if (Alive()) Kill(SIGKILL);
    Wait(30);
  }

  int port() const { return port_; }
  pid_t pid() const { return pid_; }
  std::string base() const { return "http://127.0.0.1:" + std::to_string(port_); }
  std::string Log() const {
    std::ifstream f(dir_ + "/server.log");
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
  }

  bool Alive() {
    if (pid_ <= 0 || reaped_) return false;
    int st = 0;
    const pid_t r = ::waitpid(pid_, &st, WNOHANG);
    if (r == pid_) {
      reaped_ = true;
      status_ = st;
      return false;
    }
    return true;
  }
  void Kill(int sig) { ::kill(pid_, sig); }
  /// Waits for the server to exit; its exit code, or -1 (still running or killed by a signal).
  int Wait(double timeout) {
    WaitFor([&] { return !Alive(); }, timeout);
    if (!reaped_) return -1;
    return WIFEXITED(status_) ? WEXITSTATUS(status_) : -1;
  }
  bool KilledBySignal() const { return reaped_ && WIFSIGNALED(status_); }

  /// Sets the soft RLIMIT_FSIZE of the server and its workers (bytes; RLIM_INFINITY: none), as
  /// when a full disk gets space again. False if a process refused it.
  bool SetFileSizeLimit(rlim_t bytes) {
    bool ok = true;
    std::vector<pid_t> all = Children();
    all.push_back(pid_);
    for (pid_t p : all) {
      rlimit lim{};
      lim.rlim_cur = bytes;
      lim.rlim_max = RLIM_INFINITY;
      ok = ::prlimit(p, RLIMIT_FSIZE, &lim, nullptr) == 0 && ok;
    }
    return ok;
  }

  /// The server's child processes (its workers).
  std::vector<pid_t> Children() const { return ChildrenOf(pid_); }

  static std::vector<pid_t> ChildrenOf(pid_t parent) {
    std::vector<pid_t> out;
    DIR* d = ::opendir("/proc");
    if (!d) return out;
    while (dirent* e = ::readdir(d)) {
      const std::string name = e->d_name;
      if (name.empty() || name.find_first_not_of("0123456789") != std::string::npos) continue;
      std::ifstream f("/proc/" + name + "/stat");
      std::string stat;
      std::getline(f, stat);
      const auto close = stat.rfind(')');
      if (close == std::string::npos) continue;
      std::istringstream rest(stat.substr(close + 2));
      char state = 0;
      pid_t ppid = 0;
      rest >> state >> ppid;
      if (ppid == parent && state != 'Z') out.push_back(static_cast<pid_t>(std::stol(name)));
    }
    ::closedir(d);
    return out;
  }

  /// True when `pid` has exited (gone, or a zombie nobody reaped yet).
  static bool Gone(pid_t pid) {
    std::ifstream f("/proc/" + std::to_string(pid) + "/stat");
    std::string stat;
    if (!std::getline(f, stat)) return true;
    const auto close = stat.rfind(')');
    return close == std::string::npos || close + 2 >= stat.size() || stat[close + 2] == 'Z';
  }

  /// Runs a command with stdout and stderr appended to `log`; returns its pid.
  static pid_t Spawn(const std::vector<std::string>& args, const std::string& log,
                     int max_open_files = 0, long long max_file_bytes = 0,
                     const std::vector<std::string>& env = {}) {
    std::vector<char*> argv;
    std::vector<std::string> copy = args;
    for (std::string& a : copy) argv.push_back(a.data());
    argv.push_back(nullptr);
    const pid_t pid = ::fork();
    if (pid == 0) {
      const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      if (fd >= 0) {
        ::dup2(fd, 1);
        ::dup2(fd, 2);
      }
      if (max_open_files > 0) {
        rlimit lim{};
        lim.rlim_cur = lim.rlim_max = static_cast<rlim_t>(max_open_files);
        ::setrlimit(RLIMIT_NOFILE, &lim);
      }
      if (max_file_bytes > 0) {
        rlimit lim{};
        lim.rlim_cur = static_cast<rlim_t>(max_file_bytes);
        lim.rlim_max = RLIM_INFINITY;
        ::setrlimit(RLIMIT_FSIZE, &lim);
      }
      for (const std::string& kv : env) {
        const size_t eq = kv.find('=');
        if (eq != std::string::npos) ::setenv(kv.substr(0, eq).c_str(), kv.c_str() + eq + 1, 1);
      }
      ::execv(argv[0], argv.data());
      ::_exit(127);
    }
    return pid;
  }

 private:
  Server() = default;
  std::string dir_;
  pid_t pid_ = -1;
  int port_ = 0;
  bool reaped_ = false;
  int status_ = 0;
};

/// A response as a test sees it.
struct Reply {
  int status = 0;  ///< 0: no response (transport error)
  std::string body;
  json doc;  ///< the body parsed, or discarded
  httplib::Headers headers;
  std::string header(const std::string& k) const {
    auto it = headers.find(k);
    return it == headers.end() ? "" : it->second;
  }
};

inline Reply ToReply(const httplib::Result& r) {
  Reply out;
  if (!r) return out;
  out.status = r->status;
  out.body = r->body;
  out.headers = r->headers;
  out.doc = json::parse(r->body, nullptr, false);
  return out;
}

/// A small client bound to one server.
class Api {
 public:
  explicit Api(int port, std::string token = {})
      : cli_("127.0.0.1", port), token_(std::move(token)) {
    cli_.set_read_timeout(60, 0);
    cli_.set_connection_timeout(10, 0);
  }
  Reply Get(const std::string& path) { return ToReply(cli_.Get(path.c_str(), Auth())); }
  Reply Post(const std::string& path, const std::string& body,
             const std::string& content_type = "application/json") {
    return ToReply(cli_.Post(path.c_str(), Auth(), body, content_type.c_str()));
  }
  Reply Delete(const std::string& path) { return ToReply(cli_.Delete(path.c_str(), Auth())); }
  Reply Submit(const json& spec) { return Post("/api/v1/jobs", spec.dump()); }
  /// Submits and returns the new job's id (asserting 202).
  std::string SubmitOk(const json& spec) {
    Reply r = Submit(spec);
    EXPECT_EQ(r.status, 202) << r.body;
    return r.doc.is_object() ? r.doc.value("id", "") : "";
  }
  json Job(const std::string& id) { return Get("/api/v1/jobs/" + id).doc; }
  /// Waits until the job's status satisfies `pred`; returns the last document.
  json WaitJob(const std::string& id, const std::function<bool(const json&)>& pred,
               double timeout = kWaitSeconds) {
    json last;
    WaitFor(
        [&] {
          last = Job(id);
          return last.is_object() && pred(last);
        },
        timeout);
    return last;
  }
  json WaitDone(const std::string& id, double timeout = kWaitSeconds) {
    return WaitJob(
        id,
        [](const json& j) {
          const std::string s = j.value("status", "");
          return s == "succeeded" || s == "failed" || s == "cancelled";
        },
        timeout);
  }
  json WaitRunning(const std::string& id, double timeout = kWaitSeconds) {
    return WaitJob(
        id, [](const json& j) { return j.value("status", "") != "queued"; }, timeout);
  }
  /// Every job id, following the cursor.
  std::vector<std::string> AllJobIds(int page = 1000) {
    std::vector<std::string> ids;
    std::string cursor;
    for (;;) {
      Reply r = Get("/api/v1/jobs?limit=" + std::to_string(page) +
                    (cursor.empty() ? "" : "&cursor=" + cursor));
      if (r.status != 200) break;
      for (const json& j : r.doc["jobs"]) ids.push_back(j["id"]);
      if (r.doc["next_cursor"].is_null()) break;
      cursor = r.doc["next_cursor"];
    }
    return ids;
  }
  httplib::Client& raw() { return cli_; }

 private:
  httplib::Headers Auth() const {
    httplib::Headers h;
    if (!token_.empty()) h.emplace("Authorization", "Bearer " + token_);
    return h;
  }
  httplib::Client cli_;
  std::string token_;
};

/// A blocking TCP connection to 127.0.0.1:port, or -1.
inline int ConnectLoopback(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) return -1;
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(static_cast<uint16_t>(port));
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
    ::close(fd);
    return -1;
  }
  return fd;
}

/// Sends `request` bytes on a fresh connection and reads the first complete response (or, with
/// `until_close`, everything until the server closes), at most `timeout` seconds. Returns what
/// came back ("" when nothing).
inline std::string RawExchange(int port, const std::string& request, double timeout = 30.0,
                               bool until_close = false) {
  const int fd = ConnectLoopback(port);
  if (fd < 0) return "";
  size_t off = 0;
  const double end = Now() + timeout;
  ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) | O_NONBLOCK);
  std::string got;
  bool wrote_all = request.empty();
  while (Now() < end) {
    pollfd p = {fd, static_cast<short>(POLLIN | (wrote_all ? 0 : POLLOUT)), 0};
    if (::poll(&p, 1, 100) <= 0) continue;
    if (p.revents & POLLIN) {
      char buf[65536];
      const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
      if (n <= 0) break;
      got.append(buf, static_cast<size_t>(n));
      // A complete response with a Content-Length: done.
      const auto head_end = got.find("\r\n\r\n");
      if (!until_close && head_end != std::string::npos) {
        std::string head = got.substr(0, head_end);
        for (char& c : head) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
        const auto cl = head.find("content-length: ");
        if (cl != std::string::npos) {
          const size_t len = std::stoul(head.substr(cl + 16));
          if (got.size() >= head_end + 4 + len) break;
        }
      }
    }
    if (!wrote_all && (p.revents & POLLOUT)) {
      const ssize_t n = ::send(fd, request.data() + off, request.size() - off, MSG_NOSIGNAL);
      if (n > 0) off += static_cast<size_t>(n);
      if (n < 0 && errno != EAGAIN) wrote_all = true;  // the server closed on us: read what it said
      if (off >= request.size()) wrote_all = true;
    }
    if (p.revents & (POLLHUP | POLLERR)) {
      char buf[65536];
      const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
      if (n > 0) got.append(buf, static_cast<size_t>(n));
      break;
    }
  }
  ::close(fd);
  return got;
}

/// Sends the whole of `request` before it reads anything (as a client that does not wait for
/// 100-continue does, Python's urllib say), then reads until the server closes, at most `timeout`
/// seconds. Returns what came back; "" when the send failed (a reset: the answer was lost).
inline std::string SendAllThenRead(int port, const std::string& request, double timeout = 30.0) {
  const int fd = ConnectLoopback(port);
  if (fd < 0) return "";
  timeval tv{static_cast<time_t>(timeout), 0};
  ::setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
  for (size_t off = 0; off < request.size();) {
    const ssize_t n = ::send(fd, request.data() + off, request.size() - off, MSG_NOSIGNAL);
    if (n <= 0) {
      ::close(fd);
      return "";
    }
    off += static_cast<size_t>(n);
  }
  std::string got;
  char buf[65536];
  for (;;) {
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) break;  // the server's end, a reset or the timeout
    got.append(buf, static_cast<size_t>(n));
  }
  ::close(fd);
  return got;
}

/// A connection that sent `partial` (half a request) and then stalls; closed by the destructor.
class StalledClient {
 public:
  /// rcvbuf > 0 sets a small receive buffer, so that an answer not read stays in the server.
  StalledClient(int port, const std::string& partial, int rcvbuf = 0) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    if (rcvbuf > 0) ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &rcvbuf, sizeof rcvbuf);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<uint16_t>(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0)
      (void)!::send(fd_, partial.data(), partial.size(), MSG_NOSIGNAL);
  }
  ~StalledClient() { ::close(fd_); }
  /// Sends more of the request (false once the server has closed).
  bool Send(const std::string& more) {
    return ::send(fd_, more.data(), more.size(), MSG_NOSIGNAL) == static_cast<ssize_t>(more.size());
  }
  /// Reads for `seconds` at about `bytes_per_second`; true when the server closed.
  bool ReadSlowly(double seconds, double bytes_per_second) {
    const double end = Now() + seconds;
    char b[1024];
    while (Now() < end) {
      const ssize_t n = ::recv(fd_, b, sizeof b, MSG_DONTWAIT);
      if (n == 0) return true;
      if (n > 0) got_.append(b, static_cast<size_t>(n));
      std::this_thread::sleep_for(
          std::chrono::duration<double>(n > 0 ? static_cast<double>(n) / bytes_per_second : 0.01));
    }
    return false;
  }
  /// What the server has answered so far (never blocks).
  std::string Received() {
    char b[4096];
    for (;;) {
      const ssize_t n = ::recv(fd_, b, sizeof b, MSG_DONTWAIT);
      if (n <= 0) break;
      got_.append(b, static_cast<size_t>(n));
    }
    return got_;
  }
  StalledClient(const StalledClient&) = delete;
  StalledClient& operator=(const StalledClient&) = delete;

 private:
  int fd_ = -1;
  std::string got_;
};

/// The status code of a raw response ("HTTP/1.1 413 ..." -> 413), or 0.
inline int RawStatus(const std::string& resp) {
  if (resp.size() < 12 || resp.compare(0, 5, "HTTP/") != 0) return 0;
  return std::atoi(resp.c_str() + 9);
}

/// The JSON body of a raw response (discarded when there is none).
inline json RawBody(const std::string& resp) {
  const auto p = resp.find("\r\n\r\n");
  if (p == std::string::npos) return json(json::value_t::discarded);
  return json::parse(resp.substr(p + 4), nullptr, false);
}

/// A fast job: the plant on half a second of the paper's sine (a few ms).
inline json FastSpec(const std::string& name = "fast") {
  return {
      {"type", "simulate"}, {"name", name}, {"reference", {{"kind", "sine"}, {"duration", 0.5}}}};
}

/// A small identification (a second or so).
inline json SmallIdentify(int iterations = 20, const std::string& name = "small identify") {
  return {{"type", "identify"}, {"name", name}, {"rknn", {{"iterations", iterations}}}};
}

/// An identification that runs for minutes unless stopped (cancellable each iteration).
inline json LongIdentify(const std::string& name = "long identify") {
  return {{"type", "identify"},
          {"name", name},
          {"rknn", {{"iterations", 100000}, {"tolerance", 1e-300}}}};
}

}  // namespace jltest
