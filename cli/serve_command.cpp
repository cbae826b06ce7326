// `jointlab serve`: the REST API on a guarded httplib server, the supervisor and its workers.
#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <sstream>
#include <thread>

// Before api.h: httplib.h's <resolv.h> `_res` macro breaks the Eigen headers after it.
#include "study_conductor.h"

#include "api.h"
#include "commands.h"
#include "http_server.h"
#include "jointlab/storage/pg_store.h"
#include "process_memory.h"
#include "signals.h"
#include "supervisor.h"

namespace jointlab::cli {

using namespace api;  // NOLINT: the command drives the api room

namespace {

constexpr const char* kServeHelp =
    "usage: jointlab serve [--db PATH|URL] [--listen HOST:PORT] [--workers N] [--token-file FILE]\n"
    "                      [--max-body-mb N] [--max-attempts N] [--port-file FILE] [--web-dir "
    "DIR]\n"
    "                      [--http-threads N] [--cancel-grace S] [--shutdown-grace S]\n"
    "                      [--worker-memory-mb N] [--max-job-seconds S] [--allow-host NAME]\n"
    "The REST API, the job queue and its worker processes.\n"
    "  --db PATH|URL       the SQLite database (created when missing; one server each), or\n"
    "                      postgresql://USER@HOST:PORT/DB shared by several servers and worker\n"
    "                      pools (the password from PGPASSFILE or PGPASSWORD); default "
    "./jointlab.db\n"
    "  --listen HOST:PORT  default 127.0.0.1:8080; port 0 takes a free port (see --port-file)\n"
    "  --workers N         worker processes (one job each; 0: a front end alone); default: the\n"
    "                      number of cores\n"
    "  --token-file FILE   bearer token for every write request (POST, DELETE). Without one the "
    "server\n"
    "                      listens on loopback addresses only\n"
    "  --max-body-mb N     largest request body, MiB; default 256 (a CSV of ~8 million samples)\n"
    "  --max-attempts N    runs of a job whose worker dies before it counts as failed; default 3\n"
    "  --port-file FILE    write the bound port to FILE once listening\n"
    "  --web-dir DIR       the web UI's files; default ./web when it exists\n"
    "  --http-threads N    request threads; default 8\n"
    "  --cancel-grace S    a cancelled job still running after S seconds: its worker is killed; 5\n"
    "  --shutdown-grace S  on SIGTERM, workers still running after S seconds are killed; 10\n"
    "  --worker-memory-mb N  address space of each worker (a job that needs more fails, out of\n"
    "                      memory); 0 = no limit; default 8192\n"
    "  --max-job-seconds S a job running longer fails with that reason and its worker is\n"
    "                      replaced; 0 = no limit; default 21600 (6 h)\n"
    "  --allow-host NAME   the server answers only requests whose Host is its listen address,\n"
    "                      a loopback name or (with --token-file) an IP address; NAME adds\n"
    "                      one (repeatable): the DNS name a token server is reached by\n"
    "SIGTERM or SIGINT: stop accepting, stop jobs at a safe point (they go back to the queue),\n"
    "exit 0.\n";

/// Everything `jointlab serve` is told on its command line.
struct ServeOptions {
  std::string db = "./jointlab.db";
  std::string host = "127.0.0.1";
  int port = 8080;
  int workers = 1;
  std::string token_file;
  double max_body_mb = 256;
  int max_attempts = 3;
  std::string port_file;
  std::string web_dir;
  int http_threads = 8;
  double cancel_grace = 5;
  double shutdown_grace = 10;
  double worker_memory_mb = 8192;
  double max_job_seconds = 6 * 3600;
  std::vector<std::string> allow_hosts;
  // Hidden (tests and operators who know them): one MAT import's wall-clock limit, s, and the
  // address space it may add to its child process, MiB (0: ApiOptions' default).
  double mat_import_seconds = 15;
  double mat_import_memory_mb = 0;

