// The API's codecs without a server: job documents, summaries, arrays, tokens, the OpenAPI
// document.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <set>

#include "api.h"
#include "codecs.h"
#include "spec.h"

namespace jointlab::api {
namespace {

using nlohmann::json;

TEST(JobDocumentTest, SplicesTheResultDocumentIntoValidJson) {
  storage::JobRecord j;
  j.id = "01abc";
  j.type = "simulate";
  j.status = "succeeded";
  j.attempt = 1;
  j.max_attempts = 3;
  j.created_at = 100;
  j.started_at = 101;
  j.finished_at = 102;
  j.progress_json = R"({"phase":"simulate","iteration":0})";
  j.result_json =
      R"({"id":"01abc","metrics":{"m":1.5},"spec":{"type":"simulate"},"status":"succeeded","type":"simulate"})";
  const json d = json::parse(JobDocument(j));
  EXPECT_EQ(d["id"], "01abc");
  EXPECT_EQ(d["status"], "succeeded");
  EXPECT_EQ(d["metrics"]["m"], 1.5);
  EXPECT_EQ(d["attempt"], 1);
  EXPECT_EQ(d["progress"]["phase"], "simulate");
  EXPECT_TRUE(d["error"].is_null());

  j.status = "queued";
  j.result_json.clear();
  j.error = "attempt 1 lost (worker 1 was killed by signal 9); requeued";
  j.spec_json = R"({"type":"simulate"})";
  const json q = json::parse(JobDocument(j));
  EXPECT_EQ(q["spec"]["type"], "simulate");
  EXPECT_EQ(q["note"], j.error);
  EXPECT_TRUE(q["error"].is_null());

  j.status = "failed";
  j.result_json =
      R"({"error":{"code":"invalid_argument","field":"data.id","message":"no dataset 'x'"},"id":"01abc","status":"failed","type":"simulate"})";
  const json f = json::parse(JobDocument(j));
  EXPECT_EQ(f["error"]["field"], "data.id");
  EXPECT_EQ(f["status"], "failed");
}

// A cancel request's outcome follows the job's status: a job that ended before its worker saw
// the request keeps its result, and says the request came too late.
TEST(JobDocumentTest, ACancelRequestSaysWhatBecameOfIt) {
  storage::JobRecord j;
  j.id = "01abc";
  j.type = "simulate";
  j.attempt = 1;
  j.max_attempts = 3;
  j.spec_json = R"({"type":"simulate"})";
  const std::vector<std::tuple<std::string, bool, json>> cases = {
      {"running", false, nullptr},     {"running", true, "pending"},
      {"queued", true, "pending"},     {"cancelled", true, "honoured"},
      {"succeeded", true, "too_late"}, {"failed", true, "too_late"},
      {"succeeded", false, nullptr}};
  for (const auto& [status, requested, outcome] : cases) {
    j.status = status;
    j.cancel_requested = requested;
    const json d = json::parse(JobDocument(j));
    EXPECT_EQ(d["cancel_outcome"], outcome) << status << " " << requested;
  }
}

// A running job's progress: the worker's own total where it gives one (a controller trained
// through its stages and starts counts up to 2000 by default, not controller.iterations), else
// the spec's iterations; an experiment's controller phase is its last 30 %.
TEST(JobDocumentTest, ProgressFractionUsesTheWorkersTotal) {
  storage::JobRecord j;
  j.id = "01abd";
  j.type = "train_controller";
  j.status = "running";
  j.attempt = 1;
  j.max_attempts = 3;
  j.spec_json = R"({"type":"train_controller"})";
  j.digest_json = R"({"rknn":{"iterations":500},"controller":{"iterations":100}})";
  j.progress_json = R"({"phase":"controller","iteration":190,"total":2000})";
  json d = json::parse(JobDocument(j));
  EXPECT_EQ(d["progress"]["total"], 2000);
  EXPECT_DOUBLE_EQ(d["progress"]["fraction"].get<double>(), 0.095);
  j.progress_json = R"({"phase":"controller","iteration":50})";  // no total: the spec's
  d = json::parse(JobDocument(j));
  EXPECT_EQ(d["progress"]["total"], 100);
  EXPECT_DOUBLE_EQ(d["progress"]["fraction"].get<double>(), 0.5);
  j.type = "experiment";
  j.progress_json = R"({"phase":"controller","iteration":1000,"total":2000})";
  d = json::parse(JobDocument(j));
  EXPECT_DOUBLE_EQ(d["progress"]["fraction"].get<double>(), 0.85);
  j.progress_json = R"({"phase":"identify","iteration":950,"total":1900,"stage":"grey-box"})";
  d = json::parse(JobDocument(j));
  EXPECT_DOUBLE_EQ(d["progress"]["fraction"].get<double>(), 0.35);
  EXPECT_EQ(d["progress"]["stage"], "grey-box");
}

TEST(JobSummaryTest, ModelVerdictJudgesAsTheWarningsDo) {
  using M = std::map<std::string, double>;
  EXPECT_EQ(ModelVerdict(M{}), "");
  EXPECT_EQ(ModelVerdict(M{{"tracking_rmse_deg", 0.1}}), "");
  const M fit = {{"rknn_rmse_mm", 0.01}, {"linear_rmse_mm", 0.02}, {"identity_rmse_mm", 0.5}};
  EXPECT_EQ(ModelVerdict(fit), "ok");
  M worse = fit;
  worse["rknn_rmse_mm"] = 0.03;
  EXPECT_EQ(ModelVerdict(worse), "worse_than_linear");
  worse["rknn_rmse_mm"] = 0.6;
  EXPECT_EQ(ModelVerdict(worse), "worse_than_nothing");
  worse["rknn_rmse_mm"] = std::nan("");
  EXPECT_EQ(ModelVerdict(worse), "not_finite");
  // Validation decides when the job had it, whatever the fitted figures say.
  M val = worse;
  val["rknn_validation_rmse_mm"] = 0.04;
  val["linear_validation_rmse_mm"] = 0.03;
  val["identity_validation_rmse_mm"] = 0.5;
  EXPECT_EQ(ModelVerdict(val), "worse_than_linear");
  val["rknn_validation_rmse_mm"] = 0.02;
  EXPECT_EQ(ModelVerdict(val), "ok");
}

TEST(ArrayCodecTest, CsvAndJsonRoundTrip) {
  const std::vector<std::string> cols = {"t", "y"};
  const std::vector<double> data = {0, 0.1, 1.0 / 3, std::nan("")};
  EXPECT_EQ(ArrayCsv(cols, 2, data), "t,y\n0,0.3333333333333333\n0.1,NaN\n");
  const json j = json::parse(ArrayJson({{"name", "x"}}, cols, 2, data));
  EXPECT_EQ(j["rows"], 2);
  EXPECT_DOUBLE_EQ(j["data"][1][0].get<double>(), 1.0 / 3);
  EXPECT_TRUE(j["data"][1][1].is_null());
}

TEST(AuthHelpersTest, TokensAndLoopback) {
  EXPECT_TRUE(SameToken("abc", "abc"));
  EXPECT_FALSE(SameToken("abd", "abc"));
  EXPECT_FALSE(SameToken("ab", "abc"));
  EXPECT_FALSE(SameToken("abcd", "abc"));
  EXPECT_FALSE(SameToken("", "abc"));
  EXPECT_FALSE(SameToken("", ""));
  EXPECT_TRUE(IsLoopbackHost("127.0.0.1"));
  EXPECT_TRUE(IsLoopbackHost("127.1.2.3"));
  EXPECT_TRUE(IsLoopbackHost("localhost"));
  EXPECT_TRUE(IsLoopbackHost("::1"));
  EXPECT_FALSE(IsLoopbackHost("0.0.0.0"));
  EXPECT_FALSE(IsLoopbackHost("192.168.1.1"));
  EXPECT_FALSE(IsLoopbackHost("::"));
  EXPECT_FALSE(IsLoopbackHost("127.0.0.1.example.com"));
}

TEST(OpenApiTest, ListsEveryRouteOfTheTable) {
  const json doc = OpenApiDocument();
  for (const RouteInfo& r : Api::Routes()) {
    std::string m = r.method;
    for (char& c : m) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    EXPECT_TRUE(doc["paths"].contains(r.pattern) && doc["paths"][r.pattern].contains(m))
        << r.pattern;
  }
  EXPECT_TRUE(doc["components"]["schemas"].contains("JobSpec"));
}

TEST(OpenApiTest, TheJobSpecSchemaShowsTheParsersRangesAndNames) {
  const json doc = OpenApiDocument();
  const json& p = doc["components"]["schemas"]["JobSpec"]["properties"];
  const json& order = p["rknn"]["properties"]["linear_order"];
  EXPECT_EQ(order["minimum"], 0);
  EXPECT_EQ(order["maximum"], 4);
  const json& f = p["rknn"]["properties"]["hidden"]["properties"]["f"];
  EXPECT_EQ(f["minimum"], 1);
  EXPECT_EQ(f["maximum"], 512);
  EXPECT_EQ(p["phases"]["properties"]["measure_to"]["exclusiveMinimum"], true);
  // The plant's ranges come from the engine's table (they were absent before it).
  EXPECT_EQ(p["plant"]["properties"]["J_A"]["exclusiveMinimum"], true);
  EXPECT_EQ(p["plant"]["properties"]["tau_C0"]["minimum"], 0.0);
  EXPECT_EQ(p["plant"]["properties"]["control_period"]["maximum"], 1.0);
  EXPECT_EQ(p["name"]["maxLength"], 200);
  // The structures of identify and experiment jobs, joined.
  std::set<std::string> names;
  for (const json& n : p["rknn"]["properties"]["structure"]["enum"]) names.insert(n);
  EXPECT_EQ(names, (std::set<std::string>{"auto", "joint", "linear", "linear_rknn", "rknn"}));
  // A value just past a range the document states is what the parser refuses.
  const int past = order["maximum"].get<int>() + 1;
  auto refused =
      jointlab::server::ParseJobSpec({{"type", "identify"}, {"rknn", {{"linear_order", past}}}});
  EXPECT_EQ(refused.status().field(), "rknn.linear_order");
  auto at = jointlab::server::ParseJobSpec(
      {{"type", "identify"}, {"rknn", {{"linear_order", order["maximum"].get<int>()}}}});
  EXPECT_TRUE(at.ok()) << at.status().ToString();
}

}  // namespace
}  // namespace jointlab::api
