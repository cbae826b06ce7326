#include "ci_reports.h"

#include <cmath>
#include <cstdio>
#include <ctime>

#include "spec.h"

namespace jointlab::api {
namespace {

using nlohmann::json;

std::string Num(double v, int digits = 6) {
  if (std::isnan(v)) return "NaN";
  if (std::isinf(v)) return v > 0 ? "+Inf" : "-Inf";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*g", digits, v);
  return buf;
}

bool IsPercent(const std::string& metric) {
  return metric.find("accuracy") != std::string::npos ||
         (metric.find("improvement") != std::string::npos);
}

double Seconds(const json& job) {
  const json s = job.value("started_at", json(nullptr));
  const json f = job.value("finished_at", json(nullptr));
  if (!s.is_number() || !f.is_number()) return 0.0;
  return std::max(0.0, f.get<double>() - s.get<double>());
}

std::string IsoTime(const json& t) {
  if (!t.is_number()) return "";
  const std::time_t secs = static_cast<std::time_t>(t.get<double>());
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%S", &tm);
  return buf;
}

// One threshold as the report needs it.
struct Check {
  std::string metric;
  bool upper = true;
  double limit = 0;
  bool have_value = false;
  double value = 0;
  bool passed = false;
};

std::vector<Check> ChecksOf(const json& job) {
  std::vector<Check> out;
  if (job.contains("thresholds") && job["thresholds"].is_object()) {
    for (auto it = job["thresholds"].begin(); it != job["thresholds"].end(); ++it) {
      const json& t = it.value();
      Check c;
      c.metric = it.key();
      c.upper = t.value("kind", "max") != "min";
      c.limit = t.contains("limit") && t["limit"].is_number() ? t["limit"].get<double>() : 0.0;
      c.have_value = t.contains("value") && t["value"].is_number();
      c.value = c.have_value ? t["value"].get<double>() : 0.0;
      c.passed = t.value("passed", false);
      out.push_back(c);
    }
    return out;
  }
  // A job that did not succeed has no verdicts: the spec says what was asked.
  if (job.contains("spec") && job["spec"].is_object() && job["spec"].contains("thresholds") &&
      job["spec"]["thresholds"].is_object()) {
    for (auto it = job["spec"]["thresholds"].begin(); it != job["spec"]["thresholds"].end(); ++it) {
      Check c;
      c.metric = it.key();
      c.upper = !server::HigherIsBetter(it.key());
      c.limit = it.value().is_number() ? it.value().get<double>() : 0.0;
      out.push_back(c);
    }
  }
  return out;
}

// Width of text in DejaVu Sans 11 px, approximately (badges set textLength to it anyway).
double TextWidth(const std::string& s) {
  double w = 0;
  for (unsigned char c : s) {
    if ((c & 0xC0) == 0x80) continue;  // UTF-8 continuation
    if (c == 'i' || c == 'l' || c == 'j' || c == '.' || c == ',' || c == ':' || c == '|' ||
        c == '\'' || c == '!')
      w += 3.5;
    else if (c == ' ' || c == 'f' || c == 't' || c == 'r' || c == '(' || c == ')' || c == '-')
      w += 4.6;
    else if (c == 'm' || c == 'w' || c == 'M' || c == 'W' || c == '%')
      w += 9.8;
    else if (c >= 'A' && c <= 'Z')
      w += 7.6;
    else
      w += 6.7;
  }
  return w;
}

}  // namespace

std::string XmlEscape(const std::string& s) {
  std::string out;
  out.reserve(s.size() + 16);
  for (char ch : s) {
    const unsigned char c = static_cast<unsigned char>(ch);
    switch (ch) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      case '\'':
        out += "&apos;";
        break;
      default:
        out += (c < 0x20 && ch != '\n' && ch != '\t') ? ' ' : ch;
    }
  }
  return out;
}

std::string MetricText(const std::string& metric, double v) {
  if (!std::isfinite(v)) return Num(v);
  if (metric.size() > 8 && metric.compare(metric.size() - 8, 8, "_percent") == 0)
    return Num(v, 4) + " %";
  if (IsPercent(metric)) return Num(v * 100.0, 3) + " %";
  if (metric.size() > 4 && metric.compare(metric.size() - 4, 4, "_deg") == 0)
    return Num(v, 4) + " deg";
  if (metric.size() > 2 && metric.compare(metric.size() - 2, 2, "_s") == 0) return Num(v, 4) + " s";
  return Num(v, 4);
}

