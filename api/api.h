// The REST API of interface.md on an httplib::Server: the guard in front of every route, the
// route table (also the source of the OpenAPI document), and the handlers over the store.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "errors.h"
#include "jointlab/render/plot.h"
#include "jointlab/status.h"
#include "jointlab/storage/records.h"
#include "jointlab/storage/store.h"
#include "request_lane.h"

namespace httplib {
class Server;
}

namespace jointlab::api {

/// How the API behaves.
struct ApiOptions {
  std::string db_path;                 ///< every request thread opens its own store
  std::string token;                   ///< bearer token for writes; empty = none needed
  size_t max_body_bytes = 256u << 20;  ///< larger bodies: 413 before they are read
  /// Largest job spec, bytes: a spec is stored in the job's row and read by every list, so
  /// long signals belong in datasets (referenced by id). Larger: 413 before it is read.
  size_t max_spec_bytes = 8u << 20;
  int max_attempts = 3;             ///< of each submitted job
  std::string web_dir;              ///< static web UI ("" = a placeholder page)
  std::function<void()> on_queued;  ///< a job was queued (wake the workers)
  /// A cancel was requested for a running job (tell its worker); record after the change.
  std::function<void(const storage::JobRecord&)> on_cancel_running;
  /// Ids of the live worker processes (GET /metrics: workers busy and idle); may be empty.
  std::function<std::vector<std::string>()> worker_ids;
  /// Server-sent event streams open at once (each holds a request thread); more get 503.
  int max_event_streams = 4;
  /// How often the running jobs are looked at for events, s.
  double event_poll_seconds = 0.25;
  /// Host header names (without port, lowercase) the server answers; empty = any. `serve`
  /// sets it on every server (loopback names, its listen address and --allow-host names), so
  /// that a web page whose name was rebound to the server's address gets 403, reads included.
  std::vector<std::string> allowed_hosts;
  /// Also answer any IP literal Host (192.0.2.7, [2001:db8::1]): `serve` sets it on a server
  /// with a token, reached by the addresses of a machine it cannot list. A rebound page's Host
  /// is a DNS name, never a literal.
  bool allow_ip_hosts = false;
  /// The jointlab binary that reads MAT uploads in child processes (`jointlab mat-import`;
  /// `serve` sets its own, resolved at start); "" = in this process (the api room's tests).
  std::string mat_import_exe;
  /// Wall-clock limit of one MAT import, s: past it the child is killed and the upload is
  /// refused (400 invalid_dataset, "time").
  double mat_import_seconds = 15;
  /// Address space one MAT import may add to its child, MiB (RLIMIT_AS); 0 = twice the largest
  /// variable read (1 GiB) plus twice the largest body plus 256 MiB.
  size_t mat_import_memory_mb = 0;
  /// MAT imports at once; more get 503 with Retry-After.
  int max_mat_imports = 2;

  /// Every field in range; the status names the first that is not.
  Status Validate() const;
};

/// One route: method, path pattern ("/api/v1/jobs/{id}"), what it does, for the OpenAPI
/// document and the router.
struct RouteInfo {
  std::string method;              ///< GET, POST or DELETE (GET routes answer HEAD too)
  std::string pattern;             ///< literal segments and {param} (or {param}.ext) segments
  std::string operation_id;        ///< OpenAPI operationId
  std::string summary;             ///< one line
  std::vector<std::string> query;  ///< accepted query parameters
  bool body = false;               ///< takes a request body
  bool write = false;              ///< needs the bearer token when one is configured
};

/// The API. Thread-safe after Install (handlers run on many threads, each with its own store
/// connection from a pool).
class Api {
 public:
  /// Validates the options and opens one store connection to check the database.
  static Result<std::unique_ptr<Api>> Create(const ApiOptions& options);
  ~Api();
  Api(const Api&) = delete;
  Api& operator=(const Api&) = delete;

  /// Installs the guard, the routes and the error and exception handlers on `server`.
  void Install(httplib::Server& server);

  /// Ends every event stream and the plot thread (call before stopping the HTTP server, whose
  /// Serve() waits for the requests in flight, streams included). Idempotent.
  void Shutdown();

  /// Draws a plot to PNG on the plot service's rendering thread (for the server's own use: a
  /// study's plots); waits its turn. kUnavailable once shut down.
  Result<std::vector<uint8_t>> DrawPlot(const render::PlotSpec& spec);

  /// Announces jobs the server queued itself (a study's children) on the event streams, as
  /// job_created, reading what a summary needs with `store` (the caller's, on its thread).
  void AnnounceQueued(const std::vector<storage::JobRecord>& jobs, storage::Store& store);

  /// The route table.
  static const std::vector<RouteInfo>& Routes();

  /// The lane of a request (for GuardedServer::SetLaneClassifier): the event stream is a
  /// stream, /healthz and /metrics are probes, everything else general.
  static RequestLane LaneOf(std::string_view method, std::string_view path);

  struct Impl;  ///< defined in api_impl.h (internal to the api room)

 private:
  explicit Api(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

/// The OpenAPI 3 document of every route and schema (GET /api/v1/openapi.json).
nlohmann::json OpenApiDocument();

/// True for 127.0.0.0/8, ::1 and "localhost".
bool IsLoopbackHost(const std::string& host);

/// Constant-time comparison of a presented token with the expected one.
bool SameToken(const std::string& presented, const std::string& expected);

}  // namespace jointlab::api
