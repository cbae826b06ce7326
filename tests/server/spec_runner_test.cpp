// The job runner: every metric a job reports is a known metric name (so thresholds can name it),
// result documents are complete, models round-trip through their JSON form.
#include "spec_runner.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>

namespace jointlab::server {
namespace {

using nlohmann::json;

JobOutput RunSpec(const json& doc) {
  auto spec = ParseJobSpec(doc);
  EXPECT_TRUE(spec.ok()) << spec.status().ToString();
  auto out = RunJob(*spec, RunContext{});
  EXPECT_TRUE(out.ok()) << out.status().ToString();
  return out.ok() ? *out : JobOutput{};
}

void ExpectKnownMetrics(JobType type, const JobOutput& out) {
  const auto names = MetricNames(type);
  for (const auto& [name, value] : out.metrics)
    EXPECT_NE(std::find(names.begin(), names.end(), name), names.end())
        << name << " is not in MetricNames";
}

TEST(RunnerTest, ExperimentMetricsAreAllKnownAndTheDocumentIsComplete) {
  const json doc = {{"type", "experiment"},
                    {"rknn", {{"iterations", 10}, {"restarts", 1}}},
                    {"controller", {{"iterations", 5}}},
                    {"thresholds", {{"improvement", -100.0}}}};
  const JobOutput out = RunSpec(doc);
  ExpectKnownMetrics(JobType::kExperiment, out);
  ASSERT_EQ(out.models.size(), 4u);  // the RKNN, the controller, the linear and grey-box models
  EXPECT_EQ(out.models[2].kind, "linear_rknn");
  EXPECT_EQ(out.models[3].kind, "joint");
  // auto trains through the model with the lowest hold-out RMS of the three, and says so.
  std::map<std::string, double> m;
  for (const auto& [name, v] : out.metrics) m[name] = v;
  const double rk = m.at("rknn_holdout_rmse_deg"), li = m.at("linear_holdout_rmse_deg"),
               jo = m.at("joint_holdout_rmse_deg");
  const std::string expected = jo < std::min(rk, li) ? "joint" : li < rk ? "linear_rknn" : "rknn";
  EXPECT_EQ(out.reports.at("model").at("kind"), expected);
  EXPECT_EQ(m.at("controller_through_joint"), expected == "joint" ? 1.0 : 0.0);
  EXPECT_EQ(m.at("controller_through_linear"), expected == "linear_rknn" ? 1.0 : 0.0);
  EXPECT_EQ(out.reports.at("model").at("structure"), "auto");
  auto spec = ParseJobSpec(doc);
  const json r = ResultDocument("x1", *spec, out, "succeeded");
  for (const char* k : {"id", "type", "status", "spec", "metrics", "trajectories", "models",
                        "thresholds", "timing", "versions", "reports"})
    EXPECT_TRUE(r.contains(k)) << k;
  EXPECT_TRUE(r["thresholds"]["improvement"]["passed"].get<bool>());
  EXPECT_EQ(r["spec"]["phases"]["apply_from"], 1.5);
  // Every metric the spec list promises for experiments is reported.
  for (const std::string& n : MetricNames(JobType::kExperiment))
    EXPECT_TRUE(r["metrics"].contains(n)) << n;
}

TEST(RunnerTest, IdentifyAndSimulateMetricsAreKnown) {
  ExpectKnownMetrics(
      JobType::kIdentify,
      RunSpec({{"type", "identify"},
               {"rknn", {{"iterations", 5}, {"restarts", 1}}},
               {"validation",
                {{"kind", "reference"}, {"reference", {{"kind", "chirp"}, {"duration", 1.0}}}}}}));
  ExpectKnownMetrics(JobType::kSimulate,
                     RunSpec({{"type", "simulate"}, {"reference", {{"duration", 0.2}}}}));
}

TEST(RunnerTest, ANonFiniteFigureFailsEveryThreshold) {
  JobSpec spec;
  spec.thresholds = {{"rknn_max_error_deg", 0.1, true},
                     {"rknn_accuracy", 0.9, false},
                     {"rknn_rmse_deg", 0.1, true},
                     {"improvement", 0.5, false}};
  JobOutput out;
  out.metrics = {{"rknn_max_error_deg", std::nan("")},
                 {"rknn_accuracy", std::numeric_limits<double>::infinity()},
                 {"rknn_rmse_deg", 0.05},
                 {"improvement", std::nan("")}};
  const std::vector<ThresholdResult> r = EvaluateThresholds(spec, out);
  ASSERT_EQ(r.size(), 4u);
  EXPECT_FALSE(r[0].passed);  // NaN <= 0.1
  EXPECT_FALSE(r[1].passed);  // +inf >= 0.9 would hold: a non-finite figure never passes
  EXPECT_TRUE(r[2].passed);
  EXPECT_FALSE(r[3].passed);  // NaN >= 0.5
  for (const ThresholdResult& t : r) EXPECT_TRUE(t.found);
}

// The structure auto keeps by the candidates' figures: the lowest validation RMSE among the
// linear + neural model and those of the paper's RKNN and the grey-box joint model that are no
// worse than the linear model on every validation record and beat it by min_gain overall.
std::string ExpectedKept(const json& c) {
  std::string kept = "linear_rknn";
  double best = c["linear_rknn_rmse"].get<double>();
  for (const char* k : {"rknn", "joint"}) {
    const std::string rmse = std::string(k) + "_rmse";
    if (!c.contains(rmse)) continue;
    const bool each = c[std::string(k) + "_no_worse_than_linear_on_each_record"].get<bool>();
    EXPECT_EQ(each, c[rmse].get<double>() <= c["linear_rmse"].get<double>() * (1 + 1e-12)) << k;
    const bool gain = c[std::string(k) + "_gains_min_gain"].get<bool>();
    EXPECT_EQ(gain, c[rmse].get<double>() <=
                        (1.0 - c["min_gain"].get<double>()) * c["linear_rmse"].get<double>());
    if (each && gain && c[rmse].get<double>() < best) {
      best = c[rmse].get<double>();
      kept = k;
    }
  }
  return kept;
}

// A first-order lag driven by two sines: the linear model is exact, so under "auto" the
// paper's RKNN, fitted only to be compared, cannot pass its bar and stops after its first stage
// ("stopped_early"); with rknn.give_up_at 0 it runs every iteration, and the job keeps the same
// model either way.
TEST(RunnerTest, AutoStopsTheRknnThatCannotPassTheLinearBar) {
  auto record = [](double f1, double f2) {
    json u = json::array(), y = json::array();
    double yk = 0.0;
    for (int k = 0; k < 1500; ++k) {
      const double t = 1e-3 * k;
      const double uk = 0.01 * std::sin(2 * M_PI * f1 * t) + 0.004 * std::sin(2 * M_PI * f2 * t);
      u.push_back(uk);
      y.push_back(yk);
      yk += 0.05 * (uk - yk);
    }
    return json{{"kind", "samples"}, {"dt", 1e-3}, {"u", u}, {"y", y}};
  };
  auto spec = [&](double give_up_at) {
    return json{{"type", "identify"},
                {"plots", false},
                {"rknn",
                 {{"iterations", 40},
                  {"restarts", 2},
                  {"joint_iterations", 20},
                  {"give_up_at", give_up_at}}},
                {"data", json::array({record(1.0, 3.7)})},
                {"validation", json::array({record(1.3, 2.9)})}};
  };
  const JobOutput early = RunSpec(spec(0.4));
  const json& c = early.reports["selection"]["candidates"];
  ASSERT_TRUE(c.contains("rknn_checks")) << c.dump();
  ASSERT_EQ(c["rknn_checks"].size(), 3u) << c.dump();
  EXPECT_EQ(c["rknn_checks"][0]["after"], "restart 1");
  EXPECT_EQ(c["rknn_checks"][2]["after"], "first stage");
  EXPECT_GT(c["rknn_checks"][2]["rmse"].get<double>(), 2.0 * 0.95 * c["linear_rmse"].get<double>());
  EXPECT_EQ(c["rknn_stopped_early"], true);
  const JobOutput whole = RunSpec(spec(0.0));
  const json& w = whole.reports["selection"]["candidates"];
  EXPECT_FALSE(w.contains("rknn_checks"));
  EXPECT_EQ(w["kept"], c["kept"]);
  EXPECT_NE(c["kept"], "rknn");
  // The same figures, but for how long the correction ran.
  auto figures = [](const JobOutput& o) {
    auto m = o.metrics;
    m.erase(std::remove_if(m.begin(), m.end(),
                           [](const auto& kv) {
                             return kv.first == "rknn_iterations" ||
                                    kv.first == "rknn_final_objective";
                           }),
            m.end());
    return m;
  };
  EXPECT_EQ(figures(early), figures(whole));
}

// A record sampled every 4 ms is fitted at 4 ms, not at the 2 ms default (a model is never
// finer than its data); a step the spec gives is kept.
TEST(RunnerTest, TheModelStepIsNeverFinerThanTheData) {
  json u = json::array(), y = json::array();
  double yk = 0.0;
  for (int k = 0; k < 600; ++k) {
    const double uk = 0.01 * std::sin(2 * M_PI * 0.8 * 4e-3 * k);
    u.push_back(uk);
    y.push_back(yk);
    yk += 0.1 * (uk - yk);
  }
  auto spec = [&](json rknn) {
    rknn["iterations"] = 5;
    rknn["joint_iterations"] = 5;
    return json{{"type", "identify"},
                {"plots", false},
                {"rknn", rknn},
                {"data", json::array({{{"kind", "samples"}, {"dt", 4e-3}, {"u", u}, {"y", y}}})}};
  };
  auto step_of = [](const JobOutput& o) {
    EXPECT_FALSE(o.models.empty());
    return o.models.empty() ? 0.0 : o.models[0].scaling.value("step_s", 0.0);
  };
  for (const char* structure : {"linear_rknn", "rknn", "joint"}) {
    EXPECT_DOUBLE_EQ(step_of(RunSpec(spec({{"structure", structure}}))), 4e-3) << structure;
    EXPECT_DOUBLE_EQ(step_of(RunSpec(spec({{"structure", structure}, {"step", 2e-3}}))), 2e-3)
        << structure;
  }
}

TEST(RunnerTest, AutoKeepsTheStructureThatValidatesBest) {
  const json validation = {{"kind", "reference"},
                           {"reference", {{"kind", "chirp"}, {"duration", 1.0}}}};
  const JobOutput out = RunSpec({{"type", "identify"},
                                 {"rknn", {{"iterations", 40}, {"restarts", 1}}},
                                 {"validation", validation}});
  const json& sel = out.reports["selection"];
  const json& c = sel["candidates"];
  ASSERT_TRUE(c.contains("rknn_rmse") && c.contains("linear_rknn_rmse") && c.contains("joint_rmse"))
      << sel.dump();
  // The three fits on two threads: the same figures and the same model, bit for bit.
  const JobOutput par = RunSpec({{"type", "identify"},
                                 {"threads", 2},
                                 {"rknn", {{"iterations", 40}, {"restarts", 1}}},
                                 {"validation", validation}});
  EXPECT_EQ(par.metrics, out.metrics);
  EXPECT_EQ(par.reports["selection"]["candidates"], c);
  ASSERT_EQ(par.models.size(), out.models.size());
  EXPECT_EQ(par.models[0].weights, out.models[0].weights);
  EXPECT_EQ(c["on"], "validation");
  const std::string kept = ExpectedKept(c);
  EXPECT_EQ(sel["structure"], kept) << sel.dump();
  EXPECT_EQ(c["kept"], kept);
  ASSERT_EQ(out.models.size(), 1u);
  EXPECT_EQ(out.models[0].kind, kept);
  // Several fitted records: linear + neural and the grey-box model (the paper's RKNN fits one
  // record).
  const json win = {{"kind", "plant"}, {"from", 0.0}, {"to", 0.5}};
  const json win2 = {{"kind", "plant"}, {"from", 0.5}, {"to", 1.0}};
  const JobOutput two = RunSpec({{"type", "identify"},
                                 {"rknn", {{"iterations", 10}}},
                                 {"data", json::array({win, win2})},
                                 {"validation", validation}});
  const json& c2 = two.reports["selection"]["candidates"];
  EXPECT_FALSE(c2.contains("rknn_rmse"));
  EXPECT_EQ(two.reports["selection"]["structure"], ExpectedKept(c2));
  // structure "joint" fits the grey-box model alone (with the linear model beside it).
  const JobOutput joint = RunSpec({{"type", "identify"},
                                   {"rknn", {{"structure", "joint"}, {"joint_iterations", 100}}},
                                   {"validation", validation}});
  EXPECT_EQ(joint.reports["selection"]["structure"], "joint");
  ASSERT_EQ(joint.models.size(), 1u);
  EXPECT_EQ(joint.models[0].kind, "joint");
  EXPECT_TRUE(joint.reports.contains("joint"));
  // rknn.joint_gravity: the model carries the term (19 parameters with 3 drive states) and its
  // coefficients, and comes back from its document with it.
  const JobOutput heavy = RunSpec({{"type", "identify"},
                                   {"rknn",
                                    {{"structure", "joint"},
                                     {"joint_iterations", 60},
                                     {"joint_gravity", true},
                                     {"joint_substeps", 2}}},
                                   {"validation", validation}});
  ASSERT_EQ(heavy.models.size(), 1u);
  EXPECT_EQ(heavy.models[0].weights.size(), 19u);
  EXPECT_EQ(heavy.models[0].structure["gravity"], true);
  EXPECT_TRUE(heavy.models[0].structure["physical"].contains("gravity_sin_per_inertia"));
  EXPECT_EQ(heavy.models[0].scaling["radians_per_unit"], 1.0);  // rad data
  Unit hu = Unit::kMm;
  auto back = TrainingModelFromOutput(*ModelFromJson(ModelToJson(heavy.models[0])), hu);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_TRUE(std::get<engine::JointModel>(*back).gravity);
}

// An identify job that fits several structures says which fit each objective is of, and its
// iteration count never steps back.
TEST(RunnerTest, IdentifyProgressNamesTheFitOfEachObjective) {
  auto spec = ParseJobSpec(
      {{"type", "identify"},
       {"rknn", {{"iterations", 20}, {"restarts", 1}}},
       {"validation",
        {{"kind", "reference"}, {"reference", {{"kind", "chirp"}, {"duration", 1.0}}}}}});
  ASSERT_TRUE(spec.ok()) << spec.status().ToString();
  std::map<std::string, int> stages;
  int last = -1, back = 0;
  RunContext ctx;
  ctx.on_progress = [&](const Progress& p) {
    if (p.phase != "identify") return;
    ++stages[p.stage];
    if (p.iteration < last) ++back;
    last = p.iteration;
  };
  ASSERT_TRUE(RunJob(*spec, ctx).ok());
  EXPECT_EQ(stages.count(""), 0u) << "a report without its fit";
  for (const char* s : {"linear + neural", "RKNN", "grey-box"}) EXPECT_GT(stages[s], 0) << s;
  EXPECT_EQ(back, 0);
}

TEST(RunnerTest, ModelsRoundTripThroughJson) {
  const JobOutput out = RunSpec({{"type", "experiment"},
                                 {"rknn", {{"iterations", 3}, {"restarts", 1}}},
                                 {"controller", {{"iterations", 2}}}});
  ASSERT_EQ(out.models.size(), 4u);
  Unit unit = Unit::kMm;
  // The grey-box model comes back equal, a controller can be trained through it, and a
  // document with a wrong parameter count is refused naming theta.
  Unit junit = Unit::kMm;
  auto joint = TrainingModelFromOutput(*ModelFromJson(ModelToJson(out.models[3])), junit);
  ASSERT_TRUE(joint.ok()) << joint.status().ToString();
  ASSERT_TRUE(std::holds_alternative<engine::JointModel>(*joint));
  EXPECT_EQ(junit, Unit::kRad);
  EXPECT_EQ(std::get<engine::JointModel>(*joint).theta.size(),
            static_cast<long>(out.models[3].weights.size()));
  ModelOutput short_joint = out.models[3];
  short_joint.weights.pop_back();
  EXPECT_EQ(TrainingModelFromOutput(short_joint, junit).status().field(), "theta");
  auto lin = TrainingModelFromOutput(*ModelFromJson(ModelToJson(out.models[2])), unit);
  ASSERT_TRUE(lin.ok()) << lin.status().ToString();
  ASSERT_TRUE(std::holds_alternative<engine::LinearNeuralModel>(*lin));
  EXPECT_FALSE(std::get<engine::LinearNeuralModel>(*lin).neural_active);
  EXPECT_EQ(unit, Unit::kRad);
  auto rk = ModelFromJson(ModelToJson(out.models[0]));
  ASSERT_TRUE(rk.ok());
  auto rknn = RknnFromOutput(*rk);
  ASSERT_TRUE(rknn.ok()) << rknn.status().ToString();
  EXPECT_EQ(rknn->theta.size(), static_cast<long>(out.models[0].weights.size()));
  auto c = ControllerFromOutput(*ModelFromJson(ModelToJson(out.models[1])));
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  EXPECT_FALSE(ControllerFromOutput(out.models[0]).ok());
  ModelOutput broken = out.models[0];
  broken.weights.pop_back();
  EXPECT_EQ(RknnFromOutput(broken).status().field(), "weights");
  // Found by the model fuzz target: a size given as a huge or fractional number was converted
  // to int (undefined behaviour); it is refused naming the structure.
  for (const json& bad : {json(2.44444e46), json(2.5), json(-1e10), json("4")}) {
    ModelOutput m = out.models[0];
    m.structure["states"] = bad;
    EXPECT_EQ(RknnFromOutput(m).status().field(), "structure") << bad.dump();
    ModelOutput c2 = out.models[1];
    c2.structure["hidden"] = bad;
    EXPECT_EQ(ControllerFromOutput(c2).status().field(), "structure") << bad.dump();
  }
}

}  // namespace
}  // namespace jointlab::server
