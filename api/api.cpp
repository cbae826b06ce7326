#include "api.h"

#include <algorithm>
#include <atomic>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>
#include <tuple>

#include "ci_reports.h"
#include "codecs.h"
#include "events.h"
#include "job_runner.h"
#include "jointlab/storage/sqlite_store.h"
#include "jointlab/storage/store.h"
#include "plot_service.h"
#include "runner.h"
#include "spec.h"

// Last: httplib.h pulls in <resolv.h>, whose `_res` macro breaks Eigen headers included after it.
#include <httplib.h>

namespace jointlab::api {

using httplib::Request;
using httplib::Response;
using HandlerResponse = httplib::Server::HandlerResponse;
using nlohmann::json;

Status ApiOptions::Validate() const {
  if (db_path.empty()) return Status::Invalid("db_path", "is empty");
  if (max_body_bytes < 1024 || max_body_bytes > (size_t{1} << 34))
    return Status::Invalid("max_body_bytes", "must be within 1 KiB..16 GiB");
  if (max_spec_bytes < 1024) return Status::Invalid("max_spec_bytes", "must be at least 1 KiB");
  if (max_attempts < 1 || max_attempts > 100)
    return Status::Invalid("max_attempts", "must be within 1..100");
  if (token.size() > 4096) return Status::Invalid("token", "is longer than 4096 bytes");
  if (max_event_streams < 1 || max_event_streams > 1024)
    return Status::Invalid("max_event_streams", "must be within 1..1024");
  if (!std::isfinite(event_poll_seconds) || event_poll_seconds < 0.01 || event_poll_seconds > 60)
    return Status::Invalid("event_poll_seconds", "must be within 0.01..60");
  for (char c : token)
    if (static_cast<unsigned char>(c) <= 0x20 || static_cast<unsigned char>(c) >= 0x7f)
      return Status::Invalid("token", "must be printable ASCII without spaces");
  return Status::Ok();
}

bool IsLoopbackHost(const std::string& host) {
  if (host == "localhost" || host == "::1" || host == "[::1]") return true;
  unsigned a = 0, b = 0, c = 0, d = 0;
  char tail = 0;
  if (std::sscanf(host.c_str(), "%u.%u.%u.%u%c", &a, &b, &c, &d, &tail) == 4)
    return a == 127 && b < 256 && c < 256 && d < 256;
  return false;
}

bool SameToken(const std::string& presented, const std::string& expected) {
  // Time depends on the expected token's length only, never on where the two differ.
  unsigned char diff = presented.size() == expected.size() ? 0 : 1;
  const size_t n = expected.size();
  for (size_t i = 0; i < n; ++i) {
    const unsigned char p =
        presented.empty() ? 0 : static_cast<unsigned char>(presented[i % presented.size()]);
    diff = static_cast<unsigned char>(diff | (p ^ static_cast<unsigned char>(expected[i])));
  }
  return diff == 0 && !expected.empty();
}

namespace {

// --- Stores: one connection per request thread, pooled ------------------------------------

class StorePool {
 public:
  explicit StorePool(std::string path) : path_(std::move(path)) {}

  class Lease {
   public:
    Lease(StorePool* pool, std::unique_ptr<storage::Store> s) : pool_(pool), s_(std::move(s)) {}
    Lease(Lease&&) = default;
    ~Lease() {
      if (s_) pool_->Release(std::move(s_));
    }
    storage::Store* operator->() { return s_.get(); }
    storage::Store& operator*() { return *s_; }

   private:
    StorePool* pool_;
    std::unique_ptr<storage::Store> s_;
  };

  Result<Lease> Acquire() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!free_.empty()) {
        std::unique_ptr<storage::Store> s = std::move(free_.back());
        free_.pop_back();
        return Lease(this, std::move(s));
      }
    }
    auto s = storage::OpenSqliteStore(path_);
    if (!s.ok()) return s.status();
    return Lease(this, std::move(*s));
  }

 private:
  void Release(std::unique_ptr<storage::Store> s) {
    std::lock_guard<std::mutex> lock(mu_);
    if (free_.size() < 64) free_.push_back(std::move(s));
  }

  std::string path_;
  std::mutex mu_;
  std::vector<std::unique_ptr<storage::Store>> free_;
};

// --- Small helpers -------------------------------------------------------------------------

bool IsIdParam(const std::string& s) {
  return !s.empty() && s.size() <= 64 && std::all_of(s.begin(), s.end(), [](char c) {
    return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z');
  });
}

bool IsNameParam(const std::string& s) {
  return !s.empty() && s.size() <= 100 && s[0] != '.' && s.find("..") == std::string::npos &&
         std::all_of(s.begin(), s.end(), [](char c) {
           return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') ||
                  c == '_' || c == '-' || c == '.';
         });
}

int HexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

// Percent-decodes one path segment or query part; false on a malformed escape.
bool PercentDecode(const std::string& in, bool plus_is_space, std::string& out) {
  out.clear();
  out.reserve(in.size());
  for (size_t i = 0; i < in.size(); ++i) {
    const char c = in[i];
    if (c == '%') {
      if (i + 2 >= in.size()) return false;
      const int h = HexValue(in[i + 1]), l = HexValue(in[i + 2]);
      if (h < 0 || l < 0) return false;
      out += static_cast<char>(h * 16 + l);
      i += 2;
    } else if (c == '+' && plus_is_space) {
      out += ' ';
    } else {
      out += c;
    }
  }
  return true;
}

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

// The name of a Host header value without its port, lowercase ("[::1]:8080" -> "[::1]").
std::string HostName(const std::string& host) {
  std::string h = Lower(host);
  if (!h.empty() && h.front() == '[') {
    const size_t close = h.find(']');
    return close == std::string::npos ? h : h.substr(0, close + 1);
  }
  const size_t colon = h.find(':');
  if (colon != std::string::npos && h.find(':', colon + 1) == std::string::npos) h.resize(colon);
  return h;
}

std::string MediaType(const Request& req) {
  std::string ct = Lower(req.get_header_value("Content-Type"));
  const auto semi = ct.find(';');
  if (semi != std::string::npos) ct.resize(semi);
  while (!ct.empty() && ct.back() == ' ') ct.pop_back();
  return ct;
}

ApiError Err(int status, const char* code, std::string message, std::string field = {}) {
  ApiError e;
  e.status = status;
  e.code = code;
  e.message = std::move(message);
  e.field = std::move(field);
  return e;
}

void SendJson(Response& res, int status, std::string body) {
  res.status = status;
  res.set_header("Cache-Control", "no-store");
  res.set_content(std::move(body), "application/json");
}

void SendError(Response& res, const ApiError& e) {
  res.status = e.status;
  res.headers.erase("Location");
  if (e.close) res.set_header("Connection", "close");
  if (e.status == 401) res.set_header("WWW-Authenticate", "Bearer realm=\"jointlab\"");
  if (e.status == 503) res.set_header("Retry-After", "1");
  res.set_header("Cache-Control", "no-store");
  res.set_content(e.Body(), "application/json");
}

