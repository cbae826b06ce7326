// The OpenAPI document's component schemas: the job spec generated from the spec parser's own
// defaults and ranges (so that it cannot drift from what POST /api/v1/jobs accepts), the job
// document, studies, datasets, errors. openapi.cpp adds the paths.
#include <algorithm>
#include <set>

#include "errors.h"
#include "metric_catalogue.h"
#include "openapi_schemas.h"
#include "spec.h"
#include "spec_runner.h"

namespace jointlab::api {

using nlohmann::json;

json Ref(const std::string& name) {
  return {{"$ref", "#/components/schemas/" + name}};
}

namespace {

json Nullable(json s) {
  // OpenAPI 3.0: a $ref takes no siblings, so a nullable reference is an allOf of one.
  if (s.contains("$ref"))
    return {{"type", "object"}, {"allOf", json::array({s})}, {"nullable", true}};
  s["nullable"] = true;
  return s;
}

// A schema that describes `v` and every field under it, with v's values as defaults.
json SchemaOf(const json& v) {
  switch (v.type()) {
    case json::value_t::object: {
      json props = json::object();
      for (auto it = v.begin(); it != v.end(); ++it) props[it.key()] = SchemaOf(it.value());
      return {{"type", "object"}, {"additionalProperties", false}, {"properties", props}};
    }
    case json::value_t::array:
      return {{"type", "array"}, {"items", v.empty() ? json::object() : SchemaOf(v[0])}};
    case json::value_t::number_integer:
    case json::value_t::number_unsigned:
      return {{"type", "integer"}, {"default", v}};
    case json::value_t::number_float:
      return {{"type", "number"}, {"default", v}};
    case json::value_t::boolean:
      return {{"type", "boolean"}, {"default", v}};
    case json::value_t::string:
      return {{"type", "string"}, {"default", v}};
    default:
      return json::object();
  }
}

// Merges schema b's properties into a (both object schemas); enums of one field in several
// job types are joined.
void MergeInto(json& a, const json& b) {
  if (a.is_object() && b.is_object() && a.contains("enum") && b.contains("enum"))
    for (const json& v : b["enum"])
      if (std::find(a["enum"].begin(), a["enum"].end(), v) == a["enum"].end())
        a["enum"].push_back(v);
  if (!a.is_object() || !b.is_object() || !a.contains("properties") || !b.contains("properties"))
    return;
  for (auto it = b["properties"].begin(); it != b["properties"].end(); ++it) {
    if (!a["properties"].contains(it.key()))
      a["properties"][it.key()] = it.value();
    else
      MergeInto(a["properties"][it.key()], it.value());
  }
}

// Adds the parser's constraints (server::JobSpecConstraints) to a schema made from defaults.
void Constrain(json& schema, const json& constraints) {
  if (!constraints.is_object()) return;
  json* target = &schema;
  if (schema.value("type", "") == "array" && schema.contains("items")) target = &schema["items"];
  for (auto it = constraints.begin(); it != constraints.end(); ++it) {
    if (it.key() == "properties") {
      if (!target->contains("properties")) continue;
      for (auto f = it.value().begin(); f != it.value().end(); ++f)
        if ((*target)["properties"].contains(f.key()))
          Constrain((*target)["properties"][f.key()], f.value());
    } else if (it.key() == "items" && schema.contains("items")) {
      for (auto k = it.value().begin(); k != it.value().end(); ++k)
        schema["items"][k.key()] = k.value();
    } else {
      schema[it.key()] = it.value();
    }
  }
}

// The schema of one job type's spec: types and defaults from its filled-in defaults, ranges and
// names from the parser.
json TypeSchema(const char* type) {
  json doc = {{"type", type}};
  if (std::string(type) == "train_controller") doc["model"] = "MODEL_ID";
  auto spec = server::ParseJobSpec(doc);
  if (!spec.ok()) return json::object();
  json s = SchemaOf(server::JobSpecToJson(*spec));
  Constrain(s, json{{"properties", server::JobSpecConstraints(*spec)}});
  return s;
}

json ReferenceSchema() {
  json kinds = {"sine", "multisine", "chirp", "random", "samples", "dataset"};
  return {
      {"type", "object"},
      {"description",
       "The reference r(t) for the arm angle. Fields by kind: sine (amplitude_deg, frequency_hz, "
       "phase_deg), multisine (components: [{amplitude_deg, frequency_hz, phase_deg}]), chirp "
       "(amplitude_deg, f0_hz, f1_hz), random (amplitude_deg, bandwidth_hz, tones, seed, fade_in), "
       "samples (dt, values in rad), dataset (id: a dataset id or JOBID/TRAJECTORY; column r, "
       "else u). All but samples/dataset take duration (s); all but dataset take offset_deg."},
      {"properties",
       {{"kind", {{"type", "string"}, {"enum", kinds}, {"default", "sine"}}},
        {"duration", {{"type", "number"}, {"default", 3.5}}},
        {"offset_deg", {{"type", "number"}, {"default", 0.0}}},
        {"amplitude_deg", {{"type", "number"}, {"default", 0.52}}},
        {"frequency_hz", {{"type", "number"}, {"default", 1.0}}},
        {"phase_deg", {{"type", "number"}, {"default", 0.0}}},
        {"components",
         {{"type", "array"},
          {"items",
           {{"type", "object"},
            {"properties",
             {{"amplitude_deg", {{"type", "number"}}},
              {"frequency_hz", {{"type", "number"}}},
              {"phase_deg", {{"type", "number"}}}}}}}}},
        {"f0_hz", {{"type", "number"}}},
        {"f1_hz", {{"type", "number"}}},
        {"bandwidth_hz", {{"type", "number"}}},
        {"tones", {{"type", "integer"}}},
        {"seed", {{"type", "integer"}}},
        {"fade_in", {{"type", "number"}}},
        {"dt", {{"type", "number"}}},
        {"values", {{"type", "array"}, {"items", {{"type", "number"}}}}},
        {"id", {{"type", "string"}}}}}};
}

json JobSpecSchema() {
  json s = TypeSchema("experiment");
  for (const char* t : {"simulate", "identify", "train_controller"}) MergeInto(s, TypeSchema(t));
  json& p = s["properties"];
  p["type"] = {{"type", "string"},
               {"enum", {"simulate", "identify", "train_controller", "experiment"}},
               {"default", "experiment"}};
  p["reference"] = ReferenceSchema();
  p["thresholds"] = {
      {"type", "object"},
      {"description", "metric name: limit; errors are maxima, accuracy/fit/improvement minima"},
      {"additionalProperties", {{"type", "number"}}}};
  p["data"] = {
      {"type", "object"},
      {"description",
       "identify: where (u, y) come from: plant (from, to: a window of the plant run on the "
       "reference), samples (dt, u, y in rad) or dataset (id: a dataset id or JOBID/TRAJECTORY "
       "with columns u and y)"},
      {"properties",
       {{"kind",
         {{"type", "string"}, {"enum", {"plant", "samples", "dataset"}}, {"default", "plant"}}},
        {"from", {{"type", "number"}}},
        {"to", {{"type", "number"}}},
        {"dt", {{"type", "number"}}},
        {"u", {{"type", "array"}, {"items", {{"type", "number"}}}}},
        {"y", {{"type", "array"}, {"items", {{"type", "number"}}}}},
        {"id", {{"type", "string"}}}}}};
  p["validation"] = {{"type", "object"},
                     {"description",
                      "identify: data the model was not fitted to: reference (another "
                      "reference through the plant) or samples (dt, u, y)"},
                     {"properties",
                      {{"kind", {{"type", "string"}, {"enum", {"reference", "samples"}}}},
                       {"reference", ReferenceSchema()},
                       {"dt", {{"type", "number"}}},
                       {"u", {{"type", "array"}, {"items", {{"type", "number"}}}}},
                       {"y", {{"type", "array"}, {"items", {{"type", "number"}}}}}}}};
  p["controller"]["description"] =
      "train_controller and experiment: the controller network's options; simulate: a controller "
      "model id (string)";
  p["model"] = {{"type", "string"},
                {"description", "train_controller: the id of a trained RKNN model"}};
  p["apply_from"] = {{"type", "number"},
                     {"description", "simulate: controller on and metrics from here, s"}};
  if (p.contains("plant") && p["plant"].contains("properties"))
    p["plant"]["properties"]["load_torque"] = {
        {"type", "object"},
        {"properties",
         {{"kind", {{"type", "string"}, {"enum", {"samples"}}}},
          {"dt", {{"type", "number"}}},
          {"values", {{"type", "array"}, {"items", {{"type", "number"}}}}}}}};
  s["description"] =
      "A job spec. Every section and field has a default (the paper scenario); unknown fields, "
      "wrong types, NaN, infinities and out-of-range values are errors naming the field's path. "
      "The defaults shown are those of an experiment job.";
  return s;
}

// The component schemas, in four groups (each a table of shapes, long on purpose: one entry
// per schema, as the document shows them).
void AddErrorSchema(json& s) {
  size_t n = 0;
  const CodeInfo* all = AllCodes(&n);
  json code_enum = json::array();
  for (size_t i = 0; i < n; ++i) code_enum.push_back(all[i].code);
  const json str = {{"type", "string"}};
  s["Error"] = {
      {"type", "object"},
      {"required", {"error"}},
      {"properties",
       {{"error",
         {{"type", "object"},
          {"required", {"code", "message", "field"}},
          {"properties",
           {{"code", {{"type", "string"}, {"enum", code_enum}}},
            {"message", str},
            {"field", Nullable(str)},
            {"line", {{"type", "integer"}, {"description", "CSV uploads: 1-based line"}}},
            {"column",
             {{"type", "integer"}, {"description", "CSV uploads: 1-based column"}}}}}}}}}};
}

// Job specs, jobs, their summaries, progress and lists.
void AddJobSchemas(json& s) {
  const json num = {{"type", "number"}};
  const json str = {{"type", "string"}};
  const json time = Nullable({{"type", "number"}, {"description", "unix seconds"}});
  s["JobSpec"] = JobSpecSchema();
  s["Progress"] = {
      {"type", "object"},
      {"properties",
       {{"phase", str},
        {"iteration", {{"type", "integer"}}},
        {"objective", Nullable(num)},
        {"updated_at", num},
        {"total",
         {{"type", "integer"}, {"description", "iterations of this phase (running jobs)"}}},
        {"fraction", Nullable({{"type", "number"},
                               {"minimum", 0},
                               {"maximum", 1},
                               {"description",
                                "share of the whole job done (running jobs; null when it "
                                "cannot be known, e.g. a simulation)"}})}}}};
  s["JobError"] = {
      {"type", "object"},
      {"properties",
       {{"code",
         {{"type", "string"},
          {"description",
           "invalid_argument (a bad spec or stored input; see field), cancelled, internal, "
           "worker_lost (its workers died max_attempts times), deadline_exceeded (it ran past "
           "serve --max-job-seconds), ..."}}},
        {"message", str},
        {"field", str}}}};
  json summary_props = {
      {"id", str},
      {"name", str},
      {"type",
       {{"type", "string"},
        {"enum", {"simulate", "identify", "train_controller", "experiment", "study"}}}},
      {"parent_id", Nullable({{"type", "string"}, {"description", "the study that queued it"}})},
      {"status",
       {{"type", "string"}, {"enum", {"queued", "running", "succeeded", "failed", "cancelled"}}}},
      {"attempt", {{"type", "integer"}}},
      {"max_attempts", {{"type", "integer"}}},
      {"cancel_requested", {{"type", "boolean"}}},
      {"cancel_outcome",
       Nullable({{"type", "string"},
                 {"enum", {"pending", "honoured", "too_late"}},
                 {"description",
                  "after a cancel request: pending (the worker stops at its next check), "
                  "honoured (cancelled), too_late (the job ended first and keeps its result); "
                  "null without a request"}})},
      {"progress", Nullable(Ref("Progress"))},
      {"worker", Nullable({{"type", "string"},
                           {"description", "the worker of the current (or last) attempt"}})},
      {"created_at", time},
      {"started_at", time},
      {"finished_at", time},
      {"error", Nullable(Ref("JobError"))},
      {"note", {{"type", "string"}, {"description", "why an earlier attempt was lost"}}},
      {"links", {{"type", "object"}, {"additionalProperties", str}}}};
  json list_props = summary_props;
  list_props["key_metrics"] = {
      {"type", "object"},
      {"description",
       "succeeded jobs: those of rknn_accuracy, tracking_settled_max_error_deg, "
       "tracking_settled_rmse_deg, improvement, tracking_max_error_deg, tracking_rmse_deg the "
       "job has"},
      {"additionalProperties", Nullable(num)}};
  list_props["model_verdict"] = {
      {"type", "string"},
      {"enum", {"", "ok", "worse_than_linear", "worse_than_nothing", "not_finite"}},
      {"description",
       "succeeded identify jobs: the model's RMSE (validation, else fitted) against the linear "
       "model and y = u, as its warnings judge it; empty for other jobs"}};
  list_props["metrics"] = {
      {"type", "object"},
      {"description",
       "succeeded jobs, with ?metrics= on the list: those of the named metrics the job has"},
      {"additionalProperties", Nullable(num)}};
  list_props["thresholds_passed"] =
      Nullable({{"type", "boolean"},
                {"description", "succeeded jobs: every threshold met (null: no thresholds)"}});
  s["JobSummary"] = {{"type", "object"}, {"properties", list_props}};
  json job_props = summary_props;
  job_props["plots"] = {{"type", "array"},
                        {"description", "the standard plots drawn when the job succeeded"},
                        {"items",
                         {{"type", "object"},
                          {"properties",
                           {{"name", str},
                            {"title", str},
                            {"width", {{"type", "integer"}}},
                            {"height", {{"type", "integer"}}},
                            {"link", str}}}}}};
  job_props["spec"] = Ref("JobSpec");
  job_props["metrics"] = {{"type", "object"}, {"additionalProperties", Nullable(num)}};
  job_props["trajectories"] = {{"type", "array"}, {"items", Ref("TrajectoryInfo")}};
  job_props["models"] = {
      {"type", "array"},
      {"items", {{"type", "object"}, {"properties", {{"id", str}, {"kind", str}}}}}};
  job_props["thresholds"] = {{"type", "object"},
                             {"additionalProperties",
                              {{"type", "object"},
                               {"properties",
                                {{"limit", num},
                                 {"value", Nullable(num)},
                                 {"passed", {{"type", "boolean"}}},
                                 {"kind", {{"type", "string"}, {"enum", {"max", "min"}}}}}}}}};
  job_props["timing"] = {{"type", "object"}, {"additionalProperties", num}};
  job_props["versions"] = {{"type", "object"}, {"additionalProperties", str}};
  job_props["reports"] = {{"type", "object"}, {"description", "optimiser reports by phase"}};
  job_props["study"] = Ref("StudyResult");
  job_props["progress_history"] = {
      {"type", "array"},
      {"description",
       "a cancelled or failed job: the objectives its optimisers had reported, per phase and "
       "stage (at most 1000 points each, thinned evenly over a long run)"},
      {"items",
       {{"type", "object"},
        {"properties",
         {{"phase", str},
          {"stage", str},
          {"iteration", {{"type", "array"}, {"items", {{"type", "integer"}}}}},
          {"objective", {{"type", "array"}, {"items", num}}}}}}}};
  s["Job"] = {{"type", "object"},
              {"description",
               "The job document: the job's own fields and, once it is done, every field of its "
               "result document (interface.md)."},
              {"properties", job_props}};
  s["JobList"] = {{"type", "object"},
                  {"properties",
                   {{"jobs", {{"type", "array"}, {"items", Ref("JobSummary")}}},
                    {"next_cursor", Nullable({{"type", "string"},
                                              {"description", "opaque; pass as ?cursor="}})}}}};
}

// A study: what is submitted, and the "study" object of its job document.
void AddStudySchemas(json& s) {
  const json num = {{"type", "number"}};
  const json str = {{"type", "string"}};
  const json interval = {{"type", "array"}, {"items", num}, {"minItems", 2}, {"maxItems", 2}};
  const json range = {{"type", "array"}, {"items", num}, {"minItems", 2}, {"maxItems", 2}};
  json domain = {
      {"description",
       "a list of values; or one of {values}, {range: [lo, hi], count, log, integer}, "
       "{uniform: [lo, hi]}, {log_uniform: [lo, hi]}, {int: [lo, hi]}, {choice: [...]} (the "
       "distributions are for the random and bayesian methods)"},
      {"oneOf",
       {{{"type", "array"}, {"minItems", 1}, {"maxItems", 1000}},
        {{"type", "object"},
         {"properties",
          {{"values", {{"type", "array"}}},
           {"range", range},
           {"count", {{"type", "integer"}, {"minimum", 2}, {"maximum", 1000}}},
           {"log", {{"type", "boolean"}}},
           {"integer", {{"type", "boolean"}}},
           {"uniform", range},
           {"log_uniform", range},
           {"int", range},
           {"choice", {{"type", "array"}}}}},
         {"additionalProperties", false}}}}};
  s["StudySpec"] = {
      {"type", "object"},
      {"description",
       "A sweep of a base job spec: every configuration (a value per parameter) runs once per "
       "seed as a child job (parent = the study). Validation names the path of a bad "
       "parameter before anything is queued."},
      {"required", {"type", "base", "objective"}},
      {"additionalProperties", false},
      {"properties",
       {{"type", {{"type", "string"}, {"enum", {"study"}}}},
        {"name", {{"type", "string"}, {"maxLength", 200}}},
        {"base", Ref("JobSpec")},
        {"parameters",
         {{"type", "object"},
          {"description", "spec path (\"rknn.hidden.f\", \"data[1].from\") -> its values"},
          {"maxProperties", 16},
          {"additionalProperties", domain}}},
        {"seeds",
         {{"description",
           "a count N (seeds 1..N) or a list; each sets every seed field of the base"},
          {"oneOf",
           {{{"type", "integer"}, {"minimum", 1}, {"maximum", 1000}},
            {{"type", "array"}, {"items", {{"type", "integer"}, {"minimum", 0}}}}}}}},
        {"method",
         {{"type", "string"}, {"enum", {"grid", "random", "bayesian"}}, {"default", "grid"}}},
        {"budget",
         {{"type", "integer"},
          {"minimum", 1},
          {"description", "random, bayesian: configurations (bayesian: at most 500)"}}},
        {"initial",
         {{"type", "integer"},
          {"minimum", 1},
          {"description",
           "bayesian: random configurations first (default max(3, 2 x parameters))"}}},
        {"batch",
         {{"type", "integer"},
          {"minimum", 1},
          {"maximum", 64},
          {"default", 1},
          {"description", "bayesian: configurations proposed at a time"}}},
        {"seed", {{"type", "integer"}, {"minimum", 0}, {"description", "the sampler's seed"}}},
        {"objective",
         {{"type", "object"},
          {"required", {"metric"}},
          {"properties",
           {{"metric", str}, {"goal", {{"type", "string"}, {"enum", {"min", "max"}}}}}}}},
        {"constraints",
         {{"type", "object"},
          {"description",
           "metric -> limit the best configuration's mean must meet (as thresholds)"},
          {"additionalProperties", num}}},
        {"max_jobs",
         {{"type", "integer"}, {"minimum", 1}, {"maximum", 100000}, {"default", 500}}}}}};
  const json stats = {{"type", "object"},
                      {"properties",
                       {{"mean", Nullable(num)},
                        {"std", Nullable({{"type", "number"}, {"description", "with n - 1"}})},
                        {"min", Nullable(num)},
                        {"max", Nullable(num)},
                        {"n", {{"type", "integer"}}}}}};
  s["StudyResult"] = {
      {"type", "object"},
      {"description", "A finished study's results (the job document's `study`)"},
      {"properties",
       {{"method", str},
        {"objective", {{"type", "object"}}},
        {"parameters", {{"type", "array"}, {"items", str}}},
        {"seeds", {{"type", "array"}, {"items", {{"type", "integer"}}}}},
        {"configurations",
         {{"type", "array"},
          {"items",
           {{"type", "object"},
            {"properties",
             {{"index", {{"type", "integer"}}},
              {"parameters", {{"type", "object"}, {"description", "path -> value"}}},
              {"jobs", {{"type", "array"}, {"items", str}}},
              {"seeds", {{"type", "array"}, {"items", {{"type", "integer"}}}}},
              {"status", {{"type", "string"}, {"enum", {"pending", "ended"}}}},
              {"failed", {{"type", "integer"}}},
              {"errors", {{"type", "array"}, {"items", {{"type", "object"}}}}},
              {"metrics", {{"type", "object"}, {"additionalProperties", stats}}},
              {"objective",
               Nullable({{"type", "object"},
                         {"properties",
                          {{"mean", Nullable(num)},
                           {"std", Nullable(num)},
                           {"n", {{"type", "integer"}}},
                           {"ci95",
                            {{"type", "array"},
                             {"items", Nullable(num)},
                             {"description", "95 % interval of the mean (t distribution)"}}},
                           {"values", {{"type", "array"}, {"items", Nullable(num)}}}}}})},
              {"feasible", {{"type", "boolean"}}}}}}}}},
        {"ranking",
         {{"type", "array"},
          {"items", {{"type", "integer"}}},
          {"description", "configuration indices, best first by the objective's mean"}}},
        {"best",
         Nullable({{"type", "object"},
                   {"properties",
                    {{"configuration", {{"type", "integer"}}}, {"spec", Ref("JobSpec")}}}})},
        {"constraints", {{"type", "object"}}},
        {"counts", {{"type", "object"}, {"additionalProperties", {{"type", "integer"}}}}}}}};
  (void)interval;
}

// A job's trajectories and models.
void AddPartSchemas(json& s) {
  const json num = {{"type", "number"}};
  const json str = {{"type", "string"}};
  const json time = Nullable({{"type", "number"}, {"description", "unix seconds"}});
  s["TrajectoryInfo"] = {{"type", "object"},
                         {"properties",
                          {{"name", str},
                           {"dt", num},
                           {"columns", {{"type", "array"}, {"items", str}}},
                           {"samples", {{"type", "integer"}}},
                           {"links", {{"type", "object"}, {"additionalProperties", str}}}}}};
  s["TrajectoryList"] = {
      {"type", "object"},
      {"properties",
       {{"job_id", str}, {"trajectories", {{"type", "array"}, {"items", Ref("TrajectoryInfo")}}}}}};
  s["ArrayData"] = {
      {"type", "object"},
      {"description", "Column-major data: data[c] is the column named columns[c]. SI units."},
      {"properties",
       {{"job_id", str},
        {"id", str},
        {"name", str},
        {"dt", num},
        {"columns", {{"type", "array"}, {"items", str}}},
        {"rows", {{"type", "integer"}}},
        {"data", {{"type", "array"}, {"items", {{"type", "array"}, {"items", Nullable(num)}}}}}}}};
  s["Model"] = {{"type", "object"},
                {"properties",
                 {{"id", str},
                  {"job_id", str},
                  {"kind",
                   {{"type", "string"},
                    {"enum", {"rknn", "linear_rknn", "controller"}},
                    {"description",
                     "rknn (the paper's network), linear_rknn (a linear output-error model with "
                     "a neural correction: structure.linear holds it), or controller"}}},
                  {"structure", {{"type", "object"}}},
                  {"scaling", {{"type", "object"}}},
                  {"weights", {{"type", "array"}, {"items", num}}},
                  {"created_at", time},
                  {"links", {{"type", "object"}, {"additionalProperties", str}}}}}};
  s["ModelList"] = {
      {"type", "object"},
      {"properties", {{"job_id", str}, {"models", {{"type", "array"}, {"items", Ref("Model")}}}}}};
}

// Datasets, deletions and health.
void AddDatasetSchemas(json& s) {
  const json num = {{"type", "number"}};
  const json str = {{"type", "string"}};
  const json time = Nullable({{"type", "number"}, {"description", "unix seconds"}});
  const json unit = {{"type", "string"},
                     {"enum", {"rad", "deg", "m", "mm"}},
                     {"description", "of u and y (and every column but t)"}};
  s["DatasetInfo"] = {{"type", "object"},
                      {"properties",
                       {{"id", str},
                        {"name", str},
                        {"unit", unit},
                        {"dt", num},
                        {"columns", {{"type", "array"}, {"items", str}}},
                        {"rows", {{"type", "integer"}}},
                        {"created_at", time},
                        {"links", {{"type", "object"}, {"additionalProperties", str}}}}}};
  s["DatasetSignals"] = {
      {"type", "object"},
      {"properties",
       {{"id", str},
        {"name", str},
        {"dt", num},
        {"rows", {{"type", "integer"}}},
        {"signals",
         {{"type", "array"},
          {"items",
           {{"type", "object"},
            {"properties",
             {{"name", str},
              {"unit", Nullable({{"type", "string"},
                                 {"description",
                                  "s for t, the dataset's unit for u and y, null for a column "
                                  "whose unit is not known"}})},
              {"min", num},
              {"max", num},
              {"mean", num},
              {"rms", num}}}}}}},
        {"links", {{"type", "object"}, {"additionalProperties", str}}}}}};
  s["MatListing"] = {
      {"type", "object"},
      {"required", {"format", "variables", "total", "truncated"}},
      {"properties",
       {{"format", {{"type", "string"}, {"enum", {"MAT 4", "MAT 5", "MAT 7.3", "MAT"}}}},
        {"variables",
         {{"type", "array"},
          {"maxItems", 1000},
          {"items",
           {{"type", "object"},
            {"required", {"path", "class", "shape", "numeric"}},
            {"properties",
             {{"path",
               {{"type", "string"},
                {"description", "as t, u, y and keep name it (a row of a matrix: path[2,:])"},
                {"example", "rec.act_pos_se_deg"}}},
              {"class", {{"type", "string"}, {"example", "double"}}},
              {"shape",
               {{"type", "array"},
                {"items", {{"type", "integer"}, {"minimum", 0}}},
                {"description", "rows first, as MATLAB's size()"}}},
              {"numeric",
               {{"type", "boolean"},
                {"description",
                 "real, full, numeric and 2-D: a signal can be read from it (a matrix by a "
                 "row or column index)"}}}}}}}}},
        {"total", {{"type", "integer"}, {"description", "entries found"}}},
        {"truncated", {{"type", "boolean"}, {"description", "more than 1000 entries"}}}}}};
  s["DatasetList"] = {
      {"type", "object"},
      {"properties", {{"datasets", {{"type", "array"}, {"items", Ref("DatasetInfo")}}}}}};
  s["DatasetUpload"] = {
      {"description",
       "Either columns and data (data[c] is column c) or one array per column by name (u, y, t, "
       "r...). dt "
       "may be left out when a t column gives it (uniform spacing is checked)."},
      {"anyOf",
       {{{"type", "object"},
         {"required", {"columns", "data"}},
         {"properties",
          {{"name", str},
           {"unit", unit},
           {"dt", num},
           {"columns", {{"type", "array"}, {"items", str}}},
           {"data", {{"type", "array"}, {"items", {{"type", "array"}, {"items", num}}}}}}}},
        {{"type", "object"},
         {"properties", {{"name", str}, {"unit", unit}, {"dt", num}}},
         {"additionalProperties", {{"type", "array"}, {"items", num}}}}}}};
  s["Deletion"] = {
      {"type", "object"},
      {"properties",
       {{"deleted",
         {{"type", "object"},
          {"properties",
           {{"jobs",
             {{"type", "array"},
              {"items", str},
              {"description", "deleted jobs with their results, newest first"}}},
            {"datasets", {{"type", "array"}, {"items", str}}}}}}},
        {"freed_bytes",
         {{"type", "integer"},
          {"description",
           "bytes of the database pages the deletion freed: given back to the file system "
           "(incremental vacuum) or reused by what was written meanwhile; 0 on PostgreSQL"}}}}}};
  s["Health"] = {{"type", "object"}, {"properties", {{"status", str}, {"version", str}}}};
}

}  // namespace

json Schemas() {
  json s;
  AddErrorSchema(s);
  AddJobSchemas(s);
  AddStudySchemas(s);
  AddPartSchemas(s);
  AddDatasetSchemas(s);
  return s;
}

}  // namespace jointlab::api
