// The CSV dataset upload's reader (dataset_codecs.h), whole or in pieces.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <set>

#include "dataset_codecs.h"
#include "dataset_common.h"
#include "http_util.h"
#include "jointlab/time_grid.h"

namespace jointlab::api {
namespace {

using namespace dataset_detail;  // NOLINT: the readers' shared pieces

std::string_view Trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r'))
    s.remove_suffix(1);
  return s;
}

std::string Shown(std::string_view cell) {
  std::string s(cell.substr(0, 40));
  for (char& c : s)
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f) c = '?';
  return "\"" + s + (cell.size() > 40 ? "...\"" : "\"");
}

bool ParseNumber(std::string_view cell, double& v) {
  if (cell.empty()) return false;
  if (cell.front() == '+') cell.remove_prefix(1);
  const char* b = cell.data();
  const char* e = b + cell.size();
  const auto r = std::from_chars(b, e, v);
  return r.ec == std::errc() && r.ptr == e;
}

}  // namespace

namespace {

// Splits a CSV line at its commas into `cells` (trimmed), keeping at most `most` and counting
// the rest, so that a line of millions of commas costs nothing before it is refused. Returns
// the number of cells on the line.
size_t SplitCells(std::string_view text, size_t most, std::vector<std::string_view>& cells) {
  cells.clear();
  size_t b = 0;
  size_t more = 0;  // cells past `most`, counted but not kept
  for (;;) {
    const size_t comma = text.find(',', b);
    if (cells.size() < most)
      cells.push_back(Trim(
          text.substr(b, comma == std::string_view::npos ? std::string_view::npos : comma - b)));
    else
      ++more;
    if (comma == std::string_view::npos) break;
    b = comma + 1;
  }
  return cells.size() + more;
}

// The header row's column names into `columns` (and the t column's index into t_col); false
// with the error, naming the line and column, in `e`.
bool ParseCsvHeader(const std::vector<std::string_view>& cells, size_t n_cells, int line,
                    std::vector<std::string>& columns, long& t_col, ApiError& e) {
  if (n_cells > kMaxColumns) {
    e = DatasetError("the header has " + std::to_string(n_cells) + " columns; at most " +
                         std::to_string(kMaxColumns) + " are allowed",
                     line);
    return false;
  }
  std::set<std::string> seen;
  for (size_t c = 0; c < cells.size(); ++c) {
    std::string_view n = cells[c];
    if (n.size() >= 2 && n.front() == '"' && n.back() == '"') n = n.substr(1, n.size() - 2);
    const std::string s(n);
    if (!ValidColumnName(s)) {
      e = DatasetError("column name " + Shown(cells[c]) +
                           " must be 1..64 letters, digits, '_', '-' or '.' (the first "
                           "line is the header, e.g. t,u,y)",
                       line, static_cast<int>(c) + 1);
      return false;
    }
    if (!seen.insert(s).second) {
      e = DatasetError("column name \"" + s + "\" appears twice", line, static_cast<int>(c) + 1);
      return false;
    }
    if (s == "t") t_col = static_cast<long>(c);
    columns.push_back(s);
  }
  return true;
}

// One data row's numbers into `row` (one per column); false with the error in `e`.
bool ParseCsvRow(const std::vector<std::string_view>& cells, size_t n_cells, size_t columns,
                 int line, std::vector<double>& row, ApiError& e) {
  if (n_cells != columns) {
    e = DatasetError("has " + std::to_string(n_cells) + " values; the header has " +
                         std::to_string(columns) + " columns",
                     line);
    return false;
  }
  row.resize(columns);
  for (size_t c = 0; c < cells.size(); ++c) {
    double v = 0;
    if (!ParseNumber(cells[c], v)) {
      e = DatasetError(cells[c].empty() ? std::string("is empty; a number is needed")
                                        : Shown(cells[c]) + " is not a number",
                       line, static_cast<int>(c) + 1);
      return false;
    }
    if (!std::isfinite(v)) {
      e = DatasetError(Shown(cells[c]) + " is not a finite number", line, static_cast<int>(c) + 1);
      return false;
    }
    row[c] = v;
  }
  return true;
}

// The time step of a CSV from its t column (its mean spacing, or the given dt), every t within
// 1% of its grid; `row_lines` are the rows' CSV lines. False with the error in `e`.
bool CsvTimeStep(const double* t, size_t rows, long t_col, const std::vector<int>& row_lines,
                 double& dt, ApiError& e) {
  if (dt <= 0 && rows >= 2) dt = MeanTimeStep(t, rows);
  if (rows >= 2 && !(dt > 0)) {
    e = DatasetError("t must increase from one row to the next", row_lines[1],
                     static_cast<int>(t_col) + 1);
    return false;
  }
  size_t bad = 0;
  if (dt > 0 && !OnUniformTimeGrid(t, rows, dt, bad)) {
    char msg[160];
    std::snprintf(msg, sizeof msg,
                  "t = %.10g breaks the uniform spacing of %.10g s (expected %.10g)", t[bad], dt,
                  t[0] + static_cast<double>(bad) * dt);
    e = DatasetError(msg, row_lines[bad], static_cast<int>(t_col) + 1);
    return false;
  }
  return true;
}

}  // namespace

