#include "spec.h"

#include "metric_catalogue.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <tuple>

#include "jointlab/check.h"
#include "spec_io.h"

namespace jointlab::server {
namespace {

using nlohmann::json;

constexpr size_t kMaxSamples = 20'000'000;

const EnumNames<JobType> kJobTypes = {{"simulate", JobType::kSimulate},
                                      {"identify", JobType::kIdentify},
                                      {"train_controller", JobType::kTrainController},
                                      {"experiment", JobType::kExperiment}};

const EnumNames<engine::StiffnessModel> kStiffness = {
    {"continuous", engine::StiffnessModel::kContinuous},
    {"printed", engine::StiffnessModel::kPrinted}};

enum class RefKind { kSine, kMultisine, kChirp, kRandom, kSamples, kDataset };
const EnumNames<RefKind> kRefKinds = {
    {"sine", RefKind::kSine},       {"multisine", RefKind::kMultisine},
    {"chirp", RefKind::kChirp},     {"random", RefKind::kRandom},
    {"samples", RefKind::kSamples}, {"dataset", RefKind::kDataset}};

// Turns an engine Status into a SpecError under `prefix`.
void Check(const Status& st, const std::string& prefix) {
  if (st.ok()) return;
  const Status s = st.WithFieldPrefix(prefix);
  throw SpecError{s.field(), s.message()};
}

template <typename IO>
void VisitHeldSignal(IO& io, engine::HeldSignal& s) {
  std::string kind = "samples";
  io.Str("kind", kind, 20);
  if (kind != "samples") io.Fail("kind", "must be \"samples\"");
  io.Num("dt", s.dt, Range::Positive());
  io.NumArray("values", s.values, kMaxSamples);
}

template <typename IO>
void VisitPlant(IO& io, JobSpec& s) {
  engine::PlantParams& p = s.plant;
  io.Enum("stiffness", p.stiffness, kStiffness);
  for (const auto& f : engine::PlantOptions::Fields().nums)
    io.Num(f.name, s.plant_options.*f.member, f.range);
  // Table 1's fields, names and ranges from the engine's table.
  for (const auto& f : engine::PlantParams::Fields().nums) io.Num(f.name, p.*f.member, f.range);
  io.Optional("load_torque", s.load_torque,
              [](auto& sub, engine::HeldSignal& h) { VisitHeldSignal(sub, h); });
}

RefKind KindOf(const ReferenceSection& r) {
  if (!r.dataset_id.empty()) return RefKind::kDataset;
  switch (r.spec.kind) {
    case engine::ReferenceKind::kSine:
      return RefKind::kSine;
    case engine::ReferenceKind::kMultisine:
      return RefKind::kMultisine;
    case engine::ReferenceKind::kChirp:
      return RefKind::kChirp;
    case engine::ReferenceKind::kRandom:
      return RefKind::kRandom;
    case engine::ReferenceKind::kSamples:
      return RefKind::kSamples;
  }
  return RefKind::kSine;
}

template <typename IO>
void VisitReference(IO& io, ReferenceSection& r) {
  engine::ReferenceSpec& s = r.spec;
  RefKind kind = KindOf(r);
  io.Enum("kind", kind, kRefKinds);
  switch (kind) {
    case RefKind::kSine:
      s.kind = engine::ReferenceKind::kSine;
      break;
    case RefKind::kMultisine:
      s.kind = engine::ReferenceKind::kMultisine;
      break;
    case RefKind::kChirp:
      s.kind = engine::ReferenceKind::kChirp;
      break;
    case RefKind::kRandom:
      s.kind = engine::ReferenceKind::kRandom;
      break;
    case RefKind::kSamples:
    case RefKind::kDataset:
      s.kind = engine::ReferenceKind::kSamples;
      break;
  }
  if (kind == RefKind::kDataset) {
    io.Str("id", r.dataset_id, 100);
    if (IO::kReading && r.dataset_id.empty()) io.Fail("id", "must name a dataset");
    return;
  }
  if (kind != RefKind::kSamples) io.Num("duration", s.duration, {0.0, 3600.0, true});
  io.Num("offset_deg", s.offset_deg);
  switch (kind) {
    case RefKind::kSine:
      io.Num("amplitude_deg", s.amplitude_deg);
      io.Num("frequency_hz", s.frequency_hz, Range::NonNegative());
      io.Num("phase_deg", s.phase_deg);
      break;
    case RefKind::kMultisine:
      if (IO::kReading && !io.Has("components"))
        io.Fail("components", "is required for a multisine");
      io.ObjectArray("components", s.components, 1000, [](auto& sub, engine::SineComponent& c) {
        sub.Num("amplitude_deg", c.amplitude_deg);
        sub.Num("frequency_hz", c.frequency_hz, Range::NonNegative());
        sub.Num("phase_deg", c.phase_deg);
      });
      break;
    case RefKind::kChirp:
      io.Num("amplitude_deg", s.amplitude_deg);
      io.Num("f0_hz", s.f0_hz, Range::NonNegative());
      io.Num("f1_hz", s.f1_hz, Range::NonNegative());
      break;
    case RefKind::kRandom:
      io.Num("amplitude_deg", s.amplitude_deg, Range::NonNegative());
      io.Num("bandwidth_hz", s.bandwidth_hz, Range::Positive());
      io.Int("tones", s.tones, 1, 256);
      io.U64("seed", s.seed);
      io.Num("fade_in", s.fade_in, Range::NonNegative());
      break;
    case RefKind::kSamples:
      io.Num("dt", s.dt, Range::Positive());
      if (IO::kReading && !io.Has("values")) io.Fail("values", "is required for samples");
      io.NumArray("values", s.values, kMaxSamples);
      break;
    case RefKind::kDataset:
      break;
  }
}

const EnumNames<engine::FitCost> kFitCosts = {
    {"multiple_shooting", engine::FitCost::kMultipleShooting},
    {"single_rollout", engine::FitCost::kSingleRollout}};
const EnumNames<engine::OptimizerMethod> kOptimizers = {{"lbfgs", engine::OptimizerMethod::kLbfgs},
                                                        {"ipopt", engine::OptimizerMethod::kIpopt}};
const EnumNames<RecordSection::Kind> kRecordKinds = {{"plant", RecordSection::Kind::kPlant},
                                                     {"reference", RecordSection::Kind::kReference},
                                                     {"samples", RecordSection::Kind::kSamples},
                                                     {"dataset", RecordSection::Kind::kDataset}};
const EnumNames<Unit> kUnits = {
    {"rad", Unit::kRad}, {"deg", Unit::kDeg}, {"m", Unit::kM}, {"mm", Unit::kMm}};
constexpr size_t kMaxRecords = 64;

// An integer field, its bounds from the engine's table.
template <typename IO, typename T>
void Int(IO& io, const FieldTable<T>& t, const char* name, int& v) {
  const IntField<T>& f = t.IntOf(name);
  io.Int(name, v, f.lo, f.hi);
}

template <typename IO>
void VisitOptimizer(IO& io, engine::OptimizerOptions& o) {
  const auto& t = engine::OptimizerOptions::Fields();
  io.Enum("optimizer", o.method, kOptimizers);
  Int(io, t, "iterations", o.max_iterations);
  io.Num("tolerance", o.tolerance, t.RangeOf("tolerance"));
  Int(io, t, "lbfgs_memory", o.lbfgs_memory);
}

template <typename IO>
void VisitRknn(IO& io, engine::IdentifyOptions& o) {
  const auto& t = engine::IdentifyOptions::Fields();
  const auto& shape = engine::RknnShape::Fields();
  Int(io, shape, "states", o.shape.states);
  io.Object("hidden", o.shape, [&shape](auto& sub, engine::RknnShape& sh) {
    for (auto [key, v, name] : {std::tuple{"f", &sh.hidden_f, "hidden_f"},
                                {"h", &sh.hidden_h, "hidden_h"},
                                {"i", &sh.hidden_i, "hidden_i"}}) {
      const IntField<engine::RknnShape>& f = shape.IntOf(name);
      sub.Int(key, *v, f.lo, f.hi);
    }
  });
  Int(io, shape, "n1", o.shape.n1);
  Int(io, shape, "n2", o.shape.n2);
  io.Num("step", o.step, t.RangeOf("step"));
  io.Num("time_scale", o.time_scale, t.RangeOf("time_scale"));
  double scale_deg = o.angle_scale * 57.29577951308232;
  io.Num("angle_scale_deg", scale_deg, t.RangeOf("angle_scale"));  // same range in deg
  o.angle_scale = scale_deg / 57.29577951308232;
  io.Num("lambda1", o.lambda1, t.RangeOf("lambda1"));
  io.Num("emphasis", o.emphasis, t.RangeOf("emphasis"));
  io.Num("emphasis_knee", o.emphasis_knee, t.RangeOf("emphasis_knee"));
  io.Enum("cost", o.cost, kFitCosts);
  Int(io, t, "shooting_window", o.shooting_window);
  io.Bool("full_rollout", o.full_rollout);
  io.Num("first_stage", o.first_stage, t.RangeOf("first_stage"));
  io.Bool("mirror", o.mirror);
  io.U64("seed", o.seed);
  Int(io, t, "restarts", o.restarts);
  Int(io, t, "restart_iterations", o.restart_iterations);
  Int(io, t, "attempts", o.attempts);
  io.Num("plausibility_factor", o.plausibility_factor, t.RangeOf("plausibility_factor"));
  io.Num("race_factor", o.race_factor, t.RangeOf("race_factor"));
  VisitOptimizer(io, o.optimizer);
}

const EnumNames<engine::JointLostMotion> kJointLostMotions = {
    {"auto", engine::JointLostMotion::kAuto},
    {"off", engine::JointLostMotion::kOff},
    {"on", engine::JointLostMotion::kOn}};

const EnumNames<engine::ControllerTraining> kTrainings = {
    {"optimal_input", engine::ControllerTraining::kOptimalInput},
    {"cost", engine::ControllerTraining::kCost}};

const EnumNames<engine::ControllerForm> kForms = {{"residual", engine::ControllerForm::kResidual},
                                                  {"direct", engine::ControllerForm::kDirect}};

template <typename IO>
void VisitController(IO& io, engine::ControllerOptions& c) {
  const auto& t = engine::ControllerOptions::Fields();
  Int(io, t, "preview", c.preview);
  Int(io, t, "hidden", c.hidden);
  io.Enum("form", c.form, kForms);
  io.Num("lambda2", c.lambda2, t.RangeOf("lambda2"));
  io.Num("distill_lambda2", c.distill_lambda2, t.RangeOf("distill_lambda2"));
  io.Num("lambda3", c.lambda3, t.RangeOf("lambda3"));
  io.Num("lambda_u", c.lambda_u, t.RangeOf("lambda_u"));
  io.Num("emphasis", c.emphasis, t.RangeOf("emphasis"));
  io.Num("emphasis_knee", c.emphasis_knee, t.RangeOf("emphasis_knee"));
  io.U64("seed", c.seed);
  Int(io, t, "random_trajectories", c.random_trajectories);
  io.Num("random_amplitude_deg", c.random_amplitude_deg, t.RangeOf("random_amplitude_deg"));
  io.Num("random_bandwidth_hz", c.random_bandwidth_hz, t.RangeOf("random_bandwidth_hz"));
  io.Num("random_weight", c.random_weight, t.RangeOf("random_weight"));
  io.Num("trajectory_duration", c.trajectory_duration, t.RangeOf("trajectory_duration"));
  io.Num("trajectory_periods", c.trajectory_periods, t.RangeOf("trajectory_periods"));
  io.Num("washout", c.washout, t.RangeOf("washout"));
  io.Num("guard_factor", c.guard_factor, t.RangeOf("guard_factor"));
  io.Num("guard_ratio", c.guard_ratio, t.RangeOf("guard_ratio"));
  io.Num("guard_floor", c.guard_floor, t.RangeOf("guard_floor"));
  io.Bool("guard_prediction", c.guard_prediction);
  io.Enum("training", c.training, kTrainings);
  Int(io, t, "optimal_iterations", c.optimal_iterations);
  io.Num("optimal_smoothness", c.optimal_smoothness, t.RangeOf("optimal_smoothness"));
  io.Num("optimal_continuation", c.optimal_continuation, t.RangeOf("optimal_continuation"));
  Int(io, t, "optimal_continuation_iterations", c.optimal_continuation_iterations);
  io.Bool("optimal_inverse_start", c.optimal_inverse_start);
  Int(io, t, "distill_iterations", c.distill_iterations);
  Int(io, t, "distill_starts", c.distill_starts);
  Int(io, t, "fine_tune_iterations", c.fine_tune_iterations);
  io.Num("sharpen_factor", c.sharpen_factor, t.RangeOf("sharpen_factor"));
  io.Num("sharpen_lambda2", c.sharpen_lambda2, t.RangeOf("sharpen_lambda2"));
  io.Bool("whiten", c.whiten);
  io.Num("default_correction_factor", c.default_correction_factor,
         t.RangeOf("default_correction_factor"));
  VisitOptimizer(io, c.optimizer);
}

template <typename IO>
void VisitPhases(IO& io, engine::ExperimentPhases& p) {
  for (const auto& f : engine::ExperimentPhases::Fields().nums)
    io.Num(f.name, p.*f.member, f.range);
}

// One record; `default_kind` is the kind of a record that does not say.
template <typename IO>
void VisitRecord(IO& io, RecordSection& d, RecordSection::Kind default_kind) {
  if (IO::kReading && !io.Has("kind")) d.kind = default_kind;
  io.Enum("kind", d.kind, kRecordKinds);
  if (IO::kReading || !d.name.empty()) io.Str("name", d.name, 200);
  switch (d.kind) {
    case RecordSection::Kind::kPlant:
      io.Num("from", d.from, Range::NonNegative());
      io.Num("to", d.to, Range::Positive());
      break;
    case RecordSection::Kind::kReference:
      io.Object("reference", d.reference,
                [](auto& sub, ReferenceSection& r) { VisitReference(sub, r); });
      break;
    case RecordSection::Kind::kSamples:
      io.Num("dt", d.dt, Range::Positive());
      io.Enum("unit", d.unit, kUnits);
      if (IO::kReading && !io.Has("u")) io.Fail("u", "is required for samples");
      if (IO::kReading && !io.Has("y")) io.Fail("y", "is required for samples");
      io.NumArray("u", d.u, kMaxSamples);
      io.NumArray("y", d.y, kMaxSamples);
      if (IO::kReading && d.u.size() != d.y.size())
        io.Fail("y", "must have as many samples as u (" + std::to_string(d.u.size()) + ")");
      break;
    case RecordSection::Kind::kDataset:
      io.Str("id", d.dataset_id, 200);
      if (IO::kReading && d.dataset_id.empty()) io.Fail("id", "must name a dataset");
      break;
  }
}

const EnumNames<std::string> kStructures = {
    {"auto", "auto"}, {"linear_rknn", "linear_rknn"}, {"rknn", "rknn"}, {"joint", "joint"}};
// An experiment's: the model the controller is trained through (engine::ExperimentStructure).
const EnumNames<std::string> kExperimentStructures = {
    {"auto", "auto"}, {"linear", "linear"}, {"rknn", "rknn"}, {"joint", "joint"}};

// The grey-box model's fit, as rknn.joint_* fields of an experiment.
template <typename IO>
void VisitJoint(IO& io, engine::JointFitOptions& o) {
  const auto& t = engine::JointFitOptions::Fields();
  for (const auto& f : t.ints) {
    const std::string name = std::string("joint_") + f.name;
    int& v = o.*f.member;
    io.Int(name.c_str(), v, f.lo, f.hi);
  }
  for (const auto& f : t.nums) {
    const std::string name = std::string("joint_") + f.name;
    io.Num(name.c_str(), o.*f.member, f.range);
  }
  io.Bool("joint_gravity", o.gravity);
  io.Enum("joint_lost_motion", o.lost_motion, kJointLostMotions);
}

template <typename IO>
void VisitJob(IO& io, JobSpec& s) {
  io.Enum("type", s.type, kJobTypes);
  io.Str("name", s.name, 200);
  if (IO::kReading) {
    // A name is shown in terminals, logs and pages: no control characters (NUL, escapes that
    // recolour a terminal) and no bidirectional overrides that show it reversed.
    const std::string& n = s.name;
    for (size_t i = 0; i < n.size(); ++i) {
      const auto c = static_cast<unsigned char>(n[i]);
      const auto c1 = i + 1 < n.size() ? static_cast<unsigned char>(n[i + 1]) : 0;
      const auto c2 = i + 2 < n.size() ? static_cast<unsigned char>(n[i + 2]) : 0;
      const bool control = c < 0x20 || c == 0x7F || (c == 0xC2 && c1 >= 0x80 && c1 <= 0x9F);
      const bool bidi = c == 0xE2 && ((c1 == 0x80 && c2 >= 0xAA && c2 <= 0xAE) ||
                                      (c1 == 0x81 && c2 >= 0xA6 && c2 <= 0xA9));
      if (control || bidi)
        io.Fail("name", std::string("holds a ") +
                            (control ? "control character" : "bidirectional override") +
                            " at byte " + std::to_string(i) +
                            ": names are shown in terminals and pages as they are");
    }
  }
  io.Bool("plots", s.plots);
  if (s.type == JobType::kExperiment || s.type == JobType::kIdentify)
    io.Int("threads", s.threads, 0, 64);
  io.Object("plant", s, [](auto& sub, JobSpec& js) { VisitPlant(sub, js); });
  io.Object("reference", s.reference,
            [](auto& sub, ReferenceSection& r) { VisitReference(sub, r); });
  if (s.type == JobType::kSimulate) {
    io.Str("controller", s.controller_model, 1000);
    io.Num("apply_from", s.apply_from, Range::NonNegative());
  }
  if (s.type == JobType::kExperiment)
    io.Object("rknn", s, [](auto& sub, JobSpec& js) {
      VisitRknn(sub, js.rknn);
      sub.Enum("structure", js.structure, kExperimentStructures);
      VisitJoint(sub, js.joint);
      const auto& t = engine::LinearNeuralOptions::Fields();
      Int(sub, t, "linear_order", js.linear.linear_order);
      Int(sub, t, "linear_iterations", js.linear.linear_iterations);
    });
  if (s.type == JobType::kIdentify) {
    io.Object("rknn", s, [](auto& sub, JobSpec& js) {
      js.rknn_step_given = sub.Has("step");
      VisitRknn(sub, js.rknn);
      sub.Enum("structure", js.structure, kStructures);
      VisitJoint(sub, js.joint);
      const auto& t = engine::LinearNeuralOptions::Fields();
      Int(sub, t, "linear_order", js.linear.linear_order);
      Int(sub, t, "linear_iterations", js.linear.linear_iterations);
      Int(sub, t, "check_every", js.linear.check_every);
      sub.Num("min_gain", js.linear.min_gain, t.RangeOf("min_gain"));
      sub.Num("give_up_at", js.linear.give_up_at, t.RangeOf("give_up_at"));
    });
    using K = RecordSection::Kind;
    io.Records("data", s.data, kMaxRecords,
               [](auto& sub, RecordSection& d) { VisitRecord(sub, d, K::kPlant); });
    io.Records("validation", s.validation, kMaxRecords,
               [](auto& sub, RecordSection& d) { VisitRecord(sub, d, K::kReference); });
    io.Records("test", s.test, kMaxRecords,
               [](auto& sub, RecordSection& d) { VisitRecord(sub, d, K::kReference); });
  }
  if (s.type == JobType::kTrainController || s.type == JobType::kExperiment)
    io.Object("controller", s, [](auto& sub, JobSpec& js) {
      VisitController(sub, js.controller);
      for (auto [name, v] : {std::pair{"max_correction_deg", &js.bounds.max_correction_deg},
                             {"max_correction_mm", &js.bounds.max_correction_mm},
                             {"max_rate_deg_s", &js.bounds.max_rate_deg_s},
                             {"max_rate_mm_s", &js.bounds.max_rate_mm_s}})
        sub.Num(name, *v, Range::NonNegative());
    });
  if (s.type == JobType::kTrainController) {
    io.Str("model", s.model, 1000);
    if (IO::kReading && s.model.empty())
      io.Fail("model", "is required: the id of a trained RKNN model");
  }
  if (s.type == JobType::kExperiment)
    io.Object("phases", s.phases,
              [](auto& sub, engine::ExperimentPhases& p) { VisitPhases(sub, p); });
}

void ReadThresholds(SpecIn& top, const json& doc, JobSpec& s) {
  const auto it = doc.find("thresholds");
  top.Skip("thresholds");
  if (it == doc.end()) return;
  if (!it->is_object()) throw SpecError{"thresholds", "must be an object of metric: limit"};
  const std::vector<std::string> names = MetricNames(s.type);
  for (auto e = it->begin(); e != it->end(); ++e) {
    const std::string path = "thresholds." + e.key();
    if (std::find(names.begin(), names.end(), e.key()) == names.end()) {
      std::string known;
      for (const auto& n : names) known += (known.empty() ? "" : ", ") + n;
      throw SpecError{path, std::string("is not a metric of a ") + JobTypeName(s.type) +
                                " job (known: " + known + ")"};
    }
    if (!e->is_number() || !std::isfinite(e->get<double>()))
      throw SpecError{path, "must be a finite number (the limit)"};
    s.thresholds.push_back({e.key(), e->get<double>(), !HigherIsBetter(e.key())});
  }
}

// What one job may cost (the worker runs it to the end): the plant's RK4 steps over all its
// runs, the control periods of one run (each is stored, 8 columns of doubles), and the work of
// a fit (optimiser iterations x parameters x samples per iteration).
constexpr double kMaxPlantSteps = 1e9;
constexpr double kMaxControlPeriods = 4e6;  // 256 MB per stored trajectory of 8 columns
constexpr double kMaxFitWork = 2e12;

double DurationOf(const engine::ReferenceSpec& r) {
  return r.kind == engine::ReferenceKind::kSamples ? static_cast<double>(r.values.size()) * r.dt
                                                   : r.duration;
}

// Refuses a job whose estimated cost passes the limits above, naming the fields that make it.
void CheckJobCost(const JobSpec& s) {
  const double h = s.plant_options.internal_step;
  double plant_s = 0.0;  // simulated seconds of plant, all runs
  const bool own_reference = s.reference.dataset_id.empty();
  if (own_reference && (s.type == JobType::kSimulate || s.type == JobType::kExperiment))
    plant_s += DurationOf(s.reference.spec) * (s.type == JobType::kExperiment ? 2 : 1);
  double fit_samples = 0.0;  // samples at the model step of the records fitted
  if (s.type == JobType::kIdentify) {
    (void)ForEachRecord(s, [&](const RecordSection& r, const std::string&, const char* role) {
      const bool fitted = std::string(role) == "data";
      if (r.kind == RecordSection::Kind::kPlant && own_reference) {
        plant_s += DurationOf(s.reference.spec);
        if (fitted) fit_samples += (r.to - r.from) / s.rknn.step;
      } else if (r.kind == RecordSection::Kind::kReference && r.reference.dataset_id.empty()) {
        plant_s += DurationOf(r.reference.spec);
      } else if (r.kind == RecordSection::Kind::kSamples && fitted) {
        fit_samples += static_cast<double>(r.u.size()) * r.dt / s.rknn.step;
      }
      return Status::Ok();
    });
  }
  if (s.type == JobType::kExperiment)
    fit_samples = (s.phases.measure_to - s.phases.measure_from) / s.rknn.step;
  char buf[300];
  if (plant_s / h > kMaxPlantSteps) {
    std::snprintf(buf, sizeof buf,
                  "with %.4g s of plant runs gives %.3g RK4 steps; a job may take at most %.0e "
                  "(raise plant.internal_step or shorten the reference)",
                  plant_s, plant_s / h, kMaxPlantSteps);
    throw SpecError{"plant.internal_step", buf};
  }
  if (own_reference &&
      DurationOf(s.reference.spec) / s.plant_options.control_period > kMaxControlPeriods) {
    std::snprintf(buf, sizeof buf,
                  "gives %.3g control periods; a job stores at most %.0e (every one is stored, "
                  "8 columns of doubles: %.0f MB per trajectory); raise plant.control_period or "
                  "split the run",
                  DurationOf(s.reference.spec) / s.plant_options.control_period, kMaxControlPeriods,
                  kMaxControlPeriods * 8 * 8 / 1e6);
    throw SpecError{"reference.duration", buf};
  }
  if (s.type == JobType::kIdentify || s.type == JobType::kExperiment) {
    // auto and experiments may fit twice (both networks; mirrored data and restarts). The
    // grey-box model beside them costs about one RKNN fit on the paper's window and is not
    // counted on its own.
    const bool one =
        s.type == JobType::kIdentify && (s.structure == "linear_rknn" || s.structure == "joint");
    const double fits = one ? 1.0 : 2.0;
    const double restarts = 1.0 + s.rknn.first_stage * (s.rknn.restarts - 1);
    const double work = fits * restarts * (s.rknn.mirror ? 2.0 : 1.0) * 2.0 *
                        s.rknn.optimizer.max_iterations * s.rknn.shape.ParameterCount() *
                        fit_samples;
    if (work > kMaxFitWork) {
      std::snprintf(buf, sizeof buf,
                    "x %d restarts x %d parameters x %.0f samples is %.3g units of fit work; a "
                    "job may take at most %.0e (about an hour on one core)",
                    s.rknn.restarts, s.rknn.shape.ParameterCount(), fit_samples, work, kMaxFitWork);
      throw SpecError{"rknn.iterations",
                      std::to_string(s.rknn.optimizer.max_iterations) + " iterations " + buf};
    }
  }
  if (s.type == JobType::kTrainController || s.type == JobType::kExperiment) {
    const engine::ControllerOptions& c = s.controller;
    // The longest trajectory trajectory_periods may ask for.
    const double longest =
        c.trajectory_duration * (c.trajectory_periods > 0 ? engine::kTrajectoryStretch : 1.0);
    const double samples = (c.random_trajectories + 1) * (longest / s.rknn.step);
    const double params = (c.preview + 2.0) * c.hidden + 1.0 + s.rknn.shape.ParameterCount();
    const double work = c.optimizer.max_iterations * params * samples * 2.0;
    if (work > kMaxFitWork) {
      std::snprintf(buf, sizeof buf,
                    "iterations over %d trajectories of %.3g s with %d hidden units and a preview "
                    "of %d are %.3g units of fit work; a job may take at most %.0e",
                    c.random_trajectories + 1, longest, c.hidden, c.preview, work, kMaxFitWork);
      throw SpecError{"controller.iterations",
                      std::to_string(c.optimizer.max_iterations) + " " + buf};
    }
  }
}

void ValidateSemantics(const JobSpec& s) {
  if (s.type == JobType::kIdentify) Check(s.joint.Validate(), "rknn.joint");
  // The race is the experiment's (against its grey-box candidates on the hold-out); an identify
  // job stops its RKNN against the linear model's bar instead. Not silently ignored.
  if (s.type == JobType::kIdentify && s.rknn.race_factor > 0)
    throw SpecError{"rknn.race_factor",
                    "applies to experiments only (an identify job stops its RKNN against the "
                    "linear model's bar after its first stage)"};
  if (s.type == JobType::kExperiment) {
    // The experiment's joint is an angle: bounds in degrees.
    if (s.bounds.max_correction_mm > 0)
      throw SpecError{"controller.max_correction_mm",
                      "an experiment's joint is an angle: use max_correction_deg"};
    if (s.bounds.max_rate_mm_s > 0)
      throw SpecError{"controller.max_rate_mm_s",
                      "an experiment's joint is an angle: use max_rate_deg_s"};
    Check(s.joint.Validate(), "rknn.joint");
  }
  if (s.bounds.max_correction_deg > 0 && s.bounds.max_correction_mm > 0)
    throw SpecError{"controller.max_correction_mm",
                    "give one of max_correction_deg and max_correction_mm"};
  if (s.bounds.max_rate_deg_s > 0 && s.bounds.max_rate_mm_s > 0)
    throw SpecError{"controller.max_rate_mm_s", "give one of max_rate_deg_s and max_rate_mm_s"};
  Check(s.plant.Validate(), "plant");
  Check(s.plant_options.Validate(), "plant");
  if (s.load_torque) Check(s.load_torque->Validate(), "plant.load_torque");
  if (s.reference.dataset_id.empty()) Check(s.reference.spec.Validate(), "reference");
  const double period = s.plant_options.control_period;
  if (s.reference.dataset_id.empty()) {
    const double duration =
        s.reference.spec.kind == engine::ReferenceKind::kSamples
            ? static_cast<double>(s.reference.spec.values.size()) * s.reference.spec.dt
            : s.reference.spec.duration;
    if (duration < period)
      throw SpecError{"reference.duration", "is shorter than one control period"};
    if (s.type == JobType::kSimulate && s.apply_from >= duration)
      throw SpecError{"apply_from", "must be before the end of the reference"};
    if (s.type == JobType::kIdentify) {
      Check(ForEachRecord(s,
                          [&](const RecordSection& d, const std::string& at, const char*) {
                            if (d.kind != RecordSection::Kind::kPlant) return Status::Ok();
                            if (d.to <= d.from)
                              return Status::Invalid(at + ".to", "must be after " + at + ".from");
                            if (d.to > duration + 1e-12)
                              return Status::Invalid(at + ".to",
                                                     "is past the end of the reference (" +
                                                         std::to_string(duration) + " s)");
                            return Status::Ok();
                          }),
            "");
    }
  }
  if (s.type == JobType::kIdentify || s.type == JobType::kExperiment) {
    Check(s.rknn.Validate(), "rknn");
    if (s.rknn.step < s.plant_options.control_period * (1 - 1e-9))
      throw SpecError{"rknn.step", "must be >= plant.control_period (the logging period)"};
  }
  if (s.type == JobType::kTrainController || s.type == JobType::kExperiment)
    Check(s.controller.Validate(), "controller");
  if (s.type == JobType::kExperiment && s.reference.dataset_id.empty()) {
    const double duration =
        s.reference.spec.kind == engine::ReferenceKind::kSamples
            ? static_cast<double>(s.reference.spec.values.size()) * s.reference.spec.dt
            : s.reference.spec.duration;
    Check(s.phases.Validate(duration), "phases");
    if (s.controller.preview * s.rknn.step >= duration)
      throw SpecError{"controller.preview",
                      "reaches past the reference (N4 * rknn.step >= its duration)"};
  }
  if (s.type == JobType::kExperiment) Check(s.linear.Validate(), "rknn");
  if (s.type == JobType::kIdentify) {
    Check(s.linear.Validate(), "rknn");
    // One unit and one step for every inline record of the job (datasets: checked when resolved).
    Check(ForEachRecord(s,
                        [](const RecordSection& d, const std::string& at, const char*) {
                          if (d.kind != RecordSection::Kind::kReference ||
                              !d.reference.dataset_id.empty())
                            return Status::Ok();
                          return d.reference.spec.Validate().WithFieldPrefix(at + ".reference");
                        }),
          "");
    Check(CheckRecordsAgree(s, {}), "");
    if (s.structure == "rknn" && s.data.size() > 1)
      throw SpecError{"rknn.structure",
                      "\"rknn\" fits one record; several records need \"linear_rknn\""};
  }
}

}  // namespace

const char* UnitName(Unit u) {
  for (const auto& [n, e] : kUnits)
    if (e == u) return n;
  return "?";
}

bool ParseUnit(const std::string& name, Unit& unit) {
  for (const auto& [n, e] : kUnits)
    if (name == n) {
      unit = e;
      return true;
    }
  return false;
}

const char* FigureUnitName(Unit u) {
  return u == Unit::kM || u == Unit::kMm ? "mm" : "deg";
}

double FigureFactor(Unit u) {
  switch (u) {
    case Unit::kRad:
      return 57.29577951308232;
    case Unit::kDeg:
      return 1.0;
    case Unit::kM:
      return 1000.0;
    case Unit::kMm:
      return 1.0;
  }
  return 1.0;
}

Status CheckRecordsAgree(const JobSpec& s, const DatasetFactsFn& dataset_facts) {
  std::string unit, unit_at, dt_at;
  double dt = 0.0;
  const int need = engine::MinRecordSamples(s.rknn.shape);
  return ForEachRecord(
      s, [&](const RecordSection& r, const std::string& at, const char*) -> Status {
        RecordFacts f{"rad", s.plant_options.control_period, -1};
        std::string field = at + ".kind";  // where a unit that disagrees is
        if (r.kind == RecordSection::Kind::kSamples) {
          f = {UnitName(r.unit), r.dt, static_cast<int64_t>(r.u.size())};
          field = at + ".unit";
        } else if (r.kind == RecordSection::Kind::kDataset) {
          if (!dataset_facts) return Status::Ok();  // known once resolved
          auto got = dataset_facts(r, at + ".id");
          if (!got.ok()) return got.status();
          f = *got;
          field = at;
        }
        if (f.samples >= 0) {
          const double at_step = static_cast<double>(f.samples) * f.dt / s.rknn.step;
          if (at_step + 1e-9 < need)
            return Status::Invalid(r.kind == RecordSection::Kind::kSamples ? at + ".u" : at + ".id",
                                   "has " + std::to_string(f.samples) + " samples (" +
                                       std::to_string(static_cast<int64_t>(at_step + 1e-9)) +
                                       " at the model step); the model needs at least " +
                                       std::to_string(need) +
                                       " (its initial window max(N1, N2, 4) + 10)");
        }
        if (unit.empty()) {
          unit = f.unit;
          unit_at = at;
        } else if (f.unit != unit) {
          return Status::Invalid(field, "is in " + f.unit + ", but " + unit_at + " is in " + unit +
                                            ": all records of a job share one unit");
        }
        if (dt == 0.0) {
          dt = f.dt;
          dt_at = at;
        } else if (std::fabs(f.dt - dt) > 1e-6 * dt) {
          return Status::Invalid(at, "is sampled every " + std::to_string(f.dt) + " s, but " +
                                         dt_at + " every " + std::to_string(dt) +
                                         " s: all records of a job share one step");
        }
        return Status::Ok();
      });
}

const char* JobTypeName(JobType t) {
  for (const auto& [n, e] : kJobTypes)
    if (e == t) return n;
  return "?";
}

json SpecDigest(const json& spec) {
  json d = json::object();
  d["thresholds"] =
      spec.is_object() && spec.contains("thresholds") && spec["thresholds"].is_object()
          ? spec["thresholds"]
          : json::object();
  for (const char* section : {"rknn", "controller"}) {
    json it = nullptr;
    if (spec.is_object() && spec.contains(section) && spec[section].is_object())
      it = spec[section].value("iterations", json(nullptr));
    d[section] = {{"iterations", it}};
  }
  return d;
}

bool HigherIsBetter(const std::string& m) {
  const MetricInfo* info = FindMetric(m);
  return info && info->better == Better::kHigher;
}

std::vector<std::string> MetricNames(JobType type) {
  std::vector<std::string> names;
  for (const MetricInfo& m : MetricCatalogue())
    if (std::find(m.types.begin(), m.types.end(), type) != m.types.end()) names.push_back(m.name);
  return names;
}

Result<json> ParseJsonText(const std::string& text, int max_depth) {
  int depth = 0;
  bool too_deep = false;
  // Keys seen in each open object (duplicate keys are refused: which one would count?).
  std::vector<std::vector<std::string>> keys;
  std::string duplicate;
  json::parser_callback_t cb = [&](int d, json::parse_event_t ev, json& parsed) {
    if (ev == json::parse_event_t::object_start || ev == json::parse_event_t::array_start) {
      depth = d + 1;
      if (depth > max_depth) too_deep = true;
    }
    if (ev == json::parse_event_t::object_start) keys.emplace_back();
    if (ev == json::parse_event_t::object_end && !keys.empty()) keys.pop_back();
    if (ev == json::parse_event_t::key && !keys.empty() && parsed.is_string()) {
      const std::string& k = parsed.get_ref<const std::string&>();
      auto& seen = keys.back();
      if (std::find(seen.begin(), seen.end(), k) != seen.end() && duplicate.empty()) duplicate = k;
      seen.push_back(k);
    }
    return !too_deep && duplicate.empty();
  };
  json doc;
  try {
    doc = json::parse(text, cb, /*allow_exceptions=*/false);
  } catch (const json::exception&) {
    doc = json(json::value_t::discarded);  // e.g. number overflow: located below
  }
  if (too_deep)
    return Status::Invalid("", "JSON nests deeper than " + std::to_string(max_depth) + " levels");
  if (!duplicate.empty())
    return Status::Invalid("", "duplicate key \"" + duplicate + "\" in a JSON object");
  if (doc.is_discarded()) {
    // Find the failing position with an exception-based parse for its byte offset.
    size_t pos = 0;
    std::string what = "invalid JSON";
    try {
      json probe = json::parse(text);
      (void)probe;
    } catch (const json::parse_error& e) {
      pos = e.byte;
      what = e.what();
      const auto colon = what.find("syntax error");
      if (colon != std::string::npos) what = what.substr(colon);
    } catch (const json::exception& e) {
      what = e.what();
      const auto close = what.find("] ");
      if (close != std::string::npos) what = what.substr(close + 2);
      return Status::Invalid("", "malformed JSON: " + what);
    }
    size_t line = 1, col = 1;
    for (size_t i = 0; i + 1 < pos && i < text.size(); ++i) {
      if (text[i] == '\n') {
        ++line;
        col = 1;
      } else {
        ++col;
      }
    }
    return Status::Invalid("", "malformed JSON at line " + std::to_string(line) + ", column " +
                                   std::to_string(col) + ": " + what);
  }
  return doc;
}

Result<JobSpec> ParseJobSpec(const json& doc) {
  if (!doc.is_object()) return Status::Invalid("", "a job spec must be a JSON object");
  JobSpec s;
  s.type = JobType::kExperiment;
  try {
    SpecIn in(&doc, "");
    VisitJob(in, s);
    ReadThresholds(in, doc, s);
    in.Finish();
    ValidateSemantics(s);
    CheckJobCost(s);
  } catch (const SpecError& e) {
    return Status::Invalid(e.field, e.message);
  }
  return s;
}

json JobSpecDefaults() {
  json out = json::object();
  for (const char* t : {"simulate", "identify", "train_controller", "experiment"}) {
    json doc = {{"type", t}};
    if (std::string(t) == "train_controller") doc["model"] = "MODEL";
    auto spec = ParseJobSpec(doc);
    JL_DEMAND(spec.ok(), "the default spec of each job type parses");
    json filled = JobSpecToJson(*spec);
    if (filled.contains("model")) filled["model"] = "";
    out[t] = std::move(filled);
  }
  return out;
}

json JobSpecConstraints(const JobSpec& spec) {
  JobSpec s = spec;
  json out = json::object(), constraints = json::object();
  SpecOut o(out, &constraints);
  VisitJob(o, s);
  return constraints;
}

json JobSpecToJson(const JobSpec& spec) {
  JobSpec s = spec;
  json out = json::object();
  SpecOut o(out);
  VisitJob(o, s);
  json th = json::object();
  for (const Threshold& t : s.thresholds) th[t.metric] = t.limit;
  out["thresholds"] = th;
  return out;
}

}  // namespace jointlab::server
