// `jointlab gc`: deletes a server's old finished jobs through its API, keeping the newest N or
// those created since a date, and never what a kept job refers to.
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "commands.h"
#include "http_client.h"
#include "jointlab/storage/records.h"

namespace jointlab::cli {

namespace {

using nlohmann::json;

constexpr const char* kGcHelp =
    "usage: jointlab gc --server URL (--keep N | --before DATE) [--dry-run]\n"
    "                   [--token T | --token-file FILE]\n"
    "Deletes finished jobs (succeeded, failed, cancelled) with everything they stored: those\n"
    "beyond the newest N jobs, or created before DATE, or both when both are given; the newest\n"
    "of them first. A job that a kept job refers to (its model, its trajectory, its parent) is\n"
    "kept and named. Queued and running jobs are never deleted, nor datasets\n"
    "(DELETE /api/v1/datasets/ID does that).\n"
    "  --keep N      keep the newest N jobs, whatever their status (N >= 0)\n"
    "  --before DATE delete only jobs created before DATE: YYYY-MM-DD or YYYY-MM-DDTHH:MM:SSZ "
    "(UTC)\n"
    "  --dry-run     list what would be deleted, delete nothing\n"
    "Exit status: 0 done (kept jobs included), 2 usage or transport error.\n";

int Usage(const std::string& msg) {
  std::fprintf(stderr, "jointlab gc: %s\n%s", msg.c_str(), kGcHelp);
  return kExitUsage;
}

// Unix seconds of "YYYY-MM-DD" or "YYYY-MM-DDTHH:MM:SS[Z]" (UTC), or -1.
double ParseDate(const std::string& s) {
  std::tm tm{};
  int y = 0, mo = 0, d = 0, h = 0, mi = 0, sec = 0;
  char tail = 0;
  const int n =
      std::sscanf(s.c_str(), "%4d-%2d-%2dT%2d:%2d:%2d%c", &y, &mo, &d, &h, &mi, &sec, &tail);
  const bool date_only = n == 3 && s.size() == 10;
  const bool full = (n == 6 && s.size() == 19) || (n == 7 && tail == 'Z' && s.size() == 20);
  if (!date_only && !full) return -1;
  if (mo < 1 || mo > 12 || d < 1 || d > 31 || h > 23 || mi > 59 || sec > 60 || y < 1970) return -1;
  tm.tm_year = y - 1900;
  tm.tm_mon = mo - 1;
  tm.tm_mday = d;
  tm.tm_hour = h;
  tm.tm_min = mi;
  tm.tm_sec = sec;
  const time_t t = timegm(&tm);
  return t < 0 ? -1 : static_cast<double>(t);
}

// What the command line asked for.
struct GcArgs {
  std::string url, token, token_file;
  long keep = -1;      // keep the newest N (-1: no count)
  double before = -1;  // delete only jobs created before this, unix s (-1: no date)
  bool dry_run = false;
};

// Reads the command line (and the token file) into `o`; kExitOk after --help, kExitUsage after
// a bad option (both printed), -1 to go on.
int ParseGcArgs(const std::vector<std::string>& args, GcArgs& o) {
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--help" || a == "-h") {
      std::fputs(kGcHelp, stdout);
      return kExitOk;
    }
    if (a == "--dry-run") {
      o.dry_run = true;
    } else if (a == "--server" || a == "--token" || a == "--token-file" || a == "--keep" ||
               a == "--before") {
      if (i + 1 >= args.size()) return Usage(a + " needs a value");
      const std::string& v = args[++i];
      if (a == "--server") o.url = v;
      if (a == "--token") o.token = v;
      if (a == "--token-file") o.token_file = v;
      if (a == "--keep") {
        char* end = nullptr;
        o.keep = std::strtol(v.c_str(), &end, 10);
        if (v.empty() || *end || o.keep < 0) return Usage("--keep: not a count >= 0: " + v);
      }
      if (a == "--before") {
        o.before = ParseDate(v);
        if (o.before < 0) return Usage("--before: not YYYY-MM-DD or YYYY-MM-DDTHH:MM:SSZ: " + v);
      }
    } else {
      return Usage("unknown argument " + a);
    }
  }
  if (o.url.empty()) return Usage("give --server URL");
  if (o.keep < 0 && o.before < 0) return Usage("give --keep N or --before DATE (or both)");
  if (!o.token_file.empty()) {
    std::ifstream f(o.token_file);
    if (!f) return Usage("cannot read --token-file " + o.token_file);
    o.token.assign(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
    while (!o.token.empty() && (o.token.back() == '\n' || o.token.back() == '\r'))
      o.token.pop_back();
  }
  while (!o.url.empty() && o.url.back() == '/') o.url.pop_back();
  return -1;
}

// Every job, newest first, into `candidates` (id, type): the finished ones past the kept ones.
// `seen` counts all jobs. False after saying why.
bool ListCandidates(api::HttpClient& cli, const GcArgs& o,
                    std::vector<std::pair<std::string, std::string>>& candidates, long& seen) {
  seen = 0;
  std::string cursor;
  for (;;) {
    const api::HttpReply r =
        cli.Get("/api/v1/jobs?limit=1000" + (cursor.empty() ? "" : "&cursor=" + cursor));
    if (!r.reached || r.status != 200) {
      std::fprintf(stderr, "jointlab gc: listing the jobs of %s: %s\n", o.url.c_str(),
                   r.ErrorText().c_str());
      return false;
    }
    const json page = json::parse(r.body, nullptr, false);
    if (!page.is_object() || !page.contains("jobs") || !page["jobs"].is_array()) {
      std::fprintf(stderr, "jointlab gc: %s answered a list that is not one\n", o.url.c_str());
      return false;
    }
    for (const json& j : page["jobs"]) {
      ++seen;
      const std::string status = j.value("status", "");
      const double created = j.contains("created_at") && j["created_at"].is_number()
                                 ? j["created_at"].get<double>()
                                 : 0.0;
      const bool old_enough = o.keep < 0 || seen > o.keep;
      const bool before_date = o.before < 0 || created < o.before;
      if (old_enough && before_date && storage::IsTerminalJobStatus(status))
        candidates.push_back({j.value("id", ""), j.value("type", "")});
    }
    if (!page.contains("next_cursor") || !page["next_cursor"].is_string()) break;
    cursor = page["next_cursor"].get<std::string>();
  }
  return true;
}

}  // namespace

