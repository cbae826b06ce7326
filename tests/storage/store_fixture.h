// The fixture of the store tests: a temporary database file, a clock the test moves by hand,
// raw SQLite access for what the store would never write, and helpers that create and claim jobs.
// AnyStoreTest runs a test on each store: SQLite, and PostgreSQL in a database of its own on the
// cluster tests/support/pg_cluster.sh started (ctest's fixture; its URL in
// $JOINTLAB_TEST_PG_DIR/url). Without that variable (a test binary run by hand) the PostgreSQL
// cases are skipped; with it, a cluster that cannot be reached fails them.
#pragma once

#include <gtest/gtest.h>
#include <sqlite3.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <random>
#include <string>

#include "jointlab/storage/pg_store.h"
#include "jointlab/storage/sqlite_store.h"
#include "jointlab/storage/store.h"
#include "support/pg_cluster_url.h"

namespace jointlab::storage {
namespace fs = std::filesystem;

// A clock the test moves by hand.
struct FakeClock {
  std::shared_ptr<double> now = std::make_shared<double>(1000.0);
  std::function<double()> fn() const {
    auto t = now;
    return [t] { return *t; };
  }
  void Set(double t) const { *now = t; }
  void Advance(double dt) const { *now += dt; }
};

// A succeeded outcome with a trajectory, a model "model-TAG" and an artifact.
inline JobOutcome SomeOutcome(const std::string& tag) {
  JobOutcome o;
  o.status = kStatusSucceeded;
  o.result_json = R"({"tag":")" + tag + R"("})";
  o.metrics = {{"rms_deg", 0.06}, {"max_deg", 0.12}};
  Trajectory t;
  t.name = "closed_loop";
  t.dt = 1e-3;
  t.columns = {"t", "phi_A"};
  t.rows = 3;
  t.data = {0, 1e-3, 2e-3, 0.1, 0.2, 0.3};
  o.trajectories.push_back(t);
  Model m;
  m.id = "model-" + tag;
  m.kind = "rknn";
  m.structure_json = R"({"layers":[2,8,1]})";
  m.scaling_json = "{}";
  m.weights = {1, 2, 3};
  o.models.push_back(m);
  o.artifacts.push_back(Artifact{"", "plot.png", "image/png", {0x89, 'P', 'N', 'G'}});
  return o;
}

class StoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string tmpl = (fs::path(::testing::TempDir()) / "jointlab_store_XXXXXX").string();
    ASSERT_NE(mkdtemp(tmpl.data()), nullptr) << std::strerror(errno);
    dir_ = tmpl;
    path_ = (fs::path(dir_) / "jobs.db").string();
  }

  void TearDown() override {
    if (!pg_db_.empty()) {
      Psql("DROP DATABASE IF EXISTS " + pg_db_ + " WITH (FORCE)");
      pg_db_.clear();
    }
    if (check_integrity_ && fs::exists(path_)) {
      auto store = OpenSqliteStore(path_, Options());
      ASSERT_TRUE(store.ok()) << store.status().ToString();
      auto check = (*store)->IntegrityCheck();
      ASSERT_TRUE(check.ok()) << check.status().ToString();
      EXPECT_EQ(*check, "ok");
    }
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }

  SqliteOptions Options() const {
    SqliteOptions o;
    o.clock = clock_.fn();
    o.busy_timeout_ms = 20000;
    return o;
  }

  std::unique_ptr<Store> Open() { return OpenAt(Location()); }

  std::unique_ptr<Store> OpenAt(const std::string& location) {
    auto store = OpenStore(location, Options());
    EXPECT_TRUE(store.ok()) << store.status().ToString();
    return store.ok() ? std::move(store).value() : nullptr;
  }

  // Where this test's store lives: the SQLite file, or its own PostgreSQL database (created at
  // the first call).
  std::string Location() {
    if (backend_ != "postgresql") return path_;
    if (pg_db_.empty()) {
      std::random_device rd;
      pg_db_ = "jl_test_" + std::to_string(rd()) + std::to_string(rd());
      Psql("CREATE DATABASE " + pg_db_);
    }
    return pg_base_.substr(0, pg_base_.rfind('/') + 1) + pg_db_;
  }

  // The cluster's URL, "" when none is configured.
  static std::string PgBase() { return jltest_support::PgClusterUrl(); }

  // One value of a query on this test's database, by a separate client (as RawQuery).
  std::string SqlValue(const std::string& sql) {
    if (backend_ != "postgresql") return RawQuery(sql);
    const std::string url = Location();
    const std::string cmd = "psql -X -tA '" + url + "' -c \"" + sql + "\"";
    std::string out;
    if (FILE* f = popen(cmd.c_str(), "r")) {
      char buf[256];
      while (fgets(buf, sizeof buf, f)) out += buf;
      pclose(f);
    }
    while (!out.empty() && out.back() == '\n') out.pop_back();
    return out;
  }

  void Psql(const std::string& sql) {
    const std::string cmd =
        "psql -q -X -v ON_ERROR_STOP=1 '" + pg_base_ + "' -c '" + sql + "' > /dev/null";
    EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
  }

  // Runs SQL on the file with a separate raw connection.
  void RawExec(const std::string& sql) {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(path_.c_str(), &db), SQLITE_OK);
    char* err = nullptr;
    const int rc = sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err);
    EXPECT_EQ(rc, SQLITE_OK) << (err ? err : "") << " in " << sql;
    sqlite3_free(err);
    sqlite3_close(db);
  }

  std::string RawQuery(const std::string& sql) {
    sqlite3* db = nullptr;
    EXPECT_EQ(sqlite3_open(path_.c_str(), &db), SQLITE_OK);
    sqlite3_stmt* st = nullptr;
    std::string out;
    EXPECT_EQ(sqlite3_prepare_v2(db, sql.c_str(), -1, &st, nullptr), SQLITE_OK) << sql;
    while (st != nullptr && sqlite3_step(st) == SQLITE_ROW) {
      if (!out.empty()) out += "\n";
      for (int c = 0; c < sqlite3_column_count(st); ++c) {
        if (c > 0) out += "|";
        const unsigned char* t = sqlite3_column_text(st, c);
        out += t ? reinterpret_cast<const char*>(t) : "NULL";
      }
    }
    sqlite3_finalize(st);
    sqlite3_close(db);
    return out;
  }

  static NewJob Job(const std::string& type, const std::string& name, int max_attempts = 3) {
    NewJob j;
    j.type = type;
    j.name = name;
    j.spec_json = R"({"type":")" + type + R"(","name":")" + name + R"("})";
    j.max_attempts = max_attempts;
    return j;
  }

  // Creates a job at the current fake time and moves the clock on by 1 s.
  JobRecord Create(Store& s, const std::string& type = "simulation",
                   const std::string& name = "job", int max_attempts = 3) {
    auto r = s.CreateJob(Job(type, name, max_attempts));
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    clock_.Advance(1.0);
    return r.ok() ? *r : JobRecord{};
  }

  JobRecord Claim(Store& s, const std::string& worker, double lease = 30.0) {
    auto r = s.ClaimNextJob(worker, lease, *clock_.now);
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_TRUE(r.ok() && r->has_value()) << "nothing to claim";
    return r.ok() && r->has_value() ? **r : JobRecord{};
  }

  FakeClock clock_;
  std::string dir_;
  std::string path_;
  bool check_integrity_ = true;
  std::string backend_ = "sqlite";
  std::string pg_base_;  // the cluster's maintenance database
  std::string pg_db_;    // this test's database, "" until created
};

// The same test on each store (the parameter: "sqlite" or "postgresql").
class AnyStoreTest : public StoreTest, public ::testing::WithParamInterface<std::string> {
 protected:
  void SetUp() override {
    StoreTest::SetUp();
    backend_ = GetParam();
    if (backend_ == "postgresql") {
      pg_base_ = PgBase();
      if (pg_base_.empty()) {
        if (std::getenv("JOINTLAB_TEST_PG_DIR"))
          FAIL() << "JOINTLAB_TEST_PG_DIR is set but holds no cluster URL";
        GTEST_SKIP() << "no PostgreSQL cluster (ctest starts one: tests/support/pg_cluster.sh)";
      }
    }
  }
};

}  // namespace jointlab::storage
