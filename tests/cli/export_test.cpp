// `jointlab export` as the README's "Deploy" section uses it: the paper experiment with
// `run --out`, its controller exported as C, examples/deploy/run_1khz.c built against it with
// gcc -std=c99 -Wall -Wextra -Werror and run on the recorded reference: its commands are the
// engine's (the run's u wherever the controller was on). Bad usage and bad models exit 2.
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

namespace {

namespace fs = std::filesystem;

int Sh(const std::string& cmd) {
  const int st = std::system(cmd.c_str());
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

std::string Bin() {
  return JOINTLAB_BINARY;
}

class ExportCommandTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char t[] = "/tmp/jointlab-export-XXXXXX";
    dir_ = mkdtemp(t);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string D(const std::string& n) const { return (dir_ / n).string(); }
  fs::path dir_;
};

// The columns of a CSV with a header, by name.
std::vector<std::vector<double>> Columns(const std::string& path,
                                         const std::vector<std::string>& names) {
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);
  std::vector<std::string> header;
  std::stringstream hs(line);
  for (std::string c; std::getline(hs, c, ',');) header.push_back(c);
  std::vector<int> at;
  for (const std::string& n : names)
    at.push_back(static_cast<int>(std::find(header.begin(), header.end(), n) - header.begin()));
  std::vector<std::vector<double>> cols(names.size());
  while (std::getline(in, line)) {
    std::vector<double> row;
    std::stringstream ls(line);
    for (std::string c; std::getline(ls, c, ',');) row.push_back(std::stod(c));
    for (size_t i = 0; i < names.size(); ++i) cols[i].push_back(row.at(static_cast<size_t>(at[i])));
  }
  return cols;
}

TEST_F(ExportCommandTest, TheReadmesDeployPathGivesTheEnginesCommands) {
  ASSERT_EQ(Sh(Bin() + " run --preset paper --out " + D("paper") + " > /dev/null 2>&1"), 0);
  ASSERT_EQ(Sh(Bin() + " export " + D("paper/controller_model.json") + " --format c --out " +
               D("deploy") + " > " + D("export.txt") + " 2>&1"),
            0);
  ASSERT_TRUE(fs::exists(D("deploy/controller.h")) && fs::exists(D("deploy/controller.c")));
  const std::string cc = std::string(JOINTLAB_CC) + " -std=c99 -Wall -Wextra -Werror -O2 -I " +
                         D("deploy") + " " + JOINTLAB_SOURCE_DIR + "/examples/deploy/run_1khz.c " +
                         D("deploy/controller.c") + " -lm -o " + D("run_1khz") + " > " +
                         D("cc.txt") + " 2>&1";
  ASSERT_EQ(Sh(cc), 0) << std::ifstream(D("cc.txt")).rdbuf();
  const auto run = Columns(D("paper/run.csv"), {"r", "u"});
  {
    std::ofstream r(D("r.txt"));
    r.precision(17);
    for (double v : run[0]) r << v << "\n";
  }
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_EQ(Sh(D("run_1khz") + " " + D("r.txt") + " > " + D("u.txt")), 0);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::vector<double> u;
  {
    std::ifstream in(D("u.txt"));
    for (double v; in >> v;) u.push_back(v);
  }
  ASSERT_EQ(u.size(), run[1].size());
  // The experiment switches the controller on in its third phase: before, u = r. Its last
  // N4 * s = 80 windows read the reference's continuation past the recorded end, which the
  // program holds at the last sample instead: those are not compared.
  size_t on = 0, compared = 0;
  double worst = 0.0;
  for (size_t k = 0; k + 80 < u.size(); ++k) {
    if (run[1][k] == run[0][k]) continue;
    if (!on) on = k;
    ++compared;
    worst = std::max(worst, std::abs(u[k] - run[1][k]) / 0.52 / (M_PI / 180.0));
  }
  EXPECT_GT(compared, 1000u);
  EXPECT_LT(worst, 1e-12) << "relative to the reference's peak, from sample " << on;
  // Paced at the control period: 3 500 samples take about 3.5 s.
  EXPECT_GT(wall, 0.9 * static_cast<double>(u.size()) * 1e-3);
  std::printf(
      "[ measured ] run_1khz: %zu periods in %.3f s; the engine's u from sample %zu, max "
      "difference %.3g of the peak\n",
      u.size(), wall, on, worst);
}

