// `jointlab db copy SRC DST`: moves a lab's history from one store to another (SQLite to
// PostgreSQL, typically): datasets first, then every job oldest first with its documents,
// metrics, trajectories, models and artifacts (plots), ids and times kept; then the counts of
// both stores are compared. The destination must be empty and no job of the source running.
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "commands.h"
#include "jointlab/storage/pg_store.h"

namespace jointlab::cli {

namespace {

constexpr const char* kDbHelp =
    "usage: jointlab db copy SRC DST\n"
    "Copies every dataset and job (with its documents, metrics, trajectories, models and plots;\n"
    "ids and times kept) from the store SRC to the empty store DST, then checks the counts.\n"
    "A store is a SQLite path (or sqlite:PATH) or a postgresql://USER@HOST:PORT/DB URL (the\n"
    "password from PGPASSFILE or PGPASSWORD). Stop the source's server first: a running job is\n"
    "refused. Exit 0 copied and checked, 2 bad usage or a store that cannot be used, 3 a copy\n"
    "that failed or whose counts differ.\n";

struct Counts {
  std::map<std::string, int64_t> jobs;  // by status
  int64_t datasets = 0, trajectories = 0, models = 0, artifacts = 0, metrics = 0;
  bool operator==(const Counts& o) const {
    return jobs == o.jobs && datasets == o.datasets && trajectories == o.trajectories &&
           models == o.models && artifacts == o.artifacts && metrics == o.metrics;
  }
};

// Every job id of a store, oldest first.
Result<std::vector<std::string>> AllJobIds(storage::Store& s) {
  std::vector<std::string> ids;
  storage::JobFilter f;
  f.limit = 1000;
  f.documents = false;
  for (;;) {
    auto page = s.ListJobs(f);
    if (!page.ok()) return page.status();
    for (const storage::JobRecord& j : page->jobs) ids.push_back(j.id);
    if (page->next_cursor.empty()) break;
    f.cursor = page->next_cursor;
  }
  return std::vector<std::string>(ids.rbegin(), ids.rend());
}

Result<Counts> Count(storage::Store& s) {
  Counts c;
  auto by_status = s.CountJobsByStatus();
  if (!by_status.ok()) return by_status.status();
  c.jobs = *by_status;
  auto datasets = s.ListDatasets();
  if (!datasets.ok()) return datasets.status();
  c.datasets = static_cast<int64_t>(datasets->size());
  auto ids = AllJobIds(s);
  if (!ids.ok()) return ids.status();
  for (const std::string& id : *ids) {
    auto t = s.ListTrajectories(id);
    auto m = s.ListModels(id);
    auto a = s.ListArtifacts(id);
    auto k = s.GetMetrics(id);
    if (!t.ok() || !m.ok() || !a.ok() || !k.ok())
      return !t.ok() ? t.status() : !m.ok() ? m.status() : !a.ok() ? a.status() : k.status();
    c.trajectories += static_cast<int64_t>(t->size());
    c.models += static_cast<int64_t>(m->size());
    c.artifacts += static_cast<int64_t>(a->size());
    c.metrics += static_cast<int64_t>(k->size());
  }
  return c;
}

// What a finished job stored beside its record, read back for ImportJob.
Result<storage::JobOutcome> ResultsOf(storage::Store& s, const storage::JobRecord& j) {
  storage::JobOutcome o;
  o.status = j.status;
  o.result_json = j.result_json;
  o.error = j.error;
  o.error_code = j.error_code;
  if (!storage::IsTerminalJobStatus(j.status)) return o;
  auto metrics = s.GetMetrics(j.id);
  if (!metrics.ok()) return metrics.status();
  o.metrics = *metrics;
  auto trajectories = s.ListTrajectories(j.id);
  if (!trajectories.ok()) return trajectories.status();
  for (const storage::Trajectory& info : *trajectories) {
    auto t = s.GetTrajectory(j.id, info.name);
    if (!t.ok()) return t.status();
    o.trajectories.push_back(std::move(*t));
  }
  auto models = s.ListModels(j.id);
  if (!models.ok()) return models.status();
  o.models = std::move(*models);
  auto artifacts = s.ListArtifacts(j.id);
  if (!artifacts.ok()) return artifacts.status();
  for (const storage::ArtifactInfo& info : *artifacts) {
    auto a = s.GetArtifact(j.id, info.name);
    if (!a.ok()) return a.status();
    o.artifacts.push_back(std::move(*a));
  }
  return o;
}

std::string Describe(const Counts& c) {
  int64_t jobs = 0;
  for (const auto& [k, v] : c.jobs) jobs += v;
  return std::to_string(jobs) + " jobs, " + std::to_string(c.datasets) + " datasets, " +
         std::to_string(c.trajectories) + " trajectories, " + std::to_string(c.models) +
         " models, " + std::to_string(c.artifacts) + " artifacts, " + std::to_string(c.metrics) +
         " metrics";
}

int Copy(const std::string& from, const std::string& to) {
  for (const std::string* url : {&from, &to})
    if (const Status pw = storage::CheckNoPassword(*url, url == &from ? "SRC" : "DST"); !pw.ok()) {
      std::fprintf(stderr, "jointlab db copy: %s\n", pw.ToString().c_str());
      return kExitUsage;
    }
  auto src = storage::OpenStore(from);
  if (!src.ok()) {
    std::fprintf(stderr, "jointlab db copy: %s: %s\n", from.c_str(),
                 src.status().ToString().c_str());
    return kExitUsage;
  }
  auto dst = storage::OpenStore(to);
  if (!dst.ok()) {
    std::fprintf(stderr, "jointlab db copy: %s: %s\n", to.c_str(), dst.status().ToString().c_str());
    return kExitUsage;
  }
  auto before = Count(**dst);
  if (!before.ok()) {
    std::fprintf(stderr, "jointlab db copy: %s: %s\n", to.c_str(),
                 before.status().ToString().c_str());
    return kExitUsage;
  }
  if (!(*before ==
        Counts{
            {{"cancelled", 0}, {"failed", 0}, {"queued", 0}, {"running", 0}, {"succeeded", 0}}})) {
    std::fprintf(stderr, "jointlab db copy: %s is not empty (%s); copy into an empty store\n",
                 to.c_str(), Describe(*before).c_str());
    return kExitUsage;
  }
  auto running = (*src)->CountJobsByStatus();
  if (running.ok() && running->at("running") > 0) {
    std::fprintf(stderr, "jointlab db copy: %lld jobs of %s are running; stop its server first\n",
                 static_cast<long long>(running->at("running")), from.c_str());
    return kExitUsage;
  }
  auto datasets = (*src)->ListDatasets();
  if (!datasets.ok()) {
    std::fprintf(stderr, "jointlab db copy: %s\n", datasets.status().ToString().c_str());
    return kExitJobFailed;
  }
  for (const storage::Dataset& info : *datasets) {
    auto d = (*src)->GetDataset(info.id);
    const Status st = d.ok() ? (*dst)->ImportDataset(*d) : d.status();
    if (!st.ok()) {
      std::fprintf(stderr, "jointlab db copy: dataset %s: %s\n", info.id.c_str(),
                   st.ToString().c_str());
      return kExitJobFailed;
    }
  }
  auto ids = AllJobIds(**src);
  if (!ids.ok()) {
    std::fprintf(stderr, "jointlab db copy: %s\n", ids.status().ToString().c_str());
    return kExitJobFailed;
  }
  size_t done = 0;
  for (const std::string& id : *ids) {
    auto j = (*src)->GetJob(id);
    if (!j.ok()) {
      std::fprintf(stderr, "jointlab db copy: job %s: %s\n", id.c_str(),
                   j.status().ToString().c_str());
      return kExitJobFailed;
    }
    auto results = ResultsOf(**src, *j);
    const Status st = results.ok() ? (*dst)->ImportJob(*j, *results) : results.status();
    if (!st.ok()) {
      std::fprintf(stderr, "jointlab db copy: job %s: %s\n", id.c_str(), st.ToString().c_str());
      return kExitJobFailed;
    }
    if (++done % 500 == 0)
      std::fprintf(stderr, "jointlab db copy: %zu of %zu jobs\n", done, ids->size());
  }
  auto a = Count(**src);
  auto b = Count(**dst);
  if (!a.ok() || !b.ok() || !(*a == *b)) {
    std::fprintf(stderr, "jointlab db copy: the counts differ: %s has %s, %s has %s\n",
                 from.c_str(), a.ok() ? Describe(*a).c_str() : a.status().ToString().c_str(),
                 to.c_str(), b.ok() ? Describe(*b).c_str() : b.status().ToString().c_str());
    return kExitJobFailed;
  }
  std::printf("copied %s from %s to %s; the counts match\n", Describe(*a).c_str(), from.c_str(),
              to.c_str());
  return kExitOk;
}

}  // namespace

int DbCommand(const std::vector<std::string>& args) {
  if (!args.empty() && (args[0] == "--help" || args[0] == "-h")) {
    std::fputs(kDbHelp, stdout);
    return kExitOk;
  }
  if (args.size() != 3 || args[0] != "copy") {
    std::fprintf(stderr, "jointlab db: expected: copy SRC DST\n%s", kDbHelp);
    return kExitUsage;
  }
  return Copy(args[1], args[2]);
}

}  // namespace jointlab::cli
