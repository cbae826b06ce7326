// The API: options, the route table, the request path (guard -> router -> handler) and its
// installation on an httplib::Server. The handlers live by resource in *_handlers.cpp.
#include <cmath>
#include <cstdio>

#include "codecs.h"
#include "spec_runner.h"

// Last: it includes httplib.h, whose <resolv.h> `_res` macro breaks Eigen headers after it.
#include "api_impl.h"

namespace jointlab::api {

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
  if (!std::isfinite(mat_import_seconds) || mat_import_seconds < 0.1 || mat_import_seconds > 3600)
    return Status::Invalid("mat_import_seconds", "must be within 0.1..3600");
  if (mat_import_memory_mb > (size_t{1} << 24))
    return Status::Invalid("mat_import_memory_mb", "must be at most 16 TiB");
  if (max_mat_imports < 1 || max_mat_imports > 1024)
    return Status::Invalid("max_mat_imports", "must be within 1..1024");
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

// The route table: one entry per route, in one place on purpose (long as a table is).
const std::vector<RouteInfo>& Api::Routes() {
  static const std::vector<RouteInfo> kRoutes = {
      {"GET", "/healthz", "health", "Liveness: the server answers", {}, false, false},
      {"GET", "/api/v1/openapi.json", "openapi", "This OpenAPI document", {}, false, false},
      {"GET",
       "/api/v1/spec-defaults",
       "specDefaults",
       "The filled-in default spec of every job type (to show what a job changed)",
       {},
       false,
       false},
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
       "List jobs, newest first or ranked by a metric, searched by conditions, with an opaque "
       "cursor",
       {"status", "type", "name", "parent", "limit", "cursor", "metrics", "sort", "order",
        "filter"},
       false,
       false},
      {"GET",
       "/api/v1/jobs/{id}",
       "getJob",
       "A job document: status, progress and, once done, its result",
       {},
       false,
       false},
      {"DELETE",
       "/api/v1/jobs/{id}",
       "deleteJob",
       "Delete a finished job with everything it stored (409 while other jobs refer to it)",
       {"cascade", "dry_run"},
       false,
       true},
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
       "/api/v1/jobs/{id}/study",
       "getStudyTable",
       "A finished study's results: the study object as JSON, or one row per configuration as "
       "CSV",
       {"format"},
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
      {"GET",
       "/api/v1/models/{id}/export",
       "exportModel",
       "A controller or RKNN model as deployable files: ONNX (opset 17) or C99",
       {"format", "precision", "period", "prefix", "file"},
       false,
       false},
      {"POST",
       "/api/v1/datasets",
       "createDataset",
       "Upload a measured trajectory (CSV, JSON or a MAT file)",
       {"name", "dt", "unit", "format", "t", "u", "y", "u_unit", "y_unit", "keep"},
       true,
       true},
      {"POST",
       "/api/v1/datasets/mat-variables",
       "listMatVariables",
       "The variables of a MAT file (class, shape) to pick t, u and y from; nothing is stored",
       {},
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
      {"GET",
       "/api/v1/datasets/{id}/signals",
       "getDatasetSignals",
       "Every signal of a dataset with its unit, min, max, mean and RMS (no samples)",
       {},
       false,
       false},
      {"DELETE",
       "/api/v1/datasets/{id}",
       "deleteDataset",
       "Delete a dataset (409 while jobs refer to it)",
       {"cascade", "dry_run"},
       false,
       true},
      {"GET", "/", "webUi", "The web UI", {}, false, false},
  };
  return kRoutes;
}

Api::Impl::Impl(const ApiOptions& o)
    : opts(o), pool(o.db_path), router(Api::Routes(), !o.web_dir.empty()) {
  const std::map<std::string, Handler> by_operation = {
      {"health", &Impl::Health},
      {"openapi", &Impl::OpenApi},
      {"specDefaults", &Impl::SpecDefaults},
      {"submitJob", &Impl::SubmitJob},
      {"listJobs", &Impl::ListJobs},
      {"getJob", &Impl::GetJob},
      {"cancelJob", &Impl::CancelJob},
      {"deleteJob", &Impl::DeleteJob},
      {"listTrajectories", &Impl::ListTrajectories},
      {"getTrajectory", &Impl::GetTrajectory},
      {"listJobModels", &Impl::ListJobModels},
      {"getPlot", &Impl::GetPlot},
      {"getStudyTable", &Impl::GetStudyTable},
      {"getJunit", &Impl::GetJunit},
      {"getBadge", &Impl::GetBadge},
      {"streamEvents", &Impl::StreamEvents},
      {"metrics", &Impl::Metrics},
      {"getModel", &Impl::GetModel},
      {"exportModel", &Impl::ExportModel},
      {"createDataset", &Impl::CreateDataset},
      {"listMatVariables", &Impl::ListMatFile},
      {"listDatasets", &Impl::ListDatasets},
      {"getDataset", &Impl::GetDataset},
      {"getDatasetSignals", &Impl::GetDatasetSignals},
      {"deleteDataset", &Impl::DeleteDataset},
      {"webUi", &Impl::WebUi},
  };
  for (const RouteInfo& r : Api::Routes()) handlers.push_back(by_operation.at(r.operation_id));
  openapi_text = DumpJson(OpenApiDocument());
  spec_defaults_text = DumpJson(server::JobSpecDefaults());
  version = server::Versions().value("jointlab", "");
}

// The summary of a job for lists and events: with its key figures once it succeeded.
json Api::Impl::Summary(const storage::JobRecord& j, storage::Store& store,
                        const std::vector<std::string>* extra) {
  if (j.status != storage::kStatusSucceeded) return JobSummary(j);
  auto m = store.GetMetrics(j.id);
  return m.ok() ? JobSummary(j, &*m, extra) : JobSummary(j);
}

void Api::Impl::Publish(const char* name, const storage::JobRecord& j, storage::Store& store) {
  if (hub) hub->Publish(name, j, store);
}

void Api::Impl::CountRequest(const Request& req, const Response& res) {
  std::string method = req.method;
  if (method != "GET" && method != "HEAD" && method != "POST" && method != "OPTIONS")
    method = "other";
  const auto key =
      std::make_tuple(router.Label(req.target.empty() ? req.path : req.target), method, res.status);
  std::lock_guard<std::mutex> lock(requests_mu);
  if (requests.size() < 4096 || requests.count(key)) ++requests[key];
}

bool Api::Impl::FindRoute(const Request& req, Match& m, ApiError& e, Response* res) const {
  RouteMatch r;
  const bool found = router.Find(req.method, req.target.empty() ? req.path : req.target, r, e);
  if (!r.allow.empty() && res) res->set_header("Allow", r.allow);
  if (!found) return false;
  m.is_static = r.is_static;
  m.static_file = std::move(r.static_file);
  if (!r.is_static) {
    m.info = &router.Info(r.route);
    m.handler = handlers[static_cast<size_t>(r.route)];
    m.call.params = std::move(r.params);
    m.call.query = std::move(r.query);
  }
  return true;
}

void Api::Impl::Run(const Match& m, const Request& req, Response& res) {
  Call call{req, m.call.params, m.call.query};
  if (m.is_static) {
    ServeStatic(m.static_file, res);
    return;
  }
  (this->*(m.handler))(call, res);
}

HandlerResponse Api::Impl::PreRoute(const Request& req, Response& res) {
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
    Match m{nullptr, nullptr, Call{req, {}, {}}, false, {}};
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
    if (!m.is_static && m.info->body) {
      if (!req.has_header("Content-Length")) {
        e = Err(411, codes::kLengthRequired, "this request needs a body with a Content-Length");
        e.close = true;
        SendError(res, e);
        return HandlerResponse::Handled;
      }
      if (m.info->operation_id == "submitJob" &&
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
      const bool dataset = m.info->operation_id == "createDataset";
      const bool listing = m.info->operation_id == "listMatVariables";
      const bool mat_type = mt == "application/x-matlab-data" || mt == "application/octet-stream";
      const bool dataset_type = mt == "text/csv" || mat_type;
      if (listing && !mat_type) {
        e = Err(415, codes::kUnsupportedMediaType,
                "the body is sent as " + (mt.empty() ? std::string("(no Content-Type)") : mt) +
                    "; send the MAT file as application/x-matlab-data (or "
                    "application/octet-stream)");
        e.close = true;
        SendError(res, e);
        return HandlerResponse::Handled;
      }
      if (!listing && mt != "application/json" && !(dataset && dataset_type)) {
        e = Err(415, codes::kUnsupportedMediaType,
                "the body is sent as " + (mt.empty() ? std::string("(no Content-Type)") : mt) +
                    (dataset ? "; send CSV (Content-Type: text/csv), JSON (application/json) or "
                               "a MAT file (application/x-matlab-data)"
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

int Api::Impl::Expect100(const Request& req, Response& res) {
  try {
    ApiError e;
    Match m{nullptr, nullptr, Call{req, {}, {}}, false, {}};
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

bool Api::Impl::FindBodyRoute(const Request& req, Response& res, Match& m) const {
  ApiError e;
  if (FindRoute(req, m, e, &res) && !m.is_static && m.info->body) return true;
  if (e.status == 0 || e.status == 204) e = Err(405, codes::kMethodNotAllowed, "not allowed here");
  e.close = true;
  SendError(res, e);
  return false;
}

void Api::Impl::BodyRoute(const Request& req, Response& res) {
  try {
    Match m{nullptr, nullptr, Call{req, {}, {}}, false, {}};
    if (FindBodyRoute(req, res, m)) Run(m, req, res);
  } catch (...) {
    Fail(res);
  }
}

void Api::Impl::StreamedBodyRoute(const Request& req, Response& res,
                                  const httplib::ContentReader& reader) {
  try {
    Match m{nullptr, nullptr, Call{req, {}, {}}, false, {}};
    if (!FindBodyRoute(req, res, m)) return;
    Call call{req, m.call.params, m.call.query, &reader};
    (this->*(m.handler))(call, res);
    if (call.body_read) return;
  } catch (...) {
    Fail(res);
  }
  // A handler that answered before reading its whole body leaves the rest unread: the
  // connection ends (after the lingering read, so the client still reads the answer).
  res.set_header("Connection", "close");
}

void Api::Impl::Fail(Response& res) {
  res.headers.clear();
  SendError(res, Err(500, codes::kInternal, "internal error; see the server's log"));
}

// A store connection, or false after answering 503.
std::optional<StorePool::Lease> Api::Impl::Store(Response& res) {
  auto l = pool.Acquire();
  if (!l.ok()) {
    SendError(res, FromStatus(l.status()));
    return std::nullopt;
  }
  return std::move(*l);
}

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

Result<std::vector<uint8_t>> Api::DrawPlot(const render::PlotSpec& spec) {
  if (!impl_->plots) return Status(StatusCode::kUnavailable, "no plot service");
  return impl_->plots->DrawNow(spec);
}

void Api::AnnounceQueued(const std::vector<storage::JobRecord>& jobs, storage::Store& store) {
  for (const storage::JobRecord& j : jobs) impl_->Publish("job_created", j, store);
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
  // A dataset upload is read by its handler as it arrives (a CSV is parsed piece by piece and
  // never held whole); httplib tries handlers with a content reader before it reads a body.
  for (const char* streamed : {"/api/v1/datasets", "/api/v1/datasets/mat-variables"})
    server.Post(streamed,
                httplib::Server::HandlerWithContentReader(
                    [impl](const Request& req, Response& res, const httplib::ContentReader& r) {
                      impl->StreamedBodyRoute(req, res, r);
                    }));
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