const char* ContentTypeOf(const std::string& file) {
  const auto dot = file.rfind('.');
  const std::string ext = dot == std::string::npos ? "" : Lower(file.substr(dot + 1));
  if (ext == "html") return "text/html; charset=utf-8";
  if (ext == "js" || ext == "mjs") return "text/javascript; charset=utf-8";
  if (ext == "css") return "text/css; charset=utf-8";
  if (ext == "svg") return "image/svg+xml";
  if (ext == "png") return "image/png";
  if (ext == "ico") return "image/x-icon";
  if (ext == "json" || ext == "map") return "application/json";
  if (ext == "txt") return "text/plain; charset=utf-8";
  return nullptr;
}

constexpr const char* kPlaceholderPage =
    "<!doctype html><html><head><meta charset=\"utf-8\"><title>jointlab</title></head><body>"
    "<h1>jointlab</h1><p>The web UI is not installed. The REST API is under "
    "<a href=\"/api/v1/jobs\">/api/v1/jobs</a>; its description is "
    "<a href=\"/api/v1/openapi.json\">/api/v1/openapi.json</a>.</p></body></html>\n";

// --- Routes --------------------------------------------------------------------------------

struct Seg {
  std::string literal;  // or, for a parameter:
  std::string param;
  std::string suffix;  // "{name}.png": ".png"
};

std::vector<Seg> ParsePattern(const std::string& pattern) {
  std::vector<Seg> segs;
  size_t p = 1;
  while (p <= pattern.size()) {
    size_t e = pattern.find('/', p);
    if (e == std::string::npos) e = pattern.size();
    const std::string s = pattern.substr(p, e - p);
    Seg seg;
    if (!s.empty() && s[0] == '{') {
      const auto close = s.find('}');
      seg.param = s.substr(1, close - 1);
      seg.suffix = s.substr(close + 1);
    } else {
      seg.literal = s;
    }
    segs.push_back(seg);
    p = e + 1;
  }
  return segs;
}

}  // namespace

const std::vector<RouteInfo>& Api::Routes() {
  static const std::vector<RouteInfo> kRoutes = {
      {"GET", "/healthz", "health", "Liveness: the server answers", {}, false, false},
      {"GET", "/api/v1/openapi.json", "openapi", "This OpenAPI document", {}, false, false},
      {"POST",
       "/api/v1/jobs",
       "submitJob",
       "Submit a job spec; it is validated and queued",
       {},
       true,
       true},
      {"GET",
       "/api/v1/jobs",
       "listJobs",
       "List jobs, newest first, with an opaque cursor",
       {"status", "type", "name", "limit", "cursor"},
       false,
       false},
      {"GET",
       "/api/v1/jobs/{id}",
       "getJob",
       "A job document: status, progress and, once done, its result",
       {},
       false,
       false},
      {"POST",
       "/api/v1/jobs/{id}/cancel",
       "cancelJob",
       "Cancel a queued or running job",
       {},
       false,
       true},
      {"GET",
       "/api/v1/jobs/{id}/trajectories",
       "listTrajectories",
       "A job's trajectories (without data)",
       {},
       false,
       false},
      {"GET",
       "/api/v1/jobs/{id}/trajectories/{name}",
       "getTrajectory",
       "A trajectory as JSON or CSV",
       {"format"},
       false,
       false},
      {"GET",
       "/api/v1/jobs/{id}/models",
       "listJobModels",
       "The models a job trained",
       {},
       false,
       false},
      {"GET",
       "/api/v1/jobs/{id}/plots/{name}.png",
       "getPlot",
       "A standard plot of a succeeded job as PNG; ?width=&height= draws it at another size",
       {"width", "height"},
       false,
       false},
      {"GET",
       "/api/v1/jobs/{id}/junit.xml",
       "getJunit",
       "The job's thresholds as a JUnit XML report (one test case per threshold)",
       {},
       false,
       false},
      {"GET",
       "/api/v1/jobs/{id}/badge.svg",
       "getBadge",
       "A status badge of the job, or of one of its metrics (?metric=)",
       {"metric"},
       false,
       false},
      {"GET",
       "/api/v1/events",
       "streamEvents",
       "Server-sent events: jobs created, progressing, changing status and finishing",
       {"job"},
       false,
       false},
      {"GET", "/metrics", "metrics", "Prometheus metrics of the server", {}, false, false},
      {"GET",
       "/api/v1/models/{id}",
       "getModel",
       "A model: kind, structure, scaling, weights",
       {},
       false,
       false},
      {"POST",
       "/api/v1/datasets",
       "createDataset",
       "Upload a measured trajectory (CSV or JSON)",
       {"name", "dt", "unit"},
       true,
       true},
      {"GET",
       "/api/v1/datasets",
       "listDatasets",
       "Uploaded datasets, newest first (without data)",
       {},
       false,
       false},
      {"GET",
       "/api/v1/datasets/{id}",
       "getDataset",
       "A dataset's metadata, or its data as CSV or JSON",
       {"format"},
       false,
       false},
      {"GET", "/", "webUi", "The web UI", {}, false, false},
  };
  return kRoutes;
}

struct Api::Impl {
  struct Call {
    const Request& req;
    std::vector<std::string> params;
    std::map<std::string, std::string> query;
  };
  using Handler = void (Impl::*)(const Call&, Response&);
  struct Route {
    const RouteInfo* info;
    std::vector<Seg> segs;
    Handler handler;
  };
  struct Match {
    const Route* route = nullptr;
    Call call;
    bool is_static = false;
    std::string static_file;
  };

  explicit Impl(const ApiOptions& o) : opts(o), pool(o.db_path) {
    const std::map<std::string, Handler> handlers = {
        {"health", &Impl::Health},
        {"openapi", &Impl::OpenApi},
        {"submitJob", &Impl::SubmitJob},
        {"listJobs", &Impl::ListJobs},
        {"getJob", &Impl::GetJob},
        {"cancelJob", &Impl::CancelJob},
        {"listTrajectories", &Impl::ListTrajectories},
        {"getTrajectory", &Impl::GetTrajectory},
        {"listJobModels", &Impl::ListJobModels},
        {"getPlot", &Impl::GetPlot},
        {"getJunit", &Impl::GetJunit},
        {"getBadge", &Impl::GetBadge},
        {"streamEvents", &Impl::StreamEvents},
        {"metrics", &Impl::Metrics},
        {"getModel", &Impl::GetModel},
        {"createDataset", &Impl::CreateDataset},
        {"listDatasets", &Impl::ListDatasets},
        {"getDataset", &Impl::GetDataset},
        {"webUi", &Impl::WebUi},
    };
    for (const RouteInfo& r : Api::Routes())
      routes.push_back(Route{&r, ParsePattern(r.pattern), handlers.at(r.operation_id)});
    openapi_text = DumpJson(OpenApiDocument());
    version = server::Versions().value("jointlab", "");
  }

