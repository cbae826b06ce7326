// The job search syntax: what it parses into, and where a refusal says the error is.
#include "job_search.h"

#include <gtest/gtest.h>

namespace jointlab::api {
namespace {

using storage::JobCondition;

JobSearch Parse(const std::string& text) {
  JobSearch s;
  std::string error;
  EXPECT_TRUE(ParseJobSearch(text, s, error)) << text << ": " << error;
  return s;
}

std::string Error(const std::string& text) {
  JobSearch s;
  std::string error;
  EXPECT_FALSE(ParseJobSearch(text, s, error)) << text;
  return error;
}

TEST(JobSearchTest, ParsesTheThreeSubjectsJoinedByAnd) {
  const JobSearch s = Parse(
      "metrics.tracking_settled_max_error_deg < 0.015 and params.rknn.seed = 3 AND "
      "attributes.type = \"experiment\"");
  ASSERT_EQ(s.conditions.size(), 3u);
  EXPECT_EQ(s.conditions[0].subject, JobCondition::Subject::kMetric);
  EXPECT_EQ(s.conditions[0].key, "tracking_settled_max_error_deg");
  EXPECT_EQ(s.conditions[0].op, JobCondition::Op::kLt);
  EXPECT_EQ(s.conditions[0].literal, JobCondition::Literal::kNumber);
  EXPECT_DOUBLE_EQ(s.conditions[0].number, 0.015);
  EXPECT_EQ(s.conditions[1].subject, JobCondition::Subject::kParam);
  EXPECT_EQ(s.conditions[1].key, "rknn.seed");
  EXPECT_EQ(s.conditions[1].op, JobCondition::Op::kEq);
  EXPECT_DOUBLE_EQ(s.conditions[1].number, 3);
  EXPECT_EQ(s.conditions[2].subject, JobCondition::Subject::kAttribute);
  EXPECT_EQ(s.conditions[2].literal, JobCondition::Literal::kText);
  EXPECT_EQ(s.conditions[2].text, "experiment");
  EXPECT_EQ(s.positions, (std::vector<size_t>{1, 52, 77}));
}

TEST(JobSearchTest, OperatorsValuesAndQuotedNames) {
  struct Case {
    const char* text;
    JobCondition::Op op;
  };
  for (const Case& c :
       {Case{"metric.a <= 1", JobCondition::Op::kLe}, Case{"metric.a>=1", JobCondition::Op::kGe},
        Case{"metric.a > -1e-3", JobCondition::Op::kGt},
        Case{"metric.a == 1", JobCondition::Op::kEq}, Case{"metric.a != 1", JobCondition::Op::kNe},
        Case{"metric.a <> 1", JobCondition::Op::kNe},
        Case{"attr.name LIKE 'run%'", JobCondition::Op::kLike},
        Case{"attr.name ilike 'run%'", JobCondition::Op::kLike}}) {
    const JobSearch s = Parse(c.text);
    ASSERT_EQ(s.conditions.size(), 1u) << c.text;
    EXPECT_EQ(s.conditions[0].op, c.op) << c.text;
  }
  EXPECT_DOUBLE_EQ(Parse("metrics.a > -1e-3").conditions[0].number, -1e-3);
  const JobSearch quoted = Parse("metrics.`odd name` < 1 and params.\"plant\" = 'it''s'");
  EXPECT_EQ(quoted.conditions[0].key, "odd name");
  EXPECT_EQ(quoted.conditions[1].key, "plant");
  EXPECT_EQ(quoted.conditions[1].text, "it's");
  const JobSearch b = Parse("params.plots = TRUE and params.whiten != false");
  EXPECT_EQ(b.conditions[0].literal, JobCondition::Literal::kBool);
  EXPECT_EQ(b.conditions[0].number, 1.0);
  EXPECT_EQ(b.conditions[1].number, 0.0);
}

TEST(JobSearchTest, RefusalsNameThePosition) {
  EXPECT_EQ(Error(""), "at position 1: expected a condition such as metrics.NAME < 0.015");
  EXPECT_EQ(Error("tags.x = 1"),
            "at position 1: expected metrics., params. or attributes. followed by a name");
  EXPECT_EQ(Error("metrics.a ~ 1"),
            "at position 11: expected an operator (<, <=, >, >=, =, !=, LIKE, ILIKE)");
  EXPECT_EQ(Error("metrics.a < abc"),
            "at position 13: expected a value (a finite number, 'text', true or false)");
  EXPECT_EQ(Error("metrics.a < 1 or metrics.b < 2"),
            "at position 15: expected AND or the end of the filter (OR is not supported)");
  EXPECT_EQ(Error("attributes.name = 'open"), "at position 19: the quoted text is not closed");
  EXPECT_EQ(Error("metrics.a < nan"),
            "at position 13: expected a value (a finite number, 'text', true or false)");
  EXPECT_EQ(Error("metrics. < 1"), "at position 9: expected a name after the dot");
  EXPECT_EQ(Error("metrics.a < 1 and"),
            "at position 18: expected metrics., params. or attributes. followed by a name");
  std::string seventeen = "metrics.a < 1";
  for (int i = 0; i < 16; ++i) seventeen += " and metrics.a < 1";
  EXPECT_NE(Error(seventeen).find("at most 16 conditions"), std::string::npos);
  EXPECT_EQ(Error(std::string(2001, ' ')), "is longer than 2000 bytes");
}

}  // namespace
}  // namespace jointlab::api