// A twin of a measured axis: an identification of a logged position loop in metres (the
// linear + neural model, with a validation record), its model exported as C, and
// examples/deploy/twin.c built against it and run on the validation record's u and y: its y_hat
// is the job's own (the validation trajectory's yhat column) from the lead on.
TEST_F(ExportCommandTest, TheTwinOfAMeasuredAxisRunsItsValidationRecordAsTheJobDid) {
  auto record = [](double phase) {
    std::vector<double> u(1500), y(1500);
    double x = 0.0, v = 0.0;
    for (size_t k = 0; k < u.size(); ++k) {
      const double t = static_cast<double>(k) * 1e-3;
      u[k] = 0.05 * std::sin(2 * M_PI * 1.2 * t + phase) + 0.01 * std::sin(2 * M_PI * 5.1 * t);
      // A second-order loop with Coulomb friction: what the linear part leaves, the correction
      // learns.
      const double a = 1600.0 * (u[k] - x) - 60.0 * v - 0.4 * std::tanh(v / 0.002);
      v += 1e-3 * a;
      x += 1e-3 * v;
      y[k] = x;
    }
    return std::pair{u, y};
  };
  auto samples = [](const std::pair<std::vector<double>, std::vector<double>>& r) {
    std::ostringstream o;
    o.precision(17);
    o << R"({"kind":"samples","dt":0.001,"unit":"m","u":[)";
    for (size_t k = 0; k < r.first.size(); ++k) o << (k ? "," : "") << r.first[k];
    o << R"(],"y":[)";
    for (size_t k = 0; k < r.second.size(); ++k) o << (k ? "," : "") << r.second[k];
    o << "]}";
    return o.str();
  };
  std::ofstream(D("spec.json"))
      << R"({"type":"identify","name":"axis twin","data":)" << samples(record(0.0))
      << R"(,"validation":[)" << samples(record(1.0))
      << R"(],"rknn":{"structure":"linear_rknn","iterations":40,"min_gain":0}})";
  ASSERT_EQ(
      Sh(Bin() + " run " + D("spec.json") + " --out " + D("id") + " > " + D("run.txt") + " 2>&1"),
      0)
      << std::ifstream(D("run.txt")).rdbuf();
  ASSERT_EQ(Sh(Bin() + " export " + D("id/linear_rknn_model.json") + " --format c --out " +
               D("twin") + " > /dev/null 2>&1"),
            0);
  const std::string cc = std::string(JOINTLAB_CC) + " -std=c99 -Wall -Wextra -Werror -O2 -I " +
                         D("twin") + " " + JOINTLAB_SOURCE_DIR + "/examples/deploy/twin.c " +
                         D("twin/model.c") + " -lm -o " + D("twin.bin") + " > " + D("cc.txt") +
                         " 2>&1";
  ASSERT_EQ(Sh(cc), 0) << std::ifstream(D("cc.txt")).rdbuf();
  // The friction is what the linear part cannot follow: the correction (any gain: min_gain 0)
  // was kept, and is in the C.
  std::stringstream header;
  header << std::ifstream(D("twin/model.h")).rdbuf();
  EXPECT_NE(header.str().find("neural correction e: an RKNN"), std::string::npos) << header.str();
  const auto val = Columns(D("id/validation.csv"), {"u", "y", "yhat"});
  {
    std::ofstream r(D("uy.txt"));
    r.precision(17);
    for (size_t k = 0; k < val[0].size(); ++k) r << val[0][k] << " " << val[1][k] << "\n";
  }
  ASSERT_EQ(Sh(D("twin.bin") + " " + D("uy.txt") + " > " + D("yhat.txt") + " 2> " + D("twin.txt")),
            0);
  std::vector<double> twin;
  {
    std::ifstream in(D("yhat.txt"));
    for (double v; in >> v;) twin.push_back(v);
  }
  ASSERT_GT(twin.size(), 500u);
  const size_t lead = val[2].size() - twin.size();
  EXPECT_LE(lead, 10u);
  double worst = 0.0, peak = 0.0, se = 0.0;
  for (double v : val[1]) peak = std::max(peak, std::abs(v));
  for (size_t k = 0; k < twin.size(); ++k) {
    worst = std::max(worst, std::abs(twin[k] - val[2][lead + k]));
    se += (val[1][lead + k] - twin[k]) * (val[1][lead + k] - twin[k]);
  }
  EXPECT_LT(worst, 1e-12 * peak);
  std::printf(
      "[ measured ] twin.c on the validation record: %zu samples after a lead of %zu, max "
      "difference from the job's yhat %.3g of the peak, RMS error %.3g m\n",
      twin.size(), lead, worst / peak, std::sqrt(se / static_cast<double>(twin.size())));
}

