// Malformed and hostile requests: each gets a 4xx JSON error, nothing is queued, and the
// server keeps serving. Also the bearer token and the loopback rule.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <sstream>
#include <thread>

#include "server_harness.h"

namespace jltest {
namespace {

// A request that waits for a held request thread waits out the slow-peer grace (10 s) or for
// ever; an answer within kServedWithin says none is held. (1 s was missed by 4 ms once, with a
// browser starting beside the test on the 2-core CI machine.)
// Generous (an answer takes milliseconds); the ThreadSanitizer run stretches it (TimeFactor), but
// never to the 10 s grace, or it would prove nothing.
const double kServedWithin = std::min(3.0 * TimeFactor(), 8.0);

struct Case {
  std::string what;
  std::string request;  ///< raw bytes sent on a fresh connection
  int status;           ///< expected status
  std::string code;     ///< expected error code
  std::string field;    ///< expected field ("" = not checked)
};

std::string Post(const std::string& path, const std::string& body, const std::string& extra = "",
                 const std::string& ctype = "application/json") {
  return "POST " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: " + ctype +
         "\r\nContent-Length: " + std::to_string(body.size()) + "\r\n" + extra + "\r\n" + body;
}

std::string Get(const std::string& target, const std::string& extra = "") {
  return "GET " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\n" + extra + "\r\n";
}

std::string Deep(int n) {
  return std::string(static_cast<size_t>(n), '[') + std::string(static_cast<size_t>(n), ']');
}

std::vector<Case> Corpus() {
  const std::string jobs = "/api/v1/jobs";
  std::string flood;
  for (int i = 0; i < 500; ++i) flood += "X-Flood-" + std::to_string(i) + ": y\r\n";
  std::vector<Case> c = {
      {"broken JSON", Post(jobs, "{\"type\": \"simulate\","), 400, "invalid_json", ""},
      {"not JSON at all", Post(jobs, "type=simulate"), 400, "invalid_json", ""},
      {"empty body", Post(jobs, ""), 400, "invalid_json", ""},
      {"an array, not an object", Post(jobs, "[1, 2]"), 400, "invalid_spec", ""},
      {"wrong type", Post(jobs, R"({"type":"simulate","plant":{"J_A":"heavy"}})"), 400,
       "invalid_spec", "plant.J_A"},
      {"wrong type of type", Post(jobs, R"({"type":5})"), 400, "invalid_spec", "type"},
      {"unknown job type", Post(jobs, R"({"type":"frobnicate"})"), 400, "invalid_spec", "type"},
      {"unknown field", Post(jobs, R"({"type":"simulate","bogus":1})"), 400, "invalid_spec",
       "bogus"},
      {"unknown nested field", Post(jobs, R"({"type":"simulate","plant":{"J_AA":1}})"), 400,
       "invalid_spec", "plant.J_AA"},
      {"out of range", Post(jobs, R"({"type":"simulate","plant":{"J_A":-3}})"), 400, "invalid_spec",
       "plant.J_A"},
      {"NaN", Post(jobs, R"({"type":"simulate","plant":{"J_A":NaN}})"), 400, "invalid_json", ""},
      {"Infinity", Post(jobs, R"({"type":"simulate","plant":{"J_A":Infinity}})"), 400,
       "invalid_json", ""},
      {"overflowing number", Post(jobs, R"({"type":"simulate","plant":{"J_A":1e999}})"), 400,
       "invalid_json", ""},
      {"huge integer",
       Post(jobs, R"({"type":"identify","rknn":{"iterations":99999999999999999999999}})"), 400, "",
       ""},
      {"deep nesting", Post(jobs, Deep(100000)), 400, "invalid_json", ""},
      {"deep nesting inside a spec",
       Post(jobs, "{\"type\":\"simulate\",\"name\":" + Deep(200) + "}"), 400, "invalid_json", ""},
      {"invalid UTF-8", Post(jobs, "{\"type\":\"simulate\",\"name\":\"\xff\xfe\"}"), 400,
       "invalid_json", ""},
      {"duplicate keys", Post(jobs, R"({"type":"simulate","type":"nope"})"), 400, "invalid_json",
       ""},
      {"duplicate keys, both valid", Post(jobs, R"({"type":"simulate","plant":{"J_A":1,"J_A":2}})"),
       400, "invalid_json", ""},
      {"a reference to no dataset",
       Post(jobs, R"({"type":"simulate","reference":{"kind":"dataset","id":"zz"}})"), 400,
       "invalid_spec", "reference.id"},
      {"path traversal in a dataset id",
       Post(jobs, R"({"type":"simulate","reference":{"kind":"dataset","id":"../../etc/passwd"}})"),
       400, "invalid_spec", "reference.id"},
      {"a form body", Post(jobs, "type=simulate", "", "application/x-www-form-urlencoded"), 415,
       "unsupported_media_type", ""},
      {"a multipart body", Post(jobs, "--b\r\n\r\n--b--", "", "multipart/form-data; boundary=b"),
       415, "unsupported_media_type", ""},
      {"oversized body (by Content-Length)",
       "POST /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: "
       "application/json\r\nContent-Length: "
       "1000000000000\r\n\r\n{",
       413, "payload_too_large", ""},
      {"a spec over 8 MiB (long signals belong in datasets)",
       "POST /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
       "Content-Length: 9000000\r\n\r\n{",
       413, "payload_too_large", ""},
      {"oversized body with Expect: 100-continue",
       "POST /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nExpect: 100-continue\r\nContent-Length: "
       "999999999999\r\n\r\n",
       413, "payload_too_large", ""},
      {"chunked body",
       "POST /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: "
       "application/json\r\nTransfer-Encoding: chunked\r\n\r\n"
       "5\r\n{\"a\":\r\n0\r\n\r\n",
       411, "unsupported_transfer_encoding", ""},
      {"chunked and a length",
       "POST /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: "
       "chunked\r\nContent-Length: "
       "2\r\n\r\n{}",
       411, "unsupported_transfer_encoding", ""},
      {"gzip body",
       Post(jobs, std::string("\x1f\x8b\x08\x00\x00\x00\x00\x00", 8), "Content-Encoding: gzip\r\n"),
       415, "unsupported_content_encoding", ""},
      {"no Content-Length",
       "POST /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n\r\n",
       411, "length_required", ""},
      {"two different Content-Lengths",
       "POST /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 2\r\nContent-Length: "
       "3\r\n\r\n{}}",
       400, "bad_request", ""},
      {"negative Content-Length",
       "POST /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: -5\r\n\r\n", 400,
       "bad_request", ""},
      {"header flood", Get("/api/v1/jobs", flood), 431, "headers_too_large", ""},
      {"very long header", Get("/api/v1/jobs", "X-Long: " + std::string(20000, 'a') + "\r\n"), 431,
       "headers_too_large", ""},
      {"very long URL", Get("/api/v1/jobs/" + std::string(20000, 'a')), 414, "uri_too_long", ""},
      {"long but allowed URL, bad id", Get("/api/v1/jobs/" + std::string(5000, 'a')), 400,
       "invalid_id", "id"},
      {"path traversal, encoded", Get("/api/v1/jobs/..%2f..%2f..%2fetc%2fpasswd"), 400,
       "invalid_id", "id"},
      {"path traversal, plain", Get("/api/v1/../../../etc/passwd"), 404, "not_found", ""},
      {"path traversal to a static file", Get("/..%2f..%2fetc%2fpasswd"), 404, "not_found", ""},
      {"dot-dot id", Get("/api/v1/jobs/%2e%2e"), 400, "invalid_id", "id"},
      {"NUL in an id", Get("/api/v1/jobs/abc%00def"), 400, "invalid_id", "id"},
      {"bad escape", Get("/api/v1/jobs/%zz"), 400, "bad_request", ""},
      {"uppercase id", Get("/api/v1/jobs/ABC"), 400, "invalid_id", "id"},
      {"trajectory name traversal", Get("/api/v1/jobs/abc/trajectories/..%2f..%2fx"), 400,
       "invalid_id", "name"},
      {"unknown job", Get("/api/v1/jobs/0000000000zzzzzzzzzzzzzzzz"), 404, "not_found", ""},
      {"unknown dataset", Get("/api/v1/datasets/0000000000zzzzzzzzzzzzzzzz"), 404, "not_found", ""},
      {"unknown model", Get("/api/v1/models/0000000000zzzzzzzzzzzzzzzz"), 404, "not_found", ""},
      {"unknown job's trajectories", Get("/api/v1/jobs/0000000000zzzzzzzzzzzzzzzz/trajectories"),
       404, "not_found", ""},
      {"cancel an unknown job", Post("/api/v1/jobs/0000000000zzzzzzzzzzzzzzzz/cancel", ""), 404,
       "not_found", ""},
      {"unknown route", Get("/api/v2/jobs"), 404, "not_found", ""},
      {"unknown route under a job", Get("/api/v1/jobs/abc/frobnicate"), 404, "not_found", ""},
      {"wrong method on a collection", "DELETE /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n",
       405, "method_not_allowed", ""},
      {"wrong method on a job",
       "PUT /api/v1/jobs/abc HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 2\r\n\r\n{}", 405,
       "method_not_allowed", ""},
      {"GET on cancel", Get("/api/v1/jobs/abc/cancel"), 405, "method_not_allowed", ""},
      {"POST on healthz", Post("/healthz", "{}"), 405, "method_not_allowed", ""},
      {"TRACE", "TRACE /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n", 405, "method_not_allowed",
       ""},
      {"unknown method", "FROB /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n", 400,
       "bad_request", ""},
      {"garbage request line", "GARBAGE\r\n\r\n", 400, "bad_request", ""},
      {"limit zero", Get("/api/v1/jobs?limit=0"), 400, "invalid_query", "limit"},
      {"limit not a number", Get("/api/v1/jobs?limit=ten"), 400, "invalid_query", "limit"},
      {"limit too large", Get("/api/v1/jobs?limit=100000"), 400, "invalid_query", "limit"},
      {"unknown status filter", Get("/api/v1/jobs?status=sleeping"), 400, "invalid_query",
       "status"},
      {"unknown query parameter", Get("/api/v1/jobs?stauts=queued"), 400, "invalid_query",
       "stauts"},
      {"a parameter twice", Get("/api/v1/jobs?limit=1&limit=2"), 400, "invalid_query", "limit"},
      {"malformed cursor", Get("/api/v1/jobs?cursor=!!!"), 400, "invalid_query", "cursor"},
      {"forged cursor", Get("/api/v1/jobs?cursor=zzzzzzzzzzzzzzzz.abc"), 400, "invalid_query",
       "cursor"},
      {"query on a route without any", Get("/api/v1/jobs/abc?x=1"), 400, "invalid_query", "x"},
      {"bad dataset CSV", Post("/api/v1/datasets", "t,u,y\n0,1,2\n0.001,abc,2\n", "", "text/csv"),
       400, "invalid_dataset", ""},
      {"dataset with NaN", Post("/api/v1/datasets", "t,u,y\n0,1,2\n0.001,nan,2\n", "", "text/csv"),
       400, "invalid_dataset", ""},
      {"dataset with a bad column name",
       Post("/api/v1/datasets", "t,u;drop table,y\n0,1,2\n", "", "text/csv"), 400,
       "invalid_dataset", ""},
      {"dataset JSON not an object", Post("/api/v1/datasets", "[1,2,3]"), 400, "invalid_dataset",
       ""},
      {"dataset JSON, unequal columns",
       Post("/api/v1/datasets", R"({"dt":0.001,"u":[1,2],"y":[1]})"), 400, "invalid_dataset", "y"},
      {"dataset dt negative", Post("/api/v1/datasets?dt=-1", "u,y\n0,0\n", "", "text/csv"), 400,
       "invalid_query", "dt"},
      {"a spec sent as text/plain (what a cross-site form sends)",
       Post(jobs, R"({"type":"simulate"})", "", "text/plain"), 415, "unsupported_media_type", ""},
      {"a spec without a Content-Type",
       "POST /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 19\r\n\r\n"
       "{\"type\":\"simulate\"}",
       415, "unsupported_media_type", ""},
      {"a dataset sent as text/plain", Post("/api/v1/datasets", "t,u,y\n0,1,2\n", "", "text/plain"),
       415, "unsupported_media_type", ""},
      {"a cross-site submit",
       Post(jobs, R"({"type":"simulate"})", "Origin: http://evil.example\r\n"), 403,
       "forbidden_origin", ""},
      {"a cross-site cancel",
       Post("/api/v1/jobs/0000000000zzzzzzzzzzzzzzzz/cancel", "",
            "Origin: https://evil.example\r\n"),
       403, "forbidden_origin", ""},
      {"a sandboxed page's null origin", Post(jobs, R"({"type":"simulate"})", "Origin: null\r\n"),
       403, "forbidden_origin", ""},
      {"a name rebound to loopback", "GET /api/v1/jobs HTTP/1.1\r\nHost: evil.example\r\n\r\n", 403,
       "forbidden_host", ""},
      {"a name rebound to loopback, with a port",
       "GET /api/v1/jobs HTTP/1.1\r\nHost: evil.example:8080\r\n\r\n", 403, "forbidden_host", ""},
      {"a rebound name writing",
       "POST /api/v1/jobs HTTP/1.1\r\nHost: evil.example\r\nContent-Type: application/json\r\n"
       "Content-Length: 19\r\n\r\n{\"type\":\"simulate\"}",
       403, "forbidden_host", ""},
      {"two Host headers",
       "GET /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nHost: evil.example\r\n\r\n", 403,
       "forbidden_host", ""},
      {"no Host header", "GET /api/v1/jobs HTTP/1.1\r\n\r\n", 403, "forbidden_host", ""},
      {"a bare LF ending the request line", "GET /api/v1/jobs HTTP/1.1\nHost: 127.0.0.1\r\n\r\n",
       400, "bad_request", ""},
      {"bare LFs throughout", "GET /api/v1/jobs HTTP/1.1\nHost: 127.0.0.1\n\n", 400, "bad_request",
       ""},
      {"a bare 'x' LF line among the headers (it reset the line count)",
       "GET /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nx\n" + flood + "\r\n", 400, "bad_request",
       ""},
      {"a space before the colon", "GET /api/v1/jobs HTTP/1.1\r\nHost : 127.0.0.1\r\n\r\n", 400,
       "bad_request", ""},
      {"a folded header line",
       "GET /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nX-A: a\r\n  b\r\n\r\n", 400, "bad_request",
       ""},
      {"a header line without a colon",
       "GET /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nnonsense\r\n\r\n", 400, "bad_request", ""},
      {"a control character in a header value",
       std::string("GET /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nX-A: a\x01b\r\n\r\n"), 400,
       "bad_request", ""},
      {"a percent-encoded Authorization",
       Post(jobs, R"({"type":"simulate"})", "Authorization: Bearer%20abc\r\n"), 400, "bad_request",
       ""},
      {"spoofed REMOTE_ADDR header", Get("/api/v1/jobs/abc?x=1", "REMOTE_ADDR: 10.0.0.1\r\n"), 400,
       "invalid_query", "x"},
  };
  return c;
}

class HostileTest : public ::testing::Test {
 protected:
  void SetUp() override {
    server_ = Server::Start(dir_.path(), {1, {"--max-body-mb", "16"}});
    ASSERT_TRUE(server_);
    api_ = std::make_unique<Api>(server_->port());
  }
  // Uploads a t,u,y dataset CSV of about `bytes` bytes; the path of its CSV, or "" on failure.
  std::string UploadCsv(size_t bytes) {
    std::string csv = "t,u,y\n";
    for (int k = 0; csv.size() < bytes; ++k)
      csv += std::to_string(k * 1e-3) + ",0.123456789,0.987654321\n";
    Reply d = api_->Post("/api/v1/datasets?name=big", csv, "text/csv");
    EXPECT_EQ(d.status, 201) << d.body;
    if (d.status != 201) return "";
    return "/api/v1/datasets/" + d.doc["id"].get<std::string>() + "?format=csv";
  }
  TempDir dir_;
  std::unique_ptr<Server> server_;
  std::unique_ptr<Api> api_;
};

TEST_F(HostileTest, EveryHostileRequestGetsA4xxJsonErrorAndNothingIsQueued) {
  // One finished job, so that the job count has something to compare with.
  ASSERT_EQ(api_->WaitDone(api_->SubmitOk(FastSpec()))["status"], "succeeded");
  const size_t jobs_before = api_->AllJobIds().size();
  const size_t datasets_before = api_->Get("/api/v1/datasets").doc["datasets"].size();
  for (const Case& c : Corpus()) {
    SCOPED_TRACE(c.what);
    const std::string resp = RawExchange(server_->port(), c.request, 30.0);
    ASSERT_EQ(RawStatus(resp), c.status) << resp.substr(0, 600);
    std::string head = resp.substr(0, resp.find("\r\n\r\n"));
    for (char& ch : head) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
    EXPECT_NE(head.find("content-type: application/json"), std::string::npos) << head;
    const json body = RawBody(resp);
    ASSERT_TRUE(body.is_object()) << resp.substr(0, 600);
    ASSERT_TRUE(body.contains("error")) << body.dump();
    EXPECT_TRUE(body["error"]["message"].is_string() &&
                !body["error"]["message"].get<std::string>().empty());
    if (!c.code.empty()) {
      EXPECT_EQ(body["error"]["code"], c.code) << body.dump();
    }
    if (!c.field.empty()) {
      EXPECT_EQ(body["error"]["field"], c.field) << body.dump();
    }
    // The server keeps serving after each one.
    ASSERT_EQ(api_->Get("/healthz").status, 200);
  }
  EXPECT_EQ(api_->AllJobIds().size(), jobs_before);
  EXPECT_EQ(api_->Get("/api/v1/datasets").doc["datasets"].size(), datasets_before);
  EXPECT_EQ(api_->WaitDone(api_->SubmitOk(FastSpec()))["status"], "succeeded");
}

TEST_F(HostileTest, SameOriginWritesAndLoopbackNamesAreServed) {
  const std::string self = "127.0.0.1:" + std::to_string(server_->port());
  const std::string spec = FastSpec().dump();
  const std::string ok =
      RawExchange(server_->port(),
                  "POST /api/v1/jobs HTTP/1.1\r\nHost: " + self + "\r\nOrigin: http://" + self +
                      "\r\nContent-Type: application/json; charset=utf-8\r\nContent-Length: " +
                      std::to_string(spec.size()) + "\r\nConnection: close\r\n\r\n" + spec,
                  30.0);
  EXPECT_EQ(RawStatus(ok), 202) << ok.substr(0, 400);
  for (const char* host : {"localhost", "LOCALHOST:1", "127.0.0.1", "[::1]:8080"}) {
    const std::string r = RawExchange(
        server_->port(),
        std::string("GET /healthz HTTP/1.1\r\nHost: ") + host + "\r\nConnection: close\r\n\r\n",
        30.0);
    EXPECT_EQ(RawStatus(r), 200) << host << ": " << r.substr(0, 300);
  }
}

TEST_F(HostileTest, OneClientCannotTakeEveryConnection) {
  // 128 idle connections from one address (its limit): a new request from it is still served,
  // by closing its longest-idle connection; the stalled ones are what gets closed.
  std::vector<std::unique_ptr<StalledClient>> held;
  for (int i = 0; i < 128; ++i)
    held.push_back(std::make_unique<StalledClient>(server_->port(), "GET /healthz HTTP/1.1\r\n"));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  for (int i = 0; i < 5; ++i) {
    const std::string r =
        RawExchange(server_->port(), Get("/healthz", "Connection: close\r\n"), 5.0);
    EXPECT_EQ(RawStatus(r), 200) << r.substr(0, 300);
  }
  // The oldest stalled ones were closed to make room (without an answer: they sent no request).
  int closed = 0;
  for (auto& c : held)
    if (c->ReadSlowly(0.05, 1e9)) ++closed;
  EXPECT_GE(closed, 1);
  EXPECT_TRUE(held.front()->ReadSlowly(0.05, 1e9));  // the longest idle first
}

TEST_F(HostileTest, PlotReRendersAtManySizesDoNotTakeTheRequestThreads) {
  // 16 re-renders at distinct sizes at once (the renderer draws one at a time): two wait, the
  // rest get 503 with Retry-After at once, and other requests are answered within 1 s.
  const std::string id = api_->SubmitOk(FastSpec("plots"));
  ASSERT_EQ(api_->WaitDone(id)["status"], "succeeded");
  std::vector<std::thread> clients;
  std::vector<int> statuses(16, 0);
  std::vector<std::string> retry(16);
  for (int i = 0; i < 16; ++i)
    clients.emplace_back([&, i] {
      Api a(server_->port());
      const std::string path = "/api/v1/jobs/" + id +
                               "/plots/tracking.png?width=" + std::to_string(2400 + 37 * i) +
                               "&height=1800";
      const Reply r = a.Get(path);
      statuses[static_cast<size_t>(i)] = r.status;
      retry[static_cast<size_t>(i)] = r.header("Retry-After");
    });
  Api other(server_->port());
  double worst = 0.0;
  for (int k = 0; k < 10; ++k) {
    for (const char* path : {"/healthz", "/api/v1/jobs?limit=3"}) {
      const double t0 = Now();
      EXPECT_EQ(other.Get(path).status, 200);
      worst = std::max(worst, Now() - t0);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  for (std::thread& t : clients) t.join();
  EXPECT_LT(worst, kServedWithin);
  int drawn = 0;
  for (size_t i = 0; i < statuses.size(); ++i) {
    EXPECT_TRUE(statuses[i] == 200 || statuses[i] == 503) << statuses[i];
    if (statuses[i] == 200) ++drawn;
    if (statuses[i] == 503) {
      EXPECT_EQ(retry[i], "1");
    }
  }
  EXPECT_GE(drawn, 1);
  std::printf(
      "# 16 re-renders at once: %d drawn, %d refused with 503; worst other request %.0f ms\n",
      drawn, 16 - drawn, worst * 1000);
}

// CPU seconds (user + system) of a process so far.
double CpuSeconds(pid_t pid) {
  std::ifstream f("/proc/" + std::to_string(pid) + "/stat");
  std::string stat((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  std::istringstream rest(stat.substr(stat.rfind(')') + 2));
  std::string field;
  long ticks = 0;
  for (int i = 3; i <= 15 && rest >> field; ++i)
    if (i == 14 || i == 15) ticks += std::stol(field);  // utime, stime
  return static_cast<double>(ticks) / static_cast<double>(::sysconf(_SC_CLK_TCK));
}

TEST_F(HostileTest, AClientThatDoesNotReadDoesNotHoldUpAShutdown) {
  const std::string target = UploadCsv(4000000);
  ASSERT_FALSE(target.empty());
  std::vector<std::unique_ptr<StalledClient>> stuck;
  for (int i = 0; i < 2; ++i)
    stuck.push_back(std::make_unique<StalledClient>(server_->port(), Get(target), 4096));
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  server_->Kill(SIGTERM);
  // Its answer's budget would be minutes (10 s + 4 MB at 16 KiB/s); a shutdown gives 3 s.
  EXPECT_EQ(server_->Wait(30.0), 0);
}

TEST(FileLimitTest, TheAcceptLoopBacksOffAtTheOpenFileLimit) {
  // With 64 descriptors and 100 connections held, the pending ones wait in the backlog: the
  // server does not spin on accept (it used to take a whole core), and serves again after.
  TempDir dir;
  ServerOptions o;
  o.max_open_files = 64;
  auto server = Server::Start(dir.path(), o);
  ASSERT_TRUE(server);
  std::vector<std::unique_ptr<StalledClient>> held;
  for (int i = 0; i < 100; ++i) held.push_back(std::make_unique<StalledClient>(server->port(), ""));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const double c0 = CpuSeconds(server->pid());
  std::this_thread::sleep_for(std::chrono::seconds(1));
  const double used = CpuSeconds(server->pid()) - c0;
  EXPECT_LT(used, 0.25) << "server CPU over 1 s at the file limit";
  std::printf("# at the open-file limit: %.2f s of CPU over 1 s\n", used);
  held.clear();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  Api api(server->port());
  EXPECT_EQ(api.Get("/healthz").status, 200);
}

TEST_F(HostileTest, AnOptionsBodyIsNeverAnsweredAsARequest) {
  // The body of an OPTIONS request is a whole request of its own: answering it would be a
  // desync behind a keep-alive proxy. The connection closes after the 204.
  const std::string inner = Get("/api/v1/jobs?limit=1");
  const std::string resp =
      RawExchange(server_->port(),
                  "OPTIONS /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: " +
                      std::to_string(inner.size()) + "\r\n\r\n" + inner,
                  10.0);
  EXPECT_EQ(RawStatus(resp), 204) << resp;
  EXPECT_EQ(resp.find("HTTP/1.1", 8), std::string::npos) << resp;
}

TEST(WebDirTest, TheUiHasSecurityHeadersAndLinksOutOfItsDirectoryAreNotFollowed) {
  TempDir dir;
  const std::string web = dir.path() + "/web";
  std::filesystem::create_directories(web + "/js");
  std::ofstream(web + "/index.html") << "<!doctype html><title>t</title>";
  std::ofstream(web + "/js/app.js") << "export {};";
  std::ofstream(dir.path() + "/secret.txt") << "not for the web";
  std::filesystem::create_symlink(dir.path() + "/secret.txt", web + "/js/leak.js");
  std::filesystem::create_symlink(web + "/js/app.js", web + "/js/alias.js");  // inside: served
  auto server = Server::Start(dir.path(), {1, {"--web-dir", web}});
  ASSERT_TRUE(server);
  Api api(server->port());
  const Reply index = api.Get("/");
  EXPECT_EQ(index.status, 200);
  const std::string raw = RawExchange(server->port(), Get("/", "Connection: close\r\n"), 10.0);
  std::string head = raw.substr(0, raw.find("\r\n\r\n"));
  for (char& ch : head) ch = static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  EXPECT_NE(head.find("content-security-policy: default-src 'self'; script-src 'self'"),
            std::string::npos)
      << head;
  EXPECT_NE(head.find("x-frame-options: deny"), std::string::npos) << head;
  EXPECT_NE(head.find("x-content-type-options: nosniff"), std::string::npos) << head;
  EXPECT_EQ(api.Get("/js/app.js").status, 200);
  EXPECT_EQ(api.Get("/js/alias.js").status, 200);
  const Reply leak = api.Get("/js/leak.js");
  EXPECT_EQ(leak.status, 404);
  EXPECT_EQ(leak.body.find("not for the web"), std::string::npos);
}

TEST_F(HostileTest, OversizedBodyIsRefusedBeforeItIsRead) {
  // 17 MiB promised, only the head sent: the answer comes without the body.
  const std::string resp =
      RawExchange(server_->port(),
                  "POST /api/v1/datasets HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: text/csv\r\n"
                  "Content-Length: 17825792\r\n\r\nt,u,y\n",
                  30.0);
  EXPECT_EQ(RawStatus(resp), 413) << resp;
  EXPECT_EQ(RawBody(resp)["error"]["code"], "payload_too_large");
}

TEST_F(HostileTest, EarlyRefusalReachesAClientThatSendsItsWholeBodyFirst) {
  // Lingering close: 17 MiB sent in full before anything is read (no Expect: 100-continue);
  // the server refuses on the head, reads and drops the body, and the client reads the 413.
  const std::string body(17u << 20, 'x');
  const std::string resp = SendAllThenRead(
      server_->port(),
      "POST /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
      "Content-Length: " +
          std::to_string(body.size()) + "\r\n\r\n" + body,
      60.0);
  EXPECT_EQ(RawStatus(resp), 413) << resp.substr(0, 300);
  EXPECT_EQ(RawBody(resp)["error"]["code"], "payload_too_large");
  // The same from Python's urllib, which sends the body before it reads: a 413 JSON, no
  // broken pipe or reset.
  const std::string script = dir_.path() + "/early.py";
  {
    std::ofstream(script)
        << "import json, sys, urllib.request, urllib.error\n"
           "req = urllib.request.Request(sys.argv[1] + '/api/v1/jobs', data=b'x' * (17 << 20),\n"
           "    headers={'Content-Type': 'application/json'}, method='POST')\n"
           "try:\n"
           "    urllib.request.urlopen(req, timeout=60)\n"
           "    print('no error')\n"
           "except urllib.error.HTTPError as e:\n"
           "    print(e.code, json.loads(e.read())['error']['code'])\n"
           "except Exception as e:\n"
           "    print('failed', type(e).__name__, e)\n";
  }
  const std::string cmd = "/usr/bin/python3 " + script + " " + server_->base() + " 2>&1";
  std::string out;
  if (FILE* f = ::popen(cmd.c_str(), "r")) {
    char b[512];
    while (std::fgets(b, sizeof b, f)) out += b;
    ::pclose(f);
  }
  EXPECT_EQ(out, "413 payload_too_large\n");
  // The server keeps serving.
  EXPECT_EQ(RawStatus(RawExchange(server_->port(), Get("/healthz"))), 200);
}

TEST_F(HostileTest, KeepAliveConnectionsAndPipelining) {
  // Two requests in one write on one connection: both answered.
  const std::string two = Get("/healthz") + Get("/api/v1/jobs?limit=1", "Connection: close\r\n");
  const std::string resp = RawExchange(server_->port(), two, 30.0, true);
  size_t n = 0;
  for (size_t p = 0; (p = resp.find("HTTP/1.1 200", p)) != std::string::npos; ++p) ++n;
  EXPECT_EQ(n, 2u) << resp;
  // A refused request with a body closes the connection: the body is never taken for a request.
  const std::string refused =
      RawExchange(server_->port(),
                  Post("/api/v1/jobs", "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n", "",
                       "multipart/form-data"),
                  30.0, true);
  EXPECT_EQ(RawStatus(refused), 415);
  EXPECT_EQ(refused.find("HTTP/1.1 200"), std::string::npos) << refused;
}

// Reads a GET answer to its end on a fresh connection (Connection: close), keeping only its
// head and the last bytes; returns the body's size, or -1.
long long DrainBody(int port, const std::string& target, std::string& head, std::string& tail) {
  const int fd = ConnectLoopback(port);
  if (fd < 0) return -1;
  const std::string req =
      "GET " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n";
  if (::send(fd, req.data(), req.size(), MSG_NOSIGNAL) != static_cast<ssize_t>(req.size())) {
    ::close(fd);
    return -1;
  }
  long long total = 0;
  std::string start;
  char buf[65536];
  for (;;) {
    const ssize_t n = ::recv(fd, buf, sizeof buf, 0);
    if (n <= 0) break;
    if (start.size() < 4096) start.append(buf, static_cast<size_t>(std::min<ssize_t>(n, 4096)));
    tail.append(buf, static_cast<size_t>(n));
    if (tail.size() > 256) tail.erase(0, tail.size() - 256);
    total += n;
  }
  ::close(fd);
  const size_t end = start.find("\r\n\r\n");
  head = start.substr(0, end);
  return end == std::string::npos ? -1 : total - static_cast<long long>(end + 4);
}

TEST_F(HostileTest, ALargeTrajectoryIsStreamedNeverHeldInTheServer) {
  // 1.2 million samples of 8 columns (77 MB stored, about 190 MB as CSV): a HEAD, two CSV and a
  // JSON download at once leave the server's peak memory within a few tens of MB.
  json spec = {{"type", "simulate"},
               {"name", "large"},
               {"plots", false},
               {"plant", {{"internal_step", 0.001}, {"control_period", 0.001}}},
               {"reference", {{"duration", 1200.0}}}};
  const std::string id = api_->SubmitOk(spec);
  ASSERT_EQ(api_->WaitDone(id)["status"], "succeeded");
  const std::string target = "/api/v1/jobs/" + id + "/trajectories/run";
  const long before = PeakRssKb(server_->pid());
  const std::string head_only = RawExchange(
      server_->port(),
      "HEAD " + target + "?format=csv HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n",
      30.0, true);
  EXPECT_EQ(RawStatus(head_only), 200) << head_only;
  EXPECT_EQ(head_only.find("\r\n\r\n") + 4, head_only.size()) << "a HEAD answer has no body";
  std::vector<std::thread> readers;
  std::vector<long long> sizes(3, 0);
  std::vector<std::string> heads(3), tails(3);
  const char* formats[] = {"csv", "csv", "json"};
  for (int i = 0; i < 3; ++i)
    readers.emplace_back([&, i] {
      sizes[static_cast<size_t>(i)] =
          DrainBody(server_->port(), target + "?format=" + formats[i],
                    heads[static_cast<size_t>(i)], tails[static_cast<size_t>(i)]);
    });
  for (std::thread& t : readers) t.join();
  const long after = PeakRssKb(server_->pid());
  for (int i = 0; i < 3; ++i) {
    EXPECT_EQ(RawStatus(heads[static_cast<size_t>(i)]), 200) << heads[static_cast<size_t>(i)];
    EXPECT_GT(sizes[static_cast<size_t>(i)], 100ll << 20) << formats[i];
  }
  EXPECT_NE(tails[2].find("]]}"), std::string::npos) << "the JSON ends as a document";
  EXPECT_NE(tails[0].find("\n0\r\n\r\n"), std::string::npos) << "the CSV's last chunk";
  ASSERT_GT(before, 0);
  std::printf("# server peak RSS %ld kB -> %ld kB over a HEAD and three downloads of %lld bytes\n",
              before, after, sizes[0]);
  if (!kThreadSanitizer) {  // its shadow memory grows with what the server touches
    EXPECT_LT(after - before, 64 * 1024) << before << " kB -> " << after << " kB";
  }
  EXPECT_EQ(api_->Get("/healthz").status, 200);
}

TEST(UploadMemoryTest, ACsvUploadIsParsedAsItArrivesNeverHeldWhole) {
  TempDir dir;
  auto server = Server::Start(dir.path());  // the default body limit, 256 MiB
  ASSERT_TRUE(server);
  auto api = std::make_unique<Api>(server->port());
  // About 64 MB of CSV, 2 million rows of 3 numbers (48 MB as doubles): the server parses it as
  // it arrives, so its peak memory grows by about the dataset's own size, well under the body
  // held whole next to its numbers (over 2.3 times it).
  std::string csv = "t,u,y\n";
  csv.reserve(66u << 20);
  char row[96];
  const int rows = 2000000;
  for (int k = 0; k < rows; ++k) {
    const int n = std::snprintf(row, sizeof row, "%.3f,%.9f,%.9f\n", k * 0.001, std::sin(k * 1e-3),
                                std::cos(k * 1e-3));
    csv.append(row, static_cast<size_t>(n));
  }
  const long before = PeakRssKb(server->pid());
  Reply r = api->Post("/api/v1/datasets?name=big&unit=rad", csv, "text/csv");
  ASSERT_EQ(r.status, 201) << r.body.substr(0, 300);
  EXPECT_EQ(r.doc["rows"], rows);
  const long after = PeakRssKb(server->pid());
  const long dataset_kb = static_cast<long>(3.0 * rows * sizeof(double) / 1024);
  std::printf("# a %zu-byte CSV upload: server peak RSS %ld kB -> %ld kB (dataset %ld kB)\n",
              csv.size(), before, after, dataset_kb);
  if (!kThreadSanitizer) {
    EXPECT_LT(after - before, 2 * dataset_kb) << before << " kB -> " << after << " kB";
  }
  // The same body refused at a row half-way: the answer names it, nothing is stored.
  std::string bad = csv;
  bad.replace(bad.find('\n', bad.size() / 2) + 1, 1, "x");
  Reply b = api->Post("/api/v1/datasets?name=bad", bad, "text/csv");
  EXPECT_EQ(b.status, 400) << b.body.substr(0, 300);
  EXPECT_EQ(b.doc["error"]["code"], "invalid_dataset") << b.body.substr(0, 300);
  EXPECT_NE(b.doc["error"]["message"].get<std::string>().find("line "), std::string::npos);
  EXPECT_EQ(api->Get("/api/v1/datasets").doc["datasets"].size(), 1u);
  EXPECT_EQ(api->Get("/healthz").status, 200);
}

TEST(UploadMemoryTest, AJsonUploadIsParsedAsItArrivesNeverHeldWhole) {
  TempDir dir;
  auto server = Server::Start(dir.path());
  ASSERT_TRUE(server);
  auto api = std::make_unique<Api>(server->port());
  // The same 2 million samples of 3 columns as a JSON document (about 60 MB): neither the text
  // nor a document tree is held, so the peak grows by about the dataset's own size (a tree of
  // 6 million numbers alone would take several times it). Under ThreadSanitizer, whose memory
  // figures are not compared, a tenth of it (it reads each byte ten times slower).
  const int rows = kThreadSanitizer ? 200000 : 2000000;
  std::string text = "{\"name\": \"big json\", \"unit\": \"rad\"";
  text.reserve(64u << 20);
  char num[48];
  for (const char* col : {"t", "u", "y"}) {
    text += std::string(", \"") + col + "\": [";
    for (int k = 0; k < rows; ++k) {
      const double v = col[0] == 't'   ? k * 0.001
                       : col[0] == 'u' ? std::sin(k * 1e-3)
                                       : std::cos(k * 1e-3);
      const int n =
          std::snprintf(num, sizeof num, col[0] == 't' ? "%s%.3f" : "%s%.9f", k ? "," : "", v);
      text.append(num, static_cast<size_t>(n));
    }
    text += "]";
  }
  text += "}";
  const long before = PeakRssKb(server->pid());
  Reply r = api->Post("/api/v1/datasets", text, "application/json");
  ASSERT_EQ(r.status, 201) << r.body.substr(0, 300);
  EXPECT_EQ(r.doc["rows"], rows);
  EXPECT_EQ(r.doc["name"], "big json");
  const long after = PeakRssKb(server->pid());
  const long dataset_kb = static_cast<long>(3.0 * rows * sizeof(double) / 1024);
  std::printf("# a %zu-byte JSON upload: server peak RSS %ld kB -> %ld kB (dataset %ld kB)\n",
              text.size(), before, after, dataset_kb);
  if (!kThreadSanitizer) {
    EXPECT_LT(after - before, 2 * dataset_kb) << before << " kB -> " << after << " kB";
  }
  // A string half-way through u: refused naming the element, nothing stored.
  std::string bad = text;
  const size_t u_at = bad.find("\"u\": [");
  size_t comma = u_at;
  for (int k = 0; k < rows / 2; ++k) comma = bad.find(',', comma + 1);
  bad.insert(comma + 1, "\"x\",");
  Reply b = api->Post("/api/v1/datasets", bad, "application/json");
  EXPECT_EQ(b.status, 400) << b.body.substr(0, 300);
  EXPECT_EQ(b.doc["error"]["field"], "u[" + std::to_string(rows / 2) + "]")
      << b.body.substr(0, 300);
  // A syntax error says where.
  Reply s = api->Post("/api/v1/datasets", "{\"dt\": 1,\n \"u\": [1 2]}", "application/json");
  EXPECT_EQ(s.status, 400) << s.body;
  EXPECT_EQ(s.doc["error"]["code"], "invalid_json") << s.body;
  EXPECT_NE(s.body.find("line 2, column 10"), std::string::npos) << s.body;
  // ?format=json reads the body as JSON whatever its type says.
  Reply n = api->Post("/api/v1/datasets?format=json",
                      " {\"dt\": 0.5, \"u\": [1, 2], \"y\": [3, 4]}", "text/csv");
  EXPECT_EQ(n.status, 201) << n.body;
  EXPECT_EQ(api->Get("/api/v1/datasets").doc["datasets"].size(), 2u);
  EXPECT_EQ(api->Get("/healthz").status, 200);
}

TEST_F(HostileTest, MultipleByteRangesAreRefusedWithoutBuildingThem) {
  const std::string target = UploadCsv(200000);
  ASSERT_FALSE(target.empty());
  const long before = PeakRssKb(server_->pid());
  std::string ranges = "Range: bytes=0-";
  for (int i = 0; i < 2700; ++i) ranges += ",0-";
  for (const char* method : {"GET", "HEAD"}) {
    const std::string req = std::string(method) + " " + target +
                            " HTTP/1.1\r\nHost: 127.0.0.1\r\n" + ranges + "\r\n\r\n";
    const std::string resp = RawExchange(server_->port(), req, 30.0);
    EXPECT_EQ(RawStatus(resp), 416) << resp.substr(0, 400);
    EXPECT_LT(resp.size(), 4096u);
  }
  // Two Range headers are two ranges.
  const std::string two =
      RawExchange(server_->port(), Get(target, "Range: bytes=0-9\r\nRange: bytes=10-19\r\n"), 30.0);
  EXPECT_EQ(RawStatus(two), 416) << two.substr(0, 400);
  // One range is ignored: the whole resource, with its status (never a part sent as a 200).
  const std::string one = RawExchange(server_->port(), Get(target, "Range: bytes=0-99\r\n"), 30.0);
  EXPECT_EQ(RawStatus(one), 200) << one.substr(0, 400);
  EXPECT_EQ(one.size(), RawExchange(server_->port(), Get(target), 30.0).size());
  // An error is never cut to a range either.
  const std::string err =
      RawExchange(server_->port(), Get("/api/v1/jobs/nosuchjob", "Range: bytes=0-3\r\n"), 30.0);
  EXPECT_EQ(RawStatus(err), 404) << err;
  EXPECT_NE(err.find("not_found"), std::string::npos) << err;
  EXPECT_EQ(api_->Get("/healthz").status, 200);
  // The refused requests built nothing: the peak stays within a few MB of where it was.
  const long after = PeakRssKb(server_->pid());
  ASSERT_GT(before, 0);
  if (!kThreadSanitizer) {  // its shadow memory grows with what the server touches
    EXPECT_LT(after - before, 32 * 1024) << before << " kB -> " << after << " kB";
  }
}

// The slowest of `calls` answers while `tick` runs once a second for at most `seconds` (or
// until it returns true), s.
double WorstAnswerWhile(const std::function<bool()>& tick, double seconds,
                        const std::vector<std::function<int()>>& calls) {
  const double end = Now() + seconds;
  double worst = 0.0;
  while (Now() < end) {
    std::this_thread::sleep_for(std::chrono::seconds(1));
    if (tick()) break;
    for (const auto& call : calls) {
      const double t0 = Now();
      EXPECT_EQ(call(), 200);
      worst = std::max(worst, Now() - t0);
    }
  }
  return worst;
}

// Sends one more body byte on every client not answered yet; true once all are answered.
bool TrickleOneByte(std::vector<std::unique_ptr<StalledClient>>& slow) {
  size_t answered = 0;
  for (auto& c : slow) {
    if (RawStatus(c->Received()) != 0)
      ++answered;
    else
      c->Send(" ");
  }
  return answered == slow.size();
}

TEST_F(HostileTest, ATricklingBodyIsDroppedWith408AndOthersAreServed) {
  // Small bodies sent one byte a second by more clients than the server has request threads
  // (8): they are read ahead by the poll thread, each is answered 408 once the slow-peer grace
  // (10 s) is spent, and other clients, not only /healthz, are answered within 1 s throughout.
  const std::string head =
      "POST /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
      "Content-Length: 1000\r\n\r\n{";
  std::vector<std::unique_ptr<StalledClient>> slow;
  for (int i = 0; i < 12; ++i)
    slow.push_back(std::make_unique<StalledClient>(server_->port(), head));
  Api other(server_->port());
  const double worst = WorstAnswerWhile([&] { return TrickleOneByte(slow); }, 40.0,
                                        {[&] { return api_->Get("/healthz").status; },
                                         [&] { return other.Get("/api/v1/jobs?limit=3").status; }});
  EXPECT_LT(worst, kServedWithin);
  for (auto& c : slow) {
    EXPECT_EQ(RawStatus(c->Received()), 408) << c->Received();
    EXPECT_NE(c->Received().find("slower than"), std::string::npos) << c->Received();
  }
  EXPECT_TRUE(api_->AllJobIds().empty());  // nothing was queued
}

TEST_F(HostileTest, LargeTricklingBodiesAndEventStreamsLeaveProbesAThread) {
  // Every event stream the server allows (4) plus 10 large bodies (too large to read ahead)
  // trickling in: /healthz, /metrics and the job list still answer within 1 s (streams and
  // uploads have threads of their own, probes a reserve), and the bodies get 408.
  std::vector<std::unique_ptr<StalledClient>> streams;
  for (int i = 0; i < 4; ++i)
    streams.push_back(std::make_unique<StalledClient>(
        server_->port(), "GET /api/v1/events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n"));
  ASSERT_TRUE(WaitFor(
      [&] {
        for (auto& s : streams)
          if (RawStatus(s->Received()) != 200) return false;
        return true;
      },
      10.0));
  const std::string head =
      "POST /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
      "Content-Length: 4000000\r\n\r\n{";
  std::vector<std::unique_ptr<StalledClient>> slow;
  for (int i = 0; i < 10; ++i)
    slow.push_back(std::make_unique<StalledClient>(server_->port(), head));
  Api other(server_->port());
  const double worst = WorstAnswerWhile(
      [&] { return TrickleOneByte(slow); }, 40.0,
      {[&] { return api_->Get("/healthz").status; }, [&] { return api_->Get("/metrics").status; },
       [&] { return other.Get("/api/v1/jobs?limit=3").status; }});
  EXPECT_LT(worst, kServedWithin);
  for (auto& c : slow) EXPECT_EQ(RawStatus(c->Received()), 408) << c->Received();
  // A fifth stream is refused at once rather than queued behind the four.
  const std::string fifth = RawExchange(server_->port(), Get("/api/v1/events"), 5.0);
  EXPECT_EQ(RawStatus(fifth), 503) << fifth.substr(0, 300);
}

TEST_F(HostileTest, ClientsThatDoNotReadTheirAnswerHoldNoRequestThread) {
  const std::string target = UploadCsv(4000000);
  ASSERT_FALSE(target.empty());
  const std::string whole = RawExchange(server_->port(), Get(target, "Connection: close\r\n"), 30);
  ASSERT_EQ(RawStatus(whole), 200);
  const long before = PeakRssKb(server_->pid());
  // More non-readers than request threads, each with a 4 KB receive buffer.
  std::vector<std::unique_ptr<StalledClient>> stuck;
  for (int i = 0; i < 16; ++i)
    stuck.push_back(std::make_unique<StalledClient>(server_->port(), Get(target), 4096));
  Api other(server_->port());
  const double worst = WorstAnswerWhile([] { return false; }, 5.0,
                                        {[&] { return api_->Get("/healthz").status; },
                                         [&] { return other.Get("/api/v1/jobs?limit=3").status; },
                                         [&] { return other.Get("/api/v1/datasets").status; }});
  EXPECT_LT(worst, kServedWithin);
  // Their answers wait in the server (bounded: each once), then are dropped once the
  // slow-peer budget (10 s grace) is spent.
  const long after = PeakRssKb(server_->pid());
#if !defined(__SANITIZE_ADDRESS__)  // ASan's quarantine keeps freed answers counted
  if (!kThreadSanitizer) {          // its shadow memory grows with what the server touches
    EXPECT_LT(after - before, 16 * 8 * 1024 + 64 * 1024) << before << " kB -> " << after << " kB";
  }
#endif
  std::printf("# 16 non-readers of a %zu-byte answer: server peak RSS %ld kB -> %ld kB\n",
              whole.size(), before, after);
  for (auto& c : stuck)
    EXPECT_TRUE(c->ReadSlowly(15.0, 1e9) || c->Received().size() < whole.size());
  // A slow reader that keeps up (about 1 MB/s) gets every byte, and its connection serves a
  // second request after the first answer was written by the poll thread.
  StalledClient reader(server_->port(), Get(target) + Get("/healthz", "Connection: close\r\n"),
                       4096);
  EXPECT_TRUE(reader.ReadSlowly(30.0, 1e6));
  const std::string got = reader.Received();
  ASSERT_GE(got.size(), whole.size());
  const size_t body_at = whole.find("\r\n\r\n");
  EXPECT_EQ(got.substr(got.find("\r\n\r\n"), whole.size() - body_at), whole.substr(body_at));
  EXPECT_NE(got.find("HTTP/1.1 200", whole.size() - 200), std::string::npos);
}

TEST_F(HostileTest, StalledClientsDoNotHoldRequestThreads) {
  // More half-sent requests than the server has request threads, all held open while other
  // clients are served: none of them may wait for a stalled one.
  std::vector<std::unique_ptr<StalledClient>> stalls;
  for (int i = 0; i < 40; ++i)
    stalls.push_back(std::make_unique<StalledClient>(
        server_->port(), "GET /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow:"));
  for (int i = 0; i < 20; ++i) ASSERT_EQ(api_->Get("/healthz").status, 200);
  ASSERT_EQ(api_->WaitDone(api_->SubmitOk(FastSpec()))["status"], "succeeded");
  stalls.clear();
  // A stalled head is answered with 408 once its time is up.
  const std::string resp =
      RawExchange(server_->port(), "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n", 60.0);
  EXPECT_EQ(RawStatus(resp), 408) << resp;
}

TEST(AuthTest, WritesNeedTheBearerTokenReadsDoNot) {
  TempDir dir;
  const std::string token_file = dir.path() + "/token";
  { std::ofstream(token_file) << "s3cret-token-for-tests-0123456789\n"; }
  fs::permissions(token_file, fs::perms::owner_read | fs::perms::owner_write);
  auto server = Server::Start(dir.path(), {1, {"--token-file", token_file}});
  ASSERT_TRUE(server);
  Api anonymous(server->port());
  Api wrong(server->port(), "s3cret-token-for-tests-0123456788");
  Api right(server->port(), "s3cret-token-for-tests-0123456789");
  Reply r = anonymous.Submit(FastSpec());
  EXPECT_EQ(r.status, 401);
  EXPECT_EQ(r.doc["error"]["code"], "unauthorized");
  EXPECT_NE(r.header("WWW-Authenticate").find("Bearer"), std::string::npos);
  EXPECT_EQ(wrong.Submit(FastSpec()).status, 401);
  EXPECT_EQ(Api(server->port(), "s3cret").Submit(FastSpec()).status, 401);
  EXPECT_EQ(anonymous.Post("/api/v1/datasets", "u,y\n0,0\n").status, 401);
  EXPECT_EQ(anonymous.Get("/api/v1/jobs").doc["jobs"].size(), 0u);  // nothing was queued
  const std::string id = right.SubmitOk(FastSpec());
  EXPECT_EQ(anonymous.WaitDone(id)["status"], "succeeded");  // reads need no token
  EXPECT_EQ(anonymous.Post("/api/v1/jobs/" + id + "/cancel", "").status, 401);
  EXPECT_EQ(right.Post("/api/v1/jobs/" + id + "/cancel", "").status, 409);
  // A refusal on the head (401) reaches a client that sends its whole 2 MiB body first.
  const std::string big(2u << 20, ' ');
  const std::string early = SendAllThenRead(
      server->port(),
      "POST /api/v1/jobs HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
      "Content-Length: " +
          std::to_string(big.size()) + "\r\n\r\n" + big,
      60.0);
  EXPECT_EQ(RawStatus(early), 401) << early.substr(0, 300);
  EXPECT_EQ(RawBody(early)["error"]["code"], "unauthorized");
  // A token in another scheme does not count.
  httplib::Headers basic = {{"Authorization", "Basic czNjcmV0"}};
  auto res = anonymous.raw().Post("/api/v1/jobs", basic, FastSpec().dump(), "application/json");
  ASSERT_TRUE(res);
  EXPECT_EQ(res->status, 401);
  // Reads check Host too: a page whose DNS name was rebound to this address reads nothing; the
  // machine's IP addresses and --allow-host names are answered.
  for (const char* h : {"attacker.example", "attacker.example:80", "127.0.0.1.nip.io"}) {
    auto rebound = anonymous.raw().Get(("/api/v1/jobs/" + id).c_str(), {{"Host", h}});
    ASSERT_TRUE(rebound);
    EXPECT_EQ(rebound->status, 403) << h;
    EXPECT_EQ(rebound->body.find(id), std::string::npos) << h;
  }
  for (const char* h : {"192.0.2.7:8080", "10.1.2.3", "[2001:db8::1]:8080", "localhost"}) {
    auto lit = anonymous.raw().Get(("/api/v1/jobs/" + id).c_str(), {{"Host", h}});
    ASSERT_TRUE(lit);
    EXPECT_EQ(lit->status, 200) << h;
  }
}

TEST(AuthTest, ATokenServerAnswersTheNamesItIsGiven) {
  TempDir dir;
  const std::string token_file = dir.path() + "/token";
  { std::ofstream(token_file) << "s3cret-token-for-tests-0123456789\n"; }
  fs::permissions(token_file, fs::perms::owner_read | fs::perms::owner_write);
  auto server = Server::Start(
      dir.path(), {1, {"--token-file", token_file, "--allow-host", "joint.lab.example"}});
  ASSERT_TRUE(server);
  Api anonymous(server->port());
  auto named = anonymous.raw().Get("/api/v1/jobs", {{"Host", "joint.lab.example:8080"}});
  ASSERT_TRUE(named);
  EXPECT_EQ(named->status, 200);
  auto other = anonymous.raw().Get("/api/v1/jobs", {{"Host", "other.example"}});
  ASSERT_TRUE(other);
  EXPECT_EQ(other->status, 403);
  // Malformed literals are names, and refused.
  for (const char* h : {"256.1.1.1", "1.2.3", "1.2.3.4.5", "[zz::1]"}) {
    auto bad = anonymous.raw().Get("/api/v1/jobs", {{"Host", h}});
    ASSERT_TRUE(bad);
    EXPECT_EQ(bad->status, 403) << h;
  }
}

TEST(AuthTest, RefusesNonLoopbackWithoutAToken) {
  TempDir dir;
  const pid_t pid = Server::Spawn(
      {JOINTLAB_BINARY, "serve", "--db", dir.path() + "/x.db", "--listen", "0.0.0.0:0"},
      dir.path() + "/log");
  int st = 0;
  ASSERT_EQ(::waitpid(pid, &st, 0), pid);
  ASSERT_TRUE(WIFEXITED(st));
  EXPECT_EQ(WEXITSTATUS(st), 2);
  std::ifstream f(dir.path() + "/log");
  std::stringstream ss;
  ss << f.rdbuf();
  EXPECT_NE(ss.str().find("without --token-file"), std::string::npos) << ss.str();
  EXPECT_FALSE(fs::exists(dir.path() + "/x.db"));  // refused before touching anything
}

TEST(AuthTest, UsageErrorsExitTwo) {
  TempDir dir;
  // A token too short to be one, or with a character a bearer token cannot carry, is refused
  // before the server starts (it could never authenticate, or is guessed).
  { std::ofstream(dir.path() + "/short") << "x\n"; }
  { std::ofstream(dir.path() + "/spaced") << "a%20b-long-enough-token-0123\n"; }
  { std::ofstream(dir.path() + "/inner") << "two words long enough 0123\n"; }
  for (const char* f : {"/short", "/spaced", "/inner"}) {
    const pid_t pid = Server::Spawn({JOINTLAB_BINARY, "serve", "--db", dir.path() + "/t.db",
                                     "--listen", "127.0.0.1:0", "--token-file", dir.path() + f},
                                    dir.path() + "/tlog");
    int st = 0;
    ASSERT_EQ(::waitpid(pid, &st, 0), pid);
    EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 2) << f;
    std::ifstream log(dir.path() + "/tlog");
    std::stringstream ls;
    ls << log.rdbuf();
    EXPECT_NE(ls.str().find("--token-file"), std::string::npos) << ls.str();
  }
  for (const std::vector<std::string>& extra :
       std::vector<std::vector<std::string>>{{"--frobnicate"},
                                             {"--workers", "257"},
                                             {"--workers", "many"},
                                             {"--listen", "127.0.0.1:99999"},
                                             {"--token-file", dir.path() + "/missing"},
                                             {"--max-body-mb", "-1"},
                                             {"--db"}}) {
    std::vector<std::string> args = {JOINTLAB_BINARY, "serve", "--listen", "127.0.0.1:0"};
    args.insert(args.end(), extra.begin(), extra.end());
    const pid_t pid = Server::Spawn(args, dir.path() + "/log");
    int st = 0;
    ASSERT_EQ(::waitpid(pid, &st, 0), pid);
    EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 2) << extra[0];
  }
}

}  // namespace
}  // namespace jltest
