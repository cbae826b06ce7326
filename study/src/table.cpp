#include "jointlab/study/table.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>

namespace jointlab::study {

using nlohmann::json;

namespace {

json Finite(double v) {
  return std::isfinite(v) ? json(v) : json(nullptr);
}

json SummaryJson(const Summary& s) {
  return {{"mean", Finite(s.mean)},
          {"std", Finite(s.std)},
          {"min", Finite(s.min)},
          {"max", Finite(s.max)},
          {"n", s.n}};
}

bool Meets(const Constraint& k, double v) {
  return std::isfinite(v) && (k.upper ? v <= k.limit : v >= k.limit);
}

bool Feasible(const StudySpec& spec, const ConfigState& c) {
  for (const Constraint& k : spec.constraints)
    if (!Meets(k, MetricSummary(c, k.metric).mean)) return false;
  return true;
}

std::set<std::string> MetricNamesOf(const std::vector<ConfigState>& configs) {
  std::set<std::string> names;
  for (const ConfigState& c : configs)
    for (const ChildState& ch : c.children)
      for (const auto& [k, v] : ch.metrics) names.insert(k);
  return names;
}

std::string CsvCell(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string q = "\"";
  for (char ch : s) q += ch == '"' ? std::string("\"\"") : std::string(1, ch);
  return q + "\"";
}

std::string CsvNumber(double v) {
  if (!std::isfinite(v)) return "";
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

}  // namespace

Summary MetricSummary(const ConfigState& c, const std::string& metric) {
  std::vector<double> v;
  for (const ChildState& ch : c.children) {
    if (ch.status != "succeeded") continue;
    const auto it = ch.metrics.find(metric);
    if (it != ch.metrics.end()) v.push_back(it->second);
  }
  return Summarize(v);
}

std::vector<int> Ranking(const StudySpec& spec, const std::vector<ConfigState>& configs) {
  std::vector<int> idx;
  std::vector<double> mean(configs.size());
  std::vector<bool> feasible(configs.size());
  for (size_t i = 0; i < configs.size(); ++i) {
    mean[i] = MetricSummary(configs[i], spec.objective).mean;
    feasible[i] = Feasible(spec, configs[i]);
    if (std::isfinite(mean[i])) idx.push_back(static_cast<int>(i));
  }
  std::stable_sort(idx.begin(), idx.end(), [&](int a, int b) {
    if (feasible[a] != feasible[b]) return static_cast<bool>(feasible[a]);
    return spec.maximize ? mean[a] > mean[b] : mean[a] < mean[b];
  });
  return idx;
}

json StudyObject(const StudySpec& spec, const std::vector<ConfigState>& configs) {
  json out;
  out["method"] = MethodName(spec.method);
  out["objective"] = {{"metric", spec.objective}, {"goal", spec.maximize ? "max" : "min"}};
  json paths = json::array();
  for (const Parameter& p : spec.parameters) paths.push_back(p.path);
  out["parameters"] = paths;
  out["seeds"] = spec.seeds;
  const std::set<std::string> names = MetricNamesOf(configs);
  json list = json::array();
  int64_t jobs = 0, succeeded = 0, failed = 0, cancelled = 0, pending = 0;
  for (size_t i = 0; i < configs.size(); ++i) {
    const ConfigState& c = configs[i];
    json e;
    e["index"] = static_cast<int>(i);
    e["parameters"] = ParametersJson(spec, c.config);
    json ids = json::array(), seeds = json::array(), errors = json::array();
    int bad = 0;
    for (const ChildState& ch : c.children) {
      ids.push_back(ch.id);
      seeds.push_back(ch.seed);
      ++jobs;
      if (ch.status == "succeeded") ++succeeded;
      if (ch.status == "failed") {
        ++failed;
        ++bad;
        errors.push_back({{"job", ch.id}, {"error", ch.error}});
      }
      if (ch.status == "cancelled") ++cancelled;
      if (ch.status == "queued" || ch.status == "running") ++pending;
    }
    e["jobs"] = ids;
    e["seeds"] = seeds;
    e["status"] = c.Ended() ? "ended" : "pending";
    e["failed"] = bad;
    e["errors"] = errors;
    json metrics = json::object();
    for (const std::string& n : names) metrics[n] = SummaryJson(MetricSummary(c, n));
    e["metrics"] = metrics;
    const Summary o = MetricSummary(c, spec.objective);
    json values = json::array();  // per child, in seed order; null where there is none
    for (const ChildState& ch : c.children) {
      const auto it = ch.metrics.find(spec.objective);
      values.push_back(ch.status == "succeeded" && it != ch.metrics.end() ? Finite(it->second)
                                                                          : json(nullptr));
    }
    e["objective"] = o.n == 0 ? json(nullptr)
                              : json{{"mean", Finite(o.mean)},
                                     {"std", Finite(o.std)},
                                     {"n", o.n},
                                     {"ci95", {Finite(o.ci_low), Finite(o.ci_high)}},
                                     {"values", values}};
    e["feasible"] = Feasible(spec, c);
    list.push_back(std::move(e));
  }
  out["configurations"] = list;
  const std::vector<int> rank = Ranking(spec, configs);
  out["ranking"] = rank;
  json best = nullptr;
  json constraints = json::object();
  if (!rank.empty()) {
    const ConfigState& b = configs[static_cast<size_t>(rank[0])];
    json s = spec.base;
    for (size_t i = 0; i < spec.parameters.size() && i < b.config.values.size(); ++i)
      (void)SetPath(s, spec.parameters[i].path, b.config.values[i]);
    s["name"] = spec.name + " · best";
    best = {{"configuration", rank[0]}, {"spec", s}};
  }
  for (const Constraint& k : spec.constraints) {
    const double v =
        rank.empty() ? NAN : MetricSummary(configs[static_cast<size_t>(rank[0])], k.metric).mean;
    constraints[k.metric] = {{"limit", k.limit},
                             {"kind", k.upper ? "max" : "min"},
                             {"value", Finite(v)},
                             {"passed", Meets(k, v)}};
  }
  out["best"] = best;
  out["constraints"] = constraints;
  out["counts"] = {{"configurations", static_cast<int64_t>(configs.size())},
                   {"jobs", jobs},
                   {"succeeded", succeeded},
                   {"failed", failed},
                   {"cancelled", cancelled},
                   {"pending", pending}};
  return out;
}

std::string StudyCsv(const StudySpec& spec, const std::vector<ConfigState>& configs) {
  const std::set<std::string> names = MetricNamesOf(configs);
  std::string csv = "configuration,rank";
  for (const Parameter& p : spec.parameters) csv += "," + CsvCell(p.path);
  csv += ",n,failed";
  for (const std::string& n : names)
    for (const char* s : {"_mean", "_std", "_min", "_max"}) csv += "," + CsvCell(n + s);
  csv += "\n";
  const std::vector<int> rank = Ranking(spec, configs);
  for (size_t i = 0; i < configs.size(); ++i) {
    const auto at = std::find(rank.begin(), rank.end(), static_cast<int>(i));
    csv += std::to_string(i) + "," +
           (at == rank.end() ? std::string() : std::to_string(at - rank.begin() + 1));
    for (const json& v : configs[i].config.values)
      csv += "," + CsvCell(v.is_string() ? v.get<std::string>() : v.dump());
    int failed = 0;
    for (const ChildState& ch : configs[i].children) failed += ch.status == "failed" ? 1 : 0;
    csv += "," + std::to_string(MetricSummary(configs[i], spec.objective).n) + "," +
           std::to_string(failed);
    for (const std::string& n : names) {
      const Summary s = MetricSummary(configs[i], n);
      for (double v : {s.mean, s.std, s.min, s.max}) csv += "," + CsvNumber(v);
    }
    csv += "\n";
  }
  return csv;
}

}  // namespace jointlab::study