// The README's "Deploy" section shows the program this test builds, verbatim.
TEST(ExportReadmeTest, TheReadmeShowsTheProgramTheTestBuilds) {
  auto read = [](const std::string& p) {
    std::ifstream in(p);
    std::stringstream s;
    s << in.rdbuf();
    return s.str();
  };
  const std::string readme = read(std::string(JOINTLAB_SOURCE_DIR) + "/README.md");
  const std::string program =
      read(std::string(JOINTLAB_SOURCE_DIR) + "/examples/deploy/run_1khz.c");
  ASSERT_FALSE(program.empty());
  EXPECT_NE(readme.find("```c\n" + program + "```\n"), std::string::npos);
}

TEST_F(ExportCommandTest, BadUsageAndBadModelsExitTwo) {
  EXPECT_EQ(Sh(Bin() + " export > /dev/null 2>&1"), 2);
  EXPECT_EQ(Sh(Bin() + " export --help > /dev/null 2>&1"), 0);
  EXPECT_EQ(Sh(Bin() + " export " + D("none.json") + " --out " + D("o") + " > /dev/null 2>&1"), 2);
  std::ofstream(D("bad.json")) << "{\"kind\": \"controller\", \"structure\": {}, \"scaling\": {}, "
                                  "\"weights\": []}";
  EXPECT_EQ(Sh(Bin() + " export " + D("bad.json") + " --out " + D("o") + " 2> " + D("err.txt")), 2);
  std::stringstream err;
  err << std::ifstream(D("err.txt")).rdbuf();
  EXPECT_NE(err.str().find("structure"), std::string::npos) << err.str();
  ASSERT_EQ(Sh(Bin() + " run --preset paper --out " + D("paper") + " > /dev/null 2>&1"), 0);
  const std::string m = D("paper/controller_model.json");
  EXPECT_EQ(Sh(Bin() + " export " + m + " --out " + D("o") + " --format tflite > /dev/null 2>&1"),
            2);
  EXPECT_EQ(Sh(Bin() + " export " + m + " --out " + D("o") + " --period 0.0003 2> " + D("err.txt")),
            2);
  err.str("");
  err << std::ifstream(D("err.txt")).rdbuf();
  EXPECT_NE(err.str().find("--period"), std::string::npos) << err.str();
  // The linear + neural model runs at its own step only; as ONNX and as C.
  EXPECT_EQ(Sh(Bin() + " export " + D("paper/linear_rknn_model.json") + " --period 0.0005 --out " +
               D("o") + " 2> " + D("err.txt") + " > /dev/null"),
            2);
  EXPECT_FALSE(fs::exists(D("o")));  // nothing written for a refused export
  err.str("");
  err << std::ifstream(D("err.txt")).rdbuf();
  EXPECT_NE(err.str().find("--period"), std::string::npos) << err.str();
  EXPECT_EQ(Sh(Bin() + " export " + D("paper/linear_rknn_model.json") + " --out " + D("lin") +
               " > /dev/null 2>&1"),
            0);
  EXPECT_TRUE(fs::exists(D("lin/model.onnx")) && fs::exists(D("lin/model_init.onnx")));
  EXPECT_EQ(Sh(Bin() + " export " + D("paper/linear_rknn_model.json") + " --format c --out " +
               D("lin") + " > /dev/null 2>&1"),
            0);
  EXPECT_TRUE(fs::exists(D("lin/model.h")) && fs::exists(D("lin/model.c")));
  EXPECT_EQ(Sh(Bin() + " export " + D("paper/rknn_model.json") + " --out " + D("o") +
               " > /dev/null 2>&1"),
            0);
  EXPECT_TRUE(fs::exists(D("o/model.onnx")) && fs::exists(D("o/model_init.onnx")));
}

}  // namespace
