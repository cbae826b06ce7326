// Job spec parsing: defaults, strictness, field paths, round trip.
#include "spec.h"

#include <gtest/gtest.h>

#include <cmath>

namespace jointlab::server {
namespace {

using nlohmann::json;

Status ParseError(const std::string& text) {
  auto doc = ParseJsonText(text);
  if (!doc.ok()) return doc.status();
  auto spec = ParseJobSpec(*doc);
  return spec.ok() ? Status::Ok() : spec.status();
}

TEST(SpecTest, DefaultsAreThePaperScenario) {
  auto spec = ParseJobSpec(json::object());
  ASSERT_TRUE(spec.ok()) << spec.status().ToString();
  EXPECT_EQ(spec->type, JobType::kExperiment);
  EXPECT_DOUBLE_EQ(spec->plant.J_A, 1092.0);
  EXPECT_DOUBLE_EQ(spec->plant_options.internal_step, 1e-5);
  EXPECT_DOUBLE_EQ(spec->plant_options.control_period, 1e-3);
  EXPECT_EQ(spec->reference.spec.kind, engine::ReferenceKind::kSine);
  EXPECT_DOUBLE_EQ(spec->reference.spec.amplitude_deg, 0.52);
  EXPECT_DOUBLE_EQ(spec->reference.spec.duration, 3.5);
}

TEST(SpecTest, FieldPathsInErrors) {
  EXPECT_EQ(ParseError(R"({"type":"simulate","plant":{"J_A":0}})").field(), "plant.J_A");
  EXPECT_EQ(ParseError(R"({"type":"simulate","plant":{"J_A":-1}})").message(), "must be > 0");
  EXPECT_EQ(ParseError(R"({"type":"simulate","plant":{"J_A":"big"}})").field(), "plant.J_A");
  EXPECT_EQ(ParseError(R"({"type":"simulate","plant":{"phi_B":1e-3}})").field(), "plant.phi_LM");
  EXPECT_EQ(ParseError(R"({"type":"simulate","plant":{"stiffness":"soft"}})").field(),
            "plant.stiffness");
  EXPECT_EQ(ParseError(R"({"type":"simulate","plant":{"control_period":1.5e-5}})").field(),
            "plant.control_period");
  EXPECT_EQ(ParseError(R"({"type":"simulate","plant":{"J_X":1}})").field(), "plant.J_X");
  EXPECT_EQ(ParseError(R"({"type":"walk"})").field(), "type");
  EXPECT_EQ(ParseError(R"({"type":"identify","rknn":{"race_factor":4}})").field(),
            "rknn.race_factor");
  EXPECT_EQ(ParseError(R"({"type":"simulate","colour":"red"})").field(), "colour");
  EXPECT_EQ(ParseError(R"({"type":"simulate","reference":{"kind":"sine","duration":0}})").field(),
            "reference.duration");
  EXPECT_EQ(
      ParseError(
          R"({"type":"simulate","reference":{"kind":"samples","dt":0.001,"values":[0,1,"x"]}})")
          .field(),
      "reference.values[2]");
  EXPECT_EQ(
      ParseError(
          R"({"type":"simulate","reference":{"kind":"multisine","components":[{"frequency_hz":-1}]}})")
          .field(),
      "reference.components[0].frequency_hz");
  EXPECT_EQ(ParseError(R"({"type":"simulate","reference":{"kind":"random","tones":0}})").field(),
            "reference.tones");
  EXPECT_EQ(
      ParseError(
          R"({"type":"simulate","plant":{"load_torque":{"kind":"samples","dt":0.001,"values":[]}}})")
          .field(),
      "plant.load_torque.values");
  EXPECT_EQ(ParseError(R"({"type":"simulate","thresholds":{"speed":1}})").field(),
            "thresholds.speed");
  EXPECT_EQ(ParseError(R"({"type":"simulate","thresholds":{"tracking_rmse_deg":"low"}})").field(),
            "thresholds.tracking_rmse_deg");
  const Status overflow = ParseError(R"({"type":"simulate","plant":{"J_A":1e999}})");
  EXPECT_EQ(overflow.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(overflow.message().find("overflow"), std::string::npos) << overflow.message();
  EXPECT_EQ(ParseError(R"({"type":"simulate","apply_from":99})").field(), "apply_from");
  // An experiment's model choice: rknn, linear or auto; a linear + neural fit is for identify.
  EXPECT_EQ(ParseError(R"({"type":"experiment","rknn":{"structure":"linear_rknn"}})").field(),
            "rknn.structure");
  EXPECT_EQ(ParseError(R"({"type":"experiment","rknn":{"linear_order":7}})").field(),
            "rknn.linear_order");
  EXPECT_EQ(ParseError(R"({"type":"identify","rknn":{"structure":"linear"}})").field(),
            "rknn.structure");
  auto linear = ParseJobSpec(json::parse(R"({"type":"experiment","rknn":{"structure":"linear"}})"));
  ASSERT_TRUE(linear.ok()) << linear.status().ToString();
  EXPECT_EQ(linear->structure, "linear");
}

TEST(SpecTest, NamesWithControlCharactersOrBidiOverridesAreRefused) {
  for (const std::string& bad :
       {std::string("a\0b", 3), std::string("red \x1b[31mX"), std::string("tab\there"),
        std::string("c1 \xc2\x9b"), std::string("rlo \xe2\x80\xae"),
        std::string("fsi \xe2\x81\xa8")}) {
    const json doc = {{"type", "simulate"}, {"name", bad}};
    auto r = ParseJobSpec(doc);
    ASSERT_FALSE(r.ok()) << bad;
    EXPECT_EQ(r.status().field(), "name");
  }
  // Other scripts and symbols are names like any other.
  EXPECT_TRUE(ParseJobSpec(
                  json{{"type", "simulate"}, {"name", "Gelenk \xc3\xa4 \xe2\x80\x94 \xe6\x97\xa5"}})
                  .ok());
}

TEST(SpecTest, JobsTooLargeToRunAreRefusedNamingTheField) {
  // The probes of an adversarial review: each valid field by field, too large as a whole.
  EXPECT_EQ(ParseError(R"({"type":"simulate","plant":{"internal_step":0.000072,)"
                       R"("control_period":0.000072},"reference":{"duration":3600}})")
                .field(),
            "reference.duration");
  EXPECT_EQ(ParseError(R"({"type":"simulate","plant":{"internal_step":1e-10},)"
                       R"("reference":{"duration":3600}})")
                .field(),
            "plant.internal_step");
  // 1e7 periods passed the cost limits and stored a 640 MB trajectory: now refused, with the
  // stored size said; 4e6 periods (256 MB) is the most a job stores.
  const Status big = ParseError(R"({"type":"simulate","plant":{"internal_step":0.00036,)"
                                R"("control_period":0.00036},"reference":{"duration":3600}})");
  EXPECT_EQ(big.field(), "reference.duration");
  EXPECT_NE(big.message().find("256 MB"), std::string::npos) << big.message();
  EXPECT_TRUE(ParseJobSpec(json::parse(R"({"type":"simulate","plant":{"internal_step":0.001,)"
                                       R"("control_period":0.001},"reference":{"duration":1999}})"))
                  .ok());
  EXPECT_EQ(ParseError(R"({"type":"identify","rknn":{"states":64,"hidden":{"f":512,"h":512,)"
                       R"("i":512},"iterations":100000,"restarts":64}})")
                .field(),
            "rknn.iterations");
  EXPECT_EQ(ParseError(R"({"type":"train_controller","model":"m","controller":{"hidden":512,)"
                       R"("preview":1000,"iterations":100000,"random_trajectories":64}})")
                .field(),
            "controller.iterations");
  // An identify job's plant runs count: a validation reference of an hour at 1e-7 s.
  EXPECT_EQ(ParseError(R"({"type":"identify","plant":{"internal_step":1e-7},"validation":)"
                       R"({"kind":"reference","reference":{"duration":3600}}})")
                .field(),
            "plant.internal_step");
  // What a user runs is far inside the limits.
  EXPECT_TRUE(ParseError(R"({"type":"simulate","reference":{"duration":3600}})").ok());
  EXPECT_TRUE(ParseError(R"({"type":"experiment"})").ok());
  EXPECT_TRUE(ParseError(R"({"type":"identify","rknn":{"iterations":5000}})").ok());
}

TEST(SpecTest, MalformedJsonNamesLineAndColumn) {
  const Status st = ParseError("{\n  \"type\": \"simulate\",\n  \"plant\": {,}\n}");
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("line 3"), std::string::npos) << st.message();
}

TEST(SpecTest, DuplicateKeysAreRefused) {
  const Status st = ParseError(R"({"type":"simulate","plant":{"J_A":1,"J_A":2}})");
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(st.message().find("duplicate key \"J_A\""), std::string::npos) << st.message();
  EXPECT_TRUE(
      ParseError(R"({"type":"simulate","plant":{"J_A":1},"reference":{"duration":1}})").ok());
}

TEST(SpecTest, DeepNestingIsRefused) {
  std::string deep(200, '[');
  deep += std::string(200, ']');
  const Status st = ParseError(deep);
  EXPECT_NE(st.message().find("deeper"), std::string::npos) << st.message();
}

TEST(SpecTest, RoundTripFillsDefaults) {
  auto spec = ParseJobSpec(json::parse(R"({"type":"simulate","plant":{"c_G":9e6},
      "reference":{"kind":"chirp","f1_hz":3},"thresholds":{"tracking_rmse_deg":0.1}})"));
  ASSERT_TRUE(spec.ok()) << spec.status().ToString();
  const json filled = JobSpecToJson(*spec);
  EXPECT_EQ(filled["plant"]["c_G"], 9e6);
  EXPECT_EQ(filled["plant"]["J_M"], 0.0145);
  EXPECT_EQ(filled["plant"]["stiffness"], "continuous");
  EXPECT_EQ(filled["reference"]["kind"], "chirp");
  EXPECT_EQ(filled["reference"]["f0_hz"], 0.5);
  EXPECT_EQ(filled["thresholds"]["tracking_rmse_deg"], 0.1);
  auto again = ParseJobSpec(filled);
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_EQ(JobSpecToJson(*again), filled);
}

TEST(SpecTest, ThresholdDirection) {
  EXPECT_TRUE(HigherIsBetter("rknn_accuracy"));
  EXPECT_TRUE(HigherIsBetter("improvement"));
  EXPECT_FALSE(HigherIsBetter("tracking_rmse_deg"));
}

}  // namespace
}  // namespace jointlab::server