  ApiOptions opts;
  StorePool pool;
  std::vector<Route> routes;
  std::string openapi_text;
  std::string version;
  std::unique_ptr<EventHub> hub;
  std::unique_ptr<PlotService> plots;
  std::mutex requests_mu;
  std::map<std::tuple<std::string, std::string, int>, uint64_t> requests;
  std::atomic<int> streams_max{0};

  // The summary of a job for lists and events: with its key figures once it succeeded.
  static json Summary(const storage::JobRecord& j, storage::Store& store) {
    if (j.status != storage::kStatusSucceeded) return JobSummary(j);
    auto m = store.GetMetrics(j.id);
    return m.ok() ? JobSummary(j, &*m) : JobSummary(j);
  }

  void Publish(const char* name, const storage::JobRecord& j, storage::Store& store) {
    if (hub) hub->Publish(name, j, store);
  }

  // The route pattern of a request, for the request counters ("static" for web UI files).
  std::string RouteLabel(const Request& req) const {
    const std::string& target = req.target.empty() ? req.path : req.target;
    const std::string path = target.substr(0, target.find('?'));
    std::vector<std::string> segs;
    size_t p = 1;
    while (p <= path.size()) {
      size_t e = path.find('/', p);
      if (e == std::string::npos) e = path.size();
      segs.push_back(path.substr(p, e - p));
      p = e + 1;
    }
    for (const auto& r : routes) {
      if (r.segs.size() != segs.size()) continue;
      bool ok = true;
      for (size_t i = 0; i < segs.size() && ok; ++i) {
        const Seg& sg = r.segs[i];
        if (sg.param.empty())
          ok = sg.literal == segs[i];
        else if (!sg.suffix.empty())
          ok = segs[i].size() > sg.suffix.size() &&
               segs[i].compare(segs[i].size() - sg.suffix.size(), sg.suffix.size(), sg.suffix) == 0;
      }
      if (ok) return r.info->pattern;
    }
    return !segs.empty() && segs[0] != "api" && ContentTypeOf(path) ? "static" : "unmatched";
  }

  void CountRequest(const Request& req, const Response& res) {
    std::string method = req.method;
    if (method != "GET" && method != "HEAD" && method != "POST" && method != "OPTIONS")
      method = "other";
    const auto key = std::make_tuple(RouteLabel(req), method, res.status);
    std::lock_guard<std::mutex> lock(requests_mu);
    if (requests.size() < 4096 || requests.count(key)) ++requests[key];
  }

  // --- The guard ---------------------------------------------------------------------------

