#include "codecs.h"

#include <algorithm>
#include <charconv>
#include <cmath>

#include "http_util.h"
#include "spec.h"

namespace jointlab::api {
namespace {

using nlohmann::json;

json Time(double t) {
  return t > 0 ? json(t) : json(nullptr);
}

// Raw JSON object text we wrote ourselves, or empty when it does not look like one.
bool LooksLikeObject(const std::string& s) {
  return s.size() >= 2 && s.front() == '{' && s.back() == '}';
}

// What the lists read of a job's spec: its digest, or the spec itself for a job stored
// without one.
json DigestOf(const storage::JobRecord& j) {
  if (LooksLikeObject(j.digest_json)) return json::parse(j.digest_json, nullptr, false);
  if (LooksLikeObject(j.spec_json)) return json::parse(j.spec_json, nullptr, false);
  return nullptr;
}

// The iterations of a section of the stored spec ("rknn", "controller"), 0 when unknown.
int IterationsOf(const json& spec, const char* section) {
  if (!spec.is_object() || !spec.contains(section) || !spec[section].is_object()) return 0;
  const json& it = spec[section].value("iterations", json(nullptr));
  return it.is_number_integer() ? it.get<int>() : 0;
}

// The worker's progress report, with the iterations of its phase (`total`) and the fraction of
// the whole job done (`fraction`, 0..1) where the spec tells them: an experiment spends about
// 70 % of its time identifying and 30 % training (paper scenario, measured); a simulation has
// no iterations but the control periods of its plant run (`total` from the worker).
json ProgressOf(const storage::JobRecord& j) {
  if (!LooksLikeObject(j.progress_json)) return nullptr;
  json p = json::parse(j.progress_json, nullptr, false);
  if (!p.is_object()) return nullptr;
  if (j.status != storage::kStatusRunning) return p;
  const json spec = DigestOf(j);
  const std::string phase = p.value("phase", "");
  const json& iter = p.value("iteration", json(nullptr));
  const double it = iter.is_number() ? iter.get<double>() : 0.0;
  int64_t total = 0;
  double from = 0.0, span = 1.0;
  // The worker's own count where it gives one (the controller's stages and starts, the
  // grey-box fit's candidates), else the spec's iterations.
  const int64_t told =
      p.contains("total") && p["total"].is_number_integer() ? p["total"].get<int64_t>() : 0;
  if (phase == "identify") {
    total = told > 0 ? told : IterationsOf(spec, "rknn");
    if (j.type == "experiment") span = 0.7;
  } else if (phase == "controller") {
    total = told > 0 ? told : IterationsOf(spec, "controller");
    if (j.type == "experiment") from = 0.7, span = 0.3;
  } else if (p.contains("total") && p["total"].is_number_integer()) {
    // A plant run says how many control periods it has: a simulation is nothing else. A study
    // counts its children ended of those it will run.
    const int64_t n = p["total"].get<int64_t>();
    const bool counted = (j.type == "simulate" || phase == "study") && n > 0;
    p["fraction"] =
        counted ? json(std::clamp(it / static_cast<double>(n), 0.0, 1.0)) : json(nullptr);
    return p;
  }
  if (total > 0) {
    p["total"] = total;
    p["fraction"] =
        from + span * std::clamp(it, 0.0, static_cast<double>(total)) / static_cast<double>(total);
  } else {
    p["fraction"] = nullptr;
  }
  return p;
}

json OwnFields(const storage::JobRecord& j) {
  json d = json::object();
  d["id"] = j.id;
  d["name"] = j.name;
  d["type"] = j.type;
  d["status"] = j.status;
  d["attempt"] = j.attempt;
  d["max_attempts"] = j.max_attempts;
  d["cancel_requested"] = j.cancel_requested;
  // What became of a cancel request: the worker stops at its next check, but a job that ended
  // first keeps its result ("too_late"); never a finished result thrown away.
  if (!j.cancel_requested) {
    d["cancel_outcome"] = nullptr;
  } else if (j.status == storage::kStatusCancelled) {
    d["cancel_outcome"] = "honoured";
  } else if (j.status == storage::kStatusQueued || j.status == storage::kStatusRunning) {
    d["cancel_outcome"] = "pending";
  } else {
    d["cancel_outcome"] = "too_late";
  }
  d["progress"] = ProgressOf(j);
  d["worker"] = j.lease_owner.empty() ? json(nullptr) : json(j.lease_owner);
  d["parent_id"] = j.parent_id.empty() ? json(nullptr) : json(j.parent_id);
  d["created_at"] = Time(j.created_at);
  d["started_at"] = Time(j.started_at);
  d["finished_at"] = Time(j.finished_at);
  const std::string self = "/api/v1/jobs/" + j.id;
  d["links"] = {{"self", self},
                {"cancel", self + "/cancel"},
                {"trajectories", self + "/trajectories"},
                {"models", self + "/models"}};
  const bool terminal = storage::IsTerminalJobStatus(j.status);
  if (!terminal) {
    d["error"] = nullptr;
    if (!j.error.empty()) d["note"] = j.error;
  } else if (j.status == storage::kStatusSucceeded) {
    d["error"] = nullptr;
  } else {
    const bool cancelled = j.status == storage::kStatusCancelled;
    d["error"] = {
        {"code", !j.error_code.empty() ? j.error_code
                                       : std::string(cancelled ? "cancelled" : "worker_lost")},
        {"message", j.error.empty() ? std::string(cancelled ? "cancelled" : "failed") : j.error}};
  }
  return d;
}

// "{...own fields...}" + "," + the inner text of `raw_object` ("{...}"), as one object.
std::string Splice(const json& own, const std::string& key, const std::string& raw) {
  std::string s = DumpJson(own);
  s.pop_back();
  s += ",\"";
  s += key;
  s += "\":";
  s += raw;
  s += '}';
  return s;
}

}  // namespace

std::string DumpJson(const json& j) {
  return j.dump(-1, ' ', false, json::error_handler_t::replace);
}

std::string JobDocument(const storage::JobRecord& j) {
  json own = OwnFields(j);
  if (j.status == storage::kStatusSucceeded && LooksLikeObject(j.result_json)) {
    // The result document carries id, type, status and spec itself; the splice keeps it whole.
    own.erase("id");
    own.erase("type");
    own.erase("status");
    std::string s = DumpJson(own);
    s.pop_back();
    s += ',';
    s.append(j.result_json, 1, std::string::npos);
    return s;
  }
  if (LooksLikeObject(j.result_json)) {
    const json r = json::parse(j.result_json, nullptr, false);
    if (r.is_object())
      for (auto it = r.begin(); it != r.end(); ++it)
        if (it.key() != "spec" && it.key() != "id" && it.key() != "status")
          own[it.key()] = it.value();
  }
  if (LooksLikeObject(j.spec_json)) return Splice(own, "spec", j.spec_json);
  own["spec"] = nullptr;
  return DumpJson(own);
}

const std::vector<std::string>& KeyMetricNames() {
  static const std::vector<std::string> kNames = {
      "rknn_accuracy", "tracking_settled_max_error_deg", "tracking_settled_rmse_deg",
      "improvement",   "tracking_max_error_deg",         "tracking_rmse_deg"};
  return kNames;
}

std::string ModelVerdict(const std::map<std::string, double>& m) {
  // An identify job's model against the linear one and y = u, where it counts: on validation
  // when the job had validation records, else on the fitted ones (the rule of its warnings).
  for (const char* unit : {"deg", "mm"}) {
    for (const char* role : {"validation_", ""}) {
      const std::string s = std::string(role) + "rmse_" + unit;
      const auto model = m.find("rknn_" + s), lin = m.find("linear_" + s),
                 id = m.find("identity_" + s);
      if (model == m.end() || lin == m.end() || id == m.end()) continue;
      const double e = model->second;
      if (!std::isfinite(e)) return "not_finite";
      if (e > id->second) return "worse_than_nothing";
      if (e > lin->second * (1 + 1e-9)) return "worse_than_linear";
      return "ok";
    }
  }
  return "";
}

json JobSummary(const storage::JobRecord& j, const std::map<std::string, double>* metrics,
                const std::vector<std::string>* extra) {
  json d = OwnFields(j);
  d["links"] = {{"self", "/api/v1/jobs/" + j.id}};
  if (!metrics || j.status != storage::kStatusSucceeded) return d;
  json key = json::object();
  for (const std::string& n : KeyMetricNames()) {
    const auto it = metrics->find(n);
    if (it == metrics->end()) continue;
    key[n] = std::isfinite(it->second) ? json(it->second) : json(nullptr);
  }
  d["key_metrics"] = std::move(key);
  d["model_verdict"] = ModelVerdict(*metrics);
  if (extra) {
    json more = json::object();
    for (const std::string& n : *extra) {
      const auto it = metrics->find(n);
      if (it != metrics->end())
        more[n] = std::isfinite(it->second) ? json(it->second) : json(nullptr);
    }
    d["metrics"] = std::move(more);
  }
  // Every threshold of the spec against the stored metrics (the rule of EvaluateThresholds).
  json verdict = nullptr;
  {
    const json spec = DigestOf(j);
    if (spec.is_object() && spec.contains("thresholds") && spec["thresholds"].is_object() &&
        !spec["thresholds"].empty()) {
      bool all = true;
      for (auto it = spec["thresholds"].begin(); it != spec["thresholds"].end(); ++it) {
        const auto m = metrics->find(it.key());
        if (m == metrics->end() || !it.value().is_number() || !std::isfinite(m->second)) {
          all = false;
          continue;
        }
        const double limit = it.value().get<double>();
        all = all && (server::HigherIsBetter(it.key()) ? m->second >= limit : m->second <= limit);
      }
      verdict = all;
    }
  }
  d["thresholds_passed"] = verdict;
  return d;
}

json ModelDocument(const storage::Model& m) {
  json d;
  d["id"] = m.id;
  d["job_id"] = m.job_id;
  d["kind"] = m.kind;
  json st = json::parse(m.structure_json.empty() ? "{}" : m.structure_json, nullptr, false);
  json sc = json::parse(m.scaling_json.empty() ? "{}" : m.scaling_json, nullptr, false);
  d["structure"] = st.is_discarded() ? json(nullptr) : st;
  d["scaling"] = sc.is_discarded() ? json(nullptr) : sc;
  d["weights"] = m.weights;
  d["created_at"] = Time(m.created_at);
  d["links"] = {{"self", "/api/v1/models/" + m.id}, {"job", "/api/v1/jobs/" + m.job_id}};
  return d;
}

void AppendNumber(std::string& out, double v, bool as_json) {
  if (!std::isfinite(v)) {
    if (as_json)
      out += "null";
    else
      out += std::isnan(v) ? "NaN" : (v > 0 ? "inf" : "-inf");
    return;
  }
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, r.ptr);
}

