// Cancellation, crashes and restarts, graceful shutdown, and many clients at once.
#include <atomic>
#include <chrono>
#include <fstream>
#include <mutex>
#include <set>
#include <thread>

#include <sqlite3.h>

#include "jointlab/storage/sqlite_store.h"
#include "server_harness.h"

namespace jltest {
namespace {

std::string StatusOf(const json& j) {
  return j.is_object() ? j.value("status", "") : "";
}

// What SQLite's PRAGMA integrity_check says of the database file at `path` ("ok" when sound).
std::string IntegrityCheck(const std::string& path) {
  sqlite3* h = nullptr;
  if (sqlite3_open(path.c_str(), &h) != SQLITE_OK) return "cannot open " + path;
  std::string integrity;
  sqlite3_exec(
      h, "PRAGMA integrity_check",
      [](void* out, int, char** v, char**) {
        *static_cast<std::string*>(out) += v[0] ? v[0] : "";
        return 0;
      },
      &integrity, nullptr);
  sqlite3_close(h);
  return integrity;
}

TEST(CancelTest, QueuedJobIsCancelledAtOnce) {
  TempDir dir;
  auto server = Server::Start(dir.path(), {1, {}});
  ASSERT_TRUE(server);
  Api api(server->port());
  // One worker, busy with a long job: the next one stays queued.
  const std::string busy = api.SubmitOk(LongIdentify());
  api.WaitRunning(busy);
  const std::string queued = api.SubmitOk(FastSpec());
  EXPECT_EQ(StatusOf(api.Job(queued)), "queued");
  Reply c = api.Post("/api/v1/jobs/" + queued + "/cancel", "");
  ASSERT_EQ(c.status, 200) << c.body;
  EXPECT_EQ(c.doc["status"], "cancelled");
  EXPECT_EQ(c.doc["error"]["code"], "cancelled");
  // Cancelling again: it has finished.
  Reply again = api.Post("/api/v1/jobs/" + queued + "/cancel", "");
  EXPECT_EQ(again.status, 409);
  EXPECT_EQ(again.doc["error"]["code"], "conflict");
  EXPECT_EQ(api.Post("/api/v1/jobs/0000000000zzzzzzzzzzzzzzzz/cancel", "").status, 404);
  api.Post("/api/v1/jobs/" + busy + "/cancel", "");
  EXPECT_EQ(StatusOf(api.WaitDone(busy)), "cancelled");
  EXPECT_EQ(StatusOf(api.Job(queued)), "cancelled");  // never ran
}

TEST(CancelTest, RunningJobStopsAtTheNextIteration) {
  TempDir dir;
  // A long grace period: only the flag can stop this job within the test.
  auto server = Server::Start(dir.path(), {1, {"--cancel-grace", "600"}});
  ASSERT_TRUE(server);
  Api api(server->port());
  const std::string id = api.SubmitOk(LongIdentify());
  // Wait until it reports optimiser progress, then cancel.
  const json running = api.WaitJob(id, [](const json& j) {
    return j.value("status", "") == "running" && j["progress"].is_object() &&
           j["progress"].value("phase", "") == "identify";
  });
  ASSERT_EQ(StatusOf(running), "running") << running.dump();
  Reply c = api.Post("/api/v1/jobs/" + id + "/cancel", "");
  ASSERT_EQ(c.status, 202) << c.body;
  EXPECT_TRUE(c.doc["cancel_requested"].get<bool>());
  const json done = api.WaitDone(id);
  EXPECT_EQ(StatusOf(done), "cancelled") << done.dump();
  EXPECT_EQ(done["attempt"], 1);
  // Stopped by the flag, not by the SIGKILL fallback: the worker lives on and takes new jobs.
  EXPECT_EQ(server->Log().find("killing worker"), std::string::npos) << server->Log();
  EXPECT_EQ(StatusOf(api.WaitDone(api.SubmitOk(FastSpec()))), "succeeded");
}

TEST(CancelTest, AnExperimentCancelledInEachPhaseStopsAtItsNextSafePoint) {
  // A grace period far past the wait below: a job that ends cancelled within it was stopped by
  // its own flag (a safe point in that phase), not by the supervisor's kill.
  TempDir dir;
  auto server = Server::Start(dir.path(), {1, {"--cancel-grace", "3600"}});
  ASSERT_TRUE(server);
  Api api(server->port());
  auto experiment = [](double duration, int rknn_iterations, int controller_iterations) {
    return json{{"type", "experiment"},
                {"reference", {{"kind", "sine"}, {"duration", duration}}},
                {"rknn", {{"iterations", rknn_iterations}, {"tolerance", 1e-300}, {"restarts", 1}}},
                {"controller", {{"iterations", controller_iterations}, {"tolerance", 1e-300}}}};
  };
  struct Case {
    const char* phase;
    json spec;
  };
  const std::vector<Case> cases = {{"baseline", experiment(400, 5, 5)},
                                   {"identify", experiment(20, 100000, 5)},
                                   {"controller", experiment(20, 5, 100000)},
                                   {"run", experiment(400, 5, 5)}};
  for (const Case& c : cases) {
    const std::string id = api.SubmitOk(c.spec);
    const json seen = api.WaitJob(
        id,
        [&](const json& j) {
          return j.value("status", "") != "running" && j.value("status", "") != "queued"
                     ? true
                     : j["progress"].is_object() && j["progress"].value("phase", "") == c.phase;
        },
        120);
    ASSERT_EQ(StatusOf(seen), "running") << c.phase << ": " << seen.dump().substr(0, 400);
    ASSERT_EQ(api.Post("/api/v1/jobs/" + id + "/cancel", "").status, 202);
    const json done = api.WaitDone(id);
    EXPECT_EQ(StatusOf(done), "cancelled") << c.phase << ": " << done.dump().substr(0, 400);
    EXPECT_EQ(server->Log().find("killed worker"), std::string::npos) << server->Log();
  }
}

TEST(CancelTest, JobWithoutSafePointsIsKilledAfterTheGracePeriod) {
  TempDir dir;
  auto server = Server::Start(dir.path(), {1, {"--cancel-grace", "1"}});
  ASSERT_TRUE(server);
  Api api(server->port());
  // Every run the engine makes has safe points now (a plant run looks at the flag at least
  // once per control period, about a second of work at most); a worker that reaches none is
  // simulated by freezing it (SIGSTOP), so that only the supervisor can end the job.
  const std::string id = api.SubmitOk(LongIdentify("frozen"));
  ASSERT_EQ(StatusOf(api.WaitRunning(id)), "running");
  const auto workers = server->Children();
  ASSERT_EQ(workers.size(), 1u);
  ASSERT_EQ(::kill(workers[0], SIGSTOP), 0);
  ASSERT_EQ(api.Post("/api/v1/jobs/" + id + "/cancel", "").status, 202);
  const json done = api.WaitDone(id);
  EXPECT_EQ(StatusOf(done), "cancelled") << done.dump();
  EXPECT_NE(server->Log().find("of its cancel; killed worker"), std::string::npos) << server->Log();
  // The supervisor started a new worker.
  EXPECT_EQ(StatusOf(api.WaitDone(api.SubmitOk(FastSpec()))), "succeeded");
}

TEST(CancelTest, AGracePeriodThatEndsAfterTheJobStoppedNeverKillsTheWorkersNextJob) {
  // One worker, a 1 s grace: job A is cancelled and stops at once (its flag), the worker takes
  // job B (about 3 s of work) and is running it when A's grace period ends. The supervisor's
  // kill for A must see that the worker has moved on (compare-and-kill on job, attempt and
  // lease owner) and leave B alone: killing by worker id would fail B or requeue it.
  TempDir dir;
  auto server = Server::Start(dir.path(), {1, {"--cancel-grace", "1"}});
  ASSERT_TRUE(server);
  Api api(server->port());
  const std::string a = api.SubmitOk(LongIdentify("a"));
  const json running = api.WaitJob(a, [](const json& j) {
    return j.value("status", "") == "running" && j["progress"].is_object() &&
           j["progress"].value("phase", "") == "identify";
  });
  ASSERT_EQ(StatusOf(running), "running") << running.dump();
  const std::string b = api.SubmitOk(SmallIdentify(600, "b"));
  const double cancelled_at = Now();
  ASSERT_EQ(api.Post("/api/v1/jobs/" + a + "/cancel", "").status, 202);
  EXPECT_EQ(StatusOf(api.WaitDone(a)), "cancelled");
  const json b_running = api.WaitRunning(b);
  ASSERT_EQ(StatusOf(b_running), "running") << b_running.dump();
  // Until A's grace period has ended (1 s from its cancel), B still runs.
  EXPECT_TRUE(HoldsFor(std::max(0.0, cancelled_at + 1.25 - Now()), [&] {
    return StatusOf(api.Job(b)) == "running";
  })) << "B must still run when A's grace ends, or the test proves nothing";
  const json b_done = api.WaitDone(b);
  EXPECT_EQ(StatusOf(b_done), "succeeded") << b_done.dump().substr(0, 400);
  EXPECT_EQ(b_done["attempt"], 1);
  EXPECT_EQ(server->Log().find("killed worker"), std::string::npos) << server->Log();
}

TEST(LeaseTest, AWallClockStepOfAnHourNeitherRequeuesNorRepeatsARunningJob) {
  // The server sees the wall clock through a preloaded shim that adds the seconds written in a
  // file. While a job runs (leases of 10 s), the server's clock jumps an hour forward; its
  // workers' clock does not, so every lease they renew stays an hour in the server's past (the
  // worst case of a step, where the check comes before the renewal, every time). A live
  // worker's lease is judged on the supervisor's monotonic clock, so the job must finish once,
  // at attempt 1, and the next job must run as usual. Then the clock jumps back.
  TempDir dir;
  const std::string shift = dir.path() + "/clock_shift";
  { std::ofstream(shift) << "0\n"; }
  auto server = Server::Start(dir.path(), {1,
                                           {"--cancel-grace", "600"},
                                           0,
                                           0,
                                           {std::string("LD_PRELOAD=") + JOINTLAB_CLOCK_SHIFT_LIB,
                                            "JOINTLAB_TEST_CLOCK_SHIFT_FILE=" + shift,
                                            "JOINTLAB_TEST_CLOCK_SHIFT_ONLY=serve"}});
  ASSERT_TRUE(server);
  Api api(server->port());
  const std::string id = api.SubmitOk(SmallIdentify(4000, "through a clock step"));
  const json running = api.WaitJob(id, [](const json& j) {
    return j.value("status", "") == "running" && j["progress"].is_object() &&
           j["progress"].value("phase", "") == "identify";
  });
  ASSERT_EQ(StatusOf(running), "running") << running.dump();
  const double started = running["started_at"].get<double>();
  { std::ofstream(shift) << "3600\n"; }
  // The supervisor looks for expired leases every 5 s: the job must run on through 6 s of it.
  ASSERT_TRUE(HoldsFor(6.0, [&] {
    return StatusOf(api.Get("/api/v1/jobs/" + id).doc) == "running";
  })) << "the job ended (or was requeued) before the supervisor looked; the test proves nothing";
  const json done = api.WaitDone(id);
  EXPECT_EQ(StatusOf(done), "succeeded") << done.dump().substr(0, 400);
  EXPECT_EQ(done["attempt"], 1);
  // The worker's clock did not move (the job started and finished on it, within a minute);
  // the server's did: a job submitted now is created "an hour" after the first.
  EXPECT_LT(done["finished_at"].get<double>() - started, 60.0);
  EXPECT_EQ(server->Log().find("expired"), std::string::npos) << server->Log();
  const json next = api.WaitDone(api.SubmitOk(FastSpec()));
  EXPECT_EQ(StatusOf(next), "succeeded");
  EXPECT_GT(next["created_at"].get<double>() - done["created_at"].get<double>(), 3000.0);
  { std::ofstream(shift) << "0\n"; }
  EXPECT_EQ(StatusOf(api.WaitDone(api.SubmitOk(FastSpec()))), "succeeded");
}

TEST(LimitTest, AJobPastTheWorkerMemoryLimitFailsWithTheReasonAndTheNextRuns) {
  if (kThreadSanitizer) GTEST_SKIP() << "ThreadSanitizer builds run workers without the limit";
  TempDir dir;
  auto server = Server::Start(dir.path(), {1, {"--worker-memory-mb", "512"}});
  ASSERT_TRUE(server);
  Api api(server->port());
  // 3 000 s of plant at 1 ms: 3e6 samples of 8 stored columns and their copies, past 512 MiB
  // of address space (a worker starts at about 300 MiB).
  const json big = {{"type", "simulate"},
                    {"plant", {{"internal_step", 1e-3}}},
                    {"reference", {{"duration", 3000.0}}}};
  const json done = api.WaitDone(api.SubmitOk(big));
  EXPECT_EQ(StatusOf(done), "failed") << done.dump().substr(0, 400);
  EXPECT_NE(done.dump().find("out of memory"), std::string::npos) << done.dump().substr(0, 400);
  EXPECT_EQ(StatusOf(api.WaitDone(api.SubmitOk(FastSpec()))), "succeeded");
  EXPECT_EQ(api.Get("/healthz").status, 200);
}

TEST(DiskFullTest, AFullDatabaseRefusesWithAMessageLosesNothingAndServesWhenSpaceReturns) {
  // The database's file size is limited (RLIMIT_FSIZE, SIGXFSZ ignored by the server and its
  // workers) to 100 kB above what two finished jobs take: the next jobs cannot store their
  // results. Submissions then get 503 with the reason or are queued; finished jobs keep their
  // outcome waiting; reads go on; the file stays sound; when the limit is lifted every job
  // completes once.
  TempDir dir;
  const json spec = {{"type", "simulate"}, {"reference", {{"duration", 2.0}}}};
  std::string first;
  {
    auto server = Server::Start(dir.path(), {1, {}});
    ASSERT_TRUE(server);
    Api api(server->port());
    first = api.SubmitOk(spec);
    EXPECT_EQ(StatusOf(api.WaitDone(first)), "succeeded");
    EXPECT_EQ(StatusOf(api.WaitDone(api.SubmitOk(spec))), "succeeded");
    server->Kill(SIGTERM);
    EXPECT_EQ(server->Wait(30), 0);
  }
  const std::string db = dir.path() + "/jointlab.db";
  const long long size = static_cast<long long>(fs::file_size(db));
  ServerOptions o{1, {}};
  o.max_file_bytes = size + 100000;
  auto server = Server::Start(dir.path(), o);
  ASSERT_TRUE(server);
  Api api(server->port());
  std::vector<std::string> queued;
  int refused = 0;
  for (int i = 0; i < 8; ++i) {
    Reply r = api.Submit(spec);
    if (r.status == 202) {
      queued.push_back(r.doc.value("id", ""));
    } else {
      ++refused;
      EXPECT_EQ(r.status, 503) << r.body;
      EXPECT_NE(r.body.find("writing to the database failed"), std::string::npos) << r.body;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
  }
  // Full: some job cannot store its result (or was refused); reads are answered.
  EXPECT_TRUE(WaitFor([&] {
    return refused > 0 || server->Log().find("cannot store the outcome yet") != std::string::npos;
  })) << server->Log();
  int unfinished = 0;
  for (const std::string& id : queued)
    if (StatusOf(api.Job(id)) != "succeeded") ++unfinished;
  EXPECT_GT(unfinished + refused, 0);
  EXPECT_EQ(api.Get("/api/v1/jobs?limit=50").status, 200);
  EXPECT_EQ(api.Get("/api/v1/jobs/" + first + "/trajectories/run?format=csv").status, 200);
  // Space returns: every queued job completes, new ones are taken, nothing was run twice.
  ASSERT_TRUE(server->SetFileSizeLimit(RLIM_INFINITY));
  for (const std::string& id : queued) {
    const json done = api.WaitDone(id, 120);
    EXPECT_EQ(StatusOf(done), "succeeded") << done.dump().substr(0, 300);
    EXPECT_EQ(done["attempt"], 1);
  }
  EXPECT_EQ(StatusOf(api.WaitDone(api.SubmitOk(spec))), "succeeded");
  EXPECT_EQ(api.Get("/api/v1/jobs/" + first + "/trajectories/run?format=csv").status, 200);
  server->Kill(SIGTERM);
  EXPECT_EQ(server->Wait(30), 0);
  EXPECT_EQ(IntegrityCheck(db), "ok");
}

TEST(IoErrorTest, WritesFailingWithEioRefuseWithAMessageLoseNothingAndRecover) {
  // Every write to the database's files fails with EIO (a preloaded shim, in the server and its
  // workers) while a job runs and submissions come: they get 503 with the reason and
  // Retry-After, reads go on, the running job keeps its outcome waiting; when the disk comes
  // back the server takes writes within 5 s, the job completes once, and the file is sound.
  TempDir dir;
  const std::string fault = dir.path() + "/io_fault";
  { std::ofstream(fault) << "0\n"; }
  ServerOptions o{1, {}};
  o.env = {std::string("LD_PRELOAD=") + JOINTLAB_IO_FAULT_LIB,
           "JOINTLAB_TEST_IO_FAULT_FILE=" + fault};
  auto server = Server::Start(dir.path(), o);
  ASSERT_TRUE(server);
  Api api(server->port());
  const json spec = {{"type", "simulate"}, {"reference", {{"duration", 2.0}}}};
  const std::string first = api.SubmitOk(spec);
  EXPECT_EQ(StatusOf(api.WaitDone(first)), "succeeded");
  const std::string running = api.SubmitOk(SmallIdentify(300, "ends on a failing disk"));
  ASSERT_EQ(StatusOf(api.WaitRunning(running)), "running");
  { std::ofstream(fault) << "1\n"; }
  // The shim reads its file again every 20 ms in each thread.
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  int refused = 0;
  for (int i = 0; i < 5; ++i) {
    Reply r = api.Submit(spec);
    EXPECT_EQ(r.status, 503) << r.body;
    if (r.status != 503) continue;
    ++refused;
    EXPECT_NE(r.body.find("database"), std::string::npos) << r.body;
    EXPECT_TRUE(r.doc.contains("error")) << r.body;
  }
  EXPECT_EQ(refused, 5);
  EXPECT_EQ(api.Get("/api/v1/jobs?limit=50").status, 200);
  EXPECT_EQ(api.Get("/api/v1/jobs/" + first + "/trajectories/run?format=csv").status, 200);
  // The running job ends while the disk fails: its outcome cannot be stored yet.
  EXPECT_TRUE(WaitFor([&] {
    return server->Log().find("cannot store the outcome yet") != std::string::npos;
  })) << server->Log();
  EXPECT_EQ(StatusOf(api.Job(running)), "running");
  { std::ofstream(fault) << "0\n"; }
  const auto back = std::chrono::steady_clock::now();
  std::string next;
  ASSERT_TRUE(WaitFor([&] {
    Reply r = api.Submit(spec);
    if (r.status == 202) next = r.doc.value("id", "");
    return r.status == 202;
  })) << "no write was taken after the disk came back";
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - back).count(), 5.0);
  const json done = api.WaitDone(running, 120);
  EXPECT_EQ(StatusOf(done), "succeeded") << done.dump().substr(0, 300);
  EXPECT_EQ(done["attempt"], 1);
  EXPECT_EQ(StatusOf(api.WaitDone(next)), "succeeded");
  const json list = api.Get("/api/v1/jobs?limit=50").doc;
  EXPECT_EQ(list["jobs"].size(), 3u) << list.dump().substr(0, 400);  // nothing refused was kept
  server->Kill(SIGTERM);
  EXPECT_EQ(server->Wait(30), 0);
  EXPECT_EQ(IntegrityCheck(dir.path() + "/jointlab.db"), "ok");
}

TEST(LimitTest, AJobPastTheTimeLimitFailsWithTheReasonAndItsWorkerIsReplaced) {
  TempDir dir;
  auto server = Server::Start(dir.path(), {1, {"--max-job-seconds", "2"}});
  ASSERT_TRUE(server);
  Api api(server->port());
  const json done = api.WaitDone(api.SubmitOk(LongIdentify("too long")));
  EXPECT_EQ(StatusOf(done), "failed") << done.dump().substr(0, 400);
  EXPECT_NE(done.dump().find("longer than the time limit of 2 s"), std::string::npos)
      << done.dump().substr(0, 400);
  EXPECT_EQ(done["attempt"], 1);  // failed, not retried
  EXPECT_EQ(done["error"]["code"], "deadline_exceeded");
  // The job list (which reads no documents) gives the same code, not a guess.
  const json list = api.Get("/api/v1/jobs").doc;
  ASSERT_EQ(list["jobs"].size(), 1u) << list.dump();
  EXPECT_EQ(list["jobs"][0]["error"]["code"], "deadline_exceeded") << list.dump();
  EXPECT_EQ(StatusOf(api.WaitDone(api.SubmitOk(FastSpec()))), "succeeded");
  EXPECT_EQ(server->Children().size(), 1u);
}

TEST(LeaseTest, ADatabaseLockedAcrossTheEndOfAJobNeitherLosesNorRepeatsIt) {
  // Another connection holds the database's write lock for 15 s (longer than a lease) while
  // the job ends: its lease cannot be renewed nor its outcome written until then. The job
  // completes once, on its first attempt; its expired lease is not requeued from under it.
  TempDir dir;
  auto server = Server::Start(dir.path(), {1, {}});
  ASSERT_TRUE(server);
  Api api(server->port());
  const std::string id = api.SubmitOk(SmallIdentify(200, "ends under a lock"));
  ASSERT_EQ(StatusOf(api.WaitRunning(id)), "running");
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((dir.path() + "/jointlab.db").c_str(), &db), SQLITE_OK);
  sqlite3_busy_timeout(db, 10000);
  ASSERT_EQ(sqlite3_exec(db, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK)
      << sqlite3_errmsg(db);
  // Held until the job's lease (10 s, renewed every 2 s) has run out twice over: its renewals
  // and its outcome wait behind the lock. The lease is read through the lock (WAL readers).
  double lease_end = 0.0;
  {
    sqlite3_stmt* q = nullptr;
    ASSERT_EQ(
        sqlite3_prepare_v2(db, "SELECT lease_deadline FROM jobs WHERE id = ?", -1, &q, nullptr),
        SQLITE_OK)
        << sqlite3_errmsg(db);
    sqlite3_bind_text(q, 1, id.c_str(), -1, SQLITE_TRANSIENT);
    ASSERT_EQ(sqlite3_step(q), SQLITE_ROW) << sqlite3_errmsg(db);
    lease_end = sqlite3_column_double(q, 0);
    sqlite3_finalize(q);
  }
  ASSERT_GT(lease_end, 0.0);
  const auto wall = [] {
    return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch())
        .count();
  };
  EXPECT_TRUE(WaitFor([&] { return wall() > lease_end + 3.0; }));
  EXPECT_EQ(sqlite3_exec(db, "COMMIT", nullptr, nullptr, nullptr), SQLITE_OK);
  sqlite3_close(db);
  const json done = api.WaitDone(id);
  EXPECT_EQ(StatusOf(done), "succeeded") << done.dump().substr(0, 600);
  EXPECT_EQ(done["attempt"], 1) << server->Log();
  EXPECT_EQ(server->Log().find("expired"), std::string::npos) << server->Log();
  EXPECT_EQ(server->Log().find("outcome dropped"), std::string::npos) << server->Log();
}

