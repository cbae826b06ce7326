// The API's implementation, shared by the files that hold its parts: api.cpp (the request path
// and installation), guard.cpp, router.{h,cpp} (pure matching), and the handlers by resource:
// job_handlers.cpp, result_handlers.cpp, dataset_handlers.cpp, server_handlers.cpp.
// Internal to the api room: included by those files only.
#pragma once

#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <tuple>
#include <vector>

#include <nlohmann/json.hpp>

#include "api.h"
#include "events.h"
#include "http_util.h"
#include "plot_service.h"
#include "router.h"
#include "store_pool.h"

// Last: httplib.h pulls in <resolv.h>, whose `_res` macro breaks Eigen headers included after it.
#include <httplib.h>

namespace jointlab::api {

using httplib::Request;
using httplib::Response;
using HandlerResponse = httplib::Server::HandlerResponse;
using nlohmann::json;

struct Api::Impl {
  /// A request as a handler sees it: path parameters and query already checked.
  struct Call {
    const Request& req;
    std::vector<std::string> params;
    std::map<std::string, std::string> query;
    /// The body still to be read, in pieces (a dataset upload: see Install), or null when it
    /// is in req.body.
    const httplib::ContentReader* body_reader = nullptr;
    /// Set by a handler that read body_reader to its end (else the connection closes after).
    mutable bool body_read = false;
  };
  using Handler = void (Impl::*)(const Call&, Response&);
  /// A request's route (info and handler; both null for a web UI file) and its call.
  struct Match {
    const RouteInfo* info = nullptr;
    Handler handler = nullptr;
    Call call;
    bool is_static = false;
    std::string static_file;
  };

  ApiOptions opts;
  StorePool pool;
  Router router;                  ///< over Api::Routes()
  std::vector<Handler> handlers;  ///< per route of Api::Routes()
  std::string openapi_text;
  std::string spec_defaults_text;  // server::JobSpecDefaults(), made once
  std::string version;
  std::unique_ptr<EventHub> hub;
  std::unique_ptr<PlotService> plots;
  std::mutex requests_mu;
  std::map<std::tuple<std::string, std::string, int>, uint64_t> requests;
  std::atomic<int> streams_max{0};
  std::atomic<int> mat_imports{0};  ///< MAT imports running (at most opts.max_mat_imports)

  // --- The request path: guard, route, run a handler -----------------------------------------
  explicit Impl(const ApiOptions& o);
  // The summary of a job for lists and events: with its key figures once it succeeded.
  static json Summary(const storage::JobRecord& j, storage::Store& store,
                      const std::vector<std::string>* extra = nullptr);
  // Publishes an event ("job_created", ...) of a job to the event streams.
  void Publish(const char* name, const storage::JobRecord& j, storage::Store& store);
  // Counts a finished request by route pattern, method and status (GET /metrics).
  void CountRequest(const Request& req, const Response& res);
  // Finds the route of a request (Router::Find) and sets the Allow header on `res` when only
  // other methods match; false with the error filled in (404, 405, 400...).
  bool FindRoute(const Request& req, Match& m, ApiError& e, Response* res) const;
  // Runs the handler of a match (or serves its web file).
  void Run(const Match& m, const Request& req, Response& res);
  // Before httplib reads a body: the guard, the route, and every request without a body.
  HandlerResponse PreRoute(const Request& req, Response& res);
  // `Expect: 100-continue`: 100, or the error the body would get, before it is sent.
  int Expect100(const Request& req, Response& res);
  // A request whose body httplib has read (PreRoute let it through).
  void BodyRoute(const Request& req, Response& res);
  // The route of a request with a body into `m`; false after answering 405 (or the route's
  // error), the connection to be closed.
  bool FindBodyRoute(const Request& req, Response& res, Match& m) const;
  // A request whose body is read by its handler as it arrives (`reader`; see Install).
  void StreamedBodyRoute(const Request& req, Response& res, const httplib::ContentReader& reader);
  // Answers 500 (an exception escaped a handler).
  static void Fail(Response& res);
  // A store connection, or false after answering 503.
  std::optional<StorePool::Lease> Store(Response& res);

