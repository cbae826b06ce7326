// Studies: sweeps of a base job spec over parameters and seeds. This room knows job specs only
// as JSON documents (paths and values): it parses a study, lists its configurations (grid,
// random or Bayesian), writes the children's specs, plans what to queue next from what the
// children did, and tabulates their metrics. Running the children is the caller's (the server
// queues them as jobs; `jointlab run` runs them in sequence).
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "jointlab/status.h"

namespace jointlab::study {

/// How the configurations are chosen.
enum class Method {
  kGrid,      ///< every combination of the parameters' values
  kRandom,    ///< `budget` configurations drawn from the parameters' distributions
  kBayesian,  ///< `initial` random ones, then a Gaussian process's expected improvement
};

/// "grid", "random", "bayesian".
const char* MethodName(Method m);

/// Where one parameter's values come from.
struct Domain {
  enum class Kind {
    kValues,      ///< a list of values (any JSON scalars)
    kRange,       ///< `count` values evenly (or geometrically, `log`) spaced in [lo, hi]
    kUniform,     ///< uniform in [lo, hi] (random, bayesian only)
    kLogUniform,  ///< log-uniform in [lo, hi], 0 < lo (random, bayesian only)
    kInt,         ///< an integer in [lo, hi], uniform
    kChoice,      ///< one of a list, uniform (a list of values, as kValues)
  } kind = Kind::kValues;
  std::vector<nlohmann::json> values;  ///< kValues, kChoice
  double lo = 0.0, hi = 0.0;           ///< kRange, kUniform, kLogUniform, kInt
  int count = 0;                       ///< kRange: values, 2..1000
  bool log = false;                    ///< kRange: geometric spacing (0 < lo)
  bool integer = false;                ///< kRange: values rounded to integers

  /// The values a grid takes: the list, the range's points, or every integer of kInt (when
  /// there are at most 1000); empty for a continuous distribution.
  std::vector<nlohmann::json> GridValues() const;
};

/// One swept field of the base spec.
struct Parameter {
  std::string path;  ///< in the base spec: "rknn.hidden.f", "data[1].from"
  Domain domain;
};

/// A limit the best configuration's mean of a metric must meet (as a job's thresholds).
struct Constraint {
  std::string metric;
  double limit = 0.0;
  bool upper = true;  ///< mean <= limit passes; false: mean >= limit
};

/// A parsed study document.
struct StudySpec {
  std::string name;
  nlohmann::json base;                ///< the base job spec (any job type but "study")
  std::vector<Parameter> parameters;  ///< 0..16, ordered by path
  std::vector<uint64_t> seeds;        ///< empty: the base's own seeds (one child each)
  Method method = Method::kGrid;
  int budget = 0;         ///< random, bayesian: configurations to run, 1..max_jobs
  int initial = 0;        ///< bayesian: random configurations before the model (>= 1)
  int batch = 1;          ///< bayesian: configurations proposed at a time, 1..64
  uint64_t seed = 1;      ///< random, bayesian: the sampler's seed
  std::string objective;  ///< metric ranked by, over its mean across seeds
  bool maximize = false;  ///< "goal": "max"
  std::vector<Constraint> constraints;
  int max_jobs = 500;  ///< refuses a study of more children, 1..100000

