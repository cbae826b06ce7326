// The CI outputs through the real server: `jointlab submit` and its exit codes, the JUnit report
// (parsed by Debian's python3-junitparser), the badge, GET /metrics (checked by Debian's
// promtool), the server-sent event stream, and the plots with their caching headers.
#include <sys/wait.h>

#include <algorithm>
#include <cstdlib>
#include <set>

#include "server_harness.h"

namespace jltest {
namespace {

/// Runs a shell command; returns its exit status, stdout and stderr.
struct Outcome {
  int status = -1;
  std::string out, err;
};

std::string ReadFile(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

Outcome Shell(const std::string& cmd, const std::string& dir) {
  Outcome r;
  const std::string out = dir + "/cmd.out", err = dir + "/cmd.err";
  const int rc = std::system((cmd + " > " + out + " 2> " + err + " < /dev/null").c_str());
  r.status = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
  r.out = ReadFile(out);
  r.err = ReadFile(err);
  return r;
}

void WriteFile(const std::string& path, const std::string& text) {
  std::ofstream(path, std::ios::binary) << text;
}

class CiTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = Server::Start(dir_.path(), ServerOptions{2, {}});
    ASSERT_TRUE(server_) << "the server did not start";
    api_ = std::make_unique<Api>(server_->port());
  }

  // `jointlab submit` of `spec`, with more arguments.
  Outcome Submit(const json& spec, const std::string& more) {
    const std::string path = dir_.path() + "/spec.json";
    WriteFile(path, spec.dump());
    return Shell(std::string(JOINTLAB_BINARY) + " submit --server " + server_->base() + " " + path +
                     " " + more,
                 dir_.path());
  }

  // tests, failures, errors of a JUnit file, as python3-junitparser reads them.
  std::string JunitCounts(const std::string& file) {
    const Outcome r = Shell(
        "/usr/bin/python3 -c \"import sys; from junitparser import JUnitXml\n"
        "x = JUnitXml.fromfile(sys.argv[1])\n"
        "t = f = e = 0\n"
        "for s in x:\n"
        "    for c in s:\n"
        "        t += 1\n"
        "        f += sum(1 for r in c.result if r._tag == 'failure')\n"
        "        e += sum(1 for r in c.result if r._tag == 'error')\n"
        "print(t, f, e, x.tests, x.failures, x.errors)\" " +
            file,
        dir_.path());
    EXPECT_EQ(r.status, 0) << r.err;
    std::string s = r.out;
    while (!s.empty() && s.back() == '\n') s.pop_back();
    return s;
  }

  // A dataset of four samples: identifying it fails at run time (too short).
  // A record long enough to be accepted, all zeros: the job fails when it runs (nothing to fit).
  std::string TinyDataset() {
    std::string csv = "t,u,y\n";
    for (int k = 0; k < 100; ++k) csv += std::to_string(k * 0.002) + ",0,0\n";
    Reply d = api_->Post("/api/v1/datasets?name=tiny", csv, "text/csv");
    EXPECT_EQ(d.status, 201) << d.body;
    return d.doc.value("id", "");
  }

