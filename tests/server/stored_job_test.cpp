// What a job reads from the store: the ids its spec names (what must still exist when it is
// created).
#include "stored_job.h"

#include <cmath>

#include <gtest/gtest.h>

#include "spec.h"

namespace jointlab::server {
namespace {

using nlohmann::json;

TEST(StoredReferenceIdsTest, NamesEveryDatasetModelAndJobOnce) {
  const std::string ds = "01mak678g0915bg76ehc77nrx4", job = "01mak678g0915bg76ehc77nrx5";
  auto identify = ParseJobSpec(json{
      {"type", "identify"},
      {"data", {{{"kind", "dataset"}, {"id", ds}}, {{"kind", "dataset"}, {"id", job + "/run"}}}},
      {"validation", {{{"kind", "dataset"}, {"id", ds}}}}});
  ASSERT_TRUE(identify.ok()) << identify.status().ToString();
  EXPECT_EQ(StoredReferenceIds(*identify), (std::vector<std::string>{ds, job}));
  auto train = ParseJobSpec(json{{"type", "train_controller"},
                                 {"model", "01mak678g0915bg76ehc77nrx6"},
                                 {"reference", {{"kind", "dataset"}, {"id", ds}}}});
  ASSERT_TRUE(train.ok()) << train.status().ToString();
  EXPECT_EQ(StoredReferenceIds(*train),
            (std::vector<std::string>{ds, "01mak678g0915bg76ehc77nrx6"}));
  auto simulate = ParseJobSpec(json{{"type", "simulate"}, {"controller", "m1"}});
  ASSERT_TRUE(simulate.ok()) << simulate.status().ToString();
  EXPECT_EQ(StoredReferenceIds(*simulate), std::vector<std::string>{"m1"});
  auto paper = ParseJobSpec(json::object());
  ASSERT_TRUE(paper.ok());
  EXPECT_TRUE(StoredReferenceIds(*paper).empty());
}

}  // namespace
// The objectives a cancelled or failed job had reached stay in its document: grouped by phase
// and stage, in order, plant runs (no objective) left out, and at most kPointsPerStage of each
// however long the run.
TEST(ProgressHistoryTest, KeepsTheObjectivesSoFarBoundedAndGroupedByStage) {
  ProgressHistory h;
  EXPECT_TRUE(h.Empty());
  h.Add(Progress{"baseline", 100, std::nan(""), 3000, ""});
  EXPECT_TRUE(h.Empty());
  for (int it = 0; it < 30000; ++it) {
    h.Add(Progress{"identify", it, 1.0 / (1 + it), 0, it % 2 ? "RKNN" : "grey-box"});
  }
  h.Add(Progress{"controller", 1, 0.5, 2000, ""});
  const nlohmann::json j = h.Json();
  ASSERT_EQ(j.size(), 3u) << j.dump().substr(0, 300);
  EXPECT_EQ(j[0]["stage"], "grey-box");
  EXPECT_EQ(j[1]["stage"], "RKNN");
  EXPECT_EQ(j[2]["phase"], "controller");
  for (const auto& seg : j) {
    ASSERT_EQ(seg["iteration"].size(), seg["objective"].size());
    EXPECT_LE(seg["objective"].size(), ProgressHistory::kPointsPerStage);
    for (size_t k = 1; k < seg["iteration"].size(); ++k)
      EXPECT_GT(seg["iteration"][k].get<int>(), seg["iteration"][k - 1].get<int>());
  }
  EXPECT_GE(j[0]["objective"].size(), ProgressHistory::kPointsPerStage / 2);
  EXPECT_EQ(j[0]["iteration"][0], 0);
  EXPECT_EQ(j[1]["iteration"][0], 1);
  EXPECT_EQ(j[2]["objective"][0], 0.5);
  const storage::JobOutcome o =
      UnsuccessfulOutcome("01abc", "identify", Status(StatusCode::kCancelled, "stopped"), &h);
  EXPECT_EQ(o.status, storage::kStatusCancelled);
  const nlohmann::json doc = nlohmann::json::parse(o.result_json);
  EXPECT_EQ(doc["progress_history"], j);
  const storage::JobOutcome bare =
      UnsuccessfulOutcome("01abc", "identify", Status(StatusCode::kInternal, "broken"));
  EXPECT_FALSE(nlohmann::json::parse(bare.result_json).contains("progress_history"));
}

}  // namespace jointlab::server
