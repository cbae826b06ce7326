// Handlers of what a job produced: trajectories, models and plots.
#include <algorithm>
#include <cstdio>

#include "codecs.h"
#include "model_export.h"
#include "stored_job.h"
#include "study_job.h"

// Last: it includes httplib.h, whose <resolv.h> `_res` macro breaks Eigen headers after it.
#include "api_impl.h"

namespace jointlab::api {

void Api::Impl::ListTrajectories(const Call& c, Response& res) {
  auto store = Store(res);
  if (!store) return;
  auto list = (*store)->ListTrajectories(c.params[0]);
  if (!list.ok()) {
    SendError(res, FromStatus(list.status()));
    return;
  }
  json arr = json::array();
  for (const storage::Trajectory& t : *list) {
    const std::string self = "/api/v1/jobs/" + c.params[0] + "/trajectories/" + t.name;
    arr.push_back({{"name", t.name},
                   {"dt", t.dt},
                   {"columns", t.columns},
                   {"samples", t.rows},
                   {"links", {{"json", self + "?format=json"}, {"csv", self + "?format=csv"}}}});
  }
  SendJson(res, 200, DumpJson({{"job_id", c.params[0]}, {"trajectories", std::move(arr)}}));
}

// The `format` query parameter: json (default) or csv; false after answering 400.
bool Api::Impl::Format(const Call& c, Response& res, bool& csv) {
  const auto it = c.query.find("format");
  csv = false;
  if (it == c.query.end() || it->second == "json") return true;
  if (it->second == "csv") {
    csv = true;
    return true;
  }
  SendError(res, Err(400, codes::kInvalidQuery, "must be json or csv", "format"));
  return false;
}

void Api::Impl::GetTrajectory(const Call& c, Response& res) {
  bool csv = false;
  if (!Format(c, res, csv)) return;
  auto store = Store(res);
  if (!store) return;
  const std::string job = c.params[0], name = c.params[1];
  // The head only (no samples): a missing trajectory answers as it would be read.
  auto probe = (*store)->ReadTrajectoryColumn(job, name, 0, 0, 0);
  if (!probe.ok()) {
    SendError(res, FromStatus(probe.status()));
    return;
  }
  auto list = (*store)->ListTrajectories(job);
  if (!list.ok()) {
    SendError(res, FromStatus(list.status()));
    return;
  }
  std::optional<storage::Trajectory> head;
  for (storage::Trajectory& t : *list)
    if (t.name == name) head = std::move(t);
  if (!head) {
    SendError(res, FromStatus(Status(StatusCode::kNotFound, "no trajectory '" + name + "'")));
    return;
  }
  // Streamed in chunks read from the store as the client takes them: the server never holds
  // the whole trajectory or its text, and a HEAD request reads no samples at all.
  struct Cursor {
    storage::Trajectory head;
    bool csv = false;
    bool started = false;
    int column = 0;   // JSON: the column being written
    int64_t row = 0;  // the next row (CSV) or the next row of `column` (JSON)
  };
  auto cur = std::make_shared<Cursor>();
  cur->head = std::move(*head);
  cur->head.job_id = job;
  cur->csv = csv;
  StorePool* stores = &pool;
  res.status = 200;
  res.set_chunked_content_provider(
      csv ? "text/csv; charset=utf-8" : "application/json",
      [cur, stores](size_t, httplib::DataSink& sink) -> bool {
        constexpr int64_t kRows = 8192;  // rows (CSV) or values (JSON) per chunk
        const storage::Trajectory& h = cur->head;
        const int cols = static_cast<int>(h.columns.size());
        std::string out;
        if (!cur->started) {
          cur->started = true;
          if (cur->csv) {
            for (int k = 0; k < cols; ++k) {
              if (k) out += ',';
              out += h.columns[static_cast<size_t>(k)];
            }
            out += '\n';
          } else {
            json meta = {{"job_id", h.job_id},
                         {"name", h.name},
                         {"dt", h.dt},
                         {"columns", h.columns},
                         {"rows", h.rows}};
            out = DumpJson(meta);
            out.pop_back();
            out += ",\"data\":[";
            if (cols > 0) out += '[';
          }
        }
        auto lease = stores->Acquire();
        if (!lease.ok()) return false;  // the connection is dropped: the client sees a cut
        if (cur->csv) {
          if (cur->row < h.rows) {
            std::vector<std::vector<double>> part(static_cast<size_t>(cols));
            for (int k = 0; k < cols; ++k) {
              auto v = (*lease)->ReadTrajectoryColumn(h.job_id, h.name, k, cur->row, kRows);
              if (!v.ok()) return false;
              part[static_cast<size_t>(k)] = std::move(*v);
            }
            const size_t n = part.empty() ? 0 : part[0].size();
            for (size_t i = 0; i < n; ++i) {
              for (int k = 0; k < cols; ++k) {
                if (k) out += ',';
                AppendNumber(out, part[static_cast<size_t>(k)][i], false);
              }
              out += '\n';
            }
            cur->row += static_cast<int64_t>(n);
          }
          if (!out.empty() && !sink.write(out.data(), out.size())) return false;
          if (cur->row >= h.rows) sink.done();
          return true;
        }
        if (cur->column < cols) {
          auto v = (*lease)->ReadTrajectoryColumn(h.job_id, h.name, cur->column, cur->row, kRows);
          if (!v.ok()) return false;
          for (size_t i = 0; i < v->size(); ++i) {
            if (cur->row + static_cast<int64_t>(i) > 0) out += ',';
            AppendNumber(out, (*v)[i], true);
          }
          cur->row += static_cast<int64_t>(v->size());
          if (cur->row >= h.rows) {
            out += ']';
            ++cur->column;
            cur->row = 0;
            if (cur->column < cols) out += ",[";
          }
        }
        const bool last = cur->column >= cols;
        if (last) out += "]}";
        if (!out.empty() && !sink.write(out.data(), out.size())) return false;
        if (last) sink.done();
        return true;
      });
}

void Api::Impl::ListJobModels(const Call& c, Response& res) {
  auto store = Store(res);
  if (!store) return;
  auto models = (*store)->ListModels(c.params[0]);
  if (!models.ok()) {
    SendError(res, FromStatus(models.status()));
    return;
  }
  json arr = json::array();
  for (const storage::Model& m : *models) arr.push_back(ModelDocument(m));
  SendJson(res, 200, DumpJson({{"job_id", c.params[0]}, {"models", std::move(arr)}}));
}

// An integer query parameter within [lo, hi]; false after answering 400 naming it.
bool Api::Impl::IntQuery(const Call& c, Response& res, const char* key, int lo, int hi, int& v) {
  const auto it = c.query.find(key);
  if (it == c.query.end()) return true;
  const std::string& s = it->second;
  const bool digits = !s.empty() && s.size() <= 6 && std::all_of(s.begin(), s.end(), [](char ch) {
    return ch >= '0' && ch <= '9';
  });
  v = digits ? std::stoi(s) : -1;
  if (v < lo || v > hi) {
    SendError(res, Err(400, codes::kInvalidQuery,
                       "must be an integer number of pixels within " + std::to_string(lo) + ".." +
                           std::to_string(hi),
                       key));
    return false;
  }
  return true;
}

// A strong ETag of some bytes (64-bit FNV-1a), quoted.
std::string Api::Impl::ETagOf(const std::string& salt, const uint8_t* p, size_t n) {
  uint64_t h = 1469598103934665603ull;
  auto mix = [&h](uint8_t b) {
    h ^= b;
    h *= 1099511628211ull;
  };
  for (char ch : salt) mix(static_cast<uint8_t>(ch));
  for (size_t i = 0; i < n; ++i) mix(p[i]);
  char buf[24];
  std::snprintf(buf, sizeof buf, "\"%016llx\"", static_cast<unsigned long long>(h));
  return buf;
}

// Answers 304 when the client already has this version; true when it did.
bool Api::Impl::NotModified(const Call& c, Response& res, const std::string& etag) {
  res.set_header("ETag", etag);
  const std::string inm = c.req.get_header_value("If-None-Match");
  if (inm.empty() || (inm.find(etag) == std::string::npos && inm != "*")) return false;
  res.status = 304;
  return true;
}

void Api::Impl::GetPlot(const Call& c, Response& res) {
  int width = 0, height = 0;
  if (!IntQuery(c, res, "width", kMinPlotPixels, kMaxPlotPixels, width) ||
      !IntQuery(c, res, "height", kMinPlotPixels, kMaxPlotPixels, height))
    return;
  auto store = Store(res);
  if (!store) return;
  auto job = (*store)->GetJob(c.params[0]);
  if (!job.ok()) {
    SendError(res, FromStatus(job.status()));
    return;
  }
  // Plots never change once a job has finished: cached for a day, revalidated by ETag.
  const char* cache = "public, max-age=86400";
  if (width == 0 && height == 0) {
    auto a = (*store)->GetArtifact(c.params[0], c.params[1] + ".png");
    if (!a.ok()) {
      ApiError e = FromStatus(a.status());
      if (a.status().code() == StatusCode::kNotFound)
        e.message = "job " + c.params[0] + " has no plot '" + c.params[1] + "'" +
                    (job->status == storage::kStatusSucceeded
                         ? std::string()
                         : std::string(" (it is ") + job->status +
                               "; plots are drawn when a job succeeds)");
      SendError(res, e);
      return;
    }
    res.set_header("Cache-Control", cache);
    if (NotModified(c, res, ETagOf(a->name, a->bytes.data(), a->bytes.size()))) return;
    res.status = 200;
    res.set_content(std::string(a->bytes.begin(), a->bytes.end()), a->content_type.c_str());
    return;
  }
  // Another size: width and height default to each other's 2:1 share.
  if (width == 0) width = std::clamp(height * 2, kMinPlotPixels, kMaxPlotPixels);
  if (height == 0) height = std::clamp(width / 2, kMinPlotPixels, kMaxPlotPixels);
  const std::string rendition = job->id + "/" + c.params[1] + "@" + std::to_string(width) + "x" +
                                std::to_string(height) + "/" + std::to_string(job->finished_at);
  res.set_header("Cache-Control", cache);
  if (NotModified(c, res, ETagOf(rendition, nullptr, 0))) return;
  if (!plots) {
    SendError(res, Err(503, codes::kUnavailable, "plots cannot be drawn on this server"));
    return;
  }
  auto png = plots->Render(*job, c.params[1], width, height, **store);
  if (!png.ok()) {
    res.headers.erase("ETag");
    res.headers.erase("Cache-Control");
    SendError(res, FromStatus(png.status()));
    return;
  }
  res.status = 200;
  res.set_content(std::string(png->begin(), png->end()), "image/png");
}

void Api::Impl::GetStudyTable(const Call& c, Response& res) {
  bool csv = false;
  if (!Format(c, res, csv)) return;
  auto store = Store(res);
  if (!store) return;
  auto job = (*store)->GetJob(c.params[0]);
  if (!job.ok()) {
    SendError(res, FromStatus(job.status()));
    return;
  }
  if (job->type != server::kStudyType) {
    SendError(res, Err(404, codes::kNotFound,
                       "job " + job->id + " is a " + job->type + " job, not a study"));
    return;
  }
  auto a = (*store)->GetArtifact(job->id, csv ? "study.csv" : "study.json");
  if (!a.ok()) {
    if (a.status().code() == StatusCode::kNotFound)
      SendError(res, Err(409, codes::kConflict,
                         "study " + job->id + " is " + job->status +
                             ": its table is written when it ends; "
                             "GET /api/v1/jobs?parent=" +
                             job->id + " lists its children meanwhile"));
    else
      SendError(res, FromStatus(a.status()));
    return;
  }
  res.status = 200;
  if (csv)
    res.set_header("Content-Disposition", "attachment; filename=\"study-" + job->id + ".csv\"");
  res.set_content(std::string(a->bytes.begin(), a->bytes.end()), a->content_type.c_str());
}

void Api::Impl::GetModel(const Call& c, Response& res) {
  auto store = Store(res);
  if (!store) return;
  auto m = (*store)->GetModel(c.params[0]);
  if (!m.ok()) {
    SendError(res, FromStatus(m.status()));
    return;
  }
  SendJson(res, 200, DumpJson(ModelDocument(*m)));
}

// ?format=onnx|c&precision=double|float&period=S&prefix=P&file=NAME: one file as itself, several as
// a tar archive; every refusal names its query parameter.
void Api::Impl::ExportModel(const Call& c, Response& res) {
  server::ModelExportRequest r;
  const auto q = [&c](const char* k) -> const std::string* {
    const auto it = c.query.find(k);
    return it == c.query.end() ? nullptr : &it->second;
  };
  if (const std::string* f = q("format"); f && !deploy::ParseFormat(*f, r.format)) {
    SendError(res, Err(400, codes::kInvalidQuery, "must be onnx or c", "format"));
    return;
  }
  if (const std::string* p = q("precision"); p && !deploy::ParsePrecision(*p, r.precision)) {
    SendError(res, Err(400, codes::kInvalidQuery, "must be double or float", "precision"));
    return;
  }
  if (const std::string* p = q("period")) {
    char* end = nullptr;
    r.control_period_s = p->empty() || p->size() > 32 ? -1 : std::strtod(p->c_str(), &end);
    if (end == nullptr || *end != '\0' || !(r.control_period_s > 0) ||
        !std::isfinite(r.control_period_s)) {
      SendError(res, Err(400, codes::kInvalidQuery, "must be a number of seconds > 0", "period"));
      return;
    }
  }
  if (const std::string* p = q("prefix")) r.c_prefix = *p;  // judged by the export, by name
  auto store = Store(res);
  if (!store) return;
  auto stored = (*store)->GetModel(c.params[0]);
  if (!stored.ok()) {
    SendError(res, FromStatus(stored.status()));
    return;
  }
  auto m = server::ModelFromRecord(*stored);
  if (!m.ok()) {
    SendError(res, FromStatus(m.status()));
    return;
  }
  r.job_id = stored->job_id;
  auto e = server::ExportStoredModel(*m, r);
  if (!e.ok()) {
    // The request's period is the one parameter the export judges; the rest is the model's.
    ApiError err = FromStatus(e.status());
    if (e.status().field() == "control_period_s" || e.status().field() == "c_prefix") {
      err.status = 400;
      err.code = codes::kInvalidQuery;
      err.field = e.status().field() == "c_prefix" ? "prefix" : "period";
    } else if (e.status().code() == StatusCode::kInvalidArgument) {
      err.status = 409;  // the stored model is what cannot be exported
      err.code = codes::kConflict;
    }
    SendError(res, err);
    return;
  }
  std::string name = server::ExportDownloadName(*m, r, *e);
  std::string type = "application/x-tar", body;
  if (const std::string* want = q("file")) {
    const auto f = std::find_if(e->files.begin(), e->files.end(),
                                [&](const deploy::ExportedFile& x) { return x.name == *want; });
    if (f == e->files.end()) {
      std::string names;
      for (const deploy::ExportedFile& x : e->files) names += (names.empty() ? "" : ", ") + x.name;
      SendError(res, Err(400, codes::kInvalidQuery, "is not a file of this export (" + names + ")",
                         "file"));
      return;
    }
    name = f->name;
    type = f->content_type;
    body = f->bytes;
  } else if (e->files.size() == 1) {
    type = e->files[0].content_type;
    body = e->files[0].bytes;
  } else {
    body = deploy::TarArchive(e->files, static_cast<int64_t>(stored->created_at));
  }
  res.status = 200;
  res.set_header("Content-Disposition", "attachment; filename=\"" + name + "\"");
  res.set_content(std::move(body), type);
}

}  // namespace jointlab::api
