#include "jointlab/study/study.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <set>

#include "jointlab/study/bayes.h"
#include "sampling.h"

namespace jointlab::study {

using detail::Number;
using nlohmann::json;

const char* MethodName(Method m) {
  switch (m) {
    case Method::kGrid:
      return "grid";
    case Method::kRandom:
      return "random";
    case Method::kBayesian:
      return "bayesian";
  }
  return "grid";
}

namespace {

constexpr int kMaxParameters = 16;
constexpr int kMaxValues = 1000;
constexpr int kMaxSeeds = 1000;

bool ValidPathSyntax(const std::string& p) {
  if (p.empty() || p.size() > 200) return false;
  size_t i = 0;
  while (i < p.size()) {
    const size_t b = i;
    while (i < p.size() && (std::isalnum(static_cast<unsigned char>(p[i])) || p[i] == '_')) ++i;
    if (i == b) return false;
    while (i < p.size() && p[i] == '[') {
      const size_t d = ++i;
      while (i < p.size() && std::isdigit(static_cast<unsigned char>(p[i]))) ++i;
      if (i == d || i >= p.size() || p[i] != ']' || i - d > 6) return false;
      ++i;
    }
    if (i == p.size()) return true;
    if (p[i] != '.') return false;
    ++i;
    if (i == p.size()) return false;
  }
  return true;
}

// Splits "a.b[2].c" into keys and indices: ("a", -1), ("b", -1), ("", 2), ("c", -1).
std::vector<std::pair<std::string, int>> Steps(const std::string& path) {
  std::vector<std::pair<std::string, int>> out;
  size_t i = 0;
  while (i < path.size()) {
    if (path[i] == '.') {
      ++i;
      continue;
    }
    if (path[i] == '[') {
      const size_t e = path.find(']', i);
      out.emplace_back("", std::stoi(path.substr(i + 1, e - i - 1)));
      i = e + 1;
      continue;
    }
    size_t e = i;
    while (e < path.size() && path[e] != '.' && path[e] != '[') ++e;
    out.emplace_back(path.substr(i, e - i), -1);
    i = e;
  }
  return out;
}

Result<std::pair<double, double>> Interval(const json& v, const std::string& at, bool positive) {
  if (!v.is_array() || v.size() != 2 || !v[0].is_number() || !v[1].is_number())
    return Status::Invalid(at, "must be [low, high], two numbers");
  const double lo = v[0].get<double>(), hi = v[1].get<double>();
  if (!std::isfinite(lo) || !std::isfinite(hi) || !(lo < hi))
    return Status::Invalid(at, "must be [low, high] with low < high, both finite");
  if (positive && !(lo > 0)) return Status::Invalid(at, "needs 0 < low (a logarithmic scale)");
  return std::make_pair(lo, hi);
}

Status ValueList(const json& v, const std::string& at, std::vector<json>& out) {
  if (!v.is_array() || v.empty() || v.size() > kMaxValues)
    return Status::Invalid(at, "must be a list of 1.." + std::to_string(kMaxValues) + " values");
  for (size_t i = 0; i < v.size(); ++i) {
    if (v[i].is_null()) return Status::Invalid(at + "[" + std::to_string(i) + "]", "is null");
    for (size_t j = 0; j < i; ++j)
      if (v[j] == v[i])
        return Status::Invalid(at + "[" + std::to_string(i) + "]",
                               "repeats " + v[i].dump() + " (each value once)");
    out.push_back(v[i]);
  }
  return Status::Ok();
}

Status CheckKeys(const json& obj, const std::string& at, const std::set<std::string>& allowed) {
  for (auto it = obj.begin(); it != obj.end(); ++it)
    if (!allowed.count(it.key()))
      return Status::Invalid(at.empty() ? it.key() : at + "." + it.key(), "is not a known field");
  return Status::Ok();
}

Result<Domain> ParseRange(const json& v, const std::string& at) {
  Domain d;
  d.kind = Domain::Kind::kRange;
  JL_RETURN_IF_ERROR(CheckKeys(v, at, {"range", "count", "log", "integer"}));
  if (v.contains("log")) {
    if (!v["log"].is_boolean()) return Status::Invalid(at + ".log", "must be true or false");
    d.log = v["log"].get<bool>();
  }
  if (v.contains("integer")) {
    if (!v["integer"].is_boolean())
      return Status::Invalid(at + ".integer", "must be true or false");
    d.integer = v["integer"].get<bool>();
  }
  auto iv = Interval(v["range"], at + ".range", d.log);
  if (!iv.ok()) return iv.status();
  d.lo = iv->first;
  d.hi = iv->second;
  if (!v.contains("count") || !v["count"].is_number_integer())
    return Status::Invalid(at + ".count", "is required: an integer within 2..1000");
  const int64_t count = v["count"].get<int64_t>();
  if (count < 2 || count > kMaxValues)
    return Status::Invalid(at + ".count", "must be within 2..1000");
  d.count = static_cast<int>(count);
  const std::vector<json> g = d.GridValues();
  for (size_t i = 1; i < g.size(); ++i)
    if (g[i] == g[i - 1])
      return Status::Invalid(at + ".count", "gives repeated integers (" + g[i].dump() +
                                                "); fewer points or a wider range");
  return d;
}

Result<Domain> ParseDomain(const json& v, const std::string& at) {
  Domain d;
  if (v.is_array()) {
    JL_RETURN_IF_ERROR(ValueList(v, at, d.values));
    return d;
  }
  if (!v.is_object())
    return Status::Invalid(at,
                           "must be a list of values or an object (values, range, uniform, "
                           "log_uniform, int, choice)");
  int kinds = 0;
  for (const char* k : {"values", "range", "uniform", "log_uniform", "int", "choice"})
    kinds += v.contains(k) ? 1 : 0;
  if (kinds != 1)
    return Status::Invalid(at,
                           "needs exactly one of values, range, uniform, log_uniform, int, "
                           "choice");
  if (v.contains("range")) return ParseRange(v, at);
  JL_RETURN_IF_ERROR(CheckKeys(v, at, {"values", "uniform", "log_uniform", "int", "choice"}));
  if (v.contains("values") || v.contains("choice")) {
    d.kind = v.contains("values") ? Domain::Kind::kValues : Domain::Kind::kChoice;
    const char* k = v.contains("values") ? "values" : "choice";
    JL_RETURN_IF_ERROR(ValueList(v[k], at + "." + k, d.values));
    return d;
  }
  const char* k = v.contains("uniform")       ? "uniform"
                  : v.contains("log_uniform") ? "log_uniform"
                                              : "int";
  d.kind = v.contains("uniform")       ? Domain::Kind::kUniform
           : v.contains("log_uniform") ? Domain::Kind::kLogUniform
                                       : Domain::Kind::kInt;
  auto iv = Interval(v[k], at + "." + k, d.kind == Domain::Kind::kLogUniform);
  if (!iv.ok()) return iv.status();
  d.lo = iv->first;
  d.hi = iv->second;
  if (d.kind == Domain::Kind::kInt &&
      (std::floor(d.lo) != d.lo || std::floor(d.hi) != d.hi || d.hi - d.lo > 1e9))
    return Status::Invalid(at + ".int", "must be two integers [low, high], at most 1e9 apart");
  return d;
}

Status ParseParameters(const json& doc, StudySpec& s) {
  if (!doc.contains("parameters")) return Status::Ok();
  const json& p = doc["parameters"];
  if (!p.is_object())
    return Status::Invalid("parameters", "must be an object: {\"path\": values, ...}");
  if (p.size() > kMaxParameters) return Status::Invalid("parameters", "at most 16 parameters");
  for (auto it = p.begin(); it != p.end(); ++it) {
    const std::string at = "parameters." + it.key();
    if (!ValidPathSyntax(it.key()))
      return Status::Invalid(at,
                             "is not a spec path (keys joined by dots, [N] for a list item: "
                             "\"rknn.hidden.f\", \"data[1].from\")");
    if (it.key() == "type" || it.key() == "name")
      return Status::Invalid(at, "the job's type and name are not swept");
    auto d = ParseDomain(it.value(), at);
    if (!d.ok()) return d.status();
    s.parameters.push_back({it.key(), *d});
  }
  return Status::Ok();
}

Status ParseSeeds(const json& doc, StudySpec& s) {
  if (!doc.contains("seeds")) return Status::Ok();
  const json& v = doc["seeds"];
  if (v.is_number_integer()) {
    const int64_t n = v.get<int64_t>();
    if (n < 1 || n > kMaxSeeds)
      return Status::Invalid("seeds", "a count must be within 1..1000 (seeds 1..N)");
    for (int64_t k = 1; k <= n; ++k) s.seeds.push_back(static_cast<uint64_t>(k));
    return Status::Ok();
  }
  if (!v.is_array() || v.empty() || v.size() > kMaxSeeds)
    return Status::Invalid("seeds", "must be a count (1..1000) or a list of 1..1000 seeds");
  for (size_t i = 0; i < v.size(); ++i) {
    const std::string at = "seeds[" + std::to_string(i) + "]";
    if (!v[i].is_number_unsigned() && !(v[i].is_number_integer() && v[i].get<int64_t>() >= 0))
      return Status::Invalid(at, "must be a non-negative integer");
    const uint64_t seed = v[i].get<uint64_t>();
    if (std::find(s.seeds.begin(), s.seeds.end(), seed) != s.seeds.end())
      return Status::Invalid(at, "repeats seed " + std::to_string(seed));
    s.seeds.push_back(seed);
  }
  return Status::Ok();
}

Result<int> IntField(const json& doc, const char* key, int lo, int hi, int dflt) {
  if (!doc.contains(key)) return dflt;
  const json& v = doc[key];
  if (!v.is_number_integer() || v.get<int64_t>() < lo || v.get<int64_t>() > hi)
    return Status::Invalid(
        key, "must be an integer within " + std::to_string(lo) + ".." + std::to_string(hi));
  return static_cast<int>(v.get<int64_t>());
}

Status ParseObjective(const json& doc, StudySpec& s,
                      const std::function<bool(const std::string&)>& higher_is_better) {
  if (!doc.contains("objective") || !doc["objective"].is_object())
    return Status::Invalid("objective",
                           "is required: {\"metric\": NAME, \"goal\": \"min\" | \"max\"}");
  const json& o = doc["objective"];
  JL_RETURN_IF_ERROR(CheckKeys(o, "objective", {"metric", "goal"}));
  if (!o.contains("metric") || !o["metric"].is_string() || o["metric"].get<std::string>().empty())
    return Status::Invalid("objective.metric", "is required: the name of a metric of the base");
  s.objective = o["metric"].get<std::string>();
  const std::string goal =
      o.value("goal", std::string(higher_is_better(s.objective) ? "max" : "min"));
  if (goal != "min" && goal != "max")
    return Status::Invalid("objective.goal", "must be min or max");
  s.maximize = goal == "max";
  if (!doc.contains("constraints")) return Status::Ok();
  const json& c = doc["constraints"];
  if (!c.is_object()) return Status::Invalid("constraints", "must be an object {metric: limit}");
  for (auto it = c.begin(); it != c.end(); ++it) {
    if (!it.value().is_number() || !std::isfinite(it.value().get<double>()))
      return Status::Invalid("constraints." + it.key(), "must be a finite number");
    s.constraints.push_back({it.key(), it.value().get<double>(), !higher_is_better(it.key())});
  }
  return Status::Ok();
}

constexpr int kMaxBayesianBudget = 500;
constexpr int kMaxStudyJobs = 10000;  // children of one study

Status ParseMethod(const json& doc, StudySpec& s) {
  const std::string m = doc.contains("method") && doc["method"].is_string()
                            ? doc["method"].get<std::string>()
                            : (doc.contains("method") ? std::string("?") : std::string("grid"));
  if (m == "grid")
    s.method = Method::kGrid;
  else if (m == "random")
    s.method = Method::kRandom;
  else if (m == "bayesian")
    s.method = Method::kBayesian;
  else
    return Status::Invalid("method", "must be grid, random or bayesian");
  // A study of more children than this is a list that outgrows its document (60 MB at 100 000)
  // and the queue: split it.
  auto max_jobs = IntField(doc, "max_jobs", 1, kMaxStudyJobs, 500);
  if (!max_jobs.ok()) return max_jobs.status();
  s.max_jobs = *max_jobs;
  if (s.method == Method::kGrid) {
    for (const char* k : {"budget", "initial", "batch"})
      if (doc.contains(k)) return Status::Invalid(k, "is for the random and bayesian methods");
    for (const Parameter& p : s.parameters)
      if (p.domain.GridValues().empty())
        return Status::Invalid("parameters." + p.path,
                               "a continuous distribution has no grid: give values or a range "
                               "with a count, or use the random or bayesian method");
    return Status::Ok();
  }
  if (!doc.contains("budget"))
    return Status::Invalid("budget", "is required for the " + m + " method (configurations)");
  auto budget = IntField(doc, "budget", 1, 100000, 0);
  if (!budget.ok()) return budget.status();
  s.budget = *budget;
  const int d = static_cast<int>(s.parameters.size());
  auto initial = IntField(doc, "initial", 1, 100000, std::min(s.budget, std::max(3, 2 * d)));
  if (!initial.ok()) return initial.status();
  s.initial = std::min(*initial, s.budget);
  auto batch = IntField(doc, "batch", 1, 64, 1);
  if (!batch.ok()) return batch.status();
  s.batch = *batch;
  if (s.method == Method::kRandom && doc.contains("initial"))
    return Status::Invalid("initial", "is for the bayesian method");
  if (s.method == Method::kBayesian && s.parameters.empty())
    return Status::Invalid("parameters", "the bayesian method needs at least one parameter");
  // The Gaussian process over every configuration so far costs m^2 memory and m^3 time per
  // proposal, in the study's conductor: 12 000 points took 4 GB and minutes.
  if (s.method == Method::kBayesian && s.budget > kMaxBayesianBudget)
    return Status::Invalid("budget", "the bayesian method takes at most " +
                                         std::to_string(kMaxBayesianBudget) +
                                         " configurations (its Gaussian process grows as their "
                                         "square); use the random method for more");
  if (doc.contains("seed")) {
    if (!doc["seed"].is_number_unsigned())
      return Status::Invalid("seed", "must be a non-negative integer");
    s.seed = doc["seed"].get<uint64_t>();
  }
  return Status::Ok();
}

}  // namespace

std::vector<json> Domain::GridValues() const {
  std::vector<json> out;
  switch (kind) {
    case Kind::kValues:
    case Kind::kChoice:
      return values;
    case Kind::kRange:
      for (int i = 0; i < count; ++i) {
        const double f = static_cast<double>(i) / (count - 1);
        double v =
            log ? std::exp(std::log(lo) + f * (std::log(hi) - std::log(lo))) : lo + f * (hi - lo);
        if (i == count - 1) v = hi;
        // 12 significant digits: a geometric grid reads 1e-05, not 1.0000000000000016e-05.
        if (log && v != 0) {
          const double scale = std::pow(10.0, 11 - std::floor(std::log10(std::fabs(v))));
          v = std::round(v * scale) / scale;
        }
        if (integer) v = std::round(v);
        out.push_back(Number(v, integer));
      }
      return out;
    case Kind::kInt:
      if (hi - lo + 1 > kMaxValues) return out;
      for (double v = lo; v <= hi; v += 1) out.push_back(Number(v, true));
      return out;
    case Kind::kUniform:
    case Kind::kLogUniform:
      return out;
  }
  return out;
}

int64_t StudySpec::Configurations() const {
  if (method != Method::kGrid) return budget;
  int64_t n = 1;
  for (const Parameter& p : parameters) {
    n *= static_cast<int64_t>(p.domain.GridValues().size());
    if (n > (int64_t{1} << 40)) return n;
  }
  return n;
}

int64_t StudySpec::Jobs() const {
  return Configurations() * static_cast<int64_t>(std::max<size_t>(1, seeds.size()));
}

Result<StudySpec> ParseStudySpec(const json& doc,
                                 const std::function<bool(const std::string&)>& higher_is_better) {
  if (!doc.is_object()) return Status::Invalid("", "a study must be a JSON object");
  JL_RETURN_IF_ERROR(
      CheckKeys(doc, "",
                {"type", "name", "base", "parameters", "seeds", "method", "budget", "initial",
                 "batch", "seed", "objective", "constraints", "max_jobs"}));
  if (!doc.contains("type") || doc["type"] != "study")
    return Status::Invalid("type", "must be \"study\"");
  StudySpec s;
  s.name = "study";
  if (doc.contains("name")) {
    if (!doc["name"].is_string() || doc["name"].get<std::string>().size() > 200)
      return Status::Invalid("name", "must be a string of at most 200 characters");
    s.name = doc["name"].get<std::string>();
  }
  if (!doc.contains("base") || !doc["base"].is_object())
    return Status::Invalid("base", "is required: the job spec every child starts from");
  s.base = doc["base"];
  if (!s.base.contains("type") || !s.base["type"].is_string())
    return Status::Invalid("base.type",
                           "is required (simulate, identify, train_controller, "
                           "experiment)");
  if (s.base["type"] == "study")
    return Status::Invalid("base.type", "a study cannot sweep studies");
  JL_RETURN_IF_ERROR(ParseParameters(doc, s));
  JL_RETURN_IF_ERROR(ParseSeeds(doc, s));
  JL_RETURN_IF_ERROR(ParseMethod(doc, s));
  JL_RETURN_IF_ERROR(ParseObjective(doc, s, higher_is_better));
  if (s.parameters.empty() && s.seeds.empty())
    return Status::Invalid("parameters", "a study needs parameters to sweep or seeds to repeat");
  if (s.Jobs() > s.max_jobs)
    return Status::Invalid("max_jobs", "the study has " + std::to_string(s.Jobs()) +
                                           " children (configurations x seeds), more than "
                                           "max_jobs (" +
                                           std::to_string(s.max_jobs) + ")");
  return s;
}

json StudySpecToJson(const StudySpec& s) {
  json d;
  d["type"] = "study";
  d["name"] = s.name;
  d["base"] = s.base;
  json params = json::object();
  for (const Parameter& p : s.parameters) {
    const Domain& m = p.domain;
    switch (m.kind) {
      case Domain::Kind::kValues:
        params[p.path] = m.values;
        break;
      case Domain::Kind::kChoice:
        params[p.path] = {{"choice", m.values}};
        break;
      case Domain::Kind::kRange:
        params[p.path] = {
            {"range", {m.lo, m.hi}}, {"count", m.count}, {"log", m.log}, {"integer", m.integer}};
        break;
      case Domain::Kind::kUniform:
        params[p.path] = {{"uniform", {m.lo, m.hi}}};
        break;
      case Domain::Kind::kLogUniform:
        params[p.path] = {{"log_uniform", {m.lo, m.hi}}};
        break;
      case Domain::Kind::kInt:
        params[p.path] = {{"int", {static_cast<int64_t>(m.lo), static_cast<int64_t>(m.hi)}}};
        break;
    }
  }
  d["parameters"] = params;
  if (!s.seeds.empty()) d["seeds"] = s.seeds;
  d["method"] = MethodName(s.method);
  if (s.method != Method::kGrid) {
    d["budget"] = s.budget;
    d["seed"] = s.seed;
  }
  if (s.method == Method::kBayesian) {
    d["initial"] = s.initial;
    d["batch"] = s.batch;
  }
  d["objective"] = {{"metric", s.objective}, {"goal", s.maximize ? "max" : "min"}};
  json c = json::object();
  for (const Constraint& k : s.constraints) c[k.metric] = k.limit;
  d["constraints"] = c;
  d["max_jobs"] = s.max_jobs;
  return d;
}

json ParametersJson(const StudySpec& spec, const Configuration& c) {
  json p = json::object();
  for (size_t i = 0; i < spec.parameters.size() && i < c.values.size(); ++i)
    p[spec.parameters[i].path] = c.values[i];
  return p;
}

Result<Configuration> ConfigurationFrom(const StudySpec& spec, const json& parameters) {
  Configuration c;
  for (const Parameter& p : spec.parameters) {
    if (!parameters.is_object() || !parameters.contains(p.path))
      return Status::Invalid(p.path, "is not among the recorded parameters");
    c.values.push_back(parameters[p.path]);
  }
  return c;
}

std::vector<Configuration> GridConfigurations(const StudySpec& spec) {
  std::vector<std::vector<json>> axes;
  for (const Parameter& p : spec.parameters) axes.push_back(p.domain.GridValues());
  std::vector<Configuration> out;
  std::vector<size_t> at(axes.size(), 0);
  while (true) {
    Configuration c;
    for (size_t i = 0; i < axes.size(); ++i) {
      if (axes[i].empty()) return {};
      c.values.push_back(axes[i][at[i]]);
    }
    out.push_back(std::move(c));
    size_t k = axes.size();
    while (k > 0) {
      --k;
      if (++at[k] < axes[k].size()) break;
      at[k] = 0;
      if (k == 0) return out;
    }
    if (axes.empty()) return out;
  }
}

namespace detail {

json Number(double v, bool integer) {
  if (integer || (std::floor(v) == v && std::fabs(v) < 9e15))
    return json(static_cast<int64_t>(std::llround(v)));
  return json(v);
}

std::vector<json> AllValues(const Domain& d) {
  if (d.kind != Domain::Kind::kInt) return d.GridValues();
  std::vector<json> out;
  for (double v = d.lo; v <= d.hi && out.size() < 100000; v += 1) out.push_back(Number(v, true));
  return out;
}

json Draw(const Domain& d, std::mt19937_64& rng) {
  const double u = static_cast<double>(rng() >> 11) * (1.0 / 9007199254740992.0);
  switch (d.kind) {
    case Domain::Kind::kValues:
    case Domain::Kind::kChoice:
    case Domain::Kind::kRange: {
      const std::vector<json> g = d.GridValues();
      return g[std::min(g.size() - 1, static_cast<size_t>(u * static_cast<double>(g.size())))];
    }
    case Domain::Kind::kUniform:
      return json(d.lo + u * (d.hi - d.lo));
    case Domain::Kind::kLogUniform:
      return json(std::exp(std::log(d.lo) + u * (std::log(d.hi) - std::log(d.lo))));
    case Domain::Kind::kInt:
      return Number(std::min(d.hi, d.lo + std::floor(u * (d.hi - d.lo + 1))), true);
  }
  return json(nullptr);
}

double FiniteSize(const StudySpec& spec) {
  double n = 1;
  for (const Parameter& p : spec.parameters) {
    if (p.domain.kind == Domain::Kind::kUniform || p.domain.kind == Domain::Kind::kLogUniform)
      return 0;
    n *= p.domain.kind == Domain::Kind::kInt ? p.domain.hi - p.domain.lo + 1
                                             : static_cast<double>(p.domain.GridValues().size());
  }
  return n;
}

}  // namespace detail

std::vector<Configuration> RandomConfigurations(const StudySpec& spec, int n, uint64_t seed,
                                                const std::vector<Configuration>& taken) {
  std::mt19937_64 rng(seed * 0x9E3779B97F4A7C15ull + 0x51ED);
  const double space = detail::FiniteSize(spec);
  std::vector<Configuration> out;
  const auto seen = [&](const Configuration& c) {
    return std::find(taken.begin(), taken.end(), c) != taken.end() ||
           std::find(out.begin(), out.end(), c) != out.end();
  };
  // Over a finite space, draws that repeat are redrawn (until the space runs out).
  for (int tries = 0; static_cast<int>(out.size()) < n && tries < 200 * n + 1000; ++tries) {
    if (space > 0 && static_cast<double>(out.size() + taken.size()) >= space) break;
    Configuration c;
    for (const Parameter& p : spec.parameters) c.values.push_back(detail::Draw(p.domain, rng));
    if (space > 0 && seen(c)) continue;
    out.push_back(std::move(c));
  }
  return out;
}

Status SetPath(json& doc, const std::string& path, const json& value) {
  if (!ValidPathSyntax(path)) return Status::Invalid(path, "is not a spec path");
  json* at = &doc;
  for (const auto& [key, index] : Steps(path)) {
    if (index < 0) {
      if (at->is_null()) *at = json::object();
      if (!at->is_object()) return Status::Invalid(path, "runs through a value that is no object");
      at = &(*at)[key];
    } else {
      if (!at->is_array() || index >= static_cast<int>(at->size()))
        return Status::Invalid(
            path, "names list item " + std::to_string(index) + ", which the base does not have");
      at = &(*at)[static_cast<size_t>(index)];
    }
  }
  *at = value;
  return Status::Ok();
}

json GetPath(const json& doc, const std::string& path) {
  if (!ValidPathSyntax(path)) return nullptr;
  const json* at = &doc;
  for (const auto& [key, index] : Steps(path)) {
    if (index < 0) {
      if (!at->is_object() || !at->contains(key)) return nullptr;
      at = &(*at)[key];
    } else {
      if (!at->is_array() || index >= static_cast<int>(at->size())) return nullptr;
      at = &(*at)[static_cast<size_t>(index)];
    }
  }
  return *at;
}

std::vector<uint64_t> SeedsOf(const StudySpec& spec) {
  return spec.seeds.empty() ? std::vector<uint64_t>{0} : spec.seeds;
}

json ChildSpec(const StudySpec& spec, const Configuration& c, uint64_t seed,
               const std::vector<std::string>& seed_paths) {
  json child = spec.base;
  std::string label;
  for (size_t i = 0; i < spec.parameters.size() && i < c.values.size(); ++i) {
    (void)SetPath(child, spec.parameters[i].path, c.values[i]);  // paths checked at submission
    std::string v = c.values[i].dump();
    if (c.values[i].is_number_float()) {
      char buf[32];
      std::snprintf(buf, sizeof buf, "%.4g", c.values[i].get<double>());
      v = buf;
    }
    label += (label.empty() ? "" : ", ") + spec.parameters[i].path + "=" + v;
  }
  if (!spec.seeds.empty())
    for (const std::string& p : seed_paths) (void)SetPath(child, p, json(seed));
  std::string name = spec.name;
  if (!label.empty()) name += " · " + label;
  if (!spec.seeds.empty()) name += " · seed " + std::to_string(seed);
  child["name"] = name;
  return child;
}

bool ConfigState::Ended() const {
  for (const ChildState& ch : children)
    if (ch.status == "queued" || ch.status == "running") return false;
  return true;
}

StudyStep PlanStudy(const StudySpec& spec, const std::vector<ConfigState>& configs,
                    const std::function<bool()>& keep_going) {
  StudyStep step;
  const bool all_ended =
      std::all_of(configs.begin(), configs.end(), [](const ConfigState& c) { return c.Ended(); });
  std::vector<Configuration> taken;
  for (const ConfigState& c : configs) taken.push_back(c.config);
  const int n = static_cast<int>(configs.size());
  switch (spec.method) {
    case Method::kGrid:
      if (configs.empty()) step.add = GridConfigurations(spec);
      break;
    case Method::kRandom:
      if (n < spec.budget)
        step.add = RandomConfigurations(spec, spec.budget - n, spec.seed + n, taken);
      break;
    case Method::kBayesian: {
      if (n < spec.initial) {
        step.add = RandomConfigurations(spec, spec.initial - n, spec.seed + n, taken);
        break;
      }
      int in_flight = 0;
      std::vector<Configuration> observed, pending;
      std::vector<double> means;
      for (const ConfigState& c : configs) {
        if (!c.Ended()) {
          ++in_flight;
          pending.push_back(c.config);
          continue;
        }
        std::vector<double> v;
        for (const ChildState& ch : c.children) {
          const auto it = ch.metrics.find(spec.objective);
          if (ch.status == "succeeded" && it != ch.metrics.end() && std::isfinite(it->second))
            v.push_back(it->second);
        }
        if (v.empty()) {
          pending.push_back(c.config);  // tried: never proposed again
          continue;
        }
        double m = 0;
        for (double x : v) m += x;
        m /= static_cast<double>(v.size());
        observed.push_back(c.config);
        means.push_back(spec.maximize ? -m : m);
      }
      const int want = std::min(spec.batch - in_flight, spec.budget - n);
      if (want <= 0) break;
      if (observed.empty()) {
        step.add = RandomConfigurations(spec, want, spec.seed + n, taken);
        break;
      }
      step.add = ProposeBayesian(spec, observed, means, pending, want, spec.seed + n, keep_going,
                                 &step.interrupted);
      break;
    }
  }
  step.done = step.add.empty() && all_ended && !step.interrupted;
  return step;
}

}  // namespace jointlab::study
