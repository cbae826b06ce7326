// Studies through the real server: statistics checked against the children, bad studies
// refused before anything is queued, a grid that survives kill -9 of a worker and of the server,
// and a cancel that leaves no child queued or running.
#include <signal.h>

#include <cmath>
#include <map>
#include <set>

#include "server_harness.h"

namespace jltest {
namespace {

// A quick identification as the base (a fraction of a second per child).
json QuickBase(int iterations = 20) {
  return {{"type", "identify"},
          {"name", "quick"},
          {"rknn", {{"iterations", iterations}, {"restarts", 1}}}};
}

json Study(const json& parameters, int seeds, const json& base = QuickBase()) {
  return {{"type", "study"}, {"name", "t"},
          {"base", base},    {"parameters", parameters},
          {"seeds", seeds},  {"objective", {{"metric", "rknn_rmse_deg"}}}};
}

// Every child of a study (ids), following the cursor.
std::vector<json> Children(Api& api, const std::string& id) {
  std::vector<json> out;
  std::string cursor;
  for (;;) {
    Reply r = api.Get("/api/v1/jobs?limit=1000&parent=" + id +
                      (cursor.empty() ? "" : "&cursor=" + cursor));
    EXPECT_EQ(r.status, 200) << r.body;
    if (r.status != 200) break;
    for (const json& j : r.doc["jobs"]) out.push_back(j);
    if (r.doc["next_cursor"].is_null()) break;
    cursor = r.doc["next_cursor"];
  }
  return out;
}

int JobCount(Api& api) {
  return static_cast<int>(api.AllJobIds().size());
}

class StudyTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = Server::Start(dir_.path(), ServerOptions{2, {}});
    ASSERT_TRUE(server_) << "the server did not start";
    api_ = std::make_unique<Api>(server_->port());
  }
  TempDir dir_;
  std::unique_ptr<Server> server_;
  std::unique_ptr<Api> api_;
};

TEST_F(StudyTest, TheStatisticsAreThoseOfTheChildren) {
  const std::string id = api_->SubmitOk(Study({{"rknn.hidden.f", {4, 8}}}, 3));
  const json done = api_->WaitDone(id);
  ASSERT_EQ(done["status"], "succeeded") << done.dump().substr(0, 2000);
  const json& s = done["study"];
  ASSERT_EQ(s["configurations"].size(), 2u);
  // Independently: each child's own document, grouped by the value its spec holds.
  const std::vector<json> kids = Children(*api_, id);
  ASSERT_EQ(kids.size(), 6u);
  // ?parent=none lists the study and none of its children.
  const Reply top = api_->Get("/api/v1/jobs?parent=none&limit=1000");
  ASSERT_EQ(top.status, 200) << top.body;
  ASSERT_FALSE(top.doc["jobs"].empty());
  EXPECT_EQ(top.doc["jobs"][0]["id"], id);
  for (const json& j : top.doc["jobs"]) EXPECT_TRUE(j["parent_id"].is_null()) << j.dump();
  EXPECT_EQ(api_->Get("/api/v1/jobs?parent=no-ne").status, 400);
  std::map<int, std::vector<json>> by_f;
  std::set<int> seeds;
  for (const json& k : kids) {
    const json d = api_->Job(k["id"]);
    EXPECT_EQ(d["status"], "succeeded");
    EXPECT_EQ(d["parent_id"], id);
    by_f[d["spec"]["rknn"]["hidden"]["f"].get<int>()].push_back(d["metrics"]);
    seeds.insert(d["spec"]["rknn"]["seed"].get<int>());
  }
  EXPECT_EQ(seeds, (std::set<int>{1, 2, 3}));
  for (const json& c : s["configurations"]) {
    const int f = c["parameters"]["rknn.hidden.f"];
    const std::vector<json>& ms = by_f.at(f);
    ASSERT_EQ(ms.size(), 3u);
    for (const std::string metric : {"rknn_rmse_deg", "rknn_accuracy", "linear_rmse_deg"}) {
      double sum = 0, lo = 1e300, hi = -1e300;
      for (const json& m : ms) {
        const double v = m[metric];
        sum += v;
        lo = std::min(lo, v);
        hi = std::max(hi, v);
      }
      const double mean = sum / 3;
      double ss = 0;
      for (const json& m : ms)
        ss += (m[metric].get<double>() - mean) * (m[metric].get<double>() - mean);
      const double sd = std::sqrt(ss / 2);  // n - 1
      const json& got = c["metrics"][metric];
      EXPECT_NEAR(got["mean"].get<double>(), mean, 1e-12 * std::fabs(mean)) << metric;
      EXPECT_NEAR(got["std"].get<double>(), sd, 1e-9 * std::max(sd, 1e-300) + 1e-18) << metric;
      EXPECT_EQ(got["min"].get<double>(), lo);
      EXPECT_EQ(got["max"].get<double>(), hi);
      EXPECT_EQ(got["n"], 3);
      if (metric == "rknn_rmse_deg") {
        const double half = 4.302652729911275 * sd / std::sqrt(3.0);  // t(0.975, 2)
        EXPECT_NEAR(c["objective"]["ci95"][0].get<double>(), mean - half, 1e-9 * mean);
        EXPECT_NEAR(c["objective"]["ci95"][1].get<double>(), mean + half, 1e-9 * mean);
      }
    }
  }
  // Ranked by the objective's mean, lowest first; the best spec is ready to submit.
  const double m0 = s["configurations"][s["ranking"][0].get<int>()]["objective"]["mean"];
  const double m1 = s["configurations"][s["ranking"][1].get<int>()]["objective"]["mean"];
  EXPECT_LE(m0, m1);
  const json best = s["best"]["spec"];
  EXPECT_EQ(best["type"], "identify");
  EXPECT_EQ(api_->Submit(best).status, 202);
  // The table as CSV: a header and a row per configuration.
  Reply csv = api_->Get("/api/v1/jobs/" + id + "/study?format=csv");
  ASSERT_EQ(csv.status, 200);
  EXPECT_EQ(std::count(csv.body.begin(), csv.body.end(), '\n'), 3);
  EXPECT_EQ(csv.body.rfind("configuration,rank,rknn.hidden.f,n,failed,", 0), 0u) << csv.body;
  Reply table = api_->Get("/api/v1/jobs/" + id + "/study");
  ASSERT_EQ(table.status, 200);
  EXPECT_EQ(table.doc["ranking"], s["ranking"]);
  for (const char* plot : {"study_parameters", "study_progress", "study_seeds"})
    EXPECT_EQ(api_->Get("/api/v1/jobs/" + id + "/plots/" + plot + ".png").status, 200) << plot;
  EXPECT_EQ(api_->Get("/api/v1/jobs/" + id + "/plots/study_parameters.png?width=600").status, 200);
  // The children appear in the list as jobs of their own, the study among the studies.
  Reply studies = api_->Get("/api/v1/jobs?type=study");
  ASSERT_EQ(studies.status, 200);
  ASSERT_EQ(studies.doc["jobs"].size(), 1u);
  EXPECT_EQ(studies.doc["jobs"][0]["id"], id);
}