TEST(CrashTest, WorkerKilledMidJobIsRetried) {
  TempDir dir;
  auto server = Server::Start(dir.path(), {1, {}});
  ASSERT_TRUE(server);
  Api api(server->port());
  const std::string id = api.SubmitOk(SmallIdentify(1500, "survives a crash"));
  const json running = api.WaitJob(id, [](const json& j) {
    return j.value("status", "") == "running" && j["progress"].is_object();
  });
  ASSERT_EQ(StatusOf(running), "running");
  const auto workers = server->Children();
  ASSERT_EQ(workers.size(), 1u);
  ::kill(workers[0], SIGKILL);
  // Back to the queue, onto a new worker, and done on the second attempt.
  const json done = api.WaitDone(id);
  ASSERT_EQ(StatusOf(done), "succeeded") << done.dump().substr(0, 1500);
  EXPECT_EQ(done["attempt"], 2);
  EXPECT_NE(server->Log().find("killed by signal 9"), std::string::npos) << server->Log();
  EXPECT_TRUE(server->Children().size() == 1u);
}

TEST(CrashTest, JobFailsWithAReasonWhenItsWorkersKeepDying) {
  TempDir dir;
  auto server = Server::Start(dir.path(), {1, {"--max-attempts", "2"}});
  ASSERT_TRUE(server);
  Api api(server->port());
  const std::string id = api.SubmitOk(LongIdentify("doomed"));
  for (int attempt = 1; attempt <= 2; ++attempt) {
    const json running = api.WaitJob(id, [attempt](const json& j) {
      return j.value("status", "") == "running" && j.value("attempt", 0) == attempt;
    });
    ASSERT_EQ(StatusOf(running), "running") << running.dump();
    std::vector<pid_t> w;
    WaitFor([&] { return (w = server->Children()).size() == 1; });
    ASSERT_EQ(w.size(), 1u);
    ::kill(w[0], SIGKILL);
  }
  const json done = api.WaitDone(id);
  EXPECT_EQ(StatusOf(done), "failed") << done.dump();
  EXPECT_EQ(done["error"]["code"], "worker_lost");
  EXPECT_NE(done["error"]["message"].get<std::string>().find("killed by signal 9"),
            std::string::npos)
      << done["error"].dump();
}

