// The JSON dataset upload's readers (dataset_codecs.h): a parsed document, or a stream of bytes.
#include <algorithm>
#include <charconv>
#include <cmath>
#include <set>

#include "dataset_codecs.h"
#include "dataset_common.h"
#include "http_util.h"
#include "jointlab/time_grid.h"
#include "spec.h"

namespace jointlab::api {

using nlohmann::json;
using namespace dataset_detail;  // NOLINT: the readers' shared pieces

namespace {

// A JSON dataset upload being read.
struct JsonDataset {
  std::string name;
  std::string unit_name = "rad";
  double dt = 0;  // s; 0 = from the t column
  std::vector<std::string> columns;
  std::vector<std::vector<double>> cols;
  bool tabular = false;  // {"columns", "data"} rather than one key per column
};

// Sets the error and returns false.
bool Bad(ApiError& e, ApiError v) {
  e = std::move(v);
  return false;
}

// An array of finite numbers into `out`; an error (status 0 when fine) naming the element.
ApiError JsonNumbers(const json& arr, const std::string& field, std::vector<double>& out) {
  if (!arr.is_array()) return DatasetError("must be an array of numbers", 0, 0, field);
  out.reserve(arr.size());
  for (size_t i = 0; i < arr.size(); ++i) {
    const json& v = arr[i];
    if (!v.is_number() || !std::isfinite(v.get<double>()))
      return DatasetError("must be a finite number", 0, 0, field + "[" + std::to_string(i) + "]");
    out.push_back(v.get<double>());
  }
  return ApiError{0, "", "", "", 0, 0, false};
}

// One top-level field of the upload; false with the error, naming the field, in `e`.
bool ReadJsonDatasetField(const std::string& k, const json& v, JsonDataset& d, ApiError& e) {
  if (k == "unit") {
    server::Unit unit;
    if (!v.is_string() || !server::ParseUnit(v.get<std::string>(), unit))
      return Bad(e, DatasetError("must be one of \"rad\", \"deg\", \"m\", \"mm\"", 0, 0, "unit"));
    d.unit_name = v.get<std::string>();
  } else if (k == "name") {
    if (!v.is_string() || v.get<std::string>().size() > 200)
      return Bad(e, DatasetError("must be a string of at most 200 characters", 0, 0, "name"));
    d.name = v.get<std::string>();
  } else if (k == "dt") {
    if (!v.is_number() || !(v.get<double>() > 0) || !std::isfinite(v.get<double>()))
      return Bad(e, DatasetError("must be a finite number > 0 (seconds)", 0, 0, "dt"));
    d.dt = v.get<double>();
  } else if (d.tabular && k == "columns") {
    if (!v.is_array() || v.empty() || v.size() > kMaxColumns)
      return Bad(e, DatasetError("must be an array of 1..64 column names", 0, 0, "columns"));
    for (size_t i = 0; i < v.size(); ++i) {
      const json& c = v[i];
      if (!c.is_string() || !ValidColumnName(c.get<std::string>()))
        return Bad(e, DatasetError("must be 1..64 letters, digits, '_', '-' or '.'", 0, 0,
                                   "columns[" + std::to_string(i) + "]"));
      d.columns.push_back(c.get<std::string>());
    }
  } else if (d.tabular && k == "data") {
    if (!v.is_array())
      return Bad(e, DatasetError("must be an array of columns (arrays of numbers)", 0, 0, "data"));
    d.cols.resize(v.size());
    for (size_t c = 0; c < v.size(); ++c) {
      e = JsonNumbers(v[c], "data[" + std::to_string(c) + "]", d.cols[c]);
      if (e.status) return false;
    }
  } else if (d.tabular) {
    return Bad(
        e, DatasetError("is not a field of a dataset (name, unit, dt, columns, data)", 0, 0, k));
  } else {
    if (!ValidColumnName(k))
      return Bad(e, DatasetError("is neither name, unit, dt nor a valid column name", 0, 0, k));
    if (d.columns.size() >= kMaxColumns)
      return Bad(e, DatasetError("too many columns (at most 64)", 0, 0, k));
    d.columns.push_back(k);
    d.cols.emplace_back();
    e = JsonNumbers(v, k, d.cols.back());
    if (e.status) return false;
  }
  return true;
}

// The upload's shape: named columns of equal length, and a time step (given, or from a uniform
// t column). False with the error in `e`.
bool CheckJsonDataset(JsonDataset& d, ApiError& e) {
  if (d.columns.empty())
    return Bad(e,
               DatasetError("has no columns (give u and y, or columns and data)", 0, 0, "columns"));
  if (d.cols.size() != d.columns.size())
    return Bad(e, DatasetError("has " + std::to_string(d.cols.size()) + " columns of data for " +
                                   std::to_string(d.columns.size()) + " names",
                               0, 0, "data"));
  std::set<std::string> seen(d.columns.begin(), d.columns.end());
  if (seen.size() != d.columns.size())
    return Bad(e, DatasetError("has a column name twice", 0, 0, "columns"));
  const size_t rows = d.cols[0].size();
  if (rows == 0)
    return Bad(e, DatasetError("has no samples", 0, 0, d.tabular ? "data[0]" : d.columns[0]));
  for (size_t c = 1; c < d.cols.size(); ++c)
    if (d.cols[c].size() != rows)
      return Bad(e,
                 DatasetError("has " + std::to_string(d.cols[c].size()) +
                                  " samples; the first column has " + std::to_string(rows),
                              0, 0, d.tabular ? "data[" + std::to_string(c) + "]" : d.columns[c]));
  const auto t_it = std::find(d.columns.begin(), d.columns.end(), "t");
  if (t_it == d.columns.end()) {
    if (d.dt <= 0)
      return Bad(e, DatasetError("is required (seconds) when there is no t column", 0, 0, "dt"));
    return true;
  }
  const std::vector<double>& t = d.cols[static_cast<size_t>(t_it - d.columns.begin())];
  if (d.dt <= 0) {
    if (rows < 2)
      return Bad(e, DatasetError("is required with fewer than two samples", 0, 0, "dt"));
    // The mean spacing: a logger's single-precision stamps jitter about their grid.
    d.dt = MeanTimeStep(t);
  }
  size_t bad = 0;
  if (!(d.dt > 0) || !OnUniformTimeGrid(t, d.dt, bad))
    return Bad(e, DatasetError(
                      "breaks the uniform spacing of t (dt = " + std::to_string(d.dt) + " s)", 0, 0,
                      (d.tabular ? "data[" + std::to_string(t_it - d.columns.begin()) + "]"
                                 : std::string("t")) +
                          "[" + std::to_string(bad) + "]"));
  return true;
}

}  // namespace

DatasetParse ParseDatasetJson(const json& doc, const std::string& name_in) {
  if (!doc.is_object()) return Fail(DatasetError("a JSON dataset must be an object", 0, 0, ""));
  JsonDataset d;
  d.name = name_in;
  d.tabular = doc.contains("columns") || doc.contains("data");
  ApiError e;
  for (auto it = doc.begin(); it != doc.end(); ++it)
    if (!ReadJsonDatasetField(it.key(), *it, d, e)) return Fail(e);
  if (!CheckJsonDataset(d, e)) return Fail(e);
  DatasetParse p = Done(d.name, d.dt, std::move(d.columns), std::move(d.cols));
  p.dataset.unit = d.unit_name;
  return p;
}

// ---- JsonDatasetReader --------------------------------------------------------------------

namespace {

bool ValidUtf8(std::string_view s) {
  size_t i = 0;
  while (i < s.size()) {
    const auto c = static_cast<unsigned char>(s[i]);
    if (c < 0x80) {
      ++i;
      continue;
    }
    int n = 0;
    uint32_t cp = 0;
    if ((c & 0xe0) == 0xc0) {
      n = 1;
      cp = c & 0x1f;
    } else if ((c & 0xf0) == 0xe0) {
      n = 2;
      cp = c & 0x0f;
    } else if ((c & 0xf8) == 0xf0) {
      n = 3;
      cp = c & 0x07;
    } else {
      return false;
    }
    if (i + static_cast<size_t>(n) >= s.size()) return false;
    for (int k = 1; k <= n; ++k) {
      const auto d = static_cast<unsigned char>(s[i + static_cast<size_t>(k)]);
      if ((d & 0xc0) != 0x80) return false;
      cp = (cp << 6) | (d & 0x3f);
    }
    static constexpr uint32_t kMin[4] = {0, 0x80, 0x800, 0x10000};
    if (cp < kMin[n] || cp > 0x10ffff || (cp >= 0xd800 && cp <= 0xdfff)) return false;
    i += static_cast<size_t>(n) + 1;
  }
  return true;
}

void AppendUtf8(uint32_t cp, std::string& out) {
  if (cp < 0x80) {
    out += static_cast<char>(cp);
  } else if (cp < 0x800) {
    out += static_cast<char>(0xc0 | (cp >> 6));
    out += static_cast<char>(0x80 | (cp & 0x3f));
  } else if (cp < 0x10000) {
    out += static_cast<char>(0xe0 | (cp >> 12));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3f));
    out += static_cast<char>(0x80 | (cp & 0x3f));
  } else {
    out += static_cast<char>(0xf0 | (cp >> 18));
    out += static_cast<char>(0x80 | ((cp >> 12) & 0x3f));
    out += static_cast<char>(0x80 | ((cp >> 6) & 0x3f));
    out += static_cast<char>(0x80 | (cp & 0x3f));
  }
}

