// Store (SQLite): migrations, the job life cycle (claim, lease, progress, complete, cancel,
// requeue), pagination, concurrent claims from threads and forked processes, exact BLOB round
// trips, not-found and corrupt-row errors, and the ListJobs page time with 100 000 jobs.
// The test opens the database file with SQLite directly only to fake what the store would
// never write: a newer schema, a foreign file, corrupt rows.
#include "jointlab/storage/sqlite_store.h"
#include "migrations.h"

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <limits>
#include <map>
#include <memory>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "jointlab/storage/store.h"
#include "storage/store_fixture.h"

namespace jointlab::storage {
namespace {

uint64_t Bits(double v) {
  uint64_t b = 0;
  std::memcpy(&b, &v, 8);
  return b;
}

double FromBits(uint64_t b) {
  double v = 0;
  std::memcpy(&v, &b, 8);
  return v;
}

// Doubles that a careless encoding would lose: signed zero, subnormals, extremes, NaN payloads.
std::vector<double> AwkwardDoubles() {
  return {0.0,
          -0.0,
          std::numeric_limits<double>::denorm_min(),
          -std::numeric_limits<double>::denorm_min(),
          std::numeric_limits<double>::min() / 3.0,  // subnormal
          std::numeric_limits<double>::min(),
          std::numeric_limits<double>::max(),
          std::numeric_limits<double>::lowest(),
          std::numeric_limits<double>::epsilon(),
          std::numeric_limits<double>::infinity(),
          -std::numeric_limits<double>::infinity(),
          FromBits(0x7ff8000000000123ULL),  // quiet NaN with a payload
          FromBits(0xfff8000000000000ULL),  // negative quiet NaN
          1.0 / 3.0,
          -123456.789e-300,
          3.14159265358979323846};
}

void ExpectBitIdentical(const std::vector<double>& got, const std::vector<double>& want) {
  ASSERT_EQ(got.size(), want.size());
  for (size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(Bits(got[i]), Bits(want[i])) << "value " << i << ": " << got[i] << " vs " << want[i];
  }
}

// --- Opening and migrations -------------------------------------------------------------------

TEST_F(StoreTest, MigrationsRecordedAndIdempotentOnReopen) {
  clock_.Set(1234.5);
  {
    auto s = Open();
    ASSERT_TRUE(s);
    auto v = s->SchemaVersion();
    ASSERT_TRUE(v.ok());
    EXPECT_EQ(*v, kSqliteSchemaVersion);
    Create(*s);
  }
  EXPECT_EQ(RawQuery("SELECT version, applied_at FROM schema_migrations ORDER BY version"),
            "1|1234.5\n2|1234.5\n3|1234.5\n4|1234.5\n5|1234.5\n6|1234.5");
  EXPECT_EQ(RawQuery("PRAGMA journal_mode"), "wal");
  clock_.Set(9999.0);
  for (int i = 0; i < 3; ++i) {
    auto s = Open();
    ASSERT_TRUE(s);
    auto v = s->SchemaVersion();
    ASSERT_TRUE(v.ok());
    EXPECT_EQ(*v, kSqliteSchemaVersion);
    auto depth = s->QueueDepth();
    ASSERT_TRUE(depth.ok());
    EXPECT_EQ(*depth, 1);  // data kept, nothing re-created
  }
  // Reopening applied nothing again: one row per version, the first time stamp kept.
  EXPECT_EQ(RawQuery("SELECT count(*), max(applied_at) FROM schema_migrations"),
            std::to_string(kSqliteSchemaVersion) + "|1234.5");
}

TEST_F(StoreTest, AVersion2DatabaseKeepsItsJobsDocumentsWhenMigrated) {
  // A database as version 2 left it, with a finished job whose spec and result are in the
  // jobs row: after migration 3 they are read from job_documents, and the jobs row has no
  // document left to rewrite on every lease and progress update.
  const auto& all = internal::Migrations();
  ASSERT_GE(all.size(), 3u);
  RawExec(std::string("PRAGMA application_id = 1246511426;") +
          "CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, name TEXT NOT NULL, "
          "applied_at REAL NOT NULL);" +
          all[0].sql + all[1].sql +
          "INSERT INTO schema_migrations VALUES (1, 'v1', 1), (2, 'v2', 2);"
          "INSERT INTO jobs (id, type, name, status, spec_json, result_json, max_attempts, "
          "created_at) VALUES ('j1', 'simulate', 'old', 'succeeded', "
          "'{\"type\":\"simulate\",\"thresholds\":{\"tracking_max_error_deg\":0.1}}', "
          "'{\"status\":\"succeeded\"}', 3, 10.0);");
  auto s = Open();
  ASSERT_TRUE(s);
  EXPECT_EQ(*s->SchemaVersion(), kSqliteSchemaVersion);
  auto j = s->GetJob("j1");
  ASSERT_TRUE(j.ok()) << j.status().ToString();
  EXPECT_EQ(j->spec_json,
            "{\"type\":\"simulate\",\"thresholds\":{\"tracking_max_error_deg\":0.1}}");
  EXPECT_EQ(j->result_json, "{\"status\":\"succeeded\"}");
  EXPECT_EQ(j->name, "old");
  // Its digest (what lists read) was made from the spec by the migration.
  EXPECT_NE(j->digest_json.find("\"thresholds\":{\"tracking_max_error_deg\":0.1}"),
            std::string::npos)
      << j->digest_json;
  // A list without documents reads neither the spec nor the result.
  JobFilter f;
  f.documents = false;
  auto page = s->ListJobs(f);
  ASSERT_TRUE(page.ok());
  ASSERT_EQ(page->jobs.size(), 1u);
  EXPECT_TRUE(page->jobs[0].spec_json.empty());
  EXPECT_TRUE(page->jobs[0].result_json.empty());
  EXPECT_EQ(page->jobs[0].digest_json, j->digest_json);
  EXPECT_EQ(RawQuery("SELECT count(*) FROM pragma_table_info('jobs') WHERE name IN "
                     "('spec_json', 'result_json')"),
            "0");
  // New jobs get their documents there too, and complete into them.
  const JobRecord n = Create(*s);
  EXPECT_EQ(RawQuery("SELECT count(*) FROM job_documents"), "2");
  EXPECT_EQ(s->GetJob(n.id)->spec_json, n.spec_json);
}

TEST_F(StoreTest, AVersion3DatabaseGetsTheErrorCodesOfItsFinishedJobs) {
  // Failed and cancelled jobs as version 3 left them: the code only in the result document
  // (or, for jobs whose workers were lost, nowhere). Migration 4 puts it in the jobs row,
  // where lists (no documents) read it.
  const auto& all = internal::Migrations();
  ASSERT_GE(all.size(), 4u);
  RawExec(std::string("PRAGMA application_id = 1246511426;") +
          "CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, name TEXT NOT NULL, "
          "applied_at REAL NOT NULL);" +
          all[0].sql + all[1].sql + all[2].sql +
          "INSERT INTO schema_migrations VALUES (1, 'v1', 1), (2, 'v2', 2), (3, 'v3', 3);"
          "INSERT INTO jobs (id, type, status, error, max_attempts, created_at) VALUES "
          "('bad', 'identify', 'failed', 'data: too short', 3, 1.0), "
          "('lost', 'identify', 'failed', 'worker died 3 times', 3, 2.0), "
          "('stop', 'identify', 'cancelled', 'cancelled before it started', 3, 3.0), "
          "('good', 'identify', 'succeeded', '', 3, 4.0);"
          "INSERT INTO job_documents (job_id, spec_json, result_json, digest_json) VALUES "
          "('bad', '{}', '{\"error\":{\"code\":\"invalid_argument\"}}', '{}'), "
          "('lost', '{}', '', '{}'), ('stop', '{}', '', '{}'), ('good', '{}', '{}', '{}');");
  auto s = Open();
  ASSERT_TRUE(s);
  EXPECT_EQ(*s->SchemaVersion(), kSqliteSchemaVersion);
  JobFilter f;
  f.documents = false;
  auto page = s->ListJobs(f);
  ASSERT_TRUE(page.ok()) << page.status().ToString();
  std::map<std::string, std::string> code;
  for (const JobRecord& j : page->jobs) code[j.id] = j.error_code;
  EXPECT_EQ(code["bad"], "invalid_argument");
  EXPECT_EQ(code["lost"], "worker_lost");
  EXPECT_EQ(code["stop"], "cancelled");
  EXPECT_EQ(code["good"], "");
}

TEST_P(AnyStoreTest, AFailedJobKeepsItsErrorCodeInTheRow) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord job = Create(*s);
  const JobRecord c = Claim(*s, "w1");
  ASSERT_EQ(c.id, job.id);
  JobOutcome failed;
  failed.status = kStatusFailed;
  failed.error = "it ran longer than the time limit";
  failed.error_code = "deadline_exceeded";
  ASSERT_TRUE(s->CompleteJob(job.id, c.attempt, failed).ok());
  JobFilter f;
  f.documents = false;
  auto page = s->ListJobs(f);
  ASSERT_TRUE(page.ok());
  ASSERT_EQ(page->jobs.size(), 1u);
  EXPECT_EQ(page->jobs[0].error_code, "deadline_exceeded");
  // Cancelling a queued job says so in the code as well.
  const JobRecord q = Create(*s);
  ASSERT_TRUE(s->RequestCancel(q.id).ok());
  EXPECT_EQ(s->GetJob(q.id)->error_code, "cancelled");
}

TEST_F(StoreTest, ConcurrentFirstOpensMigrateOnce) {
  std::vector<std::thread> threads;
  std::vector<Status> results(4);
  for (int i = 0; i < 4; ++i) {
    threads.emplace_back([&, i] {
      auto s = OpenSqliteStore(path_, Options());
      results[static_cast<size_t>(i)] = s.status();
    });
  }
  for (auto& t : threads) t.join();
  for (const Status& st : results) EXPECT_TRUE(st.ok()) << st.ToString();
  EXPECT_EQ(RawQuery("SELECT count(*) FROM schema_migrations"),
            std::to_string(kSqliteSchemaVersion));
}

TEST_F(StoreTest, RefusesNewerSchema) {
  { ASSERT_TRUE(Open()); }
  RawExec("INSERT INTO schema_migrations (version, name, applied_at) VALUES (" +
          std::to_string(kSqliteSchemaVersion + 1) + ", 'from the future', 0)");
  auto s = OpenSqliteStore(path_, Options());
  ASSERT_FALSE(s.ok());
  EXPECT_EQ(s.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(s.status().message().find("newer"), std::string::npos) << s.status().ToString();
  EXPECT_NE(s.status().message().find(std::to_string(kSqliteSchemaVersion + 1)), std::string::npos);
  check_integrity_ = false;  // the store rightly refuses this file
}

TEST_F(StoreTest, RefusesForeignDatabasesAndBadOptions) {
  RawExec("PRAGMA application_id = 42; CREATE TABLE t (x)");
  auto foreign = OpenSqliteStore(path_, Options());
  ASSERT_FALSE(foreign.ok());
  EXPECT_EQ(foreign.status().code(), StatusCode::kFailedPrecondition);

  // Another application's database without an application id: refused, and left exactly as it
  // was (not migrated into, not even switched to WAL).
  const std::string other = (fs::path(dir_) / "other.db").string();
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(other.c_str(), &db), SQLITE_OK);
    ASSERT_EQ(sqlite3_exec(db, "CREATE TABLE notes (x); INSERT INTO notes VALUES (1);", nullptr,
                           nullptr, nullptr),
              SQLITE_OK);
    sqlite3_close(db);
  }
  const auto before = fs::file_size(other);
  std::string bytes_before;
  {
    std::ifstream in(other, std::ios::binary);
    bytes_before.assign(std::istreambuf_iterator<char>(in), {});
  }
  auto unmarked = OpenSqliteStore(other, Options());
  ASSERT_FALSE(unmarked.ok());
  EXPECT_EQ(unmarked.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(unmarked.status().message().find("another application (tables notes)"),
            std::string::npos)
      << unmarked.status().ToString();
  EXPECT_EQ(fs::file_size(other), before);
  {
    std::ifstream in(other, std::ios::binary);
    EXPECT_EQ(std::string(std::istreambuf_iterator<char>(in), {}), bytes_before);
  }
  EXPECT_FALSE(fs::exists(other + "-wal"));

  const std::string junk = (fs::path(dir_) / "junk.db").string();
  std::ofstream(junk) << std::string(4096, 'x');
  auto not_db = OpenSqliteStore(junk, Options());
  ASSERT_FALSE(not_db.ok());
  EXPECT_EQ(not_db.status().code(), StatusCode::kInternal) << not_db.status().ToString();

  SqliteOptions o = Options();
  o.busy_timeout_ms = -1;
  EXPECT_EQ(o.Validate().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(OpenSqliteStore(path_ + ".x", o).status().code(), StatusCode::kInvalidArgument);
  o = Options();
  o.cache_kib = 10;
  EXPECT_EQ(o.Validate().field(), "cache_kib");
  o.cache_kib = 256;
  EXPECT_TRUE(o.Validate().ok());
  EXPECT_TRUE(OpenSqliteStore(path_ + ".small", o).ok());

  o = Options();
  o.create_if_missing = false;
  auto missing = OpenSqliteStore((fs::path(dir_) / "missing.db").string(), o);
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_FALSE(fs::exists(fs::path(dir_) / "missing.db"));
  check_integrity_ = false;
}

// --- Ids --------------------------------------------------------------------------------------

TEST(GenerateIdTest, SortableUniqueUrlSafe) {
  std::vector<std::string> ids;
  std::set<std::string> unique;
  for (int i = 0; i < 5000; ++i) {
    ids.push_back(GenerateId(1.7e9 + i * 0.001));
    unique.insert(ids.back());
  }
  EXPECT_EQ(unique.size(), ids.size());
  EXPECT_TRUE(std::is_sorted(ids.begin(), ids.end()));
  for (const std::string& id : ids) {
    ASSERT_EQ(id.size(), 26u);
    for (char c : id) {
      EXPECT_TRUE((c >= '0' && c <= '9') || (c >= 'a' && c <= 'z')) << id;
    }
  }
  // Many in one millisecond are still distinct.
  std::set<std::string> same_ms;
  for (int i = 0; i < 5000; ++i) same_ms.insert(GenerateId(1.7e9));
  EXPECT_EQ(same_ms.size(), 5000u);
}

// --- Create, get, list ------------------------------------------------------------------------

TEST_P(AnyStoreTest, CreateGetAndValidate) {
  auto s = Open();
  ASSERT_TRUE(s);
  clock_.Set(5000.25);
  auto created = s->CreateJob(Job("identification", "ident A", 2));
  ASSERT_TRUE(created.ok()) << created.status().ToString();
  const JobRecord& c = *created;
  EXPECT_EQ(c.status, kStatusQueued);
  EXPECT_EQ(c.attempt, 0);
  EXPECT_EQ(c.max_attempts, 2);
  EXPECT_EQ(c.created_at, 5000.25);
  EXPECT_EQ(c.id.size(), 26u);

  auto got = s->GetJob(c.id);
  ASSERT_TRUE(got.ok()) << got.status().ToString();
  EXPECT_EQ(got->id, c.id);
  EXPECT_EQ(got->type, "identification");
  EXPECT_EQ(got->name, "ident A");
  EXPECT_EQ(got->spec_json, c.spec_json);
  EXPECT_EQ(got->status, kStatusQueued);
  EXPECT_EQ(got->created_at, 5000.25);
  EXPECT_EQ(got->result_json, "");
  EXPECT_EQ(got->parent_id, "");
  EXPECT_FALSE(got->cancel_requested);

  // A child job, and its parent must exist.
  NewJob child = Job("simulation", "child");
  child.parent_id = c.id;
  auto ch = s->CreateJob(child);
  ASSERT_TRUE(ch.ok()) << ch.status().ToString();
  EXPECT_EQ(s->GetJob(ch->id)->parent_id, c.id);
  child.parent_id = "nope";
  EXPECT_EQ(s->CreateJob(child).status().code(), StatusCode::kNotFound);

  NewJob bad = Job("", "x");
  EXPECT_EQ(s->CreateJob(bad).status().code(), StatusCode::kInvalidArgument);
  bad = Job("t", "x", 0);
  auto st = s->CreateJob(bad).status();
  EXPECT_EQ(st.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(st.field(), "max_attempts");

  // A batch is all or nothing.
  std::vector<NewJob> batch = {Job("a", "1"), Job("b", "2"), Job("c", "3", 0)};
  auto b = s->CreateJobs(batch);
  EXPECT_EQ(b.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(b.status().field(), "[2].max_attempts");
  batch = {Job("a", "1"), Job("b", "2")};
  batch[1].parent_id = "missing";
  EXPECT_EQ(s->CreateJobs(batch).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(*s->QueueDepth(), 2);
  batch[1].parent_id.clear();
  auto ok = s->CreateJobs(batch);
  ASSERT_TRUE(ok.ok());
  ASSERT_EQ(ok->size(), 2u);
  EXPECT_EQ((*ok)[1].type, "b");
  EXPECT_EQ(*s->QueueDepth(), 4);
}

TEST_P(AnyStoreTest, ListFiltersAndOrder) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord parent = Create(*s, "experiment", "exp paper");
  std::vector<JobRecord> all = {parent};
  for (int i = 0; i < 6; ++i) {
    NewJob j = Job(i % 2 ? "simulation" : "identification", "run " + std::to_string(i));
    if (i < 3) j.parent_id = parent.id;
    auto r = s->CreateJob(j);
    ASSERT_TRUE(r.ok());
    all.push_back(*r);
    clock_.Advance(1.0);
  }
  // Make statuses differ: the oldest (the experiment) runs; run 0 is cancelled.
  Claim(*s, "w1");
  ASSERT_TRUE(s->RequestCancel(all[1].id).ok());

  auto page = s->ListJobs(JobFilter{});
  ASSERT_TRUE(page.ok());
  ASSERT_EQ(page->jobs.size(), 7u);
  EXPECT_TRUE(page->next_cursor.empty());
  for (size_t i = 0; i < 7; ++i) EXPECT_EQ(page->jobs[i].id, all[6 - i].id) << "newest first";

  JobFilter f;
  f.type = "simulation";
  page = s->ListJobs(f);
  ASSERT_TRUE(page.ok());
  ASSERT_EQ(page->jobs.size(), 3u);
  for (const auto& j : page->jobs) EXPECT_EQ(j.type, "simulation");

  f = JobFilter{};
  f.status = kStatusRunning;
  page = s->ListJobs(f);
  ASSERT_TRUE(page.ok());
  ASSERT_EQ(page->jobs.size(), 1u);
  EXPECT_EQ(page->jobs[0].id, parent.id);

  f.status = kStatusCancelled;
  page = s->ListJobs(f);
  ASSERT_EQ(page->jobs.size(), 1u);
  EXPECT_EQ(page->jobs[0].id, all[1].id);

  f = JobFilter{};
  f.name_contains = "run ";
  page = s->ListJobs(f);
  EXPECT_EQ(page->jobs.size(), 6u);
  f.name_contains = "un 4";
  page = s->ListJobs(f);
  ASSERT_EQ(page->jobs.size(), 1u);
  EXPECT_EQ(page->jobs[0].name, "run 4");
  f.name_contains = "RUN";  // ASCII case is ignored
  EXPECT_EQ(s->ListJobs(f)->jobs.size(), 6u);
  f.name_contains = "Un 4";
  ASSERT_EQ(s->ListJobs(f)->jobs.size(), 1u);
  f.name_contains = "%";  // no LIKE wildcards
  EXPECT_EQ(s->ListJobs(f)->jobs.size(), 0u);

  f = JobFilter{};
  f.parent_id = parent.id;
  EXPECT_EQ(s->ListJobs(f)->jobs.size(), 3u);
  f.type = "identification";
  f.status = kStatusQueued;
  page = s->ListJobs(f);
  ASSERT_EQ(page->jobs.size(), 1u);  // run 2 (run 0 was cancelled)
  EXPECT_EQ(page->jobs[0].name, "run 2");

  // Only the jobs that are nobody's children: the experiment and runs 3 to 5, newest first, a
  // page at a time.
  f = JobFilter{};
  f.top_level = true;
  page = s->ListJobs(f);
  ASSERT_TRUE(page.ok());
  ASSERT_EQ(page->jobs.size(), 4u);
  EXPECT_EQ(page->jobs[0].name, "run 5");
  EXPECT_EQ(page->jobs[3].id, parent.id);
  for (const auto& j : page->jobs) EXPECT_TRUE(j.parent_id.empty()) << j.name;
  f.limit = 3;
  page = s->ListJobs(f);
  ASSERT_EQ(page->jobs.size(), 3u);
  f.cursor = page->next_cursor;
  page = s->ListJobs(f);
  ASSERT_EQ(page->jobs.size(), 1u);
  EXPECT_EQ(page->jobs[0].id, parent.id);

  f = JobFilter{};
  f.status = "done";
  EXPECT_EQ(s->ListJobs(f).status().code(), StatusCode::kInvalidArgument);
  f = JobFilter{};
  f.limit = 0;
  EXPECT_EQ(s->ListJobs(f).status().code(), StatusCode::kInvalidArgument);
  f.limit = 1001;
  EXPECT_EQ(s->ListJobs(f).status().code(), StatusCode::kInvalidArgument);
  f = JobFilter{};
  for (const char* bad : {"x", "0123456789abcdef", "zz23456789abcdef.abc", "7ff0000000000000.a",
                          "3ff0000000000000.a'b"}) {
    f.cursor = bad;
    auto r = s->ListJobs(f);
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument) << bad;
    EXPECT_EQ(r.status().field(), "cursor");
  }
}

// Every page of a sorted or filtered list, following its cursors; the ids in order.
std::vector<std::string> AllPages(Store& s, JobFilter f) {
  std::vector<std::string> ids;
  for (int pages = 0; pages < 100; ++pages) {
    auto page = s.ListJobs(f);
    EXPECT_TRUE(page.ok()) << page.status().ToString();
    if (!page.ok()) break;
    for (const JobRecord& j : page->jobs) ids.push_back(j.id);
    if (page->next_cursor.empty()) break;
    EXPECT_EQ(page->jobs.size(), static_cast<size_t>(f.limit));
    f.cursor = page->next_cursor;
  }
  return ids;
}

// Jobs of the sort and search test: kinds, specs and a metric "score" (kNone: not reported).
constexpr double kNone = 12345.0;

TEST_P(AnyStoreTest, SortsByAMetricOverEveryPageAndSearchesByConditions) {
  auto s = Open();
  ASSERT_TRUE(s);
  const double inf = std::numeric_limits<double>::infinity();
  const std::vector<double> score = {3, 1, 2, std::nan(""), 1, kNone, 5, -inf, 2, 4, kNone, 0.5};
  const size_t n = score.size();
  std::vector<JobRecord> jobs;
  for (size_t i = 0; i < n; ++i) {
    NewJob j = Job(i % 3 ? "experiment" : "identify", "job " + std::to_string(i));
    j.spec_json = R"({"type":")" + j.type + R"(","rknn":{"seed":)" + std::to_string(i % 4) +
                  R"(},"plant":{"stiffness":")" + (i % 2 ? "printed" : "continuous") +
                  R"("},"plots":)" + (i % 2 ? "false" : "true") + "}";
    auto r = s->CreateJob(j);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    jobs.push_back(*r);
    clock_.Advance(1.0);
  }
  for (size_t i = 0; i < n; ++i) {
    const JobRecord c = Claim(*s, "w1");
    ASSERT_EQ(c.id, jobs[i].id);
    JobOutcome o;
    o.status = kStatusSucceeded;
    o.result_json = "{}";
    if (score[i] != kNone) o.metrics["score"] = score[i];
    o.metrics["index"] = static_cast<double>(i);
    ASSERT_TRUE(s->CompleteJob(c.id, c.attempt, o).ok());
  }
  auto all_pages = [&](const JobFilter& f) { return AllPages(*s, f); };
  // Expected: valued jobs by value (ties by id), then those without one or with NaN, by id.
  auto expected = [&](bool ascending, const std::function<bool(size_t)>& keep) {
    std::vector<size_t> idx;
    for (size_t i = 0; i < n; ++i)
      if (keep(i)) idx.push_back(i);
    auto missing = [&](size_t i) { return score[i] == kNone || std::isnan(score[i]); };
    std::sort(idx.begin(), idx.end(), [&](size_t a, size_t b) {
      if (missing(a) != missing(b)) return missing(b);
      if (!missing(a) && score[a] != score[b])
        return ascending ? score[a] < score[b] : score[a] > score[b];
      return jobs[a].id < jobs[b].id;
    });
    std::vector<std::string> ids;
    for (size_t i : idx) ids.push_back(jobs[i].id);
    return ids;
  };
  JobFilter f;
  f.limit = 3;
  f.sort_metric = "score";
  f.ascending = true;
  EXPECT_EQ(all_pages(f), expected(true, [](size_t) { return true; }));
  f.ascending = false;
  EXPECT_EQ(all_pages(f), expected(false, [](size_t) { return true; }));
  f.limit = 1;  // a page per job, every cursor kind (a value, -inf, none)
  EXPECT_EQ(all_pages(f), expected(false, [](size_t) { return true; }));
  // A cursor is tied to its sort.
  f.limit = 3;
  auto first = s->ListJobs(f);
  ASSERT_TRUE(first.ok());
  JobFilter other = f;
  other.cursor = first->next_cursor;
  other.ascending = true;
  EXPECT_EQ(s->ListJobs(other).status().field(), "cursor");
  other.ascending = false;
  other.sort_metric = "index";
  EXPECT_EQ(s->ListJobs(other).status().field(), "cursor");
  other.sort_metric.clear();
  EXPECT_EQ(s->ListJobs(other).status().field(), "cursor");

  using C = JobCondition;
  auto metric = [](const std::string& key, C::Op op, double v) {
    C c;
    c.subject = C::Subject::kMetric;
    c.key = key;
    c.op = op;
    c.number = v;
    return c;
  };
  auto param_number = [](const std::string& key, C::Op op, double v) {
    C c;
    c.subject = C::Subject::kParam;
    c.key = key;
    c.op = op;
    c.number = v;
    return c;
  };
  auto text = [](C::Subject subject, const std::string& key, C::Op op, const std::string& v) {
    C c;
    c.subject = subject;
    c.key = key;
    c.op = op;
    c.literal = C::Literal::kText;
    c.text = v;
    return c;
  };
  // The ids of the jobs a search finds, newest first, and those it should.
  auto found = [&](const std::vector<C>& conditions) {
    JobFilter g;
    g.limit = 1000;
    g.conditions = conditions;
    auto page = s->ListJobs(g);
    EXPECT_TRUE(page.ok()) << page.status().ToString();
    std::set<std::string> ids;
    if (page.ok())
      for (const JobRecord& j : page->jobs) ids.insert(j.id);
    return ids;
  };
  auto want = [&](const std::function<bool(size_t)>& keep) {
    std::set<std::string> ids;
    for (size_t i = 0; i < n; ++i)
      if (keep(i)) ids.insert(jobs[i].id);
    return ids;
  };
  auto valued = [&](size_t i) { return score[i] != kNone && !std::isnan(score[i]); };
  EXPECT_EQ(found({metric("score", C::Op::kLt, 2.5)}),
            want([&](size_t i) { return valued(i) && score[i] < 2.5; }));
  EXPECT_EQ(found({metric("score", C::Op::kNe, 1)}),
            want([&](size_t i) { return valued(i) && score[i] != 1; }));
  EXPECT_EQ(found({metric("score", C::Op::kGe, 4)}),
            want([&](size_t i) { return valued(i) && score[i] >= 4; }));
  EXPECT_EQ(found({param_number("rknn.seed", C::Op::kEq, 3)}),
            want([](size_t i) { return i % 4 == 3; }));
  EXPECT_EQ(found({text(C::Subject::kParam, "rknn.seed", C::Op::kEq, "3")}),
            want([](size_t i) { return i % 4 == 3; }))
      << "a text that reads as a number matches the number";
  EXPECT_EQ(found({param_number("rknn.seed", C::Op::kGt, 1)}),
            want([](size_t i) { return i % 4 > 1; }));
  EXPECT_EQ(found({text(C::Subject::kParam, "plant.stiffness", C::Op::kEq, "printed")}),
            want([](size_t i) { return i % 2 == 1; }));
  EXPECT_EQ(found({text(C::Subject::kParam, "plant.stiffness", C::Op::kLike, "PRINT%")}),
            want([](size_t i) { return i % 2 == 1; }));
  EXPECT_EQ(found({param_number("plant.stiffness", C::Op::kGt, 0)}),
            want([](size_t) { return false; }))
      << "a text parameter never compares with a number";
  C plots;
  plots.subject = C::Subject::kParam;
  plots.key = "plots";
  plots.literal = C::Literal::kBool;
  plots.number = 1.0;
  EXPECT_EQ(found({plots}), want([](size_t i) { return i % 2 == 0; }));
  EXPECT_EQ(found({param_number("no.such.path", C::Op::kEq, 1)}),
            want([](size_t) { return false; }));
  EXPECT_EQ(found({text(C::Subject::kAttribute, "type", C::Op::kEq, "identify")}),
            want([](size_t i) { return i % 3 == 0; }));
  EXPECT_EQ(found({text(C::Subject::kAttribute, "name", C::Op::kLike, "JOB 1%")}),
            want([](size_t i) { return i == 1 || i == 10 || i == 11; }));
  C after;
  after.subject = C::Subject::kAttribute;
  after.key = "created_at";
  after.op = C::Op::kGe;
  after.number = jobs[5].created_at;
  EXPECT_EQ(found({after}), want([](size_t i) { return i >= 5; }));
  EXPECT_EQ(found({metric("score", C::Op::kGt, 0),
                   text(C::Subject::kAttribute, "type", C::Op::kEq, "experiment"),
                   param_number("rknn.seed", C::Op::kGe, 1)}),
            want([&](size_t i) { return valued(i) && score[i] > 0 && i % 3 && i % 4 >= 1; }));
  // A search and a sort together, a page at a time.
  f = JobFilter{};
  f.limit = 2;
  f.sort_metric = "score";
  f.ascending = true;
  f.conditions = {text(C::Subject::kAttribute, "type", C::Op::kEq, "experiment")};
  EXPECT_EQ(all_pages(f), expected(true, [](size_t i) { return i % 3 != 0; }));

  // Refusals name the condition.
  for (const C& bad :
       {text(C::Subject::kAttribute, "owner", C::Op::kEq, "x"),
        text(C::Subject::kMetric, "score", C::Op::kEq, "1"), metric("bad name", C::Op::kLt, 1),
        metric("score", C::Op::kLt, inf), param_number("rknn..seed", C::Op::kEq, 1),
        text(C::Subject::kAttribute, "created_at", C::Op::kEq, "x")}) {
    JobFilter g;
    g.conditions = {metric("score", C::Op::kGt, 0), bad};
    auto r = s->ListJobs(g);
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument) << bad.key;
    EXPECT_EQ(r.status().field(), "conditions[1]") << bad.key;
  }
  JobFilter many;
  many.conditions.assign(17, metric("score", C::Op::kGt, 0));
  EXPECT_EQ(s->ListJobs(many).status().field(), "conditions");
  JobFilter bad_sort;
  bad_sort.sort_metric = "score; DROP TABLE jobs";
  EXPECT_EQ(s->ListJobs(bad_sort).status().field(), "sort");
}