  /// Configurations the study runs (grid: the product of the value counts; else budget).
  int64_t Configurations() const;
  /// Children: Configurations() x max(1, seeds).
  int64_t Jobs() const;
};

/// Parses a study document:
///   {"type": "study", "name": ..., "base": {job spec},
///    "parameters": {"PATH": [values] | {"values": [...]} | {"range": [lo, hi], "count": n,
///                   "log": bool, "integer": bool} | {"uniform": [lo, hi]} |
///                   {"log_uniform": [lo, hi]} | {"int": [lo, hi]} | {"choice": [...]}},
///    "seeds": [1, 2, ...] | N (seeds 1..N),
///    "method": "grid" | "random" | "bayesian", "budget": N, "initial": N, "batch": N, "seed": N,
///    "objective": {"metric": NAME, "goal": "min" | "max"},
///    "constraints": {METRIC: LIMIT}, "max_jobs": N}
/// `higher_is_better(metric)` gives a constraint its direction (as a job's thresholds). Errors are
/// kInvalidArgument naming the path ("parameters.rknn.hidden.f.range", "method").
Result<StudySpec> ParseStudySpec(const nlohmann::json& doc,
                                 const std::function<bool(const std::string&)>& higher_is_better);

/// The study document with every default filled in (parses back to the same StudySpec).
nlohmann::json StudySpecToJson(const StudySpec& spec);

/// One point of the parameter space: a value per parameter, in StudySpec::parameters' order.
struct Configuration {
  std::vector<nlohmann::json> values;
  bool operator==(const Configuration& o) const { return values == o.values; }
};

/// {path: value} of a configuration.
nlohmann::json ParametersJson(const StudySpec& spec, const Configuration& c);

/// Every configuration of a grid, the first parameter varying slowest.
std::vector<Configuration> GridConfigurations(const StudySpec& spec);

/// `n` configurations drawn from the parameters' distributions with `seed`; over a finite space
/// no configuration repeats one of `taken` or another draw (fewer come back when the space is
/// exhausted).
std::vector<Configuration> RandomConfigurations(const StudySpec& spec, int n, uint64_t seed,
                                                const std::vector<Configuration>& taken = {});

/// Sets `value` at `path` ("a.b[2].c") in `doc`, creating missing objects; an index past the end
/// of an array is kInvalidArgument naming the path.
Status SetPath(nlohmann::json& doc, const std::string& path, const nlohmann::json& value);
/// The value at `path`, or null when there is none.
nlohmann::json GetPath(const nlohmann::json& doc, const std::string& path);

/// The spec of one child: the base with the configuration's values set and every seed path set
/// to `seed` (when the study has seeds), named "STUDY · path=value, ... · seed N".
nlohmann::json ChildSpec(const StudySpec& spec, const Configuration& c, uint64_t seed,
                         const std::vector<std::string>& seed_paths);

/// The configuration of a ParametersJson object ({path: value}); kInvalidArgument when a
/// parameter is missing (a child recorded by another version of the study).
Result<Configuration> ConfigurationFrom(const StudySpec& spec, const nlohmann::json& parameters);

/// What one child did, as far as the study is concerned.
struct ChildState {
  std::string id;
  uint64_t seed = 0;
  std::string status;                     ///< queued, running, succeeded, failed, cancelled
  std::string error;                      ///< why it failed, when it did
  std::map<std::string, double> metrics;  ///< of a succeeded child
};

/// A configuration and its children so far.
struct ConfigState {
  Configuration config;
  std::vector<ChildState> children;
  /// True when every child has ended (succeeded, failed or cancelled).
  bool Ended() const;
};

/// What to queue next.
struct StudyStep {
  std::vector<Configuration> add;  ///< new configurations (each with one child per seed)
  bool done = false;               ///< every configuration is queued and every child ended
  bool interrupted = false;        ///< keep_going said stop: `add` may be short, never done
};

/// The next step of a study whose configurations so far are `configs` (in the order they were
/// added): all configurations at once for grid and random, Bayesian proposals a batch at a time
/// as results come in. A pure function of its inputs (and of `keep_going`'s answers: see
/// ProposeBayesian; may be empty).
StudyStep PlanStudy(const StudySpec& spec, const std::vector<ConfigState>& configs,
                    const std::function<bool()>& keep_going = {});

/// The seeds each configuration runs (spec.seeds, or {0} for "the base's own": ChildSpec then
/// leaves the seed paths alone).
std::vector<uint64_t> SeedsOf(const StudySpec& spec);

}  // namespace jointlab::study