std::string JunitXml(const json& job, const std::string& job_url) {
  const std::string id = job.value("id", "");
  const std::string type = job.value("type", "job");
  const std::string name = job.value("name", "").empty() ? id : job.value("name", "");
  const std::string status = job.value("status", "");
  const bool ok = status == "succeeded";
  std::string err_msg = "the job " + status;
  if (job.contains("error") && job["error"].is_object()) {
    const std::string f = job["error"].value("field", "");
    err_msg += ": " + (f.empty() ? "" : f + ": ") + job["error"].value("message", "");
  }
  const std::vector<Check> checks = ChecksOf(job);
  const double secs = Seconds(job);
  const std::string classname = "jointlab." + type;
  int failures = 0, errors = 0;
  std::string cases;
  auto time_attr = [](double s) { return Num(s, 6); };
  if (checks.empty()) {
    cases += "    <testcase classname=\"" + XmlEscape(classname) + "\" name=\"" +
             XmlEscape("job " + name + " succeeds") + "\" time=\"" + time_attr(secs) + "\">\n";
    if (!ok) {
      ++errors;
      cases += "      <error type=\"job_" + XmlEscape(status) + "\" message=\"" +
               XmlEscape(err_msg) + "\">" + XmlEscape(err_msg) + "</error>\n";
    }
    cases += "    </testcase>\n";
  }
  for (const Check& c : checks) {
    const std::string op = c.upper ? "<=" : ">=";
    const std::string limit = Num(c.limit, 10);
    const std::string value = c.have_value ? Num(c.value, 10) : "none";
    cases += "    <testcase classname=\"" + XmlEscape(classname) + "\" name=\"" +
             XmlEscape(c.metric + " " + op + " " + limit) + "\" time=\"0\">\n";
    cases += "      <properties>\n";
    cases += "        <property name=\"metric\" value=\"" + XmlEscape(c.metric) + "\"/>\n";
    cases += "        <property name=\"limit\" value=\"" + limit + "\"/>\n";
    cases += "        <property name=\"kind\" value=\"" + std::string(c.upper ? "max" : "min") +
             "\"/>\n";
    cases += "        <property name=\"value\" value=\"" + value + "\"/>\n";
    cases += "      </properties>\n";
    const std::string detail = "metric: " + c.metric + "\nlimit: " + op + " " + limit +
                               "\nvalue: " + value + "\njob: " + job_url + "\n";
    if (!ok) {
      ++errors;
      cases += "      <error type=\"job_" + XmlEscape(status) + "\" message=\"" +
               XmlEscape(err_msg) + "\">" + XmlEscape(detail) + "</error>\n";
    } else if (!c.passed) {
      ++failures;
      const std::string msg =
          c.metric + " = " +
          (c.have_value ? MetricText(c.metric, c.value) : std::string("(not reported)")) +
          (c.upper ? " is above the limit " : " is below the limit ") +
          MetricText(c.metric, c.limit);
      cases += "      <failure type=\"threshold\" message=\"" + XmlEscape(msg) + "\">" +
               XmlEscape(detail) + "</failure>\n";
    }
    cases += "      <system-out>" +
             XmlEscape(c.metric + " = " + value + " (limit " + op + " " + limit + ")") +
             "</system-out>\n";
    cases += "    </testcase>\n";
  }
  const size_t tests = checks.empty() ? 1 : checks.size();
  const std::string counts = "tests=\"" + std::to_string(tests) + "\" failures=\"" +
                             std::to_string(failures) + "\" errors=\"" + std::to_string(errors) +
                             "\"";
  std::string x = "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n";
  x += "<testsuites name=\"jointlab\" " + counts + " time=\"" + time_attr(secs) + "\">\n";
  x += "  <testsuite name=\"" + XmlEscape("jointlab " + type + ": " + name) + "\" " + counts +
       " skipped=\"0\" time=\"" + time_attr(secs) + "\" timestamp=\"" +
       IsoTime(job.value("started_at", json(nullptr))) + "\" hostname=\"jointlab\">\n";
  x += "    <properties>\n";
  x += "      <property name=\"job_id\" value=\"" + XmlEscape(id) + "\"/>\n";
  x += "      <property name=\"job_url\" value=\"" + XmlEscape(job_url) + "\"/>\n";
  x += "      <property name=\"status\" value=\"" + XmlEscape(status) + "\"/>\n";
  x += "    </properties>\n";
  x += cases;
  x += "  </testsuite>\n</testsuites>\n";
  return x;
}