// Follows next_cursor to the end, checking order and that nothing repeats.
std::vector<std::string> ListAll(Store& s, JobFilter f) {
  std::vector<std::string> ids;
  std::set<std::string> seen;
  double last_t = std::numeric_limits<double>::infinity();
  std::string last_id = "~";
  for (int pages = 0; pages < 10000; ++pages) {
    auto page = s.ListJobs(f);
    EXPECT_TRUE(page.ok()) << page.status().ToString();
    if (!page.ok()) break;
    EXPECT_LE(page->jobs.size(), static_cast<size_t>(f.limit));
    for (const JobRecord& j : page->jobs) {
      EXPECT_TRUE(seen.insert(j.id).second) << "duplicate " << j.id;
      EXPECT_TRUE(j.created_at < last_t || (j.created_at == last_t && j.id < last_id))
          << "order broken at " << j.id;
      last_t = j.created_at;
      last_id = j.id;
      ids.push_back(j.id);
    }
    if (page->next_cursor.empty()) break;
    EXPECT_EQ(page->jobs.size(), static_cast<size_t>(f.limit));
    f.cursor = page->next_cursor;
  }
  return ids;
}

// name, type, status and created_at sort the whole store in byte order either way, ties by
// id, a page at a time; a cursor is tied to its field and order.
TEST_P(AnyStoreTest, SortsByAJobFieldOverEveryPage) {
  auto s = Open();
  ASSERT_TRUE(s);
  // Names with case, a space, non-ASCII bytes, a quote, ties and an empty one.
  const std::vector<std::string> names = {"b", "a",    "B", "b", "", "z y", "\xc3\xa9t\xc3\xa9",
                                          "a", "it's", "A"};
  std::vector<JobRecord> jobs;
  for (size_t i = 0; i < names.size(); ++i) {
    auto r = s->CreateJob(Job(i % 3 ? "experiment" : "identify", names[i]));
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    jobs.push_back(*r);
    if (i % 4 != 3) clock_.Advance(1.0);  // some equal creation times
  }
  ASSERT_TRUE(s->RequestCancel(jobs[2].id).ok());
  ASSERT_TRUE(s->RequestCancel(jobs[5].id).ok());
  for (JobRecord& j : jobs) j = *s->GetJob(j.id);
  auto all_pages = [&](const JobFilter& f) { return AllPages(*s, f); };
  for (const std::string field : {"name", "type", "status", "created_at"}) {
    auto key = [&](const JobRecord& j) -> std::string {
      if (field == "name") return j.name;
      if (field == "type") return j.type;
      if (field == "status") return j.status;
      char buf[32];
      std::snprintf(buf, sizeof buf, "%020.6f", j.created_at);
      return buf;
    };
    for (bool asc : {true, false}) {
      std::vector<JobRecord> want = jobs;
      std::sort(want.begin(), want.end(), [&](const JobRecord& a, const JobRecord& b) {
        const std::string ka = key(a), kb = key(b);
        if (ka != kb) return asc ? ka < kb : ka > kb;
        return asc ? a.id < b.id : a.id > b.id;
      });
      std::vector<std::string> want_ids;
      for (const JobRecord& j : want) want_ids.push_back(j.id);
      for (int limit : {1, 3, 100}) {
        JobFilter f;
        f.sort_attribute = field;
        f.ascending = asc;
        f.limit = limit;
        EXPECT_EQ(all_pages(f), want_ids) << field << (asc ? " asc" : " desc") << " by " << limit;
      }
    }
  }
  JobFilter f;
  f.sort_attribute = "name";
  f.ascending = true;
  f.limit = 2;
  auto first = s->ListJobs(f);
  ASSERT_TRUE(first.ok());
  JobFilter other = f;
  other.cursor = first->next_cursor;
  other.ascending = false;
  EXPECT_EQ(s->ListJobs(other).status().field(), "cursor");
  other.ascending = true;
  other.sort_attribute = "type";
  EXPECT_EQ(s->ListJobs(other).status().field(), "cursor");
  other.sort_attribute.clear();
  EXPECT_EQ(s->ListJobs(other).status().field(), "cursor");
  other.sort_attribute = "priority";
  other.cursor.clear();
  EXPECT_EQ(s->ListJobs(other).status().field(), "sort");
}