int GcCommand(const std::vector<std::string>& args) {
  GcArgs o;
  if (const int rc = ParseGcArgs(args, o); rc >= 0) return rc;
  api::HttpClient cli(o.url, o.token, 120);
  if (!cli.Valid()) return Usage("not a server URL: " + o.url);
  std::vector<std::pair<std::string, std::string>> candidates;  // id, type
  long seen = 0;
  if (!ListCandidates(cli, o, candidates, seen)) return kExitUsage;

  long deleted = 0, kept = 0;
  long long freed = 0;
  for (const auto& [id, type] : candidates) {
    if (o.dry_run) {
      std::printf("would delete %s (%s)\n", id.c_str(), type.c_str());
      continue;
    }
    const api::HttpReply r = cli.Delete("/api/v1/jobs/" + id);
    if (!r.reached) {
      std::fprintf(stderr, "jointlab gc: cannot reach %s: %s\n", o.url.c_str(), r.error.c_str());
      return kExitUsage;
    }
    if (r.status == 200) {
      ++deleted;
      const json d = json::parse(r.body, nullptr, false);
      if (d.is_object()) freed += d.value("freed_bytes", 0LL);
    } else if (r.status == 409 || r.status == 404) {
      // Referred to by a kept job (or gone meanwhile): kept, and said why.
      ++kept;
      std::printf("kept %s: %s\n", id.c_str(), r.ErrorText().c_str());
    } else {
      std::fprintf(stderr, "jointlab gc: deleting %s: %s\n", id.c_str(), r.ErrorText().c_str());
      return kExitUsage;
    }
  }
  if (o.dry_run)
    std::printf("%zu of %ld jobs would be deleted (dry run)\n", candidates.size(), seen);
  else
    std::printf("deleted %ld of %ld jobs, kept %ld that newer jobs refer to; %.1f MiB given back\n",
                deleted, seen, kept, static_cast<double>(freed) / (1024.0 * 1024.0));
  return kExitOk;
}

}  // namespace jointlab::cli