  // Content-Length of the request: 0 when absent, -1 when malformed or given twice differently.
  static long long ContentLength(const Request& req) {
    const size_t n = req.get_header_value_count("Content-Length");
    if (n == 0) return 0;
    long long v = -1;
    for (size_t i = 0; i < n; ++i) {
      const std::string s = req.get_header_value("Content-Length", i);
      if (s.empty() || s.size() > 15 ||
          !std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; }))
        return -1;
      const long long x = std::stoll(s);
      if (v >= 0 && x != v) return -1;
      v = x;
    }
    return v;
  }

  // Checks what can be checked from the head alone; false with the error filled in.
  bool GuardHead(const Request& req, ApiError& e) const {
    const long long len = ContentLength(req);
    // Several byte ranges are refused (one is ignored, see PreRoute): a client that asks for
    // several parts should not take a whole body for them.
    if (req.get_header_value_count("Range") > 1 ||
        req.get_header_value("Range").find(',') != std::string::npos) {
      e = Err(416, codes::kRangeNotSatisfiable,
              "multiple byte ranges are not served: ask for one range (Range: bytes=FIRST-LAST) "
              "or for the whole resource");
      e.close = len > 0;
      return false;
    }
    if (req.has_header("Transfer-Encoding")) {
      e = Err(
          411, codes::kUnsupportedTransferEncoding,
          "chunked or otherwise transfer-encoded request bodies are not accepted; send the body "
          "with a Content-Length");
      e.close = true;
      return false;
    }
    if (req.has_header("Content-Encoding") &&
        Lower(req.get_header_value("Content-Encoding")) != "identity") {
      e = Err(415, codes::kUnsupportedContentEncoding,
              "compressed request bodies (Content-Encoding: " +
                  req.get_header_value("Content-Encoding") +
                  ") are not accepted; send it uncompressed");
      e.close = true;
      return false;
    }
    if (len < 0) {
      e = Err(400, codes::kBadRequest,
              "Content-Length is not a number, or given twice with different values");
      e.close = true;
      return false;
    }
    if (static_cast<unsigned long long>(len) > opts.max_body_bytes) {
      e = Err(413, codes::kPayloadTooLarge,
              "the body has " + std::to_string(len) + " bytes; this server takes at most " +
                  std::to_string(opts.max_body_bytes) + " (serve --max-body-mb)");
      e.close = true;
      return false;
    }
    const bool write = req.method == "POST" || req.method == "PUT" || req.method == "PATCH" ||
                       req.method == "DELETE";
    const std::string host = req.get_header_value("Host");
    if (!opts.allowed_hosts.empty()) {
      const std::string name = HostName(host);
      if (req.get_header_value_count("Host") != 1 ||
          std::find(opts.allowed_hosts.begin(), opts.allowed_hosts.end(), name) ==
              opts.allowed_hosts.end()) {
        e = Err(403, codes::kForbiddenHost,
                "this server does not answer to the host '" + host.substr(0, 200) +
                    "' (it answers its listen address and loopback names; add a name with "
                    "serve --allow-host, or use a token)");
        e.close = len > 0;
        return false;
      }
    }
    // A browser sends Origin with every cross-site POST (a form or a script on another page):
    // such a write is refused, whoever the page is. Same-origin pages and non-browser clients
    // (no Origin) are not affected.
    if (write && req.has_header("Origin")) {
      const std::string origin = Lower(req.get_header_value("Origin"));
      const size_t scheme = origin.find("://");
      const std::string authority = scheme == std::string::npos ? "" : origin.substr(scheme + 3);
      if (req.get_header_value_count("Origin") != 1 || authority.empty() ||
          authority != Lower(host)) {
        e = Err(403, codes::kForbiddenOrigin,
                "a write from the web page origin '" + origin.substr(0, 200) +
                    "' is refused: only pages this server serves may write to it");
        e.close = len > 0;
        return false;
      }
    }
    if (write && !opts.token.empty()) {
      const size_t n = req.get_header_value_count("Authorization");
      const std::string h = n == 1 ? req.get_header_value("Authorization") : std::string();
      const bool bearer = h.size() > 7 && Lower(h.substr(0, 7)) == "bearer ";
      if (!bearer || !SameToken(h.substr(7), opts.token)) {
        e = Err(401, codes::kUnauthorized,
                n == 0 ? "this server needs `Authorization: Bearer <token>` for every write request"
                       : "the bearer token is not this server's");
        e.close = len > 0;
        return false;
      }
    }
    return true;
  }

  // Finds the route of a request; false with the error filled in (404, 405, 400...).
  bool FindRoute(const Request& req, Match& m, ApiError& e, Response* res) const {
    const std::string& target = req.target.empty() ? req.path : req.target;
    const auto q = target.find('?');
    const std::string raw_path = target.substr(0, q);
    const std::string raw_query = q == std::string::npos ? "" : target.substr(q + 1);
    if (raw_path.empty() || raw_path[0] != '/') {
      e = Err(400, codes::kBadRequest, "the request target must be a path starting with /");
      return false;
    }
    std::vector<std::string> segs;
    size_t p = 1;
    while (p <= raw_path.size()) {
      size_t end = raw_path.find('/', p);
      if (end == std::string::npos) end = raw_path.size();
      std::string dec;
      if (!PercentDecode(raw_path.substr(p, end - p), false, dec)) {
        e = Err(400, codes::kBadRequest, "the path has a malformed %-escape");
        return false;
      }
      segs.push_back(std::move(dec));
      p = end + 1;
    }
    const std::string method = req.method == "HEAD" ? "GET" : req.method;
    std::vector<std::string> allowed;
    for (const auto& r : routes) {
      if (r.segs.size() != segs.size()) continue;
      std::vector<std::string> params;
      bool ok = true;
      for (size_t i = 0; i < segs.size() && ok; ++i) {
        const Seg& s = r.segs[i];
        if (s.param.empty()) {
          ok = s.literal == segs[i];
        } else if (!s.suffix.empty()) {
          ok = segs[i].size() > s.suffix.size() &&
               segs[i].compare(segs[i].size() - s.suffix.size(), s.suffix.size(), s.suffix) == 0;
          if (ok) params.push_back(segs[i].substr(0, segs[i].size() - s.suffix.size()));
        } else {
          params.push_back(segs[i]);
        }
      }
      if (!ok) continue;
      allowed.push_back(r.info->method);
      if (r.info->method != method) continue;
      // Path parameters: checked before anything touches the store.
      size_t pi = 0;
      for (const Seg& s : r.segs) {
        if (s.param.empty()) continue;
        const std::string& v = params[pi++];
        const bool valid = s.param == "id" ? IsIdParam(v) : IsNameParam(v);
        if (!valid) {
          e = Err(
              400, codes::kInvalidId,
              s.param == "id"
                  ? "'" + v.substr(0, 80) + "' is not an id (1..64 lowercase letters and digits)"
                  : "'" + v.substr(0, 80) + "' is not a name (letters, digits, _ - .)",
              s.param);
          return false;
        }
      }
      m.route = &r;
      m.call.params = std::move(params);
      return ParseQuery(raw_query, *r.info, m.call.query, e);
    }
    if (!allowed.empty()) {
      std::string allow;
      for (const std::string& a : allowed)
        allow += (allow.empty() ? "" : ", ") + a + (a == "GET" ? ", HEAD" : "");
      if (res) res->set_header("Allow", allow);
      if (req.method == "OPTIONS") {
        e = Err(204, "", "");
        return false;
      }
      e = Err(405, codes::kMethodNotAllowed,
              req.method + " is not allowed here; allowed: " + allow);
      return false;
    }
    // Not an API route: a static file of the web UI for GET, else 404.
    if (method == "GET" && !segs.empty() && segs[0] != "api" && !opts.web_dir.empty()) {
      std::string rel;
      bool ok = segs.size() <= 4;
      for (const std::string& s : segs) {
        ok = ok && IsNameParam(s);
        rel += "/" + s;
      }
      if (ok && ContentTypeOf(rel)) {
        m.is_static = true;
        m.static_file = rel;
        return true;  // a query on a static file (a cache buster) is ignored
      }
    }
    e = Err(404, codes::kNotFound,
            "no route " + req.method + " " + raw_path.substr(0, 200) +
                " (see GET /api/v1/openapi.json)");
    return false;
  }

  static bool ParseQuery(const std::string& raw, const RouteInfo& r,
                         std::map<std::string, std::string>& out, ApiError& e) {
    if (raw.empty()) return true;
    size_t p = 0;
    while (p <= raw.size()) {
      size_t end = raw.find('&', p);
      if (end == std::string::npos) end = raw.size();
      const std::string part = raw.substr(p, end - p);
      p = end + 1;
      if (part.empty()) continue;
      const auto eq = part.find('=');
      std::string k, v;
      if (!PercentDecode(part.substr(0, eq), true, k) ||
          !PercentDecode(eq == std::string::npos ? "" : part.substr(eq + 1), true, v)) {
        e = Err(400, codes::kInvalidQuery, "the query string has a malformed %-escape");
        return false;
      }
      if (std::find(r.query.begin(), r.query.end(), k) == r.query.end()) {
        std::string known;
        for (const std::string& q : r.query) known += (known.empty() ? "" : ", ") + q;
        e = Err(
            400, codes::kInvalidQuery,
            "unknown query parameter '" + k.substr(0, 60) + "'" +
                (known.empty() ? " (this route takes none)" : " (this route takes: " + known + ")"),
            k.substr(0, 60));
        return false;
      }
      if (v.size() > 1000) {
        e = Err(400, codes::kInvalidQuery, "is longer than 1000 characters", k);
        return false;
      }
      if (!out.emplace(k, v).second) {
        e = Err(400, codes::kInvalidQuery, "is given twice", k);
        return false;
      }
    }
    return true;
  }

  void Run(const Match& m, const Request& req, Response& res) {
    Call call{req, m.call.params, m.call.query};
    if (m.is_static) {
      ServeStatic(m.static_file, res);
      return;
    }
    (this->*(m.route->handler))(call, res);
  }

  HandlerResponse PreRoute(const Request& req, Response& res) {
    try {
      // Byte ranges are ignored (RFC 9110 allows it): httplib would cut every answer to them,
      // errors included, keep the status 200 for a part, and build a multi-range answer in
      // memory, one copy of the body per range. The request is httplib's own non-const object,
      // handed to this hook as const.
      const_cast<Request&>(req).ranges.clear();
      ApiError e;
      if (!GuardHead(req, e)) {
        SendError(res, e);
        return HandlerResponse::Handled;
      }
      Match m{nullptr, Call{req, {}, {}}, false, {}};
      if (!FindRoute(req, m, e, &res)) {
        if (e.status == 204) {
          res.status = 204;
          // An OPTIONS body is never read: the connection closes so it is not read as the next
          // request either.
          if (ContentLength(req) > 0) res.set_header("Connection", "close");
          return HandlerResponse::Handled;
        }
        e.close = ContentLength(req) > 0;
        SendError(res, e);
        return HandlerResponse::Handled;
      }
      if (!m.is_static && m.route->info->body) {
        if (!req.has_header("Content-Length")) {
          e = Err(411, codes::kLengthRequired, "this request needs a body with a Content-Length");
          e.close = true;
          SendError(res, e);
          return HandlerResponse::Handled;
        }
        if (m.route->info->operation_id == "submitJob" &&
            static_cast<unsigned long long>(ContentLength(req)) > opts.max_spec_bytes) {
          e = Err(413, codes::kPayloadTooLarge,
                  "the spec has " + std::to_string(ContentLength(req)) +
                      " bytes; a spec may have at most " + std::to_string(opts.max_spec_bytes) +
                      ": upload long signals as a dataset (POST /api/v1/datasets) and refer to "
                      "it by id ({\"kind\": \"dataset\", \"id\": ...})");
          e.close = true;
          SendError(res, e);
          return HandlerResponse::Handled;
        }
        // Only the media types the route reads: a body sent as text/plain or with no type at
        // all is what an HTML form on another site can send without asking.
        const std::string mt = MediaType(req);
        const bool dataset = m.route->info->operation_id == "createDataset";
        if (mt != "application/json" && !(dataset && mt == "text/csv")) {
          e = Err(415, codes::kUnsupportedMediaType,
                  "the body is sent as " + (mt.empty() ? std::string("(no Content-Type)") : mt) +
                      (dataset ? "; send CSV (Content-Type: text/csv) or JSON (application/json)"
                               : "; send JSON, e.g. curl -H 'Content-Type: application/json' "
                                 "--data-binary @spec.json"));
          e.close = true;
          SendError(res, e);
          return HandlerResponse::Handled;
        }
        return HandlerResponse::Unhandled;  // httplib reads the body, then BodyRoute runs
      }
      Run(m, req, res);
      if (ContentLength(req) > 0) res.set_header("Connection", "close");  // its body stays unread
      return HandlerResponse::Handled;
    } catch (...) {
      Fail(res);
      return HandlerResponse::Handled;
    }
  }

  int Expect100(const Request& req, Response& res) {
    try {
      ApiError e;
      Match m{nullptr, Call{req, {}, {}}, false, {}};
      if (!GuardHead(req, e) || !FindRoute(req, m, e, &res)) {
        if (e.status == 204) e = Err(405, codes::kMethodNotAllowed, "OPTIONS takes no body");
        e.close = true;
        SendError(res, e);
        return e.status;
      }
      return 100;
    } catch (...) {
      Fail(res);
      return 500;
    }
  }

  void BodyRoute(const Request& req, Response& res) {
    try {
      ApiError e;
      Match m{nullptr, Call{req, {}, {}}, false, {}};
      if (!FindRoute(req, m, e, &res) || m.is_static || !m.route->info->body) {
        if (e.status == 0 || e.status == 204)
          e = Err(405, codes::kMethodNotAllowed, "not allowed here");
        e.close = true;
        SendError(res, e);
        return;
      }
      Run(m, req, res);
    } catch (...) {
      Fail(res);
    }
  }

  static void Fail(Response& res) {
    res.headers.clear();
    SendError(res, Err(500, codes::kInternal, "internal error; see the server's log"));
  }

  // --- Handlers ------------------------------------------------------------------------------

  // A store connection, or false after answering 503.
  std::optional<StorePool::Lease> Store(Response& res) {
    auto l = pool.Acquire();
    if (!l.ok()) {
      SendError(res, FromStatus(l.status()));
      return std::nullopt;
    }
    return std::move(*l);
  }

  void Health(const Call&, Response& res) {
    SendJson(res, 200, DumpJson({{"status", "ok"}, {"version", version}}));
  }

  void OpenApi(const Call&, Response& res) { SendJson(res, 200, openapi_text); }

  // The web UI's own headers: scripts, styles, images and API calls from this server only, no
  // framing by other pages, no MIME sniffing, no referrer sent elsewhere.
  static void SecurityHeaders(Response& res) {
    res.set_header("Content-Security-Policy",
                   "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
                   "img-src 'self' data: blob:; connect-src 'self'; object-src 'none'; "
                   "base-uri 'none'; form-action 'self'; frame-ancestors 'none'");
    res.set_header("X-Frame-Options", "DENY");
    res.set_header("X-Content-Type-Options", "nosniff");
    res.set_header("Referrer-Policy", "no-referrer");
  }

  // A file of the web directory, or nothing: a path that resolves (through symbolic links)
  // outside the directory is not served.
  bool ReadWebFile(const std::string& rel, std::string& out) const {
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

  void WebUi(const Call&, Response& res) {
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

  void ServeStatic(const std::string& rel, Response& res) {
    std::string body;
    if (!ReadWebFile(rel, body)) {
      SendError(res, Err(404, codes::kNotFound, "no file " + rel));
      return;
    }
    res.status = 200;
    SecurityHeaders(res);
    res.set_content(body, ContentTypeOf(rel));
  }

  void SubmitJob(const Call& c, Response& res) {
    auto doc = server::ParseJsonText(c.req.body, 64);
    if (!doc.ok()) {
      SendError(res, Err(400, codes::kInvalidJson, doc.status().message()));
      return;
    }
    auto spec = server::ParseJobSpec(*doc);
    if (!spec.ok()) {
      SendError(res, FromStatus(spec.status(), codes::kInvalidSpec));
      return;
    }
    auto store = Store(res);
    if (!store) return;
    const Status refs = server::CheckStoredReferences(*spec, **store);
    if (!refs.ok()) {
      SendError(res, FromStatus(refs, codes::kInvalidSpec));
      return;
    }
    storage::NewJob nj;
    nj.type = server::JobTypeName(spec->type);
    nj.name = spec->name;
    const json filled = server::JobSpecToJson(*spec);
    nj.spec_json = DumpJson(filled);
    nj.digest_json = DumpJson(server::SpecDigest(filled));
    nj.max_attempts = opts.max_attempts;
    auto rec = (*store)->CreateJob(nj);
    if (!rec.ok()) {
      SendError(res, FromStatus(rec.status(), codes::kInvalidSpec));
      return;
    }
    if (opts.on_queued) opts.on_queued();
    Publish("job_created", *rec, **store);
    res.set_header("Location", "/api/v1/jobs/" + rec->id);
    SendJson(res, 202, JobDocument(*rec));
  }

  void ListJobs(const Call& c, Response& res) {
    storage::JobFilter f;
    auto q = [&](const char* k) -> const std::string* {
      const auto it = c.query.find(k);
      return it == c.query.end() ? nullptr : &it->second;
    };
    if (const std::string* s = q("status")) {
      if (!storage::IsValidJobStatus(*s)) {
        SendError(res,
                  Err(400, codes::kInvalidQuery,
                      "must be one of queued, running, succeeded, failed, cancelled", "status"));
        return;
      }
      f.status = *s;
    }
    if (const std::string* s = q("type")) {
      if (*s != "simulate" && *s != "identify" && *s != "train_controller" && *s != "experiment") {
        SendError(res,
                  Err(400, codes::kInvalidQuery,
                      "must be one of simulate, identify, train_controller, experiment", "type"));
        return;
      }
      f.type = *s;
    }
    if (const std::string* s = q("name")) f.name_contains = *s;
    if (const std::string* s = q("limit")) {
      const bool digits =
          !s->empty() && s->size() <= 4 &&
          std::all_of(s->begin(), s->end(), [](char ch) { return ch >= '0' && ch <= '9'; });
      const int v = digits ? std::stoi(*s) : 0;
      if (v < 1 || v > 1000) {
        SendError(res,
                  Err(400, codes::kInvalidQuery, "must be an integer within 1..1000", "limit"));
        return;
      }
      f.limit = v;
    }
    if (const std::string* s = q("cursor")) {
      const bool ok =
          !s->empty() && s->size() <= 200 && std::all_of(s->begin(), s->end(), [](char ch) {
            return std::isalnum(static_cast<unsigned char>(ch)) || ch == '.' || ch == '-' ||
                   ch == '_';
          });
      if (!ok) {
        SendError(res, Err(400, codes::kInvalidQuery, "is not a cursor of this API", "cursor"));
        return;
      }
      f.cursor = *s;
    }
    auto store = Store(res);
    if (!store) return;
    f.documents = false;  // summaries read the digest, never a (possibly large) spec
    auto page = (*store)->ListJobs(f);
    if (!page.ok()) {
      ApiError e = FromStatus(page.status(), codes::kInvalidQuery);
      SendError(res, e);
      return;
    }
    json jobs = json::array();
    for (const storage::JobRecord& j : page->jobs) jobs.push_back(Summary(j, **store));
    json out = {{"jobs", std::move(jobs)}};
    out["next_cursor"] = page->next_cursor.empty() ? json(nullptr) : json(page->next_cursor);
    SendJson(res, 200, DumpJson(out));
  }

  void GetJob(const Call& c, Response& res) {
    auto store = Store(res);
    if (!store) return;
    auto job = (*store)->GetJob(c.params[0]);
    if (!job.ok()) {
      SendError(res, FromStatus(job.status()));
      return;
    }
    SendJson(res, 200, JobDocument(*job));
  }

  void CancelJob(const Call& c, Response& res) {
    auto store = Store(res);
    if (!store) return;
    auto job = (*store)->RequestCancel(c.params[0]);
    if (!job.ok()) {
      SendError(res, FromStatus(job.status()));
      return;
    }
    const bool running = job->status == storage::kStatusRunning;
    if (running && opts.on_cancel_running) opts.on_cancel_running(*job);
    Publish(running ? "job_updated" : "job_finished", *job, **store);
    SendJson(res, running ? 202 : 200, JobDocument(*job));
  }

  void ListTrajectories(const Call& c, Response& res) {
    auto store = Store(res);
    if (!store) return;
    auto list = (*store)->ListTrajectories(c.params[0]);
    if (!list.ok()) {
      SendError(res, FromStatus(list.status()));
      return;
    }
    json arr = json::array();
    for (const storage::Trajectory& t : *list) {
      const std::string self = "/api/v1/jobs/" + c.params[0] + "/trajectories/" + t.name;
      arr.push_back({{"name", t.name},
                     {"dt", t.dt},
                     {"columns", t.columns},
                     {"samples", t.rows},
                     {"links", {{"json", self + "?format=json"}, {"csv", self + "?format=csv"}}}});
    }
    SendJson(res, 200, DumpJson({{"job_id", c.params[0]}, {"trajectories", std::move(arr)}}));
  }

  // The `format` query parameter: json (default) or csv; false after answering 400.
  static bool Format(const Call& c, Response& res, bool& csv) {
    const auto it = c.query.find("format");
    csv = false;
    if (it == c.query.end() || it->second == "json") return true;
    if (it->second == "csv") {
      csv = true;
      return true;
    }
    SendError(res, Err(400, codes::kInvalidQuery, "must be json or csv", "format"));
    return false;
  }

  void GetTrajectory(const Call& c, Response& res) {
    bool csv = false;
    if (!Format(c, res, csv)) return;
    auto store = Store(res);
    if (!store) return;
    auto t = (*store)->GetTrajectory(c.params[0], c.params[1]);
    if (!t.ok()) {
      SendError(res, FromStatus(t.status()));
      return;
    }
    if (csv) {
      res.status = 200;
      res.set_content(ArrayCsv(t->columns, t->rows, t->data), "text/csv; charset=utf-8");
      return;
    }
    SendJson(res, 200,
             ArrayJson({{"job_id", t->job_id}, {"name", t->name}, {"dt", t->dt}}, t->columns,
                       t->rows, t->data));
  }

  void ListJobModels(const Call& c, Response& res) {
    auto store = Store(res);
    if (!store) return;
    auto models = (*store)->ListModels(c.params[0]);
    if (!models.ok()) {
      SendError(res, FromStatus(models.status()));
      return;
    }
    json arr = json::array();
    for (const storage::Model& m : *models) arr.push_back(ModelDocument(m));
    SendJson(res, 200, DumpJson({{"job_id", c.params[0]}, {"models", std::move(arr)}}));
  }

  // An integer query parameter within [lo, hi]; false after answering 400 naming it.
  static bool IntQuery(const Call& c, Response& res, const char* key, int lo, int hi, int& v) {
    const auto it = c.query.find(key);
    if (it == c.query.end()) return true;
    const std::string& s = it->second;
    const bool digits = !s.empty() && s.size() <= 6 && std::all_of(s.begin(), s.end(), [](char ch) {
      return ch >= '0' && ch <= '9';
    });
    v = digits ? std::stoi(s) : -1;
    if (v < lo || v > hi) {
      SendError(res, Err(400, codes::kInvalidQuery,
                         "must be an integer number of pixels within " + std::to_string(lo) + ".." +
                             std::to_string(hi),
                         key));
      return false;
    }
    return true;
  }

  // A strong ETag of some bytes (64-bit FNV-1a), quoted.
  static std::string ETagOf(const std::string& salt, const uint8_t* p, size_t n) {
    uint64_t h = 1469598103934665603ull;
    auto mix = [&h](uint8_t b) {
      h ^= b;
      h *= 1099511628211ull;
    };
    for (char ch : salt) mix(static_cast<uint8_t>(ch));
    for (size_t i = 0; i < n; ++i) mix(p[i]);
    char buf[24];
    std::snprintf(buf, sizeof buf, "\"%016llx\"", static_cast<unsigned long long>(h));
    return buf;
  }

  // Answers 304 when the client already has this version; true when it did.
  static bool NotModified(const Call& c, Response& res, const std::string& etag) {
    res.set_header("ETag", etag);
    const std::string inm = c.req.get_header_value("If-None-Match");
    if (inm.empty() || (inm.find(etag) == std::string::npos && inm != "*")) return false;
    res.status = 304;
    return true;
  }

  void GetPlot(const Call& c, Response& res) {
    int width = 0, height = 0;
    if (!IntQuery(c, res, "width", kMinPlotPixels, kMaxPlotPixels, width) ||
        !IntQuery(c, res, "height", kMinPlotPixels, kMaxPlotPixels, height))
      return;
    auto store = Store(res);
    if (!store) return;
    auto job = (*store)->GetJob(c.params[0]);
    if (!job.ok()) {
      SendError(res, FromStatus(job.status()));
      return;
    }
    // Plots never change once a job has finished: cached for a day, revalidated by ETag.
    const char* cache = "public, max-age=86400";
    if (width == 0 && height == 0) {
      auto a = (*store)->GetArtifact(c.params[0], c.params[1] + ".png");
      if (!a.ok()) {
        ApiError e = FromStatus(a.status());
        if (a.status().code() == StatusCode::kNotFound)
          e.message = "job " + c.params[0] + " has no plot '" + c.params[1] + "'" +
                      (job->status == storage::kStatusSucceeded
                           ? std::string()
                           : std::string(" (it is ") + job->status +
                                 "; plots are drawn when a job succeeds)");
        SendError(res, e);
        return;
      }
      res.set_header("Cache-Control", cache);
      if (NotModified(c, res, ETagOf(a->name, a->bytes.data(), a->bytes.size()))) return;
      res.status = 200;
      res.set_content(std::string(a->bytes.begin(), a->bytes.end()), a->content_type.c_str());
      return;
    }
    // Another size: width and height default to each other's 2:1 share.
    if (width == 0) width = std::clamp(height * 2, kMinPlotPixels, kMaxPlotPixels);
    if (height == 0) height = std::clamp(width / 2, kMinPlotPixels, kMaxPlotPixels);
    const std::string rendition = job->id + "/" + c.params[1] + "@" + std::to_string(width) + "x" +
                                  std::to_string(height) + "/" + std::to_string(job->finished_at);
    res.set_header("Cache-Control", cache);
    if (NotModified(c, res, ETagOf(rendition, nullptr, 0))) return;
    if (!plots) {
      SendError(res, Err(503, codes::kUnavailable, "plots cannot be drawn on this server"));
      return;
    }
    auto png = plots->Render(*job, c.params[1], width, height, **store);
    if (!png.ok()) {
      res.headers.erase("ETag");
      res.headers.erase("Cache-Control");
      SendError(res, FromStatus(png.status()));
      return;
    }
    res.status = 200;
    res.set_content(std::string(png->begin(), png->end()), "image/png");
  }

  // The job document as JSON, or false after answering with the error.
  bool JobJson(const Call& c, Response& res, json& doc) {
    auto store = Store(res);
    if (!store) return false;
    auto job = (*store)->GetJob(c.params[0]);
    if (!job.ok()) {
      SendError(res, FromStatus(job.status()));
      return false;
    }
    doc = json::parse(JobDocument(*job), nullptr, false);
    if (!doc.is_object()) {
      SendError(res, Err(500, codes::kInternal, "the job document of " + job->id + " is corrupt"));
      return false;
    }
    return true;
  }

  void GetJunit(const Call& c, Response& res) {
    json doc;
    if (!JobJson(c, res, doc)) return;
    const std::string status = doc.value("status", "");
    if (!storage::IsTerminalJobStatus(status)) {
      SendError(res, Err(409, codes::kConflict,
                         "job " + c.params[0] + " is " + status +
                             "; its JUnit report exists once it has finished"));
      return;
    }
    const std::string host = c.req.get_header_value("Host");
    const std::string url =
        (host.empty() ? std::string() : "http://" + host) + "/api/v1/jobs/" + c.params[0];
    res.status = 200;
    res.set_header("Cache-Control", "no-cache");
    res.set_content(JunitXml(doc, url), "application/xml; charset=utf-8");
  }

  void GetBadge(const Call& c, Response& res) {
    std::string metric;
    if (const auto it = c.query.find("metric"); it != c.query.end()) {
      metric = it->second;
      const bool ok = !metric.empty() && metric.size() <= 64 &&
                      std::all_of(metric.begin(), metric.end(), [](char ch) {
                        return (ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') || ch == '_';
                      });
      if (!ok) {
        SendError(res, Err(400, codes::kInvalidQuery,
                           "must be a metric name (lowercase letters, digits and _)", "metric"));
        return;
      }
    }
    json doc;
    if (!JobJson(c, res, doc)) return;
    res.status = 200;
    res.set_header("Cache-Control", "no-cache, max-age=0");
    res.set_content(JobBadgeSvg(doc, metric), "image/svg+xml; charset=utf-8");
  }

  void StreamEvents(const Call& c, Response& res) {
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
            out += "id: " + std::to_string(e.seq) + "\nevent: " + e.name + "\ndata: " + e.data +
                   "\n\n";
          }
          if (out.empty() && !ended) out = ": keep-alive\n\n";
          if (!out.empty() && !sink.write(out.data(), out.size())) return false;
          if (ended) sink.done();
          return true;
        },
        [stream](bool) {});
  }

  void Metrics(const Call&, Response& res) {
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
    res.status = 200;
    res.set_header("Cache-Control", "no-store");
    res.set_content(PrometheusText(m), "text/plain; version=0.0.4; charset=utf-8");
  }

  void GetModel(const Call& c, Response& res) {
    auto store = Store(res);
    if (!store) return;
    auto m = (*store)->GetModel(c.params[0]);
    if (!m.ok()) {
      SendError(res, FromStatus(m.status()));
      return;
    }
    SendJson(res, 200, DumpJson(ModelDocument(*m)));
  }

  void CreateDataset(const Call& c, Response& res) {
    std::string name;
    double dt = 0;
    if (auto it = c.query.find("name"); it != c.query.end()) {
      if (it->second.size() > 200) {
        SendError(res, Err(400, codes::kInvalidQuery, "is longer than 200 characters", "name"));
        return;
      }
      name = it->second;
    }
    std::string unit;
    if (auto it = c.query.find("unit"); it != c.query.end()) {
      server::Unit u;
      if (!server::ParseUnit(it->second, u)) {
        SendError(res, Err(400, codes::kInvalidQuery,
                           "must be one of rad, deg, m, mm (the unit of u and y)", "unit"));
        return;
      }
      unit = it->second;
    }
    if (auto it = c.query.find("dt"); it != c.query.end()) {
      char* end = nullptr;
      dt = std::strtod(it->second.c_str(), &end);
      if (it->second.empty() || *end != '\0' || !std::isfinite(dt) || dt <= 0) {
        SendError(res, Err(400, codes::kInvalidQuery, "must be a number > 0 (seconds)", "dt"));
        return;
      }
    }
    const std::string mt = MediaType(c.req);
    const std::string& body = c.req.body;
    const size_t first = body.find_first_not_of(" \t\r\n");
    const bool is_json = mt == "application/json" ||
                         (mt.size() > 5 && mt.compare(mt.size() - 5, 5, "+json") == 0) ||
                         (mt != "text/csv" && first != std::string::npos && body[first] == '{');
    DatasetParse p;
    if (is_json) {
      auto doc = server::ParseJsonText(body, 16);
      if (!doc.ok()) {
        SendError(res, Err(400, codes::kInvalidJson, doc.status().message()));
        return;
      }
      p = ParseDatasetJson(*doc, name);
      if (p.ok && dt > 0) p.dataset.dt = dt;
    } else {
      p = ParseDatasetCsv(body, name, dt);
    }
    if (!p.ok) {
      SendError(res, p.error);
      return;
    }
    if (!unit.empty()) p.dataset.unit = unit;
    auto store = Store(res);
    if (!store) return;
    auto d = (*store)->CreateDataset(std::move(p.dataset));
    if (!d.ok()) {
      SendError(res, FromStatus(d.status(), codes::kInvalidDataset));
      return;
    }
    res.set_header("Location", "/api/v1/datasets/" + d->id);
    SendJson(res, 201, DumpJson(DatasetInfo(*d)));
  }

  void ListDatasets(const Call&, Response& res) {
    auto store = Store(res);
    if (!store) return;
    auto all = (*store)->ListDatasets();
    if (!all.ok()) {
      SendError(res, FromStatus(all.status()));
      return;
    }
    json arr = json::array();
    for (const storage::Dataset& d : *all) arr.push_back(DatasetInfo(d));
    SendJson(res, 200, DumpJson({{"datasets", std::move(arr)}}));
  }

  void GetDataset(const Call& c, Response& res) {
    const bool with_data = c.query.count("format") > 0;
    bool csv = false;
    if (!Format(c, res, csv)) return;
    auto store = Store(res);
    if (!store) return;
    auto d = (*store)->GetDataset(c.params[0]);
    if (!d.ok()) {
      SendError(res, FromStatus(d.status()));
      return;
    }
    if (!with_data) {
      SendJson(res, 200, DumpJson(DatasetInfo(*d)));
    } else if (csv) {
      res.status = 200;
      res.set_content(ArrayCsv(d->columns, d->rows, d->data), "text/csv; charset=utf-8");
    } else {
      json meta = DatasetInfo(*d);
      meta.erase("columns");
      meta.erase("rows");
      SendJson(res, 200, ArrayJson(meta, d->columns, d->rows, d->data));
    }
  }
};

