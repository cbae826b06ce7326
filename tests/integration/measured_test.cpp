// Identification on measured records through the real server: datasets with a unit, lists of
// records, the linear baseline and y = u beside the model, figures in the data's unit, and the
// 400s of bad record lists.
#include <gtest/gtest.h>

#include <cmath>

#include "server_harness.h"

namespace jltest {
namespace {

class MeasuredTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = Server::Start(dir_.path(), ServerOptions{1, {}});
    ASSERT_TRUE(server_) << "the server did not start";
    api_ = std::make_unique<Api>(server_->port());
  }
  // A position loop logged at 1 kHz in metres (a second-order lag of a smooth command), with the
  // logger's float32 time stamps; `unit` is the upload's ?unit=.
  std::string Upload(const std::string& unit, int rows, double phase) {
    std::string csv = "t,u,y\n";
    double y = 0.0, v = 0.0;
    for (int k = 0; k < rows; ++k) {
      const double t = k * 1e-3;
      const double u = 0.05 * std::sin(2.0 * M_PI * 1.5 * t + phase) + 0.1;
      const double a = 900.0 * (u - y) - 45.0 * v;
      v += 1e-3 * a;
      y += 1e-3 * v;
      csv += std::to_string(static_cast<float>(t)) + "," + std::to_string(u) + "," +
             std::to_string(y) + "\n";
    }
    Reply d = api_->Post("/api/v1/datasets?name=axis&unit=" + unit, csv, "text/csv");
    EXPECT_EQ(d.status, 201) << d.body;
    EXPECT_EQ(d.doc.value("unit", ""), unit);
    return d.doc.value("id", "");
  }
  static json Ds(const std::string& id) { return {{"kind", "dataset"}, {"id", id}}; }
  static json Identify(json data, json validation) {
    return {{"type", "identify"},
            {"data", std::move(data)},
            {"validation", std::move(validation)},
            {"rknn", {{"iterations", 20}}}};
  }
  TempDir dir_;
  std::unique_ptr<Server> server_;
  std::unique_ptr<Api> api_;
};

TEST_F(MeasuredTest, MetresGiveMillimetreFiguresForModelLinearAndIdentity) {
  const std::string a = Upload("m", 1500, 0.0), b = Upload("m", 1500, 1.0),
                    v = Upload("m", 1500, 2.0);
  const std::string id = api_->SubmitOk(Identify(json::array({Ds(a), Ds(b)}), Ds(v)));
  const json done = api_->WaitDone(id);
  ASSERT_EQ(done["status"], "succeeded") << done.dump();
  const json& m = done["metrics"];
  for (const char* model : {"rknn", "linear", "identity"})
    for (const char* name : {"_rmse_mm", "_max_error_mm", "_validation_rmse_mm"})
      EXPECT_TRUE(m.contains(std::string(model) + name)) << model << name << " " << m.dump();
  EXPECT_FALSE(m.contains("rknn_rmse_deg"));
  // Never worse than the linear model on the records it was selected on.
  EXPECT_LE(m["rknn_validation_rmse_mm"].get<double>(),
            m["linear_validation_rmse_mm"].get<double>() * (1 + 1e-9));
  // The linear model of a linear loop is far better than doing nothing.
  EXPECT_LT(m["linear_validation_rmse_mm"].get<double>(),
            0.1 * m["identity_validation_rmse_mm"].get<double>());
  // The selection's statement gives its RMSE in the figure unit too.
  const std::string statement = done["reports"]["selection"].value("statement", "");
  EXPECT_NE(statement.find(" mm"), std::string::npos) << statement;
  ASSERT_EQ(done["records"].size(), 3u);
  EXPECT_EQ(done["records"][0]["name"], a);
  EXPECT_EQ(done["records"][2]["role"], "validation");
  EXPECT_EQ(done["records"][0]["unit"], "mm");
  // The stored spec refers to the datasets by id, not by their samples.
  EXPECT_EQ(done["spec"]["data"][0]["id"], a);
  EXPECT_FALSE(done["spec"]["data"][0].contains("u"));
}