TEST(CrashTest, ServerKilledMidJobAndRestartedFinishesTheJob) {
  TempDir dir;
  std::string finished_id, finished_doc, running_id;
  {
    auto server = Server::Start(dir.path(), {1, {}});
    ASSERT_TRUE(server);
    Api api(server->port());
    finished_id = api.SubmitOk(FastSpec("done before the crash"));
    ASSERT_EQ(StatusOf(api.WaitDone(finished_id)), "succeeded");
    finished_doc = api.Get("/api/v1/jobs/" + finished_id).body;
    running_id = api.SubmitOk(SmallIdentify(1500, "interrupted"));
    ASSERT_EQ(StatusOf(api.WaitJob(running_id,
                                   [](const json& j) {
                                     return j.value("status", "") == "running" &&
                                            j["progress"].is_object();
                                   })),
              "running");
    const auto workers = server->Children();
    server->Kill(SIGKILL);
    server->Wait(30);
    ASSERT_TRUE(server->KilledBySignal());
    // Its workers die with it.
    for (pid_t w : workers)
      EXPECT_TRUE(WaitFor([w] { return Server::Gone(w); }, 30)) << "worker " << w;
  }
  auto server = Server::Start(dir.path(), {1, {}});
  ASSERT_TRUE(server);
  Api api(server->port());
  const json done = api.WaitDone(running_id);
  ASSERT_EQ(StatusOf(done), "succeeded") << done.dump().substr(0, 1500);
  EXPECT_EQ(done["attempt"], 2);
  EXPECT_EQ(api.Get("/api/v1/jobs/" + finished_id).body,
            finished_doc);  // finished results unchanged
  auto store = jointlab::storage::OpenSqliteStore(dir.path() + "/jointlab.db");
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  auto check = (*store)->IntegrityCheck();
  ASSERT_TRUE(check.ok());
  EXPECT_EQ(*check, "ok");
}

