// The readers of dataset uploads without a server: CSV and JSON, whole and in pieces, and their
// errors.
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <set>

#include "api.h"
#include "dataset_codecs.h"
#include "spec.h"

namespace jointlab::api {
namespace {

using nlohmann::json;

TEST(DatasetCsvTest, ParsesHeaderRowsAndTimeStep) {
  const DatasetParse p =
      ParseDatasetCsv("# a comment\nt, u ,y\r\n0,1,2\r\n0.001,3,4\r\n\n0.002,5,6\n", "log", 0);
  ASSERT_TRUE(p.ok) << p.error.message;
  EXPECT_EQ(p.dataset.columns, (std::vector<std::string>{"t", "u", "y"}));
  EXPECT_EQ(p.dataset.rows, 3);
  EXPECT_DOUBLE_EQ(p.dataset.dt, 0.001);
  EXPECT_EQ(p.dataset.name, "log");
  // Column-major: t, then u, then y.
  EXPECT_EQ(p.dataset.data, (std::vector<double>{0, 0.001, 0.002, 1, 3, 5, 2, 4, 6}));
}

TEST(DatasetCsvTest, ErrorsNameLineAndColumn) {
  DatasetParse p = ParseDatasetCsv("t,u,y\n0,0,0\n0.001,0,abc\n", "", 0);
  ASSERT_FALSE(p.ok);
  EXPECT_EQ(p.error.status, 400);
  EXPECT_EQ(p.error.code, "invalid_dataset");
  EXPECT_EQ(p.error.message, "line 3, column 3: \"abc\" is not a number");
  EXPECT_EQ(p.error.line, 3);
  EXPECT_EQ(p.error.column, 3);
  p = ParseDatasetCsv("t,u,y\n0,0,0\n0.001,,0\n", "", 0);
  EXPECT_EQ(p.error.message, "line 3, column 2: is empty; a number is needed");
  p = ParseDatasetCsv("t,u,y\n0,0,0\n0.001,1e999,0\n", "", 0);
  EXPECT_FALSE(p.ok);
  EXPECT_EQ(p.error.column, 2);
  p = ParseDatasetCsv("t,u,y\n0,0,0,0\n", "", 0);
  EXPECT_EQ(p.error.message, "line 2: has 4 values; the header has 3 columns");
  p = ParseDatasetCsv("t,u,u\n", "", 0);
  EXPECT_EQ(p.error.column, 3);
  p = ParseDatasetCsv("t,u,y\n0,0,0\n0.001,0,0\n0.0021,0,0\n0.003,0,0\n", "", 0);
  ASSERT_FALSE(p.ok);
  EXPECT_EQ(p.error.line, 4);
  EXPECT_EQ(p.error.column, 1);
  p = ParseDatasetCsv("t,u,y\n0.001,0,0\n0,0,0\n", "", 0);
  EXPECT_FALSE(p.ok);  // t must increase
  EXPECT_FALSE(ParseDatasetCsv("", "", 0).ok);
  EXPECT_FALSE(ParseDatasetCsv("t,u,y\n", "", 0).ok);
  EXPECT_FALSE(ParseDatasetCsv("u,y\n1,2\n", "", 0).ok);  // no t and no dt
  EXPECT_TRUE(ParseDatasetCsv("u,y\n1,2\n", "", 0.01).ok);
}

TEST(DatasetCsvTest, LinesOfManyCommasAreCountedNotSplit) {
  // A header and a row of a million commas each: refused with the right count, without a
  // cell for each comma.
  DatasetParse p = ParseDatasetCsv(std::string(1000000, ',') + "\n", "", 0.001);
  ASSERT_FALSE(p.ok);
  EXPECT_NE(p.error.message.find("the header has 1000001 columns"), std::string::npos)
      << p.error.message;
  p = ParseDatasetCsv("t,u,y\n" + std::string(1000000, ',') + "\n", "", 0);
  ASSERT_FALSE(p.ok);
  EXPECT_EQ(p.error.message, "line 2: has 1000001 values; the header has 3 columns");
  EXPECT_EQ(p.error.line, 2);
}

// A body fed in pieces of any size (a byte order mark, CRLFs and numbers split between them)
// gives the dataset, or the error, that the whole body gives.
TEST(DatasetCsvTest, ABodyReadInPiecesGivesWhatTheWholeGives) {
  std::string csv = "\xEF\xBB\xBF# logged\r\nt,u,y\r\n";
  for (int k = 0; k < 70000; ++k)  // past one block of a column (65 536 values)
    csv += std::to_string(k * 0.001) + "," + std::to_string(std::sin(k * 1e-3)) + ",-" +
           std::to_string(k) + (k % 3 ? "\n" : "\r\n");
  csv += "\n# end";  // no newline after the last line
  const DatasetParse whole = ParseDatasetCsv(csv, "log", 0);
  ASSERT_TRUE(whole.ok) << whole.error.message;
  ASSERT_EQ(whole.dataset.rows, 70000);
  for (size_t piece : {size_t{1}, size_t{2}, size_t{7}, size_t{4096}, size_t{1} << 20}) {
    CsvDatasetReader r("log", 0);
    for (size_t at = 0; at < csv.size(); at += piece)
      ASSERT_TRUE(r.Feed(std::string_view(csv).substr(at, piece))) << piece;
    const DatasetParse p = r.Finish();
    ASSERT_TRUE(p.ok) << p.error.message;
    EXPECT_EQ(p.dataset.columns, whole.dataset.columns);
    EXPECT_EQ(p.dataset.rows, whole.dataset.rows);
    EXPECT_EQ(p.dataset.dt, whole.dataset.dt);
    EXPECT_EQ(p.dataset.data, whole.dataset.data) << "pieces of " << piece;
  }
  // An error found in pieces names the same line and column, and stops the reading.
  std::string bad = csv.substr(0, 2000) + "\n0.5,x,1\n" + csv.substr(2000);
  const DatasetParse bad_whole = ParseDatasetCsv(bad, "", 0);
  ASSERT_FALSE(bad_whole.ok);
  CsvDatasetReader r("", 0);
  bool stopped = false;
  for (size_t at = 0; at < bad.size() && !stopped; at += 3)
    stopped = !r.Feed(std::string_view(bad).substr(at, 3));
  EXPECT_TRUE(stopped);
  const DatasetParse p = r.Finish();
  ASSERT_FALSE(p.ok);
  EXPECT_EQ(p.error.message, bad_whole.error.message);
  EXPECT_EQ(p.error.line, bad_whole.error.line);
  EXPECT_EQ(p.error.column, bad_whole.error.column);
}

// The array is sized from the first rows' bytes: rows that turn out shorter than those (more
// rows than estimated) and longer ones (fewer) give the same dataset as a reader told nothing.
TEST(DatasetCsvTest, RowsShorterOrLongerThanTheFirstOnesGiveTheSameDataset) {
  auto rows = [](int from, int to, bool padded) {
    std::string s;
    for (int k = from; k < to; ++k)
      s += std::to_string(k) + "," + (padded ? "000000000000000" : "") + std::to_string(k % 7) +
           "\n";
    return s;
  };
  const std::string long_first = "i,v\n" + rows(0, 2000, true) + rows(2000, 9000, false);
  const std::string short_first = "i,v\n" + rows(0, 2000, false) + rows(2000, 9000, true);
  for (const std::string& csv : {long_first, short_first}) {
    CsvDatasetReader unsized("", 0.01);
    ASSERT_TRUE(unsized.Feed(csv));
    const DatasetParse want = unsized.Finish();
    ASSERT_TRUE(want.ok) << want.error.message;
    ASSERT_EQ(want.dataset.rows, 9000);
    CsvDatasetReader sized("", 0.01, csv.size());
    for (size_t at = 0; at < csv.size(); at += 1000)
      ASSERT_TRUE(sized.Feed(std::string_view(csv).substr(at, 1000)));
    const DatasetParse got = sized.Finish();
    ASSERT_TRUE(got.ok) << got.error.message;
    EXPECT_EQ(got.dataset.rows, 9000);
    EXPECT_EQ(got.dataset.data, want.dataset.data);
    EXPECT_EQ(got.dataset.data[8999], 8999.0);           // the last i
    EXPECT_EQ(got.dataset.data[9000 + 8999], 8999 % 7);  // the last v
  }
}

// A line longer than kMaxLineBytes is refused when it gets there, naming its line, whatever
// the rest: a reader holds at most one line of the body.
TEST(DatasetCsvTest, ALineLongerThanTheLimitIsRefusedNamingIt) {
  CsvDatasetReader r("", 0.001);
  ASSERT_TRUE(r.Feed("u,y\n1,2\n"));
  const std::string spaces(64 * 1024, ' ');
  bool stopped = false;
  for (int i = 0; i < 20 && !stopped; ++i) stopped = !r.Feed(spaces);
  EXPECT_TRUE(stopped) << "refused before the line ends";
  const DatasetParse p = r.Finish();
  ASSERT_FALSE(p.ok);
  EXPECT_EQ(p.error.line, 3);
  EXPECT_NE(p.error.message.find("longer than 1048576 bytes"), std::string::npos)
      << p.error.message;
}

TEST(DatasetCsvTest, SmallJitterInTIsAccepted) {
  std::string csv = "t,u\n";
  for (int k = 0; k < 1000; ++k) csv += std::to_string(k * 0.001 + (k % 2 ? 2e-6 : -2e-6)) + ",0\n";
  EXPECT_TRUE(ParseDatasetCsv(csv, "", 0).ok);
}

TEST(DatasetJsonTest, BothFormsAndTheirErrors) {
  DatasetParse p = ParseDatasetJson(json{{"dt", 0.01}, {"u", {1, 2}}, {"y", {3, 4}}}, "");
  ASSERT_TRUE(p.ok) << p.error.message;
  EXPECT_EQ(p.dataset.columns, (std::vector<std::string>{"u", "y"}));
  p = ParseDatasetJson(json{{"name", "n"}, {"columns", {"t", "u"}}, {"data", {{0, 0.5}, {1, 2}}}},
                       "");
  ASSERT_TRUE(p.ok) << p.error.message;
  EXPECT_DOUBLE_EQ(p.dataset.dt, 0.5);
  EXPECT_EQ(p.dataset.name, "n");
  p = ParseDatasetJson(json{{"dt", 0.01}, {"u", {1, "x"}}}, "");
  EXPECT_EQ(p.error.field, "u[1]");
  p = ParseDatasetJson(json{{"columns", {"u"}}, {"data", {{1}}}, {"extra", 1}}, "");
  EXPECT_EQ(p.error.field, "extra");
  p = ParseDatasetJson(json{{"u", {1, 2}}}, "");
  EXPECT_EQ(p.error.field, "dt");
  EXPECT_FALSE(ParseDatasetJson(json::array(), "").ok);
}

// The streaming reader on `text`, fed in pieces of `piece` bytes (0: whole).
DatasetParse ReadJsonInPieces(const std::string& text, size_t piece, const std::string& name = "") {
  JsonDatasetReader r(name);
  if (piece == 0) {
    r.Feed(text);
  } else {
    for (size_t i = 0; i < text.size(); i += piece)
      if (!r.Feed(std::string_view(text).substr(i, piece))) break;
  }
  return r.Finish();
}

// Column name -> samples, whatever the column order.
std::map<std::string, std::vector<double>> ByColumn(const storage::Dataset& d) {
  std::map<std::string, std::vector<double>> m;
  for (size_t c = 0; c < d.columns.size(); ++c)
    m[d.columns[c]].assign(d.data.begin() + static_cast<std::ptrdiff_t>(c * d.rows),
                           d.data.begin() + static_cast<std::ptrdiff_t>((c + 1) * d.rows));
  return m;
}

TEST(DatasetJsonTest, TheStreamingReaderGivesWhatTheDocumentGivesInAnyPieces) {
  const std::vector<std::string> docs = {
      R"({"dt": 0.01, "u": [1, 2.5, -3e-2], "y": [3, 4, 5]})",
      "\xEF\xBB\xBF {\"name\":\"n \\u00e9\\ud83d\\ude00\\n\",\"columns\":[\"t\",\"u\"],"
      "\"data\":[[0,0.5,1.0],[1,2,3]],\"unit\":\"deg\"}",
      R"({"y": [1E+2, -0.0, 12345678901234567890123], "u": [0, 1e-400, 7], "dt": 2, "unit": "mm"})",
      "{\n  \"t\": [0, 0.001, 0.002],\n  \"u\": [1, 2, 3]\n}\n",
      R"({"dt": 1, "u": [1e-320, 4.9e-324, 2e-324, 1e-400, -1e-400, 2.2250738585072011e-308]})",
  };
  for (const std::string& text : docs) {
    auto doc = server::ParseJsonText(text, 16);
    ASSERT_TRUE(doc.ok()) << text;
    const DatasetParse want = ParseDatasetJson(*doc, "x");
    ASSERT_TRUE(want.ok) << want.error.message;
    for (size_t piece : {size_t{0}, size_t{1}, size_t{2}, size_t{3}, size_t{7}}) {
      const DatasetParse got = ReadJsonInPieces(text, piece, "x");
      ASSERT_TRUE(got.ok) << got.error.message << " (pieces of " << piece << ")";
      EXPECT_EQ(ByColumn(got.dataset), ByColumn(want.dataset)) << text;
      EXPECT_EQ(got.dataset.name, want.dataset.name);
      EXPECT_EQ(got.dataset.unit, want.dataset.unit);
      EXPECT_DOUBLE_EQ(got.dataset.dt, want.dataset.dt);
      EXPECT_EQ(got.dataset.rows, want.dataset.rows);
    }
  }
  // The document's column order is kept (the tree sorts its keys).
  EXPECT_EQ(ReadJsonInPieces(docs[0], 0).dataset.columns, (std::vector<std::string>{"u", "y"}));
  EXPECT_EQ(ReadJsonInPieces(docs[2], 0).dataset.columns, (std::vector<std::string>{"y", "u"}));
}

TEST(DatasetJsonTest, TheStreamingReaderNamesTheFieldOrThePlace) {
  struct Case {
    std::string text, field, code, message;
  };
  const std::vector<Case> cases = {
      {R"({"dt": 0.01, "u": [1, "x"]})", "u[1]", "invalid_dataset", "finite number"},
      {R"({"dt": 0.01, "u": [1, [2]]})", "u[1]", "invalid_dataset", "finite number"},
      {R"({"dt": 0.01, "u": [1, 1e999]})", "u[1]", "invalid_dataset", "finite number"},
      {R"({"columns": ["u"], "data": [[1, null]]})", "data[0][1]", "invalid_dataset", "finite"},
      {R"({"columns": ["u"], "data": [[1]], "extra": 1})", "extra", "invalid_dataset",
       "not a field"},
      {R"({"u": [1], "columns": ["u"], "data": [[1]]})", "u", "invalid_dataset", "not a field"},
      {R"({"columns": ["u", "b c"], "data": [[1], [2]]})", "columns[1]", "invalid_dataset",
       "letters"},
      {R"({"columns": [], "data": []})", "columns", "invalid_dataset", "1..64"},
      {R"({"data": {"u": 1}})", "data", "invalid_dataset", "array of columns"},
      {R"({"u": [1, 2]})", "dt", "invalid_dataset", "required"},
      {R"({"u": [1, 2], "dt": -1})", "dt", "invalid_dataset", "> 0"},
      {R"({"u": [1, 2], "dt": [1]})", "dt", "invalid_dataset", "> 0"},
      {R"({"u": [1, 2], "name": {"a": 1}})", "name", "invalid_dataset", "string"},
      {R"({"u": 5, "dt": 1})", "u", "invalid_dataset", "array of numbers"},
      {R"({"u": [1], "y": [1, 2], "dt": 1})", "y", "invalid_dataset", "samples"},
      {R"([1, 2])", "", "invalid_dataset", "must be an object"},
      {R"({"u": [1], "u": [2], "dt": 1})", "", "invalid_json", "duplicate key \"u\""},
      {"{\"dt\": 1,\n \"u\": [1 2]}", "", "invalid_json", "line 2, column 10"},
      {R"({"dt": 1, "u": [01]})", "", "invalid_json", "invalid number '01'"},
      {R"({"dt": 1, "u": [1,]})", "", "invalid_json", "unexpected ']'"},
      {R"({"dt": 1, "u": [1]} x)", "", "invalid_json", "after the end"},
      {R"({"dt": 1, "u": [1])", "", "invalid_json", "unexpected end of input"},
      {"{\"name\": \"a\x01\", \"u\": [1], \"dt\": 1}", "", "invalid_json", "control character"},
      {"{\"name\": \"\xC3\x28\", \"u\": [1], \"dt\": 1}", "", "invalid_json", "UTF-8"},
      {R"({"name": "\ud800", "u": [1], "dt": 1})", "", "invalid_json", "surrogate"},
      {R"({"dt": tru, "u": [1]})", "", "invalid_json", "invalid literal"},
      {"{\"name\": \"" + std::string(5000, 'a') + "\"}", "name", "invalid_dataset", "longer"},
      {"", "", "invalid_json", "end of input"},
  };
  for (const Case& c : cases)
    for (size_t piece : {size_t{0}, size_t{1}, size_t{5}}) {
      const DatasetParse p = ReadJsonInPieces(c.text, piece);
      EXPECT_FALSE(p.ok) << c.text;
      EXPECT_EQ(p.error.status, 400) << c.text;
      EXPECT_EQ(p.error.field, c.field) << c.text << ": " << p.error.message;
      EXPECT_EQ(p.error.code, c.code) << c.text << ": " << p.error.message;
      EXPECT_NE(p.error.message.find(c.message), std::string::npos)
          << c.text << ": " << p.error.message;
    }
}

TEST(DatasetJsonTest, TheStreamingReaderHoldsTheNumbersNotTheText) {
  // 200 000 samples in 2 columns, fed in 64 KiB pieces: nothing of the text is kept, and a
  // refusal stops the reading at once.
  std::string text = "{\"dt\": 0.001, \"u\": [";
  for (int k = 0; k < 200000; ++k) text += (k ? "," : "") + std::to_string(k * 1e-3);
  text += "], \"y\": [";
  for (int k = 0; k < 200000; ++k) text += (k ? "," : "") + std::to_string(-k * 1e-3);
  text += "]}";
  const DatasetParse p = ReadJsonInPieces(text, 65536);
  ASSERT_TRUE(p.ok) << p.error.message;
  EXPECT_EQ(p.dataset.rows, 200000);
  EXPECT_DOUBLE_EQ(p.dataset.data[199999], 199.999);
  EXPECT_DOUBLE_EQ(p.dataset.data[200000 + 199999], -199.999);
  JsonDatasetReader r("");
  EXPECT_TRUE(r.Feed("{\"dt\": 1, \"u\": [1, 2, "));
  EXPECT_FALSE(r.Feed("\"three\", 4, 5]}"));
  EXPECT_FALSE(r.Feed("6]}"));
  EXPECT_EQ(r.Finish().error.field, "u[2]");
}

}  // namespace
}  // namespace jointlab::api
