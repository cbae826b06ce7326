// Handlers of /api/v1/datasets: upload (CSV, JSON or a MAT file), list, get.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <optional>
#include <set>

#include "codecs.h"
#include "dataset_codecs.h"
#include "jointlab/matfile/mat_import.h"
#include "mat_process.h"
#include "spec.h"

// Last: it includes httplib.h, whose <resolv.h> `_res` macro breaks Eigen headers after it.
#include "api_impl.h"

namespace jointlab::api {
namespace {

constexpr const char* kMatMediaType = "application/x-matlab-data";

// The factor that takes a value in `from` to `to` (angles rad <-> deg, lengths m <-> mm); false
// when one is an angle and the other a length.
bool UnitFactor(server::Unit from, server::Unit to, double& factor) {
  const auto angle = [](server::Unit u) {
    return u == server::Unit::kRad || u == server::Unit::kDeg;
  };
  if (angle(from) != angle(to)) return false;
  const auto in_si = [](server::Unit u) {  // one unit in rad or m
    return u == server::Unit::kDeg ? M_PI / 180.0 : u == server::Unit::kMm ? 1e-3 : 1.0;
  };
  factor = in_si(from) / in_si(to);
  return true;
}

// The factor of ?u_unit= or ?y_unit= (`key`) to the dataset's unit; false with the error.
bool SignalUnit(const std::map<std::string, std::string>& query, const char* key,
                const std::string& unit, double& factor, ApiError& e) {
  factor = 1.0;
  auto it = query.find(key);
  if (it == query.end()) return true;
  server::Unit from, to;
  if (!server::ParseUnit(it->second, from)) {
    e = Err(400, codes::kInvalidQuery,
            "must be one of rad, deg, m, mm (the signal's unit in the file)", key);
    return false;
  }
  server::ParseUnit(unit, to);
  if (!UnitFactor(from, to, factor)) {
    e = Err(400, codes::kInvalidQuery,
            "is " + it->second + ", but the dataset's unit (unit=, default rad) is " + unit +
                ": an angle and a length do not convert",
            key);
    return false;
  }
  return true;
}

// Holds one of the API's MAT import slots (Impl::mat_imports) while it lives, if it got one.
class ImportSlot {
 public:
  ImportSlot(std::atomic<int>& count, int max) : count_(count) {
    int n = count_.load();
    while (n < max && !count_.compare_exchange_weak(n, n + 1)) {
    }
    held_ = n < max;
  }
  ~ImportSlot() {
    if (held_) count_.fetch_sub(1);
  }
  ImportSlot(const ImportSlot&) = delete;
  ImportSlot& operator=(const ImportSlot&) = delete;
  bool held() const { return held_; }

