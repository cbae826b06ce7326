// `jointlab submit`: the client for scripts and CI. Submits a spec, optionally waits for the
// job, prints its figures and URL, writes a JUnit report; the exit status is the verdict.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>

#include "ci_reports.h"
#include "commands.h"
#include "http_client.h"
#include "jointlab/storage/records.h"

namespace jointlab::cli {

using namespace api;  // NOLINT: the command drives the api room

namespace {

using nlohmann::json;

constexpr const char* kSubmitHelp =
    "usage: jointlab submit --server URL SPEC.json [--wait] [--junit FILE] [--token T]\n"
    "                       [--timeout S] [--json]\n"
    "Submits a job spec (SPEC.json, or - for stdin) to a jointlab server.\n"
    "  --server URL   the server, e.g. http://127.0.0.1:8080\n"
    "  --wait         wait for the job to finish, then print its figures (progress is shown\n"
    "                 only when stdout is a terminal)\n"
    "  --junit FILE   write the job's thresholds as a JUnit XML report to FILE (implies --wait)\n"
    "  --token T      bearer token for a server started with --token-file (default: the\n"
    "                 JOINTLAB_TOKEN environment variable)\n"
    "  --timeout S    give up waiting after S seconds (default 3600; exit 2)\n"
    "  --json         print the final job document instead of the figures\n"
    "Exit status: 0 the job succeeded and met its thresholds (without --wait: it was queued),\n"
    "1 it ran and missed a threshold, 2 a usage or transport error or the spec was refused\n"
    "(the server's message names the field), 3 the job failed or was cancelled.\n";

int Usage(const std::string& msg) {
  std::fprintf(stderr, "jointlab submit: %s\n%s", msg.c_str(), kSubmitHelp);
  return kExitUsage;
}

double Mono() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// The paper's figures of an experiment, in the paper's order; other jobs show all metrics.
const char* const kExperimentFigures[] = {
    "rknn_max_error_deg",           "rknn_accuracy",
    "baseline_max_error_whole_deg", "tracking_settled_max_error_deg",
    "tracking_settled_rmse_deg",    "improvement",
    "improvement_vs_whole"};

void PrintFigures(const json& d, const std::string& base) {
  const std::string id = d.value("id", "");
  const std::string name = d.value("name", "");
  const std::string status = d.value("status", "");
  double secs = 0;
  if (d.value("started_at", json(nullptr)).is_number() &&
      d.value("finished_at", json(nullptr)).is_number())
    secs = d["finished_at"].get<double>() - d["started_at"].get<double>();
  std::printf("job %s%s%s%s (%s): %s in %.2f s\n", id.c_str(), name.empty() ? "" : " \"",
              name.c_str(), name.empty() ? "" : "\"", d.value("type", "").c_str(), status.c_str(),
              secs);
  if (d.contains("error") && d["error"].is_object()) {
    const std::string f = d["error"].value("field", "");
    std::printf("  error: %s%s%s\n", f.c_str(), f.empty() ? "" : ": ",
                d["error"].value("message", "").c_str());
  }
  const json metrics = d.value("metrics", json::object());
  if (metrics.is_object() && !metrics.empty()) {
    std::vector<std::string> names;
    if (d.value("type", "") == "experiment") {
      for (const char* m : kExperimentFigures)
        if (metrics.contains(m)) names.push_back(m);
    } else {
      for (auto it = metrics.begin(); it != metrics.end(); ++it) names.push_back(it.key());
    }
    for (const std::string& m : names)
      if (metrics[m].is_number())
        std::printf("  %-36s %s\n", m.c_str(), MetricText(m, metrics[m].get<double>()).c_str());
  }
  if (d.value("type", "") == "study") PrintStudy(d);
  if (d.contains("thresholds") && d["thresholds"].is_object()) {
    for (auto it = d["thresholds"].begin(); it != d["thresholds"].end(); ++it) {
      const json& t = it.value();
      const bool upper = t.value("kind", "max") != "min";
      const double limit = t.value("limit", 0.0);
      const json& v = t.value("value", json(nullptr));
      std::printf("  threshold %s %s %s: %s (value %s)\n", it.key().c_str(),
                  upper ? "<=" : ">=", MetricText(it.key(), limit).c_str(),
                  t.value("passed", false) ? "passed" : "MISSED",
                  v.is_number() ? MetricText(it.key(), v.get<double>()).c_str() : "none");
    }
  }
  if (d.contains("plots") && d["plots"].is_array() && !d["plots"].empty()) {
    std::printf("  plots:");
    for (const json& p : d["plots"])
      std::printf(" %s/api/v1/jobs/%s/plots/%s.png", base.c_str(), id.c_str(),
                  p.value("name", "").c_str());
    std::printf("\n");
  }
  std::printf("result: %s/api/v1/jobs/%s\nweb: %s/#/job/%s\n", base.c_str(), id.c_str(),
              base.c_str(), id.c_str());
}

// One line of progress, rewritten in place on a terminal.
void ShowProgress(const json& d) {
  std::string line = d.value("status", "");
  if (d.contains("progress") && d["progress"].is_object()) {
    const json& p = d["progress"];
    line += " · " + p.value("phase", std::string("starting"));
    const json& it = p.value("iteration", json(nullptr));
    if (it.is_number() && it.get<double>() >= 0) {
      line += " iteration " + std::to_string(it.get<long long>());
      if (p.value("total", 0) > 0) line += "/" + std::to_string(p.value("total", 0));
    }
    const json& obj = p.value("objective", json(nullptr));
    if (obj.is_number() && obj.get<double>() != 0) {
      char buf[48];
      std::snprintf(buf, sizeof buf, " · objective %.3g", obj.get<double>());
      line += buf;
    }
    const json& f = p.value("fraction", json(nullptr));
    if (f.is_number()) {
      const int pct = static_cast<int>(std::lround(f.get<double>() * 100));
      const int filled = pct / 5;
      line = "[" + std::string(static_cast<size_t>(filled), '#') +
             std::string(static_cast<size_t>(20 - filled), '.') + "] " + std::to_string(pct) +
             "% " + line;
    }
  }
  if (line.size() > 100) line.resize(100);
  std::printf("\r\033[K%s", line.c_str());
  std::fflush(stdout);
}

// What the command line asked for.
struct SubmitArgs {
  std::string url, spec_path, junit, token;
  bool wait = false, as_json = false;
  double timeout = 3600;  // s, with --wait
};

// Reads the command line into `o`; kExitOk after --help, kExitUsage after a bad option (both
// printed), -1 to go on.
int ParseSubmitArgs(const std::vector<std::string>& args, SubmitArgs& o) {
  if (const char* env = std::getenv("JOINTLAB_TOKEN")) o.token = env;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--help" || a == "-h") {
      std::fputs(kSubmitHelp, stdout);
      return kExitOk;
    }
    if (a == "--wait") {
      o.wait = true;
    } else if (a == "--json") {
      o.as_json = true;
    } else if (a == "--server" || a == "--junit" || a == "--token" || a == "--timeout") {
      if (i + 1 >= args.size()) return Usage(a + " needs a value");
      const std::string& v = args[++i];
      if (a == "--server") o.url = v;
      if (a == "--junit") o.junit = v;
      if (a == "--token") o.token = v;
      if (a == "--timeout") {
        char* end = nullptr;
        o.timeout = std::strtod(v.c_str(), &end);
        if (v.empty() || *end || !(o.timeout > 0) || !std::isfinite(o.timeout))
          return Usage("--timeout: not a number of seconds: " + v);
      }
    } else if (a != "-" && !a.empty() && a[0] == '-') {
      return Usage("unknown option " + a);
    } else if (o.spec_path.empty()) {
      o.spec_path = a;
    } else {
      return Usage("one spec only (got " + o.spec_path + " and " + a + ")");
    }
  }
  if (o.url.empty()) return Usage("give --server URL");
  if (o.spec_path.empty()) return Usage("give a spec file (or - for stdin)");
  if (!o.junit.empty()) o.wait = true;
  while (!o.url.empty() && o.url.back() == '/') o.url.pop_back();
  if (o.url.rfind("http://", 0) != 0 && o.url.rfind("https://", 0) != 0)
    return Usage("--server must be an http:// URL: " + o.url);
  return -1;
}