Result<std::unique_ptr<Api>> Api::Create(const ApiOptions& options) {
  JL_RETURN_IF_ERROR(options.Validate());
  auto impl = std::make_unique<Impl>(options);
  {
    auto probe = impl->pool.Acquire();  // opens (and migrates) the database once, here
    if (!probe.ok()) return probe.status();
  }
  EventHubOptions eo;
  eo.db_path = options.db_path;
  eo.max_streams = options.max_event_streams;
  eo.poll_seconds = options.event_poll_seconds;
  eo.summarize = [](const storage::JobRecord& j, storage::Store& store) {
    return DumpJson(Impl::Summary(j, store));
  };
  auto hub = EventHub::Create(eo);
  if (!hub.ok()) return hub.status();
  impl->hub = std::move(*hub);
  auto plots = PlotService::Create();
  if (!plots.ok()) return plots.status();
  impl->plots = std::move(*plots);
  return std::unique_ptr<Api>(new Api(std::move(impl)));
}

Api::Api(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Api::~Api() {
  Shutdown();
}

void Api::Shutdown() {
  if (impl_->hub) impl_->hub->Shutdown();
  if (impl_->plots) impl_->plots->Shutdown();
}

RequestLane Api::LaneOf(std::string_view method, std::string_view path) {
  if (method != "GET" && method != "HEAD") return RequestLane::kGeneral;
  if (path == "/api/v1/events") return RequestLane::kStream;
  if (path == "/healthz" || path == "/metrics") return RequestLane::kProbe;
  return RequestLane::kGeneral;
}

void Api::Install(httplib::Server& server) {
  Impl* impl = impl_.get();
  server.set_logger([impl](const Request& req, const Response& res) {
    try {
      impl->CountRequest(req, res);
    } catch (...) {
      // A counter is never worth a failed request.
    }
  });
  server.set_payload_max_length(impl->opts.max_body_bytes);
  server.set_pre_routing_handler(
      [impl](const Request& req, Response& res) { return impl->PreRoute(req, res); });
  server.set_expect_100_continue_handler(
      [impl](const Request& req, Response& res) { return impl->Expect100(req, res); });
  const httplib::Server::Handler body = [impl](const Request& req, Response& res) {
    impl->BodyRoute(req, res);
  };
  server.Post(".*", body);
  server.Put(".*", body);
  server.Patch(".*", body);
  server.Delete(".*", body);
  server.set_error_handler(httplib::Server::HandlerWithResponse(
      [](const Request& req, Response& res) -> HandlerResponse {
        if (!res.body.empty()) return HandlerResponse::Unhandled;  // ours already
        ApiError e;
        e.status = res.status;
        switch (res.status) {
          case 400:
            e.code = codes::kBadRequest;
            e.message = "the request is not valid HTTP (request line or headers)";
            break;
          case 404:
            e.code = codes::kNotFound;
            e.message = "no such route " + req.path.substr(0, 200);
            break;
          case 405:
            e.code = codes::kMethodNotAllowed;
            e.message = "method not allowed";
            break;
          case 413:
            e.code = codes::kPayloadTooLarge;
            e.message = "the request body is too large";
            break;
          case 414:
            e.code = codes::kUriTooLong;
            e.message = "the request line is too long";
            break;
          case 416:
            e.code = codes::kBadRequest;
            e.message = "the Range header cannot be satisfied";
            break;
          case 503:
            e.code = codes::kUnavailable;
            e.message = "unavailable; retry";
            break;
          default:
            e.code = res.status >= 500 ? codes::kInternal : codes::kBadRequest;
            e.message = res.status >= 500 ? "internal error; see the server's log" : "bad request";
        }
        e.close = true;
        res.headers.erase("EXCEPTION_WHAT");
        SendError(res, e);
        return HandlerResponse::Handled;
      }));
  server.set_exception_handler([](const Request&, Response& res, std::exception_ptr ep) {
    try {
      if (ep) std::rethrow_exception(ep);
    } catch (const std::exception& ex) {
      std::fprintf(stderr, "jointlab serve: unhandled exception in a request: %s\n", ex.what());
    } catch (...) {
      std::fprintf(stderr, "jointlab serve: unhandled exception in a request\n");
    }
    Impl::Fail(res);
  });
}

}  // namespace jointlab::api
