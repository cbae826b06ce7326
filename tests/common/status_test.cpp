// Status and Result: field paths, and the invariants a Result keeps in every build.
#include "jointlab/status.h"

#include <string>

#include <gtest/gtest.h>

namespace jointlab {
namespace {

Result<int> Half(int v) {
  if (v % 2) return Status::Invalid("v", "must be even");
  return v / 2;
}

TEST(StatusTest, FieldPathsAndText) {
  const Status st = Status::Invalid("J_A", "must be > 0").WithFieldPrefix("plant");
  EXPECT_EQ(st.field(), "plant.J_A");
  EXPECT_EQ(st.ToString(), "plant.J_A: must be > 0");
  EXPECT_EQ(Status::Invalid("[2]", "bad").WithFieldPrefix("data").field(), "data[2]");
  EXPECT_EQ(Status::Ok().ToString(), "ok");
  EXPECT_STREQ(StatusCodeName(StatusCode::kDeadlineExceeded), "deadline_exceeded");
}

TEST(StatusTest, ResultHoldsAValueOrAnError) {
  const Result<int> a = Half(4);
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(*a, 2);
  const Result<int> b = Half(3);
  ASSERT_FALSE(b.ok());
  EXPECT_EQ(b.status().field(), "v");
}

TEST(StatusDeathTest, ReadingTheValueOfAnErrorResultStops) {
  const Result<int> b = Half(3);
  EXPECT_DEATH((void)b.value(), "the value of an error Result was read");
  EXPECT_DEATH((void)*b, "the value of an error Result was read");
}

TEST(StatusDeathTest, AResultCannotBeMadeFromAnOkStatus) {
  EXPECT_DEATH((void)Result<int>(Status::Ok()), "a Result made from an ok Status");
}

TEST(StatusDeathTest, DemandStopsWithItsPlace) {
  EXPECT_DEATH(JL_DEMAND(1 + 1 == 3, "arithmetic"),
               "status_test.cpp:[0-9]+: invariant `1 \\+ 1 == 3` broken: arithmetic");
}

}  // namespace
}  // namespace jointlab