// The spec's text from its file, or standard input for "-"; false when it cannot be read.
bool ReadSpecText(const std::string& path, std::string& body) {
  std::ostringstream ss;
  if (path == "-") {
    ss << std::cin.rdbuf();
  } else {
    std::ifstream f(path, std::ios::binary);
    if (!f) return false;
    ss << f.rdbuf();
  }
  body = ss.str();
  return true;
}

// Polls the job until it has finished, showing its progress on a terminal; kExitUsage after
// saying why (lost server, timeout, a bad answer), -1 with `doc` the finished job.
int WaitForJob(api::HttpClient& cli, const SubmitArgs& o, const std::string& id, json& doc) {
  const bool tty = ::isatty(STDOUT_FILENO) == 1;
  const double t0 = Mono();
  double pause = 0.1;
  int transport_failures = 0;
  for (;;) {
    const api::HttpReply res = cli.Get("/api/v1/jobs/" + id);
    if (!res.reached) {
      // The server may be restarting: a few retries before giving up.
      if (++transport_failures > 20) {
        if (tty) std::printf("\n");
        std::fprintf(stderr, "jointlab submit: lost %s while waiting: %s\n", o.url.c_str(),
                     res.error.c_str());
        return kExitUsage;
      }
    } else if (res.status != 200) {
      if (tty) std::printf("\n");
      std::fprintf(stderr, "jointlab submit: job %s: %s\n", id.c_str(), res.ErrorText().c_str());
      return kExitUsage;
    } else {
      transport_failures = 0;
      doc = json::parse(res.body, nullptr, false);
      if (!doc.is_object()) {
        std::fprintf(stderr, "jointlab submit: the job document is not JSON\n");
        return kExitUsage;
      }
      if (storage::IsTerminalJobStatus(doc.value("status", ""))) break;
      if (tty) ShowProgress(doc);
    }
    if (Mono() - t0 > o.timeout) {
      if (tty) std::printf("\n");
      std::fprintf(
          stderr, "jointlab submit: job %s is still %s after %g s (see %s/api/v1/jobs/%s)\n",
          id.c_str(), doc.value("status", "?").c_str(), o.timeout, o.url.c_str(), id.c_str());
      return kExitUsage;
    }
    std::this_thread::sleep_for(std::chrono::duration<double>(pause));
    pause = std::min(1.0, pause * 1.5);
  }
  if (tty) std::printf("\r\033[K");
  return -1;
}

