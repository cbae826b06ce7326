// MAT-file uploads through the real server: the EMPS benchmark's own DATA_EMPS.mat gives the
// dataset its CSV gives, units convert on import, and refusals store nothing.
#include <gtest/gtest.h>

#include <dirent.h>

#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <map>
#include <sstream>
#include <thread>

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

// A MAT 5 file (uncompressed, little-endian) of one double column vector `name` of `n` samples
// 0, 1, 2...: the layout libmatio writes, made by hand so that the test needs no libmatio.
std::string Mat5Vector(const std::string& name, uint32_t n) {
  std::string out(116, ' ');
  std::memcpy(out.data(), "MATLAB 5.0 MAT-file, written by a jointlab test", 47);
  out.append(8, '\0');          // no subsystem data
  out.append("\x00\x01IM", 4);  // version 0x0100, little-endian
  const auto u32 = [&out](uint32_t v) { out.append(reinterpret_cast<const char*>(&v), 4); };
  const uint32_t name_bytes = static_cast<uint32_t>((name.size() + 7) / 8 * 8);
  u32(14);  // miMATRIX
  u32(16 + 16 + 8 + name_bytes + 8 + 8 * n);
  u32(6), u32(8), u32(6), u32(0);                   // array flags: miUINT32, mxDOUBLE_CLASS
  u32(5), u32(8), u32(n), u32(1);                   // dimensions: miINT32, n x 1
  u32(1), u32(static_cast<uint32_t>(name.size()));  // name: miINT8
  out.append(name);
  out.append(name_bytes - name.size(), '\0');
  u32(9), u32(8 * n);  // the real part: miDOUBLE
  for (uint32_t k = 0; k < n; ++k) {
    const double v = k;
    out.append(reinterpret_cast<const char*>(&v), 8);
  }
  return out;
}

// A MAT 5 file of the double column vectors `names`, `n` samples each (0, 1, 2, ...).
std::string Mat5Vectors(const std::vector<std::string>& names, uint32_t n) {
  std::string out = Mat5Vector(names.at(0), n);
  for (size_t i = 1; i < names.size(); ++i) out += Mat5Vector(names[i], n).substr(128);
  return out;
}

// A process's resident memory (VmRSS), bytes; -1 when it cannot be read.
long long ResidentBytes(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::stoll(line.substr(6)) * 1024;
  return -1;
}

