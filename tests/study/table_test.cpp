#include "jointlab/study/table.h"

#include <cmath>

#include <gtest/gtest.h>

namespace jointlab::study {
namespace {

using nlohmann::json;

StudySpec Spec(bool maximize, json constraints = json::object()) {
  json doc = {{"type", "study"},
              {"name", "t"},
              {"base", {{"type", "identify"}, {"rknn", {{"seed", 1}}}}},
              {"parameters", {{"rknn.hidden.f", {8, 16, 32}}}},
              {"seeds", 3},
              {"objective", {{"metric", "e"}, {"goal", maximize ? "max" : "min"}}},
              {"constraints", constraints}};
  auto s = ParseStudySpec(doc, [](const std::string& m) { return m == "acc"; });
  EXPECT_TRUE(s.ok()) << s.status().ToString();
  return *s;
}

std::vector<ConfigState> Configs() {
  // Configuration 0: e = 3, 4, 5; 1: e = 1, 2 and a failed child; 2: e = 2.5, 2.5, 2.5.
  std::vector<ConfigState> c(3);
  c[0].config.values = {json(8)};
  c[1].config.values = {json(16)};
  c[2].config.values = {json(32)};
  c[0].children = {{"a1", 1, "succeeded", "", {{"e", 3}, {"acc", 0.9}}},
                   {"a2", 2, "succeeded", "", {{"e", 4}, {"acc", 0.9}}},
                   {"a3", 3, "succeeded", "", {{"e", 5}, {"acc", 0.9}}}};
  c[1].children = {{"b1", 1, "succeeded", "", {{"e", 1}, {"acc", 0.5}}},
                   {"b2", 2, "succeeded", "", {{"e", 2}, {"acc", 0.6}}},
                   {"b3", 3, "failed", "diverged", {}}};
  c[2].children = {{"c1", 1, "succeeded", "", {{"e", 2.5}, {"acc", 0.95}}},
                   {"c2", 2, "succeeded", "", {{"e", 2.5}, {"acc", 0.95}}},
                   {"c3", 3, "succeeded", "", {{"e", 2.5}, {"acc", 0.95}}}};
  return c;
}

TEST(StudyTableTest, StatisticsPerConfigurationOverItsSucceededSeeds) {
  const json o = StudyObject(Spec(false), Configs());
  const json& c0 = o["configurations"][0];
  EXPECT_EQ(c0["parameters"], json({{"rknn.hidden.f", 8}}));
  EXPECT_EQ(c0["jobs"], json({"a1", "a2", "a3"}));
  EXPECT_DOUBLE_EQ(c0["metrics"]["e"]["mean"].get<double>(), 4.0);
  EXPECT_DOUBLE_EQ(c0["metrics"]["e"]["std"].get<double>(), 1.0);
  EXPECT_EQ(c0["metrics"]["e"]["min"], 3.0);
  EXPECT_EQ(c0["metrics"]["e"]["max"], 5.0);
  EXPECT_EQ(c0["metrics"]["e"]["n"], 3);
  // 95 % interval: 4 -+ t(0.975, 2) * 1 / sqrt(3).
  const double half = 4.302652729911275 / std::sqrt(3.0);
  EXPECT_NEAR(c0["objective"]["ci95"][0].get<double>(), 4 - half, 1e-9);
  EXPECT_NEAR(c0["objective"]["ci95"][1].get<double>(), 4 + half, 1e-9);
  const json& c1 = o["configurations"][1];
  EXPECT_EQ(c1["metrics"]["e"]["n"], 2);  // the failed child is not a sample...
  EXPECT_EQ(c1["failed"], 1);             // ...but it is reported
  EXPECT_EQ(c1["errors"][0]["error"], "diverged");
  EXPECT_EQ(o["configurations"][2]["metrics"]["e"]["std"], 0.0);
  EXPECT_EQ(o["counts"]["failed"], 1);
  EXPECT_EQ(o["counts"]["succeeded"], 8);
  EXPECT_EQ(o["counts"]["jobs"], 9);
}

TEST(StudyTableTest, RankingByTheObjectiveWithFeasibleConfigurationsFirst) {
  EXPECT_EQ(StudyObject(Spec(false), Configs())["ranking"], json({1, 2, 0}));
  EXPECT_EQ(StudyObject(Spec(true), Configs())["ranking"], json({0, 2, 1}));
  // With acc >= 0.8, configuration 1 (acc 0.55) drops behind the feasible ones.
  const json o = StudyObject(Spec(false, {{"acc", 0.8}}), Configs());
  EXPECT_EQ(o["ranking"], json({2, 0, 1}));
  EXPECT_EQ(o["best"]["configuration"], 2);
  EXPECT_EQ(o["best"]["spec"]["rknn"]["hidden"]["f"], 32);
  EXPECT_EQ(o["best"]["spec"]["rknn"]["seed"], 1);  // the base's own seed
  EXPECT_EQ(o["constraints"]["acc"]["passed"], true);
  EXPECT_EQ(o["constraints"]["acc"]["kind"], "min");
  // A constraint nobody meets: the best by the objective, failing it.
  const json none = StudyObject(Spec(false, {{"acc", 0.99}}), Configs());
  EXPECT_EQ(none["best"]["configuration"], 1);
  EXPECT_EQ(none["constraints"]["acc"]["passed"], false);
}

TEST(StudyTableTest, TheCsvHasARowPerConfiguration) {
  const std::string csv = StudyCsv(Spec(false), Configs());
  EXPECT_EQ(csv.substr(0, csv.find('\n')),
            "configuration,rank,rknn.hidden.f,n,failed,acc_mean,acc_std,acc_min,acc_max,e_mean,"
            "e_std,e_min,e_max");
  EXPECT_NE(csv.find("\n0,3,8,3,0,"), std::string::npos) << csv;
  EXPECT_NE(csv.find("\n1,1,16,2,1,"), std::string::npos) << csv;
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 4);
}

}  // namespace
}  // namespace jointlab::study