TEST_F(StudyTest, ABadStudyIsRefusedNamingThePathAndNothingIsQueued) {
  const int before = JobCount(*api_);
  Reply r = api_->Submit(Study({{"rknn.hidden.f", {8, 0}}}, 2));
  EXPECT_EQ(r.status, 400);
  EXPECT_EQ(r.doc["error"]["field"], "parameters.rknn.hidden.f") << r.body;
  r = api_->Submit(Study({{"rknn.hiden.f", {8, 16}}}, 2));
  EXPECT_EQ(r.status, 400);
  EXPECT_EQ(r.doc["error"]["field"], "parameters.rknn.hiden.f") << r.body;
  json big = Study({{"rknn.hidden.f", {{"range", {2, 200}}, {"count", 101}}}}, 5);
  r = api_->Submit(big);
  EXPECT_EQ(r.status, 400);
  EXPECT_EQ(r.doc["error"]["field"], "max_jobs") << r.body;
  json wrong = Study({{"rknn.hidden.f", {8, 16}}}, 2);
  wrong["objective"]["metric"] = "tracking_settled_max_error_deg";  // not an identify metric
  r = api_->Submit(wrong);
  EXPECT_EQ(r.status, 400);
  EXPECT_EQ(r.doc["error"]["field"], "objective.metric") << r.body;
  r = api_->Post("/api/v1/jobs", R"({"type": "study", "base": {"type": "identify"}, "seeds": [1, 1],
                                     "objective": {"metric": "rknn_rmse_deg"}})");
  EXPECT_EQ(r.status, 400);
  EXPECT_EQ(r.doc["error"]["field"], "seeds[1]") << r.body;
  EXPECT_EQ(JobCount(*api_), before);
}

