// Deleting jobs and datasets: what refers to them (recorded from the specs, migrated for the
// jobs of before), refusal naming the referrers, cascade on request, running jobs never
// deleted, and the space given back.
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <tuple>
#include <vector>

#include "migrations.h"
#include "storage/store_fixture.h"

namespace jointlab::storage {
namespace {

// The helpers of the deletion tests, on the SQLite-only fixture or on each store.
template <typename Base>
class LifecycleHelpers : public Base {
 protected:
  using Base::Claim;
  using Base::clock_;
  using Base::Job;
  // A job whose spec is `spec`, run to success with the outcome of SomeOutcome(tag).
  JobRecord Finished(Store& s, const std::string& spec, const std::string& tag) {
    NewJob j = Job("identify", tag);
    j.spec_json = spec;
    auto created = s.CreateJob(j);
    EXPECT_TRUE(created.ok()) << created.status().ToString();
    clock_.Advance(1.0);
    const JobRecord run = Claim(s, "w1");
    EXPECT_EQ(run.id, created->id);
    EXPECT_TRUE(s.CompleteJob(run.id, run.attempt, SomeOutcome(tag)).ok());
    clock_.Advance(1.0);
    return *created;
  }

  Dataset BigDataset(Store& s) {
    Dataset d;
    d.name = "log";
    d.dt = 1e-3;
    d.columns = {"t", "u", "y"};
    d.rows = 100000;  // 2.4 MB
    d.data.assign(static_cast<size_t>(d.rows) * 3, 0.5);
    auto c = s.CreateDataset(d);
    EXPECT_TRUE(c.ok()) << c.status().ToString();
    return *c;
  }

