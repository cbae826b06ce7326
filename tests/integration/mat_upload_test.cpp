// MAT-file uploads through the real server: the EMPS benchmark's own DATA_EMPS.mat gives the
// dataset its CSV gives, units convert on import, and refusals store nothing.
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

#include "server_harness.h"

namespace jltest {
namespace {

std::string ReadBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// A dataset's CSV (t,u,y) as three columns of numbers.
std::vector<std::vector<double>> Columns(const std::string& csv) {
  std::vector<std::vector<double>> cols(3);
  std::istringstream in(csv);
  std::string line;
  std::getline(in, line);
  EXPECT_EQ(line, "t,u,y");
  while (std::getline(in, line)) {
    std::istringstream ss(line);
    std::string cell;
    for (auto& c : cols) {
      std::getline(ss, cell, ',');
      c.push_back(std::stod(cell));
    }
  }
  return cols;
}

class MatUploadTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = Server::Start(dir_.path(), ServerOptions{1, {}});
    ASSERT_TRUE(server_) << "the server did not start";
    api_ = std::make_unique<Api>(server_->port());
    mat_ = ReadBytes(std::string(JOINTLAB_SOURCE_DIR) + "/tests/data/emps/DATA_EMPS.mat");
    csv_ = ReadBytes(std::string(JOINTLAB_SOURCE_DIR) + "/tests/data/emps/train.csv");
    ASSERT_FALSE(mat_.empty()) << "tests/data/emps/DATA_EMPS.mat is missing";
    ASSERT_FALSE(csv_.empty()) << "tests/data/emps/train.csv is missing";
  }
  size_t DatasetCount() {
    Reply r = api_->Get("/api/v1/datasets");
    EXPECT_EQ(r.status, 200) << r.body;
    return r.doc.is_object() ? r.doc["datasets"].size() : 0;
  }
  std::vector<std::vector<double>> Data(const std::string& id) {
    Reply r = api_->Get("/api/v1/datasets/" + id + "?format=csv");
    EXPECT_EQ(r.status, 200) << r.body;
    return Columns(r.body);
  }
  TempDir dir_;
  std::unique_ptr<Server> server_;
  std::unique_ptr<Api> api_;
  std::string mat_, csv_;
};

TEST_F(MatUploadTest, EmpsMatFileGivesTheDatasetOfItsCsv) {
  Reply c = api_->Post("/api/v1/datasets?name=emps-csv&unit=m", csv_, "text/csv");
  ASSERT_EQ(c.status, 201) << c.body;
  const double t0 = Now();
  Reply m = api_->Post("/api/v1/datasets?name=emps-mat&format=mat&t=t&u=qg&y=qm&unit=m", mat_,
                       "application/octet-stream");
  const double upload_s = Now() - t0;
  ASSERT_EQ(m.status, 201) << m.body;
  std::printf("[ MAT upload ] DATA_EMPS.mat (%zu bytes): %.1f ms\n", mat_.size(), upload_s * 1e3);
  EXPECT_EQ(m.header("Location"), "/api/v1/datasets/" + m.doc.value("id", ""));
  EXPECT_EQ(m.doc["name"], "emps-mat");
  EXPECT_EQ(m.doc["unit"], "m");
  EXPECT_EQ(m.doc["rows"], 24841);
  EXPECT_EQ(m.doc["columns"], c.doc["columns"]);
  EXPECT_NEAR(m.doc["dt"].get<double>(), c.doc["dt"].get<double>(), 1e-12);

  const auto from_csv = Data(c.doc["id"]);
  const auto from_mat = Data(m.doc["id"]);
  for (size_t col = 0; col < 3; ++col) {
    ASSERT_EQ(from_mat[col].size(), 24841u);
    ASSERT_EQ(from_csv[col].size(), 24841u);
    // The CSV prints at most 12 significant digits: equal to that.
    double worst = 0;
    for (size_t k = 0; k < 24841; ++k)
      worst = std::max(worst, std::fabs(from_mat[col][k] - from_csv[col][k]) /
                                  std::max(1e-6, std::fabs(from_csv[col][k])));
    EXPECT_LT(worst, 1e-10) << "column "
                            << "tuy"[col];
  }

  // The same file sent as application/x-matlab-data needs no format=; u and y in mm.
  Reply mm = api_->Post("/api/v1/datasets?t=t&u=qg&y=qm&unit=mm&u_unit=m&y_unit=m", mat_,
                        "application/x-matlab-data");
  ASSERT_EQ(mm.status, 201) << mm.body;
  EXPECT_EQ(mm.doc["unit"], "mm");
  const auto in_mm = Data(mm.doc["id"]);
  for (size_t k = 0; k < 24841; k += 997) {
    EXPECT_DOUBLE_EQ(in_mm[0][k], from_mat[0][k]);
    EXPECT_NEAR(in_mm[1][k], 1000 * from_mat[1][k], 1e-12);
    EXPECT_NEAR(in_mm[2][k], 1000 * from_mat[2][k], 1e-12);
  }
  EXPECT_EQ(DatasetCount(), 3u);
}