TEST_P(AnyStoreTest, PaginationVisitsEveryJobOnce) {
  auto s = Open();
  ASSERT_TRUE(s);
  std::set<std::string> sims, everything;
  for (int i = 0; i < 237; ++i) {
    const JobRecord j = Create(*s, i % 3 ? "simulation" : "training", "j" + std::to_string(i));
    everything.insert(j.id);
    if (i % 3) sims.insert(j.id);
  }
  for (int limit : {1, 10, 50, 237, 1000}) {
    JobFilter f;
    f.limit = limit;
    const auto ids = ListAll(*s, f);
    EXPECT_EQ(std::set<std::string>(ids.begin(), ids.end()), everything) << "limit " << limit;
    EXPECT_EQ(ids.size(), everything.size());
  }
  JobFilter f;
  f.type = "simulation";
  f.limit = 7;
  const auto ids = ListAll(*s, f);
  EXPECT_EQ(std::set<std::string>(ids.begin(), ids.end()), sims);

  // New jobs created mid-way are newer: they do not shift later pages.
  f = JobFilter{};
  f.limit = 20;
  auto first = s->ListJobs(f);
  ASSERT_TRUE(first.ok());
  for (int i = 0; i < 30; ++i) Create(*s, "simulation", "late");
  f.cursor = first->next_cursor;
  std::vector<std::string> rest = ListAll(*s, f);
  std::set<std::string> seen(rest.begin(), rest.end());
  for (const auto& j : first->jobs) seen.insert(j.id);
  EXPECT_EQ(seen, everything);
}