// The child processes of `pid` that run `jointlab mat-import` (zombies included).
int MatImportChildren(pid_t pid) {
  int count = 0;
  DIR* d = ::opendir("/proc");
  if (!d) return -1;
  while (dirent* e = ::readdir(d)) {
    if (e->d_name[0] < '0' || e->d_name[0] > '9') continue;
    const std::string dir = std::string("/proc/") + e->d_name;
    std::ifstream stat(dir + "/stat");
    std::string all;
    std::getline(stat, all);
    const auto close = all.rfind(')');
    if (close == std::string::npos) continue;
    std::istringstream rest(all.substr(close + 2));
    char state = 0;
    long long ppid = 0;
    rest >> state >> ppid;
    if (ppid != pid) continue;
    std::ifstream cmd(dir + "/cmdline");
    std::string cmdline((std::istreambuf_iterator<char>(cmd)), std::istreambuf_iterator<char>());
    if (state == 'Z' || cmdline.find("mat-import") != std::string::npos) ++count;
  }
  ::closedir(d);
  return count;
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

TEST_F(MatUploadTest, ALargeMatFileIsNeverHeldByTheServer) {
  // Three vectors of 4 million samples (96 MB): the upload goes to a temporary file as it
  // arrives and the child reads it from there, so the server's peak grows by about the signals
  // it gets back and stores, not by the file on top of them.
  // (Under ThreadSanitizer, whose memory figures are not compared, a tenth of it: the import's
  // child runs about ten times slower there and has a deadline.)
  const uint32_t n = kThreadSanitizer ? 400000 : 4000000;
  const std::string file = Mat5Vectors({"t", "u", "y"}, n);
  const long before = PeakRssKb(server_->pid());
  Reply m = api_->Post("/api/v1/datasets?name=big&t=t&u=u&y=y", file, "application/x-matlab-data");
  ASSERT_EQ(m.status, 201) << m.body.substr(0, 400);
  EXPECT_EQ(m.doc["rows"], n);
  const long after = PeakRssKb(server_->pid());
  const long file_kb = static_cast<long>(file.size() / 1024);
  std::printf("# a %zu-byte MAT upload: server peak RSS %ld kB -> %ld kB\n", file.size(), before,
              after);
  if (!kThreadSanitizer) {
    EXPECT_LT(after - before, 3 * file_kb) << before << " kB -> " << after << " kB";
  }
  // A file refused by its query before any of it is read (past the 64 MiB a lingering close
  // reads, a client still sending would see the connection reset): nothing stored.
  Reply bad = api_->Post("/api/v1/datasets?t=t&u=u&y=y&u_unit=furlong",
                         Mat5Vectors({"t", "u", "y"}, 1000), "application/x-matlab-data");
  EXPECT_EQ(bad.status, 400) << bad.body;
  EXPECT_EQ(bad.doc["error"]["field"], "u_unit") << bad.body;
  EXPECT_EQ(DatasetCount(), 1u);
  EXPECT_EQ(api_->Get("/healthz").status, 200);
}

TEST_F(MatUploadTest, KeptSignalsAreStoredBesideUAndYAsTheyAre) {
  // EMPS's motor force command vir kept beside qg and qm, in its own unit (no conversion), its
  // column named by its path; the signals route lists it.
  Reply m = api_->Post(
      "/api/v1/datasets?name=emps-vir&format=mat&t=t&u=qg&y=qm&unit=mm&u_unit=m&"
      "y_unit=m&keep=vir",
      mat_, "application/x-matlab-data");
  ASSERT_EQ(m.status, 201) << m.body;
  EXPECT_EQ(m.doc["columns"], (json{"t", "u", "y", "vir"})) << m.body;
  Reply csv = api_->Get("/api/v1/datasets/" + m.doc.value("id", "") + "?format=csv");
  ASSERT_EQ(csv.status, 200);
  EXPECT_EQ(csv.body.substr(0, csv.body.find('\n')), "t,u,y,vir");
  Reply plain = api_->Post("/api/v1/datasets?format=mat&t=t&u=qg&y=qm&unit=m&keep=vir,qg", mat_,
                           "application/x-matlab-data");
  ASSERT_EQ(plain.status, 201) << plain.body;
  EXPECT_EQ(plain.doc["columns"], (json{"t", "u", "y", "vir", "qg"}));
  // qg kept as stored equals u (both in m there): row by row in the CSV.
  Reply both = api_->Get("/api/v1/datasets/" + plain.doc.value("id", "") + "?format=csv");
  ASSERT_EQ(both.status, 200);
  std::istringstream in(both.body);
  std::string line;
  std::getline(in, line);
  for (int row = 0; row < 100 && std::getline(in, line); ++row) {
    std::vector<std::string> cells;
    std::istringstream ss(line);
    for (std::string cell; std::getline(ss, cell, ',');) cells.push_back(cell);
    ASSERT_EQ(cells.size(), 5u) << line;
    EXPECT_EQ(cells[1], cells[4]) << line;
  }
  Reply sig = api_->Get("/api/v1/datasets/" + m.doc.value("id", "") + "/signals");
  ASSERT_EQ(sig.status, 200) << sig.body;
  EXPECT_NE(sig.body.find("\"vir\""), std::string::npos) << sig.body;

  const size_t before = DatasetCount();
  // Refused, nothing stored: a missing variable names keep and lists the file; a kept name
  // that collides with t, u or y; keep on a CSV upload.
  Reply miss = api_->Post("/api/v1/datasets?format=mat&t=t&u=qg&y=qm&keep=force", mat_,
                          "application/x-matlab-data");
  ASSERT_EQ(miss.status, 400) << miss.body;
  EXPECT_EQ(miss.doc["error"]["field"], "keep") << miss.body;
  const std::string why = miss.doc["error"].value("message", "");
  EXPECT_NE(why.find("no variable \"force\""), std::string::npos) << why;
  EXPECT_NE(why.find("vir (double 24841x1)"), std::string::npos) << why;
  Reply taken = api_->Post("/api/v1/datasets?format=mat&t=t&u=qg&y=qm&keep=vir,t", mat_,
                           "application/x-matlab-data");
  ASSERT_EQ(taken.status, 400) << taken.body;
  EXPECT_EQ(taken.doc["error"]["field"], "keep") << taken.body;
  EXPECT_NE(taken.body.find("is taken"), std::string::npos) << taken.body;
  Reply on_csv = api_->Post("/api/v1/datasets?keep=vir", csv_, "text/csv");
  ASSERT_EQ(on_csv.status, 400) << on_csv.body;
  EXPECT_EQ(on_csv.doc["error"]["field"], "keep") << on_csv.body;
  EXPECT_EQ(DatasetCount(), before);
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

// The listing a user picks t, u and y from: every variable with its class and shape, nothing
// stored; what it lists uploads as listed; refusals as an upload's, a 415 for another type.
TEST_F(MatUploadTest, ListingNamesEveryVariableAndStoresNothing) {
  const size_t before = DatasetCount();
  Reply l = api_->Post("/api/v1/datasets/mat-variables", mat_, "application/x-matlab-data");
  ASSERT_EQ(l.status, 200) << l.body;
  EXPECT_EQ(l.doc["format"], "MAT 5");
  EXPECT_EQ(l.doc["total"], 7);
  EXPECT_EQ(l.doc["truncated"], false);
  std::map<std::string, nlohmann::json> by_path;
  for (const auto& v : l.doc["variables"]) by_path[v["path"]] = v;
  ASSERT_EQ(by_path.size(), 7u) << l.body;
  for (const char* name : {"t", "qg", "qm", "vir"}) {
    ASSERT_TRUE(by_path.count(name)) << name;
    EXPECT_EQ(by_path[name]["class"], "double");
    EXPECT_EQ(by_path[name]["shape"], nlohmann::json::array({24841, 1}));
    EXPECT_EQ(by_path[name]["numeric"], true);
  }
  EXPECT_EQ(by_path["kp"]["shape"], nlohmann::json::array({1, 1}));
  EXPECT_EQ(DatasetCount(), before);
  Reply up = api_->Post("/api/v1/datasets?format=mat&t=t&u=qg&y=qm&unit=m", mat_,
                        "application/x-matlab-data");
  EXPECT_EQ(up.status, 201) << up.body;

  Reply n =
      api_->Post("/api/v1/datasets/mat-variables", "t,u,y\n0,1,2\n", "application/octet-stream");
  ASSERT_EQ(n.status, 400) << n.body;
  EXPECT_EQ(n.doc["error"]["code"], "invalid_dataset") << n.body;
  EXPECT_NE(n.body.find("not a MAT file"), std::string::npos) << n.body;
  Reply cut = api_->Post("/api/v1/datasets/mat-variables", mat_.substr(0, mat_.size() / 2),
                         "application/octet-stream");
  EXPECT_EQ(cut.status, 400) << cut.body;
  Reply csv = api_->Post("/api/v1/datasets/mat-variables", csv_, "text/csv");
  EXPECT_EQ(csv.status, 415) << csv.body;
  EXPECT_EQ(DatasetCount(), before + 1);
}

// Each import runs in a child process with an address-space limit: a file that needs more than
// the limit is refused (400, "memory"), the server's own memory does not grow with it, and the
// server goes on serving. A hidden option sets the child's limit low: a 40 MB vector needs more
// than 64 MiB to read, a small one does not.
TEST(MatUploadLimits, HostileMatFileThatNeedsTooMuchMemoryIsRefused) {
#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
  GTEST_SKIP() << "the sanitizers' shadow memory rules out an address-space limit";
#endif
  TempDir dir;
  auto server = Server::Start(dir.path(), ServerOptions{0, {"--mat-import-memory-mb", "64"}});
  ASSERT_TRUE(server) << "the server did not start";
  Api api(server->port());
  const std::string small = Mat5Vector("x", 1000);
  Reply ok =
      api.Post("/api/v1/datasets?format=mat&dt=0.001&u=x&y=x", small, "application/octet-stream");
  ASSERT_EQ(ok.status, 201) << ok.body;
  EXPECT_EQ(ok.doc["rows"], 1000);

  const std::string big = Mat5Vector("x", 5'000'000);  // 40 MB
  const long long before = ResidentBytes(server->pid());
  std::atomic<long long> peak{before};
  std::atomic<bool> done{false};
  std::thread sampler([&] {  // the server's resident memory while the imports run
    while (!done) {
      peak = std::max(peak.load(), ResidentBytes(server->pid()));
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  });
  for (int i = 0; i < 3; ++i) {
    Reply r =
        api.Post("/api/v1/datasets?format=mat&dt=0.001&u=x&y=x", big, "application/octet-stream");
    ASSERT_EQ(r.status, 400) << r.body;
    EXPECT_EQ(r.doc["error"]["code"], "invalid_dataset") << r.body;
    const std::string msg = r.doc["error"]["message"];
    EXPECT_NE(msg.find("within the limits"), std::string::npos) << msg;
    EXPECT_NE(msg.find("memory"), std::string::npos) << msg;
  }
  done = true;
  sampler.join();
  std::printf(
      "[ MAT limits ] server RSS %.1f MB before, %.1f MB at most after 3 refused 40 MB "
      "files\n",
      static_cast<double>(before) / 1e6, static_cast<double>(peak.load()) / 1e6);
  ASSERT_GT(before, 0);
  EXPECT_LT(peak - before, 300LL << 20);
  EXPECT_EQ(api.Get("/healthz").status, 200);
  Reply list = api.Get("/api/v1/datasets");
  ASSERT_EQ(list.status, 200) << list.body;
  EXPECT_EQ(list.doc["datasets"].size(), 1u);
  EXPECT_EQ(MatImportChildren(server->pid()), 0);
}

// A child past its wall-clock deadline is killed and reaped; the upload is refused (400, "time")
// and the server goes on serving. The test-only variable makes the child sleep; a hidden option
// sets the deadline to 1 s.
TEST(MatUploadLimits, ImportPastItsDeadlineIsKilled) {
  TempDir dir;
  ServerOptions o{0, {"--mat-import-seconds", "1"}};
  o.env = {"JOINTLAB_TEST_MAT_IMPORT_SLEEP=60"};
  auto server = Server::Start(dir.path(), o);
  ASSERT_TRUE(server) << "the server did not start";
  Api api(server->port());
  const std::string mat =
      ReadBytes(std::string(JOINTLAB_SOURCE_DIR) + "/tests/data/emps/DATA_EMPS.mat");
  Reply r =
      api.Post("/api/v1/datasets?format=mat&t=t&u=qg&y=qm&unit=m", mat, "application/octet-stream");
  ASSERT_EQ(r.status, 400) << r.body;
  EXPECT_EQ(r.doc["error"]["code"], "invalid_dataset") << r.body;
  const std::string msg = r.doc["error"]["message"];
  EXPECT_NE(msg.find("within the limits"), std::string::npos) << msg;
  EXPECT_NE(msg.find("time"), std::string::npos) << msg;
  EXPECT_EQ(api.Get("/healthz").status, 200);
  Reply list = api.Get("/api/v1/datasets");
  ASSERT_EQ(list.status, 200) << list.body;
  EXPECT_EQ(list.doc["datasets"].size(), 0u);
  EXPECT_EQ(MatImportChildren(server->pid()), 0);
}

// At most two imports run at once: a third gets 503 with Retry-After at once instead of waiting.
TEST(MatUploadLimits, ImportsBeyondTheLimitGet503) {
  TempDir dir;
  ServerOptions o{0, {"--mat-import-seconds", "5"}};
  o.env = {"JOINTLAB_TEST_MAT_IMPORT_SLEEP=60"};
  auto server = Server::Start(dir.path(), o);
  ASSERT_TRUE(server) << "the server did not start";
  const std::string mat =
      ReadBytes(std::string(JOINTLAB_SOURCE_DIR) + "/tests/data/emps/DATA_EMPS.mat");
  const std::string path = "/api/v1/datasets?format=mat&t=t&u=qg&y=qm&unit=m";
  std::vector<int> statuses(2, 0);
  std::vector<std::thread> slow;
  for (int i = 0; i < 2; ++i)
    slow.emplace_back([&, i] {
      Api api(server->port());
      statuses[static_cast<size_t>(i)] = api.Post(path, mat, "application/octet-stream").status;
    });
  // Both imports hold their slots while their processes live.
  const bool both = WaitFor([&] { return MatImportChildren(server->pid()) == 2; }, 30);
  Api api(server->port());
  Reply third = api.Post(path, mat, "application/octet-stream");
  for (std::thread& t : slow) t.join();
  ASSERT_TRUE(both) << "two imports did not start";
  EXPECT_EQ(third.status, 503) << third.body;
  EXPECT_EQ(third.header("Retry-After"), "1");
  EXPECT_EQ(third.doc["error"]["code"], "unavailable") << third.body;
  EXPECT_EQ(statuses, (std::vector<int>{400, 400}));
  EXPECT_EQ(api.Get("/healthz").status, 200);
  EXPECT_EQ(MatImportChildren(server->pid()), 0);
}

}  // namespace
}  // namespace jltest
