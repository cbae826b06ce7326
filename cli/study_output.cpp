// The ranking of a finished study as a table on standard output (submit --wait, show, run).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "commands.h"

namespace jointlab::cli {

using nlohmann::json;

namespace {

std::string Num(const json& v) {
  if (!v.is_number()) return "-";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v.get<double>());
  return buf;
}

std::string Value(const json& v) {
  if (v.is_string()) return v.get<std::string>();
  if (v.is_number_float()) return Num(v);
  return v.dump();
}

}  // namespace

void PrintStudy(const json& doc, size_t top) {
  if (!doc.contains("study") || !doc["study"].is_object()) return;
  const json& s = doc["study"];
  const json& counts = s["counts"];
  const std::string metric = s["objective"].value("metric", "");
  std::printf(
      "  %lld configurations, %lld children (%lld succeeded, %lld failed, %lld "
      "cancelled); method %s; objective %s (%s)\n",
      static_cast<long long>(counts.value("configurations", 0)),
      static_cast<long long>(counts.value("jobs", 0)),
      static_cast<long long>(counts.value("succeeded", 0)),
      static_cast<long long>(counts.value("failed", 0)),
      static_cast<long long>(counts.value("cancelled", 0)), s.value("method", "").c_str(),
      metric.c_str(), s["objective"].value("goal", "min").c_str());
  std::string head = "  rank";
  for (const json& p : s["parameters"]) {
    char col[64];
    std::snprintf(col, sizeof col, "  %-16s", p.get<std::string>().c_str());
    head += col;
  }
  std::printf("%s  %-30s  %-27s  failed\n", head.c_str(), "mean +- sd (n)", "95 % interval");
  size_t shown = 0;
  for (const json& r : s["ranking"]) {
    if (shown++ >= top) break;
    const json& c = s["configurations"][r.get<size_t>()];
    std::string row;
    char cell[64];
    std::snprintf(cell, sizeof cell, "  %4zu", shown);
    row += cell;
    for (const json& p : s["parameters"]) {
      std::snprintf(cell, sizeof cell, "  %-16s",
                    Value(c["parameters"][p.get<std::string>()]).c_str());
      row += cell;
    }
    const json& o = c["objective"];
    const std::string stat =
        Num(o["mean"]) + " +- " + Num(o["std"]) + " (" + std::to_string(o.value("n", 0)) + ")";
    const std::string ci = "[" + Num(o["ci95"][0]) + ", " + Num(o["ci95"][1]) + "]";
    std::printf("%s  %-30s  %-27s  %d%s\n", row.c_str(), stat.c_str(), ci.c_str(),
                c.value("failed", 0), c.value("feasible", true) ? "" : "  (misses a constraint)");
  }
  // The best configuration's figures over its seeds (the paper's, where the children have them).
  if (!s["ranking"].empty()) {
    const json& best = s["configurations"][s["ranking"][0].get<size_t>()];
    std::vector<std::string> names = {metric};
    for (const char* m : {"rknn_accuracy", "rknn_max_error_deg", "tracking_settled_max_error_deg",
                          "tracking_settled_rmse_deg", "improvement", "rknn_rmse_deg",
                          "rknn_validation_rmse_deg", "rknn_rmse_mm", "rknn_validation_rmse_mm"})
      if (std::find(names.begin(), names.end(), m) == names.end()) names.push_back(m);
    for (auto it = s["constraints"].begin(); it != s["constraints"].end(); ++it)
      if (std::find(names.begin(), names.end(), it.key()) == names.end()) names.push_back(it.key());
    std::printf("  the best configuration over its seeds:\n");
    for (const std::string& n : names) {
      if (!best["metrics"].contains(n)) continue;
      const json& m = best["metrics"][n];
      std::printf("    %-32s %s +- %s  [%s, %s]  (n %d)\n", n.c_str(), Num(m["mean"]).c_str(),
                  Num(m["std"]).c_str(), Num(m["min"]).c_str(), Num(m["max"]).c_str(),
                  m.value("n", 0));
    }
  }
  if (s["ranking"].size() > top)
    std::printf("  ... %zu more in the table (GET /api/v1/jobs/ID/study?format=csv)\n",
                s["ranking"].size() - top);
  for (const json& c : s["configurations"])
    for (const json& e : c["errors"])
      std::printf("  child %s failed: %s\n", e.value("job", "").c_str(),
                  e.value("error", "").c_str());
}

}  // namespace jointlab::cli
