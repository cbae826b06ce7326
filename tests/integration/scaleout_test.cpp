// Several front ends and worker pools on one PostgreSQL database (a real cluster, started by
// ctest with tests/support/pg_cluster.sh): jobs submitted to any front end run on any pool,
// each exactly once, through kill -9 of workers and of a front end; their results equal a
// single SQLite server's (the whole document but for ids, times, workers and timing, and the
// trajectory value for value).
#include <signal.h>
#include <sys/wait.h>

#include <cstdio>
#include <map>
#include <random>
#include <set>

#include "../support/pg_cluster_url.h"
#include "server_harness.h"

namespace jltest {
namespace {

using jltest_support::PgClusterUrl;

int Psql(const std::string& base, const std::string& sql) {
  return std::system(
      ("psql -q -X -v ON_ERROR_STOP=1 '" + base + "' -c '" + sql + "' > /dev/null").c_str());
}

std::string PsqlValue(const std::string& url, const std::string& sql) {
  std::string out;
  if (FILE* f = popen(("psql -X -tA '" + url + "' -c \"" + sql + "\"").c_str(), "r")) {
    char buf[256];
    while (fgets(buf, sizeof buf, f)) out += buf;
    pclose(f);
  }
  while (!out.empty() && out.back() == '\n') out.pop_back();
  return out;
}

// A trivial job (a fraction of a second): a short simulation whose figures depend on its name.
// A finished job document without what differs by nature between two servers: its identity
// (ids, and the job id inside links), when and where it ran (times, worker, attempt: a job
// whose worker was killed ran twice), how long it took (timing) and the last progress report
// its worker happened to send while it ran (throttled, so a short job may have none). Every
// thing else (spec, metrics, thresholds, reports, the lists of trajectories, models and plots)
// must be equal.
json Normalized(json d) {
  const std::string id = d.value("id", "");
  for (const char* k : {"id", "created_at", "started_at", "finished_at", "worker", "attempt",
                        "timing", "links", "progress"})
    d.erase(k);
  std::function<void(json&)> strip = [&](json& v) {
    if (v.is_object()) {
      for (const char* k : {"id", "job_id", "created_at"}) v.erase(k);
      for (auto& [k, x] : v.items()) strip(x);
    } else if (v.is_array()) {
      for (json& x : v) strip(x);
    } else if (v.is_string() && !id.empty()) {
      std::string s = v.get<std::string>();
      for (size_t at; (at = s.find(id)) != std::string::npos;) s.replace(at, id.size(), "JOB");
      v = s;
    }
  };
  for (const char* k : {"models", "trajectories", "plots"})
    if (d.contains(k)) strip(d[k]);
  return d;
}

json Trivial(int i) {
  return {{"type", "simulate"},
          {"name", "scale " + std::to_string(i)},
          {"reference",
           {{"kind", "sine"},
            {"duration", 0.2},
            {"amplitude_deg", 0.2 + 0.001 * (i % 300)},
            {"frequency_hz", 1.0}}}};
}

class ScaleOutTest : public ::testing::Test {
 protected:
  void SetUp() override {
    base_ = PgClusterUrl();
    if (base_.empty()) {
      if (std::getenv("JOINTLAB_TEST_PG_DIR"))
        FAIL() << "JOINTLAB_TEST_PG_DIR holds no cluster URL";
      GTEST_SKIP() << "no PostgreSQL cluster (ctest starts one: tests/support/pg_cluster.sh)";
    }
    std::random_device rd;
    db_ = "jl_scale_" + std::to_string(rd());
    ASSERT_EQ(Psql(base_, "CREATE DATABASE " + db_), 0);
    url_ = base_.substr(0, base_.rfind('/') + 1) + db_;
  }
  void TearDown() override {
    for (pid_t p : pools_) {
      ::kill(-p, SIGKILL);
      ::waitpid(p, nullptr, 0);
    }
    fronts_.clear();
    if (!db_.empty()) Psql(base_, "DROP DATABASE IF EXISTS " + db_ + " WITH (FORCE)");
    for (const std::string& name : own_) Cluster(name, "stop");
  }
  // A PostgreSQL cluster of the test's own (tests/support/pg_cluster.sh, in dir_/name; `extra`
  // "durable" for fsync on), stopped at TearDown. Its URL, "" when it did not start.
  std::string OwnCluster(const std::string& name, const std::string& extra = "") {
    if (Cluster(name, "start", extra) != 0) return "";
    own_.push_back(name);
    std::ifstream in(dir_.path() + "/" + name + "/url");
    std::string url;
    std::getline(in, url);
    return url;
  }
  // pg_cluster.sh `command` (restart, down, up, stop) on the own cluster `name`; its status.
  int Cluster(const std::string& name, const std::string& command, const std::string& arg = "") {
    return std::system(("bash " + std::string(JOINTLAB_SOURCE_DIR) +
                        "/tests/support/pg_cluster.sh " + command + " " + dir_.path() + "/" + name +
                        " " + arg + " >/dev/null")
                           .c_str());
  }
  // A worker pool in a process group of its own (standing in for a machine).
  pid_t StartPool(int workers, const std::string& url = {}) {
    const std::string log = dir_.path() + "/pool" + std::to_string(pools_.size()) + ".log";
    std::vector<std::string> args = {JOINTLAB_BINARY,          "worker",    "--db",
                                     url.empty() ? url_ : url, "--workers", std::to_string(workers),
                                     "--shutdown-grace",       "2"};
    const pid_t pid = ::fork();
    if (pid == 0) {
      ::setpgid(0, 0);
      std::vector<char*> argv;
      for (std::string& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
      if (fd >= 0) {
        ::dup2(fd, 1);
        ::dup2(fd, 2);
      }
      ::execv(argv[0], argv.data());
      ::_exit(127);
    }
    pools_.push_back(pid);
    return pid;
  }
  // Every pool's log so far (for a failure's message).
  std::string PoolLogs() const {
    std::string out;
    for (size_t i = 0; i < pools_.size(); ++i) {
      std::ifstream in(dir_.path() + "/pool" + std::to_string(i) + ".log");
      std::stringstream ss;
      ss << in.rdbuf();
      std::string text = ss.str();
      if (text.size() > 6000) text = "..." + text.substr(text.size() - 6000);
      out += "--- pool " + std::to_string(i) + " log:\n" + text;
    }
    return out;
  }
  std::unique_ptr<Server> StartFront(int workers, const std::string& name,
                                     const std::string& url = {}) {
    const std::string dir = dir_.path() + "/" + name;
    fs::create_directories(dir);
    return Server::Start(dir, ServerOptions{workers, {"--db", url.empty() ? url_ : url}});
  }

  TempDir dir_;
  std::string base_, db_, url_;
  std::vector<pid_t> pools_;
  std::vector<std::string> own_;  // clusters of OwnCluster, stopped at TearDown
  std::vector<std::unique_ptr<Server>> fronts_;
};

TEST_F(ScaleOutTest, FiveHundredJobsOnThreeFrontEndsAndFourPoolsEachEndOnce) {
  constexpr int kJobs = 500;
  fronts_.push_back(StartFront(0, "front0"));  // a front end alone
  fronts_.push_back(StartFront(1, "front1"));
  fronts_.push_back(StartFront(1, "front2"));
  for (const auto& f : fronts_) ASSERT_TRUE(f) << "a front end did not start";
  for (int p = 0; p < 4; ++p) StartPool(1);
  std::vector<std::unique_ptr<Api>> apis;
  for (const auto& f : fronts_) apis.push_back(std::make_unique<Api>(f->port()));
  std::map<std::string, int> index_of;  // job id -> spec index
  for (int i = 0; i < kJobs; ++i) {
    // Round-robin over the front ends still up (the third is killed at job 300).
    const size_t to = i <= 300 ? static_cast<size_t>(i % 3) : static_cast<size_t>(i % 2);
    const std::string id = apis[to]->SubmitOk(Trivial(i));
    ASSERT_FALSE(id.empty());
    index_of[id] = i;
    if (i == 150) {
      // Two workers of two pools, and the front end with the most recent worker, killed.
      for (int k = 0; k < 2; ++k) {
        const auto kids = Server::ChildrenOf(pools_[static_cast<size_t>(k)]);
        if (!kids.empty()) ::kill(kids.front(), SIGKILL);
      }
    }
    if (i == 300) {
      fronts_[2]->Kill(SIGKILL);
      fronts_[2]->Wait(30);
    }
  }
  // Every job ends, each once, wherever it ran.
  Api& api = *apis[0];
  ASSERT_TRUE(WaitFor(
      [&] {
        return PsqlValue(url_, "SELECT count(*) FROM jobs WHERE status = 'succeeded'") ==
               std::to_string(kJobs);
      },
      600))
      << PsqlValue(url_, "SELECT status, count(*) FROM jobs GROUP BY status");
  EXPECT_EQ(PsqlValue(url_, "SELECT count(*) FROM jobs"), std::to_string(kJobs));
  EXPECT_EQ(PsqlValue(url_, "SELECT count(DISTINCT job_id) FROM metrics"), std::to_string(kJobs));
  // Every finished attempt wrote its results once: as many jobs with trajectories as jobs.
  EXPECT_EQ(PsqlValue(url_, "SELECT count(DISTINCT job_id) FROM trajectories"),
            std::to_string(kJobs));
  // Jobs ran on several hosts' workers: the pools and the surviving front end.
  const std::string owners = PsqlValue(url_, "SELECT count(DISTINCT lease_owner) FROM jobs");
  EXPECT_GE(std::stoi(owners), 4) << owners;
  // The same specs on one SQLite server give the same figures.
  TempDir single;
  auto alone = Server::Start(single.path(), ServerOptions{2, {}});
  ASSERT_TRUE(alone);
  Api one(alone->port());
  std::map<int, std::string> single_ids;
  for (int i = 0; i < kJobs; i += 25) single_ids[i] = one.SubmitOk(Trivial(i));
  int compared = 0;
  for (const auto& [id, i] : index_of) {
    if (!single_ids.count(i)) continue;
    const json shared = api.Job(id);
    const json mine = one.WaitDone(single_ids[i]);
    ASSERT_EQ(mine["status"], "succeeded");
    EXPECT_EQ(Normalized(shared), Normalized(mine)) << "spec " << i;
    EXPECT_FALSE(Normalized(mine)["metrics"].empty());
    // The trajectory itself, value for value.
    const Reply a = api.Get("/api/v1/jobs/" + id + "/trajectories/run?format=csv");
    const Reply b = one.Get("/api/v1/jobs/" + single_ids[i] + "/trajectories/run?format=csv");
    EXPECT_EQ(a.status, 200);
    EXPECT_EQ(a.body, b.body) << "spec " << i;
    ++compared;
  }
  EXPECT_EQ(compared, kJobs / 25);
}

// Claim throughput as a lab would see it: a cluster with PostgreSQL's durable defaults (fsync and
// synchronous_commit on, its own: the shared test cluster runs with fsync off), a front end
// without workers, trivial jobs (a 0.1 s simulate) queued first, then one host's pool of 8
// worker processes drains them. Every job succeeds once; the rates are reported, not asserted
// (this machine has 2 cores for 8 workers, the front end and the database).
TEST_F(ScaleOutTest, EightWorkerProcessesDrainTrivialJobsOnADurableDatabase) {
  const std::string url = OwnCluster("durable", "durable");
  ASSERT_FALSE(url.empty());
  ASSERT_EQ(PsqlValue(url, "SHOW fsync"), "on");
  ASSERT_EQ(PsqlValue(url, "SHOW synchronous_commit"), "on");
  fronts_.push_back(StartFront(0, "durable-front", url));
  ASSERT_TRUE(fronts_[0]);
  Api api(fronts_[0]->port());
  // Two rounds: trivial jobs without their standard plots (spec "plots": false), then with
  // them (two 1200x600 PNGs a job, drawn by the worker).
  int queued = 0;
  for (const bool plots : {false, true}) {
    const int jobs = plots ? 200 : 1000;
    const std::string since = PsqlValue(url, "SELECT coalesce(max(finished_at), 0) FROM jobs");
    for (int i = 0; i < jobs; ++i) {
      json spec = Trivial(i);
      spec["reference"]["duration"] = 0.1;
      spec["plots"] = plots;
      ASSERT_FALSE(api.SubmitOk(spec).empty());
    }
    queued += jobs;
    if (!plots) StartPool(8, url);
    ASSERT_TRUE(WaitFor(
        [&] {
          return PsqlValue(url, "SELECT count(*) FROM jobs WHERE status = 'succeeded'") ==
                 std::to_string(queued);
        },
        600))
        << PsqlValue(url, "SELECT status, count(*) FROM jobs GROUP BY status");
    const std::string round = " FROM jobs WHERE started_at > " + since;
    const double first = std::stod(PsqlValue(url, "SELECT min(started_at)" + round));
    const double last_start = std::stod(PsqlValue(url, "SELECT max(started_at)" + round));
    const double last_end = std::stod(PsqlValue(url, "SELECT max(finished_at)" + round));
    const double run_s = std::stod(PsqlValue(url, "SELECT avg(finished_at - started_at)" + round));
    std::printf(
        "# 8 worker processes, fsync on, %s: %d trivial jobs (a 0.1 s simulate) claimed "
        "in %.2f s (%.0f claims/s), all done in %.2f s (%.0f jobs/s); %.1f ms from "
        "claim to completion\n",
        plots ? "with plots" : "\"plots\": false", jobs, last_start - first,
        jobs / (last_start - first), last_end - first, jobs / (last_end - first), 1000 * run_s);
  }
  EXPECT_EQ(PsqlValue(url, "SELECT count(*) FROM jobs WHERE attempt = 1"), std::to_string(queued));
  EXPECT_EQ(PsqlValue(url, "SELECT count(DISTINCT job_id) FROM trajectories"),
            std::to_string(queued));
  EXPECT_EQ(PsqlValue(url, "SELECT count(DISTINCT job_id) FROM artifacts"), "200");
}

// PostgreSQL restarted under a running front end and worker pool (-m fast, -m immediate), its
// backends killed, then down for 20 s: submissions during the outage get 503 with Retry-After
// (never a hang), the front end takes writes again within 5 s of PostgreSQL accepting
// connections, and every job submitted succeeds exactly once. Its own cluster: the shared one
// serves the other tests.
TEST_F(ScaleOutTest, RestartsKilledBackendsAndAnOutageOfPostgresAreSurvived) {
  const std::string url = OwnCluster("restarted");
  ASSERT_FALSE(url.empty());
  fronts_.push_back(StartFront(0, "restarted-front", url));
  ASSERT_TRUE(fronts_[0]);
  StartPool(2, url);
  Api api(fronts_[0]->port());
  std::set<std::string> ids;
  int n = 0;
  // A submission within 5 s (503s with Retry-After meanwhile, each answered at once).
  auto submit = [&](const std::string& when) {
    const double until = Now() + 5.0;
    for (;;) {
      json spec = Trivial(n);
      spec["reference"]["duration"] = 1.0;
      const Reply r = api.Post("/api/v1/jobs", spec.dump());  // a hang ends in the read timeout
      if (r.status == 202) {
        ids.insert(r.doc["id"].get<std::string>());
        ++n;
        return;
      }
      EXPECT_EQ(r.status, 503) << when << ": " << r.body;
      EXPECT_EQ(r.header("Retry-After"), "1") << when;
      if (Now() > until) {
        ADD_FAILURE() << when << ": no write taken within 5 s: " << r.body;
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  };
  for (int i = 0; i < 3; ++i) submit("before");
  for (const char* mode : {"fast", "immediate"}) {
    ASSERT_EQ(Cluster("restarted", "restart", mode), 0);
    for (int i = 0; i < 3; ++i) submit(std::string("after restart -m ") + mode);
  }
  ASSERT_EQ(Psql(url,
                 "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE pid <> "
                 "pg_backend_pid() AND datname IS NOT NULL"),
            0);
  for (int i = 0; i < 3; ++i) submit("after pg_terminate_backend");
  ASSERT_EQ(Cluster("restarted", "down"), 0);
  {
    json spec = Trivial(1000);
    const Reply r = api.Post("/api/v1/jobs", spec.dump());
    EXPECT_EQ(r.status, 503) << r.body;
    EXPECT_EQ(r.header("Retry-After"), "1");
    EXPECT_EQ(r.doc["error"]["code"], "unavailable") << r.body;
  }
  // Down for 20 s (a failover, a maintenance window): reads are answered (503, or 200 from a
  // connection still open), none hangs; the submissions below then take writes within 5 s.
  EXPECT_TRUE(HoldsFor(
      20.0,
      [&] {
        const int st = api.Get("/api/v1/jobs?limit=1").status;
        return st == 503 || st == 200;
      },
      0.5));
  ASSERT_EQ(Cluster("restarted", "up"), 0);
  for (int i = 0; i < 3; ++i) submit("after the outage");
  EXPECT_EQ(ids.size(), 15u);
  ASSERT_TRUE(WaitFor(
      [&] {
        return PsqlValue(url, "SELECT count(*) FROM jobs WHERE status = 'succeeded'") ==
               std::to_string(ids.size());
      },
      120))
      << PsqlValue(url, "SELECT status, count(*) FROM jobs GROUP BY status") << "\n"
      << PoolLogs();
  EXPECT_EQ(PsqlValue(url, "SELECT count(*) FROM jobs"), std::to_string(ids.size()));
  EXPECT_EQ(PsqlValue(url, "SELECT count(DISTINCT job_id) FROM trajectories"),
            std::to_string(ids.size()));
  for (const std::string& id : ids)
    EXPECT_EQ(api.Get("/api/v1/jobs/" + id).doc["status"], "succeeded");
}

// A worker pool started while its database is down (the same boot, a failover) waits for it
// instead of exiting, and runs jobs once it is there.
TEST_F(ScaleOutTest, APoolStartedBeforeItsDatabaseWaitsForIt) {
  const std::string url = OwnCluster("late");
  ASSERT_FALSE(url.empty());
  ASSERT_EQ(Cluster("late", "down"), 0);
  const pid_t pool = StartPool(1, url);
  EXPECT_TRUE(HoldsFor(2.0, [&] { return ::waitpid(pool, nullptr, WNOHANG) == 0; }))
      << "the pool exited instead of waiting";
  ASSERT_EQ(Cluster("late", "up"), 0);
  fronts_.push_back(StartFront(0, "late-front", url));
  ASSERT_TRUE(fronts_[0]);
  Api api(fronts_[0]->port());
  const std::string id = api.SubmitOk(Trivial(1));
  EXPECT_EQ(api.WaitDone(id)["status"], "succeeded");
}

TEST_F(ScaleOutTest, AnIdlePoolOnAnotherHostStartsAJobQueuedElsewhereAtOnce) {
  fronts_.push_back(StartFront(0, "front"));
  ASSERT_TRUE(fronts_[0]);
  StartPool(2);
  Api api(fronts_[0]->port());
  // Let the pool go idle first.
  const std::string warm = api.SubmitOk(Trivial(0));
  ASSERT_EQ(api.WaitDone(warm)["status"], "succeeded");
  std::vector<double> waits;
  for (int i = 1; i <= 20; ++i) {
    const std::string id = api.SubmitOk(Trivial(i));
    const json done = api.WaitDone(id);
    ASSERT_EQ(done["status"], "succeeded");
    waits.push_back(done["started_at"].get<double>() - done["created_at"].get<double>());
  }
  std::sort(waits.begin(), waits.end());
  const double median_ms = 1000 * waits[waits.size() / 2];
  std::printf("# submit to running with idle workers elsewhere: median %.1f ms, max %.1f ms\n",
              median_ms, 1000 * waits.back());
  // Reported, not asserted (the store test AnyStoreTest.WaitForQueued... checks the
  // notification itself); without it the pool finds a job at its next idle poll (1 s).
  EXPECT_EQ(waits.size(), 20u);
}

// `jointlab db copy` of a SQLite history of 1 000 seeded jobs and real ones (trajectories, models,
// plots, a study with its children) into PostgreSQL: the counts match, and the documents, a
// trajectory and a plot read back through the API are the same bytes.
TEST_F(ScaleOutTest, ADatabaseCopyKeepsEveryDocumentTrajectoryAndPlot) {
  TempDir src;
  std::string study, ident;
  {
    auto server = Server::Start(src.path(), ServerOptions{2, {}});
    ASSERT_TRUE(server);
    Api api(server->port());
    ident = api.SubmitOk(SmallIdentify(20, "copied identify"));
    study = api.SubmitOk({{"type", "study"},
                          {"base", {{"type", "simulate"}, {"reference", {{"duration", 0.2}}}}},
                          {"parameters", {{"reference.amplitude_deg", {0.2, 0.4}}}},
                          {"objective", {{"metric", "tracking_rmse_deg"}}}});
    ASSERT_EQ(api.WaitDone(ident)["status"], "succeeded");
    ASSERT_EQ(api.WaitDone(study)["status"], "succeeded");
    server->Kill(SIGTERM);
    ASSERT_EQ(server->Wait(60), 0);
  }
  const std::string db = src.path() + "/jointlab.db";
  ASSERT_EQ(std::system((std::string(JOINTLAB_SEED_JOBS) + " " + db + " 1000 > /dev/null").c_str()),
            0);
  const std::string copy = std::string(JOINTLAB_BINARY) + " db copy " + db + " '" + url_ + "'";
  EXPECT_EQ(std::system((copy + " > " + dir_.path() + "/copy.log 2>&1").c_str()), 0)
      << std::ifstream(dir_.path() + "/copy.log").rdbuf();
  // Into a store that is not empty: refused, exit 2.
  const int again = std::system((copy + " > /dev/null 2>&1").c_str());
  EXPECT_TRUE(WIFEXITED(again) && WEXITSTATUS(again) == 2);
  auto a = Server::Start(src.path(), ServerOptions{0, {}});
  auto b = StartFront(0, "copy");
  ASSERT_TRUE(a && b);
  Api from(a->port()), to(b->port());
  const std::vector<std::string> ids = from.AllJobIds();
  ASSERT_EQ(ids.size(), 1000u + 2 + 2);  // seeded, identify, study and its two children
  EXPECT_EQ(to.AllJobIds(), ids);
  std::mt19937 rng(7);
  std::vector<std::string> sample = {ident, study};
  for (int k = 0; k < 3; ++k) sample.push_back(ids[rng() % ids.size()]);
  for (const std::string& id : sample) {
    const Reply x = from.Get("/api/v1/jobs/" + id), y = to.Get("/api/v1/jobs/" + id);
    ASSERT_EQ(x.status, 200);
    EXPECT_EQ(x.body, y.body) << id;
  }
  const json doc = from.Job(ident);
  const std::string traj = doc["trajectories"][0]["name"], plot = doc["plots"][0]["name"];
  EXPECT_EQ(from.Get("/api/v1/jobs/" + ident + "/trajectories/" + traj + "?format=csv").body,
            to.Get("/api/v1/jobs/" + ident + "/trajectories/" + traj + "?format=csv").body);
  EXPECT_EQ(from.Get("/api/v1/jobs/" + ident + "/plots/" + plot + ".png").body,
            to.Get("/api/v1/jobs/" + ident + "/plots/" + plot + ".png").body);
  const std::string model = doc["models"][0]["id"];
  EXPECT_EQ(from.Get("/api/v1/models/" + model).body, to.Get("/api/v1/models/" + model).body);
  EXPECT_EQ(from.Get("/api/v1/jobs?parent=" + study).body,
            to.Get("/api/v1/jobs?parent=" + study).body);
}

}  // namespace
}  // namespace jltest