TEST_P(AnyStoreTest, PaginationWithEqualCreationTimes) {
  auto s = Open();
  ASSERT_TRUE(s);
  clock_.Set(1700000000.0);
  std::vector<NewJob> batch;
  for (int i = 0; i < 250; ++i) batch.push_back(Job("simulation", "same time"));
  auto created = s->CreateJobs(batch);
  ASSERT_TRUE(created.ok());
  std::set<std::string> everything;
  for (const auto& j : *created) {
    EXPECT_EQ(j.created_at, 1700000000.0);
    everything.insert(j.id);
  }
  for (int limit : {1, 3, 10, 64}) {
    JobFilter f;
    f.limit = limit;
    const auto ids = ListAll(*s, f);
    EXPECT_EQ(ids.size(), 250u) << "limit " << limit;
    EXPECT_EQ(std::set<std::string>(ids.begin(), ids.end()), everything);
    f.status = kStatusQueued;
    EXPECT_EQ(ListAll(*s, f).size(), 250u);
  }
}

// --- Claims -----------------------------------------------------------------------------------

TEST_P(AnyStoreTest, ClaimsOldestFirstAndSetsLease) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord a = Create(*s), b = Create(*s), c = Create(*s);
  clock_.Set(2000.0);
  auto got = s->ClaimNextJob("w1", 30.0, 2000.0);
  ASSERT_TRUE(got.ok() && got->has_value());
  const JobRecord& j = **got;
  EXPECT_EQ(j.id, a.id);
  EXPECT_EQ(j.status, kStatusRunning);
  EXPECT_EQ(j.attempt, 1);
  EXPECT_EQ(j.lease_owner, "w1");
  EXPECT_EQ(j.lease_deadline, 2030.0);
  EXPECT_EQ(j.started_at, 2000.0);
  EXPECT_EQ(Claim(*s, "w2").id, b.id);
  EXPECT_EQ(Claim(*s, "w1").id, c.id);
  auto none = s->ClaimNextJob("w1", 30.0, 2001.0);
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->has_value());
  EXPECT_EQ(*s->QueueDepth(), 0);
  auto counts = s->CountJobsByStatus();
  ASSERT_TRUE(counts.ok());
  EXPECT_EQ(counts->size(), 5u);
  EXPECT_EQ(counts->at(kStatusRunning), 3);
  EXPECT_EQ(counts->at(kStatusQueued), 0);

  EXPECT_EQ(s->ClaimNextJob("", 30, 1).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(s->ClaimNextJob("w", 0, 1).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(s->ClaimNextJob("w", 1, NAN).status().code(), StatusCode::kInvalidArgument);
}

TEST_P(AnyStoreTest, AClaimTakesOnlyTheTypesOfItsScope) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord study = Create(*s, "study"), sim = Create(*s, "simulate"),
                  ident = Create(*s, "identify");
  const ClaimScope workers{{}, {"study"}}, coordinator{{"study"}, {}};
  auto w = s->ClaimNextJob("w1", 30, 2000, workers);
  ASSERT_TRUE(w.ok() && w->has_value()) << w.status().ToString();
  EXPECT_EQ((*w)->id, sim.id);  // the older study is not the worker's
  auto c = s->ClaimNextJob("c1", 30, 2000, coordinator);
  ASSERT_TRUE(c.ok() && c->has_value());
  EXPECT_EQ((*c)->id, study.id);
  auto none = s->ClaimNextJob("c1", 30, 2000, coordinator);
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->has_value());  // the identify job stays for the workers
  auto both = s->ClaimNextJob("w2", 30, 2000, ClaimScope{{"identify", "simulate"}, {"simulate"}});
  ASSERT_TRUE(both.ok() && both->has_value());
  EXPECT_EQ((*both)->id, ident.id);
  // Types are bound as values, never spliced into the SQL.
  Create(*s, "x' OR '1'='1");
  auto odd = s->ClaimNextJob("w3", 30, 2000, ClaimScope{{"x' OR '1'='1"}, {}});
  ASSERT_TRUE(odd.ok() && odd->has_value());
  EXPECT_EQ((*odd)->type, "x' OR '1'='1");
  ClaimScope big;
  big.only_types.assign(9, "t");
  EXPECT_EQ(s->ClaimNextJob("w", 30, 2000, big).status().code(), StatusCode::kInvalidArgument);
}

TEST_P(AnyStoreTest, JobStatsCountByStatusAndTypeAndHistogramRunTimes) {
  auto s = Open();
  ASSERT_TRUE(s);
  Create(*s, "simulate");
  Create(*s, "simulate");
  Create(*s, "identify");
  clock_.Set(2000.0);
  const JobRecord a = Claim(*s, "w1");
  clock_.Set(2002.5);
  JobOutcome done;
  done.status = kStatusSucceeded;
  ASSERT_TRUE(s->CompleteJob(a.id, a.attempt, done).ok());
  auto st = s->JobStats({1.0, 2.5, 10.0});
  ASSERT_TRUE(st.ok()) << st.status().ToString();
  EXPECT_EQ((st->by_status_type.at({kStatusSucceeded, "simulate"})), 1);
  EXPECT_EQ((st->by_status_type.at({kStatusQueued, "simulate"})), 1);
  EXPECT_EQ((st->by_status_type.at({kStatusQueued, "identify"})), 1);
  EXPECT_EQ(st->by_status_type.size(), 3u);
  ASSERT_EQ(st->durations_by_type.count("simulate"), 1u);
  const JobStatistics::Durations& d = st->durations_by_type.at("simulate");
  EXPECT_EQ(d.le, (std::vector<int64_t>{0, 1, 1}));
  EXPECT_EQ(d.count, 1);
  EXPECT_DOUBLE_EQ(d.sum_seconds, 2.5);
  EXPECT_EQ(st->durations_by_type.count("identify"), 0u);
  EXPECT_EQ(s->JobStats({2.0, 1.0}).status().code(), StatusCode::kInvalidArgument);
}

TEST_P(AnyStoreTest, TwoConnectionsNeverClaimTheSameJob) {
  auto s = Open();
  ASSERT_TRUE(s);
  std::vector<NewJob> batch(300, Job("simulation", "x"));
  ASSERT_TRUE(s->CreateJobs(batch).ok());

  // Interleaved on one thread...
  auto other = Open();
  ASSERT_TRUE(other);
  std::set<std::string> claimed;
  for (int i = 0; i < 50; ++i) {
    EXPECT_TRUE(claimed.insert(Claim(*s, "a").id).second);
    EXPECT_TRUE(claimed.insert(Claim(*other, "b").id).second);
  }
  // ...and racing from two threads, each with its own store.
  std::vector<std::vector<std::string>> got(2);
  std::vector<Status> errors(2);
  const std::string location = Location();
  std::vector<std::thread> threads;
  for (int t = 0; t < 2; ++t) {
    threads.emplace_back([&, t] {
      auto mine = OpenStore(location, Options());
      if (!mine.ok()) {
        errors[static_cast<size_t>(t)] = mine.status();
        return;
      }
      for (;;) {
        auto c = (*mine)->ClaimNextJob("t" + std::to_string(t), 30.0, 3000.0);
        if (!c.ok()) {
          errors[static_cast<size_t>(t)] = c.status();
          return;
        }
        if (!c->has_value()) return;
        got[static_cast<size_t>(t)].push_back((*c)->id);
      }
    });
  }
  for (auto& t : threads) t.join();
  for (const Status& e : errors) EXPECT_TRUE(e.ok()) << e.ToString();
  for (const auto& ids : got) {
    for (const auto& id : ids) EXPECT_TRUE(claimed.insert(id).second) << "claimed twice: " << id;
  }
  EXPECT_EQ(claimed.size(), 300u);
}

TEST_P(AnyStoreTest, ForkedWorkersNeverClaimTheSameJob) {
  constexpr int kJobs = 400;
  constexpr int kWorkers = 4;
  {
    auto s = Open();
    ASSERT_TRUE(s);
    std::vector<NewJob> batch(kJobs, Job("simulation", "forked"));
    ASSERT_TRUE(s->CreateJobs(batch).ok());
  }  // closed before fork: no connection is carried into the children

  const std::string location = Location();
  // A start line: the children wait until the parent closes the pipe after the last fork.
  int gate[2];
  ASSERT_EQ(pipe(gate), 0);
  std::vector<pid_t> pids;
  for (int w = 0; w < kWorkers; ++w) {
    const pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) {
      // Child: its own store; claim, report progress and complete until the queue is empty.
      close(gate[1]);
      char byte = 0;
      if (read(gate[0], &byte, 1) != 0) _exit(50);
      const std::string worker = "proc" + std::to_string(w);
      int code = 0;
      {
        std::ofstream out((fs::path(dir_) / (worker + ".ids")).string());
        auto s = OpenStore(location, Options());
        if (!s.ok()) _exit(10 + static_cast<int>(s.status().code()));
        for (;;) {
          auto c = (*s)->ClaimNextJob(worker, 60.0, 4000.0);
          if (!c.ok()) {
            code = 20 + static_cast<int>(c.status().code());
            break;
          }
          if (!c->has_value()) break;
          const JobRecord& j = **c;
          out << j.id << "\n";
          usleep(200);  // a little work, so that the others get their turn
          auto p = (*s)->UpdateProgress(j.id, j.attempt, R"({"step":1})");
          JobOutcome o;
          o.status = kStatusSucceeded;
          o.result_json = R"({"worker":")" + worker + R"("})";
          o.metrics["worker"] = w;
          const Status st = p.ok() ? (*s)->CompleteJob(j.id, j.attempt, o) : p.status();
          if (!st.ok()) {
            code = 30 + static_cast<int>(st.code());
            break;
          }
        }
        out.flush();
        if (!out) code = 40;
      }
      _exit(code);
    }
    pids.push_back(pid);
  }
  close(gate[0]);
  close(gate[1]);  // go
  for (pid_t pid : pids) {
    int status = 0;
    ASSERT_EQ(waitpid(pid, &status, 0), pid);
    ASSERT_TRUE(WIFEXITED(status));
    EXPECT_EQ(WEXITSTATUS(status), 0);
  }
  std::multiset<std::string> claimed;
  int workers_with_work = 0;
  for (int w = 0; w < kWorkers; ++w) {
    std::ifstream in((fs::path(dir_) / ("proc" + std::to_string(w) + ".ids")).string());
    std::string id;
    int n = 0;
    while (std::getline(in, id)) {
      claimed.insert(id);
      ++n;
    }
    if (n > 0) ++workers_with_work;
  }
  EXPECT_EQ(claimed.size(), static_cast<size_t>(kJobs));
  EXPECT_EQ(std::set<std::string>(claimed.begin(), claimed.end()).size(), claimed.size())
      << "a job was claimed twice";
  EXPECT_GE(workers_with_work, 2) << "the workers did not actually run side by side";

  auto s = Open();
  ASSERT_TRUE(s);
  auto counts = s->CountJobsByStatus();
  ASSERT_TRUE(counts.ok());
  EXPECT_EQ(counts->at(kStatusSucceeded), kJobs);
  JobFilter f;
  f.limit = 1000;
  auto page = s->ListJobs(f);
  ASSERT_TRUE(page.ok());
  for (const auto& j : page->jobs) {
    EXPECT_EQ(j.attempt, 1) << j.id;
    EXPECT_EQ(j.result_json, R"({"worker":")" + j.lease_owner + R"("})");
    EXPECT_EQ(j.progress_json, R"({"step":1})");
  }
}

TEST_P(AnyStoreTest, StoreIsUnusableAfterFork) {
  auto s = Open();
  ASSERT_TRUE(s);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    auto depth = s->QueueDepth();
    const int code = depth.ok()                                                 ? 1
                     : depth.status().code() == StatusCode::kFailedPrecondition ? 0
                                                                                : 2;
    s.reset();  // must not close the parent's connection
    _exit(code);
  }
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  EXPECT_TRUE(s->QueueDepth().ok());  // the parent's store still works
}

// --- Leases, progress, completion ------------------------------------------------------------