TEST_F(MatUploadTest, RefusalsNameTheVariableAndStoreNothing) {
  const size_t before = DatasetCount();
  Reply r = api_->Post("/api/v1/datasets?format=mat&t=t&u=qx&y=qm&unit=m", mat_,
                       "application/octet-stream");
  ASSERT_EQ(r.status, 400) << r.body;
  EXPECT_EQ(r.doc["error"]["code"], "invalid_dataset") << r.body;
  EXPECT_EQ(r.doc["error"]["field"], "u") << r.body;
  const std::string msg = r.doc["error"]["message"];
  EXPECT_NE(msg.find("no variable \"qx\""), std::string::npos) << msg;
  EXPECT_NE(msg.find("qg (double 24841x1)"), std::string::npos) << msg;

  // Not a MAT file at all.
  Reply n = api_->Post("/api/v1/datasets?format=mat&t=t&u=u&y=y", "t,u,y\n0,1,2\n",
                       "application/octet-stream");
  ASSERT_EQ(n.status, 400) << n.body;
  EXPECT_EQ(n.doc["error"]["code"], "invalid_dataset") << n.body;
  EXPECT_NE(n.body.find("not a MAT file"), std::string::npos) << n.body;

  // The query: t or dt is needed; an angle does not convert to a length; MAT parameters need
  // format=mat; octet-stream without format=mat is not guessed at.
  Reply t = api_->Post("/api/v1/datasets?format=mat&u=qg&y=qm", mat_, "application/x-matlab-data");
  ASSERT_EQ(t.status, 400) << t.body;
  EXPECT_EQ(t.doc["error"]["code"], "invalid_query") << t.body;
  EXPECT_EQ(t.doc["error"]["field"], "t") << t.body;
  Reply a = api_->Post("/api/v1/datasets?format=mat&t=t&u=qg&y=qm&unit=m&u_unit=deg", mat_,
                       "application/x-matlab-data");
  ASSERT_EQ(a.status, 400) << a.body;
  EXPECT_EQ(a.doc["error"]["field"], "u_unit") << a.body;
  Reply q = api_->Post("/api/v1/datasets?u=qg", "t,u,y\n0,1,2\n", "text/csv");
  ASSERT_EQ(q.status, 400) << q.body;
  EXPECT_EQ(q.doc["error"]["field"], "u") << q.body;
  Reply o = api_->Post("/api/v1/datasets", mat_, "application/octet-stream");
  EXPECT_EQ(o.status, 415) << o.body;
  Reply p = api_->Post("/api/v1/datasets?format=mat&t=t&u=qg%5B%3A%2C1%5D&y=qm", mat_,
                       "application/x-matlab-data");  // u=qg[:,1]
  ASSERT_EQ(p.status, 400) << p.body;
  EXPECT_EQ(p.doc["error"]["field"], "u") << p.body;
  EXPECT_NE(p.body.find("column 1 is out of range: qg (double 24841x1) has columns 0..0"),
            std::string::npos)
      << p.body;

  EXPECT_EQ(DatasetCount(), before);
}

}  // namespace
}  // namespace jltest