  /// Every field in range; the status names the option.
  Status Validate() const {
    if (db.empty()) return Status::Invalid("--db", "is empty");
    JL_RETURN_IF_ERROR(storage::CheckNoPassword(db, "--db"));
    if (host.empty()) return Status::Invalid("--listen", "needs a host");
    if (port < 0 || port > 65535)
      return Status::Invalid("--listen", "port must be within 0..65535");
    if (workers < 0 || workers > 256) return Status::Invalid("--workers", "must be within 0..256");
    if (!(max_body_mb >= 0.01) || max_body_mb > 16384)
      return Status::Invalid("--max-body-mb", "must be within 0.01..16384");
    if (max_attempts < 1 || max_attempts > 100)
      return Status::Invalid("--max-attempts", "must be within 1..100");
    if (http_threads < 1 || http_threads > 1024)
      return Status::Invalid("--http-threads", "must be within 1..1024");
    if (!(cancel_grace > 0) || cancel_grace > 3600)
      return Status::Invalid("--cancel-grace", "must be within 0..3600 s");
    if (!(shutdown_grace > 0) || shutdown_grace > 3600)
      return Status::Invalid("--shutdown-grace", "must be within 0..3600 s");
    if (!(worker_memory_mb == 0 || (worker_memory_mb >= 512 && worker_memory_mb <= 1048576)))
      return Status::Invalid("--worker-memory-mb", "must be 0 (no limit) or within 512..1048576");
    if (!(max_job_seconds == 0 || (max_job_seconds >= 1 && max_job_seconds <= 1e8)))
      return Status::Invalid("--max-job-seconds", "must be 0 (no limit) or within 1..1e8");
    if (!(mat_import_seconds >= 0.1 && mat_import_seconds <= 3600))
      return Status::Invalid("--mat-import-seconds", "must be within 0.1..3600");
    if (!(mat_import_memory_mb == 0 ||
          (mat_import_memory_mb >= 1 && mat_import_memory_mb <= 1048576)))
      return Status::Invalid("--mat-import-memory-mb", "must be 0 (default) or within 1..1048576");
    return Status::Ok();
  }
};

bool ToInt(const std::string& s, int& v) {
  if (s.empty() || s.size() > 9) return false;
  for (char c : s)
    if (c < '0' || c > '9') return false;
  v = std::stoi(s);
  return true;
}

bool ToDouble(const std::string& s, double& v) {
  char* end = nullptr;
  v = std::strtod(s.c_str(), &end);
  return !s.empty() && *end == '\0' && std::isfinite(v);
}

// "host:port", "[v6]:port", ":port" or "port".
bool ParseListen(const std::string& s, std::string& host, int& port) {
  std::string h, p;
  if (!s.empty() && s[0] == '[') {
    const auto close = s.find(']');
    if (close == std::string::npos || close + 1 >= s.size() || s[close + 1] != ':') return false;
    h = s.substr(1, close - 1);
    p = s.substr(close + 2);
  } else {
    const auto colon = s.rfind(':');
    if (colon == std::string::npos) {
      p = s;
    } else {
      h = s.substr(0, colon);
      p = s.substr(colon + 1);
      if (h.find(':') != std::string::npos) return false;  // a bare IPv6 address: needs [...]
    }
  }
  if (!ToInt(p, port)) return false;
  host = h.empty() ? "127.0.0.1" : h;
  return true;
}

Status ReadToken(const std::string& path, std::string& token) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return Status::Invalid("--token-file", "cannot read " + path);
  std::ostringstream ss;
  ss << f.rdbuf();
  token = ss.str();
  while (!token.empty() && std::isspace(static_cast<unsigned char>(token.back()))) token.pop_back();
  size_t b = 0;
  while (b < token.size() && std::isspace(static_cast<unsigned char>(token[b]))) ++b;
  token.erase(0, b);
  if (token.empty()) return Status::Invalid("--token-file", path + " is empty");
  if (token.size() < 16)
    return Status::Invalid("--token-file", "the token in " + path + " has " +
                                               std::to_string(token.size()) +
                                               " characters; a token needs at least 16");
  // RFC 6750's token68: what a client can send after "Bearer " as it is. Any other character
  // (a space, %, a quote) could never authenticate.
  size_t end = token.size();
  while (end > 0 && token[end - 1] == '=') --end;
  for (size_t i = 0; i < end; ++i) {
    const char c = token[i];
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' || c == '.' || c == '_' ||
          c == '~' || c == '+' || c == '/'))
      return Status::Invalid(
          "--token-file", "the token in " + path + " holds a character (at " + std::to_string(i) +
                              ") a bearer token cannot carry: use letters, digits and -._~+/");
  }
  std::error_code ec;
  const auto perms = std::filesystem::status(path, ec).permissions();
  if (!ec && (perms & (std::filesystem::perms::group_read | std::filesystem::perms::others_read)) !=
                 std::filesystem::perms::none)
    std::fprintf(stderr, "jointlab serve: warning: %s is readable by other users\n", path.c_str());
  return Status::Ok();
}

int Usage(const std::string& msg) {
  std::fprintf(stderr, "jointlab serve: %s\n%s", msg.c_str(), kServeHelp);
  return kExitUsage;
}