// A JSON number token (RFC 8259's grammar) as a double; `finite` false past the double range
// (a value below it is 0). False when the token is not a JSON number.
bool JsonNumberToken(const std::string& t, double& v, bool& finite) {
  size_t i = 0;
  const bool neg = i < t.size() && t[i] == '-';
  if (neg) ++i;
  const size_t int_from = i;
  if (i >= t.size()) return false;
  if (t[i] == '0') {
    ++i;
  } else if (t[i] >= '1' && t[i] <= '9') {
    while (i < t.size() && t[i] >= '0' && t[i] <= '9') ++i;
  } else {
    return false;
  }
  const size_t int_digits = i - int_from;
  size_t frac_zeros = 0;
  bool frac_nonzero = false;
  if (i < t.size() && t[i] == '.') {
    ++i;
    const size_t from = i;
    while (i < t.size() && t[i] >= '0' && t[i] <= '9') {
      if (t[i] != '0') frac_nonzero = true;
      if (!frac_nonzero) ++frac_zeros;
      ++i;
    }
    if (i == from) return false;
  }
  long exp10 = 0;
  if (i < t.size() && (t[i] == 'e' || t[i] == 'E')) {
    ++i;
    bool eneg = false;
    if (i < t.size() && (t[i] == '+' || t[i] == '-')) eneg = t[i++] == '-';
    const size_t from = i;
    while (i < t.size() && t[i] >= '0' && t[i] <= '9') {
      if (exp10 < 100000) exp10 = exp10 * 10 + (t[i] - '0');
      ++i;
    }
    if (i == from) return false;
    if (eneg) exp10 = -exp10;
  }
  if (i != t.size()) return false;
  finite = true;
  const auto r = std::from_chars(t.data() + (neg ? 1 : 0), t.data() + t.size(), v);
  if (r.ec == std::errc::result_out_of_range) {
    // Its decimal magnitude says which way it left the range.
    const bool zero_int = t[int_from] == '0';
    const long magnitude =
        exp10 + (zero_int ? -static_cast<long>(frac_zeros) - 1 : static_cast<long>(int_digits) - 1);
    finite = magnitude < 0;
    v = finite ? 0.0 : std::numeric_limits<double>::infinity();
  } else if (r.ec != std::errc() || r.ptr != t.data() + t.size()) {
    return false;
  }
  if (neg) v = -v;
  return true;
}

}  // namespace