std::string ArrayCsv(const std::vector<std::string>& columns, int64_t rows,
                     const std::vector<double>& data) {
  std::string out;
  out.reserve(static_cast<size_t>(rows) * columns.size() * 12 + 64);
  for (size_t c = 0; c < columns.size(); ++c) {
    if (c) out += ',';
    out += columns[c];
  }
  out += '\n';
  const auto n = static_cast<size_t>(rows);
  for (size_t k = 0; k < n; ++k) {
    for (size_t c = 0; c < columns.size(); ++c) {
      if (c) out += ',';
      AppendNumber(out, data[c * n + k], false);
    }
    out += '\n';
  }
  return out;
}

std::string ArrayJson(const json& meta, const std::vector<std::string>& columns, int64_t rows,
                      const std::vector<double>& data) {
  json head = meta;
  head["columns"] = columns;
  head["rows"] = rows;
  std::string out = DumpJson(head);
  out.pop_back();
  out.reserve(out.size() + static_cast<size_t>(rows) * columns.size() * 12 + 64);
  out += ",\"data\":[";
  const auto n = static_cast<size_t>(rows);
  for (size_t c = 0; c < columns.size(); ++c) {
    if (c) out += ',';
    out += '[';
    for (size_t k = 0; k < n; ++k) {
      if (k) out += ',';
      AppendNumber(out, data[c * n + k], true);
    }
    out += ']';
  }
  out += "]}";
  return out;
}