TEST(ShutdownTest, SigtermStopsGracefullyAndRequeues) {
  TempDir dir;
  std::string id;
  {
    auto server = Server::Start(dir.path(), {1, {}});
    ASSERT_TRUE(server);
    Api api(server->port());
    id = api.SubmitOk(LongIdentify("outlives a restart"));
    ASSERT_EQ(StatusOf(api.WaitJob(id,
                                   [](const json& j) {
                                     return j.value("status", "") == "running" &&
                                            j["progress"].is_object();
                                   })),
              "running");
    server->Kill(SIGTERM);
    EXPECT_EQ(server->Wait(60), 0) << server->Log();
    EXPECT_NE(server->Log().find("stopped for shutdown"), std::string::npos) << server->Log();
  }
  {
    auto store = jointlab::storage::OpenSqliteStore(dir.path() + "/jointlab.db");
    ASSERT_TRUE(store.ok());
    auto job = (*store)->GetJob(id);
    ASSERT_TRUE(job.ok());
    EXPECT_EQ(job->status, "queued");
    EXPECT_NE(job->error.find("shut down"), std::string::npos) << job->error;
    EXPECT_EQ(job->attempt, 0) << "a shutdown must not spend an attempt";
  }
  auto server = Server::Start(dir.path(), {1, {}});
  ASSERT_TRUE(server);
  Api api(server->port());
  const json again = api.WaitRunning(id);
  EXPECT_EQ(StatusOf(again), "running");
  api.Post("/api/v1/jobs/" + id + "/cancel", "");
  EXPECT_EQ(StatusOf(api.WaitDone(id)), "cancelled");
}