TEST_F(MeasuredTest, BadRecordListsAreRefusedNamingTheField) {
  const std::string m = Upload("m", 400, 0.0), r = Upload("rad", 400, 0.0),
                    tiny = Upload("m", 8, 0.0);
  auto refused = [&](const json& spec, const std::string& field) {
    Reply re = api_->Post("/api/v1/jobs", spec.dump());
    EXPECT_EQ(re.status, 400) << re.body;
    EXPECT_EQ(re.doc["error"].value("field", ""), field) << re.body;
  };
  refused(Identify(json::array({Ds(m), Ds(r)}), Ds(m)), "data[1]");        // two units
  refused(Identify(Ds(m), Ds(r)), "validation");                           // two units
  refused(Identify(json::array({Ds(m), Ds(tiny)}), Ds(m)), "data[1].id");  // too short
  refused(Identify(json::array(), Ds(m)), "data");                         // an empty list
  refused(Identify(Ds("nosuchdataset"), Ds(m)), "data.id");                // no such dataset
  json samples = {{"kind", "samples"},
                  {"dt", 0.002},
                  {"unit", "m"},
                  {"u", json::array()},
                  {"y", json::array()}};
  for (int k = 0; k < 100; ++k) {
    samples["u"].push_back(0.001 * k);
    samples["y"].push_back(0.001 * k);
  }
  refused(Identify(Ds(m), samples), "validation");  // 1 ms and 2 ms
  samples["unit"] = "furlong";
  refused(Identify(Ds(m), samples), "validation.unit");
  Reply badunit = api_->Post("/api/v1/datasets?unit=inch", "t,u,y\n0,0,0\n0.001,0,0\n", "text/csv");
  EXPECT_EQ(badunit.status, 400) << badunit.body;
  EXPECT_EQ(badunit.doc["error"].value("field", ""), "unit");
  // Nothing was queued by any of them.
  EXPECT_EQ(api_->Get("/api/v1/jobs").doc["jobs"].size(), 0u);
}

TEST_F(MeasuredTest, AControllerIsTrainedThroughTheLinearNeuralModelOfALinearAxis) {
  const std::string a = Upload("m", 1500, 0.0), v = Upload("m", 1500, 2.0),
                    angle = Upload("rad", 1500, 0.0);
  const std::string id = api_->SubmitOk(Identify(Ds(a), Ds(v)));
  const json done = api_->WaitDone(id);
  ASSERT_EQ(done["status"], "succeeded") << done.dump();
  std::string model;
  for (const json& m : done["models"])
    if (m["kind"] == "linear_rknn") model = m["id"];
  ASSERT_FALSE(model.empty()) << done["models"].dump();
  auto train = [&](json reference) {
    return json{{"type", "train_controller"},
                {"model", model},
                {"reference", std::move(reference)},
                {"controller", {{"iterations", 30}, {"random_trajectories", 1}, {"preview", 20}}}};
  };
  // The reference of a linear axis is a dataset (or samples) in the model's unit.
  const std::string tc = api_->SubmitOk(train(Ds(v)));
  const json tdone = api_->WaitDone(tc);
  ASSERT_EQ(tdone["status"], "succeeded") << tdone.dump();
  const json& m = tdone["metrics"];
  ASSERT_TRUE(m.contains("controller_predicted_rmse_mm")) << m.dump();
  EXPECT_FALSE(m.contains("controller_predicted_rmse_deg"));
  EXPECT_TRUE(std::isfinite(m["controller_predicted_rmse_mm"].get<double>()));
  EXPECT_EQ(tdone["reports"]["model"]["kind"], "linear_rknn");
  EXPECT_EQ(tdone["reports"]["unit"]["figures"], "mm");
  // An angle reference, or a dataset in another unit, is refused at submission, naming it.
  Reply sine = api_->Submit(train({{"kind", "sine"}, {"duration", 1.0}}));
  EXPECT_EQ(sine.status, 400) << sine.body;
  EXPECT_EQ(sine.doc["error"].value("field", ""), "reference");
  Reply rad = api_->Submit(train(Ds(angle)));
  EXPECT_EQ(rad.status, 400) << rad.body;
  EXPECT_EQ(rad.doc["error"].value("field", ""), "reference.id");
}

}  // namespace
}  // namespace jltest
