#include "stored_job.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <mutex>
#include <utility>

namespace jointlab::server {
namespace {

using nlohmann::json;

constexpr size_t kMaxRefLength = 200;

bool IdChar(char c) {
  return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '-' ||
         c == '_';
}

bool NameChar(char c) {
  return IdChar(c) || c == '.';
}

// A series (one stored 2-D array) loaded with its data.
struct Series {
  double dt = 0;
  std::string unit = "rad";
  std::vector<std::string> columns;
  int64_t rows = 0;
  std::vector<double> data;  // column-major

  std::vector<double> Column(const std::string& c) const {
    const auto it = std::find(columns.begin(), columns.end(), c);
    const auto i = static_cast<int64_t>(it - columns.begin());
    const auto b = data.begin() + static_cast<std::ptrdiff_t>(i * rows);
    return std::vector<double>(b, b + static_cast<std::ptrdiff_t>(rows));
  }
};

std::string JoinColumns(const std::vector<std::string>& cols) {
  std::string s;
  for (const auto& c : cols) s += (s.empty() ? "" : ",") + c;
  return s;
}

std::string Describe(const SeriesRef& r) {
  return r.dataset_id.empty() ? "trajectory '" + r.trajectory + "' of job " + r.job_id
                              : "dataset " + r.dataset_id;
}

// What a stored series is, without its data.
struct SeriesMeta {
  std::vector<std::string> columns;
  std::string unit = "rad";  // a job's trajectories are plant runs, in rad
  double dt = 0.0;
  int64_t rows = 0;
};

// The metadata of a stored series. kInvalidArgument naming `field` when it does not exist.
Result<SeriesMeta> MetaOf(const SeriesRef& ref, storage::Store& store, const std::string& field) {
  if (!ref.dataset_id.empty()) {
    auto all = store.ListDatasets();
    if (!all.ok()) return all.status();
    for (const storage::Dataset& d : *all)
      if (d.id == ref.dataset_id) return SeriesMeta{d.columns, d.unit, d.dt, d.rows};
    return Status::Invalid(field, "no dataset '" + ref.dataset_id + "' (see GET /api/v1/datasets)");
  }
  auto trajs = store.ListTrajectories(ref.job_id);
  if (!trajs.ok()) {
    if (trajs.status().code() == StatusCode::kNotFound)
      return Status::Invalid(field, "no job '" + ref.job_id + "'");
    return trajs.status();
  }
  for (const storage::Trajectory& t : *trajs)
    if (t.name == ref.trajectory) return SeriesMeta{t.columns, "rad", t.dt, t.rows};
  std::string names;
  for (const storage::Trajectory& t : *trajs) names += (names.empty() ? "" : ", ") + t.name;
  return Status::Invalid(field, "job " + ref.job_id + " has no trajectory '" + ref.trajectory +
                                    "' (it has: " + (names.empty() ? "none" : names) + ")");
}

// The columns of a stored series without loading its data. kInvalidArgument naming `field`
// when it does not exist.
Result<std::vector<std::string>> ColumnsOf(const SeriesRef& ref, storage::Store& store,
                                           const std::string& field) {
  auto m = MetaOf(ref, store, field);
  if (!m.ok()) return m.status();
  return m->columns;
}

Result<Series> LoadSeries(const SeriesRef& ref, storage::Store& store, const std::string& field) {
  Series s;
  if (!ref.dataset_id.empty()) {
    auto d = store.GetDataset(ref.dataset_id);
    if (!d.ok()) {
      if (d.status().code() == StatusCode::kNotFound)
        return Status::Invalid(field, "no dataset '" + ref.dataset_id + "'");
      return d.status();
    }
    s.dt = d->dt;
    s.unit = d->unit;
    s.columns = std::move(d->columns);
    s.rows = d->rows;
    s.data = std::move(d->data);
    return s;
  }
  auto t = store.GetTrajectory(ref.job_id, ref.trajectory);
  if (!t.ok()) {
    if (t.status().code() == StatusCode::kNotFound)
      return Status::Invalid(field, t.status().message());
    return t.status();
  }
  s.dt = t->dt;
  s.columns = std::move(t->columns);
  s.rows = t->rows;
  s.data = std::move(t->data);
  return s;
}

// Which column of a series a reference reads: r, else u.
Result<std::string> ReferenceColumn(const std::vector<std::string>& cols, const SeriesRef& ref,
                                    const std::string& field) {
  for (const char* c : {"r", "u"})
    if (std::find(cols.begin(), cols.end(), c) != cols.end()) return std::string(c);
  return Status::Invalid(field, Describe(ref) + " has neither an 'r' nor a 'u' column (columns: " +
                                    JoinColumns(cols) + ")");
}

Status NeedColumns(const std::vector<std::string>& cols, const SeriesRef& ref,
                   const std::string& field, std::initializer_list<const char*> need) {
  for (const char* c : need)
    if (std::find(cols.begin(), cols.end(), c) == cols.end())
      return Status::Invalid(
          field, Describe(ref) + " has no '" + c + "' column (columns: " + JoinColumns(cols) + ")");
  return Status::Ok();
}

// A stored model named by a spec field: kInvalidArgument naming `field` when the id is malformed
// or names no model.
Result<storage::Model> StoredModel(const std::string& id, const std::string& field,
                                   storage::Store& store) {
  if (id.size() > kMaxRefLength || !std::all_of(id.begin(), id.end(), IdChar))
    return Status::Invalid(field, "is not a model id");
  auto m = store.GetModel(id);
  if (!m.ok() && m.status().code() == StatusCode::kNotFound)
    return Status::Invalid(field, "no model '" + id + "'");
  return m;
}

// The unit of the model a controller is trained through: rad for an RKNN, a linear_rknn
// model's stored data unit. kInvalidArgument naming `field` for a missing or unusable model.
Result<Unit> TrainingModelUnit(const std::string& id, const std::string& field,
                               storage::Store& store) {
  auto m = StoredModel(id, field, store);
  if (!m.ok()) return m.status();
  if (m->kind != "rknn" && m->kind != "linear_rknn" && m->kind != "joint")
    return Status::Invalid(field, "model " + id + " is a " + m->kind +
                                      " model, not an rknn, linear_rknn or joint model");
  Unit unit = Unit::kRad;
  if (m->kind == "linear_rknn" || m->kind == "joint") {
    const json scaling = json::parse(m->scaling_json, nullptr, false);
    if (!scaling.is_object() || !scaling.contains("unit") || !scaling["unit"].is_string() ||
        !ParseUnit(scaling["unit"].get<std::string>(), unit))
      return Status::Invalid(field, "model " + id + " has no known unit");
  }
  return unit;
}

// A train_controller job's reference must be in its model's unit: a generated reference (an
// angle) only for angle models, a dataset of the model's unit.
Status CheckTrainingReference(const JobSpec& spec, storage::Store& store) {
  auto unit = TrainingModelUnit(spec.model, "model", store);
  if (!unit.ok()) return unit.status();
  const bool angle = *unit == Unit::kRad || *unit == Unit::kDeg;
  // Bounds are named in the model's figure unit: _deg for an angle model, _mm for a linear axis.
  if (angle && (spec.bounds.max_correction_mm > 0 || spec.bounds.max_rate_mm_s > 0))
    return Status::Invalid(spec.bounds.max_correction_mm > 0 ? "controller.max_correction_mm"
                                                             : "controller.max_rate_mm_s",
                           "the model " + spec.model + " is of an angle (" + UnitName(*unit) +
                               "): give the bound in degrees (_deg)");
  if (!angle && (spec.bounds.max_correction_deg > 0 || spec.bounds.max_rate_deg_s > 0))
    return Status::Invalid(spec.bounds.max_correction_deg > 0 ? "controller.max_correction_deg"
                                                              : "controller.max_rate_deg_s",
                           "the model " + spec.model + " is of a linear axis (" + UnitName(*unit) +
                               "): give the bound in millimetres (_mm)");
  if (!spec.reference.dataset_id.empty()) {
    auto ref = ParseSeriesRef(spec.reference.dataset_id, "reference.id");
    if (!ref.ok()) return ref.status();
    auto meta = MetaOf(*ref, store, "reference.id");
    if (!meta.ok()) return meta.status();
    // The model's data unit, with rad the unit of plant runs and of an RKNN.
    if (meta->unit != UnitName(*unit))
      return Status::Invalid("reference.id", Describe(*ref) + " is in " + meta->unit +
                                                 "; the model " + spec.model + " is in " +
                                                 UnitName(*unit));
    return Status::Ok();
  }
  if (!angle && spec.reference.spec.kind != engine::ReferenceKind::kSamples)
    return Status::Invalid("reference", std::string("the model ") + spec.model +
                                            " is of a linear axis (" + UnitName(*unit) +
                                            "): give the reference as samples or a dataset in " +
                                            UnitName(*unit));
  return Status::Ok();
}

Status CheckModel(const std::string& id, const char* kind, const std::string& field,
                  storage::Store& store) {
  if (id.empty()) return Status::Ok();
  auto m = StoredModel(id, field, store);
  if (!m.ok()) return m.status();
  if (m->kind != kind)
    return Status::Invalid(field,
                           "model " + id + " is a " + m->kind + " model, not a " + kind + " model");
  return Status::Ok();
}

Status CheckReference(const ReferenceSection& r, const std::string& prefix, storage::Store& store) {
  if (r.dataset_id.empty()) return Status::Ok();
  const std::string field = prefix + ".id";
  auto ref = ParseSeriesRef(r.dataset_id, field);
  if (!ref.ok()) return ref.status();
  auto cols = ColumnsOf(*ref, store, field);
  if (!cols.ok()) return cols.status();
  auto col = ReferenceColumn(*cols, *ref, field);
  return col.status();
}

Status ResolveReference(ReferenceSection& r, const std::string& prefix, storage::Store& store) {
  if (r.dataset_id.empty()) return Status::Ok();
  const std::string field = prefix + ".id";
  auto ref = ParseSeriesRef(r.dataset_id, field);
  if (!ref.ok()) return ref.status();
  auto s = LoadSeries(*ref, store, field);
  if (!s.ok()) return s.status();
  auto col = ReferenceColumn(s->columns, *ref, field);
  if (!col.ok()) return col.status();
  r.spec.kind = engine::ReferenceKind::kSamples;
  r.spec.dt = s->dt;
  r.spec.values = s->Column(*col);
  r.dataset_id.clear();
  return Status::Ok();
}

// Builds the JSON error document of a status.
json ErrorJson(const Status& st) {
  json e = {{"code", StatusCodeName(st.code())}, {"message", st.message()}};
  if (!st.field().empty()) e["field"] = st.field();
  return e;
}

std::string Dump(const json& j) {
  return j.dump(-1, ' ', false, json::error_handler_t::replace);
}

}  // namespace

Result<SeriesRef> ParseSeriesRef(const std::string& id, const std::string& field) {
  SeriesRef r;
  if (id.empty() || id.size() > kMaxRefLength)
    return Status::Invalid(field, "must be a dataset id or JOBID/TRAJECTORY");
  const auto slash = id.find('/');
  if (slash == std::string::npos) {
    if (!std::all_of(id.begin(), id.end(), IdChar))
      return Status::Invalid(field, "'" + id + "' is not a dataset id (letters, digits, - and _)");
    r.dataset_id = id;
    return r;
  }
  r.job_id = id.substr(0, slash);
  r.trajectory = id.substr(slash + 1);
  if (r.job_id.empty() || r.trajectory.empty() || r.trajectory.find('/') != std::string::npos ||
      !std::all_of(r.job_id.begin(), r.job_id.end(), IdChar) ||
      !std::all_of(r.trajectory.begin(), r.trajectory.end(), NameChar) || r.trajectory[0] == '.')
    return Status::Invalid(field, "'" + id + "' is neither a dataset id nor JOBID/TRAJECTORY");
  return r;
}

Status CheckStoredReferences(const JobSpec& spec, storage::Store& store) {
  JL_RETURN_IF_ERROR(CheckReference(spec.reference, "reference", store));
  if (spec.type == JobType::kIdentify) {
    JL_RETURN_IF_ERROR(
        ForEachRecord(spec, [&](const RecordSection& r, const std::string& at, const char*) {
          return r.kind == RecordSection::Kind::kReference
                     ? CheckReference(r.reference, at + ".reference", store)
                     : Status::Ok();
        }));
    // One unit, one step, long enough: datasets by their stored metadata.
    const Status agree = CheckRecordsAgree(
        spec, [&](const RecordSection& r, const std::string& field) -> Result<RecordFacts> {
          auto ref = ParseSeriesRef(r.dataset_id, field);
          if (!ref.ok()) return ref.status();
          auto meta = MetaOf(*ref, store, field);
          if (!meta.ok()) return meta.status();
          JL_RETURN_IF_ERROR(NeedColumns(meta->columns, *ref, field, {"u", "y"}));
          Unit parsed;
          if (!ParseUnit(meta->unit, parsed))
            return Status::Invalid(field,
                                   Describe(*ref) + " has the unknown unit '" + meta->unit + "'");
          return RecordFacts{meta->unit, meta->dt, meta->rows};
        });
    if (!agree.ok()) return agree;
  }
  if (spec.type == JobType::kSimulate)
    JL_RETURN_IF_ERROR(CheckModel(spec.controller_model, "controller", "controller", store));
  if (spec.type == JobType::kTrainController)
    JL_RETURN_IF_ERROR(CheckTrainingReference(spec, store));
  return Status::Ok();
}

std::vector<std::string> StoredReferenceIds(const JobSpec& spec) {
  std::vector<std::string> ids;
  auto add = [&](const std::string& id) {
    if (!id.empty() && std::find(ids.begin(), ids.end(), id) == ids.end()) ids.push_back(id);
  };
  auto series = [&](const std::string& id) {
    if (id.empty()) return;
    auto ref = ParseSeriesRef(id, "id");
    if (ref.ok()) add(ref->dataset_id.empty() ? ref->job_id : ref->dataset_id);
  };
  series(spec.reference.dataset_id);
  (void)ForEachRecord(spec, [&](const RecordSection& r, const std::string&, const char*) {
    series(r.dataset_id);
    series(r.reference.dataset_id);
    return Status::Ok();
  });
  add(spec.controller_model);
  if (spec.type == JobType::kTrainController) add(spec.model);
  return ids;
}

Result<JobSpec> ResolveStoredInputs(const JobSpec& spec, storage::Store& store) {
  JobSpec s = spec;
  bool changed = !s.reference.dataset_id.empty();
  JL_RETURN_IF_ERROR(ResolveReference(s.reference, "reference", store));
  if (s.type == JobType::kIdentify) {
    const Status resolved =
        ForEachRecord(s, [&](RecordSection& r, const std::string& at, const char*) -> Status {
          if (r.kind == RecordSection::Kind::kReference && !r.reference.dataset_id.empty()) {
            changed = true;
            JL_RETURN_IF_ERROR(ResolveReference(r.reference, at + ".reference", store));
          }
          if (r.kind != RecordSection::Kind::kDataset) return Status::Ok();
          changed = true;
          const std::string field = at + ".id";
          auto ref = ParseSeriesRef(r.dataset_id, field);
          if (!ref.ok()) return ref.status();
          auto series = LoadSeries(*ref, store, field);
          if (!series.ok()) return series.status();
          JL_RETURN_IF_ERROR(NeedColumns(series->columns, *ref, field, {"u", "y"}));
          if (!ParseUnit(series->unit, r.unit))
            return Status::Invalid(field, "has the unknown unit '" + series->unit + "'");
          r.kind = RecordSection::Kind::kSamples;
          r.dt = series->dt;
          r.u = series->Column("u");
          r.y = series->Column("y");
          if (r.name.empty()) r.name = r.dataset_id;
          r.dataset_id.clear();
          return Status::Ok();
        });
    if (!resolved.ok()) return resolved;
  }
  if (!changed) return s;
  // The whole spec again, now with its samples: the checks that needed the data run here.
  auto again = ParseJobSpec(JobSpecToJson(s));
  if (!again.ok()) return again.status();
  return std::move(again).value();
}

Result<ModelOutput> ModelFromRecord(const storage::Model& m) {
  ModelOutput o;
  o.id = m.id;
  o.kind = m.kind;
  o.weights = m.weights;
  auto structure = ParseJsonText(m.structure_json.empty() ? "{}" : m.structure_json);
  if (!structure.ok())
    return Status::Invalid("structure", "model " + m.id + ": stored structure is not JSON");
  auto scaling = ParseJsonText(m.scaling_json.empty() ? "{}" : m.scaling_json);
  if (!scaling.ok())
    return Status::Invalid("scaling", "model " + m.id + ": stored scaling is not JSON");
  o.structure = std::move(*structure);
  o.scaling = std::move(*scaling);
  return o;
}

json StatusToErrorJson(const Status& st) {
  return ErrorJson(st);
}

storage::JobOutcome SucceededOutcome(const std::string& job_id, const JobSpec& spec, JobOutput out,
                                     double now, std::vector<RenderedPlot> plots) {
  storage::JobOutcome o;
  o.status = storage::kStatusSucceeded;
  for (ModelOutput& m : out.models) {
    if (m.id.empty()) m.id = storage::GenerateId(now);
    storage::Model sm;
    sm.id = m.id;
    sm.job_id = job_id;
    sm.kind = m.kind;
    sm.structure_json = Dump(m.structure);
    sm.scaling_json = Dump(m.scaling);
    sm.weights = m.weights;
    o.models.push_back(std::move(sm));
  }
  for (const auto& [name, value] : out.metrics) o.metrics[name] = value;
  json doc = ResultDocument(job_id, spec, out, storage::kStatusSucceeded);
  json listed = json::array();
  for (RenderedPlot& p : plots) {
    listed.push_back({{"name", p.name},
                      {"title", p.title},
                      {"width", p.width},
                      {"height", p.height},
                      {"link", "/api/v1/jobs/" + job_id + "/plots/" + p.name + ".png"}});
    storage::Artifact a;
    a.job_id = job_id;
    a.name = p.name + ".png";
    a.content_type = "image/png";
    a.bytes = std::move(p.png);
    o.artifacts.push_back(std::move(a));
  }
  doc["plots"] = std::move(listed);
  o.result_json = Dump(doc);
  for (engine::Trajectory& t : out.trajectories) {
    storage::Trajectory st;
    st.job_id = job_id;
    st.name = t.name;
    st.dt = t.dt;
    st.columns = t.columns;
    const size_t rows = t.samples();
    st.rows = static_cast<int64_t>(rows);
    st.data.reserve(t.columns.size() * rows);
    for (std::vector<double>& col : t.data) {
      col.resize(rows, std::nan(""));  // a short column would break the shape (never expected)
      st.data.insert(st.data.end(), col.begin(), col.end());
      std::vector<double>().swap(col);
    }
    o.trajectories.push_back(std::move(st));
  }
  return o;
}

storage::JobOutcome UnsuccessfulOutcome(const std::string& job_id, const std::string& type,
                                        const Status& st, const ProgressHistory* history) {
  storage::JobOutcome o;
  const bool cancelled = st.code() == StatusCode::kCancelled;
  o.status = cancelled ? storage::kStatusCancelled : storage::kStatusFailed;
  o.error = st.ToString();
  o.error_code = StatusCodeName(st.code());
  json doc = {{"id", job_id}, {"type", type}, {"status", o.status}, {"error", ErrorJson(st)}};
  if (history && !history->Empty()) doc["progress_history"] = history->Json();
  o.result_json = Dump(doc);
  return o;
}

void ProgressHistory::Add(const Progress& p) {
  if (!std::isfinite(p.objective)) return;  // plant runs report no objective
  std::lock_guard<std::mutex> lock(mu_);
  auto it = std::find_if(stages_.begin(), stages_.end(),
                         [&](const Stage& s) { return s.phase == p.phase && s.stage == p.stage; });
  if (it == stages_.end()) {
    if (stages_.size() >= kMaxStages) return;
    stages_.push_back(Stage{p.phase, p.stage, 0, 1, {}, {}});
    it = stages_.end() - 1;
  }
  Stage& s = *it;
  if (s.seen++ % s.stride != 0) return;
  s.iteration.push_back(p.iteration);
  s.objective.push_back(p.objective);
  if (s.objective.size() >= kPointsPerStage) {  // every other point goes, and so from now on
    size_t w = 0;
    for (size_t r = 0; r < s.objective.size(); r += 2, ++w) {
      s.iteration[w] = s.iteration[r];
      s.objective[w] = s.objective[r];
    }
    s.iteration.resize(w);
    s.objective.resize(w);
    s.stride *= 2;
  }
}

bool ProgressHistory::Empty() const {
  std::lock_guard<std::mutex> lock(mu_);
  return stages_.empty();
}

json ProgressHistory::Json() const {
  std::lock_guard<std::mutex> lock(mu_);
  json out = json::array();
  for (const Stage& s : stages_) {
    json obj = json::array();
    for (double v : s.objective) obj.push_back(v);
    out.push_back(
        {{"phase", s.phase}, {"stage", s.stage}, {"iteration", s.iteration}, {"objective", obj}});
  }
  return out;
}

storage::JobOutcome RunStoredJob(const storage::JobRecord& job, storage::Store& store,
                                 const StoredJobHooks& hooks, double now_for_ids,
                                 bool* cancelled_by_stop) {
  if (cancelled_by_stop) *cancelled_by_stop = false;
  auto doc = ParseJsonText(job.spec_json);
  if (!doc.ok())
    return UnsuccessfulOutcome(
        job.id, job.type,
        Status(StatusCode::kInternal, "stored spec is not JSON: " + doc.status().ToString()));
  auto spec = ParseJobSpec(*doc);
  if (!spec.ok()) return UnsuccessfulOutcome(job.id, job.type, spec.status());
  auto resolved = ResolveStoredInputs(*spec, store);
  if (!resolved.ok()) return UnsuccessfulOutcome(job.id, job.type, resolved.status());

  RunContext ctx;
  // What the job's optimisers reported so far, kept for a job that is cancelled or fails.
  ProgressHistory history;
  ctx.on_progress = [&history, &hooks](const Progress& p) {
    history.Add(p);
    if (hooks.on_progress) hooks.on_progress(p);
  };
  ctx.cancel = hooks.cancel;
  ctx.threads = hooks.threads;
  ctx.load_model = [&store](const std::string& id) -> Result<ModelOutput> {
    auto m = store.GetModel(id);
    if (!m.ok()) return m.status();
    return ModelFromRecord(*m);
  };
  Result<JobOutput> out = Status(StatusCode::kInternal, "not run");
  try {
    out = RunJob(*resolved, ctx);
  } catch (const std::bad_alloc&) {
    out = Status(StatusCode::kInternal, "out of memory while running the job");
  } catch (const std::exception& e) {
    out = Status(StatusCode::kInternal, std::string("unexpected error: ") + e.what());
  } catch (...) {
    out = Status(StatusCode::kInternal, "unexpected error while running the job");
  }
  // A run that returns normally finished its work (the engine reports a stop on the flag as
  // kCancelled), so its result stands even when a cancel arrived at the very end.
  if (!out.ok()) {
    if (out.status().code() == StatusCode::kCancelled && cancelled_by_stop)
      *cancelled_by_stop = true;
    return UnsuccessfulOutcome(job.id, job.type, out.status(), &history);
  }
  std::vector<RenderedPlot> plots;
  if (hooks.render_plots && resolved->plots) {
    try {
      plots = hooks.render_plots(*resolved, *out);
    } catch (...) {
      plots.clear();  // a job's result never depends on its pictures
    }
  }
  return SucceededOutcome(job.id, *spec, std::move(out).value(), now_for_ids, std::move(plots));
}

}  // namespace jointlab::server