TEST(ShutdownTest, OneServerPerDatabase) {
  TempDir dir;
  auto server = Server::Start(dir.path(), {1, {}});
  ASSERT_TRUE(server);
  const pid_t second = Server::Spawn(
      {JOINTLAB_BINARY, "serve", "--db", dir.path() + "/jointlab.db", "--listen", "127.0.0.1:0"},
      dir.path() + "/second.log");
  int st = 0;
  ASSERT_EQ(::waitpid(second, &st, 0), second);
  EXPECT_TRUE(WIFEXITED(st) && WEXITSTATUS(st) == 2);
  EXPECT_EQ(Api(server->port()).Get("/healthz").status, 200);  // the first one is untouched
}

TEST(ConcurrencyTest, ManyClientsNothingLostOrDuplicated) {
  TempDir dir;
  auto server = Server::Start(dir.path(), {2, {}});
  ASSERT_TRUE(server);
  constexpr int kThreads = 6, kEach = 20;
  std::mutex mu;
  std::vector<std::string> ids;
  std::atomic<int> failures{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      Api api(server->port());
      for (int i = 0; i < kEach; ++i) {
        json spec = {{"type", "simulate"},
                     {"name", "client " + std::to_string(t) + " job " + std::to_string(i)},
                     {"reference", {{"kind", "sine"}, {"duration", 0.05}}}};
        Reply r = api.Submit(spec);
        if (r.status != 202) {
          ++failures;
          continue;
        }
        if (i % 5 == 0) api.Get("/api/v1/jobs?limit=10");  // reads mixed in
        std::lock_guard<std::mutex> lock(mu);
        ids.push_back(r.doc["id"]);
      }
    });
  }
  for (auto& th : threads) th.join();
  EXPECT_EQ(failures.load(), 0);
  ASSERT_EQ(ids.size(), static_cast<size_t>(kThreads * kEach));
  EXPECT_EQ(std::set<std::string>(ids.begin(), ids.end()).size(), ids.size());
  Api api(server->port());
  for (const std::string& id : ids) ASSERT_EQ(StatusOf(api.WaitDone(id)), "succeeded") << id;
  std::vector<std::string> listed = api.AllJobIds(7);
  std::sort(listed.begin(), listed.end());
  std::sort(ids.begin(), ids.end());
  EXPECT_EQ(listed, ids);
  // Each ran exactly once.
  for (const std::string& id : ids) EXPECT_EQ(api.Job(id)["attempt"], 1);
}