  TempDir dir_;
  std::unique_ptr<Server> server_;
  std::unique_ptr<Api> api_;
};

json WithThresholds(json spec, const json& t) {
  spec["thresholds"] = t;
  return spec;
}

TEST_F(CiTest, GcKeepsTheNewestJobsAndWhatTheyReferTo) {
  // identify (oldest) -> train_controller through its model -> three fast simulations.
  const std::string ident = api_->SubmitOk(SmallIdentify(5, "gc identify"));
  const json idone = api_->WaitDone(ident);
  ASSERT_EQ(idone["status"], "succeeded") << idone.dump().substr(0, 1000);
  const std::string train = api_->SubmitOk({{"type", "train_controller"},
                                            {"model", idone["models"][0]["id"]},
                                            {"controller", {{"iterations", 2}}}});
  ASSERT_EQ(api_->WaitDone(train)["status"], "succeeded");
  std::vector<std::string> fast;
  for (int i = 0; i < 3; ++i) {
    fast.push_back(api_->SubmitOk(FastSpec("gc fast")));
    ASSERT_EQ(api_->WaitDone(fast.back())["status"], "succeeded");
  }
  const std::string gc = std::string(JOINTLAB_BINARY) + " gc --server " + server_->base();
  // Usage errors exit 2 and delete nothing.
  EXPECT_EQ(Shell(gc, dir_.path()).status, 2);
  EXPECT_EQ(Shell(gc + " --before 2026-13-01", dir_.path()).status, 2);
  EXPECT_EQ(Shell(gc + " --keep -1", dir_.path()).status, 2);
  // A dry run names the candidates.
  Outcome r = Shell(gc + " --keep 3 --dry-run", dir_.path());
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.out.find("would delete " + train), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("would delete " + ident), std::string::npos) << r.out;
  EXPECT_EQ(api_->Get("/api/v1/jobs/" + ident).status, 200);
  // Keeping 4: the identification is a candidate, but the kept training refers to its model.
  r = Shell(gc + " --keep 4", dir_.path());
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.out.find("kept " + ident), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("deleted 0 of 5 jobs, kept 1"), std::string::npos) << r.out;
  EXPECT_EQ(api_->Get("/api/v1/jobs/" + ident).status, 200);
  // Keeping 1: the training goes first, then what it referred to.
  r = Shell(gc + " --keep 1", dir_.path());
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.out.find("deleted 4 of 5 jobs, kept 0"), std::string::npos) << r.out;
  for (const std::string& id : {ident, train, fast[0], fast[1]})
    EXPECT_EQ(api_->Get("/api/v1/jobs/" + id).status, 404) << id;
  EXPECT_EQ(api_->Get("/api/v1/jobs/" + fast[2]).status, 200);
  // Before a date long past: nothing to delete.
  r = Shell(gc + " --before 2000-01-01", dir_.path());
  EXPECT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.out.find("deleted 0 of 1 jobs"), std::string::npos) << r.out;
  // A server that is not there: exit 2.
  EXPECT_EQ(
      Shell(std::string(JOINTLAB_BINARY) + " gc --server http://127.0.0.1:1 --keep 0", dir_.path())
          .status,
      2);
}