// One server per database: an exclusive lock on DB.lock, held for the process's life (the
// kernel drops it when the process dies, however it dies). Returns the fd, or -1 after saying why.
int LockDatabase(const std::string& db) {
  const std::string path = db + ".lock";
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd < 0) {
    std::fprintf(stderr, "jointlab serve: cannot create %s: %s\n", path.c_str(),
                 std::strerror(errno));
    return -1;
  }
  if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {
    char pid[32] = {0};
    const ssize_t n = ::pread(fd, pid, sizeof pid - 1, 0);
    (void)n;
    std::fprintf(
        stderr,
        "jointlab serve: another jointlab serve (pid %s) is using %s; one server per database\n",
        pid[0] ? std::string(pid).substr(0, std::string(pid).find('\n')).c_str() : "?", db.c_str());
    ::close(fd);
    return -1;
  }
  const std::string me = std::to_string(::getpid()) + "\n";
  if (::ftruncate(fd, 0) == 0) {
    const ssize_t w = ::pwrite(fd, me.data(), me.size(), 0);
    (void)w;
  }
  return fd;
}

// Reads the command line into `o`; kExitOk after --help, kExitUsage after a bad option (both
// printed), -1 to go on.
int ParseServeArgs(const std::vector<std::string>& args, ServeOptions& o) {
  const unsigned cores = std::thread::hardware_concurrency();
  o.workers = cores > 0 ? static_cast<int>(std::min(cores, 256u)) : 1;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--help" || a == "-h") {
      std::fputs(kServeHelp, stdout);
      return kExitOk;
    }
    static const char* kValued[] = {"--db",
                                    "--listen",
                                    "--workers",
                                    "--token-file",
                                    "--max-body-mb",
                                    "--max-attempts",
                                    "--port-file",
                                    "--web-dir",
                                    "--http-threads",
                                    "--cancel-grace",
                                    "--shutdown-grace",
                                    "--worker-memory-mb",
                                    "--max-job-seconds",
                                    "--allow-host",
                                    "--mat-import-seconds",
                                    "--mat-import-memory-mb"};
    bool known = false;
    for (const char* k : kValued) known = known || a == k;
    if (!known) return Usage("unknown option " + a);
    if (i + 1 >= args.size()) return Usage(a + " needs a value");
    const std::string& v = args[++i];
    bool ok = true;
    if (a == "--db")
      o.db = v;
    else if (a == "--listen")
      ok = ParseListen(v, o.host, o.port);
    else if (a == "--workers")
      ok = ToInt(v, o.workers);
    else if (a == "--token-file")
      o.token_file = v;
    else if (a == "--max-body-mb")
      ok = ToDouble(v, o.max_body_mb);
    else if (a == "--max-attempts")
      ok = ToInt(v, o.max_attempts);
    else if (a == "--port-file")
      o.port_file = v;
    else if (a == "--web-dir")
      o.web_dir = v;
    else if (a == "--http-threads")
      ok = ToInt(v, o.http_threads);
    else if (a == "--cancel-grace")
      ok = ToDouble(v, o.cancel_grace);
    else if (a == "--shutdown-grace")
      ok = ToDouble(v, o.shutdown_grace);
    else if (a == "--worker-memory-mb")
      ok = ToDouble(v, o.worker_memory_mb);
    else if (a == "--max-job-seconds")
      ok = ToDouble(v, o.max_job_seconds);
    else if (a == "--mat-import-seconds")
      ok = ToDouble(v, o.mat_import_seconds);
    else if (a == "--mat-import-memory-mb")
      ok = ToDouble(v, o.mat_import_memory_mb);
    else if (a == "--allow-host") {
      ok = !v.empty() && v.size() <= 253 && v.find_first_of(" /\t\r\n") == std::string::npos;
      std::string lower = v;
      for (char& ch : lower) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
      o.allow_hosts.push_back(lower);
    }
    if (!ok) return Usage(a + ": not a valid value: " + v);
  }
  return -1;
}

// This process's binary, resolved now (it runs the MAT imports: `jointlab mat-import`); the
// kernel's name for it when the link cannot be read.
std::string OwnExecutable() {
  char buf[4096];
  const ssize_t n = ::readlink("/proc/self/exe", buf, sizeof buf - 1);
  if (n <= 0 || static_cast<size_t>(n) >= sizeof buf - 1) return "/proc/self/exe";
  return std::string(buf, static_cast<size_t>(n));
}