namespace jointlab::server {
namespace {

// A value just outside a range (below it where it has a lower bound, else above it).
double Outside(const Range& r) {
  if (std::isfinite(r.lo)) return r.lo_open ? r.lo : r.lo - 1.0;
  return r.hi * 2.0 + 1.0;
}

// Every field of an engine options table: the range the job spec's visitor states for it (the
// constraints the OpenAPI schema shows, at section.field) is the table's, and a value just
// outside it is refused naming section.field. So the parser's range is the engine's.
template <typename T>
void ExpectParserUsesTable(const FieldTable<T>& table, const std::string& type,
                           const std::string& section, const char* skip = "") {
  auto defaults = ParseJobSpec({{"type", type}});
  ASSERT_TRUE(defaults.ok());
  const json all = JobSpecConstraints(*defaults);
  ASSERT_TRUE(all.contains(section) && all[section].contains("properties")) << section;
  const json c = {{section, all[section]["properties"]}};
  for (const NumField<T>& f : table.nums) {
    if (std::string(f.name) == skip) continue;
    ASSERT_TRUE(c[section].contains(f.name)) << section << "." << f.name;
    const json& got = c[section][std::string(f.name)];
    const Range& r = f.range;
    EXPECT_EQ(got.contains("minimum"), std::isfinite(r.lo)) << f.name;
    if (std::isfinite(r.lo)) {
      EXPECT_EQ(got["minimum"].get<double>(), r.lo) << f.name;
    }
    EXPECT_EQ(got.contains("exclusiveMinimum"), r.lo_open) << f.name;
    EXPECT_EQ(got.contains("maximum"), std::isfinite(r.hi)) << f.name;
    if (std::isfinite(r.hi)) {
      EXPECT_EQ(got["maximum"].get<double>(), r.hi) << f.name;
    }
    const double bad = Outside(r);
    auto spec = ParseJobSpec({{"type", type}, {section, {{f.name, bad}}}});
    ASSERT_FALSE(spec.ok()) << section << "." << f.name << " = " << bad;
    EXPECT_EQ(spec.status().field(), section + "." + f.name);
  }
  for (const IntField<T>& f : table.ints) {
    ASSERT_TRUE(c[section].contains(f.name)) << section << "." << f.name;
    const json& ci = c[section][std::string(f.name)];
    EXPECT_EQ(ci["minimum"].get<int>(), f.lo) << f.name;
    EXPECT_EQ(ci["maximum"].get<int>(), f.hi) << f.name;
    for (int bad : {f.lo - 1, f.hi + 1}) {
      auto spec = ParseJobSpec({{"type", type}, {section, {{f.name, bad}}}});
      ASSERT_FALSE(spec.ok()) << section << "." << f.name << " = " << bad;
      EXPECT_EQ(spec.status().field(), section + "." + f.name);
    }
  }
}

TEST(SpecTest, TheParserTakesEveryRangeFromTheEngine) {
  ExpectParserUsesTable(engine::PlantParams::Fields(), "simulate", "plant");
  ExpectParserUsesTable(engine::PlantOptions::Fields(), "simulate", "plant");
  ExpectParserUsesTable(engine::ControllerOptions::Fields(), "experiment", "controller");
  ExpectParserUsesTable(engine::ExperimentPhases::Fields(), "experiment", "phases");
  ExpectParserUsesTable(engine::OptimizerOptions::Fields(), "identify", "rknn");
  // angle_scale is spelled angle_scale_deg in a spec (same range, in degrees).
  ExpectParserUsesTable(engine::IdentifyOptions::Fields(), "identify", "rknn", "angle_scale");
  ExpectParserUsesTable(engine::LinearNeuralOptions::Fields(), "identify", "rknn");
  auto deg = ParseJobSpec({{"type", "identify"}, {"rknn", {{"angle_scale_deg", -1.0}}}});
  EXPECT_EQ(deg.status().field(), "rknn.angle_scale_deg");
}

}  // namespace
}  // namespace jointlab::server
