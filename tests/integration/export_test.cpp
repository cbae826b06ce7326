// GET /api/v1/models/{id}/export through the real server: the paper experiment's controller as
// ONNX and as a tar of C files (compiled with gcc -std=c99 -Wall -Wextra -Werror), the RKNN as
// a twin; the download names; `jointlab export ID --server` writes the same bytes; every
// refusal names its query parameter and nothing else changes.
#include <sys/wait.h>

#include <cstdlib>

#include "server_harness.h"

namespace jltest {
namespace {

int Sh(const std::string& cmd) {
  const int st = std::system(cmd.c_str());
  return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

std::string ReadAll(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

class ExportTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new TempDir();
    server_ = Server::Start(dir_->path(), ServerOptions{1, {}}).release();
    ASSERT_TRUE(server_) << "the server did not start";
    Api api(server_->port());
    const std::string id = api.SubmitOk({{"type", "experiment"}, {"name", "deploy"}});
    const json done = api.WaitDone(id, 600);
    ASSERT_EQ(done.value("status", ""), "succeeded") << done.dump();
    job_ = new std::string(id);
    const Reply ms = api.Get("/api/v1/jobs/" + id + "/models");
    ASSERT_EQ(ms.status, 200) << ms.body;
    for (const json& m : ms.doc["models"])
      (*models_)[m["kind"].get<std::string>()] = m["id"].get<std::string>();
  }
  static void TearDownTestSuite() {
    delete server_;
    delete dir_;
    delete job_;
  }
  void SetUp() override { api_ = std::make_unique<Api>(server_->port()); }
  static std::string Model(const std::string& kind) { return (*models_)[kind]; }
  std::string Path(const std::string& n) const { return dir_->path() + "/" + n; }

  static TempDir* dir_;
  static Server* server_;
  static std::string* job_;
  static std::map<std::string, std::string>* models_;
  std::unique_ptr<Api> api_;
};
TempDir* ExportTest::dir_ = nullptr;
Server* ExportTest::server_ = nullptr;
std::string* ExportTest::job_ = nullptr;
std::map<std::string, std::string>* ExportTest::models_ = new std::map<std::string, std::string>;

TEST_F(ExportTest, TheControllerDownloadsAsOnnxAndAsTheCliWritesIt) {
  const std::string c = Model("controller");
  ASSERT_FALSE(c.empty());
  Reply r = api_->Get("/api/v1/models/" + c + "/export");
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(r.header("Content-Type"), "application/onnx");
  EXPECT_EQ(r.header("Content-Disposition"), "attachment; filename=\"controller-" + c + ".onnx\"");
  EXPECT_GT(r.body.size(), 4000u);
  // The job id and the loop period (1 ms, stride 2) are in the graph's metadata.
  EXPECT_NE(r.body.find(*job_), std::string::npos);
  const std::string out = Path("cli");
  ASSERT_EQ(Sh(std::string(JOINTLAB_BINARY) + " export " + c + " --server http://127.0.0.1:" +
               std::to_string(server_->port()) + " --out " + out + " > /dev/null"),
            0);
  EXPECT_EQ(ReadAll(out + "/controller.onnx"), r.body);
  Reply f = api_->Get("/api/v1/models/" + c + "/export?precision=float");
  ASSERT_EQ(f.status, 200);
  EXPECT_EQ(f.header("Content-Disposition"),
            "attachment; filename=\"controller-" + c + "-float.onnx\"");
  EXPECT_LT(f.body.size(), r.body.size());  // float32 weights
}

TEST_F(ExportTest, TheCComesAsATarThatCompilesWithWerror) {
  const std::string c = Model("controller");
  Reply r = api_->Get("/api/v1/models/" + c + "/export?format=c&precision=double");
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(r.header("Content-Type"), "application/x-tar");
  EXPECT_EQ(r.header("Content-Disposition"),
            "attachment; filename=\"controller-" + c + "-c-double.tar\"");
  const std::string dir = Path("tar");
  std::filesystem::create_directories(dir);
  std::ofstream(dir + "/c.tar", std::ios::binary) << r.body;
  ASSERT_EQ(Sh("tar -xf " + dir + "/c.tar -C " + dir), 0);
  ASSERT_EQ(Sh("gcc -std=c99 -Wall -Wextra -Werror -O2 -c " + dir + "/controller.c -o " + dir +
               "/controller.o"),
            0);
  Reply one = api_->Get("/api/v1/models/" + c + "/export?format=c&file=controller.c");
  ASSERT_EQ(one.status, 200);
  EXPECT_EQ(one.header("Content-Type"), "text/x-c");
  EXPECT_EQ(one.body, ReadAll(dir + "/controller.c"));
  EXPECT_NE(one.body.find("job " + *job_), std::string::npos);
  Reply h = api_->Get("/api/v1/models/" + c + "/export?format=c&file=controller.h");
  EXPECT_NE(h.body.find("#define CONTROLLER_STRIDE 2"), std::string::npos);
  EXPECT_NE(h.body.find("#define CONTROLLER_PERIOD_S 0.001"), std::string::npos);
  // Under a prefix of its own: axis1.h and axis1.c in axis1-ID-c-double.tar.
  Reply p = api_->Get("/api/v1/models/" + c + "/export?format=c&prefix=axis1");
  ASSERT_EQ(p.status, 200) << p.body;
  EXPECT_EQ(p.header("Content-Disposition"),
            "attachment; filename=\"axis1-" + c + "-c-double.tar\"");
  EXPECT_NE(p.body.find("axis1_step"), std::string::npos);
  // At 0.5 ms the same controller reads every 4th sample.
  h = api_->Get("/api/v1/models/" + c + "/export?format=c&file=controller.h&period=0.0005");
  EXPECT_NE(h.body.find("#define CONTROLLER_STRIDE 4"), std::string::npos);
}

TEST_F(ExportTest, TheLinearModelComesAsACTwinThatCompilesWithWerror) {
  const std::string m = Model("linear_rknn");
  ASSERT_FALSE(m.empty());
  Reply r = api_->Get("/api/v1/models/" + m + "/export?format=c");
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(r.header("Content-Disposition"),
            "attachment; filename=\"model-" + m + "-c-double.tar\"");
  const std::string dir = Path("lintar");
  std::filesystem::create_directories(dir);
  std::ofstream(dir + "/c.tar", std::ios::binary) << r.body;
  ASSERT_EQ(Sh("tar -xf " + dir + "/c.tar -C " + dir), 0);
  ASSERT_EQ(
      Sh("gcc -std=c99 -Wall -Wextra -Werror -O2 -c " + dir + "/model.c -o " + dir + "/model.o"),
      0);
  const std::string h = ReadAll(dir + "/model.h");
  EXPECT_NE(h.find("model_state"), std::string::npos);
  EXPECT_NE(h.find("#define MODEL_LEAD "), std::string::npos);
  EXPECT_NE(h.find("Signals in rad"), std::string::npos);
  // The CLI writes the same two files from the stored model.
  const std::string out = Path("lincli");
  ASSERT_EQ(Sh(std::string(JOINTLAB_BINARY) + " export " + m +
               " --format c --server http://127.0.0.1:" + std::to_string(server_->port()) +
               " --out " + out + " > /dev/null"),
            0);
  EXPECT_EQ(ReadAll(out + "/model.h"), h);
  EXPECT_EQ(ReadAll(out + "/model.c"), ReadAll(dir + "/model.c"));
  // As ONNX: the twin's step and its state after the lead, in a tar.
  Reply o = api_->Get("/api/v1/models/" + m + "/export");
  ASSERT_EQ(o.status, 200) << o.body;
  EXPECT_EQ(o.header("Content-Disposition"),
            "attachment; filename=\"model-" + m + "-onnx-double.tar\"");
  Reply init = api_->Get("/api/v1/models/" + m + "/export?file=model_init.onnx");
  ASSERT_EQ(init.status, 200);
  EXPECT_EQ(init.header("Content-Type"), "application/onnx");
  EXPECT_NE(init.body.find("jointlab.lead"), std::string::npos);
}

TEST_F(ExportTest, TheRknnComesAsATwin) {
  const std::string m = Model("rknn");
  Reply r = api_->Get("/api/v1/models/" + m + "/export");
  ASSERT_EQ(r.status, 200) << r.body;
  EXPECT_EQ(r.header("Content-Disposition"),
            "attachment; filename=\"model-" + m + "-onnx-double.tar\"");
  const std::string dir = Path("twin");
  std::filesystem::create_directories(dir);
  std::ofstream(dir + "/m.tar", std::ios::binary) << r.body;
  ASSERT_EQ(Sh("tar -xf " + dir + "/m.tar -C " + dir), 0);
  EXPECT_TRUE(std::filesystem::exists(dir + "/model.onnx"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/model_init.onnx"));
  Reply c = api_->Get("/api/v1/models/" + m + "/export?format=c&precision=float&file=model.c");
  ASSERT_EQ(c.status, 200);
  EXPECT_NE(c.body.find("model_step"), std::string::npos);
}

TEST_F(ExportTest, RefusalsNameTheirParameter) {
  const std::string c = Model("controller");
  auto field = [&](const std::string& q, int status) {
    Reply r = api_->Get("/api/v1/models/" + c + "/export?" + q);
    EXPECT_EQ(r.status, status) << q << ": " << r.body;
    return r.doc.is_object() ? r.doc["error"].value("field", "") : "";
  };
  EXPECT_EQ(field("format=tflite", 400), "format");
  EXPECT_EQ(field("precision=half", 400), "precision");
  EXPECT_EQ(field("period=0.0003", 400), "period");
  EXPECT_EQ(field("period=-1", 400), "period");
  EXPECT_EQ(field("period=1ms", 400), "period");
  EXPECT_EQ(field("file=model.c", 400), "file");
  EXPECT_EQ(field("format=c&prefix=Axis1", 400), "prefix");
  EXPECT_EQ(field("prefix=axis1", 400), "prefix");  // ONNX has no prefix
  // The linear + neural model exports at its own step only.
  Reply lin = api_->Get("/api/v1/models/" + Model("linear_rknn") + "/export?period=0.0005");
  EXPECT_EQ(lin.status, 400) << lin.body;
  EXPECT_EQ(lin.doc["error"].value("field", ""), "period");
  EXPECT_EQ(api_->Get("/api/v1/models/" + Model("rknn") + "/export?period=0.001").status, 400);
  EXPECT_EQ(api_->Get("/api/v1/models/0000000000000000000000000a/export").status, 404);
  EXPECT_EQ(api_->Get("/api/v1/models/" + c).status, 200);  // the model itself is untouched
}

}  // namespace
}  // namespace jltest
