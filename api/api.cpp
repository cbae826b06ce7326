#include "api.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <mutex>
#include <sstream>

#include "codecs.h"
#include "job_runner.h"
#include "jointlab/storage/sqlite_store.h"
#include "jointlab/storage/store.h"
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
  if (max_attempts < 1 || max_attempts > 100)
    return Status::Invalid("max_attempts", "must be within 1..100");
  if (token.size() > 4096) return Status::Invalid("token", "is longer than 4096 bytes");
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
       "A plot of a job, once rendered",
       {},
       false,
       false},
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
       {"name", "dt"},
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
      ApiError e;
      if (!GuardHead(req, e)) {
        SendError(res, e);
        return HandlerResponse::Handled;
      }
      Match m{nullptr, Call{req, {}, {}}, false, {}};
      if (!FindRoute(req, m, e, &res)) {
        if (e.status == 204) {
          res.status = 204;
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
        const std::string mt = MediaType(req);
        if (mt == "application/x-www-form-urlencoded" || mt.rfind("multipart/", 0) == 0) {
          e = Err(415, codes::kUnsupportedMediaType,
                  "the body is sent as " + mt +
                      "; send JSON (or CSV for datasets), e.g. curl -H 'Content-Type: "
                      "application/json' "
                      "--data-binary @spec.json");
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

  void WebUi(const Call&, Response& res) {
    if (!opts.web_dir.empty()) {
      std::ifstream f(opts.web_dir + "/index.html", std::ios::binary);
      if (f) {
        std::ostringstream ss;
        ss << f.rdbuf();
        res.status = 200;
        res.set_content(ss.str(), "text/html; charset=utf-8");
        return;
      }
    }
    res.status = 200;
    res.set_content(kPlaceholderPage, "text/html; charset=utf-8");
  }

  void ServeStatic(const std::string& rel, Response& res) {
    std::ifstream f(opts.web_dir + rel, std::ios::binary);
    if (!f) {
      SendError(res, Err(404, codes::kNotFound, "no file " + rel));
      return;
    }
    std::ostringstream ss;
    ss << f.rdbuf();
    res.status = 200;
    res.set_header("X-Content-Type-Options", "nosniff");
    res.set_content(ss.str(), ContentTypeOf(rel));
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
    nj.spec_json = DumpJson(server::JobSpecToJson(*spec));
    nj.max_attempts = opts.max_attempts;
    auto rec = (*store)->CreateJob(nj);
    if (!rec.ok()) {
      SendError(res, FromStatus(rec.status(), codes::kInvalidSpec));
      return;
    }
    if (opts.on_queued) opts.on_queued();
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
    auto page = (*store)->ListJobs(f);
    if (!page.ok()) {
      ApiError e = FromStatus(page.status(), codes::kInvalidQuery);
      SendError(res, e);
      return;
    }
    json jobs = json::array();
    for (const storage::JobRecord& j : page->jobs) jobs.push_back(JobSummary(j));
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

  void GetPlot(const Call& c, Response& res) {
    auto store = Store(res);
    if (!store) return;
    auto a = (*store)->GetArtifact(c.params[0], c.params[1] + ".png");
    if (!a.ok()) {
      ApiError e = FromStatus(a.status());
      if (a.status().code() == StatusCode::kNotFound &&
          a.status().message().rfind("artifact", 0) == 0)
        e.message = "job " + c.params[0] + " has no plot '" + c.params[1] + "' (not rendered)";
      SendError(res, e);
      return;
    }
    res.status = 200;
    res.set_content(std::string(a->bytes.begin(), a->bytes.end()), a->content_type.c_str());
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
  auto probe = impl->pool.Acquire();  // opens (and migrates) the database once, here
  if (!probe.ok()) return probe.status();
  return std::unique_ptr<Api>(new Api(std::move(impl)));
}

Api::Api(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
Api::~Api() = default;

void Api::Install(httplib::Server& server) {
  Impl* impl = impl_.get();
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