TEST_P(AnyStoreTest, LeaseRenewalRefusedAfterRequeue) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord job = Create(*s);
  const JobRecord a1 = Claim(*s, "w1");
  ASSERT_EQ(a1.attempt, 1);
  EXPECT_TRUE(s->RenewLease(job.id, 1, "w1", 5000.0).ok());
  EXPECT_EQ(s->GetJob(job.id)->lease_deadline, 5000.0);
  auto wrong = s->RenewLease(job.id, 1, "w2", 5000.0);
  EXPECT_EQ(wrong.code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(s->RenewLease(job.id, 2, "w1", 5000.0).code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(s->RenewLease("no-such-job", 1, "w1", 5000.0).code(), StatusCode::kNotFound);
  EXPECT_EQ(s->RenewLease(job.id, 1, "w1", INFINITY).code(), StatusCode::kInvalidArgument);

  auto p = s->UpdateProgress(job.id, 1, R"({"epoch":3})");
  ASSERT_TRUE(p.ok());
  EXPECT_FALSE(*p);
  EXPECT_EQ(s->GetJob(job.id)->progress_json, R"({"epoch":3})");

  auto requeued = s->RequeueWorkerJobs("w1", "killed by signal 9");
  ASSERT_TRUE(requeued.ok());
  ASSERT_EQ(requeued->size(), 1u);
  EXPECT_EQ((*requeued)[0].status, kStatusQueued);
  EXPECT_EQ((*requeued)[0].lease_owner, "");
  EXPECT_EQ((*requeued)[0].progress_json, "");
  EXPECT_NE((*requeued)[0].error.find("killed by signal 9"), std::string::npos);

  const Status refused = s->RenewLease(job.id, 1, "w1", 6000.0);
  EXPECT_EQ(refused.code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(refused.message().find(job.id), std::string::npos);
  EXPECT_EQ(s->UpdateProgress(job.id, 1, "{}").status().code(), StatusCode::kFailedPrecondition);

  const JobRecord a2 = Claim(*s, "w1");
  EXPECT_EQ(a2.id, job.id);
  EXPECT_EQ(a2.attempt, 2);
  EXPECT_EQ(s->RenewLease(job.id, 1, "w1", 6000.0).code(), StatusCode::kFailedPrecondition);
  EXPECT_TRUE(s->RenewLease(job.id, 2, "w1", 6000.0).ok());
}

TEST_P(AnyStoreTest, CompletionIsKeyedByAttempt) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord job = Create(*s);
  Claim(*s, "w1");  // attempt 1
  ASSERT_TRUE(s->RequeueWorkerJobs("w1", "killed by signal 9").ok());
  Claim(*s, "w2");  // attempt 2

  // The stale worker of attempt 1 writes nothing.
  const Status stale = s->CompleteJob(job.id, 1, SomeOutcome("stale"));
  EXPECT_EQ(stale.code(), StatusCode::kFailedPrecondition) << stale.ToString();
  EXPECT_EQ(s->GetJob(job.id)->status, kStatusRunning);
  EXPECT_TRUE(s->GetMetrics(job.id)->empty());
  EXPECT_TRUE(s->ListTrajectories(job.id)->empty());
  EXPECT_TRUE(s->ListModels(job.id)->empty());
  EXPECT_TRUE(s->ListArtifacts(job.id)->empty());
  EXPECT_EQ(s->GetModel("model-stale").status().code(), StatusCode::kNotFound);

  clock_.Set(7000.0);
  ASSERT_TRUE(s->CompleteJob(job.id, 2, SomeOutcome("real")).ok());
  auto done = s->GetJob(job.id);
  ASSERT_TRUE(done.ok());
  EXPECT_EQ(done->status, kStatusSucceeded);
  EXPECT_EQ(done->result_json, R"({"tag":"real"})");
  EXPECT_EQ(done->finished_at, 7000.0);
  EXPECT_EQ(done->error, "");
  EXPECT_EQ(s->GetMetrics(job.id)->size(), 2u);
  EXPECT_EQ(s->GetMetrics(job.id)->at("rms_deg"), 0.06);
  auto model = s->GetModel("model-real");
  ASSERT_TRUE(model.ok());
  EXPECT_EQ(model->job_id, job.id);
  EXPECT_EQ(model->created_at, 7000.0);
  EXPECT_EQ(s->GetArtifact(job.id, "plot.png")->bytes.size(), 4u);

  // The same completion again (a retried call) is a no-op; the first write stands.
  clock_.Set(8000.0);
  EXPECT_TRUE(s->CompleteJob(job.id, 2, SomeOutcome("again")).ok());
  EXPECT_EQ(s->GetJob(job.id)->result_json, R"({"tag":"real"})");
  EXPECT_EQ(s->GetJob(job.id)->finished_at, 7000.0);
  EXPECT_EQ(s->GetModel("model-again").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(s->ListModels(job.id)->size(), 1u);
  // A different verdict for the same attempt is refused, as is the stale attempt.
  JobOutcome failed = SomeOutcome("x");
  failed.status = kStatusFailed;
  EXPECT_EQ(s->CompleteJob(job.id, 2, failed).code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(s->CompleteJob(job.id, 1, SomeOutcome("x")).code(), StatusCode::kFailedPrecondition);

  // A queued job, a missing job, a bad outcome.
  const JobRecord queued = Create(*s);
  EXPECT_EQ(s->CompleteJob(queued.id, 0, SomeOutcome("q")).code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(s->CompleteJob("missing", 1, SomeOutcome("m")).code(), StatusCode::kNotFound);
  JobOutcome bad = SomeOutcome("b");
  bad.status = kStatusRunning;
  EXPECT_EQ(s->CompleteJob(queued.id, 0, bad).code(), StatusCode::kInvalidArgument);
  bad = SomeOutcome("b");
  bad.trajectories[0].data.pop_back();
  const Status shape = s->CompleteJob(queued.id, 0, bad);
  EXPECT_EQ(shape.code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(shape.field(), "trajectories[0].data");
  bad = SomeOutcome("b");
  bad.trajectories[0].columns = {"t", "t"};
  EXPECT_EQ(s->CompleteJob(queued.id, 0, bad).field(), "trajectories[0].columns[1]");
  bad = SomeOutcome("b");
  bad.models[0].job_id = "another";
  EXPECT_EQ(s->CompleteJob(queued.id, 0, bad).code(), StatusCode::kInvalidArgument);
}

TEST_P(AnyStoreTest, CompletionIsOneTransaction) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord first = Create(*s);
  const JobRecord second = Create(*s);
  const JobRecord c1 = Claim(*s, "w1");
  const JobRecord c2 = Claim(*s, "w2");
  ASSERT_TRUE(s->CompleteJob(c1.id, 1, SomeOutcome("dup")).ok());
  // The second job's outcome reuses the model id: the insert fails late, after the job row,
  // metrics and trajectories were written, and all of it must be rolled back.
  const Status st = s->CompleteJob(c2.id, 1, SomeOutcome("dup"));
  EXPECT_EQ(st.code(), StatusCode::kFailedPrecondition) << st.ToString();
  EXPECT_NE(st.message().find("model-dup"), std::string::npos) << st.ToString();
  EXPECT_EQ(s->GetJob(second.id)->status, kStatusRunning);
  EXPECT_EQ(s->GetJob(second.id)->result_json, "");
  EXPECT_TRUE(s->GetMetrics(second.id)->empty());
  EXPECT_TRUE(s->ListTrajectories(second.id)->empty());
  EXPECT_TRUE(s->ListArtifacts(second.id)->empty());
  // The worker can still complete with a fresh id; ids are generated when left empty.
  JobOutcome o = SomeOutcome("dup");
  o.models[0].id.clear();
  ASSERT_TRUE(s->CompleteJob(c2.id, 1, o).ok());
  auto models = s->ListModels(second.id);
  ASSERT_TRUE(models.ok());
  ASSERT_EQ(models->size(), 1u);
  EXPECT_EQ((*models)[0].id.size(), 26u);
  EXPECT_EQ(first.id, c1.id);
}

// --- Cancel -----------------------------------------------------------------------------------

TEST_P(AnyStoreTest, CancelQueuedRunningFinished) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord running = Create(*s);
  const JobRecord queued = Create(*s);
  Claim(*s, "w1");

  clock_.Set(3000.0);
  auto q = s->RequestCancel(queued.id);
  ASSERT_TRUE(q.ok());
  EXPECT_EQ(q->status, kStatusCancelled);
  EXPECT_EQ(q->finished_at, 3000.0);
  EXPECT_EQ(*s->QueueDepth(), 0);
  auto none = s->ClaimNextJob("w2", 30, 3000.0);
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->has_value()) << "a cancelled job was claimed";

  auto r = s->RequestCancel(running.id);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->status, kStatusRunning);
  EXPECT_TRUE(r->cancel_requested);
  EXPECT_TRUE(s->RequestCancel(running.id).ok());  // asking twice is harmless
  auto p = s->UpdateProgress(running.id, 1, R"({"i":9})");
  ASSERT_TRUE(p.ok());
  EXPECT_TRUE(*p) << "the worker must learn of the cancel";
  JobOutcome o;
  o.status = kStatusCancelled;
  o.error = "cancelled on request";
  ASSERT_TRUE(s->CompleteJob(running.id, 1, o).ok());
  EXPECT_EQ(s->GetJob(running.id)->status, kStatusCancelled);

  const Status finished = s->RequestCancel(running.id).status();
  EXPECT_EQ(finished.code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(s->RequestCancel(queued.id).status().code(), StatusCode::kFailedPrecondition);
  const Status missing = s->RequestCancel("no-such-job").status();
  EXPECT_EQ(missing.code(), StatusCode::kNotFound);
  EXPECT_NE(missing.message().find("no-such-job"), std::string::npos);
}

// --- Orphans ----------------------------------------------------------------------------------

TEST_P(AnyStoreTest, OrphansRequeuedUpToMaxAttemptsThenFailed) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord job = Create(*s, "training", "doomed", 3);
  for (int attempt = 1; attempt <= 3; ++attempt) {
    const JobRecord c = Claim(*s, "w" + std::to_string(attempt));
    ASSERT_EQ(c.id, job.id);
    ASSERT_EQ(c.attempt, attempt);
    clock_.Set(10000.0 + attempt);
    auto r = s->RequeueWorkerJobs("w" + std::to_string(attempt), "killed by signal 9");
    ASSERT_TRUE(r.ok());
    ASSERT_EQ(r->size(), 1u);
    if (attempt < 3) {
      EXPECT_EQ((*r)[0].status, kStatusQueued);
      EXPECT_EQ(*s->QueueDepth(), 1);
    } else {
      EXPECT_EQ((*r)[0].status, kStatusFailed);
      EXPECT_EQ((*r)[0].error, "worker died 3 times (last: killed by signal 9)");
      EXPECT_EQ((*r)[0].error_code, "worker_lost");
      EXPECT_EQ((*r)[0].finished_at, 10003.0);
      EXPECT_EQ(*s->QueueDepth(), 0);
    }
  }
  // Jobs of other workers are left alone; an unknown worker has none.
  const JobRecord other = Create(*s);
  Claim(*s, "w9");
  auto r = s->RequeueWorkerJobs("w1", "exited with code 1");
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->empty());
  EXPECT_EQ(s->GetJob(other.id)->status, kStatusRunning);

  const JobRecord single = Create(*s, "simulation", "one shot", 1);
  Claim(*s, "w5");
  r = s->RequeueWorkerJobs("w5", "exited with code 3");
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(r->size(), 1u);
  EXPECT_EQ((*r)[0].id, single.id);
  EXPECT_EQ((*r)[0].error, "worker died 1 time (last: exited with code 3)");
}

TEST_P(AnyStoreTest, ExpiredLeasesAndSupervisorRestart) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord a = Create(*s), b = Create(*s), c = Create(*s);
  ASSERT_TRUE(s->ClaimNextJob("w1", 10.0, 100.0).ok());  // a, deadline 110
  ASSERT_TRUE(s->ClaimNextJob("w2", 50.0, 100.0).ok());  // b, deadline 150
  ASSERT_TRUE(s->ClaimNextJob("w3", 10.0, 100.0).ok());  // c, deadline 110
  ASSERT_TRUE(s->RenewLease(c.id, 1, "w3", 200.0).ok());
  ASSERT_TRUE(s->RequestCancel(b.id).ok());

  auto leases = s->RunningLeases();
  ASSERT_TRUE(leases.ok());
  ASSERT_EQ(leases->size(), 3u);
  EXPECT_EQ((*leases)[0].job_id, a.id);
  EXPECT_EQ((*leases)[0].owner, "w1");
  EXPECT_EQ((*leases)[0].attempt, 1);
  EXPECT_EQ((*leases)[0].deadline, 110.0);
  EXPECT_EQ((*leases)[2].deadline, 200.0);
  auto r = s->RequeueExpired(109.0, {});
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->empty());
  // A live worker's expired lease is spared (its supervisor sees that worker end for itself).
  r = s->RequeueExpired(120.0, {"w1"});
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->empty());
  EXPECT_EQ(s->GetJob(a.id)->status, kStatusRunning);
  r = s->RequeueExpired(120.0, {});
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(r->size(), 1u);
  EXPECT_EQ((*r)[0].id, a.id);
  EXPECT_EQ((*r)[0].status, kStatusQueued);
  EXPECT_NE((*r)[0].error.find("lease of worker w1 expired"), std::string::npos);

  // The supervisor restarts: every running job is an orphan. b had a cancel pending.
  r = s->RequeueAllRunning("supervisor restarted");
  ASSERT_TRUE(r.ok());
  ASSERT_EQ(r->size(), 2u);
  auto jb = s->GetJob(b.id);
  EXPECT_EQ(jb->status, kStatusCancelled);
  EXPECT_GT(jb->finished_at, 0.0);
  auto jc = s->GetJob(c.id);
  EXPECT_EQ(jc->status, kStatusQueued);
  EXPECT_NE(jc->error.find("supervisor restarted"), std::string::npos);
  EXPECT_EQ(*s->QueueDepth(), 2);
  auto counts = s->CountJobsByStatus();
  EXPECT_EQ(counts->at(kStatusRunning), 0);
  EXPECT_EQ(counts->at(kStatusCancelled), 1);
  // The requeued jobs are claimed again, oldest first, as attempt 2.
  const JobRecord again = Claim(*s, "w4");
  EXPECT_EQ(again.id, a.id);
  EXPECT_EQ(again.attempt, 2);
}

