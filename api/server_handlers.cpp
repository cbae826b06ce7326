// Handlers of the server itself: health, the OpenAPI document, the web UI and its files, the
// event stream and the Prometheus metrics.
#include <filesystem>
#include <fstream>
#include <sstream>

#include "ci_reports.h"
#include "codecs.h"

// Last: it includes httplib.h, whose <resolv.h> `_res` macro breaks Eigen headers after it.
#include "api_impl.h"

namespace jointlab::api {

namespace {

constexpr const char* kPlaceholderPage =
    "<!doctype html><html><head><meta charset=\"utf-8\"><title>jointlab</title></head><body>"
    "<h1>jointlab</h1><p>The web UI is not installed. The REST API is under "
    "<a href=\"/api/v1/jobs\">/api/v1/jobs</a>; its description is "
    "<a href=\"/api/v1/openapi.json\">/api/v1/openapi.json</a>.</p></body></html>\n";

}  // namespace

// The web UI's own headers: scripts, styles, images and API calls from this server only, no
// framing by other pages, no MIME sniffing, no referrer sent elsewhere.
void Api::Impl::SecurityHeaders(Response& res) {
  res.set_header("Content-Security-Policy",
                 "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
                 "img-src 'self' data: blob:; connect-src 'self'; object-src 'none'; "
                 "base-uri 'none'; form-action 'self'; frame-ancestors 'none'");
  res.set_header("X-Frame-Options", "DENY");
  res.set_header("X-Content-Type-Options", "nosniff");
  res.set_header("Referrer-Policy", "no-referrer");
}

void Api::Impl::Health(const Call&, Response& res) {
  SendJson(res, 200, DumpJson({{"status", "ok"}, {"version", version}}));
}

void Api::Impl::OpenApi(const Call&, Response& res) {
  SendJson(res, 200, openapi_text);
}

void Api::Impl::SpecDefaults(const Call&, Response& res) {
  SendJson(res, 200, spec_defaults_text);
}

// A file of the web directory, or nothing: a path that resolves (through symbolic links)
// outside the directory is not served.
bool Api::Impl::ReadWebFile(const std::string& rel, std::string& out) const {
  std::error_code ec;
  const std::filesystem::path root = std::filesystem::canonical(opts.web_dir, ec);
  if (ec) return false;
  const std::filesystem::path file = std::filesystem::canonical(root.string() + rel, ec);
  if (ec || !std::filesystem::is_regular_file(file, ec)) return false;
  const std::string r = root.string() + "/", f = file.string();
  if (f.compare(0, r.size(), r) != 0) return false;
  std::ifstream in(file, std::ios::binary);
  if (!in) return false;
  std::ostringstream ss;
  ss << in.rdbuf();
  out = ss.str();
  return true;
}

void Api::Impl::WebUi(const Call&, Response& res) {
  SecurityHeaders(res);
  std::string page;
  if (!opts.web_dir.empty() && ReadWebFile("/index.html", page)) {
    res.status = 200;
    res.set_content(page, "text/html; charset=utf-8");
    return;
  }
  res.status = 200;
  res.set_content(kPlaceholderPage, "text/html; charset=utf-8");
}

void Api::Impl::ServeStatic(const std::string& rel, Response& res) {
  std::string body;
  if (!ReadWebFile(rel, body)) {
    SendError(res, Err(404, codes::kNotFound, "no file " + rel));
    return;
  }
  res.status = 200;
  SecurityHeaders(res);
  res.set_content(body, ContentTypeOf(rel));
}

void Api::Impl::StreamEvents(const Call& c, Response& res) {
  std::string job;
  if (const auto it = c.query.find("job"); it != c.query.end()) {
    if (!IsIdParam(it->second)) {
      SendError(res, Err(400, codes::kInvalidQuery,
                         "is not a job id (1..64 lowercase letters and digits)", "job"));
      return;
    }
    job = it->second;
  }
  std::unique_ptr<EventStream> opened = hub ? hub->Open(job) : nullptr;
  if (!opened) {
    SendError(res, Err(503, codes::kUnavailable,
                       "at most " + std::to_string(opts.max_event_streams) +
                           " event streams are served at once; poll GET /api/v1/jobs instead, "
                           "or retry"));
    return;
  }
  const int now_open = hub->OpenStreams();
  int prev = streams_max.load();
  while (now_open > prev && !streams_max.compare_exchange_weak(prev, now_open)) {
  }
  std::shared_ptr<EventStream> stream(std::move(opened));
  auto first = std::make_shared<bool>(true);
  res.status = 200;
  res.set_header("Cache-Control", "no-store");
  res.set_header("X-Accel-Buffering", "no");
  res.set_chunked_content_provider(
      "text/event-stream",
      [stream, first](size_t, httplib::DataSink& sink) {
        std::string out;
        if (*first) {
          *first = false;
          out = "retry: 2000\n: jointlab job events\n\n";
          return sink.write(out.data(), out.size());
        }
        bool ended = false;
        // Short waits: a client that went away is noticed at the next write.
        for (const JobEvent& e : stream->Next(1.0, ended)) {
          out +=
              "id: " + std::to_string(e.seq) + "\nevent: " + e.name + "\ndata: " + e.data + "\n\n";
        }
        if (out.empty() && !ended) out = ": keep-alive\n\n";
        if (!out.empty() && !sink.write(out.data(), out.size())) return false;
        if (ended) sink.done();
        return true;
      },
      [stream](bool) {});
}

void Api::Impl::Metrics(const Call&, Response& res) {
  auto store = Store(res);
  if (!store) return;
  ServerMetrics m;
  m.duration_bounds = JobDurationBounds();
  m.version = version;
  auto stats = (*store)->JobStats(m.duration_bounds);
  auto depth = (*store)->QueueDepth();
  if (!stats.ok() || !depth.ok()) {
    SendError(res, FromStatus(stats.ok() ? depth.status() : stats.status()));
    return;
  }
  m.jobs = std::move(*stats);
  m.queue_depth = *depth;
  if (opts.worker_ids) {
    const std::vector<std::string> ids = opts.worker_ids();
    storage::JobFilter f;
    f.status = storage::kStatusRunning;
    f.limit = 1000;
    f.documents = false;
    int busy = 0;
    auto running = (*store)->ListJobs(f);
    if (running.ok())
      for (const std::string& w : ids)
        for (const storage::JobRecord& j : running->jobs)
          if (j.lease_owner == w) {
            ++busy;
            break;
          }
    m.workers_busy = busy;
    m.workers_idle = static_cast<int>(ids.size()) - busy;
  }
  if (hub) m.event_streams = hub->OpenStreams();
  m.event_streams_max = streams_max.load();
  {
    std::lock_guard<std::mutex> lock(requests_mu);
    m.requests = requests;
  }
  m.memory = ReadProcessMemory();
  res.status = 200;
  res.set_header("Cache-Control", "no-store");
  res.set_content(PrometheusText(m), "text/plain; version=0.0.4; charset=utf-8");
}

}  // namespace jointlab::api
