#include "study_job.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <optional>
#include <set>

#include "jointlab/study/table.h"
#include "metric_catalogue.h"
#include "spec.h"
#include "spec_runner.h"

namespace jointlab::server {

using nlohmann::json;

namespace {

std::string Dump(const json& j) {
  return j.dump(-1, ' ', false, json::error_handler_t::replace);
}

// Every path whose last key is "seed" in a filled spec ("rknn.seed", "data[1].reference.seed").
void FindSeeds(const json& v, const std::string& at, std::vector<std::string>& out) {
  if (v.is_object()) {
    for (auto it = v.begin(); it != v.end(); ++it) {
      const std::string p = at.empty() ? it.key() : at + "." + it.key();
      if (it.key() == "seed" && it.value().is_number_integer())
        out.push_back(p);
      else
        FindSeeds(it.value(), p, out);
    }
  } else if (v.is_array()) {
    for (size_t i = 0; i < v.size(); ++i) FindSeeds(v[i], at + "[" + std::to_string(i) + "]", out);
  }
}

Status CheckMetric(const std::string& metric, JobType type, const std::string& field) {
  const MetricInfo* m = FindMetric(metric);
  if (m && std::find(m->types.begin(), m->types.end(), type) != m->types.end()) return Status::Ok();
  std::string names;
  for (const std::string& n : MetricNames(type)) {
    if (names.size() > 300) {
      names += ", ...";
      break;
    }
    names += (names.empty() ? "" : ", ") + n;
  }
  return Status::Invalid(
      field, "'" + metric + "' is not a metric of " + JobTypeName(type) + " jobs (" + names + ")");
}

// Checks the child of one configuration; the error names the configuration's parameters.
Status CheckChild(const PreparedStudy& p, const study::Configuration& c, const std::string& field) {
  const uint64_t seed = study::SeedsOf(p.spec).front();
  const json child = study::ChildSpec(p.spec, c, seed, p.seed_paths);
  auto parsed = ParseJobSpec(child);
  if (parsed.ok()) return Status::Ok();
  std::string values;
  for (size_t i = 0; i < c.values.size(); ++i)
    values += (values.empty() ? "" : ", ") + p.spec.parameters[i].path + "=" + c.values[i].dump();
  return Status::Invalid(
      field, "the child with " + values + " is not a valid job: " + parsed.status().ToString());
}

// The values of one parameter that must each make a valid child: a grid's values, or a
// distribution's ends.
std::vector<json> ValuesToCheck(const study::Domain& d) {
  std::vector<json> v = d.GridValues();
  if (!v.empty()) return v;
  return {json(d.lo), json(d.hi)};
}

Status CheckParameters(const PreparedStudy& p) {
  study::Configuration base;
  for (const study::Parameter& q : p.spec.parameters)
    base.values.push_back(ValuesToCheck(q.domain).front());
  for (size_t i = 0; i < p.spec.parameters.size(); ++i) {
    const study::Parameter& q = p.spec.parameters[i];
    const json here = study::GetPath(p.spec.base, q.path);
    if (here.is_object() || here.is_array())
      return Status::Invalid("parameters." + q.path,
                             "names a section of the base, not a field: sweep its fields");
    if (std::find(p.seed_paths.begin(), p.seed_paths.end(), q.path) != p.seed_paths.end() &&
        !p.spec.seeds.empty())
      return Status::Invalid("parameters." + q.path, "is a seed field, which `seeds` sets");
    for (const json& v : ValuesToCheck(q.domain)) {
      study::Configuration c = base;
      c.values[i] = v;
      JL_RETURN_IF_ERROR(CheckChild(p, c, "parameters." + q.path));
    }
  }
  // A grid's combinations may clash where single values do not (data.from against data.to).
  if (p.spec.method == study::Method::kGrid)
    for (const study::Configuration& c : study::GridConfigurations(p.spec))
      JL_RETURN_IF_ERROR(CheckChild(p, c, "parameters"));
  return Status::Ok();
}

}  // namespace

bool IsStudyDocument(const json& doc) {
  return doc.is_object() && doc.contains("type") && doc["type"] == kStudyType;
}

Result<PreparedStudy> PrepareStudy(const json& doc) {
  auto spec = study::ParseStudySpec(doc, &HigherIsBetter);
  if (!spec.ok()) return spec.status();
  PreparedStudy p;
  p.spec = std::move(*spec);
  auto base = ParseJobSpec(p.spec.base);
  if (!base.ok()) return base.status().WithFieldPrefix("base");
  p.spec.base = JobSpecToJson(*base);
  FindSeeds(p.spec.base, "", p.seed_paths);
  if (!p.spec.seeds.empty() && p.seed_paths.empty())
    return Status::Invalid("seeds", std::string("the base (a ") + JobTypeName(base->type) +
                                        " job) has no seed field to set");
  JL_RETURN_IF_ERROR(CheckMetric(p.spec.objective, base->type, "objective.metric"));
  for (const study::Constraint& k : p.spec.constraints)
    JL_RETURN_IF_ERROR(CheckMetric(k.metric, base->type, "constraints." + k.metric));
  JL_RETURN_IF_ERROR(CheckParameters(p));
  p.filled = study::StudySpecToJson(p.spec);
  return p;
}

Result<PreparedStudy> LoadStudy(const std::string& spec_json) {
  auto doc = ParseJsonText(spec_json);
  if (!doc.ok()) return Status(StatusCode::kInternal, "the stored study is not JSON");
  auto spec = study::ParseStudySpec(*doc, &HigherIsBetter);
  if (!spec.ok())
    return Status(StatusCode::kInternal, "the stored study: " + spec.status().ToString());
  PreparedStudy p;
  p.spec = std::move(*spec);
  FindSeeds(p.spec.base, "", p.seed_paths);
  p.filled = *doc;
  return p;
}

Result<std::vector<storage::NewJob>> ChildJobs(const PreparedStudy& p, const std::string& study_id,
                                               const std::vector<study::Configuration>& add,
                                               int first_index, int max_attempts) {
  std::vector<storage::NewJob> jobs;
  for (size_t k = 0; k < add.size(); ++k) {
    const int index = first_index + static_cast<int>(k);
    for (uint64_t seed : study::SeedsOf(p.spec)) {
      const json child = study::ChildSpec(p.spec, add[k], seed, p.seed_paths);
      auto parsed = ParseJobSpec(child);
      if (!parsed.ok())
        return Status::Invalid("configuration " + std::to_string(index),
                               parsed.status().ToString());
      storage::NewJob nj;
      nj.type = JobTypeName(parsed->type);
      nj.name = parsed->name;
      const json filled = JobSpecToJson(*parsed);
      nj.spec_json = Dump(filled);
      json digest = SpecDigest(filled);
      digest["study"] = {{"id", study_id},
                         {"configuration", index},
                         {"seed", seed},
                         {"parameters", study::ParametersJson(p.spec, add[k])}};
      nj.digest_json = Dump(digest);
      nj.max_attempts = max_attempts;
      nj.parent_id = study_id;
      jobs.push_back(std::move(nj));
    }
  }
  return jobs;
}

Result<std::vector<study::ConfigState>> ReadChildren(storage::Store& store, const PreparedStudy& p,
                                                     const std::string& study_id,
                                                     ChildCache* cache) {
  std::map<int, study::ConfigState> by_index;
  storage::JobFilter f;
  f.parent_id = study_id;
  f.limit = 1000;
  f.documents = false;
  const std::vector<uint64_t> seeds = study::SeedsOf(p.spec);
  for (;;) {
    auto page = store.ListJobs(f);
    if (!page.ok()) return page.status();
    for (const storage::JobRecord& j : page->jobs) {
      const json d = json::parse(j.digest_json, nullptr, false);
      if (!d.is_object() || !d.contains("study") || !d["study"].is_object()) continue;
      const json& s = d["study"];
      const int index = s.value("configuration", -1);
      if (index < 0) continue;
      study::ConfigState& c = by_index[index];
      if (c.config.values.empty() && !p.spec.parameters.empty()) {
        auto conf = study::ConfigurationFrom(p.spec, s.value("parameters", json::object()));
        if (!conf.ok())
          return Status(StatusCode::kInternal, "child " + j.id + ": " + conf.status().ToString());
        c.config = *conf;
      }
      if (cache) {
        const auto hit = cache->ended.find(j.id);
        if (hit != cache->ended.end()) {
          c.children.push_back(hit->second);
          continue;
        }
      }
      study::ChildState ch;
      ch.id = j.id;
      ch.seed = s.value("seed", uint64_t{0});
      ch.status = j.status;
      ch.error = j.error;
      if (j.status == storage::kStatusSucceeded) {
        auto m = store.GetMetrics(j.id);
        if (!m.ok()) return m.status();
        ch.metrics = *m;
      }
      if (cache && storage::IsTerminalJobStatus(j.status)) cache->ended[j.id] = ch;
      c.children.push_back(std::move(ch));
    }
    if (page->next_cursor.empty()) break;
    f.cursor = page->next_cursor;
  }
  std::vector<study::ConfigState> out;
  for (auto& [index, c] : by_index) {
    // Seeds in the study's order.
    std::sort(c.children.begin(), c.children.end(),
              [&](const study::ChildState& a, const study::ChildState& b) {
                const auto ia = std::find(seeds.begin(), seeds.end(), a.seed);
                const auto ib = std::find(seeds.begin(), seeds.end(), b.seed);
                return ia != ib ? ia < ib : a.id < b.id;
              });
    out.push_back(std::move(c));
  }
  return out;
}

namespace {

const render::Color kBlue{31, 119, 180}, kOrange{255, 127, 14}, kGrey{120, 120, 120};

// A parameter value as a number on the plot's axis (list values: their position when they are
// not numbers); log-spaced ones as log10.
bool AxisValue(const study::Parameter& p, const json& v, double& x) {
  if (v.is_number()) {
    x = v.get<double>();
    const bool log = (p.domain.kind == study::Domain::Kind::kRange && p.domain.log) ||
                     p.domain.kind == study::Domain::Kind::kLogUniform;
    if (log) x = x > 0 ? std::log10(x) : NAN;
    return std::isfinite(x);
  }
  const std::vector<json> g = p.domain.GridValues();
  const auto it = std::find(g.begin(), g.end(), v);
  if (it == g.end()) return false;
  x = static_cast<double>(it - g.begin());
  return true;
}

std::string AxisLabel(const study::Parameter& p) {
  const bool log = (p.domain.kind == study::Domain::Kind::kRange && p.domain.log) ||
                   p.domain.kind == study::Domain::Kind::kLogUniform;
  bool numeric = true;
  for (const json& v : p.domain.GridValues()) numeric = numeric && v.is_number();
  if (log) return "log10 " + p.path;
  return numeric ? p.path : p.path + " (position in the list)";
}

double ObjectiveMean(const json& c) {
  return c["objective"].is_object() && c["objective"]["mean"].is_number()
             ? c["objective"]["mean"].get<double>()
             : NAN;
}

render::Panel ParameterPanel(const study::StudySpec& spec, size_t i, const json& configs) {
  const study::Parameter& p = spec.parameters[i];
  std::map<double, std::vector<double>> at;  // x -> every child's objective there (all seeds)
  for (const json& c : configs) {
    double x = 0;
    if (!c["objective"].is_object() || !AxisValue(p, c["parameters"][p.path], x)) continue;
    for (const json& v : c["objective"]["values"])
      if (v.is_number()) at[x].push_back(v.get<double>());
  }
  render::Series mean, lo, hi;
  mean.color = kBlue;
  mean.width_px = 2.5f;
  mean.label = "mean";
  lo.color = hi.color = kGrey;
  lo.dashed = hi.dashed = true;
  lo.label = "min and max";
  for (const auto& [x, ms] : at) {
    double s = 0;
    for (double m : ms) s += m;
    mean.x.push_back(x);
    mean.y.push_back(s / static_cast<double>(ms.size()));
    lo.x.push_back(x);
    lo.y.push_back(*std::min_element(ms.begin(), ms.end()));
    hi.x.push_back(x);
    hi.y.push_back(*std::max_element(ms.begin(), ms.end()));
  }
  render::Panel panel;
  panel.x_label = AxisLabel(p);
  panel.y_label = spec.objective;
  panel.series = {mean, lo, hi};
  if (mean.x.size() == 1) {  // one point: a short flat line so that it shows
    for (render::Series* s : {&panel.series[0], &panel.series[1], &panel.series[2]}) {
      s->x = {s->x[0] - 0.5, s->x[0] + 0.5};
      s->y = {s->y[0], s->y[0]};
    }
  }
  return panel;
}

// The best configuration's objective per seed, sorted: its seed distribution.
std::optional<StandardPlot> SeedPlot(const study::StudySpec& spec, const json& object, int width,
                                     int height) {
  const json& ranking = object["ranking"];
  if (!ranking.is_array() || ranking.empty()) return std::nullopt;
  const json& best = object["configurations"][ranking[0].get<size_t>()]["objective"];
  std::vector<double> v;
  if (best.is_object())
    for (const json& x : best["values"])
      if (x.is_number()) v.push_back(x.get<double>());
  if (v.size() < 2) return std::nullopt;
  std::sort(v.begin(), v.end());
  render::Series s, mean;
  s.color = kBlue;
  s.width_px = 2.5f;
  s.label = "each seed, sorted";
  mean.color = kGrey;
  mean.dashed = true;
  mean.label = "mean";
  double sum = 0;
  for (size_t i = 0; i < v.size(); ++i) {
    s.x.push_back(static_cast<double>(i + 1));
    s.y.push_back(v[i]);
    sum += v[i];
  }
  mean.x = {1.0, static_cast<double>(v.size())};
  mean.y = {sum / static_cast<double>(v.size()), sum / static_cast<double>(v.size())};
  render::Panel panel;
  panel.x_label = "seed, by rank";
  panel.y_label = spec.objective;
  panel.series = {s, mean};
  render::PlotSpec ps;
  ps.width = width;
  ps.height = height;
  ps.title = "the best configuration over its " + std::to_string(v.size()) + " seeds";
  ps.panels = {panel};
  return StandardPlot{"study_seeds", ps.title, ps};
}

}  // namespace

std::vector<StandardPlot> StudyPlots(const study::StudySpec& spec, const json& object, int width,
                                     int height) {
  std::vector<StandardPlot> out;
  const json& configs = object["configurations"];
  const std::string goal = spec.maximize ? "max" : "min";
  if (!spec.parameters.empty()) {
    render::PlotSpec ps;
    ps.width = width;
    ps.height = height;
    ps.title = spec.objective + " (" + goal + ") against each parameter";
    for (size_t i = 0; i < spec.parameters.size() && i < 6; ++i)
      ps.panels.push_back(ParameterPanel(spec, i, configs));
    out.push_back({"study_parameters", ps.title, ps});
  }
  {
    render::Series each, best;
    each.color = kBlue;
    each.label = "each configuration (mean over seeds)";
    best.color = kOrange;
    best.width_px = 2.5f;
    best.label = "best so far";
    double so_far = NAN;
    for (size_t i = 0; i < configs.size(); ++i) {
      const double m = ObjectiveMean(configs[i]);
      if (!std::isfinite(m)) continue;
      if (!std::isfinite(so_far) || (spec.maximize ? m > so_far : m < so_far)) so_far = m;
      each.x.push_back(static_cast<double>(i + 1));
      each.y.push_back(m);
      best.x.push_back(static_cast<double>(i + 1));
      best.y.push_back(so_far);
    }
    render::Panel panel;
    panel.x_label = "configuration, in the order queued";
    panel.y_label = spec.objective;
    panel.series = {each, best};
    render::PlotSpec ps;
    ps.width = width;
    ps.height = height;
    ps.title = "the study's progress";
    ps.panels = {panel};
    if (each.x.size() >= 2) out.push_back({"study_progress", ps.title, ps});
  }
  if (auto s = SeedPlot(spec, object, width, height)) out.push_back(std::move(*s));
  return out;
}

storage::JobOutcome StudyOutcome(const std::string& study_id, const PreparedStudy& p,
                                 const std::vector<study::ConfigState>& configs, bool cancelled,
                                 const PlotDrawer& draw) {
  storage::JobOutcome o;
  const json object = study::StudyObject(p.spec, configs);
  const std::vector<int> ranking = study::Ranking(p.spec, configs);
  const int64_t failed = object["counts"]["failed"].get<int64_t>();
  json doc = {{"id", study_id}, {"type", kStudyType}, {"spec", p.filled}, {"study", object}};
  if (cancelled || ranking.empty()) {
    std::string first_error;
    for (const study::ConfigState& c : configs)
      for (const study::ChildState& ch : c.children)
        if (first_error.empty() && !ch.error.empty()) first_error = ch.id + ": " + ch.error;
    o.status = cancelled ? storage::kStatusCancelled : storage::kStatusFailed;
    o.error = cancelled ? "cancelled: the study and its children"
                        : "no child reported the objective " + p.spec.objective +
                              (first_error.empty() ? "" : " (first error: " + first_error + ")");
    o.error_code = cancelled ? "cancelled" : "failed_precondition";
    doc["error"] = {{"code", o.error_code}, {"message", o.error}};
  } else {
    o.status = storage::kStatusSucceeded;
    const study::Summary best =
        study::MetricSummary(configs[static_cast<size_t>(ranking[0])], p.spec.objective);
    o.metrics["study_best_objective"] = best.mean;
    o.metrics["study_best_objective_ci_low"] = best.ci_low;
    o.metrics["study_best_objective_ci_high"] = best.ci_high;
    o.metrics["study_configurations"] = static_cast<double>(configs.size());
    o.metrics["study_children_failed"] = static_cast<double>(failed);
  }
  doc["status"] = o.status;
  json metrics = json::object();
  for (const auto& [k, v] : o.metrics) metrics[k] = std::isfinite(v) ? json(v) : json(nullptr);
  doc["metrics"] = metrics;
  doc["thresholds"] = object["constraints"];
  // The plots, the table as CSV and the study object as a file.
  std::vector<StandardPlot> plots = StudyPlots(p.spec, object);
  json listed = json::array();
  for (StandardPlot& pl : plots) {
    if (!draw || !pl.spec.Validate().ok()) continue;
    auto png = draw(pl.spec);
    if (!png.ok()) continue;
    listed.push_back({{"name", pl.name},
                      {"title", pl.title},
                      {"width", pl.spec.width},
                      {"height", pl.spec.height},
                      {"link", "/api/v1/jobs/" + study_id + "/plots/" + pl.name + ".png"}});
    o.artifacts.push_back({study_id, pl.name + ".png", "image/png", std::move(*png)});
  }
  doc["plots"] = listed;
  doc["versions"] = Versions();
  const std::string csv = study::StudyCsv(p.spec, configs);
  o.artifacts.push_back(
      {study_id, "study.csv", "text/csv", std::vector<uint8_t>(csv.begin(), csv.end())});
  const std::string table = Dump(object);
  o.artifacts.push_back({study_id, "study.json", "application/json",
                         std::vector<uint8_t>(table.begin(), table.end())});
  o.result_json = Dump(doc);
  return o;
}

std::vector<study::ConfigState> RunStudyInProcess(
    const PreparedStudy& p, const std::function<study::ChildState(const json&)>& run_child,
    const std::function<void(const study::ChildState&, int, int64_t)>& on_child,
    const std::atomic<bool>* cancel) {
  std::vector<study::ConfigState> configs;
  int done = 0;
  for (;;) {
    const study::StudyStep step = study::PlanStudy(p.spec, configs);
    if (step.done || step.add.empty()) break;
    for (const study::Configuration& c : step.add) {
      study::ConfigState st;
      st.config = c;
      for (uint64_t seed : study::SeedsOf(p.spec)) {
        study::ChildState ch;
        ch.seed = seed;
        ch.id = "local-" + std::to_string(done + 1);
        if (cancel && cancel->load()) {
          ch.status = storage::kStatusCancelled;
        } else {
          const study::ChildState r = run_child(study::ChildSpec(p.spec, c, seed, p.seed_paths));
          ch.status = r.status;
          ch.error = r.error;
          ch.metrics = r.metrics;
        }
        ++done;
        if (on_child) on_child(ch, done, p.spec.Jobs());
        st.children.push_back(std::move(ch));
      }
      configs.push_back(std::move(st));
    }
  }
  return configs;
}

}  // namespace jointlab::server