// --- Results: BLOBs, metrics, artifacts, datasets --------------------------------------------

TEST_P(AnyStoreTest, ArraysRoundTripBitForBit) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord job = Create(*s);
  Claim(*s, "w1");
  const std::vector<double> awkward = AwkwardDoubles();
  JobOutcome o;
  o.status = kStatusSucceeded;
  Trajectory t;
  t.job_id = job.id;
  t.name = "awkward";
  t.dt = 1e-5;
  t.columns = {"a", "b \"quoted\"", "c\\d", "µ-unicode"};
  t.rows = static_cast<int64_t>(awkward.size());
  for (int c = 0; c < 4; ++c) {
    for (double v : awkward) t.data.push_back(c % 2 ? -v : v);
  }
  o.trajectories.push_back(t);
  Trajectory big;
  big.name = "big";
  big.dt = 1e-3;
  big.columns = {"t", "r", "phi_A", "u"};
  big.rows = 100000;
  for (int64_t i = 0; i < 4 * big.rows; ++i)
    big.data.push_back(std::sin(0.001 * static_cast<double>(i)) * 1e-3);
  o.trajectories.push_back(big);
  Trajectory empty;
  empty.name = "empty";
  empty.dt = 0.5;
  empty.columns = {"only"};
  o.trajectories.push_back(empty);
  Model m;
  m.id = "controller-1";
  m.kind = "controller";
  m.weights = awkward;
  o.models.push_back(m);
  Model no_weights;
  no_weights.id = "empty-model";
  no_weights.kind = "rknn";
  o.models.push_back(no_weights);
  o.metrics = {{"nan", std::numeric_limits<double>::quiet_NaN()},
               {"inf", std::numeric_limits<double>::infinity()},
               {"tiny", std::numeric_limits<double>::denorm_min()},
               {"third", 1.0 / 3.0},
               {"negzero", -0.0}};
  ASSERT_TRUE(s->CompleteJob(job.id, 1, o).ok());

  auto got = s->GetTrajectory(job.id, "awkward");
  ASSERT_TRUE(got.ok()) << got.status().ToString();
  EXPECT_EQ(got->columns, t.columns);
  EXPECT_EQ(got->rows, t.rows);
  EXPECT_EQ(got->dt, 1e-5);
  EXPECT_EQ(got->job_id, job.id);
  ExpectBitIdentical(got->data, t.data);
  auto got_big = s->GetTrajectory(job.id, "big");
  ASSERT_TRUE(got_big.ok());
  ExpectBitIdentical(got_big->data, big.data);
  auto got_empty = s->GetTrajectory(job.id, "empty");
  ASSERT_TRUE(got_empty.ok()) << got_empty.status().ToString();
  EXPECT_EQ(got_empty->rows, 0);
  EXPECT_TRUE(got_empty->data.empty());
  // Column slices, read without the rest: bit for bit, clipped at the end; bad columns and
  // rows name their field, a missing trajectory names the job.
  for (int c = 0; c < 4; ++c) {
    auto part = s->ReadTrajectoryColumn(job.id, "big", c, 99990, 50);
    ASSERT_TRUE(part.ok()) << part.status().ToString();
    ASSERT_EQ(part->size(), 10u);
    ExpectBitIdentical(*part, std::vector<double>(big.data.begin() + c * 100000 + 99990,
                                                  big.data.begin() + (c + 1) * 100000));
  }
  auto awk = s->ReadTrajectoryColumn(job.id, "awkward", 3, 0, 1000);
  ASSERT_TRUE(awk.ok());
  ExpectBitIdentical(*awk, std::vector<double>(t.data.begin() + 3 * t.rows, t.data.end()));
  EXPECT_TRUE(s->ReadTrajectoryColumn(job.id, "big", 0, 100000, 10)->empty());
  EXPECT_EQ(s->ReadTrajectoryColumn(job.id, "big", 4, 0, 1).status().field(), "column");
  EXPECT_EQ(s->ReadTrajectoryColumn(job.id, "big", -1, 0, 1).status().field(), "column");
  EXPECT_EQ(s->ReadTrajectoryColumn(job.id, "big", 0, 100001, 1).status().field(), "row");
  EXPECT_EQ(s->ReadTrajectoryColumn(job.id, "big", 0, 0, -1).status().field(), "row");
  EXPECT_EQ(s->ReadTrajectoryColumn(job.id, "nope", 0, 0, 1).status().code(),
            StatusCode::kNotFound);
  EXPECT_EQ(s->ReadTrajectoryColumn(job.id, "empty", 0, 0, 5)->size(), 0u);

  auto list = s->ListTrajectories(job.id);
  ASSERT_TRUE(list.ok());
  ASSERT_EQ(list->size(), 3u);
  EXPECT_EQ((*list)[0].name, "awkward");  // by name
  EXPECT_EQ((*list)[1].name, "big");
  EXPECT_EQ((*list)[1].rows, 100000);
  EXPECT_EQ((*list)[1].columns, big.columns);
  EXPECT_TRUE((*list)[1].data.empty()) << "listing carries no data";

  auto model = s->GetModel("controller-1");
  ASSERT_TRUE(model.ok());
  EXPECT_EQ(model->kind, "controller");
  ExpectBitIdentical(model->weights, awkward);
  auto models = s->ListModels(job.id);
  ASSERT_TRUE(models.ok());
  ASSERT_EQ(models->size(), 2u);
  EXPECT_TRUE(s->GetModel("empty-model")->weights.empty());

  auto metrics = s->GetMetrics(job.id);
  ASSERT_TRUE(metrics.ok());
  EXPECT_TRUE(std::isnan(metrics->at("nan")));
  EXPECT_EQ(metrics->at("inf"), std::numeric_limits<double>::infinity());
  EXPECT_EQ(Bits(metrics->at("tiny")), Bits(std::numeric_limits<double>::denorm_min()));
  EXPECT_EQ(Bits(metrics->at("third")), Bits(1.0 / 3.0));
  EXPECT_EQ(metrics->at("negzero"), 0.0);  // a number: equal to -0.0, sign not promised

  // Invalid arrays are refused before anything is written.
  Dataset bad;
  bad.dt = 0;
  bad.columns = {"x"};
  EXPECT_EQ(s->CreateDataset(bad).status().field(), "dt");
  bad.dt = 1e-3;
  bad.rows = 2;
  bad.data = {1.0};
  EXPECT_EQ(s->CreateDataset(bad).status().field(), "data");
  bad.columns = {"x", "bad\nname"};
  EXPECT_EQ(s->CreateDataset(bad).status().field(), "columns[1]");
}

TEST_P(AnyStoreTest, Datasets) {
  auto s = Open();
  ASSERT_TRUE(s);
  clock_.Set(100.0);
  Dataset d;
  d.name = "measured run 1";
  d.dt = 1e-3;
  d.columns = {"t", "u", "phi_A"};
  d.rows = 2;
  d.data = {0, 1e-3, -0.0, std::numeric_limits<double>::denorm_min(), 1, 2};
  auto created = s->CreateDataset(d);
  ASSERT_TRUE(created.ok()) << created.status().ToString();
  EXPECT_EQ(created->id.size(), 26u);
  EXPECT_EQ(created->created_at, 100.0);
  clock_.Set(200.0);
  d.name = "measured run 2";
  d.unit = "m";
  auto second = s->CreateDataset(d);
  ASSERT_TRUE(second.ok());

  auto got = s->GetDataset(created->id);
  ASSERT_TRUE(got.ok());
  EXPECT_EQ(got->name, "measured run 1");
  EXPECT_EQ(got->unit, "rad");  // the default
  EXPECT_EQ(s->GetDataset(second->id)->unit, "m");
  EXPECT_EQ(got->columns, d.columns);
  EXPECT_EQ(got->rows, 2);
  ExpectBitIdentical(got->data, d.data);

  auto all = s->ListDatasets();
  ASSERT_TRUE(all.ok());
  ASSERT_EQ(all->size(), 2u);
  EXPECT_EQ((*all)[0].id, second->id);  // newest first
  EXPECT_EQ((*all)[0].unit, "m");
  EXPECT_EQ((*all)[1].unit, "rad");
  EXPECT_TRUE((*all)[0].data.empty());
  EXPECT_EQ((*all)[1].columns, d.columns);
}

TEST_P(AnyStoreTest, ArtifactsPutReplaceList) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord job = Create(*s);
  std::vector<uint8_t> png(70000);
  for (size_t i = 0; i < png.size(); ++i) png[i] = static_cast<uint8_t>(i * 31 + 7);
  ASSERT_TRUE(s->PutArtifact(Artifact{job.id, "error.png", "image/png", png}).ok());
  ASSERT_TRUE(s->PutArtifact(Artifact{job.id, "empty.bin", "application/octet-stream", {}}).ok());
  auto a = s->GetArtifact(job.id, "error.png");
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->bytes, png);
  EXPECT_EQ(a->content_type, "image/png");
  EXPECT_TRUE(s->GetArtifact(job.id, "empty.bin")->bytes.empty());

  // Re-rendered: replaced in place.
  std::vector<uint8_t> png2 = {1, 2, 3};
  ASSERT_TRUE(s->PutArtifact(Artifact{job.id, "error.png", "image/png", png2}).ok());
  EXPECT_EQ(s->GetArtifact(job.id, "error.png")->bytes, png2);
  auto list = s->ListArtifacts(job.id);
  ASSERT_TRUE(list.ok());
  ASSERT_EQ(list->size(), 2u);
  EXPECT_EQ((*list)[0].name, "empty.bin");
  EXPECT_EQ((*list)[1].name, "error.png");
  EXPECT_EQ((*list)[1].size_bytes, 3);

  EXPECT_EQ(s->PutArtifact(Artifact{"nope", "x.png", "image/png", png2}).code(),
            StatusCode::kNotFound);
  EXPECT_EQ(s->PutArtifact(Artifact{job.id, "", "image/png", png2}).code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(s->PutArtifact(Artifact{job.id, "x", "", png2}).code(), StatusCode::kInvalidArgument);
}

// --- Errors -----------------------------------------------------------------------------------

void ExpectNotFound(const Status& st, const std::string& id) {
  EXPECT_EQ(st.code(), StatusCode::kNotFound) << st.ToString();
  EXPECT_NE(st.message().find(id), std::string::npos) << st.ToString();
}

TEST_P(AnyStoreTest, NotFoundNamesTheId) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord job = Create(*s);
  ExpectNotFound(s->GetJob("01missing").status(), "01missing");
  ExpectNotFound(s->GetTrajectory("01missing", "x").status(), "01missing");
  const Status no_traj = s->GetTrajectory(job.id, "nope").status();
  ExpectNotFound(no_traj, job.id);
  EXPECT_NE(no_traj.message().find("nope"), std::string::npos);
  ExpectNotFound(s->ListTrajectories("01missing").status(), "01missing");
  ExpectNotFound(s->GetModel("m-missing").status(), "m-missing");
  ExpectNotFound(s->ListModels("01missing").status(), "01missing");
  ExpectNotFound(s->GetMetrics("01missing").status(), "01missing");
  ExpectNotFound(s->GetArtifact(job.id, "none.png").status(), "none.png");
  ExpectNotFound(s->ListArtifacts("01missing").status(), "01missing");
  ExpectNotFound(s->GetDataset("d-missing").status(), "d-missing");
  ExpectNotFound(s->UpdateProgress("01missing", 1, "{}").status(), "01missing");
  EXPECT_EQ(s->GetJob("").status().code(), StatusCode::kInvalidArgument);
  // Existing job without results: empty lists, not errors.
  EXPECT_TRUE(s->GetMetrics(job.id)->empty());
  EXPECT_TRUE(s->ListTrajectories(job.id)->empty());
}