  // --- The guard (guard.cpp) -----------------------------------------------------------------
  // Content-Length of the request: 0 when absent, -1 when malformed or given twice differently.
  static long long ContentLength(const Request& req);
  // Checks what can be checked from the head alone; false with the error filled in.
  bool GuardHead(const Request& req, ApiError& e) const;

  // --- Server and web UI (server_handlers.cpp) -----------------------------------------------
  // The web UI's own headers: scripts, styles, images and API calls from this server only, no
  // framing by other pages, no MIME sniffing, no referrer sent elsewhere.
  static void SecurityHeaders(Response& res);
  void Health(const Call&, Response& res);
  void OpenApi(const Call&, Response& res);
  void SpecDefaults(const Call&, Response& res);
  // A file of the web directory, or nothing: a path that resolves (through symbolic links)
  // outside the directory is not served.
  bool ReadWebFile(const std::string& rel, std::string& out) const;
  void WebUi(const Call&, Response& res);
  void ServeStatic(const std::string& rel, Response& res);
  void StreamEvents(const Call& c, Response& res);
  void Metrics(const Call&, Response& res);

  // --- Jobs (job_handlers.cpp) ---------------------------------------------------------------
  void SubmitJob(const Call& c, Response& res);
  void SubmitStudy(const json& doc, Response& res);
  void ListJobs(const Call& c, Response& res);
  void GetJob(const Call& c, Response& res);
  void CancelJob(const Call& c, Response& res);
  void DeleteJob(const Call& c, Response& res);
  // The job document as JSON, or false after answering with the error.
  bool JobJson(const Call& c, Response& res, json& doc);
  void GetJunit(const Call& c, Response& res);
  void GetBadge(const Call& c, Response& res);

  // --- Trajectories, models and plots of a job (result_handlers.cpp) -------------------------
  void ListTrajectories(const Call& c, Response& res);
  // The `format` query parameter: json (default) or csv; false after answering 400.
  static bool Format(const Call& c, Response& res, bool& csv);
  void GetTrajectory(const Call& c, Response& res);
  void ListJobModels(const Call& c, Response& res);
  // An integer query parameter within [lo, hi]; false after answering 400 naming it.
  static bool IntQuery(const Call& c, Response& res, const char* key, int lo, int hi, int& v);
  // A strong ETag of some bytes (64-bit FNV-1a), quoted.
  static std::string ETagOf(const std::string& salt, const uint8_t* p, size_t n);
  // Answers 304 when the client already has this version; true when it did.
  static bool NotModified(const Call& c, Response& res, const std::string& etag);
  void GetPlot(const Call& c, Response& res);
  void GetStudyTable(const Call& c, Response& res);
  void GetModel(const Call& c, Response& res);
  void ExportModel(const Call& c, Response& res);

  // --- Datasets (dataset_handlers.cpp) -------------------------------------------------------
  void CreateDataset(const Call& c, Response& res);
  void ListMatFile(const Call& c, Response& res);
  void ListDatasets(const Call&, Response& res);
  void GetDataset(const Call& c, Response& res);
  void GetDatasetSignals(const Call& c, Response& res);
  // The dataset `id`, or nullopt after answering (503 without a store, 404 or 400 for the id).
  std::optional<storage::Dataset> LoadDataset(const std::string& id, Response& res);
  void DeleteDataset(const Call& c, Response& res);
  /// ?cascade= and ?dry_run= of a DELETE (true or false; anything else is a 400 naming it).
  static bool CascadeParam(const Call& c, Response& res, bool& cascade, bool& dry_run);
  /// The answer to a deletion: 200 with what went, or the error (409 naming the referrers); for
  /// a dry run, what would be, each job with its name, type and status
  /// and each dataset with its name (read from `store`).
  static void SendDeletion(const Result<storage::Deletion>& d, bool dry_run, storage::Store& store,
                           Response& res);
};

}  // namespace jointlab::api
