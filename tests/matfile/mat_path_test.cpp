// The path syntax of a signal in a MAT file: names, fields, {i}, [i,:] and [:,i], and the errors
// that name the path and the character where it goes wrong.
#include "jointlab/matfile/mat_path.h"

#include <gtest/gtest.h>

namespace jointlab::matfile {
namespace {

using Kind = MatPathStep::Kind;

TEST(MatImportPathTest, PlainNameHasNoSteps) {
  auto p = ParseMatPath("qm", "y");
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  EXPECT_EQ(p->variable, "qm");
  EXPECT_TRUE(p->steps.empty());
  EXPECT_EQ(MatPathPrefix(*p), "qm");
}

TEST(MatImportPathTest, FieldsElementsAndARowOrColumn) {
  auto p = ParseMatPath("rec.runs{2}.ref_pos_deg[2,:]", "u");
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  EXPECT_EQ(p->variable, "rec");
  ASSERT_EQ(p->steps.size(), 4u);
  EXPECT_EQ(p->steps[0].kind, Kind::kField);
  EXPECT_EQ(p->steps[0].name, "runs");
  EXPECT_EQ(p->steps[1].kind, Kind::kElement);
  EXPECT_EQ(p->steps[1].index, 2u);
  EXPECT_EQ(p->steps[2].name, "ref_pos_deg");
  EXPECT_EQ(p->steps[3].kind, Kind::kRow);
  EXPECT_EQ(p->steps[3].index, 2u);
  EXPECT_EQ(MatPathPrefix(*p), "rec.runs{2}.ref_pos_deg[2,:]");
  EXPECT_EQ(MatPathPrefix(*p, 2), "rec.runs{2}");

  auto c = ParseMatPath("x[:,0]", "u");
  ASSERT_TRUE(c.ok()) << c.status().ToString();
  ASSERT_EQ(c->steps.size(), 1u);
  EXPECT_EQ(c->steps[0].kind, Kind::kColumn);
  EXPECT_EQ(c->steps[0].index, 0u);
  EXPECT_EQ(MatPathPrefix(*c), "x[:,0]");

  auto u = ParseMatPath("_a1.B_2{10}", "t");
  ASSERT_TRUE(u.ok()) << u.status().ToString();
  EXPECT_EQ(u->steps[1].index, 10u);
}

// The error names the field, quotes the path, gives the 1-based character and what was expected.
void ExpectBad(const std::string& text, const std::string& at, const std::string& expected) {
  auto p = ParseMatPath(text, "u");
  ASSERT_FALSE(p.ok()) << text;
  EXPECT_EQ(p.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(p.status().field(), "u");
  const std::string& m = p.status().message();
  EXPECT_NE(m.find("\"" + text + "\""), std::string::npos) << m;
  EXPECT_NE(m.find("at character " + at), std::string::npos) << m;
  EXPECT_NE(m.find(expected), std::string::npos) << m;
}

TEST(MatImportPathTest, MalformedPathsNameThePosition) {
  ExpectBad("1x", "1", "a name");
  ExpectBad("rec.", "5", "a name");
  ExpectBad("rec..a", "5", "a name");
  ExpectBad("c{}", "3", "a zero-based index");
  ExpectBad("c{1", "4", "'}'");
  ExpectBad("c{-1}", "3", "a zero-based index");
  ExpectBad("x[2]", "4", "','");
  ExpectBad("x[2,3]", "5", "':'");
  ExpectBad("x[:,:]", "5", "a zero-based index");
  ExpectBad("x[a,:]", "3", "a row index or ':'");
  ExpectBad("x[2,:].a", "7", "comes last");
  ExpectBad("x[2,:][0,:]", "7", "comes last");
  ExpectBad("x y", "2", "'.field'");
  ExpectBad("x(2)", "2", "'.field'");
  ExpectBad("x[ 2,:]", "3", "a row index");
  ExpectBad("c{99999999999999}", "3", "below 10^12");
  ExpectBad(std::string(64, 'a'), "1", "at most 63 characters");
}

TEST(MatImportPathTest, EmptyAndOverlongPathsAreRefused) {
  auto e = ParseMatPath("", "t");
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.status().field(), "t");
  EXPECT_NE(e.status().message().find("empty"), std::string::npos);
  auto l = ParseMatPath(std::string(1001, 'a'), "y");
  ASSERT_FALSE(l.ok());
  EXPECT_NE(l.status().message().find("longer than 1000"), std::string::npos);
}

}  // namespace
}  // namespace jointlab::matfile
