// The job lifecycle through the real server: submit -> run -> result, list and pagination,
// trajectories, models, datasets, the OpenAPI document.
#include <cmath>
#include <set>

#include "server_harness.h"

namespace jltest {
namespace {

class LifecycleTest : public ::testing::Test {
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

TEST_F(LifecycleTest, SubmitRunResult) {
  Reply r = api_->Submit(FastSpec("first"));
  ASSERT_EQ(r.status, 202) << r.body;
  const std::string id = r.doc["id"];
  EXPECT_EQ(r.header("Location"), "/api/v1/jobs/" + id);
  EXPECT_EQ(r.doc["status"], "queued");
  EXPECT_EQ(r.doc["type"], "simulate");
  EXPECT_EQ(r.doc["name"], "first");
  // The stored spec has every default filled in.
  EXPECT_EQ(r.doc["spec"]["plant"]["J_A"], 1092.0);
  EXPECT_EQ(r.doc["spec"]["reference"]["duration"], 0.5);

  const json done = api_->WaitDone(id);
  ASSERT_EQ(done["status"], "succeeded") << done.dump();
  EXPECT_EQ(done["id"], id);
  EXPECT_EQ(done["attempt"], 1);
  EXPECT_TRUE(done["error"].is_null());
  EXPECT_GT(done["finished_at"].get<double>(), 0);
  EXPECT_GE(done["started_at"].get<double>(), done["created_at"].get<double>());
  EXPECT_NEAR(done["metrics"]["tracking_max_error_deg"].get<double>(), 0.1189, 5e-4);
  ASSERT_EQ(done["trajectories"].size(), 1u);
  EXPECT_EQ(done["trajectories"][0]["name"], "run");
  EXPECT_EQ(done["trajectories"][0]["samples"], 500);
  EXPECT_EQ(done["versions"]["ipopt"], "3.11.9");
  std::printf("  submit-to-running (store clock): %.1f ms\n",
              1000 * (done["started_at"].get<double>() - done["created_at"].get<double>()));

  // The trajectory as CSV (header row, a row per sample) and as JSON (column-major).
  Reply csv = api_->Get("/api/v1/jobs/" + id + "/trajectories/run?format=csv");
  ASSERT_EQ(csv.status, 200);
  EXPECT_EQ(csv.body.rfind("t,r,u,y,", 0), 0u) << csv.body.substr(0, 80);
  EXPECT_EQ(std::count(csv.body.begin(), csv.body.end(), '\n'), 501);
  Reply tj = api_->Get("/api/v1/jobs/" + id + "/trajectories/run?format=json");
  ASSERT_EQ(tj.status, 200);
  EXPECT_EQ(tj.doc["rows"], 500);
  EXPECT_EQ(tj.doc["columns"][3], "y");
  ASSERT_EQ(tj.doc["data"].size(), tj.doc["columns"].size());
  EXPECT_EQ(tj.doc["data"][0].size(), 500u);
  EXPECT_DOUBLE_EQ(tj.doc["data"][0][1].get<double>(), 0.001);
  Reply list = api_->Get("/api/v1/jobs/" + id + "/trajectories");
  ASSERT_EQ(list.status, 200);
  EXPECT_EQ(list.doc["trajectories"][0]["samples"], 500);
  EXPECT_EQ(api_->Get("/api/v1/jobs/" + id + "/trajectories/nope").status, 404);
  EXPECT_EQ(api_->Get("/api/v1/jobs/" + id + "/trajectories/run?format=xml").status, 400);
  EXPECT_EQ(api_->Get("/api/v1/jobs/" + id + "/plots/tracking_error.png").status, 404);
}

TEST_F(LifecycleTest, IdentifyModelsAndControllerJobs) {
  // A linear + neural model is stored as such, with its linear part, and a controller is trained
  // through it; the job says which model it went through.
  json hybrid = SmallIdentify(20);
  hybrid["rknn"]["structure"] = "linear_rknn";
  const std::string hid = api_->SubmitOk(hybrid);
  const json hdone = api_->WaitDone(hid);
  ASSERT_EQ(hdone["status"], "succeeded") << hdone.dump();
  EXPECT_EQ(hdone["models"][0]["kind"], "linear_rknn");
  EXPECT_GT(hdone["metrics"]["linear_order"].get<double>(), 0);
  Reply hm = api_->Get("/api/v1/models/" + hdone["models"][0]["id"].get<std::string>());
  ASSERT_EQ(hm.status, 200) << hm.body;
  EXPECT_TRUE(hm.doc["structure"]["linear"].contains("b"));
  const std::string htc =
      api_->SubmitOk({{"type", "train_controller"},
                      {"model", hdone["models"][0]["id"]},
                      {"reference", {{"kind", "sine"}, {"duration", 1.0}}},
                      {"controller", {{"iterations", 5}, {"random_trajectories", 0}}}});
  const json htdone = api_->WaitDone(htc);
  ASSERT_EQ(htdone["status"], "succeeded") << htdone.dump();
  EXPECT_EQ(htdone["reports"]["model"]["kind"], "linear_rknn") << htdone["reports"].dump();
  EXPECT_TRUE(htdone["metrics"].contains("controller_predicted_rmse_deg"));

  json pure = SmallIdentify(20);
  pure["rknn"]["structure"] = "rknn";
  const std::string id = api_->SubmitOk(pure);
  const json done = api_->WaitDone(id);
  ASSERT_EQ(done["status"], "succeeded") << done.dump();
  ASSERT_EQ(done["models"].size(), 1u);
  const std::string model_id = done["models"][0]["id"];
  EXPECT_EQ(done["models"][0]["kind"], "rknn");
  EXPECT_GT(done["metrics"]["rknn_iterations"].get<double>(), 0);

  Reply m = api_->Get("/api/v1/models/" + model_id);
  ASSERT_EQ(m.status, 200) << m.body;
  EXPECT_EQ(m.doc["kind"], "rknn");
  EXPECT_EQ(m.doc["job_id"], id);
  EXPECT_TRUE(m.doc["structure"].contains("hidden"));
  EXPECT_FALSE(m.doc["weights"].empty());
  Reply ms = api_->Get("/api/v1/jobs/" + id + "/models");
  ASSERT_EQ(ms.status, 200);
  EXPECT_EQ(ms.doc["models"][0]["id"], model_id);

  // A controller trained through the stored model, then applied in a simulation.
  const std::string tc =
      api_->SubmitOk({{"type", "train_controller"},
                      {"model", model_id},
                      {"reference", {{"kind", "sine"}, {"duration", 1.0}}},
                      {"controller", {{"iterations", 5}, {"random_trajectories", 0}}}});
  const json tdone = api_->WaitDone(tc);
  ASSERT_EQ(tdone["status"], "succeeded") << tdone.dump();
  ASSERT_EQ(tdone["models"].size(), 1u);
  const std::string ctl = tdone["models"][0]["id"];
  const std::string sim = api_->SubmitOk({{"type", "simulate"},
                                          {"controller", ctl},
                                          {"apply_from", 0.2},
                                          {"reference", {{"kind", "sine"}, {"duration", 1.0}}}});
  EXPECT_EQ(api_->WaitDone(sim)["status"], "succeeded");

  // Wrong or unknown model references are refused at submission, naming the field.
  Reply bad = api_->Submit({{"type", "train_controller"}, {"model", ctl}});
  EXPECT_EQ(bad.status, 400);
  EXPECT_EQ(bad.doc["error"]["field"], "model");
  bad = api_->Submit({{"type", "simulate"}, {"controller", "0000000000zzzzzzzzzzzzzzzz"}});
  EXPECT_EQ(bad.status, 400);
  EXPECT_EQ(bad.doc["error"]["field"], "controller");
  EXPECT_EQ(api_->Get("/api/v1/models/0000000000zzzzzzzzzzzzzzzz").status, 404);
}

TEST_F(LifecycleTest, DeleteJobsAndDatasetsWithWhatRefersToThem) {
  // A dataset, an identification on it, a controller trained through its model.
  std::string csv = "t,u,y\n";
  for (int k = 0; k < 600; ++k) {
    char line[96];
    const double t = k * 1e-3, u = 0.01 * std::sin(6.0 * t);
    std::snprintf(line, sizeof line, "%.3f,%.17g,%.17g\n", t, u, 0.98 * u);
    csv += line;
  }
  Reply up = api_->Post("/api/v1/datasets?name=to%20delete", csv, "text/csv");
  ASSERT_EQ(up.status, 201) << up.body;
  const std::string ds = up.doc["id"];
  const std::string ident = api_->SubmitOk({{"type", "identify"},
                                            {"data", {{"kind", "dataset"}, {"id", ds}}},
                                            {"rknn", {{"iterations", 5}, {"structure", "rknn"}}}});
  const json idone = api_->WaitDone(ident);
  ASSERT_EQ(idone["status"], "succeeded") << idone.dump().substr(0, 1500);
  const std::string model = idone["models"][0]["id"];
  const std::string train = api_->SubmitOk(
      {{"type", "train_controller"}, {"model", model}, {"controller", {{"iterations", 2}}}});
  ASSERT_EQ(api_->WaitDone(train)["status"], "succeeded");

  // Refused with 409 naming the referrer; nothing is deleted.
  Reply r = api_->Delete("/api/v1/datasets/" + ds);
  EXPECT_EQ(r.status, 409) << r.body;
  EXPECT_EQ(r.doc["error"]["code"], "conflict");
  EXPECT_EQ(r.doc["error"]["field"], "cascade");
  EXPECT_NE(r.doc["error"]["message"].get<std::string>().find(ident), std::string::npos) << r.body;
  r = api_->Delete("/api/v1/jobs/" + ident);
  EXPECT_EQ(r.status, 409) << r.body;
  EXPECT_NE(r.doc["error"]["message"].get<std::string>().find(train), std::string::npos) << r.body;
  EXPECT_EQ(api_->Delete("/api/v1/jobs/" + ident + "?cascade=maybe").status, 400);
  EXPECT_EQ(api_->Get("/api/v1/jobs/" + ident).status, 200);
  // A queued or running job is refused too.
  const std::string busy = api_->SubmitOk(LongIdentify("busy"));
  r = api_->Delete("/api/v1/jobs/" + busy);
  EXPECT_EQ(r.status, 409) << r.body;
  EXPECT_NE(r.body.find("cancel it first"), std::string::npos) << r.body;
  ASSERT_TRUE(api_->Post("/api/v1/jobs/" + busy + "/cancel", "").status / 100 == 2);
  api_->WaitDone(busy);
  EXPECT_EQ(api_->Delete("/api/v1/jobs/" + busy).status, 200);

  // A dry run names what the cascade would take, by name and type, and deletes nothing.
  EXPECT_EQ(api_->Delete("/api/v1/datasets/" + ds + "?cascade=true&dry_run=1").status, 400);
  r = api_->Delete("/api/v1/datasets/" + ds + "?cascade=true&dry_run=true");
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(r.doc["dry_run"], true);
  ASSERT_EQ(r.doc["would_delete"]["jobs"].size(), 2u) << r.body;
  EXPECT_EQ(r.doc["would_delete"]["jobs"][0]["id"], train);
  EXPECT_EQ(r.doc["would_delete"]["jobs"][0]["type"], "train_controller");
  EXPECT_EQ(r.doc["would_delete"]["jobs"][1]["id"], ident);
  EXPECT_TRUE(r.doc["would_delete"]["jobs"][1]["name"].is_string()) << r.body;
  EXPECT_EQ(r.doc["would_delete"]["datasets"][0]["id"], ds);
  EXPECT_EQ(api_->Get("/api/v1/jobs/" + ident).status, 200);
  EXPECT_EQ(api_->Get("/api/v1/datasets/" + ds).status, 200);
  // The dataset with a cascade: its identification and the training through its model go too.
  r = api_->Delete("/api/v1/datasets/" + ds + "?cascade=true");
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(r.doc["deleted"]["jobs"], json({train, ident}));
  EXPECT_EQ(r.doc["deleted"]["datasets"], json({ds}));
  EXPECT_GE(r.doc["freed_bytes"].get<int64_t>(), 0);
  EXPECT_EQ(api_->Get("/api/v1/jobs/" + ident).status, 404);
  EXPECT_EQ(api_->Get("/api/v1/models/" + model).status, 404);
  EXPECT_EQ(api_->Get("/api/v1/datasets/" + ds).status, 404);
  EXPECT_EQ(api_->Delete("/api/v1/datasets/" + ds).status, 404);
  EXPECT_EQ(api_->Delete("/api/v1/jobs/" + ident).status, 404);
  // The server goes on serving and its lists no longer show them.
  Reply list = api_->Get("/api/v1/jobs?limit=1000");
  ASSERT_EQ(list.status, 200);
  for (const json& j : list.doc["jobs"]) EXPECT_NE(j["id"], ident);
}

TEST_F(LifecycleTest, PaperExperiment) {
  const std::string id = api_->SubmitOk({{"type", "experiment"}, {"name", "paper"}});
  const json done = api_->WaitDone(id);
  ASSERT_EQ(done["status"], "succeeded") << done.dump().substr(0, 2000);
  ASSERT_EQ(done["models"].size(), 4u);
  EXPECT_EQ(done["models"][0]["kind"], "rknn");
  EXPECT_EQ(done["models"][1]["kind"], "controller");
  EXPECT_EQ(done["models"][2]["kind"], "linear_rknn");
  EXPECT_EQ(done["models"][3]["kind"], "joint");
  EXPECT_EQ(done["reports"]["model"]["kind"], "joint");
  for (const char* m :
       {"rknn_accuracy", "tracking_settled_max_error_deg", "improvement", "baseline_max_error_deg"})
    EXPECT_TRUE(done["metrics"].contains(m)) << m;
  EXPECT_GT(done["metrics"]["rknn_accuracy"].get<double>(), 0.9);
}

TEST_F(LifecycleTest, ListNewestFirstWithPaginationAndFilters) {
  std::vector<std::string> ids;
  for (int i = 0; i < 7; ++i)
    ids.push_back(api_->SubmitOk(FastSpec(i % 2 ? "odd job" : "even job")));
  for (const std::string& id : ids) ASSERT_EQ(api_->WaitDone(id)["status"], "succeeded");
  std::vector<std::string> seen;
  std::string cursor;
  int pages = 0;
  double last_created = 1e300;
  for (;;) {
    Reply r = api_->Get("/api/v1/jobs?limit=3" + (cursor.empty() ? "" : "&cursor=" + cursor));
    ASSERT_EQ(r.status, 200) << r.body;
    ++pages;
    for (const json& j : r.doc["jobs"]) {
      seen.push_back(j["id"]);
      EXPECT_LE(j["created_at"].get<double>(), last_created);
      last_created = j["created_at"].get<double>();
      EXPECT_FALSE(j.contains("spec"));  // summaries only
    }
    if (r.doc["next_cursor"].is_null()) break;
    cursor = r.doc["next_cursor"];
    ASSERT_LT(pages, 10);
  }
  EXPECT_EQ(pages, 3);
  ASSERT_EQ(seen.size(), 7u);
  EXPECT_EQ(std::set<std::string>(seen.begin(), seen.end()).size(), 7u);
  std::vector<std::string> newest_first(ids.rbegin(), ids.rend());
  EXPECT_EQ(seen, newest_first);

  Reply odd = api_->Get("/api/v1/jobs?name=odd&status=succeeded&type=simulate");
  ASSERT_EQ(odd.status, 200);
  EXPECT_EQ(odd.doc["jobs"].size(), 3u);
  EXPECT_EQ(api_->Get("/api/v1/jobs?type=identify").doc["jobs"].size(), 0u);
  EXPECT_EQ(api_->Get("/api/v1/jobs?status=queued").doc["jobs"].size(), 0u);
  // The name filter ignores ASCII case.
  EXPECT_EQ(api_->Get("/api/v1/jobs?name=ODD%20Job").doc["jobs"].size(), 3u);

  // Chosen metrics come with each summary (a table's columns); names not produced are absent.
  Reply chosen = api_->Get("/api/v1/jobs?limit=2&metrics=tracking_rmse_deg,no_such_metric");
  ASSERT_EQ(chosen.status, 200) << chosen.body;
  for (const json& j : chosen.doc["jobs"]) {
    ASSERT_TRUE(j["metrics"].is_object()) << j.dump();
    EXPECT_GT(j["metrics"]["tracking_rmse_deg"].get<double>(), 0.0);
    EXPECT_FALSE(j["metrics"].contains("no_such_metric"));
  }
  EXPECT_FALSE(api_->Get("/api/v1/jobs?limit=1").doc["jobs"][0].contains("metrics"));
  for (const char* bad : {"metrics=", "metrics=a,,b", "metrics=Tracking", "metrics=a%20b"}) {
    Reply r = api_->Get(std::string("/api/v1/jobs?") + bad);
    EXPECT_EQ(r.status, 400) << bad;
    EXPECT_EQ(r.doc["error"]["field"], "metrics") << bad;
  }
}

TEST_F(LifecycleTest, DatasetsUploadListAndUse) {
  // A measured log: the plant's own answer to a sine, as t,u,y CSV.
  const std::string sim =
      api_->SubmitOk({{"type", "simulate"}, {"reference", {{"kind", "sine"}, {"duration", 1.2}}}});
  ASSERT_EQ(api_->WaitDone(sim)["status"], "succeeded");
  Reply tj = api_->Get("/api/v1/jobs/" + sim + "/trajectories/run?format=json");
  ASSERT_EQ(tj.status, 200);
  std::string csv = "t,u,y\n";
  for (size_t k = 0; k < tj.doc["data"][0].size(); ++k) {
    char line[128];
    std::snprintf(line, sizeof line, "%.6f,%.17g,%.17g\n", tj.doc["data"][0][k].get<double>(),
                  tj.doc["data"][2][k].get<double>(), tj.doc["data"][3][k].get<double>());
    csv += line;
  }
  Reply up = api_->Post("/api/v1/datasets?name=bench%20log", csv, "text/csv");
  ASSERT_EQ(up.status, 201) << up.body;
  const std::string ds = up.doc["id"];
  EXPECT_EQ(up.header("Location"), "/api/v1/datasets/" + ds);
  EXPECT_EQ(up.doc["rows"], 1200);
  EXPECT_EQ(up.doc["name"], "bench log");
  EXPECT_NEAR(up.doc["dt"].get<double>(), 0.001, 1e-12);
  EXPECT_EQ(up.doc["columns"], json({"t", "u", "y"}));

  Reply all = api_->Get("/api/v1/datasets");
  ASSERT_EQ(all.status, 200);
  ASSERT_EQ(all.doc["datasets"].size(), 1u);
  EXPECT_EQ(api_->Get("/api/v1/datasets/" + ds).doc["rows"], 1200);
  Reply back = api_->Get("/api/v1/datasets/" + ds + "?format=csv");
  ASSERT_EQ(back.status, 200);
  EXPECT_EQ(back.body.rfind("t,u,y\n", 0), 0u);
  EXPECT_EQ(api_->Get("/api/v1/datasets/" + ds + "?format=json").doc["data"].size(), 3u);

  // A JSON upload, with the time step given.
  Reply upj = api_->Post(
      "/api/v1/datasets",
      json{{"name", "tiny"}, {"dt", 0.002}, {"u", {0.0, 1e-4, 2e-4}}, {"y", {0, 0, 1e-5}}}.dump());
  ASSERT_EQ(upj.status, 201) << upj.body;
  EXPECT_EQ(upj.doc["rows"], 3);

  // The dataset feeds an identification; a job's trajectory feeds a simulation's reference.
  const std::string ident = api_->SubmitOk({{"type", "identify"},
                                            {"data", {{"kind", "dataset"}, {"id", ds}}},
                                            {"rknn", {{"iterations", 10}}}});
  const std::string replay = api_->SubmitOk(
      {{"type", "simulate"}, {"reference", {{"kind", "dataset"}, {"id", sim + "/run"}}}});
  const json idone = api_->WaitDone(ident);
  EXPECT_EQ(idone["status"], "succeeded") << idone.dump().substr(0, 1500);
  EXPECT_EQ(idone["spec"]["data"]["id"], ds);  // the result names the dataset, not its samples
  const json rdone = api_->WaitDone(replay);
  EXPECT_EQ(rdone["status"], "succeeded") << rdone.dump().substr(0, 1500);
  EXPECT_EQ(rdone["trajectories"][0]["samples"], 1200);

  // References that do not exist are refused at submission, naming the field.
  Reply bad =
      api_->Submit({{"type", "simulate"},
                    {"reference", {{"kind", "dataset"}, {"id", "0000000000zzzzzzzzzzzzzzzz"}}}});
  EXPECT_EQ(bad.status, 400);
  EXPECT_EQ(bad.doc["error"]["field"], "reference.id");
  bad = api_->Submit(
      {{"type", "simulate"}, {"reference", {{"kind", "dataset"}, {"id", sim + "/nope"}}}});
  EXPECT_EQ(bad.status, 400);
  EXPECT_EQ(bad.doc["error"]["field"], "reference.id");
  bad = api_->Submit(
      {{"type", "identify"},
       {"data", {{"kind", "dataset"}, {"id", upj.doc["id"].get<std::string>() + "x"}}}});
  EXPECT_EQ(bad.status, 400);
  EXPECT_EQ(bad.doc["error"]["field"], "data.id");
}

TEST_F(LifecycleTest, DatasetErrorsNameLineAndColumn) {
  Reply r = api_->Post("/api/v1/datasets", "t,u,y\n0,0,0\n0.001,abc,0\n", "text/csv");
  ASSERT_EQ(r.status, 400);
  EXPECT_EQ(r.doc["error"]["code"], "invalid_dataset");
  EXPECT_EQ(r.doc["error"]["message"], "line 3, column 2: \"abc\" is not a number");
  EXPECT_EQ(r.doc["error"]["line"], 3);
  EXPECT_EQ(r.doc["error"]["column"], 2);
  std::string gap = "t,u,y\n";
  for (int k = 0; k < 10; ++k)
    gap += (k == 5 ? std::string("0.0057") : std::to_string(k * 0.001)) + ",0,0\n";
  r = api_->Post("/api/v1/datasets", gap, "text/csv");
  ASSERT_EQ(r.status, 400);
  EXPECT_NE(r.doc["error"]["message"].get<std::string>().find(
                "line 7, column 1: t = 0.0057 breaks the uniform spacing"),
            std::string::npos)
      << r.body;
  r = api_->Post("/api/v1/datasets", "t,u,y\n0,0\n", "text/csv");
  EXPECT_EQ(r.status, 400);
  EXPECT_EQ(r.doc["error"]["line"], 2);
  r = api_->Post("/api/v1/datasets", "u,y\n0,0\n1,1\n", "text/csv");
  EXPECT_EQ(r.status, 400);
  EXPECT_EQ(r.doc["error"]["field"], "dt");
  EXPECT_EQ(api_->Post("/api/v1/datasets?dt=0.001", "u,y\n0,0\n1,1\n", "text/csv").status, 201);
  r = api_->Post("/api/v1/datasets", json{{"dt", 0.001}, {"u", {1, 2}}, {"y", {1}}}.dump());
  EXPECT_EQ(r.status, 400);
  EXPECT_EQ(r.doc["error"]["field"], "y");
  r = api_->Post("/api/v1/datasets", "", "text/csv");
  EXPECT_EQ(r.status, 400);
}

TEST_F(LifecycleTest, OpenApiDescribesEveryRoute) {
  Reply r = api_->Get("/api/v1/openapi.json");
  ASSERT_EQ(r.status, 200);
  const json& doc = r.doc;
  EXPECT_EQ(doc["openapi"].get<std::string>().rfind("3.", 0), 0u);
  const std::vector<std::pair<std::string, std::string>> routes = {
      {"/healthz", "get"},
      {"/api/v1/openapi.json", "get"},
      {"/api/v1/jobs", "post"},
      {"/api/v1/jobs", "get"},
      {"/api/v1/jobs/{id}", "get"},
      {"/api/v1/jobs/{id}/cancel", "post"},
      {"/api/v1/jobs/{id}/trajectories", "get"},
      {"/api/v1/jobs/{id}/trajectories/{name}", "get"},
      {"/api/v1/jobs/{id}/models", "get"},
      {"/api/v1/jobs/{id}/plots/{name}.png", "get"},
      {"/api/v1/models/{id}", "get"},
      {"/api/v1/datasets", "post"},
      {"/api/v1/datasets", "get"},
      {"/api/v1/datasets/{id}", "get"},
      {"/", "get"},
  };
  // The metric catalogue: every metric a finished job reports is described.
  ASSERT_TRUE(doc["x-jointlab-metrics"].is_array());
  std::set<std::string> described;
  for (const json& m : doc["x-jointlab-metrics"]) {
    described.insert(m["name"].get<std::string>());
    EXPECT_TRUE(m["better"] == "lower" || m["better"] == "higher" || m["better"] == "neither");
  }
  const json done = api_->WaitDone(api_->SubmitOk(FastSpec("catalogued")));
  for (const auto& [name, value] : done["metrics"].items())
    EXPECT_TRUE(described.count(name)) << name << " is not in x-jointlab-metrics";
  for (const auto& [path, method] : routes) {
    ASSERT_TRUE(doc["paths"].contains(path)) << path;
    ASSERT_TRUE(doc["paths"][path].contains(method)) << method << " " << path;
    EXPECT_TRUE(doc["paths"][path][method].contains("responses"));
  }
  // Every $ref resolves.
  std::function<void(const json&)> check = [&](const json& j) {
    if (j.is_object()) {
      if (j.contains("$ref")) {
        const std::string ref = j["$ref"];
        ASSERT_EQ(ref.rfind("#/components/schemas/", 0), 0u);
        EXPECT_TRUE(doc["components"]["schemas"].contains(ref.substr(21))) << ref;
      }
      for (const auto& [k, v] : j.items()) check(v);
    } else if (j.is_array()) {
      for (const json& v : j) check(v);
    }
  };
  check(doc);
  // The job spec schema knows the spec's sections.
  const json& spec = doc["components"]["schemas"]["JobSpec"]["properties"];
  for (const char* k :
       {"type", "plant", "reference", "rknn", "controller", "phases", "thresholds", "data"})
    EXPECT_TRUE(spec.contains(k)) << k;
  EXPECT_TRUE(spec["plant"]["properties"].contains("J_A"));
  // The web UI (or its placeholder).
  Reply ui = api_->Get("/");
  EXPECT_EQ(ui.status, 200);
  EXPECT_NE(ui.body.find("jointlab"), std::string::npos);
}

}  // namespace
}  // namespace jltest