TEST_F(CiTest, SubmitPassesAndWritesJunit) {
  const std::string junit = dir_.path() + "/pass.xml";
  const Outcome r = Submit(WithThresholds(FastSpec("ci pass"), {{"tracking_max_error_deg", 0.2},
                                                                {"tracking_rmse_deg", 1.0}}),
                           "--wait --junit " + junit);
  EXPECT_EQ(r.status, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("succeeded"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("tracking_max_error_deg"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("threshold tracking_rmse_deg <= 1 deg: passed"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("result: " + server_->base() + "/api/v1/jobs/"), std::string::npos);
  // stdout is a file, not a terminal: no progress lines.
  EXPECT_EQ(r.out.find('\r'), std::string::npos);
  EXPECT_EQ(r.out.find("iteration"), std::string::npos);
  EXPECT_EQ(JunitCounts(junit), "2 0 0 2 0 0");
  const std::string x = ReadFile(junit);
  EXPECT_NE(x.find("name=\"tracking_max_error_deg &lt;= 0.2\""), std::string::npos) << x;
  EXPECT_NE(x.find("<property name=\"value\""), std::string::npos);
}

TEST_F(CiTest, SubmitExitsOneWhenAThresholdIsMissed) {
  const std::string junit = dir_.path() + "/miss.xml";
  const Outcome r = Submit(WithThresholds(FastSpec("ci miss"), {{"tracking_max_error_deg", 0.01},
                                                                {"tracking_rmse_deg", 1.0}}),
                           "--wait --junit " + junit);
  EXPECT_EQ(r.status, 1) << r.out << r.err;
  EXPECT_NE(r.out.find("MISSED"), std::string::npos) << r.out;
  EXPECT_EQ(JunitCounts(junit), "2 1 0 2 1 0");
  EXPECT_NE(ReadFile(junit).find("is above the limit"), std::string::npos);
}

TEST_F(CiTest, SubmitExitsThreeWhenTheJobFails) {
  const std::string junit = dir_.path() + "/failed.xml";
  json spec = {{"type", "identify"},
               {"name", "ci failing"},
               {"data", {{"kind", "dataset"}, {"id", TinyDataset()}}},
               {"thresholds", {{"rknn_accuracy", 0.9}}}};
  const Outcome r = Submit(spec, "--wait --junit " + junit);
  EXPECT_EQ(r.status, 3) << r.out << r.err;
  EXPECT_NE(r.out.find("failed"), std::string::npos) << r.out;
  EXPECT_EQ(JunitCounts(junit), "1 0 1 1 0 1");
  // Without thresholds the job itself is the one test case.
  spec.erase("thresholds");
  const Outcome again = Submit(spec, "--junit " + junit);
  EXPECT_EQ(again.status, 3);
  EXPECT_EQ(JunitCounts(junit), "1 0 1 1 0 1");
}

TEST_F(CiTest, SubmitExitsTwoOnABadSpecOrNoServer) {
  const Outcome bad = Submit({{"type", "identify"}, {"rknn", {{"hidden", {{"f", 0}}}}}}, "--wait");
  EXPECT_EQ(bad.status, 2);
  EXPECT_NE(bad.err.find("rknn.hidden.f"), std::string::npos) << bad.err;
  EXPECT_NE(bad.err.find("400 invalid_spec"), std::string::npos) << bad.err;
  EXPECT_EQ(api_->AllJobIds().size(), 0u) << "nothing queued";

  WriteFile(dir_.path() + "/ok.json", FastSpec().dump());
  const Outcome unreachable =
      Shell(std::string(JOINTLAB_BINARY) + " submit --server http://127.0.0.1:1 " + dir_.path() +
                "/ok.json --wait",
            dir_.path());
  EXPECT_EQ(unreachable.status, 2);
  EXPECT_NE(unreachable.err.find("cannot reach"), std::string::npos) << unreachable.err;

  const Outcome usage =
      Shell(std::string(JOINTLAB_BINARY) + " submit " + dir_.path() + "/ok.json", dir_.path());
  EXPECT_EQ(usage.status, 2);
  EXPECT_NE(usage.err.find("--server"), std::string::npos);
  const Outcome unknown = Shell(std::string(JOINTLAB_BINARY) + " submit --server " +
                                    server_->base() + " --frobnicate " + dir_.path() + "/ok.json",
                                dir_.path());
  EXPECT_EQ(unknown.status, 2);
  const Outcome missing = Shell(std::string(JOINTLAB_BINARY) + " submit --server " +
                                    server_->base() + " " + dir_.path() + "/nope.json",
                                dir_.path());
  EXPECT_EQ(missing.status, 2);

  // Without --wait: queued, exit 0, the job's URL printed.
  const Outcome queued = Submit(FastSpec("no wait"), "");
  EXPECT_EQ(queued.status, 0) << queued.err;
  EXPECT_NE(queued.out.find("queued job "), std::string::npos);
}

TEST_F(CiTest, JunitOfAnUnfinishedJobIsAConflictAndBadgesAreSvg) {
  const std::string id = api_->SubmitOk(LongIdentify("ci long"));
  api_->WaitRunning(id);
  Reply x = api_->Get("/api/v1/jobs/" + id + "/junit.xml");
  EXPECT_EQ(x.status, 409);
  EXPECT_EQ(x.doc["error"]["code"], "conflict");
  Reply b = api_->Get("/api/v1/jobs/" + id + "/badge.svg");
  EXPECT_EQ(b.status, 200);
  EXPECT_EQ(b.header("Content-Type").rfind("image/svg+xml", 0), 0u);
  EXPECT_NE(b.body.find(">running</text>"), std::string::npos) << b.body;
  ASSERT_EQ(api_->Post("/api/v1/jobs/" + id + "/cancel", "").status, 202);
  api_->WaitDone(id);

  const std::string done = api_->SubmitOk(WithThresholds(FastSpec(), {{"tracking_rmse_deg", 1}}));
  ASSERT_EQ(api_->WaitDone(done)["status"], "succeeded");
  Reply m = api_->Get("/api/v1/jobs/" + done + "/badge.svg?metric=tracking_rmse_deg");
  EXPECT_EQ(m.status, 200);
  EXPECT_NE(m.body.find("tracking_rmse_deg"), std::string::npos);
  EXPECT_NE(m.body.find(" deg"), std::string::npos) << m.body;
  EXPECT_NE(m.body.find("#2e8540"), std::string::npos) << "green: its threshold holds";
  EXPECT_EQ(api_->Get("/api/v1/jobs/" + done + "/badge.svg?metric=No-Such").status, 400);
}

TEST_F(CiTest, MetricsPassPromtool) {
  const std::string a = api_->SubmitOk(FastSpec("m1"));
  const std::string b = api_->SubmitOk(SmallIdentify(5, "m2"));
  api_->WaitDone(a);
  api_->WaitDone(b);
  api_->Get("/api/v1/jobs/nope");
  Reply m = api_->Get("/metrics");
  ASSERT_EQ(m.status, 200);
  EXPECT_EQ(m.header("Content-Type").rfind("text/plain; version=0.0.4", 0), 0u);
  const std::string file = dir_.path() + "/metrics.txt";
  WriteFile(file, m.body);
  const Outcome check = Shell("promtool check metrics < " + file, dir_.path());
  EXPECT_EQ(check.status, 0) << check.out << check.err << m.body;
  EXPECT_EQ(check.out + check.err, "") << "promtool's lint has findings";
  EXPECT_NE(m.body.find("jointlab_jobs{status=\"succeeded\",type=\"simulate\"} 1\n"),
            std::string::npos)
      << m.body;
  EXPECT_NE(m.body.find("jointlab_jobs{status=\"succeeded\",type=\"identify\"} 1\n"),
            std::string::npos);
  EXPECT_NE(m.body.find("jointlab_queue_depth 0\n"), std::string::npos);
  EXPECT_NE(m.body.find("jointlab_workers{state=\"idle\"} 2\n"), std::string::npos) << m.body;
  EXPECT_NE(m.body.find("jointlab_job_duration_seconds_count{type=\"simulate\"} 1\n"),
            std::string::npos);
  EXPECT_NE(m.body.find("jointlab_job_duration_seconds_bucket{type=\"simulate\",le=\"+Inf\"} 1\n"),
            std::string::npos);
  EXPECT_NE(m.body.find("jointlab_http_requests_total{route=\"/api/v1/jobs/{id}\",method=\"GET\","
                        "code=\"404\"} 1\n"),
            std::string::npos)
      << m.body;
  EXPECT_NE(m.body.find("jointlab_http_requests_total{route=\"/api/v1/jobs\",method=\"POST\","
                        "code=\"202\"} 2\n"),
            std::string::npos);
}

// An event stream read from a raw socket until `want` appears (or the timeout).
class Stream {
 public:
  Stream(int port, const std::string& path) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_port = htons(static_cast<uint16_t>(port));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::connect(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) return;
    const std::string req =
        "GET " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\nAccept: text/event-stream\r\n\r\n";
    if (::send(fd_, req.data(), req.size(), MSG_NOSIGNAL) < 0) return;
  }
  ~Stream() {
    if (fd_ >= 0) ::close(fd_);
  }
  /// Reads until `want` is in what arrived, the peer closes, or `timeout` s.
  bool ReadUntil(const std::string& want, double timeout = kWaitSeconds) {
    const double end = Now() + timeout;
    while (got_.find(want) == std::string::npos && !closed_ && Now() < end) {
      pollfd p = {fd_, POLLIN, 0};
      if (::poll(&p, 1, 50) <= 0) continue;
      char buf[4096];
      const ssize_t n = ::recv(fd_, buf, sizeof buf, 0);
      if (n <= 0)
        closed_ = true;
      else
        got_.append(buf, static_cast<size_t>(n));
    }
    return got_.find(want) != std::string::npos;
  }
  bool Closed(double timeout) {
    ReadUntil("\x01never\x01", timeout);
    return closed_;
  }
  const std::string& got() const { return got_; }

 private:
  int fd_ = -1;
  std::string got_;
  bool closed_ = false;
};

TEST_F(CiTest, EventStreamsAreLiveBoundedAndEndOnShutdown) {
  // --http-threads 8 (the default): at most 4 streams.
  std::vector<std::unique_ptr<Stream>> streams;
  for (int i = 0; i < 4; ++i) {
    streams.push_back(std::make_unique<Stream>(server_->port(), "/api/v1/events"));
    ASSERT_TRUE(streams.back()->ReadUntil(": jointlab job events")) << streams.back()->got();
  }
  EXPECT_NE(streams[0]->got().find("Content-Type: text/event-stream"), std::string::npos);
  Reply full = api_->Get("/api/v1/events");
  EXPECT_EQ(full.status, 503) << full.body;
  EXPECT_EQ(full.doc["error"]["code"], "unavailable");
  // Other requests still flow.
  EXPECT_EQ(api_->Get("/healthz").status, 200);

  const std::string id = api_->SubmitOk(SmallIdentify(30, "events"));
  for (auto& s : streams) {
    EXPECT_TRUE(s->ReadUntil("event: job_created")) << s->got();
    EXPECT_TRUE(s->ReadUntil("event: job_finished")) << s->got();
  }
  EXPECT_NE(streams[0]->got().find("\"id\":\"" + id + "\""), std::string::npos);
  // A job filter: only that job's events. The slot of a client that left is free once the
  // server's next write to it fails (a keep-alive comment goes out every second).
  streams.pop_back();
  std::unique_ptr<Stream> one;
  ASSERT_TRUE(WaitFor([&] {
    one = std::make_unique<Stream>(server_->port(), "/api/v1/events?job=" + id);
    return one->ReadUntil(": jointlab job events", 5);
  }));
  api_->SubmitOk(FastSpec("other"));
  EXPECT_TRUE(streams[0]->ReadUntil("\"name\":\"other\""));
  EXPECT_EQ(one->got().find("\"name\":\"other\""), std::string::npos) << one->got();
  EXPECT_EQ(api_->Get("/api/v1/events?job=NOT-AN-ID").status, 400);

  // SIGTERM: the streams end and the server exits.
  server_->Kill(SIGTERM);
  for (auto& s : streams) EXPECT_TRUE(s->Closed(60)) << "a stream outlived the server";
  EXPECT_TRUE(one->Closed(60));
  EXPECT_EQ(server_->Wait(60), 0);
}

// The children a study queues (the conductor's, not a request's) are announced too.
TEST_F(CiTest, AStudysChildrenAreAnnouncedOnTheEventStream) {
  Stream s(server_->port(), "/api/v1/events");
  ASSERT_TRUE(s.ReadUntil(": jointlab job events")) << s.got();
  const std::string id = api_->SubmitOk(
      {{"type", "study"},
       {"name", "announced"},
       {"base", {{"type", "identify"}, {"rknn", {{"iterations", 10}, {"restarts", 1}}}}},
       {"parameters", {{"rknn.hidden.f", {4, 8}}}},
       {"seeds", 1},
       {"objective", {{"metric", "rknn_rmse_deg"}}}});
  const std::string child = "\"parent_id\":\"" + id + "\"";
  ASSERT_TRUE(WaitFor(
      [&] {
        s.ReadUntil("\x01never\x01", 0.2);
        size_t n = 0;
        for (size_t at = 0; (at = s.got().find("event: job_created", at)) != std::string::npos;
             ++at) {
          const size_t end = s.got().find("\n\n", at);
          if (s.got().substr(at, end - at).find(child) != std::string::npos) ++n;
        }
        return n == 2;
      },
      60))
      << s.got();
  EXPECT_EQ(api_->WaitDone(id)["status"], "succeeded");
}

// Width and height of a PNG from its IHDR chunk.
std::pair<int, int> PngSize(const std::string& png) {
  if (png.size() < 24 || png.compare(1, 3, "PNG") != 0) return {0, 0};
  auto be = [&](size_t o) {
    return (static_cast<unsigned char>(png[o]) << 24) |
           (static_cast<unsigned char>(png[o + 1]) << 16) |
           (static_cast<unsigned char>(png[o + 2]) << 8) | static_cast<unsigned char>(png[o + 3]);
  };
  return {be(16), be(20)};
}

TEST_F(CiTest, PlotsAreServedCachedAndRedrawnAtOtherSizes) {
  const std::string id = api_->SubmitOk(FastSpec("plots"));
  const json doc = api_->WaitDone(id);
  ASSERT_EQ(doc["status"], "succeeded");
  ASSERT_TRUE(doc["plots"].is_array());
  std::set<std::string> names;
  for (const json& p : doc["plots"]) names.insert(p["name"].get<std::string>());
  EXPECT_EQ(names, (std::set<std::string>{"tracking", "error"}));
  Reply png = api_->Get("/api/v1/jobs/" + id + "/plots/tracking.png");
  ASSERT_EQ(png.status, 200);
  EXPECT_EQ(png.header("Content-Type"), "image/png");
  EXPECT_EQ(PngSize(png.body), (std::pair<int, int>{1200, 600}));
  const std::string etag = png.header("ETag");
  EXPECT_FALSE(etag.empty());
  EXPECT_NE(png.header("Cache-Control").find("max-age="), std::string::npos);
  httplib::Headers h = {{"If-None-Match", etag}};
  auto again = api_->raw().Get(("/api/v1/jobs/" + id + "/plots/tracking.png").c_str(), h);
  ASSERT_TRUE(again);
  EXPECT_EQ(again->status, 304);
  EXPECT_TRUE(again->body.empty());

  Reply big = api_->Get("/api/v1/jobs/" + id + "/plots/error.png?width=640&height=360");
  ASSERT_EQ(big.status, 200) << big.body;
  EXPECT_EQ(PngSize(big.body), (std::pair<int, int>{640, 360}));
  Reply wide = api_->Get("/api/v1/jobs/" + id + "/plots/error.png?width=800");
  EXPECT_EQ(PngSize(wide.body), (std::pair<int, int>{800, 400}));
  // Drawn again the same: the same bytes.
  EXPECT_EQ(api_->Get("/api/v1/jobs/" + id + "/plots/error.png?width=640&height=360").body,
            big.body);

  for (const char* bad : {"?width=10", "?width=5000", "?height=abc", "?width=-3"}) {
    Reply r = api_->Get("/api/v1/jobs/" + id + "/plots/error.png" + bad);
    EXPECT_EQ(r.status, 400) << bad;
    EXPECT_EQ(r.doc["error"]["code"], "invalid_query") << bad;
  }
  Reply unknown = api_->Get("/api/v1/jobs/" + id + "/plots/nope.png");
  EXPECT_EQ(unknown.status, 404);
  EXPECT_EQ(unknown.doc["error"]["code"], "not_found");
  EXPECT_EQ(api_->Get("/api/v1/jobs/" + id + "/plots/identification.png?width=400").status, 404);
  // A job run with "plots": false has none to draw again at another size: 404, nothing loaded.
  json spec = FastSpec("no plots");
  spec["plots"] = false;
  const std::string bare = api_->SubmitOk(spec);
  ASSERT_EQ(api_->WaitDone(bare)["status"], "succeeded");
  Reply none = api_->Get("/api/v1/jobs/" + bare + "/plots/tracking.png?width=800");
  EXPECT_EQ(none.status, 404) << none.body;
  EXPECT_NE(none.body.find("plots"), std::string::npos) << none.body;
}

// GET /api/v1/jobs?sort=METRIC&order=&filter=: every job ranked over all pages, searched by
// metrics, parameters and attributes; a bad filter is a 400 saying where.
TEST_F(CiTest, JobsRankByAMetricAndSearchByConditionsOverHttp) {
  std::vector<std::pair<double, std::string>> runs;  // (amplitude, id)
  for (double amp : {0.3, 1.2, 0.6, 0.9}) {
    json spec = FastSpec("rank " + std::to_string(amp));
    spec["reference"]["amplitude_deg"] = amp;
    runs.push_back({amp, api_->SubmitOk(spec)});
  }
  for (const auto& r : runs) ASSERT_EQ(api_->WaitDone(r.second)["status"], "succeeded");
  const std::string runs_in_order_first = runs.front().second;
  // The tracking error grows with the amplitude: ranked ascending, two per page.
  std::vector<std::string> ranked;
  std::vector<double> values;
  std::string cursor;
  for (int page = 0; page < 10; ++page) {
    std::string path =
        "/api/v1/jobs?sort=tracking_max_error_deg&order=asc&limit=2&metrics=tracking_max_error_deg"
        "&filter=" +
        httplib::detail::encode_query_param("attributes.name LIKE 'rank%'");
    if (!cursor.empty()) path += "&cursor=" + cursor;
    const Reply l = api_->Get(path);
    ASSERT_EQ(l.status, 200) << l.body;
    for (const json& j : l.doc["jobs"]) {
      ranked.push_back(j["id"]);
      values.push_back(j["metrics"]["tracking_max_error_deg"].get<double>());
    }
    if (l.doc["next_cursor"].is_null()) break;
    cursor = l.doc["next_cursor"].get<std::string>();
  }
  std::sort(runs.begin(), runs.end());
  ASSERT_EQ(ranked.size(), 4u);
  for (size_t i = 0; i < 4; ++i) EXPECT_EQ(ranked[i], runs[i].second) << i;
  EXPECT_TRUE(std::is_sorted(values.begin(), values.end()));
  // A metric bound and a parameter together.
  const std::string both = httplib::detail::encode_query_param(
      "metrics.tracking_max_error_deg > " + std::to_string(values[1] * 0.999) +
      " and params.reference.amplitude_deg < 1.0 and attributes.type = \"simulate\"");
  const Reply found = api_->Get("/api/v1/jobs?filter=" + both);
  ASSERT_EQ(found.status, 200) << found.body;
  std::set<std::string> ids;
  for (const json& j : found.doc["jobs"]) ids.insert(j["id"]);
  EXPECT_EQ(ids, (std::set<std::string>{runs[1].second, runs[2].second}));
  // Refusals: the syntax at its position, a condition the store refuses at its start.
  const Reply bad =
      api_->Get("/api/v1/jobs?filter=" + httplib::detail::encode_query_param("metrics.x < y"));
  EXPECT_EQ(bad.status, 400);
  EXPECT_EQ(bad.doc["error"]["field"], "filter") << bad.body;
  EXPECT_EQ(bad.doc["error"]["message"].get<std::string>().rfind("at position 13: ", 0), 0u)
      << bad.body;
  const Reply unknown =
      api_->Get("/api/v1/jobs?filter=" +
                httplib::detail::encode_query_param("metrics.x < 1 and attributes.owner = 'me'"));
  EXPECT_EQ(unknown.status, 400);
  EXPECT_EQ(unknown.doc["error"]["field"], "filter") << unknown.body;
  EXPECT_NE(
      unknown.doc["error"]["message"].get<std::string>().find("at position 19: unknown attribute"),
      std::string::npos)
      << unknown.body;
  EXPECT_EQ(api_->Get("/api/v1/jobs?order=up").doc["error"]["field"], "order");
  EXPECT_EQ(api_->Get("/api/v1/jobs?sort=a;b").doc["error"]["field"], "sort");
  // By a job field over every page: the names in byte order, either way; oldest first.
  for (const char* order : {"asc", "desc"}) {
    std::vector<std::string> names;
    cursor.clear();
    for (int page = 0; page < 10; ++page) {
      std::string path = std::string("/api/v1/jobs?sort=name&limit=3&order=") + order;
      if (!cursor.empty()) path += "&cursor=" + cursor;
      const Reply l = api_->Get(path);
      ASSERT_EQ(l.status, 200) << l.body;
      for (const json& j : l.doc["jobs"]) names.push_back(j["name"]);
      if (l.doc["next_cursor"].is_null()) break;
      cursor = l.doc["next_cursor"].get<std::string>();
    }
    ASSERT_EQ(names.size(), 4u) << order;
    if (std::string(order) == "asc")
      EXPECT_TRUE(std::is_sorted(names.begin(), names.end()));
    else
      EXPECT_TRUE(std::is_sorted(names.rbegin(), names.rend()));
  }
  const Reply oldest = api_->Get("/api/v1/jobs?sort=created_at&order=asc&limit=1");
  ASSERT_EQ(oldest.status, 200) << oldest.body;
  EXPECT_EQ(oldest.doc["jobs"][0]["id"], runs_in_order_first);
  EXPECT_EQ(api_->Get("/api/v1/jobs?order=asc").doc["error"]["field"], "order");
}

// A many-channel CSV keeps every column; its signals are listed with their units where known
// and their figures, without the samples; an unknown dataset is a 404.
TEST_F(CiTest, ADatasetListsItsSignalsWithUnitsAndFigures) {
  std::string csv = "t,u,y,force\n";
  for (int k = 0; k < 5; ++k)
    csv += std::to_string(k * 0.001) + "," + std::to_string(0.1 * k) + "," +
           std::to_string(-0.2 * k) + "," + std::to_string(3.0) + "\n";
  Reply d = api_->Post("/api/v1/datasets?name=channels&unit=mm", csv, "text/csv");
  ASSERT_EQ(d.status, 201) << d.body;
  const std::string id = d.doc.value("id", "");
  Reply s = api_->Get("/api/v1/datasets/" + id + "/signals");
  ASSERT_EQ(s.status, 200) << s.body;
  const json& sig = s.doc["signals"];
  ASSERT_EQ(sig.size(), 4u) << s.body;
  EXPECT_EQ(sig[0]["name"], "t");
  EXPECT_EQ(sig[0]["unit"], "s");
  EXPECT_EQ(sig[1]["unit"], "mm");
  EXPECT_EQ(sig[2]["unit"], "mm");
  EXPECT_TRUE(sig[3]["unit"].is_null());
  EXPECT_DOUBLE_EQ(sig[1]["max"].get<double>(), 0.4);
  EXPECT_DOUBLE_EQ(sig[2]["min"].get<double>(), -0.8);
  EXPECT_DOUBLE_EQ(sig[1]["mean"].get<double>(), 0.2);
  EXPECT_DOUBLE_EQ(sig[3]["rms"].get<double>(), 3.0);
  EXPECT_EQ(s.doc["rows"], 5);
  EXPECT_FALSE(s.doc.contains("data"));
  EXPECT_EQ(api_->Get("/api/v1/datasets/01nosuchdataset00000000000/signals").status, 404);
}

TEST_F(CiTest, JobListCarriesKeyFiguresAndProgress) {
  const std::string id =
      api_->SubmitOk(WithThresholds(FastSpec("key"), {{"tracking_rmse_deg", 1}}));
  api_->WaitDone(id);
  Reply l = api_->Get("/api/v1/jobs?limit=5");
  ASSERT_EQ(l.status, 200);
  const json& j = l.doc["jobs"][0];
  EXPECT_EQ(j["id"], id);
  EXPECT_TRUE(j["key_metrics"].contains("tracking_max_error_deg")) << j.dump();
  EXPECT_EQ(j["thresholds_passed"], true);
  // The RKNN alone: with `auto` a worker of one thread fits the grey-box model first, whose
  // progress counts to its own total (JobDocumentTest.ProgressFractionUsesTheWorkersTotal).
  json long_rknn = LongIdentify("progress");
  long_rknn["rknn"]["structure"] = "rknn";
  const std::string run = api_->SubmitOk(long_rknn);
  const json running = api_->WaitJob(run, [](const json& d) {
    // (its plant run reports first, as phase "simulate" with its control periods)
    return d.value("status", "") == "running" && d["progress"].is_object() &&
           d["progress"].value("phase", "") == "identify" &&
           d["progress"].value("iteration", 0) > 0;
  });
  EXPECT_EQ(running["progress"]["total"], 100000) << running.dump();
  EXPECT_GT(running["progress"]["fraction"].get<double>(), 0.0);
  api_->Post("/api/v1/jobs/" + run + "/cancel", "");
  api_->WaitDone(run);
}

}  // namespace
}  // namespace jltest
