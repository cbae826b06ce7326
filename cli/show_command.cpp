// `jointlab show`: fetches a job document from a server and prints its figures.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <thread>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "http_client.h"
#include "jointlab/storage/records.h"

namespace jointlab::cli {

namespace {

using nlohmann::json;

constexpr const char* kShowHelp =
    "usage: jointlab show --server URL [--wait] [--timeout S] [--json] [--token T] JOBID\n"
    "Prints a job's status, metrics, thresholds and the links to its result.\n"
    "  --wait       poll until the job has finished (progress on stderr)\n"
    "  --timeout S  give up waiting after S seconds (default 3600)\n"
    "  --json       print the job document instead\n"
    "Exit status: 0 succeeded (thresholds met), 1 a threshold missed, 2 usage or transport error,\n"
    "3 the job failed or was cancelled.\n";

int Usage(const std::string& msg) {
  std::fprintf(stderr, "jointlab show: %s\n%s", msg.c_str(), kShowHelp);
  return kExitUsage;
}

std::string Num(const json& v) {
  if (!v.is_number()) return "-";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v.get<double>());
  return buf;
}

void Print(const json& d, const std::string& base) {
  const std::string id = d.value("id", "");
  const std::string name = d.value("name", "");
  std::printf("job %s%s%s%s (%s): %s, attempt %d of %d\n", id.c_str(), name.empty() ? "" : " \"",
              name.c_str(), name.empty() ? "" : "\"", d.value("type", "").c_str(),
              d.value("status", "").c_str(), d.value("attempt", 0), d.value("max_attempts", 0));
  if (d.contains("error") && d["error"].is_object())
    std::printf("  error: %s%s%s\n", d["error"].value("field", "").c_str(),
                d["error"].value("field", "").empty() ? "" : ": ",
                d["error"].value("message", "").c_str());
  const bool paper_table = d.value("type", "") == "experiment" && d.contains("spec") &&
                           d.contains("metrics") && d["metrics"].is_object() &&
                           !d["metrics"].empty();
  if (paper_table) PrintPaperTable(d);
  if (d.value("type", "") == "study")
    PrintStudy(d);  // the figures that matter; every metric is in --json
  if (!paper_table && d.contains("metrics") && d["metrics"].is_object() && !d["metrics"].empty()) {
    std::printf("\n  %-44s %14s\n", "metric", "value");
    for (auto it = d["metrics"].begin(); it != d["metrics"].end(); ++it)
      std::printf("  %-44s %14s\n", it.key().c_str(), Num(it.value()).c_str());
  }
  if (d.contains("thresholds") && d["thresholds"].is_object() && !d["thresholds"].empty()) {
    std::printf("\n");
    for (auto it = d["thresholds"].begin(); it != d["thresholds"].end(); ++it) {
      const json& t = it.value();
      std::printf("  threshold %-34s %s %-10s %s (value %s)\n", it.key().c_str(),
                  t.value("kind", "max") == "max" ? "<=" : ">=", Num(t["limit"]).c_str(),
                  t.value("passed", false) ? "passed" : "MISSED", Num(t["value"]).c_str());
    }
  }
  if (d.contains("timing") && d["timing"].is_object() && !d["timing"].empty()) {
    std::printf("\n  timing:");
    for (auto it = d["timing"].begin(); it != d["timing"].end(); ++it)
      std::printf(" %s %s s;", it.key().c_str(), Num(it.value()).c_str());
    std::printf("\n");
  }
  if (d.contains("trajectories") && d["trajectories"].is_array() && !d["trajectories"].empty()) {
    std::printf("\n  trajectories:\n");
    for (const json& t : d["trajectories"])
      std::printf("    %-22s %8lld samples  %s/api/v1/jobs/%s/trajectories/%s?format=csv\n",
                  t.value("name", "").c_str(), static_cast<long long>(t.value("samples", 0)),
                  base.c_str(), id.c_str(), t.value("name", "").c_str());
  }
  if (d.contains("models") && d["models"].is_array() && !d["models"].empty()) {
    std::printf("\n  models:\n");
    for (const json& m : d["models"])
      std::printf("    %-10s %s/api/v1/models/%s\n", m.value("kind", "").c_str(), base.c_str(),
                  m.value("id", "").c_str());
  }
  std::printf("\nresult: %s/api/v1/jobs/%s\n", base.c_str(), id.c_str());
}

// What the command line asked for.
struct ShowArgs {
  std::string url, id, token;
  bool wait = false, as_json = false;
  double timeout = 3600;  // s, with --wait
};

// Reads the command line into `o`; kExitOk after --help, kExitUsage after a bad option (both
// printed), -1 to go on.
int ParseShowArgs(const std::vector<std::string>& args, ShowArgs& o) {
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--help" || a == "-h") {
      std::fputs(kShowHelp, stdout);
      return kExitOk;
    }
    if (a == "--wait") {
      o.wait = true;
    } else if (a == "--json") {
      o.as_json = true;
    } else if (a == "--server" || a == "--token" || a == "--timeout") {
      if (i + 1 >= args.size()) return Usage(a + " needs a value");
      const std::string& v = args[++i];
      if (a == "--server") o.url = v;
      if (a == "--token") o.token = v;
      if (a == "--timeout") {
        char* end = nullptr;
        o.timeout = std::strtod(v.c_str(), &end);
        if (v.empty() || *end || !(o.timeout > 0))
          return Usage("--timeout: not a number of seconds: " + v);
      }
    } else if (!a.empty() && a[0] == '-') {
      return Usage("unknown option " + a);
    } else if (o.id.empty()) {
      o.id = a;
    } else {
      return Usage("one job id only");
    }
  }
  if (o.url.empty() || o.id.empty()) return Usage("give --server URL and a job id");
  while (!o.url.empty() && o.url.back() == '/') o.url.pop_back();
  for (char c : o.id)
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'z'))) return Usage("not a job id: " + o.id);
  return -1;
}