// Writes the finished job's JUnit report to o.junit; false after saying why.
bool FetchJunit(api::HttpClient& cli, const SubmitArgs& o, const std::string& id) {
  const api::HttpReply x = cli.Get("/api/v1/jobs/" + id + "/junit.xml");
  if (!x.reached || x.status != 200) {
    std::fprintf(stderr, "jointlab submit: cannot fetch the JUnit report: %s\n",
                 x.ErrorText().c_str());
    return false;
  }
  std::ofstream out(o.junit, std::ios::binary);
  out << x.body;
  if (!out) {
    std::fprintf(stderr, "jointlab submit: cannot write %s\n", o.junit.c_str());
    return false;
  }
  return true;
}

}  // namespace

int JobExitStatus(const json& doc) {
  if (doc.value("status", "") != "succeeded") return kExitJobFailed;
  if (doc.contains("thresholds") && doc["thresholds"].is_object())
    for (auto it = doc["thresholds"].begin(); it != doc["thresholds"].end(); ++it)
      if (!it.value().value("passed", false)) return kExitThresholdMissed;
  return kExitOk;
}

int SubmitCommand(const std::vector<std::string>& args) {
  SubmitArgs o;
  if (const int rc = ParseSubmitArgs(args, o); rc >= 0) return rc;
  std::string body;
  if (!ReadSpecText(o.spec_path, body)) return Usage("cannot read " + o.spec_path);

  api::HttpClient cli(o.url, o.token, 60);
  if (!cli.Valid()) return Usage("not a server URL: " + o.url);
  const api::HttpReply posted = cli.Post("/api/v1/jobs", body);
  if (!posted.reached) {
    std::fprintf(stderr, "jointlab submit: cannot reach %s: %s\n", o.url.c_str(),
                 posted.error.c_str());
    return kExitUsage;
  }
  if (posted.status != 202) {
    std::fprintf(stderr, "jointlab submit: the server refused the spec: %s\n",
                 posted.ErrorText().c_str());
    return kExitUsage;
  }
  json doc = json::parse(posted.body, nullptr, false);
  const std::string id = doc.is_object() ? doc.value("id", "") : "";
  if (id.empty()) {
    std::fprintf(stderr, "jointlab submit: the server's answer has no job id\n");
    return kExitUsage;
  }
  if (!o.wait) {
    std::printf("queued job %s\nresult: %s/api/v1/jobs/%s\nweb: %s/#/job/%s\n", id.c_str(),
                o.url.c_str(), id.c_str(), o.url.c_str(), id.c_str());
    return kExitOk;
  }
  if (const int rc = WaitForJob(cli, o, id, doc); rc >= 0) return rc;
  if (!o.junit.empty() && !FetchJunit(cli, o, id)) return kExitUsage;
  if (o.as_json)
    std::printf("%s\n", doc.dump(2, ' ', false, json::error_handler_t::replace).c_str());
  else
    PrintFigures(doc, o.url);
  return JobExitStatus(doc);
}

}  // namespace jointlab::cli