JsonDatasetReader::JsonDatasetReader(std::string name) : name_(std::move(name)) {}

bool JsonDatasetReader::Refuse(ApiError e) {
  if (!failed_) {
    failed_ = true;
    error_ = std::move(e);
  }
  return false;
}

bool JsonDatasetReader::Syntax(const std::string& what) {
  ApiError e;
  e.status = 400;
  e.code = codes::kInvalidJson;
  e.message = "malformed JSON at line " + std::to_string(line_) + ", column " +
              std::to_string(std::max(column_, 1)) + ": " + what;
  return Refuse(std::move(e));
}

std::string JsonDatasetReader::Path() const {
  if (open_.size() <= 1) return key_;
  std::string p = key_ + "[" + std::to_string(open_[1].index) + "]";
  if (open_.size() >= 3) p += "[" + std::to_string(open_[2].index) + "]";
  return p;
}

bool JsonDatasetReader::Feed(std::string_view bytes) {
  if (failed_) return false;
  if (!bom_checked_) {
    const size_t take = std::min(bytes.size(), 3 - pending_.size());
    pending_.append(bytes.substr(0, take));
    bytes.remove_prefix(take);
    if (pending_.size() < 3) return true;
    bom_checked_ = true;
    if (pending_ != "\xEF\xBB\xBF")
      for (char c : pending_)
        if (!Byte(c)) return false;
  }
  for (char c : bytes)
    if (!Byte(c)) return false;
  return true;
}

