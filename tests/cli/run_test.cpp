// `jointlab run` and `jointlab bench` as a user calls them: exit codes, outputs, files.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

struct Output {
  int code = -1;
  std::string out;
};

// Runs `jointlab ARGS` through the shell, stdin from `input`, stderr into out when asked.
Output Jointlab(const std::string& args, const std::string& input = "", bool with_stderr = false) {
  const fs::path in = fs::temp_directory_path() / ("jl_in_" + std::to_string(::getpid()));
  { std::ofstream(in) << input; }
  const std::string cmd = std::string(JOINTLAB_BINARY) + " " + args + " < " + in.string() +
                          (with_stderr ? " 2>&1" : " 2>/dev/null");
  Output o;
  FILE* p = ::popen(cmd.c_str(), "r");
  std::array<char, 4096> buf;
  size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), p)) > 0) o.out.append(buf.data(), n);
  const int st = ::pclose(p);
  o.code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  fs::remove(in);
  return o;
}

const std::string kExample = std::string(JOINTLAB_SOURCE_DIR) + "/examples/paper-baseline.json";

TEST(RunCommandTest, PaperBaselineJson) {
  const Output o = Jointlab("run " + kExample + " --json");
  ASSERT_EQ(o.code, 0) << o.out;
  const json doc = json::parse(o.out);
  EXPECT_EQ(doc["type"], "simulate");
  EXPECT_EQ(doc["status"], "succeeded");
  EXPECT_NEAR(doc["metrics"]["tracking_max_error_deg"].get<double>(), 0.1189, 5e-4);
  EXPECT_NEAR(doc["metrics"]["tracking_rmse_deg"].get<double>(), 0.0602, 5e-4);
  EXPECT_EQ(doc["spec"]["plant"]["J_A"], 1092.0);
  EXPECT_EQ(doc["trajectories"][0]["samples"], 2500);
  EXPECT_EQ(doc["versions"]["ipopt"], "3.11.9");
}

TEST(RunCommandTest, StdinAndCsvOut) {
  const fs::path dir = fs::temp_directory_path() / ("jl_out_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  const Output o = Jointlab("run - --out " + dir.string(),
                            R"({"type":"simulate","reference":{"kind":"sine","duration":0.1}})");
  ASSERT_EQ(o.code, 0) << o.out;
  std::ifstream csv(dir / "run.csv");
  std::string header;
  std::getline(csv, header);
  EXPECT_EQ(header.rfind("t,r,u,y", 0), 0u) << header;
  int rows = 0;
  for (std::string line; std::getline(csv, line);) ++rows;
  EXPECT_EQ(rows, 100);
  EXPECT_TRUE(fs::exists(dir / "result.json"));
  fs::remove_all(dir);
}

TEST(RunCommandTest, BadSpecExitsTwoNamingTheField) {
  const Output o = Jointlab("run -", R"({"type":"simulate","plant":{"J_A":-3}})", true);
  EXPECT_EQ(o.code, 2);
  EXPECT_NE(o.out.find("plant.J_A: must be > 0"), std::string::npos) << o.out;
  EXPECT_EQ(Jointlab("run -", "{not json").code, 2);
  EXPECT_EQ(Jointlab("run /nonexistent/spec.json").code, 2);
  EXPECT_EQ(Jointlab("run --frobnicate " + kExample).code, 2);
  EXPECT_EQ(Jointlab("frobnicate").code, 2);
}

TEST(RunCommandTest, ThresholdsDecideTheExitCode) {
  const Output pass = Jointlab(
      "run - --json",
      R"({"type":"simulate","reference":{"duration":2.5},"thresholds":{"tracking_max_error_deg":0.2}})");
  EXPECT_EQ(pass.code, 0);
  EXPECT_TRUE(json::parse(pass.out)["thresholds"]["tracking_max_error_deg"]["passed"].get<bool>());
  const Output miss = Jointlab(
      "run - --json",
      R"({"type":"simulate","reference":{"duration":2.5},"thresholds":{"tracking_max_error_deg":0.05}})");
  EXPECT_EQ(miss.code, 1);
  EXPECT_FALSE(json::parse(miss.out)["thresholds"]["tracking_max_error_deg"]["passed"].get<bool>());
}

TEST(BenchCommandTest, JsonHasMedians) {
  const Output o = Jointlab("bench --json --filter plant_paper_run --repetitions 1");
  ASSERT_EQ(o.code, 0) << o.out;
  const json doc = json::parse(o.out);
  ASSERT_EQ(doc["benchmarks"].size(), 1u);
  EXPECT_EQ(doc["benchmarks"][0]["name"], "plant_paper_run");
  EXPECT_GT(doc["benchmarks"][0]["median_s"].get<double>(), 0.0);
  EXPECT_EQ(Jointlab("bench --bogus").code, 2);
}

}  // namespace