 private:
  std::atomic<int>& count_;
  bool held_ = false;
};

// A MAT-file upload: t, u and y at the query's paths (matfile/), u and y converted to the
// dataset's `unit`. The dataset of a CSV upload of the same record: columns t, u, y. The file
// is read in a child process (mat_process.h) when `child.exe` is set, else in this one.
struct MatUploadPlan {
  matfile::MatSelection sel;
  std::vector<std::string> kept_columns;  // the column of each kept signal
  double fu = 1.0, fy = 1.0;              // u's and y's factors to the dataset's unit
};

// The query's selection of a MAT upload's signals; false with the error in p.error.
bool PlanMatUpload(const std::map<std::string, std::string>& query, double dt,
                   const std::string& unit, size_t max_bytes, MatUploadPlan& plan,
                   DatasetParse& p) {
  matfile::MatSelection& sel = plan.sel;
  std::vector<std::string>& kept_columns = plan.kept_columns;
  const std::pair<const char*, std::string*> paths[] = {
      {"t", &sel.t}, {"u", &sel.u}, {"y", &sel.y}};
  for (const auto& [key, path] : paths)
    if (auto it = query.find(key); it != query.end()) *path = it->second;
  // keep=PATH,PATH: more signals beside u and y, each a column named by its path (characters a
  // column name cannot hold become '_': rec.force[1,:] is the column rec.force_1).
  if (auto it = query.find("keep"); it != query.end()) {
    std::set<std::string> seen = {"t", "u", "y"};
    // Split at the commas outside brackets: a comma inside belongs to the path ("x[1,:]").
    std::vector<std::string> kept_paths(1);
    int depth = 0;
    for (char ch : it->second) {
      depth += ch == '[' ? 1 : ch == ']' ? -1 : 0;
      if (ch == ',' && depth <= 0)
        kept_paths.emplace_back();
      else
        kept_paths.back() += ch;
    }
    for (const std::string& path : kept_paths) {
      std::string column;
      for (char ch : path)
        column +=
            (std::isalnum(static_cast<unsigned char>(ch)) || ch == '_' || ch == '-' || ch == '.')
                ? ch
                : '_';
      while (!column.empty() && column.back() == '_') column.pop_back();
      if (column.empty() || column.size() > 64 || !seen.insert(column).second) {
        p.error =
            Err(400, codes::kInvalidQuery,
                "keeps " + (path.empty() ? std::string("an empty path") : "\"" + path + "\"") +
                    (column.empty() || column.size() > 64
                         ? ", which gives no column name (1 to 64 letters, digits, _ - .)"
                         : ", whose column \"" + column +
                               "\" is taken (t, u, y or another kept signal)"),
                "keep");
        return false;
      }
      sel.keep.push_back(path);
      kept_columns.push_back(column);
    }
  }
  sel.dt = dt;
  sel.max_bytes = max_bytes;
  if (!SignalUnit(query, "u_unit", unit, plan.fu, p.error) ||
      !SignalUnit(query, "y_unit", unit, plan.fy, p.error))
    return false;
  if (const Status st = sel.Validate(); !st.ok()) {
    p.error = Err(400, codes::kInvalidQuery, st.message(), st.field());
    return false;
  }
  return true;
}

// The dataset of a MAT upload's signals: t, u and y converted to `unit`, the kept signals as
// they are.
DatasetParse DatasetOfMat(Result<matfile::MatSignals> read, const MatUploadPlan& plan,
                          const std::string& name, const std::string& unit) {
  DatasetParse p;
  const double fu = plan.fu, fy = plan.fy;
  const std::vector<std::string>& kept_columns = plan.kept_columns;
  if (!read.ok()) {
    p.error = FromStatus(read.status(), codes::kInvalidDataset);
    return p;
  }
  matfile::MatSignals& m = *read;
  const size_t n = m.t.size();
  p.ok = true;
  p.dataset.name = name;
  p.dataset.unit = unit;
  p.dataset.dt = m.dt;
  p.dataset.columns = {"t", "u", "y"};
  p.dataset.rows = static_cast<int64_t>(n);
  p.dataset.data.reserve((3 + m.kept.size()) * n);
  p.dataset.data.insert(p.dataset.data.end(), m.t.begin(), m.t.end());
  for (double v : m.u) p.dataset.data.push_back(v * fu);
  for (double v : m.y) p.dataset.data.push_back(v * fy);
  // The kept signals as stored in the file: no unit is applied (they may be volts or forces).
  for (size_t i = 0; i < m.kept.size() && i < kept_columns.size(); ++i) {
    p.dataset.columns.push_back(kept_columns[i]);
    p.dataset.data.insert(p.dataset.data.end(), m.kept[i].second.begin(), m.kept[i].second.end());
  }
  return p;
}

// A MAT upload held in memory.
DatasetParse ParseMatUpload(const std::map<std::string, std::string>& query,
                            const std::string& body, const std::string& name, double dt,
                            const std::string& unit, size_t max_bytes,
                            const MatProcessOptions& child) {
  DatasetParse p;
  MatUploadPlan plan;
  if (!PlanMatUpload(query, dt, unit, max_bytes, plan, p)) return p;
  return DatasetOfMat(child.exe.empty() ? matfile::ReadMatSignals(body, plan.sel)
                                        : ImportMatInChild(child, body, plan.sel),
                      plan, name, unit);
}

// How a MAT import's (or listing's) child runs under the server's options; exe "" = in this
// process.
template <typename Options>
MatProcessOptions MatChildOf(const Options& opts) {
  MatProcessOptions child;
  child.exe = opts.mat_import_exe;
  child.seconds = opts.mat_import_seconds;
  const size_t max_variable = matfile::MatSelection{}.max_variable_bytes;
  child.memory_mb = opts.mat_import_memory_mb > 0
                        ? opts.mat_import_memory_mb
                        : (2 * max_variable + 2 * opts.max_body_bytes + (size_t{256} << 20)) >> 20;
  return child;
}

// A MAT file's listing as the API answers it.
json MatListingJson(const matfile::MatListing& l) {
  json vars = json::array();
  for (const matfile::MatVariable& v : l.variables)
    vars.push_back(
        {{"path", v.path}, {"class", v.klass}, {"shape", v.dims}, {"numeric", v.numeric}});
  return {{"format", l.format},
          {"variables", std::move(vars)},
          {"total", l.total},
          {"truncated", l.total > l.variables.size()}};
}

// The answer when a body could not be read to its end (the client stopped sending or was too
// slow; the connection layer has its own answers for those it sees first).
ApiError BodyUnread() {
  ApiError e = Err(400, codes::kBadRequest,
                   "the request body ended before its Content-Length or arrived too slowly");
  e.close = true;
  return e;
}

// A MAT upload's (or listing's) body, streamed into `file` as it arrives; false when that
// failed and the answer (503: no room for it; 400: the body did not arrive) is sent.
bool ReceiveMatFile(const Api::Impl::Call& c, Response& res, MatRequestFile& file) {
  const auto no_room = [&]() {
    SendError(res, Err(503, codes::kUnavailable,
                       "the MAT file cannot be received now (" + file.error() + "); retry"));
    return false;
  };
  if (!file.ok()) return no_room();
  if (!(*c.body_reader)([&](const char* data, size_t n) { return file.Append(data, n); })) {
    if (!file.ok()) return no_room();
    SendError(res, BodyUnread());
    return false;
  }
  c.body_read = true;
  return file.Finish() || no_room();
}

// The body of a request whose body is still to be read, read whole into `whole` (else the one
// the server read already); null when it did not arrive (the 400 is sent).
const std::string* WholeBody(const Api::Impl::Call& c, Response& res, std::string& whole) {
  if (!c.body_reader || c.body_read) return &c.req.body;
  whole.reserve(static_cast<size_t>(std::max<long long>(0, Api::Impl::ContentLength(c.req))));
  if (!(*c.body_reader)([&](const char* data, size_t n) {
        whole.append(data, n);
        return true;
      })) {
    SendError(res, BodyUnread());
    return nullptr;
  }
  c.body_read = true;
  return &whole;
}

}  // namespace

void Api::Impl::CreateDataset(const Call& c, Response& res) {
  std::string name;
  double dt = 0;
  if (auto it = c.query.find("name"); it != c.query.end()) {
    if (it->second.size() > 200) {
      SendError(res, Err(400, codes::kInvalidQuery, "is longer than 200 characters", "name"));
      return;
    }
    name = it->second;
  }
  std::string unit;
  if (auto it = c.query.find("unit"); it != c.query.end()) {
    server::Unit u;
    if (!server::ParseUnit(it->second, u)) {
      SendError(res, Err(400, codes::kInvalidQuery,
                         "must be one of rad, deg, m, mm (the unit of u and y)", "unit"));
      return;
    }
    unit = it->second;
  }
  if (auto it = c.query.find("dt"); it != c.query.end()) {
    char* end = nullptr;
    dt = std::strtod(it->second.c_str(), &end);
    if (it->second.empty() || *end != '\0' || !std::isfinite(dt) || dt <= 0) {
      SendError(res, Err(400, codes::kInvalidQuery, "must be a number > 0 (seconds)", "dt"));
      return;
    }
  }
  std::string format;  // the body's: csv, json, mat; "" = from the Content-Type (and the body)
  if (auto it = c.query.find("format"); it != c.query.end()) {
    format = it->second;
    if (format != "csv" && format != "json" && format != "mat") {
      SendError(res, Err(400, codes::kInvalidQuery,
                         "must be csv, json or mat (the body's format; without it the "
                         "Content-Type says)",
                         "format"));
      return;
    }
  }
  const std::string mt = MediaType(c.req);
  const bool is_mat = format == "mat" || (format.empty() && mt == kMatMediaType);
  if (!is_mat) {
    for (const char* key : {"t", "u", "y", "u_unit", "y_unit"})
      if (c.query.count(key)) {
        SendError(res, Err(400, codes::kInvalidQuery,
                           "names a MAT file's variable or unit: give format=mat with it", key));
        return;
      }
    if (c.query.count("keep")) {
      SendError(res, Err(400, codes::kInvalidQuery,
                         "names MAT variables to keep: a CSV or JSON upload keeps every column "
                         "it has already (give format=mat for a MAT file)",
                         "keep"));
      return;
    }
    if (format.empty() && mt == "application/octet-stream") {
      SendError(res, Err(415, codes::kUnsupportedMediaType,
                         "an application/octet-stream body is read as a MAT file only with "
                         "?format=mat (or send Content-Type: application/x-matlab-data)"));
      return;
    }
  }
  // The body: a CSV or a JSON document is parsed as it arrives (in pieces when the server hands
  // it over so); a MAT file goes to a temporary file that the import's child reads (libmatio
  // needs the whole file), or is read whole when no child is configured.
  const bool json_type =
      mt == "application/json" || (mt.size() > 5 && mt.compare(mt.size() - 5, 5, "+json") == 0);
  DatasetParse p;
  if (is_mat) {
    const MatProcessOptions child = MatChildOf(opts);
    const std::string mat_unit = unit.empty() ? "rad" : unit;
    const auto busy = [&res, this]() {
      SendError(res, Err(503, codes::kUnavailable,
                         "at most " + std::to_string(opts.max_mat_imports) +
                             " MAT files are read at once; retry"));
    };
    if (c.body_reader && !c.body_read && !child.exe.empty()) {
      // The file goes to a temporary file as it arrives, and the child reads it from there:
      // the server holds none of it. The import's slot is taken once the body is in.
      MatUploadPlan plan;
      if (!PlanMatUpload(c.query, dt, mat_unit, opts.max_body_bytes, plan, p)) {
        SendError(res, p.error);
        return;
      }
      MatRequestFile file(plan.sel);
      if (!ReceiveMatFile(c, res, file)) return;
      ImportSlot slot(mat_imports, opts.max_mat_imports);
      if (!slot.held()) return busy();
      p = DatasetOfMat(ImportMatRequestFileInChild(child, file.fd(), plan.sel), plan, name,
                       mat_unit);
    } else {
      // In this process (no child configured), or a body the server has read already.
      std::string whole;
      const std::string* body = WholeBody(c, res, whole);
      if (body == nullptr) return;
      ImportSlot slot(mat_imports, opts.max_mat_imports);
      if (!slot.held()) return busy();
      p = ParseMatUpload(c.query, *body, name, dt, mat_unit, opts.max_body_bytes, child);
    }
  } else {
    // Which reader: the format, else the Content-Type (the route takes no other for a body
    // that is not a MAT file).
    const bool as_json = format == "json" || (format.empty() && json_type);
    const size_t length = static_cast<size_t>(std::max<long long>(0, ContentLength(c.req)));
    std::optional<CsvDatasetReader> csv;
    std::optional<JsonDatasetReader> js;
    if (as_json)
      js.emplace(name);
    else
      csv.emplace(name, dt, length);
    auto feed = [&](std::string_view piece) {
      return as_json ? js->Feed(piece) : csv->Feed(piece);
    };
    bool all = true;
    if (c.body_reader && !c.body_read) {
      // Reading stops at the first refusal; the rest of the body is left to the lingering close.
      all = (*c.body_reader)(
          [&](const char* data, size_t n) { return feed(std::string_view(data, n)); });
      if (all) c.body_read = true;
    } else {
      feed(c.req.body);
    }
    if (as_json) {
      p = js->Finish();
      if (p.ok && dt > 0) p.dataset.dt = dt;
    } else {
      p = csv->Finish();
    }
    if (!all && p.ok) {
      SendError(res, BodyUnread());
      return;
    }
  }
  if (!p.ok) {
    SendError(res, p.error);
    return;
  }
  if (!unit.empty()) p.dataset.unit = unit;
  auto store = Store(res);
  if (!store) return;
  auto d = (*store)->CreateDataset(std::move(p.dataset));
  if (!d.ok()) {
    SendError(res, FromStatus(d.status(), codes::kInvalidDataset));
    return;
  }
  res.set_header("Location", "/api/v1/datasets/" + d->id);
  SendJson(res, 201, DumpJson(DatasetInfo(*d)));
}

void Api::Impl::ListDatasets(const Call&, Response& res) {
  auto store = Store(res);
  if (!store) return;
  auto all = (*store)->ListDatasets();
  if (!all.ok()) {
    SendError(res, FromStatus(all.status()));
    return;
  }
  json arr = json::array();
  for (const storage::Dataset& d : *all) arr.push_back(DatasetInfo(d));
  SendJson(res, 200, DumpJson({{"datasets", std::move(arr)}}));
}

void Api::Impl::GetDataset(const Call& c, Response& res) {
  const bool with_data = c.query.count("format") > 0;
  bool csv = false;
  if (!Format(c, res, csv)) return;
  const std::optional<storage::Dataset> d = LoadDataset(c.params[0], res);
  if (!d) return;
  if (!with_data) {
    SendJson(res, 200, DumpJson(DatasetInfo(*d)));
  } else if (csv) {
    res.status = 200;
    res.set_content(ArrayCsv(d->columns, d->rows, d->data), "text/csv; charset=utf-8");
  } else {
    json meta = DatasetInfo(*d);
    meta.erase("columns");
    meta.erase("rows");
    SendJson(res, 200, ArrayJson(meta, d->columns, d->rows, d->data));
  }
}

void Api::Impl::GetDatasetSignals(const Call& c, Response& res) {
  const std::optional<storage::Dataset> d = LoadDataset(c.params[0], res);
  if (d) SendJson(res, 200, DumpJson(DatasetSignals(*d)));
}

std::optional<storage::Dataset> Api::Impl::LoadDataset(const std::string& id, Response& res) {
  auto store = Store(res);
  if (!store) return std::nullopt;
  auto d = (*store)->GetDataset(id);
  if (!d.ok()) {
    SendError(res, FromStatus(d.status()));
    return std::nullopt;
  }
  return std::move(*d);
}

void Api::Impl::DeleteDataset(const Call& c, Response& res) {
  bool cascade = false, dry_run = false;
  if (!CascadeParam(c, res, cascade, dry_run)) return;
  auto store = Store(res);
  if (!store) return;
  SendDeletion((*store)->DeleteDataset(c.params[0], cascade, dry_run), dry_run, **store, res);
}

// POST /api/v1/datasets/mat-variables: the variables of the MAT file in the body, with their
// class and shape, for a user (the web UI's dataset page) to pick t, u and y from; nothing is
// stored. The file goes through the import's child and slots, as an upload does.
void Api::Impl::ListMatFile(const Call& c, Response& res) {
  const MatProcessOptions child = MatChildOf(opts);
  matfile::MatSelection sel;
  sel.max_bytes = opts.max_body_bytes;
  const auto busy = [&res, this]() {
    SendError(res, Err(503, codes::kUnavailable,
                       "at most " + std::to_string(opts.max_mat_imports) +
                           " MAT files are read at once; retry"));
  };
  Result<matfile::MatListing> l = Status(StatusCode::kInternal, "not listed");
  if (c.body_reader && !c.body_read && !child.exe.empty()) {
    MatRequestFile file(sel, true);
    if (!ReceiveMatFile(c, res, file)) return;
    ImportSlot slot(mat_imports, opts.max_mat_imports);
    if (!slot.held()) return busy();
    l = ListMatRequestFileInChild(child, file.fd(), sel.max_bytes);
  } else {
    std::string whole;
    const std::string* body = WholeBody(c, res, whole);
    if (body == nullptr) return;
    ImportSlot slot(mat_imports, opts.max_mat_imports);
    if (!slot.held()) return busy();
    l = child.exe.empty() ? matfile::ListMatVariables(*body, sel.max_bytes)
                          : ListMatInChild(child, *body, sel.max_bytes);
  }
  if (!l.ok()) {
    SendError(res, FromStatus(l.status(), codes::kInvalidDataset));
    return;
  }
  SendJson(res, 200, DumpJson(MatListingJson(*l)));
}

}  // namespace jointlab::api