// The largest trajectory a job may store (4e6 control periods, 256 MB): storing it as its job
// finishes and deleting it later write and free its pages in short transactions while
// submissions go on; none of them is refused meanwhile.
TEST(DeletionTest, DeletingTheLargestJobLetsEverySubmissionThrough) {
  TempDir dir;
  auto server = Server::Start(dir.path(), {2, {}});
  ASSERT_TRUE(server);
  Api api(server->port());
  std::atomic<bool> stop{false};
  std::atomic<int> submitted{0};
  std::vector<int> refused;
  std::thread submitter([&] {
    Api other(server->port());
    while (!stop) {
      Reply r = other.Submit({{"type", "simulate"}, {"reference", {{"duration", 0.05}}}});
      if (r.status == 202)
        ++submitted;
      else
        refused.push_back(r.status);
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  });
  const std::string big =
      api.SubmitOk({{"type", "simulate"},
                    {"name", "largest"},
                    {"plots", false},
                    {"reference", {{"duration", 3600}}},
                    {"plant", {{"control_period", 9e-4}, {"internal_step", 9e-4}}}});
  const std::string finished = StatusOf(api.WaitDone(big, 600));
  if (finished != "succeeded") {
    stop = true;
    submitter.join();
  }
  ASSERT_EQ(finished, "succeeded");
  ASSERT_TRUE(WaitFor([&] { return submitted > 0; }, 60));
  Reply d = api.Delete("/api/v1/jobs/" + big);
  const int during = submitted;
  ASSERT_TRUE(WaitFor([&] { return submitted > during; }, 60));
  stop = true;
  submitter.join();
  EXPECT_EQ(d.status, 200) << d.body;
  EXPECT_GE(d.doc.value("freed_bytes", 0.0), 2.5e8) << d.body;
  EXPECT_TRUE(refused.empty()) << refused.size() << " submissions refused, the first "
                               << refused.front();
  EXPECT_EQ(api.Get("/api/v1/jobs/" + big).status, 404);
}

}  // namespace
}  // namespace jltest
