// The OpenAPI 3 document: paths from the route table, their parameters and answers; the
// component schemas come from openapi_schemas.cpp.
#include <algorithm>
#include <set>

#include "api.h"
#include "errors.h"
#include "metric_catalogue.h"
#include "openapi_schemas.h"
#include "spec.h"
#include "spec_runner.h"

namespace jointlab::api {
namespace {

using nlohmann::json;

json ErrorResponse(const char* what) {
  return {{"description", what}, {"content", {{"application/json", {{"schema", Ref("Error")}}}}}};
}

json JsonResponse(const char* what, const std::string& schema) {
  return {{"description", what}, {"content", {{"application/json", {{"schema", Ref(schema)}}}}}};
}

// The parameters of a route's path ({id}, {name}), in pattern order.
json PathParameters(const RouteInfo& r) {
  json params = json::array();
  // Path parameters, in pattern order.
  size_t p = 0;
  while ((p = r.pattern.find('{', p)) != std::string::npos) {
    const size_t e = r.pattern.find('}', p);
    const std::string name = r.pattern.substr(p + 1, e - p - 1);
    params.push_back(
        {{"name", name},
         {"in", "path"},
         {"required", true},
         {"schema", name == "id" ? json{{"type", "string"}, {"pattern", "^[0-9a-z]{1,64}$"}}
                                 : json{{"type", "string"},
                                        {"pattern", "^[A-Za-z0-9_][A-Za-z0-9_.-]{0,99}$"}}}});
    p = e;
  }
  return params;
}

// The schema and description of a query parameter (`op_id` is the operation it belongs to).
json QueryParameter(const std::string& q, const std::string& op_id) {
  // A signal's path in a MAT file (matfile/mat_path.h): a name, then .field, {i}, a last [i,:]
  // or [:,i]; zero-based.
  const json mat_path = {{"type", "string"},
                         {"maxLength", 1000},
                         {"pattern",
                          "^[A-Za-z_][A-Za-z0-9_]*(\\.[A-Za-z_][A-Za-z0-9_]*|\\{[0-9]+\\})*"
                          "(\\[([0-9]+,:|:,[0-9]+)\\])?$"},
                         {"example", "rec.ref_pos_deg[2,:]"}};
  const std::map<std::string, json> query_schemas = {
      {"status",
       {{"type", "string"}, {"enum", {"queued", "running", "succeeded", "failed", "cancelled"}}}},
      {"type",
       {{"type", "string"},
        {"enum", {"simulate", "identify", "train_controller", "experiment", "study"}}}},
      {"name", {{"type", "string"}, {"maxLength", 200}}},
      {"parent", {{"type", "string"}, {"pattern", "^[0-9A-Za-z]{1,64}$"}}},
      {"limit", {{"type", "integer"}, {"minimum", 1}, {"maximum", 1000}, {"default", 50}}},
      {"cursor", {{"type", "string"}}},
      {"sort",
       {{"type", "string"}, {"pattern", "^[A-Za-z0-9_]{1,128}$"}, {"default", "created_at"}}},
      {"order", {{"type", "string"}, {"enum", {"asc", "desc"}}, {"default", "desc"}}},
      {"filter", {{"type", "string"}, {"maxLength", 2000}}},
      {"format", op_id == "exportModel"
                     ? json{{"type", "string"}, {"enum", {"onnx", "c"}}, {"default", "onnx"}}
                 : op_id == "createDataset"
                     ? json{{"type", "string"}, {"enum", {"csv", "json", "mat"}}}
                     : json{{"type", "string"}, {"enum", {"json", "csv"}}, {"default", "json"}}},
      {"t", mat_path},
      {"u", mat_path},
      {"y", mat_path},
      {"u_unit", {{"type", "string"}, {"enum", {"rad", "deg", "m", "mm"}}}},
      {"y_unit", {{"type", "string"}, {"enum", {"rad", "deg", "m", "mm"}}}},
      {"keep", {{"type", "string"}}},
      {"precision",
       {{"type", "string"},
        {"enum", {"double", "float", "float64", "float32"}},
        {"default", "double"}}},
      {"period", {{"type", "number"}, {"minimum", 0}, {"exclusiveMinimum", true}}},
      {"file", {{"type", "string"}, {"maxLength", 100}}},
      {"prefix", {{"type", "string"}, {"pattern", "^[a-z][a-z0-9_]{0,31}$"}}},
      {"dt", {{"type", "number"}, {"minimum", 0}, {"exclusiveMinimum", true}}},
      {"unit", {{"type", "string"}, {"enum", {"rad", "deg", "m", "mm"}}, {"default", "rad"}}},
      {"width", {{"type", "integer"}, {"minimum", 200}, {"maximum", 4096}}},
      {"height", {{"type", "integer"}, {"minimum", 200}, {"maximum", 4096}}},
      {"metric", {{"type", "string"}, {"pattern", "^[a-z0-9_]{1,64}$"}}},
      {"job", {{"type", "string"}, {"pattern", "^[0-9a-z]{1,64}$"}}},
      {"cascade", {{"type", "boolean"}, {"default", false}}},
      {"dry_run", {{"type", "boolean"}, {"default", false}}},
      {"metrics", {{"type", "string"}, {"pattern", "^[a-z0-9_]{1,64}(,[a-z0-9_]{1,64}){0,31}$"}}},
  };
  const std::map<std::string, std::string> query_docs = {
      {"status", "only jobs in this status"},
      {"type", "only jobs of this type"},
      {"name", op_id == "createDataset"
                   ? "the dataset's name"
                   : "only jobs whose name contains this (ASCII case ignored)"},
      {"parent",
       "only the children of this job (a study's); none: only jobs that are no study's children"},
      {"limit", "page size"},
      {"cursor", "next_cursor of the previous page (of the same sort)"},
      {"sort",
       "created_at (newest first, the default), a job field (name, type, status: byte order, "
       "ties by id) or a metric name: every job of the store ranked by that metric (ties by "
       "id), jobs without it or with NaN last, a page at a time"},
      {"order",
       "asc or desc (default desc); created_at asc is oldest first; desc on name, type or "
       "status is reverse byte order"},
      {"filter",
       "conditions joined by AND, in MLflow's search syntax: metrics.NAME, params.PATH (the "
       "filled spec, dotted: params.rknn.seed) or attributes.NAME (id, name, type, status, "
       "parent_id, created_at, started_at, finished_at) compared by <, <=, >, >=, =, != or LIKE "
       "(ASCII case ignored) with a number, 'text', \"text\", true or false; e.g. "
       "metrics.tracking_settled_max_error_deg < 0.015 and params.rknn.seed = 3 and "
       "attributes.type = 'experiment'. A refusal names the 1-based position"},
      {"format", op_id == "exportModel"
                     ? "onnx (an ONNX graph, opset 17) or c (C99: a header and a source)"
                 : op_id == "createDataset"
                     ? "the body's format: mat (a MATLAB file: MAT 4, 5 or 7.3; also without "
                       "this when the Content-Type is application/x-matlab-data), csv or json; "
                       "default: from the Content-Type"
                     : "json or csv (with a header row)"},
      {"t",
       "format=mat: the path of the time vector (s) in the file: a variable, then struct "
       "fields (rec.time), cell elements ({2}) and a matrix's row ([2,:]) or column ([:,0]); "
       "every index zero-based. Optional with dt (then t_k = k*dt); when t is given, dt is "
       "the step it must keep"},
      {"u",
       "format=mat: the path of the input signal (as t: qg, rec.ref_pos_deg[2,:], runs{0}.u); "
       "a vector (1xN or Nx1) needs no index, a matrix needs a row or a column"},
      {"y", "format=mat: the path of the output signal (as u)"},
      {"u_unit",
       "format=mat: u's unit in the file when it is not the dataset's (unit): converted on "
       "import, angles rad/deg, lengths m/mm"},
      {"y_unit", "format=mat: y's unit in the file when it is not the dataset's (as u_unit)"},
      {"keep",
       "format=mat: more signals to store beside u and y, comma-separated paths (as u; at most "
       "16), each of u's length and kept as stored (no unit applied), in a column named by its "
       "path (characters a column name cannot hold become _: rec.force[1,:] is rec.force_1)"},
      {"precision", "the exported arithmetic: double (float64) or float (float32)"},
      {"period",
       "a controller's loop period, s (the preview stride is its step / period, a whole "
       "number); default: the period it was applied at. An RKNN runs at its own step"},
      {"file", "only this file of the export (controller.c, model_init.onnx...), not the tar"},
      {"prefix",
       "format=c: name the files and prefix every symbol and macro with this (axis1: axis1.h, "
       "axis1_step, AXIS1_WINDOW), so that several exports link into one program"},
      {"dt", op_id == "createDataset"
                 ? "time step, s, for a CSV without a t column (a MAT file without t)"
                 : "time step, s, for a CSV without a t column"},
      {"unit", "the unit of u and y: rad, deg, m or mm"},
      {"width", "draw the plot this wide (pixels; height defaults to half of it)"},
      {"height", "draw the plot this high (pixels; width defaults to twice it)"},
      {"metric", "show this metric's value (coloured by its threshold) instead of the status"},
      {"job", "only the events of this job"},
      {"metrics",
       "comma-separated metric names: each succeeded job's summary carries those it has in "
       "`metrics` (for a table's chosen columns)"},
      {"cascade",
       "also delete the jobs that refer to it (and theirs), every one finished; without it a "
       "deletion of something referred to is refused with 409 naming the referrers"},
      {"dry_run",
       "delete nothing: answer with every job (id, name, type, status) and dataset (id, name) "
       "the deletion would take, after the same checks"},
  };
  return {{"name", q},
          {"in", "query"},
          {"required", false},
          {"description", query_docs.at(q)},
          {"schema", query_schemas.at(q)}};
}

// Success answers of the server's own routes: health, this document, events, metrics, the UI.
void AddServerResponses(const std::string& id, json& responses) {
  if (id == "health") responses["200"] = JsonResponse("alive", "Health");
  if (id == "specDefaults")
    responses["200"] = {
        {"description",
         "an object with one filled-in JobSpec per job type (simulate, identify, "
         "train_controller, experiment): every field at its default"},
        {"content",
         {{"application/json",
           {{"schema", {{"type", "object"}, {"additionalProperties", Ref("JobSpec")}}}}}}}};
  if (id == "openapi")
    responses["200"] = {{"description", "this document"},
                        {"content", {{"application/json", json::object()}}}};
  if (id == "streamEvents") {
    responses["200"] = {
        {"description",
         "A text/event-stream that stays open. Events (the `event:` field): job_created, "
         "job_updated (started, requeued, cancel requested), job_progress (phase, iteration, "
         "objective, fraction), job_finished; each `data:` is the job's summary (a JobSummary "
         "object, with key_metrics once it succeeded) and each `id:` a sequence number. "
         "`resync` (data {}) says events were missed: fetch afresh. A comment line comes every "
         "second when nothing happens; a stream ends after 10 minutes or when the server stops "
         "(clients reconnect, as EventSource does)."},
        {"content",
         {{"text/event-stream",
           {{"schema", {{"type", "string"}}},
            {"example",
             "event: job_progress\nid: 42\ndata: {\"id\":\"01m9...\",\"status\":\"running\","
             "\"progress\":{\"phase\":\"identify\",\"iteration\":120,\"total\":500,"
             "\"fraction\":0.168,\"objective\":0.0031}}\n\n"}}}}}};
    responses["503"] = ErrorResponse(
        "the server already serves its maximum of event streams (half its request threads): "
        "poll GET /api/v1/jobs instead");
  }
  if (id == "metrics")
    responses["200"] = {
        {"description",
         "Prometheus text format 0.0.4: jointlab_jobs{status,type}, jointlab_queue_depth, "
         "jointlab_workers{state}, jointlab_job_duration_seconds{type} (histogram), "
         "jointlab_http_requests_total{route,method,code}, jointlab_event_streams, "
         "jointlab_build_info{version}"},
        {"content", {{"text/plain", {{"schema", {{"type", "string"}}}}}}}};
  if (id == "webUi")
    responses["200"] = {{"description", "the web UI"},
                        {"content", {{"text/html", json::object()}}}};
}

// Success and conflict answers of the job routes, of a job's parts, and of a dataset's read and
// deletion (which share their shapes).
void AddJobResponses(const std::string& id, json& op, json& responses) {
  if (id == "submitJob") {
    op["requestBody"] = {
        {"required", true},
        {"content",
         {{"application/json", {{"schema", {{"oneOf", {Ref("JobSpec"), Ref("StudySpec")}}}}}}}}};
    responses["202"] = JsonResponse("queued; the Location header names the job", "Job");
  }
  if (id == "listJobs") responses["200"] = JsonResponse("one page, newest first", "JobList");
  if (id == "getJob") responses["200"] = JsonResponse("the job document", "Job");
  if (id == "cancelJob") {
    responses["200"] = JsonResponse("cancelled (it was queued)", "Job");
    responses["202"] =
        JsonResponse("cancel requested; the running job stops at its next iteration", "Job");
    responses["409"] = ErrorResponse("the job has finished");
  }
  if (id == "deleteJob" || id == "deleteDataset") {
    responses["200"] = JsonResponse("deleted, with the space given back", "Deletion");
    responses["409"] = ErrorResponse(
        id == "deleteJob"
            ? "the job is queued or running (cancel it first), or other jobs refer to it "
              "(its children, jobs naming its models): the message names them; field cascade"
            : "jobs refer to the dataset: the message names them; field cascade");
  }
  if (id == "getDatasetSignals")
    responses["200"] = JsonResponse("the dataset's signals, without samples", "DatasetSignals");
  if (id == "listTrajectories")
    responses["200"] = JsonResponse("the trajectories, without data", "TrajectoryList");
  if (id == "getTrajectory" || id == "getDataset") {
    json content = {
        {"application/json", {{"schema", Ref(id == "getDataset" ? "DatasetInfo" : "ArrayData")}}},
        {"text/csv", {{"schema", {{"type", "string"}}}}}};
    if (id == "getDataset")
      content["application/json"]["schema"] = {{"anyOf", {Ref("DatasetInfo"), Ref("ArrayData")}}};
    responses["200"] = {
        {"description", id == "getDataset" ? "metadata; with ?format= its data as well"
                                           : "the trajectory (format=json or csv)"},
        {"content", content}};
  }
  if (id == "listJobModels") responses["200"] = JsonResponse("the models", "ModelList");
  if (id == "getPlot") {
    const json caching = {
        {"ETag", {{"description", "version of the picture"}, {"schema", {{"type", "string"}}}}},
        {"Cache-Control",
         {{"description", "public, max-age=86400: a finished job's plots never change"},
          {"schema", {{"type", "string"}}}}}};
    responses["200"] = {
        {"description",
         "a PNG (8-bit RGB): the stored rendering (1200x600), or with width/height one drawn "
         "at that size on the server's rendering thread"},
        {"headers", caching},
        {"content", {{"image/png", {{"schema", {{"type", "string"}, {"format", "binary"}}}}}}}};
    responses["304"] = {{"description", "If-None-Match matched: the client's copy is current"},
                        {"headers", caching}};
    responses["409"] = ErrorResponse("the job has not succeeded (only a succeeded job has plots)");
  }
  if (id == "getStudyTable") {
    responses["200"] = {{"description",
                         "the study object (format=json, as the job document's `study`) or one "
                         "row per configuration (format=csv: parameters, n, then mean, std, min, "
                         "max of every metric)"},
                        {"content",
                         {{"application/json", {{"schema", Ref("StudyResult")}}},
                          {"text/csv", {{"schema", {{"type", "string"}}}}}}}};
    responses["409"] = ErrorResponse("the study has not ended yet");
  }
  if (id == "getJunit") {
    responses["200"] = {
        {"description",
         "JUnit XML (GitLab, Jenkins): one testsuite; one testcase per threshold with its metric, "
         "limit and value as properties, a <failure> when missed, an <error> when the job "
         "failed or was cancelled; a job without thresholds gets one testcase for itself"},
        {"content", {{"application/xml", {{"schema", {{"type", "string"}}}}}}}};
    responses["409"] = ErrorResponse("the job has not finished yet");
  }
  if (id == "getBadge")
    responses["200"] = {
        {"description",
         "an SVG badge, 20 px high: the status (green succeeded and thresholds met, red failed "
         "or missed, blue running, grey queued, amber cancelled), or `metric` and its value"},
        {"content", {{"image/svg+xml", {{"schema", {{"type", "string"}}}}}}}};
  if (id == "getModel") responses["200"] = JsonResponse("the model", "Model");
  if (id == "exportModel") {
    const json binary = {{"schema", {{"type", "string"}, {"format", "binary"}}}};
    responses["200"] = {
        {"description",
         "a download (Content-Disposition names it): a controller as controller.onnx (input "
         "r_window [batch, N4+1], output u [batch, 1], metadata jointlab.*) or, for C and for "
         "an RKNN (model.onnx the step, model_init.onnx the initial state; model.h/.c) and a "
         "linear_rknn twin (model.onnx the step, model_init.onnx the state after the first "
         "lead samples; model.h/.c), a tar archive of the files; ?file= gives one file"},
        {"headers",
         {{"Content-Disposition",
           {{"description", "attachment; filename=\"controller-ID.onnx\""},
            {"schema", {{"type", "string"}}}}}}},
        {"content",
         {{"application/onnx", binary}, {"application/x-tar", binary}, {"text/x-c", binary}}}};
    responses["409"] = ErrorResponse(
        "the model cannot be exported from its stored form (field), or not in this format "
        "(field format)");
  }
}

// Success answers and bodies of the dataset routes.
void AddDatasetResponses(const std::string& id, json& op, json& responses) {
  if (id == "createDataset") {
    op["requestBody"] = {
        {"required", true},
        {"content",
         {{"text/csv",
           {{"schema",
             {{"type", "string"},
              {"description",
               "a header row of column names (t,u,y ...), then one row per sample; "
               "errors name the line and column"}}}}},
          {"application/json", {{"schema", Ref("DatasetUpload")}}},
          {"application/x-matlab-data",
           {{"schema",
             {{"type", "string"},
              {"format", "binary"},
              {"description",
               "a MATLAB file (MAT 4, 5 or 7.3, compressed or not), with format=mat or this "
               "Content-Type (application/octet-stream with format=mat too): the query's t, u "
               "and y name its signals; real numeric classes (double, single, integers) are "
               "read as double. Refused with 400 invalid_dataset, nothing stored, naming the "
               "signal (field t, u or y), what it found (class and shape) and the file's "
               "variables: a missing name or field, complex, sparse, char, logical, cell or "
               "struct values, a matrix without an index, an index out of range, lengths that "
               "differ, a time that does not increase or is not uniform, NaN or Inf samples "
               "(with the zero-based index), a damaged or truncated file, a body that is not "
               "a MAT file"}}}}}}}};
    responses["201"] = JsonResponse("stored; the Location header names it", "DatasetInfo");
  }
  if (id == "listMatVariables") {
    op["requestBody"] = {
        {"required", true},
        {"content",
         {{"application/x-matlab-data",
           {{"schema",
             {{"type", "string"},
              {"format", "binary"},
              {"description",
               "a MATLAB file (MAT 4, 5 or 7.3; application/octet-stream too); refused with 400 "
               "invalid_dataset when it is not one or is damaged, nothing stored"}}}}}}}};
    responses["200"] = JsonResponse(
        "its variables in the file's order, the fields of 1x1 structs after their struct",
        "MatListing");
  }
  if (id == "listDatasets")
    responses["200"] = JsonResponse("every dataset, newest first", "DatasetList");
}

// The error answers every route of its kind can give.
void AddErrorResponses(const RouteInfo& r, bool has_params, json& responses) {
  if (has_params || r.body) responses["400"] = ErrorResponse("a bad id, query parameter or body");
  if (r.write)
    responses["401"] = ErrorResponse("no or wrong bearer token (when the server has one)");
  if (r.pattern.find('{') != std::string::npos)
    responses["404"] = ErrorResponse("no such job, model, dataset or part");
  if (r.body) {
    responses["411"] = ErrorResponse("no Content-Length, or a chunked body");
    responses["413"] = ErrorResponse("the body is larger than the server's limit");
    responses["415"] = ErrorResponse("a form or multipart body, or a compressed one");
  }
  responses["405"] = ErrorResponse("another method is needed (see Allow)");
  responses["500"] = ErrorResponse("internal error");
  if (!responses.contains("503")) responses["503"] = ErrorResponse("the database is busy; retry");
}

json Operation(const RouteInfo& r) {
  json op = {{"operationId", r.operation_id}, {"summary", r.summary}};
  json params = PathParameters(r);
  for (const std::string& q : r.query) params.push_back(QueryParameter(q, r.operation_id));
  if (!params.empty()) op["parameters"] = params;
  json responses = json::object();
  const std::string id = r.operation_id;
  AddServerResponses(id, responses);
  AddJobResponses(id, op, responses);
  AddDatasetResponses(id, op, responses);
  AddErrorResponses(r, !params.empty(), responses);
  op["responses"] = responses;
  // Writes need the bearer token when the server has one; reads need nothing.
  op["security"] = r.write ? json::array({{{"bearerAuth", json::array()}}}) : json::array();
  return op;
}

}  // namespace

json OpenApiDocument() {
  json paths = json::object();
  for (const RouteInfo& r : Api::Routes()) {
    std::string method = r.method;
    for (char& c : method) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    paths[r.pattern][method] = Operation(r);
  }
  json doc;
  doc["openapi"] = "3.0.3";
  doc["info"] = {
      {"title", "jointlab"},
      {"version", server::Versions().value("jointlab", "0")},
      {"description",
       "Experiment server for neural adaptive control of a robot joint: submit job specs, follow "
       "them, fetch their trajectories and models, upload datasets. Every error is "
       "{\"error\": {\"code\", \"message\", \"field\"}} with a 4xx/5xx status. Write requests "
       "(POST) need `Authorization: Bearer <token>` when the server has a token."}};
  doc["paths"] = paths;
  // The metric catalogue: what every metric a job can report means (thresholds name them).
  json metrics = json::array();
  for (const server::MetricInfo& m : server::MetricCatalogue()) {
    json types = json::array();
    for (server::JobType t : m.types) types.push_back(server::JobTypeName(t));
    metrics.push_back({{"name", m.name},
                       {"unit", m.unit},
                       {"better", server::BetterName(m.better)},
                       {"job_types", types},
                       {"definition", m.definition}});
  }
  doc["x-jointlab-metrics"] = metrics;
  doc["components"] = {
      {"schemas", Schemas()},
      {"securitySchemes", {{"bearerAuth", {{"type", "http"}, {"scheme", "bearer"}}}}}};
  return doc;
}

}  // namespace jointlab::api