// Fetches the job into `doc`, with --wait until it has finished (its progress on standard
// error); kExitUsage after saying why, -1 with `doc` filled.
int FetchJob(api::HttpClient& cli, const ShowArgs& o, json& doc) {
  const auto t0 = std::chrono::steady_clock::now();
  std::string last_progress;
  for (;;) {
    const api::HttpReply res = cli.Get("/api/v1/jobs/" + o.id);
    if (!res.reached) {
      std::fprintf(stderr, "jointlab show: cannot reach %s: %s\n", o.url.c_str(),
                   res.error.c_str());
      return kExitUsage;
    }
    doc = json::parse(res.body, nullptr, false);
    if (res.status != 200 || !doc.is_object()) {
      const std::string msg =
          doc.is_object() && doc.contains("error") ? doc["error"].value("message", "") : res.body;
      std::fprintf(stderr, "jointlab show: %d: %s\n", res.status, msg.c_str());
      return kExitUsage;
    }
    const std::string status = doc.value("status", "");
    if (!o.wait || storage::IsTerminalJobStatus(status)) return -1;
    std::string progress = status;
    if (doc.contains("progress") && doc["progress"].is_object())
      progress += " " + doc["progress"].value("phase", "") + " iteration " +
                  std::to_string(doc["progress"].value("iteration", 0));
    if (progress != last_progress) {
      std::fprintf(stderr, "  %s\n", progress.c_str());
      last_progress = progress;
    }
    if (std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() > o.timeout) {
      std::fprintf(stderr, "jointlab show: the job is still %s after %g s\n", status.c_str(),
                   o.timeout);
      return kExitUsage;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
  }
}

}  // namespace

int ShowCommand(const std::vector<std::string>& args) {
  ShowArgs o;
  if (const int rc = ParseShowArgs(args, o); rc >= 0) return rc;
  api::HttpClient cli(o.url, o.token, 30);
  if (!cli.Valid()) return Usage("not a server URL: " + o.url);
  json doc;
  if (const int rc = FetchJob(cli, o, doc); rc >= 0) return rc;
  if (o.as_json) {
    std::printf("%s\n", doc.dump(2, ' ', false, json::error_handler_t::replace).c_str());
  } else {
    Print(doc, o.url);
  }
  return JobExitStatus(doc);
}

}  // namespace jointlab::cli