TEST_F(StoreTest, CorruptRowsGiveInternalNotGarbage) {
  std::string job_id;
  {
    auto s = Open();
    ASSERT_TRUE(s);
    const JobRecord job = Create(*s);
    job_id = job.id;
    Claim(*s, "w1");
    JobOutcome o = SomeOutcome("c");
    Dataset d;
    d.dt = 1;
    d.columns = {"x"};
    d.rows = 1;
    d.data = {1};
    ASSERT_TRUE(s->CreateDataset(d).ok());
    ASSERT_TRUE(s->CompleteJob(job.id, 1, o).ok());
  }
  RawExec("UPDATE trajectories SET data = x'0102030405'");
  RawExec("UPDATE models SET n_weights = 1000000000");
  RawExec("UPDATE datasets SET columns = '[\"x\",'");
  RawExec("UPDATE artifacts SET size_bytes = 99");
  auto s = Open();
  ASSERT_TRUE(s);
  EXPECT_EQ(s->GetTrajectory(job_id, "closed_loop").status().code(), StatusCode::kInternal);
  EXPECT_EQ(s->GetModel("model-c").status().code(), StatusCode::kInternal);
  EXPECT_EQ(s->ListModels(job_id).status().code(), StatusCode::kInternal);
  EXPECT_EQ(s->ListDatasets().status().code(), StatusCode::kInternal);
  EXPECT_EQ(s->GetArtifact(job_id, "plot.png").status().code(), StatusCode::kInternal);
  RawExec("UPDATE trajectories SET n_columns = 3");  // three columns, two names
  EXPECT_EQ(s->ListTrajectories(job_id).status().code(), StatusCode::kInternal);
  RawExec("UPDATE trajectories SET n_columns = 2, n_rows = -1");
  EXPECT_EQ(s->GetTrajectory(job_id, "closed_loop").status().code(), StatusCode::kInternal);
}

// --- Scale ------------------------------------------------------------------------------------

double MedianMs(const std::function<void()>& fn) {
  std::vector<double> ms;
  for (int i = 0; i < 7; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    fn();
    ms.push_back(
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(ms.begin(), ms.end());
  return ms[ms.size() / 2];
}

TEST_F(StoreTest, ListJobsStaysFastWith100kJobs) {
  auto s = Open();
  ASSERT_TRUE(s);
  constexpr int kJobs = 100000;
  const char* types[] = {"simulation", "identification", "training", "experiment"};
  const auto t0 = std::chrono::steady_clock::now();
  for (int start = 0; start < kJobs; start += 10000) {
    std::vector<NewJob> batch;
    for (int i = start; i < start + 10000; ++i) {
      NewJob j = Job(i == 777 ? "rare" : types[i % 4], "job " + std::to_string(i));
      j.spec_json = std::string(200, 'x');
      batch.push_back(j);
    }
    clock_.Advance(1.0);  // 10 000 jobs share each second: ties broken by id
    ASSERT_TRUE(s->CreateJobs(batch).ok());
  }
  const double insert_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  // Finish a few so that the status filter has something rare to find.
  for (int i = 0; i < 20; ++i) {
    const JobRecord c = Claim(*s, "w");
    JobOutcome o;
    o.status = kStatusSucceeded;
    ASSERT_TRUE(s->CompleteJob(c.id, c.attempt, o).ok());
  }

  JobFilter f;
  f.limit = 50;
  auto first = s->ListJobs(f);
  ASSERT_TRUE(first.ok());
  // A cursor half-way down.
  JobFilter deep = f;
  deep.limit = 1000;
  for (int i = 0; i < 50; ++i) {
    auto p = s->ListJobs(deep);
    ASSERT_TRUE(p.ok());
    deep.cursor = p->next_cursor;
  }
  deep.limit = 50;
  JobFilter status = f;
  status.status = kStatusSucceeded;
  JobFilter queued = f;
  queued.status = kStatusQueued;
  queued.cursor = deep.cursor;
  JobFilter type = f;
  type.type = "rare";
  JobFilter name = f;
  name.name_contains = "job 4242";

  struct Case {
    const char* what;
    JobFilter filter;
    size_t expect;
  };
  const std::vector<Case> cases = {
      {"first page", f, 50},
      {"page at 50 000", deep, 50},
      {"status=succeeded (20 of 100k)", status, 20},
      {"status=queued from 50 000", queued, 50},
      {"type=rare (1 of 100k)", type, 1},
      {"name contains (scan)", name, 11},
  };
  std::printf("[ perf     ] created %d jobs in %.2f s\n", kJobs, insert_s);
  for (const Case& c : cases) {
    size_t n = 0;
    const double ms = MedianMs([&] {
      auto p = s->ListJobs(c.filter);
      ASSERT_TRUE(p.ok());
      n = p->jobs.size();
    });
    std::printf("[ perf     ] ListJobs %-32s %6.3f ms (%zu jobs)\n", c.what, ms, n);
    EXPECT_EQ(n, c.expect) << c.what;
  }
  const double count_ms = MedianMs([&] { ASSERT_TRUE(s->CountJobsByStatus().ok()); });
  const double depth_ms = MedianMs([&] { ASSERT_TRUE(s->QueueDepth().ok()); });
  const double claim_ms = MedianMs([&] { Claim(*s, "w"); });
  std::printf("[ perf     ] CountJobsByStatus %.3f ms, QueueDepth %.3f ms, ClaimNextJob %.3f ms\n",
              count_ms, depth_ms, claim_ms);
}

TEST_P(AnyStoreTest, ReleaseHandsAJobBackWithoutSpendingItsAttempt) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord job = Create(*s);
  const JobRecord c = Claim(*s, "w1");
  ASSERT_EQ(c.attempt, 1);
  // Only the holder, at its attempt, may release it.
  EXPECT_EQ(s->ReleaseJob(job.id, 1, "w2", "x").code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(s->ReleaseJob(job.id, 2, "w1", "x").code(), StatusCode::kFailedPrecondition);
  ASSERT_TRUE(s->ReleaseJob(job.id, 1, "w1", "the server shut down").ok());
  auto r = s->GetJob(job.id);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->status, kStatusQueued);
  EXPECT_EQ(r->attempt, 0);
  EXPECT_EQ(r->lease_owner, "");
  EXPECT_EQ(r->error, "the server shut down");
  // Released again: no longer running.
  EXPECT_EQ(s->ReleaseJob(job.id, 1, "w1", "x").code(), StatusCode::kFailedPrecondition);
  // Claimed again it runs as attempt 1, and completing that attempt works.
  const JobRecord again = Claim(*s, "w3");
  EXPECT_EQ(again.id, job.id);
  EXPECT_EQ(again.attempt, 1);
  EXPECT_EQ(s->RenewLease(job.id, 1, "w1", 1e12).code(), StatusCode::kFailedPrecondition);
}

}  // namespace
// Times keep their fractions through every change of state (a parameter PostgreSQL would type
// as an integer from its context would refuse them).
TEST_P(AnyStoreTest, TimesKeepTheirFractionsThroughEveryChange) {
  auto s = Open();
  ASSERT_TRUE(s);
  clock_.Set(1234.5678);
  const JobRecord a = Create(*s);
  EXPECT_EQ(a.created_at, 1234.5678);
  auto c = s->ClaimNextJob("w", 30.25, 2000.125);
  ASSERT_TRUE(c.ok() && c->has_value()) << c.status().ToString();
  EXPECT_EQ((*c)->started_at, 2000.125);
  EXPECT_EQ((*c)->lease_deadline, 2030.375);
  ASSERT_TRUE(s->RenewLease(a.id, 1, "w", 2040.0625).ok());
  clock_.Set(2050.5);
  auto back = s->RequeueWorkerJobs("w", "killed");  // attempt 1 of 3: queued again
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  ASSERT_EQ(back->size(), 1u);
  EXPECT_EQ((*back)[0].status, kStatusQueued);
  NewJob last = Job("simulation", "once", 1);
  auto once = s->CreateJob(last);
  ASSERT_TRUE(once.ok());
  (void)Claim(*s, "v");  // the requeued one (older)
  auto second = s->ClaimNextJob("v2", 10, 2060.75);
  ASSERT_TRUE(second.ok() && second->has_value());
  clock_.Set(2070.875);
  auto failed = s->RequeueWorkerJobs("v2", "killed");  // its only attempt: failed
  ASSERT_TRUE(failed.ok()) << failed.status().ToString();
  ASSERT_EQ(failed->size(), 1u);
  EXPECT_EQ((*failed)[0].status, kStatusFailed);
  EXPECT_EQ((*failed)[0].finished_at, 2070.875);
  auto expired = s->RequeueExpired(1e12 + 0.5, {});
  ASSERT_TRUE(expired.ok()) << expired.status().ToString();
  EXPECT_EQ(expired->size(), 1u);
}

// Claims with 8 connections at once (as 8 workers would): every job claimed and completed once;
// the rate is reported (measured, not asserted).
TEST_P(AnyStoreTest, EightConnectionsClaimEveryJobOnceAndReportTheRate) {
  constexpr int kJobs = 2000, kThreads = 8;
  {
    auto s = Open();
    ASSERT_TRUE(s);
    std::vector<NewJob> batch(kJobs, Job("simulation", "trivial"));
    ASSERT_TRUE(s->CreateJobs(batch).ok());
  }
  const std::string location = Location();
  std::vector<std::vector<std::string>> got(kThreads);
  std::vector<Status> errors(kThreads);
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t)
    threads.emplace_back([&, t] {
      auto mine = OpenStore(location, Options());
      if (!mine.ok()) {
        errors[static_cast<size_t>(t)] = mine.status();
        return;
      }
      JobOutcome done;
      done.status = kStatusSucceeded;
      done.result_json = "{}";
      for (;;) {
        auto c = (*mine)->ClaimNextJob("w" + std::to_string(t), 30.0, 3000.0);
        if (!c.ok()) {
          errors[static_cast<size_t>(t)] = c.status();
          return;
        }
        if (!c->has_value()) return;
        const Status st = (*mine)->CompleteJob((*c)->id, (*c)->attempt, done);
        if (!st.ok()) {
          errors[static_cast<size_t>(t)] = st;
          return;
        }
        got[static_cast<size_t>(t)].push_back((*c)->id);
      }
    });
  for (auto& t : threads) t.join();
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  for (const Status& e : errors) EXPECT_TRUE(e.ok()) << e.ToString();
  std::set<std::string> all;
  for (const auto& ids : got)
    for (const auto& id : ids) EXPECT_TRUE(all.insert(id).second) << "claimed twice: " << id;
  EXPECT_EQ(all.size(), static_cast<size_t>(kJobs));
  std::printf("# %s: %d claims and completions by %d connections in %.2f s: %.0f claims/s\n",
              backend_.c_str(), kJobs, kThreads, secs, kJobs / secs);
}

