// The readers of dataset uploads: a CSV (t,u,y and more columns) or a JSON document, whole or
// fed in pieces as the body arrives; errors name the line and column, or the field.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "errors.h"
#include "jointlab/storage/records.h"

namespace jointlab::api {

/// The outcome of parsing a dataset upload.
struct DatasetParse {
  bool ok = false;
  storage::Dataset dataset;
  ApiError error;  ///< when !ok: 400 invalid_dataset naming the line and column, or the field
};

/// Parses a CSV upload: a header row of column names, then one row of numbers per sample.
/// Blank lines and lines starting with '#' are skipped. The time step is `dt` when > 0, else
/// the spacing of the `t` column, whose uniformity is checked (to 1% of dt) in both cases.
/// The same as ParseDatasetCsv, for a body that arrives in pieces: Feed() each piece in order,
/// then Finish(). It holds one incomplete line (at most kMaxLineBytes) and the numbers read so
/// far, never the body. Given the body's size, the numbers go straight into the dataset's
/// column-major array, sized from the first rows' bytes per row (15 % spare, given back when
/// the estimate was short by moving into a larger one once), so that the parse costs about the
/// dataset's own size in memory rather than twice it.
class CsvDatasetReader {
 public:
  /// A line may be at most this long (a row of 64 numbers in any notation fits many times).
  static constexpr size_t kMaxLineBytes = size_t{1} << 20;
  /// `body_bytes`: the whole body's size if known (Content-Length), else 0.
  CsvDatasetReader(std::string name, double dt, size_t body_bytes = 0);
  /// The next bytes of the body. False once the CSV is refused; Finish() then says why.
  bool Feed(std::string_view bytes);
  /// The dataset, or the first error (with its line and column).
  DatasetParse Finish();

 private:
  static constexpr size_t kSampleRows = 1024;  // rows read before the array is sized
  bool Consume(std::string_view bytes);        // lines of the body after its byte order mark
  bool Line(std::string_view text);            // one complete line (without its newline)
  bool Failed(ApiError e);
  std::string name_;
  double dt_;
  std::string carry_;  // the start of a line whose newline has not arrived yet
  int line_ = 0;
  bool bom_checked_ = false;
  bool have_header_ = false;
  bool failed_ = false;
  ApiError error_;
  long t_col_ = -1;
  size_t rows_ = 0;
  std::vector<std::string> columns_;
  size_t Estimate() const;  // rows per column to size data_ for, from the rows so far
  void Size(size_t cap);    // sizes data_ for `cap` rows and moves the rows so far in
  size_t body_bytes_;
  size_t consumed_ = 0;        // body bytes of the lines read so far
  size_t header_bytes_ = 0;    // ... up to the header's end
  size_t cap_ = 0;             // rows data_ has room for per column (0: not sized yet)
  std::vector<double> data_;   // column-major, cap_ rows per column
  std::vector<double> first_;  // row-major rows before data_ is sized
  std::vector<std::vector<double>> overflow_;  // per column, rows past cap_
  std::vector<int> row_lines_;  // the CSV line of each row (with a t column, for messages)
  std::vector<std::string_view> cells_;
  std::vector<double> row_;
};

DatasetParse ParseDatasetCsv(std::string_view body, const std::string& name, double dt);

/// The same documents as ParseDatasetJson, for a body that arrives in pieces: Feed() each piece
/// in order, then Finish(). It holds the numbers read so far, one token (a string is refused past
/// kMaxStringBytes) and the open containers (at most three deep in a dataset), never the body or
/// a document tree. Columns keep the document's order; a syntax error names its line and column
/// (400 invalid_json), a duplicate key is refused as ParseJsonText refuses it.
class JsonDatasetReader {
 public:
  static constexpr size_t kMaxStringBytes = 4096;  ///< a key or a string value
  explicit JsonDatasetReader(std::string name);
  /// The next bytes of the body. False once the document is refused; Finish() then says why.
  bool Feed(std::string_view bytes);
  /// The dataset, or the first error.
  DatasetParse Finish();

 private:
  enum class Lex { kSpace, kString, kNumber, kLiteral };
  enum class Expect { kValue, kValueOrEnd, kKeyOrEnd, kKey, kColon, kCommaOrEnd, kNothing };
  struct Open {
    bool object = false;
    size_t index = 0;  // elements completed so far (arrays)
  };
  bool Byte(char c);                        // the lexer
  bool StringDone();                        // a key or a string value is complete
  bool ScalarDone(Lex kind);                // a number or a literal is complete
  bool Structural(char c);                  // { } [ ] : ,
  bool BeginValue(char c);                  // may a value starting with c stand here?
  bool ValueDone(const nlohmann::json& v);  // a scalar value is complete
  bool AfterValue();
  bool SetKey(std::string key);  // a key of the top-level object
  bool Syntax(const std::string& what);
  bool Refuse(ApiError e);
  std::string Path() const;  // the field of the value being read, as ParseDatasetJson names it
  std::string name_;
  bool failed_ = false;
  ApiError error_;
  int line_ = 1, column_ = 0;
  bool bom_checked_ = false;
  std::string pending_;  // the first bytes, until a byte order mark is ruled out
  Lex lex_ = Lex::kSpace;
  Expect expect_ = Expect::kValue;
  std::string token_;
  bool escape_ = false;
  bool reading_key_ = false;
  int unicode_left_ = 0;  // hex digits of a \u escape still to come
  uint32_t unicode_ = 0, high_surrogate_ = 0;
  std::vector<Open> open_;
  std::string key_;  // the top-level key whose value is being read
  std::vector<std::string> top_keys_;
  bool done_ = false;  // the top-level object has closed
  // The dataset so far.
  std::string unit_name_ = "rad";
  double dt_ = 0;
  bool tabular_ = false;          // {"columns", "data"}
  std::string first_column_key_;  // the first column given under its own key
  std::vector<std::string> columns_;
  std::vector<std::vector<double>> cols_;
};

/// Parses a JSON upload, either {"name", "dt", "columns": [...], "data": [[col0], ...]} or
/// {"name", "dt", "u": [...], "y": [...], ...} (every other key a column). `dt` may be left
/// out when a `t` column gives it.
DatasetParse ParseDatasetJson(const nlohmann::json& doc, const std::string& name);

}  // namespace jointlab::api