std::string BadgeSvg(const std::string& label, const std::string& value, const std::string& color) {
  const double lw = std::round(TextWidth(label) + 12);
  const double vw = std::round(TextWidth(value) + 12);
  const double w = lw + vw;
  const std::string L = XmlEscape(label), V = XmlEscape(value);
  auto n = [](double v) { return Num(v, 6); };
  std::string s;
  s += "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"" + n(w) +
       "\" height=\"20\" role=\"img\" aria-label=\"" + L + ": " + V + "\">";
  s += "<title>" + L + ": " + V + "</title>";
  s += "<linearGradient id=\"s\" x2=\"0\" y2=\"100%\"><stop offset=\"0\" stop-color=\"#bbb\" "
       "stop-opacity=\".1\"/><stop offset=\"1\" stop-opacity=\".1\"/></linearGradient>";
  s += "<clipPath id=\"r\"><rect width=\"" + n(w) +
       "\" height=\"20\" rx=\"3\" fill=\"#fff\"/>"
       "</clipPath>";
  s += "<g clip-path=\"url(#r)\"><rect width=\"" + n(lw) + "\" height=\"20\" fill=\"#555\"/>";
  s += "<rect x=\"" + n(lw) + "\" width=\"" + n(vw) + "\" height=\"20\" fill=\"" + color + "\"/>";
  s += "<rect width=\"" + n(w) + "\" height=\"20\" fill=\"url(#s)\"/></g>";
  s += "<g fill=\"#fff\" text-anchor=\"middle\" font-family=\"DejaVu Sans,Verdana,Geneva,"
       "sans-serif\" font-size=\"11\">";
  auto text = [&](double cx, double tw, const std::string& t) {
    std::string r;
    r += "<text x=\"" + n(cx) + "\" y=\"15\" fill=\"#010101\" fill-opacity=\".3\" textLength=\"" +
         n(tw) + "\" lengthAdjust=\"spacingAndGlyphs\">" + t + "</text>";
    r += "<text x=\"" + n(cx) + "\" y=\"14\" textLength=\"" + n(tw) +
         "\" lengthAdjust=\"spacingAndGlyphs\">" + t + "</text>";
    return r;
  };
  s += text(lw / 2, lw - 12, L);
  s += text(lw + vw / 2, vw - 12, V);
  s += "</g></svg>\n";
  return s;
}

std::string JobBadgeSvg(const json& job, const std::string& metric) {
  const std::string status = job.value("status", "unknown");
  const char* kGreen = "#2e8540";
  const char* kRed = "#c62828";
  const char* kGrey = "#757575";
  const char* kBlue = "#1f6fb2";
  const char* kAmber = "#b7791f";
  std::string color = kGrey;
  bool all_passed = true;
  if (job.contains("thresholds") && job["thresholds"].is_object())
    for (auto it = job["thresholds"].begin(); it != job["thresholds"].end(); ++it)
      all_passed = all_passed && it.value().value("passed", false);
  if (status == "succeeded") color = all_passed ? kGreen : kRed;
  if (status == "failed") color = kRed;
  if (status == "running") color = kBlue;
  if (status == "cancelled") color = kAmber;
  if (metric.empty() || status != "succeeded") {
    std::string value = status;
    if (status == "succeeded" && !all_passed) value = "threshold missed";
    return BadgeSvg(metric.empty() ? "jointlab" : metric, value, color);
  }
  std::string value = "not reported";
  // The job's own figure, else the one its threshold was judged on (a study judges its
  // constraints on the best configuration's means, which are not metrics of the study).
  const json* figure = nullptr;
  if (job.contains("metrics") && job["metrics"].is_object() && job["metrics"].contains(metric) &&
      job["metrics"][metric].is_number())
    figure = &job["metrics"][metric];
  else if (job.contains("thresholds") && job["thresholds"].is_object() &&
           job["thresholds"].contains(metric) && job["thresholds"][metric].is_object() &&
           job["thresholds"][metric].contains("value") &&
           job["thresholds"][metric]["value"].is_number())
    figure = &job["thresholds"][metric]["value"];
  if (figure) {
    value = MetricText(metric, figure->get<double>());
    color = all_passed ? kGreen : kRed;
    if (job.contains("thresholds") && job["thresholds"].contains(metric)) {
      const bool passed = job["thresholds"][metric].value("passed", false);
      color = passed ? kGreen : kRed;
      value += passed ? " \xE2\x9C\x93" : " \xE2\x9C\x97";  // check mark, ballot x
    }
  } else {
    color = kGrey;
  }
  return BadgeSvg(metric, value, color);
}

std::vector<double> JobDurationBounds() {
  return {0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60, 120, 300, 600, 1800, 3600};
}