namespace {
char Printable(char c) {
  return static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f ? '?' : c;
}
}  // namespace

bool JsonDatasetReader::Byte(char c) {
  if (c == '\n') {
    ++line_;
    column_ = 0;
  } else {
    ++column_;
  }
  if (lex_ == Lex::kString) {
    constexpr const char* kLone = "a \\u escape's high surrogate without its low one";
    if (unicode_left_ > 0) {
      const int h = HexValue(c);
      if (h < 0) return Syntax("invalid \\u escape in a string");
      unicode_ = (unicode_ << 4) | static_cast<uint32_t>(h);
      if (--unicode_left_ > 0) return true;
      if (unicode_ >= 0xd800 && unicode_ <= 0xdbff) {
        if (high_surrogate_) return Syntax(kLone);
        high_surrogate_ = unicode_;
        return true;
      }
      if (unicode_ >= 0xdc00 && unicode_ <= 0xdfff) {
        if (!high_surrogate_) return Syntax("a \\u escape's low surrogate without its high one");
        AppendUtf8(0x10000 + ((high_surrogate_ - 0xd800) << 10) + (unicode_ - 0xdc00), token_);
        high_surrogate_ = 0;
      } else {
        if (high_surrogate_) return Syntax(kLone);
        AppendUtf8(unicode_, token_);
      }
    } else if (escape_) {
      escape_ = false;
      if (high_surrogate_ && c != 'u') return Syntax(kLone);
      switch (c) {
        case '"':
        case '\\':
        case '/':
          token_ += c;
          break;
        case 'b':
          token_ += '\b';
          break;
        case 'f':
          token_ += '\f';
          break;
        case 'n':
          token_ += '\n';
          break;
        case 'r':
          token_ += '\r';
          break;
        case 't':
          token_ += '\t';
          break;
        case 'u':
          unicode_left_ = 4;
          unicode_ = 0;
          break;
        default:
          return Syntax(std::string("invalid escape '\\") + Printable(c) + "' in a string");
      }
    } else if (c == '\\') {
      escape_ = true;
    } else if (high_surrogate_) {
      return Syntax(kLone);
    } else if (c == '"') {
      lex_ = Lex::kSpace;
      if (!ValidUtf8(token_)) return Syntax("invalid UTF-8 in a string");
      return StringDone();
    } else if (static_cast<unsigned char>(c) < 0x20) {
      return Syntax("a control character in a string (escape it)");
    } else {
      token_ += c;
    }
    if (token_.size() > kMaxStringBytes)
      return Refuse(
          DatasetError("has a string longer than " + std::to_string(kMaxStringBytes) + " bytes", 0,
                       0, reading_key_ ? std::string() : Path()));
    return true;
  }
  if (lex_ == Lex::kNumber) {
    if ((c >= '0' && c <= '9') || c == '.' || c == 'e' || c == 'E' || c == '+' || c == '-') {
      token_ += c;
      if (token_.size() > 400) return Syntax("a number longer than 400 characters");
      return true;
    }
    lex_ = Lex::kSpace;
    if (!ScalarDone(Lex::kNumber)) return false;
  } else if (lex_ == Lex::kLiteral) {
    if (c >= 'a' && c <= 'z') {
      token_ += c;
      if (token_.size() > 5) return Syntax("invalid literal '" + token_.substr(0, 5) + "...'");
      return true;
    }
    lex_ = Lex::kSpace;
    if (!ScalarDone(Lex::kLiteral)) return false;
  }
  if (c == ' ' || c == '\t' || c == '\n' || c == '\r') return true;
  if (c == '{' || c == '}' || c == '[' || c == ']' || c == ':' || c == ',') return Structural(c);
  if (expect_ == Expect::kNothing) return Syntax("content after the end of the document");
  if (c == '"' && (expect_ == Expect::kKey || expect_ == Expect::kKeyOrEnd)) {
    reading_key_ = true;
    lex_ = Lex::kString;
    token_.clear();
    return true;
  }
  const bool value = expect_ == Expect::kValue || expect_ == Expect::kValueOrEnd;
  const bool starts = c == '"' || c == '-' || (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z');
  if (!value || !starts) return Syntax(std::string("unexpected '") + Printable(c) + "'");
  if (!BeginValue(c)) return false;
  reading_key_ = false;
  token_.clear();
  if (c == '"') {
    lex_ = Lex::kString;
  } else {
    lex_ = c >= 'a' && c <= 'z' ? Lex::kLiteral : Lex::kNumber;
    token_ += c;
  }
  return true;
}

bool JsonDatasetReader::Structural(char c) {
  switch (c) {
    case '{':
    case '[':
      if (expect_ != Expect::kValue && expect_ != Expect::kValueOrEnd)
        return Syntax(std::string("unexpected '") + c + "'");
      if (!BeginValue(c)) return false;
      open_.push_back({c == '{', 0});
      expect_ = c == '{' ? Expect::kKeyOrEnd : Expect::kValueOrEnd;
      return true;
    case '}':
    case ']': {
      const bool object = c == '}';
      const bool ok = !open_.empty() && open_.back().object == object &&
                      (expect_ == Expect::kCommaOrEnd ||
                       expect_ == (object ? Expect::kKeyOrEnd : Expect::kValueOrEnd));
      if (!ok) return Syntax(std::string("unexpected '") + c + "'");
      if (!object && open_.size() == 2 && key_ == "columns" && columns_.empty())
        return Refuse(DatasetError("must be an array of 1..64 column names", 0, 0, "columns"));
      open_.pop_back();
      return AfterValue();
    }
    case ':':
      if (expect_ != Expect::kColon) return Syntax("unexpected ':'");
      expect_ = Expect::kValue;
      return true;
    default:  // ','
      if (expect_ != Expect::kCommaOrEnd) return Syntax("unexpected ','");
      expect_ = open_.back().object ? Expect::kKey : Expect::kValue;
      return true;
  }
}

bool JsonDatasetReader::AfterValue() {
  if (open_.empty()) {
    expect_ = Expect::kNothing;
    done_ = true;
    return true;
  }
  ++open_.back().index;
  expect_ = Expect::kCommaOrEnd;
  return true;
}

// A value starts with `c` here: is it one a dataset has at this place?
bool JsonDatasetReader::BeginValue(char c) {
  const bool container = c == '{' || c == '[';
  const bool array = c == '[';
  const bool number = c == '-' || (c >= '0' && c <= '9');
  const size_t depth = open_.size();
  if (depth == 0) {
    if (c != '{') return Refuse(DatasetError("a JSON dataset must be an object", 0, 0, ""));
    return true;
  }
  if (depth == 1) {
    const std::string& k = key_;
    if (k == "name" || k == "unit" || k == "dt") {
      if (!container) return true;
      JsonDataset d;
      ApiError e;
      ReadJsonDatasetField(k, array ? json::array() : json::object(), d, e);
      return Refuse(e);
    }
    if (k == "columns" && tabular_) {
      if (!array)
        return Refuse(DatasetError("must be an array of 1..64 column names", 0, 0, "columns"));
      return true;
    }
    if (k == "data" && tabular_) {
      if (!array)
        return Refuse(
            DatasetError("must be an array of columns (arrays of numbers)", 0, 0, "data"));
      return true;
    }
    if (!array) return Refuse(DatasetError("must be an array of numbers", 0, 0, k));
    return true;
  }
  if (depth == 2 && key_ == "columns") {
    if (c != '"')
      return Refuse(DatasetError("must be 1..64 letters, digits, '_', '-' or '.'", 0, 0, Path()));
    if (columns_.size() >= kMaxColumns)
      return Refuse(DatasetError("must be an array of 1..64 column names", 0, 0, "columns"));
    return true;
  }
  if (depth == 2 && key_ == "data") {
    if (!array) return Refuse(DatasetError("must be an array of numbers", 0, 0, Path()));
    if (cols_.size() >= kMaxColumns)
      return Refuse(DatasetError(
          "has more than " + std::to_string(kMaxColumns) + " columns of data", 0, 0, "data"));
    cols_.emplace_back();
    return true;
  }
  // An element of a column (depth 2 under a column's key, depth 3 in "data").
  if (!number) return Refuse(DatasetError("must be a finite number", 0, 0, Path()));
  return true;
}

bool JsonDatasetReader::SetKey(std::string key) {
  if (std::find(top_keys_.begin(), top_keys_.end(), key) != top_keys_.end()) {
    ApiError e;
    e.status = 400;
    e.code = codes::kInvalidJson;
    e.message = "duplicate key \"" + key + "\" in a JSON object";
    return Refuse(std::move(e));
  }
  top_keys_.push_back(key);
  key_ = std::move(key);
  const std::string& k = key_;
  if (k == "name" || k == "unit" || k == "dt") return true;
  if (k == "columns" || k == "data") {
    if (!first_column_key_.empty())
      return Refuse(DatasetError("is not a field of a dataset (name, unit, dt, columns, data)", 0,
                                 0, first_column_key_));
    tabular_ = true;
    return true;
  }
  if (tabular_)
    return Refuse(
        DatasetError("is not a field of a dataset (name, unit, dt, columns, data)", 0, 0, k));
  if (!ValidColumnName(k))
    return Refuse(DatasetError("is neither name, unit, dt nor a valid column name", 0, 0, k));
  if (columns_.size() >= kMaxColumns)
    return Refuse(DatasetError("too many columns (at most 64)", 0, 0, k));
  if (first_column_key_.empty()) first_column_key_ = k;
  columns_.push_back(k);
  cols_.emplace_back();
  return true;
}

bool JsonDatasetReader::StringDone() {
  std::string text = std::move(token_);
  token_.clear();
  if (reading_key_) {
    reading_key_ = false;
    expect_ = Expect::kColon;
    return SetKey(std::move(text));  // only the top-level object has keys (others are refused)
  }
  return ValueDone(json(std::move(text)));
}

bool JsonDatasetReader::ScalarDone(Lex kind) {
  if (kind == Lex::kLiteral) {
    if (token_ == "true" || token_ == "false") return ValueDone(json(token_ == "true"));
    if (token_ == "null") return ValueDone(json(nullptr));
    return Syntax("invalid literal '" + token_ + "'");
  }
  double v = 0.0;
  bool finite = true;
  if (!JsonNumberToken(token_, v, finite)) return Syntax("invalid number '" + token_ + "'");
  const size_t depth = open_.size();
  if (depth >= 2) {  // an element of a column
    if (!finite) return Refuse(DatasetError("must be a finite number", 0, 0, Path()));
    cols_.back().push_back(v);
    return AfterValue();
  }
  return ValueDone(json(v));
}

bool JsonDatasetReader::ValueDone(const json& v) {
  if (open_.size() == 1) {  // name, unit or dt (BeginValue refused every other scalar here)
    JsonDataset d;
    d.name = name_;
    d.unit_name = unit_name_;
    d.dt = dt_;
    ApiError e;
    if (!ReadJsonDatasetField(key_, v, d, e)) return Refuse(e);
    name_ = d.name;
    unit_name_ = d.unit_name;
    dt_ = d.dt;
  } else if (open_.size() == 2 && key_ == "columns") {
    const std::string& c = v.get_ref<const std::string&>();
    if (!ValidColumnName(c))
      return Refuse(DatasetError("must be 1..64 letters, digits, '_', '-' or '.'", 0, 0, Path()));
    columns_.push_back(c);
  }
  return AfterValue();
}

DatasetParse JsonDatasetReader::Finish() {
  if (!failed_ && !bom_checked_) {
    bom_checked_ = true;
    for (char c : pending_)
      if (!Byte(c)) break;
  }
  if (failed_) return Fail(error_);
  if (lex_ == Lex::kNumber || lex_ == Lex::kLiteral) {
    const Lex kind = lex_;
    lex_ = Lex::kSpace;
    if (!ScalarDone(kind)) return Fail(error_);
  }
  if (!done_) {
    Syntax("unexpected end of input");
    return Fail(error_);
  }
  JsonDataset d;
  d.name = std::move(name_);
  d.unit_name = std::move(unit_name_);
  d.dt = dt_;
  d.tabular = tabular_;
  d.columns = std::move(columns_);
  d.cols = std::move(cols_);
  ApiError e;
  if (!CheckJsonDataset(d, e)) return Fail(e);
  DatasetParse p = Done(d.name, d.dt, std::move(d.columns), std::move(d.cols));
  p.dataset.unit = d.unit_name;
  return p;
}

}  // namespace jointlab::api