json DatasetSignals(const storage::Dataset& d) {
  json signals = json::array();
  const size_t rows = static_cast<size_t>(d.rows);
  for (size_t c = 0; c < d.columns.size(); ++c) {
    const std::string& name = d.columns[c];
    double lo = 0.0, hi = 0.0, sum = 0.0, sq = 0.0;
    for (size_t k = 0; k < rows; ++k) {
      const double v = d.data[c * rows + k];
      if (k == 0 || v < lo) lo = v;
      if (k == 0 || v > hi) hi = v;
      sum += v;
      sq += v * v;
    }
    const double n = static_cast<double>(std::max<size_t>(rows, 1));
    const json unit = name == "t"                    ? json("s")
                      : (name == "u" || name == "y") ? json(d.unit)
                                                     : json();
    signals.push_back({{"name", name},
                       {"unit", unit},
                       {"min", lo},
                       {"max", hi},
                       {"mean", sum / n},
                       {"rms", std::sqrt(sq / n)}});
  }
  return {{"id", d.id},
          {"name", d.name},
          {"dt", d.dt},
          {"rows", d.rows},
          {"signals", signals},
          {"links",
           {{"dataset", "/api/v1/datasets/" + d.id},
            {"csv", "/api/v1/datasets/" + d.id + "?format=csv"}}}};
}

json DatasetInfo(const storage::Dataset& d) {
  return {{"id", d.id},
          {"name", d.name},
          {"unit", d.unit},
          {"dt", d.dt},
          {"columns", d.columns},
          {"rows", d.rows},
          {"created_at", Time(d.created_at)},
          {"links", {{"self", "/api/v1/datasets/" + d.id}}}};
}

}  // namespace jointlab::api
