// Field ranges: membership, their words in messages, and a table's check naming the field.
#include "jointlab/field_range.h"

#include <gtest/gtest.h>

#include <cmath>

namespace jointlab {
namespace {

struct Opts {
  double gain = 1.0;
  double share = 0.5;
  int count = 3;
};

const FieldTable<Opts>& Table() {
  static const FieldTable<Opts> t = {{{"gain", &Opts::gain, Range::Positive(), "1/s"},
                                      {"share", &Opts::share, Range::Between(0.0, 1.0)}},
                                     {{"count", &Opts::count, 1, 10}}};
  return t;
}

TEST(FieldRangeTest, ContainsOnlyFiniteValuesInside) {
  EXPECT_FALSE(Range::Positive().Contains(0.0));
  EXPECT_TRUE(Range::Positive().Contains(1e-300));
  EXPECT_TRUE(Range::NonNegative().Contains(0.0));
  EXPECT_FALSE(Range::NonNegative().Contains(-1e-300));
  EXPECT_FALSE(Range::NonNegative().Contains(std::nan("")));
  EXPECT_FALSE(Range::NonNegative().Contains(INFINITY));
  EXPECT_FALSE(Range{}.Contains(-INFINITY));
  const Range open_top{0.0, 1.0, true};
  EXPECT_TRUE(open_top.Contains(1.0));
  EXPECT_FALSE(open_top.Contains(1.0 + 1e-12));
  EXPECT_FALSE(open_top.Contains(0.0));
}

TEST(FieldRangeTest, TextSaysTheBoundsAsMessagesDo) {
  EXPECT_EQ(Range::Positive().Text(), "> 0");
  EXPECT_EQ(Range::NonNegative().Text(), ">= 0");
  EXPECT_EQ(Range::Between(0.0, 1.0).Text(), "in 0..1");
  EXPECT_EQ((Range{0.0, 600.0, true}.Text()), "> 0 and <= 600");
  EXPECT_EQ((Range{-INFINITY, 5.0, false}.Text()), "<= 5");
  EXPECT_EQ(Range{}.Text(), "finite");
}

TEST(FieldRangeTest, CheckNamesTheFirstFieldOutOfRange) {
  Opts o;
  EXPECT_TRUE(Table().Check(o).ok());
  o.gain = 0.0;
  Status st = Table().Check(o);
  EXPECT_EQ(st.field(), "gain");
  EXPECT_EQ(st.message(), "must be > 0 (1/s)");
  o.gain = 2.0;
  o.share = std::nan("");
  EXPECT_EQ(Table().Check(o).field(), "share");
  o.share = 0.5;
  o.count = 11;
  st = Table().Check(o);
  EXPECT_EQ(st.field(), "count");
  EXPECT_EQ(st.message(), "must be an integer in 1..10");
  EXPECT_EQ(Table().IntOf("count").hi, 10);
  EXPECT_EQ(Table().RangeOf("share").hi, 1.0);
}

}  // namespace
}  // namespace jointlab