  static std::vector<std::string> Ids(const Result<std::vector<JobRecord>>& r) {
    std::vector<std::string> out;
    if (r.ok())
      for (const JobRecord& j : *r) out.push_back(j.id);
    return out;
  }
};
using LifecycleTest = LifecycleHelpers<StoreTest>;
using AnyLifecycleTest = LifecycleHelpers<AnyStoreTest>;

TEST_P(AnyLifecycleTest, WhatIsReferredToIsKeptUnlessTheDeletionCascades) {
  auto s = Open();
  ASSERT_TRUE(s);
  const Dataset d = BigDataset(*s);
  // identify on the dataset -> model-a; train_controller through model-a -> model-b; a
  // simulation with controller model-b, still queued.
  const JobRecord a = Finished(*s, R"({"data":[{"kind":"dataset","id":")" + d.id + R"("}]})", "a");
  const JobRecord b = Finished(*s, R"({"type":"train_controller","model":"model-a"})", "b");
  NewJob cj = Job("simulate", "c");
  cj.spec_json = R"({"type":"simulate","controller":"model-b","name":"model-b is a string"})";
  const JobRecord c = *s->CreateJob(cj);

  EXPECT_EQ(Ids(s->Referrers(d.id)), std::vector<std::string>{a.id});
  EXPECT_EQ(Ids(s->Referrers(a.id)), std::vector<std::string>{b.id});
  EXPECT_EQ(Ids(s->Referrers(b.id)), std::vector<std::string>{c.id});
  EXPECT_TRUE(Ids(s->Referrers(c.id)).empty());

  // Refused, naming the referrer, and nothing is deleted.
  auto refused = s->DeleteDataset(d.id, false);
  EXPECT_EQ(refused.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(refused.status().field(), "cascade");
  EXPECT_NE(refused.status().message().find(a.id), std::string::npos) << refused.status().message();
  auto refused_a = s->DeleteJob(a.id, false);
  EXPECT_EQ(refused_a.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(refused_a.status().message().find(b.id), std::string::npos);
  // A queued job is never deleted, not even by a cascade.
  auto queued = s->DeleteJob(c.id, false);
  EXPECT_EQ(queued.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(queued.status().message().find("cancel it first"), std::string::npos);
  EXPECT_EQ(s->DeleteJob(a.id, true).status().code(), StatusCode::kFailedPrecondition);
  EXPECT_TRUE(s->GetJob(a.id).ok());
  EXPECT_TRUE(s->GetModel("model-a").ok());

  // Cancelled, the chain goes with a cascade: newest first, with everything it stored.
  ASSERT_TRUE(s->RequestCancel(c.id).ok());
  // A dry run says what the cascade takes and deletes nothing.
  auto dry = s->DeleteJob(a.id, true, true);
  ASSERT_TRUE(dry.ok()) << dry.status().ToString();
  EXPECT_EQ(dry->jobs, (std::vector<std::string>{c.id, b.id, a.id}));
  for (const std::string& id : {a.id, b.id, c.id}) EXPECT_TRUE(s->GetJob(id).ok()) << id;
  EXPECT_TRUE(s->GetModel("model-a").ok());
  EXPECT_EQ(s->DeleteDataset(d.id, true, true)->jobs, (std::vector<std::string>{c.id, b.id, a.id}));
  EXPECT_TRUE(s->GetDataset(d.id).ok());
  auto gone = s->DeleteJob(a.id, true);
  ASSERT_TRUE(gone.ok()) << gone.status().ToString();
  EXPECT_EQ(gone->jobs, (std::vector<std::string>{c.id, b.id, a.id}));
  for (const std::string& id : {a.id, b.id, c.id})
    EXPECT_EQ(s->GetJob(id).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(s->GetModel("model-a").status().code(), StatusCode::kNotFound);
  for (const char* table :
       {"trajectories", "models", "metrics", "artifacts", "job_documents", "job_refs"})
    EXPECT_EQ(SqlValue(std::string("SELECT count(*) FROM ") + table), "0") << table;
  // The dataset is free now; deleting it gives its pages back.
  auto dd = s->DeleteDataset(d.id, false);
  ASSERT_TRUE(dd.ok()) << dd.status().ToString();
  EXPECT_EQ(dd->datasets, std::vector<std::string>{d.id});
  // SQLite gives the pages back at once; PostgreSQL frees the rows for reuse (VACUUM's part).
  if (backend_ == "sqlite") {
    EXPECT_GT(dd->freed_bytes, 2'000'000);
  }
  EXPECT_EQ(s->GetDataset(d.id).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(s->DeleteDataset(d.id, false).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(s->DeleteJob(a.id, false).status().code(), StatusCode::kNotFound);
  if (backend_ == "sqlite") {
    EXPECT_EQ(RawQuery("PRAGMA auto_vacuum"), "2");  // incremental
  }
}

// A submission names what its spec needs (NewJob::requires); the store checks it inside the
// transaction that creates the job: a dataset (or a model, or a job) deleted meanwhile refuses
// the job, names what is gone, and nothing is created, not even the other jobs of a batch.
TEST_P(AnyLifecycleTest, AJobWhoseRequiredInputWasDeletedIsNotCreated) {
  auto s = Open();
  ASSERT_TRUE(s);
  const Dataset d = BigDataset(*s);
  const JobRecord a = Finished(*s, R"({"data":[{"kind":"dataset","id":")" + d.id + R"("}]})", "a");
  NewJob ok = Job("train_controller", "through model-a");
  ok.requires = {d.id, "model-a", a.id};
  auto made = s->CreateJob(ok);
  ASSERT_TRUE(made.ok()) << made.status().ToString();
  Dataset other = d;
  other.name = "deleted meanwhile";
  auto gone = s->CreateDataset(other);
  ASSERT_TRUE(gone.ok());
  ASSERT_TRUE(s->DeleteDataset(gone->id, false).ok());
  const std::string before = SqlValue("SELECT count(*) FROM jobs");
  NewJob late = Job("identify", "on a deleted dataset");
  late.requires = {d.id, gone->id};
  auto refused = s->CreateJob(late);
  EXPECT_EQ(refused.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(refused.status().field(), "requires");
  EXPECT_NE(refused.status().message().find(gone->id), std::string::npos)
      << refused.status().message();
  auto batch = s->CreateJobs({ok, late});
  EXPECT_EQ(batch.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(SqlValue("SELECT count(*) FROM jobs"), before);
  // A model goes with its job.
  ASSERT_TRUE(s->RequestCancel(made->id).ok());
  ASSERT_TRUE(s->DeleteJob(a.id, true).ok());
  NewJob via_model = Job("train_controller", "through a deleted model");
  via_model.requires = {"model-a"};
  EXPECT_EQ(s->CreateJob(via_model).status().code(), StatusCode::kFailedPrecondition);
  NewJob bad = Job("identify", "bad id");
  bad.requires = {""};
  EXPECT_EQ(s->CreateJob(bad).status().code(), StatusCode::kInvalidArgument);
}

// A study counts its children: while it is queued or running, none of them can be deleted
// (a 409 naming the study); once it has ended they can, alone or with it.
TEST_P(AnyLifecycleTest, AChildOfARunningStudyIsNotDeleted) {
  auto s = Open();
  ASSERT_TRUE(s);
  auto study = s->CreateJob(Job("study", "sweep"));
  ASSERT_TRUE(study.ok());
  clock_.Advance(1.0);
  const JobRecord running = Claim(*s, "conductor");
  ASSERT_EQ(running.id, study->id);
  NewJob c = Job("experiment", "child");
  c.parent_id = study->id;
  auto child = s->CreateJob(c);
  ASSERT_TRUE(child.ok());
  clock_.Advance(1.0);
  const JobRecord run = Claim(*s, "w1");
  ASSERT_EQ(run.id, child->id);
  ASSERT_TRUE(s->CompleteJob(run.id, run.attempt, SomeOutcome("child")).ok());
  auto refused = s->DeleteJob(child->id, false);
  EXPECT_EQ(refused.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(refused.status().message().find(study->id), std::string::npos)
      << refused.status().message();
  EXPECT_TRUE(s->GetJob(child->id).ok());
  ASSERT_TRUE(s->CompleteJob(study->id, running.attempt, SomeOutcome("study")).ok());
  auto gone = s->DeleteJob(child->id, false);
  ASSERT_TRUE(gone.ok()) << gone.status().ToString();
  EXPECT_EQ(gone->jobs, std::vector<std::string>{child->id});
}

TEST_P(AnyLifecycleTest, ADatasetCascadeTakesItsJobsAndAParentItsChildren) {
  auto s = Open();
  ASSERT_TRUE(s);
  const Dataset d = BigDataset(*s);
  const JobRecord a = Finished(*s, R"({"validation":[{"id":")" + d.id + R"("}]})", "a");
  auto both = s->DeleteDataset(d.id, true);
  ASSERT_TRUE(both.ok()) << both.status().ToString();
  EXPECT_EQ(both->jobs, std::vector<std::string>{a.id});
  EXPECT_EQ(both->datasets, std::vector<std::string>{d.id});

  const JobRecord parent = Finished(*s, "{}", "p");
  NewJob child = Job("simulate", "child");
  child.parent_id = parent.id;
  const JobRecord kid = *s->CreateJob(child);
  ASSERT_TRUE(s->RequestCancel(kid.id).ok());
  EXPECT_EQ(Ids(s->Referrers(parent.id)), std::vector<std::string>{kid.id});
  EXPECT_EQ(s->DeleteJob(parent.id, false).status().field(), "cascade");
  auto family = s->DeleteJob(parent.id, true);
  ASSERT_TRUE(family.ok()) << family.status().ToString();
  EXPECT_EQ(family->jobs, (std::vector<std::string>{kid.id, parent.id}));
  // A job whose trajectory another job replays ("JOB/NAME", a dataset reference).
  const JobRecord source = Finished(*s, "{}", "src");
  NewJob replay = Job("simulate", "replay");
  replay.spec_json = R"({"reference":{"kind":"dataset","id":")" + source.id + R"(/run"}})";
  const JobRecord r = *s->CreateJob(replay);
  ASSERT_TRUE(s->RequestCancel(r.id).ok());  // not claimed by the Finished() below
  EXPECT_EQ(Ids(s->Referrers(source.id)), std::vector<std::string>{r.id});
  // A child alone goes without its parent.
  const JobRecord p2 = Finished(*s, "{}", "p2");
  child.parent_id = p2.id;
  const JobRecord k2 = *s->CreateJob(child);
  ASSERT_TRUE(s->RequestCancel(k2.id).ok());
  ASSERT_TRUE(s->DeleteJob(k2.id, false).ok());
  EXPECT_TRUE(s->GetJob(p2.id).ok());
  EXPECT_EQ(s->DeleteJob("", false).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(s->DeleteJob("no-such-job", false).status().code(), StatusCode::kNotFound);
}

TEST_F(LifecycleTest, AVersion4DatabaseLearnsWhatItsJobsReferTo) {
  // Jobs as version 4 left them: migration 5 finds the dataset and model ids in their specs.
  const auto& all = internal::Migrations();
  ASSERT_GE(all.size(), 5u);
  RawExec(std::string("PRAGMA application_id = 1246511426;") +
          "CREATE TABLE schema_migrations (version INTEGER PRIMARY KEY, name TEXT NOT NULL, "
          "applied_at REAL NOT NULL);" +
          all[0].sql + all[1].sql + all[2].sql + all[3].sql +
          "INSERT INTO schema_migrations VALUES (1, 'v1', 1), (2, 'v2', 2), (3, 'v3', 3), "
          "(4, 'v4', 4);"
          "INSERT INTO datasets (id, name, dt, created_at, n_columns, n_rows, columns, data) "
          "VALUES ('ds1', '', 0.001, 1.0, 1, 1, '[\"u\"]', x'000000000000f03f');"
          "INSERT INTO jobs (id, type, status, max_attempts, created_at) VALUES "
          "('j1', 'identify', 'succeeded', 3, 1.0), ('j2', 'train_controller', 'succeeded', 3, "
          "2.0), ('j3', 'simulate', 'failed', 3, 3.0);"
          "INSERT INTO models (id, job_id, kind, created_at, n_weights, weights) VALUES "
          "('m1', 'j1', 'rknn', 1.0, 1, x'000000000000f03f');"
          "INSERT INTO job_documents (job_id, spec_json) VALUES "
          "('j1', '{\"data\":[{\"kind\":\"dataset\",\"id\":\"ds1\"}]}'), "
          "('j2', '{\"model\":\"m1\"}'), ('j3', 'not json'), "
          "('j4', '{\"reference\":{\"id\":\"j1/run\"}}');"
          "INSERT INTO jobs (id, type, status, max_attempts, created_at) VALUES "
          "('j4', 'simulate', 'succeeded', 3, 4.0);");
  auto s = Open();
  ASSERT_TRUE(s);
  EXPECT_EQ(*s->SchemaVersion(), kSqliteSchemaVersion);
  EXPECT_EQ(RawQuery("SELECT job_id, ref_id, ref_kind FROM job_refs ORDER BY job_id"),
            "j1|ds1|dataset\nj2|m1|model\nj4|j1|job");
  EXPECT_EQ(Ids(s->Referrers("ds1")), std::vector<std::string>{"j1"});
  EXPECT_EQ(Ids(s->Referrers("j1")), (std::vector<std::string>{"j2", "j4"}));
  EXPECT_EQ(s->DeleteDataset("ds1", false).status().field(), "cascade");
}

TEST_F(LifecycleTest, AnOldDatabaseIsConvertedToGiveSpaceBack) {
  // A database as the versions before left it (auto_vacuum NONE): reopened with the
  // conversion, deleting a dataset shrinks it.
  {
    auto s = Open();
    ASSERT_TRUE(s);
    BigDataset(*s);
  }
  RawExec("PRAGMA auto_vacuum = NONE; VACUUM;");
  ASSERT_EQ(RawQuery("PRAGMA auto_vacuum"), "0");
  {
    auto s = Open();
    ASSERT_TRUE(s);
  }
  EXPECT_EQ(RawQuery("PRAGMA auto_vacuum"), "0");  // not converted without the option
  SqliteOptions o = Options();
  o.convert_to_incremental_vacuum = true;
  std::string warning;
  o.on_warning = [&](const std::string& w) { warning = w; };
  auto s = OpenSqliteStore(path_, o);
  ASSERT_TRUE(s.ok()) << s.status().ToString();
  EXPECT_TRUE(warning.empty()) << warning;
  EXPECT_EQ(RawQuery("PRAGMA auto_vacuum"), "2");
  auto all = (*s)->ListDatasets();
  ASSERT_TRUE(all.ok());
  ASSERT_EQ(all->size(), 1u);
  auto dd = (*s)->DeleteDataset((*all)[0].id, false);
  ASSERT_TRUE(dd.ok()) << dd.status().ToString();
  // SQLite gives the pages back at once; PostgreSQL frees the rows for reuse (VACUUM's part).
  if (backend_ == "sqlite") {
    EXPECT_GT(dd->freed_bytes, 2'000'000);
  }
}

// An array larger than 4 MiB is stored in 1 MiB chunks (so that deleting it never holds the
// write lock for long): it reads back the same, whole or by slices that cross chunk borders,
// on both stores.
TEST_P(AnyLifecycleTest, ALargeTrajectoryAndDatasetReadBackWholeAndBySlices) {
  auto s = Open();
  ASSERT_TRUE(s);
  JobOutcome o = SomeOutcome("big");
  Trajectory& t = o.trajectories[0];
  t.rows = 400000;  // 2 columns x 400 000 rows = 6.4 MB: seven chunks
  t.data.resize(static_cast<size_t>(t.rows) * 2);
  for (size_t i = 0; i < t.data.size(); ++i) t.data[i] = 0.25 * static_cast<double>(i) - 7.0;
  NewJob j = Job("simulate", "big");
  auto created = s->CreateJob(j);
  ASSERT_TRUE(created.ok());
  clock_.Advance(1.0);
  const JobRecord run = Claim(*s, "w1");
  ASSERT_TRUE(s->CompleteJob(run.id, run.attempt, o).ok());
  auto back = s->GetTrajectory(run.id, "closed_loop");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->rows, t.rows);
  EXPECT_TRUE(back->data == t.data);
  // Rows 131 000..131 200 of column 1 start in chunk 3 (byte 4 248 000) and end in chunk 4.
  for (const auto& [column, first, count] : std::vector<std::tuple<int, int64_t, int64_t>>{
           {1, 131000, 200}, {0, 0, 400000}, {1, 399990, 10}, {0, 131071, 2}}) {
    auto slice = s->ReadTrajectoryColumn(run.id, "closed_loop", column, first, count);
    ASSERT_TRUE(slice.ok()) << slice.status().ToString();
    ASSERT_EQ(slice->size(), static_cast<size_t>(count));
    for (int64_t k = 0; k < count; ++k)
      ASSERT_EQ((*slice)[k], t.data[static_cast<size_t>(column * t.rows + first + k)])
          << column << " " << first + k;
  }
  Dataset d = BigDataset(*s);  // 2.4 MB: inline
  Dataset big;
  big.name = "long log";
  big.dt = 1e-3;
  big.columns = {"t", "u", "y"};
  big.rows = 250000;  // 6 MB
  big.data.resize(static_cast<size_t>(big.rows) * 3);
  for (size_t i = 0; i < big.data.size(); ++i)
    big.data[i] = std::sin(1e-3 * static_cast<double>(i));
  auto stored = s->CreateDataset(big);
  ASSERT_TRUE(stored.ok()) << stored.status().ToString();
  auto read = s->GetDataset(stored->id);
  ASSERT_TRUE(read.ok()) << read.status().ToString();
  EXPECT_TRUE(read->data == big.data);
  EXPECT_EQ(s->GetDataset(d.id)->data.size(), d.data.size());
  if (backend_ == "sqlite") {
    EXPECT_EQ(RawQuery("SELECT count(*) FROM chunks"), "13");  // 7 + 6
    EXPECT_EQ(RawQuery("SELECT count(*) FROM trajectories WHERE chunk_set IS NOT NULL"), "1");
  }
  auto gone = s->DeleteJob(run.id, false);
  ASSERT_TRUE(gone.ok()) << gone.status().ToString();
  auto gone_d = s->DeleteDataset(stored->id, false);
  ASSERT_TRUE(gone_d.ok()) << gone_d.status().ToString();
  if (backend_ == "sqlite") {
    EXPECT_GT(gone->freed_bytes, 6'000'000);
    EXPECT_GT(gone_d->freed_bytes, 5'500'000);
    EXPECT_EQ(RawQuery("SELECT count(*) FROM chunks"), "0");
    EXPECT_EQ(RawQuery("SELECT count(*) FROM chunk_sets"), "0");
    EXPECT_EQ(RawQuery("PRAGMA freelist_count"), "0");  // and the file gave them back
  }
  EXPECT_EQ(s->GetTrajectory(run.id, "closed_loop").status().code(), StatusCode::kNotFound);
}

// A job's outcome with one 6.4 MB trajectory (2 columns of 400 000 rows, every value v): seven
// chunks.
JobOutcome BigOutcome(double v) {
  JobOutcome o = SomeOutcome("big");
  o.trajectories[0].rows = 400000;
  o.trajectories[0].data.assign(800000, v);
  o.models.clear();
  return o;
}

// Chunks that no row refers to (a process killed between the deletion of a row and of its
// chunks) are collected by the next deletion; a missing chunk is an internal error naming the
// trajectory, never a short read.
TEST_F(LifecycleTest, OrphanChunksAreCollectedAndAMissingChunkIsNamed) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobOutcome o = BigOutcome(1.5);
  std::vector<std::string> ids;
  for (int i = 0; i < 2; ++i) {
    auto created = s->CreateJob(Job("simulate", "big"));
    ASSERT_TRUE(created.ok());
    clock_.Advance(1.0);
    const JobRecord run = Claim(*s, "w1");
    ASSERT_TRUE(s->CompleteJob(run.id, run.attempt, o).ok());
    ids.push_back(run.id);
  }
  ASSERT_EQ(RawQuery("SELECT count(*) FROM chunks"), "14");
  RawExec(
      "DELETE FROM chunks WHERE seq = 3 AND set_id = (SELECT chunk_set FROM trajectories "
      "WHERE job_id = '" +
      ids[1] + "')");
  auto broken = s->GetTrajectory(ids[1], "closed_loop");
  EXPECT_EQ(broken.status().code(), StatusCode::kInternal);
  EXPECT_NE(broken.status().message().find("chunk 3"), std::string::npos)
      << broken.status().message();
  EXPECT_NE(broken.status().message().find(ids[1]), std::string::npos);
  EXPECT_EQ(s->ReadTrajectoryColumn(ids[1], "closed_loop", 0, 131072 * 3, 5).status().code(),
            StatusCode::kInternal);
  EXPECT_TRUE(s->ReadTrajectoryColumn(ids[1], "closed_loop", 0, 0, 5).ok());
  RawExec("PRAGMA foreign_keys = OFF; DELETE FROM trajectories WHERE job_id = '" + ids[0] + "'");
  EXPECT_EQ(RawQuery("SELECT count(*) FROM chunks"), "13");  // the orphan's 7 are still there
  ASSERT_TRUE(s->DeleteJob(ids[1], false).ok());
  EXPECT_EQ(RawQuery("SELECT count(*) FROM chunks"), "0");
  EXPECT_EQ(RawQuery("SELECT count(*) FROM chunk_sets"), "0");
}

// A finishing job's large trajectory is written ahead in short transactions and claimed by the
// transaction that stores the job; a write that is not stored (the job is not running as that
// attempt) leaves nothing behind. A set staged by a writer that died is left alone while it
// may still be written, and collected an hour later.
TEST_F(LifecycleTest, StagedChunksAreClaimedOrDroppedAndAbandonedOnesCollectedLater) {
  auto s = Open();
  ASSERT_TRUE(s);
  const JobOutcome o = BigOutcome(2.5);
  auto created = s->CreateJob(Job("simulate", "big"));
  ASSERT_TRUE(created.ok());
  clock_.Advance(1.0);
  const JobRecord run = Claim(*s, "w1");
  // The wrong attempt: refused, and its staged chunks are gone again.
  EXPECT_EQ(s->CompleteJob(run.id, run.attempt + 1, o).code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(RawQuery("SELECT count(*) FROM chunk_sets"), "0");
  EXPECT_EQ(RawQuery("SELECT count(*) FROM chunks"), "0");
  ASSERT_TRUE(s->CompleteJob(run.id, run.attempt, o).ok());
  EXPECT_EQ(RawQuery("SELECT count(*) FROM chunk_sets WHERE staged_at IS NULL"), "1");
  EXPECT_EQ(RawQuery("SELECT count(*) FROM chunks"), "7");
  // The same attempt again (a retry after a lost reply): the first write stands, nothing left.
  ASSERT_TRUE(s->CompleteJob(run.id, run.attempt, o).ok());
  EXPECT_EQ(RawQuery("SELECT count(*) FROM chunk_sets"), "1");
  EXPECT_EQ(RawQuery("SELECT count(*) FROM chunks"), "7");
  EXPECT_TRUE(s->GetTrajectory(run.id, "closed_loop")->data == o.trajectories[0].data);
  // Two writers that died while staging: one a minute ago, one two hours ago.
  const double now = *clock_.now;
  RawExec("INSERT INTO chunk_sets (id, bytes, staged_at) VALUES (900, 8, " +
          std::to_string(now - 60) + "), (901, 8, " + std::to_string(now - 7200) +
          "); INSERT INTO chunks (set_id, seq, data) VALUES (900, 0, x'0000000000000000'), "
          "(901, 0, x'0000000000000000')");
  ASSERT_TRUE(s->DeleteJob(run.id, false).ok());
  EXPECT_EQ(RawQuery("SELECT id FROM chunk_sets"), "900");
  EXPECT_EQ(RawQuery("SELECT set_id FROM chunks"), "900");
}

INSTANTIATE_TEST_SUITE_P(Stores, AnyLifecycleTest, ::testing::Values("sqlite", "postgresql"),
                         [](const ::testing::TestParamInfo<std::string>& i) { return i.param; });

}  // namespace
}  // namespace jointlab::storage
