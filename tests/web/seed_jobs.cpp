// seed_jobs DB N: fills a jointlab database with N finished-looking jobs for the web UI's
// 10 000-job measurement: CreateJobs in one transaction, then each claimed and completed with
// the metrics the jobs table shows (2 % failed). Specs are real filled-in
// specs, so listing them costs what it costs in use. Put DB on tmpfs (/dev/shm) for speed.
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "jointlab/storage/sqlite_store.h"
#include "spec.h"

int main(int argc, char** argv) {
  using namespace jointlab;
  if (argc != 3) {
    std::fprintf(stderr, "usage: seed_jobs DB N\n");
    return 2;
  }
  const int n = std::atoi(argv[2]);
  if (n < 1 || n > 1000000) {
    std::fprintf(stderr, "seed_jobs: N must be within 1..1000000\n");
    return 2;
  }
  auto store = storage::OpenSqliteStore(argv[1]);
  if (!store.ok()) {
    std::fprintf(stderr, "seed_jobs: %s\n", store.status().ToString().c_str());
    return 1;
  }
  const char* types[] = {"experiment", "identify", "simulate", "experiment"};
  std::vector<std::string> specs, digests;
  for (const char* t : types) {
    nlohmann::json doc = {{"type", t}, {"thresholds", nlohmann::json::object()}};
    if (std::string(t) == "experiment") doc["thresholds"]["rknn_accuracy"] = 0.96;
    auto spec = server::ParseJobSpec(doc);
    if (!spec.ok()) {
      std::fprintf(stderr, "seed_jobs: %s\n", spec.status().ToString().c_str());
      return 1;
    }
    specs.push_back(server::JobSpecToJson(*spec).dump());
    digests.push_back(server::SpecDigest(server::JobSpecToJson(*spec)).dump());
  }
  std::vector<storage::NewJob> jobs;
  jobs.reserve(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    storage::NewJob j;
    j.type = types[i % 4];
    j.name = "seeded " + j.type + " " + std::to_string(i);
    j.spec_json = specs[static_cast<size_t>(i % 4)];
    j.digest_json = digests[static_cast<size_t>(i % 4)];
    jobs.push_back(std::move(j));
  }
  auto made = (*store)->CreateJobs(jobs);
  if (!made.ok()) {
    std::fprintf(stderr, "seed_jobs: %s\n", made.status().ToString().c_str());
    return 1;
  }
  const int finish = n;
  const double now = static_cast<double>(std::time(nullptr));
  for (int i = 0; i < finish; ++i) {
    auto c = (*store)->ClaimNextJob("seed", 60.0, now - 1.0 - 0.01 * (i % 300));
    if (!c.ok() || !c->has_value()) {
      std::fprintf(stderr, "seed_jobs: claim %d failed\n", i);
      return 1;
    }
    const storage::JobRecord& r = **c;
    storage::JobOutcome o;
    const bool fail = i % 50 == 7;
    o.status = fail ? storage::kStatusFailed : storage::kStatusSucceeded;
    if (fail) {
      o.error = "rknn.hidden.f: seeded failure";
    } else {
      const double x = 0.001 * (i % 97);
      o.metrics = {{"rknn_accuracy", 0.95 + x / 10},
                   {"rknn_max_error_deg", 0.015 + x / 100},
                   {"tracking_settled_max_error_deg", 0.019 + x / 50},
                   {"tracking_settled_rmse_deg", 0.006 + x / 100},
                   {"improvement", 0.7 + x},
                   {"tracking_max_error_deg", 0.08 + x}};
      o.result_json = nlohmann::json({{"id", r.id}, {"type", r.type}, {"status", o.status}}).dump();
    }
    const Status st = (*store)->CompleteJob(r.id, r.attempt, o);
    if (!st.ok()) {
      std::fprintf(stderr, "seed_jobs: complete %d: %s\n", i, st.ToString().c_str());
      return 1;
    }
  }
  std::printf("seeded %d finished jobs\n", finish);
  return 0;
}