// The acceptance grid: 3 x 2 configurations x 5 seeds = 30 children on two workers, with a worker
// and then the whole server killed with SIGKILL while it runs.
TEST_F(StudyTest, AGridOfThirtySurvivesKillingAWorkerAndTheServer) {
  const std::string id = api_->SubmitOk(
      Study({{"rknn.hidden.f", {4, 8, 12}}, {"rknn.hidden.h", {4, 8}}}, 5, QuickBase(150)));
  auto ended = [&] {
    int n = 0;
    for (const json& k : Children(*api_, id)) {
      const std::string st = k["status"];
      n += st == "succeeded" || st == "failed" || st == "cancelled";
    }
    return n;
  };
  ASSERT_TRUE(WaitFor([&] { return ended() >= 3; })) << server_->Log();
  const auto workers = server_->Children();
  ASSERT_FALSE(workers.empty());
  ::kill(workers.front(), SIGKILL);
  ASSERT_TRUE(WaitFor([&] { return ended() >= 10; })) << server_->Log();
  const int before_kill = ended();
  server_->Kill(SIGKILL);
  server_->Wait(30);
  EXPECT_LT(before_kill, 30) << "the study ended before the server was killed: nothing tested";
  server_ = Server::Start(dir_.path(), ServerOptions{2, {}});
  ASSERT_TRUE(server_) << "the server did not start again";
  api_ = std::make_unique<Api>(server_->port());
  const json done = api_->WaitDone(id, 600);
  ASSERT_EQ(done["status"], "succeeded") << done.dump().substr(0, 2000) << server_->Log();
  EXPECT_GE(done["attempt"].get<int>(), 2);  // claimed again by the new server
  EXPECT_EQ(done["study"]["counts"]["jobs"], 30);
  EXPECT_EQ(done["study"]["counts"]["succeeded"], 30);
  // Exactly 30 children, each a distinct (configuration, seed), each ended once and succeeded.
  const std::vector<json> kids = Children(*api_, id);
  ASSERT_EQ(kids.size(), 30u);
  std::set<std::string> pairs;
  for (const json& k : kids) {
    EXPECT_EQ(k["status"], "succeeded") << k.dump();
    const json d = api_->Job(k["id"]);
    pairs.insert(d["spec"]["rknn"]["hidden"].dump() + "/" + d["spec"]["rknn"]["seed"].dump());
  }
  EXPECT_EQ(pairs.size(), 30u);
  for (const json& c : done["study"]["configurations"]) {
    EXPECT_EQ(c["jobs"].size(), 5u);
    EXPECT_EQ(c["metrics"]["rknn_rmse_deg"]["n"], 5);
  }
}

TEST_F(StudyTest, ACancelledStudyLeavesNoChildQueuedOrRunning) {
  json base = LongIdentify("long child");
  const std::string id = api_->SubmitOk(Study({{"rknn.hidden.f", {4, 8}}}, 3, base));
  ASSERT_TRUE(WaitFor([&] {
    for (const json& k : Children(*api_, id))
      if (k["status"] == "running") return true;
    return false;
  })) << server_->Log();
  // A running study's progress is a fraction: its children ended of those it will run.
  json progress;
  ASSERT_TRUE(WaitFor([&] {
    progress = api_->Job(id)["progress"];
    return progress.is_object() && progress.value("phase", "") == "study";
  })) << progress.dump();
  ASSERT_TRUE(progress["fraction"].is_number()) << progress.dump();
  EXPECT_GE(progress["fraction"].get<double>(), 0.0);
  EXPECT_LE(progress["fraction"].get<double>(), 1.0);
  EXPECT_EQ(progress["total"], 6) << progress.dump();
  Reply c = api_->Post("/api/v1/jobs/" + id + "/cancel", "");
  EXPECT_EQ(c.status, 202) << c.body;
  const json done = api_->WaitDone(id, 120);
  EXPECT_EQ(done["status"], "cancelled") << done.dump().substr(0, 1000);
  const std::vector<json> kids = Children(*api_, id);
  EXPECT_EQ(kids.size(), 6u);
  for (const json& k : kids) EXPECT_EQ(k["status"], "cancelled") << k.dump();
  EXPECT_EQ(done["study"]["counts"]["cancelled"], 6);
}

// A Bayesian study at its largest (500 configurations, 436 random ones first, then batches of
// 64): its plan steps compute in the server's study thread. They keep the study's lease (it is
// never claimed again: attempt 1) and give way to SIGTERM.
json BigBayesian() {
  return {{"type", "study"},
          {"name", "big bayesian"},
          {"base", {{"type", "simulate"}, {"plots", false}, {"reference", {{"duration", 0.02}}}}},
          {"method", "bayesian"},
          {"budget", 500},
          {"initial", 436},
          {"batch", 64},
          {"parameters",
           {{"plant.J_M", {{"uniform", {0.1, 1.0}}}},
            {"plant.J_A", {{"uniform", {0.1, 1.0}}}},
            {"plant.u_G", {{"uniform", {10, 200}}}}}},
          {"objective", {{"metric", "tracking_rmse_deg"}}}};
}

int SucceededChildren(Api& api, const std::string& id) {
  int n = 0;
  for (const json& k : Children(api, id)) n += k["status"] == "succeeded" ? 1 : 0;
  return n;
}

TEST_F(StudyTest, ALargeBayesianStudyKeepsItsLeaseThroughItsPlanSteps) {
  const std::string id = api_->SubmitOk(BigBayesian());
  const json done = api_->WaitDone(id, 600);
  EXPECT_EQ(done["status"], "succeeded") << done.dump().substr(0, 1000);
  EXPECT_EQ(done["attempt"], 1) << "the study lost its lease and was claimed again";
  EXPECT_EQ(Children(*api_, id).size(), 500u);
}

TEST_F(StudyTest, SigtermDuringABayesianPlanStepStopsTheServerWithinItsGrace) {
  const std::string id = api_->SubmitOk(BigBayesian());
  ASSERT_TRUE(WaitFor([&] { return SucceededChildren(*api_, id) >= 436; }, 600)) << server_->Log();
  server_->Kill(SIGTERM);
  // The shutdown grace is 10 s (for running workers); the plan step gives way within a block.
  EXPECT_EQ(server_->Wait(15), 0) << "the server did not exit within its shutdown grace";
}

}  // namespace
}  // namespace jltest