CsvDatasetReader::CsvDatasetReader(std::string name, double dt, size_t body_bytes)
    : name_(std::move(name)), dt_(dt), body_bytes_(body_bytes) {}

bool CsvDatasetReader::Failed(ApiError e) {
  failed_ = true;
  error_ = std::move(e);
  carry_.clear();
  carry_.shrink_to_fit();
  std::vector<double>().swap(data_);
  std::vector<double>().swap(first_);
  overflow_.clear();
  return false;
}

bool CsvDatasetReader::Feed(std::string_view bytes) {
  if (failed_) return false;
  if (!bom_checked_) {
    // A UTF-8 byte order mark (a spreadsheet's export) before the header, perhaps split over
    // pieces: the first bytes wait in carry_ until they tell.
    static constexpr std::string_view kBom = "\xEF\xBB\xBF";
    const size_t take = std::min(kBom.size() - carry_.size(), bytes.size());
    carry_.append(bytes.substr(0, take));
    bytes.remove_prefix(take);
    if (carry_.size() < kBom.size() && kBom.compare(0, carry_.size(), carry_) == 0) return true;
    bom_checked_ = true;
    std::string head;
    head.swap(carry_);
    if (head == kBom) head.clear();
    if (!Consume(head)) return false;
  }
  return Consume(bytes);
}

bool CsvDatasetReader::Consume(std::string_view bytes) {
  while (!bytes.empty()) {
    const size_t nl = bytes.find('\n');
    const size_t more = nl == std::string_view::npos ? bytes.size() : nl;
    if (carry_.size() + more > kMaxLineBytes)
      return Failed(DatasetError("is longer than " + std::to_string(kMaxLineBytes) +
                                     " bytes; a line holds one row of at most 64 numbers",
                                 line_ + 1));
    if (nl == std::string_view::npos) {
      carry_.append(bytes);
      return true;
    }
    bool ok;
    consumed_ += carry_.size() + nl + 1;
    if (carry_.empty()) {
      ok = Line(bytes.substr(0, nl));
    } else {
      carry_.append(bytes.substr(0, nl));
      ok = Line(carry_);
      carry_.clear();
    }
    if (!ok) return false;
    bytes.remove_prefix(nl + 1);
  }
  return true;
}

bool CsvDatasetReader::Line(std::string_view text) {
  ++line_;
  if (!text.empty() && text.back() == '\r') text.remove_suffix(1);
  const std::string_view trimmed = Trim(text);
  if (trimmed.empty() || trimmed.front() == '#') return true;
  ApiError e;
  // At most one cell past what the line may have (the header: kMaxColumns; a row: the
  // header's count).
  const size_t n_cells =
      SplitCells(text, (have_header_ ? columns_.size() : kMaxColumns) + 1, cells_);
  if (!have_header_) {
    if (!ParseCsvHeader(cells_, n_cells, line_, columns_, t_col_, e)) return Failed(e);
    overflow_.resize(columns_.size());
    header_bytes_ = consumed_;
    have_header_ = true;
    return true;
  }
  if (!ParseCsvRow(cells_, n_cells, columns_.size(), line_, row_, e)) return Failed(e);
  const size_t nc = columns_.size();
  if (cap_ == 0)
    first_.insert(first_.end(), row_.begin(), row_.end());
  else if (rows_ < cap_)
    for (size_t c = 0; c < nc; ++c) data_[c * cap_ + rows_] = row_[c];
  else
    for (size_t c = 0; c < nc; ++c) overflow_[c].push_back(row_[c]);
  ++rows_;
  if (t_col_ >= 0) row_lines_.push_back(line_);
  if (cap_ == 0 && rows_ == kSampleRows && body_bytes_ > 0) Size(Estimate());
  return true;
}