// The API's options for this server: limits, the token, the hosts a tokenless server answers,
// and the hooks into the supervisor's workers.
ApiOptions ApiOptionsFor(const ServeOptions& o, const std::string& token,
                         server::Supervisor* supervisor, server::StudyConductor* studies) {
  ApiOptions ao;
  ao.db_path = o.db;
  ao.token = token;
  ao.max_body_bytes = static_cast<size_t>(o.max_body_mb * 1024.0 * 1024.0);
  ao.max_attempts = o.max_attempts;
  ao.web_dir = o.web_dir;
  ao.mat_import_exe = OwnExecutable();
  ao.mat_import_seconds = o.mat_import_seconds;
  ao.mat_import_memory_mb = static_cast<size_t>(o.mat_import_memory_mb);
  {
    // A web page whose name is rebound to this address must not reach it, reads included (with
    // a token the reads need none). A server with a token also answers any IP literal: it is
    // reached by the machine's addresses, which it cannot list, and a rebound name never is one.
    ao.allowed_hosts = {"localhost", "127.0.0.1", "[::1]"};
    std::string listen = o.host;
    for (char& ch : listen) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
    ao.allowed_hosts.push_back(listen.find(':') != std::string::npos ? "[" + listen + "]" : listen);
    for (const std::string& h : o.allow_hosts) ao.allowed_hosts.push_back(h);
    ao.allow_ip_hosts = !token.empty();
  }
  ao.on_queued = [supervisor, studies] {
    supervisor->WakeWorkers();
    studies->Wake();
  };
  ao.on_cancel_running = [supervisor, studies](const storage::JobRecord& j) {
    if (j.type == server::kStudyType)
      studies->Wake();  // the conductor cancels the children, then the study
    else
      supervisor->CancelRunning(j.id, j.lease_owner, j.attempt);
  };
  ao.worker_ids = [supervisor] { return supervisor->WorkerIds(); };
  // Event streams have threads of their own (HttpLimits::stream_threads).
  ao.max_event_streams = 4;
  return ao;
}

// Writes the bound port to o.port_file (atomically: a temporary file renamed), if asked.
void WritePortFile(const ServeOptions& o, int port) {
  if (o.port_file.empty()) return;
  const std::string tmp = o.port_file + ".tmp";
  { std::ofstream(tmp) << port << "\n"; }
  std::error_code ec;
  std::filesystem::rename(tmp, o.port_file, ec);
  if (ec)
    std::fprintf(stderr, "jointlab serve: cannot write %s: %s\n", o.port_file.c_str(),
                 ec.message().c_str());
}

// The options in range, the token read (or a loopback address without one), the web directory
// found; kExitUsage after saying why, -1 to go on.
int CheckServeOptions(ServeOptions& o, std::string& token) {
  const Status valid = o.Validate();
  if (!valid.ok()) return Usage(valid.ToString());
  if (!o.token_file.empty()) {
    const Status st = ReadToken(o.token_file, token);
    if (!st.ok()) return Usage(st.ToString());
  } else if (!IsLoopbackHost(o.host)) {
    std::fprintf(
        stderr,
        "jointlab serve: refusing to listen on %s without --token-file: anyone who can reach it "
        "could submit jobs. Give a token file, or listen on 127.0.0.1.\n",
        o.host.c_str());
    return kExitUsage;
  }
  if (o.web_dir.empty() && std::filesystem::exists("web/index.html")) o.web_dir = "web";
  return -1;
}

}  // namespace

