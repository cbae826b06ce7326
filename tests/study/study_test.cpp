#include "jointlab/study/study.h"

#include <set>

#include <gtest/gtest.h>

namespace jointlab::study {
namespace {

using nlohmann::json;

bool HigherIsBetter(const std::string& m) {
  return m.find("accuracy") != std::string::npos;
}

json Study(json extra) {
  json d = {{"type", "study"},
            {"name", "s"},
            {"base", {{"type", "identify"}, {"rknn", {{"iterations", 50}}}}},
            {"objective", {{"metric", "rknn_rmse_deg"}}}};
  for (auto it = extra.begin(); it != extra.end(); ++it) d[it.key()] = it.value();
  return d;
}

Status ParseError(json extra) {
  auto s = ParseStudySpec(Study(std::move(extra)), HigherIsBetter);
  return s.ok() ? Status::Ok() : s.status();
}

TEST(StudySpecTest, AGridOfListsAndRangesTimesSeeds) {
  auto s = ParseStudySpec(
      Study({{"parameters",
              {{"rknn.hidden.f", {8, 16, 32}},
               {"rknn.lambda1", {{"range", {1e-4, 1e-2}}, {"count", 3}, {"log", true}}}}},
             {"seeds", 5}}),
      HigherIsBetter);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_EQ(s->method, Method::kGrid);
  EXPECT_EQ(s->Configurations(), 9);
  EXPECT_EQ(s->Jobs(), 45);
  EXPECT_EQ(s->seeds, (std::vector<uint64_t>{1, 2, 3, 4, 5}));
  EXPECT_FALSE(s->maximize);  // an error metric: min by default
  const std::vector<json> g = s->parameters[1].domain.GridValues();
  ASSERT_EQ(g.size(), 3u);
  EXPECT_NEAR(g[0].get<double>(), 1e-4, 1e-18);
  EXPECT_NEAR(g[1].get<double>(), 1e-3, 1e-16);
  EXPECT_EQ(g[2].get<double>(), 1e-2);
  const std::vector<Configuration> all = GridConfigurations(*s);
  ASSERT_EQ(all.size(), 9u);
  EXPECT_EQ(all[0].values[0], 8);  // the first parameter (by path) varies slowest
  EXPECT_EQ(all[1].values[0], 8);
  EXPECT_EQ(all[3].values[0], 16);
  std::set<std::string> distinct;
  for (const Configuration& c : all) distinct.insert(ParametersJson(*s, c).dump());
  EXPECT_EQ(distinct.size(), 9u);
  // Filled back, it parses to the same study.
  auto again = ParseStudySpec(StudySpecToJson(*s), HigherIsBetter);
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_EQ(StudySpecToJson(*again), StudySpecToJson(*s));
}

TEST(StudySpecTest, ErrorsNameThePath) {
  EXPECT_EQ(ParseError({{"parameters", {{"rknn.hidden.f", json::array()}}}}).field(),
            "parameters.rknn.hidden.f");
  EXPECT_EQ(ParseError({{"parameters", {{"rknn..f", {1, 2}}}}}).field(), "parameters.rknn..f");
  EXPECT_EQ(ParseError({{"parameters", {{"x", {{"range", {2, 1}}, {"count", 3}}}}}}).field(),
            "parameters.x.range");
  EXPECT_EQ(ParseError({{"parameters", {{"x", {{"range", {1, 2}}}}}}}).field(),
            "parameters.x.count");
  EXPECT_EQ(ParseError({{"parameters", {{"x", {1, 2, 1}}}}}).field(), "parameters.x[2]");
  EXPECT_EQ(ParseError({{"parameters", {{"x", {{"uniform", {0, 1}}}}}}}).field(),
            "parameters.x");  // a grid needs values
  EXPECT_EQ(
      ParseError(
          {{"parameters", {{"x", {{"log_uniform", {0, 1}}}}}}, {"method", "random"}, {"budget", 4}})
          .field(),
      "parameters.x.log_uniform");
  EXPECT_EQ(ParseError({{"parameters", {{"x", {1, 2}}}}, {"method", "random"}}).field(), "budget");
  EXPECT_EQ(ParseError({{"parameters", {{"x", {1, 2}}}}, {"method", "sobol"}}).field(), "method");
  EXPECT_EQ(ParseError({{"parameters", {{"x", {1, 2}}}}, {"budget", 3}}).field(), "budget");
  EXPECT_EQ(ParseError({{"seeds", {1, 2, 2}}}).field(), "seeds[2]");
  EXPECT_EQ(ParseError({{"seeds", 0}}).field(), "seeds");
  EXPECT_EQ(ParseError({}).field(), "parameters");  // nothing to sweep
  EXPECT_EQ(ParseError({{"seeds", 3}, {"objective", {{"metric", "x"}, {"goal", "up"}}}}).field(),
            "objective.goal");
  EXPECT_EQ(ParseError({{"seeds", 3}, {"constraints", {{"rknn_accuracy", "high"}}}}).field(),
            "constraints.rknn_accuracy");
  EXPECT_EQ(ParseError({{"seeds", 3}, {"colour", 1}}).field(), "colour");
  EXPECT_EQ(ParseError({{"seeds", 3}, {"base", {{"type", "study"}}}}).field(), "base.type");
  EXPECT_EQ(ParseError({{"parameters", {{"name", {"a", "b"}}}}}).field(), "parameters.name");
}

TEST(StudySpecTest, AStudyOfMoreThanMaxJobsIsRefused) {
  const Status st =
      ParseError({{"parameters", {{"x", {{"range", {0, 1}}, {"count", 101}}}}}, {"seeds", 5}});
  EXPECT_EQ(st.field(), "max_jobs");
  EXPECT_NE(st.message().find("505 children"), std::string::npos) << st.message();
  EXPECT_TRUE(ParseError({{"parameters", {{"x", {{"range", {0, 1}}, {"count", 101}}}}},
                          {"seeds", 5},
                          {"max_jobs", 505}})
                  .ok());
}

TEST(StudySpecTest, ABayesianStudyOfMoreThan500ConfigurationsIsRefused) {
  // Its Gaussian process grows as the square of the configurations (12 000 took 4 GB).
  const json params = {{"x", {{"range", {0, 1}}, {"count", 1000}}}};
  const Status st = ParseError({{"parameters", params},
                                {"method", "bayesian"},
                                {"budget", 12000},
                                {"initial", 12000},
                                {"max_jobs", 10000}});
  EXPECT_EQ(st.field(), "budget");
  EXPECT_NE(st.message().find("500"), std::string::npos) << st.message();
  EXPECT_TRUE(ParseError({{"parameters", params}, {"method", "bayesian"}, {"budget", 500}}).ok());
  EXPECT_TRUE(
      ParseError(
          {{"parameters", params}, {"method", "random"}, {"budget", 10000}, {"max_jobs", 10000}})
          .ok());
}

TEST(StudySpecTest, AStudyHasAtMostTenThousandChildren) {
  // 100 000 children made a 60 MB study document and a queue of ten minutes for everyone.
  const Status st = ParseError({{"seeds", 3}, {"max_jobs", 10001}});
  EXPECT_EQ(st.field(), "max_jobs");
  EXPECT_NE(st.message().find("1..10000"), std::string::npos) << st.message();
  EXPECT_TRUE(ParseError({{"seeds", 3}, {"max_jobs", 10000}}).ok());
}

TEST(StudySpecTest, ConstraintsTakeTheirDirectionFromTheMetric) {
  auto s =
      ParseStudySpec(Study({{"seeds", 2},
                            {"constraints", {{"rknn_accuracy", 0.95}, {"rknn_rmse_deg", 0.02}}},
                            {"objective", {{"metric", "rknn_accuracy"}}}}),
                     HigherIsBetter);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_TRUE(s->maximize);
  ASSERT_EQ(s->constraints.size(), 2u);
  EXPECT_FALSE(s->constraints[0].upper);  // accuracy: a minimum
  EXPECT_TRUE(s->constraints[1].upper);   // an error: a maximum
}

TEST(StudyPathTest, SetAndGetByDotsAndIndices) {
  json doc = {{"rknn", {{"hidden", {{"f", 16}}}}}, {"data", {{{"from", 0}}, {{"from", 1}}}}};
  ASSERT_TRUE(SetPath(doc, "rknn.hidden.f", 32).ok());
  ASSERT_TRUE(SetPath(doc, "data[1].from", 2.5).ok());
  ASSERT_TRUE(SetPath(doc, "controller.seed", 7).ok());  // created
  EXPECT_EQ(GetPath(doc, "rknn.hidden.f"), 32);
  EXPECT_EQ(GetPath(doc, "data[1].from"), 2.5);
  EXPECT_EQ(GetPath(doc, "controller.seed"), 7);
  EXPECT_TRUE(GetPath(doc, "data[5].from").is_null());
  const Status past = SetPath(doc, "data[2].from", 1);
  EXPECT_EQ(past.field(), "data[2].from");
  EXPECT_FALSE(SetPath(doc, "rknn.hidden.f.x", 1).ok());  // through a number
}

TEST(StudyChildTest, AChildHasTheValuesTheSeedAndAName) {
  auto s = ParseStudySpec(Study({{"parameters", {{"rknn.hidden.f", {8, 16}}}}, {"seeds", {3, 9}}}),
                          HigherIsBetter);
  ASSERT_TRUE(s.ok());
  const Configuration c{{json(16)}};
  const json child = ChildSpec(*s, c, 9, {"rknn.seed", "controller.seed"});
  EXPECT_EQ(child["rknn"]["hidden"]["f"], 16);
  EXPECT_EQ(child["rknn"]["seed"], 9);
  EXPECT_EQ(child["controller"]["seed"], 9);
  EXPECT_EQ(child["rknn"]["iterations"], 50);  // the base's own
  EXPECT_EQ(child["name"], "s · rknn.hidden.f=16 · seed 9");
  auto back = ConfigurationFrom(*s, ParametersJson(*s, c));
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(*back, c);
  EXPECT_FALSE(ConfigurationFrom(*s, json::object()).ok());
}

TEST(StudyRandomTest, DrawsStayInTheirDomainsAndNeverRepeatOverAFiniteSpace) {
  auto s = ParseStudySpec(Study({{"parameters",
                                  {{"a", {{"uniform", {-1, 1}}}},
                                   {"b", {{"log_uniform", {1e-3, 1}}}},
                                   {"c", {{"int", {2, 5}}}},
                                   {"d", {{"choice", {"x", "y"}}}}}},
                                 {"method", "random"},
                                 {"budget", 50}}),
                          HigherIsBetter);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  const auto draws = RandomConfigurations(*s, 50, 7);
  ASSERT_EQ(draws.size(), 50u);
  for (const Configuration& c : draws) {
    EXPECT_GE(c.values[0].get<double>(), -1);
    EXPECT_LE(c.values[0].get<double>(), 1);
    EXPECT_GE(c.values[1].get<double>(), 1e-3);
    EXPECT_LE(c.values[1].get<double>(), 1);
    EXPECT_TRUE(c.values[2].is_number_integer());
    EXPECT_GE(c.values[2].get<int>(), 2);
    EXPECT_LE(c.values[2].get<int>(), 5);
    EXPECT_TRUE(c.values[3] == "x" || c.values[3] == "y");
  }
  EXPECT_EQ(RandomConfigurations(*s, 50, 7)[10], draws[10]);  // seeded
  // Over a space of 4 x 2 = 8 points, 20 draws give the 8, each once.
  auto f = ParseStudySpec(Study({{"parameters", {{"c", {{"int", {2, 5}}}}, {"d", {"x", "y"}}}},
                                 {"method", "random"},
                                 {"budget", 8}}),
                          HigherIsBetter);
  ASSERT_TRUE(f.ok());
  const auto all = RandomConfigurations(*f, 20, 1);
  EXPECT_EQ(all.size(), 8u);
  std::set<std::string> distinct;
  for (const Configuration& c : all) distinct.insert(ParametersJson(*f, c).dump());
  EXPECT_EQ(distinct.size(), 8u);
}

ConfigState Ran(const Configuration& c, double objective, const std::string& status = "succeeded") {
  ConfigState st{c, {}};
  st.children.push_back({"j", 1, status, "", {{"rknn_rmse_deg", objective}}});
  return st;
}

TEST(StudyPlanTest, GridAndRandomQueueEverythingAtOnceAndEndWhenAllChildrenEnded) {
  auto s =
      ParseStudySpec(Study({{"parameters", {{"x", {1, 2, 3}}}}, {"seeds", 2}}), HigherIsBetter);
  ASSERT_TRUE(s.ok());
  StudyStep first = PlanStudy(*s, {});
  EXPECT_EQ(first.add.size(), 3u);
  EXPECT_FALSE(first.done);
  std::vector<ConfigState> configs;
  for (const Configuration& c : first.add) configs.push_back(Ran(c, 1.0));
  configs[1].children[0].status = "running";
  StudyStep mid = PlanStudy(*s, configs);
  EXPECT_TRUE(mid.add.empty());
  EXPECT_FALSE(mid.done);
  configs[1].children[0].status = "failed";  // a failure ends a child too
  EXPECT_TRUE(PlanStudy(*s, configs).done);
}

TEST(StudyPlanTest, TheBayesianMethodProposesABatchOnceTheInitialOnesEnded) {
  auto s = ParseStudySpec(Study({{"parameters", {{"x", {{"range", {0, 1}}, {"count", 21}}}}},
                                 {"method", "bayesian"},
                                 {"budget", 8},
                                 {"initial", 3},
                                 {"batch", 2}}),
                          HigherIsBetter);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  StudyStep first = PlanStudy(*s, {});
  ASSERT_EQ(first.add.size(), 3u);
  std::vector<ConfigState> configs;
  for (const Configuration& c : first.add) {
    configs.push_back(Ran(c, 0));
    configs.back().children[0].status = "running";
  }
  EXPECT_TRUE(PlanStudy(*s, configs).add.empty());  // waits for results
  for (ConfigState& c : configs) {
    const double x = c.config.values[0].get<double>();
    c.children[0].status = "succeeded";
    c.children[0].metrics["rknn_rmse_deg"] = (x - 0.3) * (x - 0.3);
  }
  const StudyStep next = PlanStudy(*s, configs);
  ASSERT_EQ(next.add.size(), 2u);
  EXPECT_FALSE(next.add[0] == next.add[1]);
  for (const Configuration& c : next.add)
    for (const ConfigState& old : configs) EXPECT_FALSE(c == old.config);
}

}  // namespace
}  // namespace jointlab::study