namespace {

TEST(RunCommandTest, IdentifyThenTrainThenSimulateThroughModelFiles) {
  const fs::path dir = fs::temp_directory_path() / ("jl_chain_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  // The paper's RKNN alone: a controller is trained through it (linear_rknn: below).
  const Output id =
      Jointlab("run - --json --out " + (dir / "id").string(),
               R"({"type":"identify","rknn":{"structure":"rknn","iterations":30,"restarts":1}})");
  ASSERT_EQ(id.code, 0) << id.out;
  const json idoc = json::parse(id.out);
  EXPECT_EQ(idoc["models"][0]["kind"], "rknn");
  EXPECT_TRUE(idoc["metrics"].contains("rknn_extrapolation_max_error_deg"));
  EXPECT_EQ(idoc["reports"]["rknn"]["iterations"], 30);
  ASSERT_TRUE(fs::exists(dir / "id" / "rknn_model.json"));
  ASSERT_TRUE(fs::exists(dir / "id" / "identification.csv"));

  const std::string model = (dir / "id" / "rknn_model.json").string();
  const Output tc = Jointlab(
      "run - --json --out " + (dir / "tc").string(),
      R"({"type":"train_controller","model":")" + model + R"(","controller":{"iterations":10}})");
  ASSERT_EQ(tc.code, 0) << tc.out;
  EXPECT_EQ(json::parse(tc.out)["models"][0]["kind"], "controller");
  const std::string ctrl = (dir / "tc" / "controller_model.json").string();
  const Output sim =
      Jointlab("run - --json", R"({"type":"simulate","controller":")" + ctrl +
                                   R"(","apply_from":1.5,"reference":{"duration":2.5}})");
  ASSERT_EQ(sim.code, 0) << sim.out;
  EXPECT_GT(json::parse(sim.out)["metrics"]["tracking_max_error_deg"].get<double>(), 0.0);
  // An RKNN is not a controller, and a missing file is named.
  const Output wrong =
      Jointlab("run -", R"({"type":"simulate","controller":")" + model + R"("})", true);
  EXPECT_EQ(wrong.code, 2);
  EXPECT_NE(wrong.out.find("controller:"), std::string::npos) << wrong.out;
  const Output missing =
      Jointlab("run -", R"({"type":"train_controller","model":"/nonexistent/m.json"})", true);
  EXPECT_EQ(missing.code, 2);
  EXPECT_NE(missing.out.find("model:"), std::string::npos) << missing.out;

  // A linear + neural model file: the controller is trained through it, and the job says so.
  const Output lid = Jointlab("run - --json --out " + (dir / "lid").string(),
                              R"({"type":"identify","rknn":{"structure":"linear_rknn",)"
                              R"("iterations":10}})");
  ASSERT_EQ(lid.code, 0) << lid.out;
  const std::string lmodel = (dir / "lid" / "linear_rknn_model.json").string();
  ASSERT_TRUE(fs::exists(lmodel));
  const Output ltc = Jointlab("run - --json", R"({"type":"train_controller","model":")" + lmodel +
                                                  R"(","controller":{"iterations":10}})");
  ASSERT_EQ(ltc.code, 0) << ltc.out;
  const json ldoc = json::parse(ltc.out);
  EXPECT_EQ(ldoc["reports"]["model"]["kind"], "linear_rknn");
  EXPECT_LT(ldoc["metrics"]["controller_predicted_rmse_deg"].get<double>(),
            ldoc["metrics"]["controller_passthrough_predicted_rmse_deg"].get<double>());
  fs::remove_all(dir);
}

TEST(RunCommandTest, BadExperimentSpecsExitTwo) {
  auto err = [](const std::string& spec) { return Jointlab("run -", spec, true); };
  Output o = err(R"({"type":"experiment","phases":{"apply_from":0.5}})");
  EXPECT_EQ(o.code, 2);
  EXPECT_NE(o.out.find("phases.apply_from"), std::string::npos) << o.out;
  o = err(R"({"type":"experiment","controller":{"preview":2000}})");
  EXPECT_EQ(o.code, 2);
  EXPECT_NE(o.out.find("controller.preview"), std::string::npos) << o.out;
  o = err(R"({"type":"experiment","reference":{"duration":1.0},"controller":{"preview":600}})");
  EXPECT_EQ(o.code, 2);
  o = err(R"({"type":"experiment","rknn":{"hidden":{"f":0}}})");
  EXPECT_EQ(o.code, 2);
  EXPECT_NE(o.out.find("rknn.hidden.f: must be an integer in 1..512"), std::string::npos) << o.out;
  o = err(R"({"type":"identify","data":{"kind":"samples","dt":0.001,"u":[0,1,2],"y":[0,1]}})");
  EXPECT_EQ(o.code, 2);
  EXPECT_NE(o.out.find("data.y"), std::string::npos) << o.out;
  o = err(
      R"({"type":"identify","data":{"kind":"samples","dt":0.001,"u":[0,0.001,0.002],"y":[0,0.001,0.002]}})");
  EXPECT_EQ(o.code, 2);
  EXPECT_NE(o.out.find("data"), std::string::npos) << o.out;
  o = err(R"({"type":"train_controller"})");
  EXPECT_EQ(o.code, 2);
  EXPECT_NE(o.out.find("model: is required"), std::string::npos) << o.out;
}

// A study in this process: its ranking printed, the exit by its constraints, a bad parameter
// named.
TEST(RunCommandTest, AStudyExitsByItsConstraints) {
  const auto study = [](double accuracy) {
    return json{{"type", "study"},
                {"base", {{"type", "identify"}, {"rknn", {{"iterations", 5}, {"restarts", 1}}}}},
                {"parameters", {{"rknn.hidden.f", {4, 8}}}},
                {"seeds", 2},
                {"objective", {{"metric", "rknn_rmse_deg"}}},
                {"constraints", {{"rknn_accuracy", accuracy}}}}
        .dump();
  };
  const Output met = Jointlab("run -", study(0.1));
  EXPECT_EQ(met.code, 0) << met.out;
  EXPECT_NE(met.out.find("rknn.hidden.f"), std::string::npos) << met.out;
  EXPECT_NE(met.out.find("constraint rknn_accuracy >= 0.1: passed"), std::string::npos) << met.out;
  EXPECT_EQ(Jointlab("run -", study(0.9999)).code, 1);
  json bad = json::parse(study(0.1));
  bad["parameters"]["rknn.hidden.f"] = {4, 0};
  const Output refused = Jointlab("run -", bad.dump(), true);
  EXPECT_EQ(refused.code, 2);
  EXPECT_NE(refused.out.find("parameters.rknn.hidden.f"), std::string::npos) << refused.out;
}

}  // namespace