int ServeCommand(const std::vector<std::string>& args) {
  ServeOptions o;
  if (const int rc = ParseServeArgs(args, o); rc >= 0) return rc;
  std::string token;
  if (const int rc = CheckServeOptions(o, token); rc >= 0) return rc;

  // One server per SQLite file; a PostgreSQL database is shared by design.
  const bool shared = storage::IsPostgresUrl(o.db);
  const int lock_fd = shared ? -2 : LockDatabase(o.db);
  if (lock_fd == -1) return kExitUsage;

  // Signals first, before any thread exists: SIGTERM/SIGINT stop, SIGCHLD reaps.
  auto sig = server::InstallSignalPipe({SIGTERM, SIGINT, SIGCHLD});
  if (!sig.ok()) {
    std::fprintf(stderr, "jointlab serve: %s\n", sig.status().ToString().c_str());
    return kExitJobFailed;
  }
  ::signal(SIGPIPE, SIG_IGN);
  // A file size limit (RLIMIT_FSIZE, a full quota) makes writes fail with EFBIG, which the store
  // reports as an error, instead of killing the server.
  ::signal(SIGXFSZ, SIG_IGN);
  // Large buffers (plots, uploads, trajectories) go back to the system when freed.
  KeepLargeBlocksOutOfTheHeap();
  // ... and the threads share two arenas (set before they start), so freed space is reused.
  LimitArenas();

  server::SupervisorOptions so;
  so.db_path = o.db;
  so.workers = o.workers;
  so.shared_store = shared;
  so.cancel_grace_seconds = o.cancel_grace;
  so.shutdown_grace_seconds = o.shutdown_grace;
  so.worker_memory_mb = o.worker_memory_mb;
  so.max_job_seconds = o.max_job_seconds;
  auto sup = server::Supervisor::Create(so);
  if (!sup.ok()) {
    std::fprintf(stderr, "jointlab serve: cannot open the database %s: %s\n", o.db.c_str(),
                 sup.status().ToString().c_str());
    return kExitUsage;
  }
  server::Supervisor* supervisor = sup->get();

  // Studies run in this process: the conductor queues their children for the workers, and
  // draws its plots on the API's plot thread (one OpenGL context in the process).
  Api* the_api = nullptr;
  server::StudyConductorOptions co;
  co.draw = [&the_api](const render::PlotSpec& spec) -> Result<std::vector<uint8_t>> {
    if (!the_api) return Status(StatusCode::kUnavailable, "no plot service yet");
    return the_api->DrawPlot(spec);
  };
  co.db_path = o.db;
  co.child_max_attempts = o.max_attempts;
  co.wake_workers = [supervisor] { supervisor->WakeWorkers(); };
  co.on_queued = [&the_api](const std::vector<storage::JobRecord>& jobs, storage::Store& store) {
    if (the_api) the_api->AnnounceQueued(jobs, store);  // set before the conductor starts
  };
  co.cancel_running = [supervisor](const storage::JobRecord& j) {
    supervisor->CancelRunning(j.id, j.lease_owner, j.attempt);
  };
  auto conductor = server::StudyConductor::Create(co);
  if (!conductor.ok()) {
    std::fprintf(stderr, "jointlab serve: %s\n", conductor.status().ToString().c_str());
    return kExitUsage;
  }
  server::StudyConductor* studies = conductor->get();

  ApiOptions ao = ApiOptionsFor(o, token, supervisor, studies);
  auto api = Api::Create(ao);
  if (!api.ok()) {
    std::fprintf(stderr, "jointlab serve: %s\n", api.status().ToString().c_str());
    return kExitUsage;
  }

  HttpLimits limits;
  limits.threads = o.http_threads;
  limits.stream_threads = ao.max_event_streams;
  GuardedServer http(limits);
  http.SetLaneClassifier(&Api::LaneOf);
  (*api)->Install(http);
  auto port = http.Bind(o.host, o.port);
  if (!port.ok()) {
    std::fprintf(stderr, "jointlab serve: %s\n", port.status().ToString().c_str());
    return kExitUsage;
  }
  const Status started = supervisor->Start();
  if (!started.ok()) {
    std::fprintf(stderr, "jointlab serve: cannot start the workers: %s\n",
                 started.ToString().c_str());
    supervisor->Shutdown();
    return kExitJobFailed;
  }
  the_api = api->get();
  studies->Start();
  std::thread http_thread([&http] { http.Serve(); });
  // Freed heap back to the system every half minute (see ReturnFreedMemory).
  std::mutex trim_mu;
  std::condition_variable trim_cv;
  bool trim_stop = false;
  std::thread trim_thread([&] {
    std::unique_lock<std::mutex> lock(trim_mu);
    while (!trim_cv.wait_for(lock, std::chrono::seconds(30), [&] { return trim_stop; }))
      ReturnFreedMemory();
  });
  const std::string shown_host =
      o.host.find(':') != std::string::npos ? "[" + o.host + "]" : o.host;
  std::fprintf(stderr, "jointlab serve: listening on http://%s:%d (database %s, %d worker%s%s)\n",
               shown_host.c_str(), *port, o.db.c_str(), o.workers, o.workers == 1 ? "" : "s",
               token.empty() ? "" : ", bearer token required for writes");
  WritePortFile(o, *port);

  const int stop_sig = supervisor->Run(*sig);
  std::fprintf(stderr,
               "jointlab serve: %s: stopping (no new requests; jobs stop at a safe point)\n",
               stop_sig == SIGINT ? "SIGINT" : "SIGTERM");
  studies->Stop();     // its studies stay running in the store: the next server resumes them
  (*api)->Shutdown();  // event streams end, so that Serve() does not wait for them
  http.Stop();
  http_thread.join();
  {
    std::lock_guard<std::mutex> lock(trim_mu);
    trim_stop = true;
  }
  trim_cv.notify_all();
  trim_thread.join();
  supervisor->Shutdown();
  std::fprintf(stderr, "jointlab serve: stopped\n");
  if (lock_fd >= 0) ::close(lock_fd);
  return kExitOk;
}

}  // namespace jointlab::cli
