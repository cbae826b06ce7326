#include "spec_runner.h"

#include <cmath>

#include "job_common.h"
#include "jointlab/engine/version.h"

namespace jointlab::server {

using nlohmann::json;

Result<JobOutput> RunJob(const JobSpec& spec, const RunContext& ctx) {
  if (!spec.reference.dataset_id.empty())
    return Status::Invalid("reference.id",
                           "dataset references need the server's store (jointlab serve)");
  switch (spec.type) {
    case JobType::kSimulate:
      return jobs::RunSimulate(spec, ctx);
    case JobType::kIdentify:
      return jobs::RunIdentify(spec, ctx);
    case JobType::kTrainController:
      return jobs::RunTrainController(spec, ctx);
    case JobType::kExperiment:
      return jobs::RunExperimentJob(spec, ctx);
  }
  return Status(StatusCode::kInternal, "unknown job type");
}

std::vector<ThresholdResult> EvaluateThresholds(const JobSpec& spec, const JobOutput& out) {
  std::vector<ThresholdResult> res;
  for (const Threshold& t : spec.thresholds) {
    ThresholdResult r{t, 0.0, false, false};
    for (const auto& [name, value] : out.metrics)
      if (name == t.metric) {
        r.found = true;
        r.value = value;
      }
    // A non-finite figure (a model that output NaN) fails every threshold, either way.
    r.passed =
        r.found && std::isfinite(r.value) && (t.upper ? r.value <= t.limit : r.value >= t.limit);
    res.push_back(r);
  }
  return res;
}

json Versions() {
  const engine::LibraryVersions v = engine::Versions();
  return {{"jointlab", v.jointlab}, {"ipopt", v.ipopt}, {"eigen", v.eigen}};
}

json ResultDocument(const std::string& id, const JobSpec& spec, const JobOutput& out,
                    const std::string& status) {
  json doc;
  doc["id"] = id;
  doc["type"] = JobTypeName(spec.type);
  doc["status"] = status;
  doc["spec"] = JobSpecToJson(spec);
  json metrics = json::object();
  for (const auto& [k, v] : out.metrics) metrics[k] = v;
  doc["metrics"] = metrics;
  json trajs = json::array();
  for (const engine::Trajectory& t : out.trajectories)
    trajs.push_back(
        {{"name", t.name}, {"dt", t.dt}, {"columns", t.columns}, {"samples", t.samples()}});
  doc["trajectories"] = trajs;
  json models = json::array();
  for (const ModelOutput& m : out.models) models.push_back({{"id", m.id}, {"kind", m.kind}});
  doc["models"] = models;
  json th = json::object();
  for (const ThresholdResult& r : EvaluateThresholds(spec, out)) {
    json e = {{"limit", r.threshold.limit},
              {"passed", r.passed},
              {"kind", r.threshold.upper ? "max" : "min"}};
    e["value"] = r.found ? json(r.value) : json(nullptr);
    th[r.threshold.metric] = e;
  }
  doc["thresholds"] = th;
  json timing = json::object();
  for (const auto& [k, v] : out.timing) timing[k] = v;
  doc["timing"] = timing;
  json reports = out.reports;
  if (reports.contains("records")) {
    doc["records"] = reports["records"];  // per record figures (interface.md, measured records)
    reports.erase("records");
  }
  if (reports.contains("warnings")) {
    doc["warnings"] = reports["warnings"];
    reports.erase("warnings");
  }
  if (!reports.empty()) doc["reports"] = reports;
  doc["versions"] = Versions();
  return doc;
}

}  // namespace jointlab::server
