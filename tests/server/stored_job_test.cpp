// What a job reads from the store: the ids its spec names (what must still exist when it is
// created).
#include "stored_job.h"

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
}  // namespace jointlab::server