// A job and a dataset copied from one store into another (each backend into each): the record,
// documents and results read back the same; a running job and an existing id are refused.
TEST_P(AnyStoreTest, ImportedJobsAndDatasetsReadBackAsTheyWere) {
  auto from = OpenAt((fs::path(dir_) / "source.db").string());
  auto to = Open();
  ASSERT_TRUE(from && to);
  Dataset d;
  d.name = "log";
  d.unit = "m";
  d.dt = 1e-3;
  d.columns = {"t", "u", "y"};
  d.rows = 2;
  d.data = {0, 1e-3, 0.5, -0.25, 1.0 / 3, 2.0 / 3};
  auto made = from->CreateDataset(d);
  ASSERT_TRUE(made.ok());
  NewJob parent = Job("study", "parent");
  parent.spec_json = R"({"data": {"id": ")" + made->id + R"("}})";
  auto p = from->CreateJob(parent);
  ASSERT_TRUE(p.ok());
  clock_.Advance(1.0);  // the parent is the older: the one claimed below
  NewJob child = Job("identify", "child");
  child.parent_id = p->id;
  auto c = from->CreateJob(child);
  ASSERT_TRUE(c.ok());
  const JobRecord run = Claim(*from, "w");  // the parent (older)
  ASSERT_EQ(run.id, p->id);
  JobOutcome o = SomeOutcome("imp");
  o.metrics["nan"] = std::nan("");
  ASSERT_TRUE(from->CompleteJob(run.id, run.attempt, o).ok());
  auto pd = from->GetDataset(made->id);
  ASSERT_TRUE(pd.ok());
  ASSERT_TRUE(to->ImportDataset(*pd).ok());
  for (const std::string& id : {p->id, c->id}) {
    auto j = from->GetJob(id);
    ASSERT_TRUE(j.ok());
    JobOutcome r;
    r.status = j->status;
    r.result_json = j->result_json;
    if (j->status == kStatusSucceeded) {
      r.metrics = *from->GetMetrics(id);
      r.trajectories.push_back(*from->GetTrajectory(id, "closed_loop"));
      r.models = *from->ListModels(id);
      r.artifacts.push_back(*from->GetArtifact(id, "plot.png"));
    }
    const Status st = to->ImportJob(*j, r);
    ASSERT_TRUE(st.ok()) << st.ToString();
    auto back = to->GetJob(id);
    ASSERT_TRUE(back.ok());
    EXPECT_EQ(back->status, j->status);
    EXPECT_EQ(back->created_at, j->created_at);
    EXPECT_EQ(back->finished_at, j->finished_at);
    EXPECT_EQ(back->attempt, j->attempt);
    EXPECT_EQ(back->spec_json, j->spec_json);
    EXPECT_EQ(back->result_json, j->result_json);
    EXPECT_EQ(back->parent_id, j->parent_id);
    EXPECT_EQ(to->ImportJob(*j, r).code(), StatusCode::kFailedPrecondition);  // exists
  }
  EXPECT_EQ(to->GetDataset(made->id)->data, d.data);
  EXPECT_EQ(to->GetDataset(made->id)->unit, "m");
  EXPECT_EQ(to->GetTrajectory(p->id, "closed_loop")->data, o.trajectories[0].data);
  EXPECT_EQ(to->GetModel("model-imp")->weights, o.models[0].weights);
  EXPECT_TRUE(std::isnan(to->GetMetrics(p->id)->at("nan")));
  EXPECT_EQ(to->GetArtifact(p->id, "plot.png")->bytes, o.artifacts[0].bytes);
  EXPECT_EQ(to->Referrers(made->id)->size(), 1u);  // its reference was recorded
  EXPECT_EQ(to->Referrers(p->id)->size(), 1u);     // and the child's parent
  // The queued child can be claimed from the copy; a running job is not copied.
  EXPECT_EQ(Claim(*to, "w2").id, c->id);
  auto running = to->GetJob(c->id);
  JobRecord other = *running;
  other.id = "another";
  EXPECT_EQ(to->ImportJob(other, JobOutcome{}).code(), StatusCode::kInvalidArgument);
}

// PostgreSQL's own opening rules (SQLite's: StoreTest.RefusesForeignDatabasesAndBadOptions,
// RefusesNewerSchema, ConcurrentFirstOpensMigrateOnce).
TEST_P(AnyStoreTest, PostgresMigratesOnceAndRefusesForeignAndNewerDatabases) {
  if (backend_ != "postgresql") GTEST_SKIP() << "the SQLite rules have tests of their own";
  const std::string url = Location();
  // Four first opens at once: one migration.
  std::vector<std::thread> threads;
  std::vector<Status> errors(4);
  for (int t = 0; t < 4; ++t)
    threads.emplace_back([&, t] {
      auto s = OpenStore(url, Options());
      errors[static_cast<size_t>(t)] = s.ok() ? Status::Ok() : s.status();
    });
  for (auto& t : threads) t.join();
  for (const Status& e : errors) EXPECT_TRUE(e.ok()) << e.ToString();
  EXPECT_EQ(SqlValue("SELECT count(*) FROM schema_migrations"), "1");
  auto s = Open();
  ASSERT_TRUE(s);
  EXPECT_EQ(*s->SchemaVersion(), kPostgresSchemaVersion);
  EXPECT_EQ(*s->IntegrityCheck(), "ok");
  // A newer schema is refused.
  Psql("SELECT 1");  // the maintenance connection works
  SqlValue("INSERT INTO schema_migrations VALUES (99, 'from the future', 0)");
  auto newer = OpenStore(url, Options());
  ASSERT_FALSE(newer.ok());
  EXPECT_EQ(newer.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(newer.status().message().find("newer"), std::string::npos) << newer.status().ToString();
  // Another application's database is left alone.
  const std::string other = "jl_other_" + std::to_string(std::random_device{}());
  Psql("CREATE DATABASE " + other);
  const std::string other_url = pg_base_.substr(0, pg_base_.rfind('/') + 1) + other;
  ASSERT_EQ(std::system(("psql -q -X '" + other_url + "' -c 'CREATE TABLE parts (x int)'").c_str()),
            0);
  auto foreign = OpenStore(other_url, Options());
  ASSERT_FALSE(foreign.ok());
  EXPECT_EQ(foreign.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(foreign.status().message().find("another application"), std::string::npos);
  Psql("DROP DATABASE " + other + " WITH (FORCE)");
  // A server that cannot be reached: kUnavailable, saying so.
  auto down = OpenStore("postgresql://nobody@127.0.0.1:1/none", Options());
  EXPECT_EQ(down.status().code(), StatusCode::kUnavailable);
}

// Fair share: a study's children queued first do not hold every worker while a job of no study
// waits. The oldest job is claimed unless it is a child whose study already runs one and another
// user's job waits; with nothing else waiting, the study's children take every worker.
TEST_P(AnyStoreTest, AStudysChildrenLeaveRoomForOtherUsersJobs) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobRecord study = Create(*s, "study", "the study");
  std::vector<std::string> children;
  for (int i = 0; i < 3; ++i) {
    NewJob c = Job("simulation", "child " + std::to_string(i));
    c.parent_id = study.id;
    auto r = s->CreateJob(c);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    children.push_back(r->id);
    clock_.Advance(1.0);
  }
  const JobRecord user = Create(*s, "simulation", "another user's job");
  const ClaimScope workers{{}, {"study"}};
  auto claim = [&](const std::string& w) -> std::string {
    auto r = s->ClaimNextJob(w, 30.0, *clock_.now, workers);
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    return r.ok() && r->has_value() ? (*r)->id : std::string();
  };
  EXPECT_EQ(claim("w1"), children[0]);  // the oldest: its study runs nothing yet
  EXPECT_EQ(claim("w2"), user.id);      // the study runs one, a job of no study waits
  EXPECT_EQ(claim("w3"), children[1]);  // nothing else waits: the study takes the workers
  EXPECT_EQ(claim("w4"), children[2]);
  EXPECT_EQ(claim("w5"), "");
}

// A job queued by one connection wakes another that waits (PostgreSQL: LISTEN/NOTIFY); SQLite
// says it cannot tell (its supervisor wakes its own workers).
TEST_P(AnyStoreTest, WaitForQueuedHearsOfAJobQueuedByAnotherConnection) {
  auto listener = Open();
  auto writer = Open();
  ASSERT_TRUE(listener && writer);
  if (backend_ == "sqlite") {
    EXPECT_EQ(listener->WaitForQueued(0.01).status().code(), StatusCode::kFailedPrecondition);
    return;
  }
  auto quiet = listener->WaitForQueued(0.05);
  ASSERT_TRUE(quiet.ok()) << quiet.status().ToString();
  EXPECT_FALSE(*quiet);  // nothing queued: the time passes
  Create(*writer);
  auto heard = listener->WaitForQueued(10.0);
  ASSERT_TRUE(heard.ok()) << heard.status().ToString();
  EXPECT_TRUE(*heard);
  // A requeue after a lost worker is news too; a claim is not.
  const JobRecord j = Claim(*writer, "w");
  auto after_claim = listener->WaitForQueued(0.05);
  ASSERT_TRUE(after_claim.ok());
  EXPECT_FALSE(*after_claim);
  ASSERT_TRUE(writer->RequeueWorkerJobs("w", "killed").ok());
  auto requeued = listener->WaitForQueued(10.0);
  ASSERT_TRUE(requeued.ok());
  EXPECT_TRUE(*requeued) << j.id;
  EXPECT_EQ(listener->WaitForQueued(-1).status().code(), StatusCode::kInvalidArgument);
}

// A PostgreSQL restarted (-m fast, -m immediate), a backend killed and the cluster down for a
// while: every store connection comes back on its own at its next statement, LISTEN included,
// and nothing written is lost or doubled. The test runs its own cluster (the shared one serves
// the other tests).
TEST(PostgresOutageTest, SessionsSurviveRestartsAKilledBackendAndAnOutage) {
  if (!std::getenv("JOINTLAB_TEST_PG_DIR")) GTEST_SKIP() << "no PostgreSQL (ctest sets it up)";
  char tmpl[] = "/tmp/jointlab-pgout.XXXXXX";
  ASSERT_NE(::mkdtemp(tmpl), nullptr);
  const std::string dir = tmpl;
  const std::string script = std::string(JOINTLAB_SOURCE_DIR) + "/tests/support/pg_cluster.sh ";
  auto cluster = [&](const std::string& what, const std::string& mode = "") {
    return std::system(
        ("bash " + script + what + " " + dir + "/c " + mode + " >/dev/null").c_str());
  };
  ASSERT_EQ(cluster("start"), 0);
  std::string url;
  std::ifstream(dir + "/c/url") >> url;
  PostgresOptions po;
  po.connect_timeout_s = 2;
  po.application_name = "jointlab-outage-test";
  auto writer = OpenPostgresStore(url, po);
  auto listener = OpenPostgresStore(url, po);
  ASSERT_TRUE(writer.ok() && listener.ok()) << writer.status().ToString();
  Store& w = **writer;
  Store& l = **listener;
  int created = 0;
  auto create = [&](const std::string& name) {
    NewJob j;
    j.type = "simulation";
    j.name = name;
    j.spec_json = R"({"type":"simulation"})";
    auto r = w.CreateJob(j);
    if (r.ok()) ++created;
    return r.status();
  };
  // Writes go through within 5 s of each event (a statement in flight when its backend dies
  // fails with kUnavailable and is retried, as the server's callers do), and the listener
  // hears of them.
  auto after = [&](const std::string& event) {
    ASSERT_TRUE(l.WaitForQueued(0.0).ok()) << event;  // drains what was heard before
    Status s = create("after " + event);
    const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(5);
    while (s.code() == StatusCode::kUnavailable && std::chrono::steady_clock::now() < until) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      s = create("after " + event);
    }
    EXPECT_TRUE(s.ok()) << event << ": " << s.ToString();
    auto heard = l.WaitForQueued(10.0);
    ASSERT_TRUE(heard.ok()) << event << ": " << heard.status().ToString();
    EXPECT_TRUE(*heard) << event;
  };
  ASSERT_TRUE(l.WaitForQueued(0.0).ok());  // LISTEN on the first session
  ASSERT_TRUE(create("before").ok());
  for (const char* mode : {"fast", "immediate"}) {
    ASSERT_EQ(cluster("restart", mode), 0) << mode;
    after(std::string("restart -m ") + mode);
  }
  // Every backend of this test killed from outside.
  ASSERT_EQ(std::system(("psql -q '" + url +
                         "' -c \"SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE "
                         "application_name = 'jointlab-outage-test'\" >/dev/null")
                            .c_str()),
            0);
  after("pg_terminate_backend");
  // Down: a write fails with kUnavailable (never hangs past the connect timeout), then the
  // cluster is back and the next write goes through.
  ASSERT_EQ(cluster("down"), 0);
  const Status down = create("while down");
  EXPECT_EQ(down.code(), StatusCode::kUnavailable) << down.ToString();
  EXPECT_EQ(l.WaitForQueued(0.1).status().code(), StatusCode::kUnavailable);
  ASSERT_EQ(cluster("up"), 0);
  after("the outage");
  // Nothing lost, nothing doubled.
  JobFilter all;
  all.limit = 100;
  auto page = w.ListJobs(all);
  ASSERT_TRUE(page.ok()) << page.status().ToString();
  EXPECT_EQ(static_cast<int>(page->jobs.size()), created);
  EXPECT_EQ(created, 5);
  writer->reset();
  listener->reset();
  cluster("stop");
  std::filesystem::remove_all(dir);
}

INSTANTIATE_TEST_SUITE_P(Stores, AnyStoreTest, ::testing::Values("sqlite", "postgresql"),
                         [](const ::testing::TestParamInfo<std::string>& i) { return i.param; });

}  // namespace jointlab::storage