size_t CsvDatasetReader::Estimate() const {
  const size_t nc = columns_.size();
  // Rows still to come at the sampled rows' mean size, 15 % spare; never more values than the
  // body has bytes (a value takes at least two: a digit and a separator).
  const size_t sampled = std::max<size_t>(1, consumed_ - header_bytes_);
  const size_t left = body_bytes_ > consumed_ ? body_bytes_ - consumed_ : 0;
  const double per_row = static_cast<double>(sampled) / static_cast<double>(rows_);
  size_t est = rows_ + static_cast<size_t>(1.15 * static_cast<double>(left) / per_row) + 16;
  est = std::min(est, std::max(rows_, body_bytes_ / (2 * nc) + 1));
  return std::max(est, rows_);
}

void CsvDatasetReader::Size(size_t cap) {
  const size_t nc = columns_.size();
  cap_ = cap;
  data_.assign(nc * cap_, 0.0);
  for (size_t r = 0; r < rows_; ++r)
    for (size_t c = 0; c < nc; ++c) data_[c * cap_ + r] = first_[r * nc + c];
  std::vector<double>().swap(first_);
}

DatasetParse CsvDatasetReader::Finish() {
  if (!failed_ && !bom_checked_) {  // fewer than three bytes in all
    bom_checked_ = true;
    std::string head;
    head.swap(carry_);
    Consume(head);
  }
  if (!failed_ && !carry_.empty()) {
    std::string last;
    last.swap(carry_);
    consumed_ += last.size();
    Line(last);  // the last line, without a newline
  }
  if (failed_) return Fail(error_);
  if (!have_header_)
    return Fail(DatasetError("the CSV is empty; it needs a header row such as t,u,y"));
  if (rows_ == 0) return Fail(DatasetError("the CSV has a header but no rows of data"));
  const size_t nc = columns_.size();
  if (cap_ == 0) Size(rows_);  // fewer rows than the sample, or no size given: what was read
  if (rows_ <= cap_) {
    // Each column moves down to its place (rows_ apart); the spare tail stays capacity.
    for (size_t c = 1; c < nc; ++c)
      std::memmove(data_.data() + c * rows_, data_.data() + c * cap_, rows_ * sizeof(double));
    data_.resize(nc * rows_);
  } else {
    // The estimate was short: one larger array, each column from the back up, then its rows
    // past the estimate.
    data_.resize(nc * rows_);
    for (size_t c = nc; c-- > 0;) {
      std::memmove(data_.data() + c * rows_, data_.data() + c * cap_, cap_ * sizeof(double));
      std::copy(overflow_[c].begin(), overflow_[c].end(),
                data_.begin() + static_cast<long>(c * rows_ + cap_));
      std::vector<double>().swap(overflow_[c]);
    }
  }
  DatasetParse p;
  p.dataset.name = name_;
  p.dataset.columns = columns_;
  p.dataset.rows = static_cast<int64_t>(rows_);
  p.dataset.data = std::move(data_);
  double dt = dt_;
  ApiError e;
  if (t_col_ >= 0 && !CsvTimeStep(p.dataset.data.data() + static_cast<size_t>(t_col_) * rows_,
                                  rows_, t_col_, row_lines_, dt, e))
    return Fail(e);
  if (dt <= 0)
    return Fail(DatasetError(t_col_ >= 0
                                 ? "one row of t cannot give the time step; pass ?dt=SECONDS"
                                 : "the CSV has no t column; pass the time step as ?dt=SECONDS",
                             0, 0, "dt"));
  p.dataset.dt = dt;
  p.ok = true;
  return p;
}

DatasetParse ParseDatasetCsv(std::string_view body, const std::string& name, double dt) {
  CsvDatasetReader reader(name, dt, body.size());
  reader.Feed(body);
  return reader.Finish();
}

}  // namespace jointlab::api
