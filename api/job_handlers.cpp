// Handlers of /api/v1/jobs: submit, list, get, cancel, and the JUnit report and badge of a job.
#include <algorithm>
#include <cctype>
#include <cstdlib>

#include "ci_reports.h"
#include "codecs.h"
#include "job_search.h"
#include "spec.h"
#include "stored_job.h"
#include "study_job.h"

// Last: it includes httplib.h, whose <resolv.h> `_res` macro breaks Eigen headers after it.
#include "api_impl.h"

namespace jointlab::api {

void Api::Impl::SubmitStudy(const json& doc, Response& res) {
  auto study = server::PrepareStudy(doc);
  if (!study.ok()) {
    SendError(res, FromStatus(study.status(), codes::kInvalidSpec));
    return;
  }
  auto store = Store(res);
  if (!store) return;
  // The base's stored references (datasets, models) exist, as for any job.
  auto base = server::ParseJobSpec(study->spec.base);
  storage::NewJob nj;
  if (base.ok()) {
    const Status refs = server::CheckStoredReferences(*base, **store);
    if (!refs.ok()) {
      SendError(res, FromStatus(refs.WithFieldPrefix("base"), codes::kInvalidSpec));
      return;
    }
    nj.requires = server::StoredReferenceIds(*base);
  }
  nj.type = server::kStudyType;
  nj.name = study->spec.name;
  nj.spec_json = DumpJson(study->filled);
  nj.digest_json = DumpJson({{"thresholds", json::object()},
                             {"study",
                              {{"method", study::MethodName(study->spec.method)},
                               {"configurations", study->spec.Configurations()},
                               {"jobs", study->spec.Jobs()},
                               {"objective", study->spec.objective}}}});
  // A study outlives server restarts (each claims it again, spending an attempt).
  nj.max_attempts = 100;
  auto rec = (*store)->CreateJob(nj);
  if (!rec.ok()) {
    SendError(res, FromStatus(rec.status(), codes::kInvalidSpec));
    return;
  }
  if (opts.on_queued) opts.on_queued();
  Publish("job_created", *rec, **store);
  res.set_header("Location", "/api/v1/jobs/" + rec->id);
  SendJson(res, 202, JobDocument(*rec));
}

void Api::Impl::SubmitJob(const Call& c, Response& res) {
  auto doc = server::ParseJsonText(c.req.body, 64);
  if (!doc.ok()) {
    SendError(res, Err(400, codes::kInvalidJson, doc.status().message()));
    return;
  }
  if (server::IsStudyDocument(*doc)) {
    SubmitStudy(*doc, res);
    return;
  }
  auto spec = server::ParseJobSpec(*doc);
  if (!spec.ok()) {
    SendError(res, FromStatus(spec.status(), codes::kInvalidSpec));
    return;
  }
  auto store = Store(res);
  if (!store) return;
  const Status refs = server::CheckStoredReferences(*spec, **store);
  if (!refs.ok()) {
    SendError(res, FromStatus(refs, codes::kInvalidSpec));
    return;
  }
  storage::NewJob nj;
  nj.type = server::JobTypeName(spec->type);
  nj.name = spec->name;
  const json filled = server::JobSpecToJson(*spec);
  nj.spec_json = DumpJson(filled);
  nj.digest_json = DumpJson(server::SpecDigest(filled));
  nj.max_attempts = opts.max_attempts;
  nj.requires = server::StoredReferenceIds(*spec);
  auto rec = (*store)->CreateJob(nj);
  if (!rec.ok()) {
    SendError(res, FromStatus(rec.status(), codes::kInvalidSpec));
    return;
  }
  if (opts.on_queued) opts.on_queued();
  Publish("job_created", *rec, **store);
  res.set_header("Location", "/api/v1/jobs/" + rec->id);
  SendJson(res, 202, JobDocument(*rec));
}

namespace {

// "a,b,c" into names: false unless 1..32 names of 1..64 characters a-z, 0-9, _.
bool SplitMetricNames(const std::string& list, std::vector<std::string>& out) {
  std::string name;
  for (size_t i = 0; i <= list.size(); ++i) {
    if (i < list.size() && list[i] != ',') {
      name += list[i];
      continue;
    }
    const bool ok =
        !name.empty() && name.size() <= 64 && std::all_of(name.begin(), name.end(), [](char ch) {
          return (ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') || ch == '_';
        });
    if (!ok || out.size() >= 32) return false;
    out.push_back(name);
    name.clear();
  }
  return true;
}

}  // namespace

void Api::Impl::ListJobs(const Call& c, Response& res) {
  storage::JobFilter f;
  auto q = [&](const char* k) -> const std::string* {
    const auto it = c.query.find(k);
    return it == c.query.end() ? nullptr : &it->second;
  };
  if (const std::string* s = q("status")) {
    if (!storage::IsValidJobStatus(*s)) {
      SendError(res, Err(400, codes::kInvalidQuery,
                         "must be one of queued, running, succeeded, failed, cancelled", "status"));
      return;
    }
    f.status = *s;
  }
  if (const std::string* s = q("type")) {
    if (*s != "simulate" && *s != "identify" && *s != "train_controller" && *s != "experiment" &&
        *s != server::kStudyType) {
      SendError(res, Err(400, codes::kInvalidQuery,
                         "must be one of simulate, identify, train_controller, experiment, study",
                         "type"));
      return;
    }
    f.type = *s;
  }
  if (const std::string* s = q("parent"); s && *s == "none") {
    f.top_level = true;  // no study's children (no id of ours is 4 characters long)
  } else if (s) {
    const bool ok =
        !s->empty() && s->size() <= 64 && std::all_of(s->begin(), s->end(), [](char ch) {
          return std::isalnum(static_cast<unsigned char>(ch)) != 0;
        });
    if (!ok) {
      SendError(res, Err(400, codes::kInvalidQuery, "must be a job id or none", "parent"));
      return;
    }
    f.parent_id = *s;
  }
  if (const std::string* s = q("name")) f.name_contains = *s;
  if (const std::string* s = q("limit")) {
    const bool digits =
        !s->empty() && s->size() <= 4 &&
        std::all_of(s->begin(), s->end(), [](char ch) { return ch >= '0' && ch <= '9'; });
    const int v = digits ? std::stoi(*s) : 0;
    if (v < 1 || v > 1000) {
      SendError(res, Err(400, codes::kInvalidQuery, "must be an integer within 1..1000", "limit"));
      return;
    }
    f.limit = v;
  }
  if (const std::string* s = q("cursor")) {
    const bool ok =
        !s->empty() && s->size() <= 200 && std::all_of(s->begin(), s->end(), [](char ch) {
          return std::isalnum(static_cast<unsigned char>(ch)) || ch == '.' || ch == '-' ||
                 ch == '_';
        });
    if (!ok) {
      SendError(res, Err(400, codes::kInvalidQuery, "is not a cursor of this API", "cursor"));
      return;
    }
    f.cursor = *s;
  }
  // ?sort=METRIC|name|type|status|created_at&order=asc|desc over the whole store; ?filter= in
  // the search syntax.
  std::string sort_field;  // a job field, or "" (a metric, or the default newest first)
  if (const std::string* s = q("sort"); s) {
    if (*s == "name" || *s == "type" || *s == "status" || *s == "created_at") {
      sort_field = *s;
    } else {
      const bool ok =
          !s->empty() && s->size() <= 128 && std::all_of(s->begin(), s->end(), [](char ch) {
            return std::isalnum(static_cast<unsigned char>(ch)) != 0 || ch == '_';
          });
      if (!ok) {
        SendError(res, Err(400, codes::kInvalidQuery,
                           "must be name, type, status, created_at or a metric name (A-Z, a-z, "
                           "0-9, _; 1..128)",
                           "sort"));
        return;
      }
      f.sort_metric = *s;
    }
  }
  if (const std::string* s = q("order")) {
    if (*s != "asc" && *s != "desc") {
      SendError(res, Err(400, codes::kInvalidQuery, "must be asc or desc", "order"));
      return;
    }
    f.ascending = *s == "asc";
  }
  // Newest first stays the store's default list; any other order of a field is a field sort.
  if (!sort_field.empty() && !(sort_field == "created_at" && !f.ascending))
    f.sort_attribute = sort_field;
  if (f.sort_metric.empty() && f.sort_attribute.empty() && f.ascending) {
    SendError(res, Err(400, codes::kInvalidQuery,
                       "asc needs a field or a metric in sort (the default list is newest first)",
                       "order"));
    return;
  }
  JobSearch search;
  if (const std::string* s = q("filter"); s && !s->empty()) {
    std::string why;
    if (!ParseJobSearch(*s, search, why)) {
      SendError(res, Err(400, codes::kInvalidQuery, why, "filter"));
      return;
    }
    f.conditions = search.conditions;
  }
  // ?metrics=a,b: those metrics of each succeeded job as well (a column chooser's).
  std::vector<std::string> extra;
  const std::string* wanted = q("metrics");
  if (wanted && !SplitMetricNames(*wanted, extra)) {
    SendError(res, Err(400, codes::kInvalidQuery,
                       "must be up to 32 metric names (a-z, 0-9, _; 1..64 characters) "
                       "separated by commas",
                       "metrics"));
    return;
  }
  auto store = Store(res);
  if (!store) return;
  f.documents = false;  // summaries read the digest, never a (possibly large) spec
  auto page = (*store)->ListJobs(f);
  if (!page.ok()) {
    ApiError e = FromStatus(page.status(), codes::kInvalidQuery);
    // The store names a condition by its index: say where it begins in the filter.
    const std::string& field = e.field;
    if (field.rfind("conditions[", 0) == 0) {
      const size_t i = static_cast<size_t>(std::strtoul(field.c_str() + 11, nullptr, 10));
      if (i < search.positions.size())
        e.message = "at position " + std::to_string(search.positions[i]) + ": " + e.message;
      e.field = "filter";
    }
    SendError(res, e);
    return;
  }
  json jobs = json::array();
  for (const storage::JobRecord& j : page->jobs)
    jobs.push_back(Summary(j, **store, wanted ? &extra : nullptr));
  json out = {{"jobs", std::move(jobs)}};
  out["next_cursor"] = page->next_cursor.empty() ? json(nullptr) : json(page->next_cursor);
  SendJson(res, 200, DumpJson(out));
}

void Api::Impl::GetJob(const Call& c, Response& res) {
  auto store = Store(res);
  if (!store) return;
  auto job = (*store)->GetJob(c.params[0]);
  if (!job.ok()) {
    SendError(res, FromStatus(job.status()));
    return;
  }
  SendJson(res, 200, JobDocument(*job));
}

void Api::Impl::CancelJob(const Call& c, Response& res) {
  auto store = Store(res);
  if (!store) return;
  auto job = (*store)->RequestCancel(c.params[0]);
  if (!job.ok()) {
    SendError(res, FromStatus(job.status()));
    return;
  }
  const bool running = job->status == storage::kStatusRunning;
  if (running && opts.on_cancel_running) opts.on_cancel_running(*job);
  Publish(running ? "job_updated" : "job_finished", *job, **store);
  SendJson(res, running ? 202 : 200, JobDocument(*job));
}

bool Api::Impl::CascadeParam(const Call& c, Response& res, bool& cascade, bool& dry_run) {
  for (const auto& [name, flag] : {std::pair<const char*, bool*>{"cascade", &cascade},
                                   std::pair<const char*, bool*>{"dry_run", &dry_run}}) {
    *flag = false;
    const auto it = c.query.find(name);
    if (it == c.query.end()) continue;
    if (it->second != "true" && it->second != "false") {
      SendError(res, Err(400, codes::kInvalidQuery, "must be true or false", name));
      return false;
    }
    *flag = it->second == "true";
  }
  return true;
}

void Api::Impl::SendDeletion(const Result<storage::Deletion>& d, bool dry_run,
                             storage::Store& store, Response& res) {
  if (!d.ok()) {
    SendError(res, FromStatus(d.status(), codes::kInvalidId));
    return;
  }
  if (!dry_run) {
    const json body = {{"deleted", {{"jobs", d->jobs}, {"datasets", d->datasets}}},
                       {"freed_bytes", d->freed_bytes}};
    SendJson(res, 200, DumpJson(body));
    return;
  }
  // Named, so that a prompt can list them as a user knows them.
  json jobs = json::array(), datasets = json::array();
  for (const std::string& id : d->jobs) {
    auto j = store.GetJob(id);
    jobs.push_back({{"id", id},
                    {"name", j.ok() ? json(j->name) : json(nullptr)},
                    {"type", j.ok() ? json(j->type) : json(nullptr)},
                    {"status", j.ok() ? json(j->status) : json(nullptr)}});
  }
  if (!d->datasets.empty()) {
    auto all = store.ListDatasets();
    for (const std::string& id : d->datasets) {
      json name = nullptr;
      if (all.ok())
        for (const storage::Dataset& ds : *all)
          if (ds.id == id) name = ds.name;
      datasets.push_back({{"id", id}, {"name", name}});
    }
  }
  SendJson(
      res, 200,
      DumpJson({{"dry_run", true}, {"would_delete", {{"jobs", jobs}, {"datasets", datasets}}}}));
}

void Api::Impl::DeleteJob(const Call& c, Response& res) {
  bool cascade = false, dry_run = false;
  if (!CascadeParam(c, res, cascade, dry_run)) return;
  auto store = Store(res);
  if (!store) return;
  SendDeletion((*store)->DeleteJob(c.params[0], cascade, dry_run), dry_run, **store, res);
}

// The job document as JSON, or false after answering with the error.
bool Api::Impl::JobJson(const Call& c, Response& res, json& doc) {
  auto store = Store(res);
  if (!store) return false;
  auto job = (*store)->GetJob(c.params[0]);
  if (!job.ok()) {
    SendError(res, FromStatus(job.status()));
    return false;
  }
  doc = json::parse(JobDocument(*job), nullptr, false);
  if (!doc.is_object()) {
    SendError(res, Err(500, codes::kInternal, "the job document of " + job->id + " is corrupt"));
    return false;
  }
  return true;
}

void Api::Impl::GetJunit(const Call& c, Response& res) {
  json doc;
  if (!JobJson(c, res, doc)) return;
  const std::string status = doc.value("status", "");
  if (!storage::IsTerminalJobStatus(status)) {
    SendError(res, Err(409, codes::kConflict,
                       "job " + c.params[0] + " is " + status +
                           "; its JUnit report exists once it has finished"));
    return;
  }
  const std::string host = c.req.get_header_value("Host");
  const std::string url =
      (host.empty() ? std::string() : "http://" + host) + "/api/v1/jobs/" + c.params[0];
  res.status = 200;
  res.set_header("Cache-Control", "no-cache");
  res.set_content(JunitXml(doc, url), "application/xml; charset=utf-8");
}

void Api::Impl::GetBadge(const Call& c, Response& res) {
  std::string metric;
  if (const auto it = c.query.find("metric"); it != c.query.end()) {
    metric = it->second;
    const bool ok = !metric.empty() && metric.size() <= 64 &&
                    std::all_of(metric.begin(), metric.end(), [](char ch) {
                      return (ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') || ch == '_';
                    });
    if (!ok) {
      SendError(res, Err(400, codes::kInvalidQuery,
                         "must be a metric name (lowercase letters, digits and _)", "metric"));
      return;
    }
  }
  json doc;
  if (!JobJson(c, res, doc)) return;
  res.status = 200;
  res.set_header("Cache-Control", "no-cache, max-age=0");
  res.set_content(JobBadgeSvg(doc, metric), "image/svg+xml; charset=utf-8");
}

}  // namespace jointlab::api
