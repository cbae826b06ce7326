// The CI outputs without a server: JUnit XML, badges, the Prometheus text, and the event hub
// against a store of its own.
#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <thread>

#include "ci_reports.h"
#include "codecs.h"
#include "events.h"
#include "jointlab/storage/sqlite_store.h"

namespace jointlab::api {
namespace {

using nlohmann::json;

size_t Count(const std::string& s, const std::string& what) {
  size_t n = 0;
  for (size_t p = s.find(what); p != std::string::npos; p = s.find(what, p + 1)) ++n;
  return n;
}

json Finished(const std::string& status) {
  return {
      {"id", "01abc"},       {"type", "experiment"}, {"name", "a <b> & \"c\""},  {"status", status},
      {"started_at", 100.0}, {"finished_at", 112.5}, {"metrics", json::object()}};
}

TEST(JunitTest, OneCasePerThresholdFailureWhenMissed) {
  json j = Finished("succeeded");
  j["metrics"] = {{"rknn_accuracy", 0.97}, {"tracking_settled_max_error_deg", 0.03}};
  j["thresholds"] = {
      {"rknn_accuracy", {{"kind", "min"}, {"limit", 0.96}, {"value", 0.97}, {"passed", true}}},
      {"tracking_settled_max_error_deg",
       {{"kind", "max"}, {"limit", 0.025}, {"value", 0.03}, {"passed", false}}}};
  const std::string x = JunitXml(j, "http://h/api/v1/jobs/01abc");
  EXPECT_EQ(x.rfind("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<testsuites", 0), 0u);
  EXPECT_NE(x.find("tests=\"2\" failures=\"1\" errors=\"0\""), std::string::npos) << x;
  EXPECT_EQ(Count(x, "<testcase "), 2u);
  EXPECT_EQ(Count(x, "<failure "), 1u);
  EXPECT_NE(x.find("name=\"rknn_accuracy &gt;= 0.96\""), std::string::npos);
  EXPECT_NE(x.find("name=\"tracking_settled_max_error_deg &lt;= 0.025\""), std::string::npos);
  EXPECT_NE(x.find("is above the limit 0.025 deg"), std::string::npos) << x;
  EXPECT_NE(x.find("a &lt;b&gt; &amp; &quot;c&quot;"), std::string::npos) << "names escaped";
  EXPECT_NE(x.find("time=\"12.5\""), std::string::npos);
}

TEST(JunitTest, ErrorsWhenTheJobFailedAndOneCaseWithoutThresholds) {
  json j = Finished("failed");
  j["error"] = {{"code", "invalid_argument"}, {"field", "data"}, {"message", "too short"}};
  j["spec"] = {{"thresholds", {{"rknn_accuracy", 0.9}, {"rknn_max_error_deg", 0.02}}}};
  const std::string x = JunitXml(j, "u");
  EXPECT_NE(x.find("tests=\"2\" failures=\"0\" errors=\"2\""), std::string::npos) << x;
  EXPECT_NE(x.find("the job failed: data: too short"), std::string::npos);
  EXPECT_NE(x.find("name=\"rknn_accuracy &gt;= 0.9\""), std::string::npos) << "kind from the name";

  json plain = Finished("succeeded");
  const std::string y = JunitXml(plain, "u");
  EXPECT_NE(y.find("tests=\"1\" failures=\"0\" errors=\"0\""), std::string::npos) << y;
  json cancelled = Finished("cancelled");
  EXPECT_NE(JunitXml(cancelled, "u").find("errors=\"1\""), std::string::npos);
}

TEST(BadgeTest, StatusOrMetricLegibleAndEscaped) {
  const std::string s = BadgeSvg("a<b", "x&y", "#123456");
  EXPECT_EQ(s.rfind("<svg xmlns=\"http://www.w3.org/2000/svg\"", 0), 0u);
  EXPECT_NE(s.find("height=\"20\""), std::string::npos);
  EXPECT_NE(s.find("<title>a&lt;b: x&amp;y</title>"), std::string::npos) << s;
  EXPECT_NE(s.find("#123456"), std::string::npos);

  json j = Finished("succeeded");
  j["metrics"] = {{"rknn_accuracy", 0.9712}};
  j["thresholds"] = {{"rknn_accuracy", {{"kind", "min"}, {"limit", 0.96}, {"passed", true}}}};
  const std::string m = JobBadgeSvg(j, "rknn_accuracy");
  EXPECT_NE(m.find("97.1 %"), std::string::npos) << m;
  EXPECT_NE(m.find("#2e8540"), std::string::npos);
  EXPECT_NE(JobBadgeSvg(Finished("failed"), "").find(">failed</text>"), std::string::npos);
  EXPECT_NE(JobBadgeSvg(j, "nope").find("not reported"), std::string::npos);
  // A study's constraint: judged on the best configuration, not a metric of the study itself.
  json study = Finished("succeeded");
  study["metrics"] = {{"study_best_objective", 0.0042}};
  study["thresholds"] = {
      {"improvement", {{"kind", "min"}, {"limit", 0.5}, {"passed", true}, {"value", 0.948}}}};
  const std::string b = JobBadgeSvg(study, "improvement");
  EXPECT_NE(b.find("94.8 %"), std::string::npos) << b;
  EXPECT_EQ(b.find("not reported"), std::string::npos) << b;
  EXPECT_NE(b.find("#2e8540"), std::string::npos) << b;
}

TEST(MetricTextTest, Units) {
  EXPECT_EQ(MetricText("rknn_accuracy", 0.9712), "97.1 %");
  EXPECT_EQ(MetricText("improvement", 0.75), "75 %");
  EXPECT_EQ(MetricText("tracking_rmse_deg", 0.0061234), "0.006123 deg");
  EXPECT_EQ(MetricText("rknn_fit_percent", 93.58), "93.58 %");
  EXPECT_EQ(MetricText("total_s", 1.5), "1.5 s");
}

TEST(PrometheusTest, EveryFamilyWithHelpTypeAndCumulativeBuckets) {
  ServerMetrics m;
  m.duration_bounds = {1, 10};
  m.jobs.by_status_type[{"succeeded", "simulate"}] = 3;
  storage::JobStatistics::Durations d;
  d.le = {1, 3};
  d.count = 3;
  d.sum_seconds = 7.5;
  m.jobs.durations_by_type["simulate"] = d;
  m.queue_depth = 2;
  m.workers_busy = 1;
  m.workers_idle = 3;
  m.version = "0.1.0";
  m.requests[{"/api/v1/jobs/{id}", "GET", 404}] = 5;
  const std::string t = PrometheusText(m);
  for (const char* family : {"jointlab_jobs", "jointlab_queue_depth", "jointlab_workers",
                             "jointlab_job_duration_seconds", "jointlab_http_requests_total",
                             "jointlab_event_streams", "jointlab_build_info"}) {
    EXPECT_NE(t.find(std::string("# HELP ") + family + " "), std::string::npos) << family;
    EXPECT_NE(t.find(std::string("# TYPE ") + family + " "), std::string::npos) << family;
  }
  EXPECT_NE(t.find("jointlab_jobs{status=\"succeeded\",type=\"simulate\"} 3\n"), std::string::npos);
  EXPECT_NE(t.find("jointlab_jobs{status=\"queued\",type=\"experiment\"} 0\n"), std::string::npos);
  EXPECT_NE(t.find("jointlab_job_duration_seconds_bucket{type=\"simulate\",le=\"1\"} 1\n"),
            std::string::npos)
      << t;
  EXPECT_NE(t.find("jointlab_job_duration_seconds_bucket{type=\"simulate\",le=\"+Inf\"} 3\n"),
            std::string::npos);
  EXPECT_NE(t.find("jointlab_job_duration_seconds_sum{type=\"simulate\"} 7.5\n"),
            std::string::npos);
  EXPECT_NE(t.find("jointlab_job_duration_seconds_count{type=\"identify\"} 0\n"),
            std::string::npos);
  EXPECT_NE(t.find("jointlab_http_requests_total{route=\"/api/v1/jobs/{id}\",method=\"GET\","
                   "code=\"404\"} 5\n"),
            std::string::npos);
  EXPECT_NE(t.find("jointlab_workers{state=\"idle\"} 3\n"), std::string::npos);
}

// The server's own memory: what the process reads of itself, and only what it could read.
TEST(PrometheusTest, TheServersMemoryAndItsAllocatorAreGaugesWhenKnown) {
  const ProcessMemory now = ReadProcessMemory();
  EXPECT_GT(now.resident, 0);
  EXPECT_GT(now.anonymous, 0);
  ServerMetrics none;
  EXPECT_EQ(PrometheusText(none).find("heap"), std::string::npos);  // unknown: left out
  if (now.heap_in_use < 0) GTEST_SKIP() << "not glibc's allocator (a sanitizer build)";
  EXPECT_GT(now.heap_in_use, 0);
  EXPECT_GE(now.heap_free, 0);
  EXPECT_GE(now.heap_arenas, 1);
  // A large block is counted in use while held, in its own map.
  std::vector<char> big(64 << 20, 1);
  const ProcessMemory held = ReadProcessMemory();
  EXPECT_GE(held.heap_in_use - now.heap_in_use, 60 << 20);
  EXPECT_GE(held.heap_mmapped - now.heap_mmapped, 60 << 20);
  EXPECT_EQ(big[12345], 1);
  ServerMetrics m;
  m.memory = now;
  const std::string t = PrometheusText(m);
  EXPECT_NE(t.find("# TYPE process_resident_memory_bytes gauge\nprocess_resident_memory_bytes " +
                   std::to_string(now.resident) + "\n"),
            std::string::npos)
      << t;
  EXPECT_NE(t.find("jointlab_heap_in_use_bytes " + std::to_string(now.heap_in_use) + "\n"),
            std::string::npos);
  EXPECT_NE(t.find("jointlab_heap_arenas "), std::string::npos);
}

// Small blocks freed in a thread's arena stay resident until the allocator is asked to give
// them back; the server asks every half minute.
TEST(ProcessMemoryTest, FreedHeapGoesBackToTheSystemWhenAsked) {
  if (ReturnFreedMemory() < 0) GTEST_SKIP() << "not glibc's allocator (a sanitizer build)";
  int64_t held = 0, freed = 0;
  std::thread t([&] {
    std::vector<char*> blocks;
    for (int i = 0; i < 4096; ++i) {  // 64 MiB of 16 KiB blocks: heap, not maps of their own
      char* b = static_cast<char*>(std::malloc(16 << 10));
      std::memset(b, 1, 16 << 10);
      blocks.push_back(b);
    }
    // Freed in allocation order but the last: the arena's top stays in use, so nothing is
    // trimmed on its own.
    for (size_t i = 0; i + 1 < blocks.size(); ++i) std::free(blocks[i]);
    held = ReadProcessMemory().resident;
    ReturnFreedMemory();
    freed = ReadProcessMemory().resident;
    std::free(blocks.back());
  });
  t.join();
  EXPECT_GT(held - freed, 32 << 20) << "resident " << held << " -> " << freed;
}

// A large block freed once no longer raises the threshold: the next one of its size has a map of
// its own too, and its pages leave when it is freed.
TEST(ProcessMemoryTest, LargeBlocksStayOutOfTheHeapOnceTheThresholdIsFixed) {
  if (!KeepLargeBlocksOutOfTheHeap()) GTEST_SKIP() << "not glibc's allocator";
  constexpr size_t kBig = 12u << 20;
  for (int round = 0; round < 2; ++round) {
    const ProcessMemory before = ReadProcessMemory();
    char* b = static_cast<char*>(std::malloc(kBig));
    std::memset(b, 1, kBig);
    const ProcessMemory held = ReadProcessMemory();
    EXPECT_GE(held.heap_mmapped - before.heap_mmapped, static_cast<int64_t>(kBig)) << round;
    std::free(b);
    const ProcessMemory after = ReadProcessMemory();
    EXPECT_LT(after.resident, held.resident - static_cast<int64_t>(kBig / 2)) << round;
  }
}

// With the arenas limited, threads that allocate at once share them instead of taking one each
// (the server sets the limit before its threads start).
TEST(ProcessMemoryTest, ThreadsShareTheLimitedArenas) {
  if (!LimitArenas(2)) GTEST_SKIP() << "not glibc's allocator";
  const int64_t before = ReadProcessMemory().heap_arenas;
  std::atomic<int> ready{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < 8; ++t)
    threads.emplace_back([&] {
      ++ready;
      while (ready < 8) std::this_thread::yield();
      for (int i = 0; i < 20000; ++i) {
        void* p = std::malloc(64 + (i % 7) * 32);
        std::memset(p, 1, 64);
        std::free(p);
      }
    });
  for (auto& t : threads) t.join();
  EXPECT_LE(ReadProcessMemory().heap_arenas, std::max<int64_t>(before, 2));
}

// --- The event hub ------------------------------------------------------------------------------

class EventHubTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("jointlab_events_" + std::to_string(::getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::create_directories(dir_);
    path_ = (dir_ / "j.db").string();
    auto s = storage::OpenSqliteStore(path_);
    ASSERT_TRUE(s.ok()) << s.status().ToString();
    store_ = std::move(*s);
  }
  void TearDown() override {
    hub_.reset();
    store_.reset();
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }
  EventHubOptions Options(int streams = 2) {
    EventHubOptions o;
    o.db_path = path_;
    o.poll_seconds = 0.02;
    o.max_streams = streams;
    o.summarize = [](const storage::JobRecord& j, storage::Store&) {
      return "{\"id\":\"" + j.id + "\",\"status\":\"" + j.status + "\"}";
    };
    return o;
  }
  storage::JobRecord NewJob(const std::string& name) {
    storage::NewJob n;
    n.type = "simulate";
    n.name = name;
    n.spec_json = "{}";
    auto r = store_->CreateJob(n);
    EXPECT_TRUE(r.ok());
    return r.ok() ? *r : storage::JobRecord{};
  }
  // Events of `s` until one named `name` about `id` arrives (or 30 s).
  bool Await(EventStream& s, const std::string& name, const std::string& id) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (std::chrono::steady_clock::now() < end) {
      bool ended = false;
      for (const JobEvent& e : s.Next(0.2, ended))
        if (e.name == name && e.job_id == id) return true;
      if (ended) return false;
    }
    return false;
  }
  std::filesystem::path dir_;
  std::string path_;
  std::unique_ptr<storage::Store> store_;
  std::unique_ptr<EventHub> hub_;
};

TEST_F(EventHubTest, PublishedAndPolledEventsReachTheirStreams) {
  auto hub = EventHub::Create(Options());
  ASSERT_TRUE(hub.ok()) << hub.status().ToString();
  hub_ = std::move(*hub);
  auto all = hub_->Open("");
  ASSERT_TRUE(all);
  const storage::JobRecord a = NewJob("a");
  auto only_b = hub_->Open("nobody");
  ASSERT_TRUE(only_b);
  EXPECT_FALSE(hub_->Open("")) << "max_streams is 2";
  EXPECT_EQ(hub_->OpenStreams(), 2);
  hub_->Publish("job_created", a, *store_);
  EXPECT_TRUE(Await(*all, "job_created", a.id));
  // The poller sees the job start and end (the store written by "another process").
  auto claimed = store_->ClaimNextJob("w", 30, 1e9);
  ASSERT_TRUE(claimed.ok() && claimed->has_value());
  EXPECT_TRUE(Await(*all, "job_updated", a.id));
  storage::JobOutcome o;
  o.status = storage::kStatusSucceeded;
  ASSERT_TRUE(store_->CompleteJob(a.id, 1, o).ok());
  EXPECT_TRUE(Await(*all, "job_finished", a.id));
  bool ended = false;
  EXPECT_TRUE(only_b->Next(0.05, ended).empty()) << "a stream of another job sees none";
  only_b.reset();
  EXPECT_TRUE(hub_->Open("")) << "a closed stream frees its slot";
}

TEST_F(EventHubTest, AJobThatEndsBetweenTwoPollsStillFinishes) {
  // Claimed and completed right away: whether a poll saw it running or not, it finishes.
  auto hub = EventHub::Create(Options());
  ASSERT_TRUE(hub.ok());
  hub_ = std::move(*hub);
  auto t = hub_->Open("");
  const storage::JobRecord b = NewJob("between polls");
  hub_->Publish("job_created", b, *store_);
  auto c = store_->ClaimNextJob("w", 30, 1e9);
  ASSERT_TRUE(c.ok() && c->has_value());
  storage::JobOutcome done;
  done.status = storage::kStatusSucceeded;
  ASSERT_TRUE(store_->CompleteJob(b.id, 1, done).ok());
  EXPECT_TRUE(Await(*t, "job_finished", b.id));
}

// The ring is bounded by bytes as well as by count: large events push the old ones out, and a
// stream that fell behind them hears `resync` first, then what the ring still holds.
TEST_F(EventHubTest, TheRingHoldsAtMostItsBytesAndABehindStreamHearsResync) {
  EventHubOptions o = Options();
  o.ring_bytes = 16u << 10;
  const std::string big(4000, 'x');
  o.summarize = [&big](const storage::JobRecord& j, storage::Store&) {
    return "{\"id\":\"" + j.id + "\",\"pad\":\"" + big + "\"}";
  };
  auto hub = EventHub::Create(o);
  ASSERT_TRUE(hub.ok()) << hub.status().ToString();
  hub_ = std::move(*hub);
  auto s = hub_->Open("");
  ASSERT_TRUE(s);
  std::vector<std::string> ids;
  for (int i = 0; i < 20; ++i) {
    const storage::JobRecord j = NewJob("big " + std::to_string(i));
    ids.push_back(j.id);
    hub_->Publish("job_created", j, *store_);
  }
  bool ended = false;
  std::vector<JobEvent> got = s->Next(0.5, ended);
  ASSERT_FALSE(got.empty());
  EXPECT_EQ(got.front().name, "resync");
  std::vector<std::string> created;
  for (const JobEvent& e : got)
    if (e.name == "job_created") created.push_back(e.job_id);
  ASSERT_FALSE(created.empty());
  EXPECT_LE(created.size(), 4u) << "16 KiB hold at most four 4 KB events";
  EXPECT_EQ(created.back(), ids.back()) << "the newest is kept";
  o.ring_bytes = 1000;
  EXPECT_EQ(EventHub::Create(o).status().field(), "ring_bytes");
}

TEST_F(EventHubTest, ShutdownEndsStreamsAndRefusesNewOnes) {
  auto hub = EventHub::Create(Options());
  ASSERT_TRUE(hub.ok());
  hub_ = std::move(*hub);
  auto s = hub_->Open("");
  std::thread stopper([this] {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    hub_->Shutdown();
  });
  bool ended = false;
  while (!ended) s->Next(10.0, ended);
  stopper.join();
  EXPECT_TRUE(ended);
  EXPECT_FALSE(hub_->Open(""));
  s.reset();
}

TEST_F(EventHubTest, OptionsAreValidated) {
  auto o = Options();
  o.max_streams = 0;
  EXPECT_EQ(EventHub::Create(o).status().field(), "max_streams");
  o = Options();
  o.summarize = nullptr;
  EXPECT_EQ(EventHub::Create(o).status().field(), "summarize");
}

}  // namespace
}  // namespace jointlab::api