std::string PrometheusText(const ServerMetrics& m) {
  std::string o;
  auto label = [](const std::string& v) {
    std::string r;
    for (char c : v) {
      if (c == '\\' || c == '"') r += '\\';
      if (c == '\n') {
        r += "\\n";
        continue;
      }
      r += c;
    }
    return r;
  };
  auto head = [&](const char* name, const char* type, const char* help) {
    o += "# HELP ";
    o += name;
    o += ' ';
    o += help;
    o += "\n# TYPE ";
    o += name;
    o += ' ';
    o += type;
    o += '\n';
  };
  head("jointlab_build_info", "gauge", "Always 1; the version of this server.");
  o += "jointlab_build_info{version=\"" + label(m.version) + "\"} 1\n";

  head("jointlab_jobs", "gauge", "Jobs in the store by status and type.");
  static const char* kStatuses[] = {"queued", "running", "succeeded", "failed", "cancelled"};
  static const char* kTypes[] = {"simulate", "identify", "train_controller", "experiment"};
  for (const char* s : kStatuses)
    for (const char* t : kTypes) {
      const auto it = m.jobs.by_status_type.find({s, t});
      const int64_t n = it == m.jobs.by_status_type.end() ? 0 : it->second;
      o += std::string("jointlab_jobs{status=\"") + s + "\",type=\"" + t + "\"} " +
           std::to_string(n) + "\n";
    }
  head("jointlab_queue_depth", "gauge", "Jobs waiting for a worker.");
  o += "jointlab_queue_depth " + std::to_string(m.queue_depth) + "\n";
  head("jointlab_workers", "gauge", "Worker processes by state (busy: running a job).");
  o += "jointlab_workers{state=\"busy\"} " + std::to_string(m.workers_busy) + "\n";
  o += "jointlab_workers{state=\"idle\"} " + std::to_string(m.workers_idle) + "\n";

  head("jointlab_job_duration_seconds", "histogram",
       "Run time of finished jobs, from start to end of their last attempt, by type.");
  for (const char* t : kTypes) {
    const auto it = m.jobs.durations_by_type.find(t);
    const storage::JobStatistics::Durations empty;
    const storage::JobStatistics::Durations& d =
        it == m.jobs.durations_by_type.end() ? empty : it->second;
    for (size_t i = 0; i < m.duration_bounds.size(); ++i) {
      const int64_t c = i < d.le.size() ? d.le[i] : 0;
      o += std::string("jointlab_job_duration_seconds_bucket{type=\"") + t + "\",le=\"" +
           Num(m.duration_bounds[i]) + "\"} " + std::to_string(c) + "\n";
    }
    o += std::string("jointlab_job_duration_seconds_bucket{type=\"") + t + "\",le=\"+Inf\"} " +
         std::to_string(d.count) + "\n";
    o += std::string("jointlab_job_duration_seconds_sum{type=\"") + t + "\"} " +
         Num(d.sum_seconds, 12) + "\n";
    o += std::string("jointlab_job_duration_seconds_count{type=\"") + t + "\"} " +
         std::to_string(d.count) + "\n";
  }
  head("jointlab_http_requests_total", "counter",
       "HTTP requests answered, by route pattern, method and status code.");
  for (const auto& [key, n] : m.requests) {
    const auto& [route, method, code] = key;
    o += "jointlab_http_requests_total{route=\"" + label(route) + "\",method=\"" + label(method) +
         "\",code=\"" + std::to_string(code) + "\"} " + std::to_string(n) + "\n";
  }
  head("jointlab_event_streams", "gauge", "Open server-sent event streams (GET /api/v1/events).");
  o += "jointlab_event_streams " + std::to_string(m.event_streams) + "\n";
  head("jointlab_event_streams_max", "gauge", "The most event streams served at once.");
  o += "jointlab_event_streams_max " + std::to_string(m.event_streams_max) + "\n";
  // The server process's memory (its workers are separate processes with their own cap).
  auto gauge = [&](const char* name, const char* help, int64_t v) {
    if (v < 0) return;
    head(name, "gauge", help);
    o += std::string(name) + " " + std::to_string(v) + "\n";
  };
  gauge("process_resident_memory_bytes", "Resident memory of the server process.",
        m.memory.resident);
  gauge("jointlab_process_anonymous_bytes",
        "Of that, anonymous memory: the heap, thread stacks, anonymous maps.", m.memory.anonymous);
  gauge("jointlab_heap_in_use_bytes", "Bytes the server has allocated and not freed.",
        m.memory.heap_in_use);
  gauge("jointlab_heap_free_bytes",
        "Bytes freed but kept by the allocator in its arenas (fragmentation, reuse).",
        m.memory.heap_free);
  gauge("jointlab_heap_mmapped_bytes", "Of the bytes in use, large blocks in maps of their own.",
        m.memory.heap_mmapped);
  gauge("jointlab_heap_arenas", "The allocator's arenas.", m.memory.heap_arenas);
  return o;
}

}  // namespace jointlab::api
