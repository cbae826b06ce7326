// The path syntax of a signal in a MAT file (see mat_path.h).
#include "jointlab/matfile/mat_path.h"

namespace jointlab::matfile {
namespace {

constexpr size_t kMaxNameLength = 63;  // MATLAB's namelengthmax

bool IsLetter(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z');
}
bool IsDigit(char c) {
  return c >= '0' && c <= '9';
}
bool IsNameStart(char c) {
  return IsLetter(c) || c == '_';
}
bool IsNameChar(char c) {
  return IsNameStart(c) || IsDigit(c);
}

// The character at `pos` as a message shows it: 'x', or "the end".
std::string Shown(std::string_view s, size_t pos) {
  if (pos >= s.size()) return "the end of the path";
  const char c = s[pos];
  if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f)
    return "a byte that is not printable ASCII";
  return std::string("'") + c + "'";
}

// Reads a path, one step at a time; the first error wins.
class PathReader {
 public:
  PathReader(std::string_view text, const std::string& field) : s_(text), field_(field) {}

  Status Bad(size_t pos, const std::string& expected) const {
    const std::string quoted(s_.substr(0, 80));
    return Status::Invalid(field_, "path \"" + quoted + (s_.size() > 80 ? "..." : "") +
                                       "\" is malformed at character " + std::to_string(pos + 1) +
                                       " (" + Shown(s_, pos) + "): expected " + expected);
  }

  // A MATLAB identifier at pos_.
  Status Name(std::string& out) {
    const size_t start = pos_;
    if (pos_ >= s_.size() || !IsNameStart(s_[pos_]))
      return Bad(pos_, "a name (a letter or '_', then letters, digits or '_')");
    while (pos_ < s_.size() && IsNameChar(s_[pos_])) ++pos_;
    if (pos_ - start > kMaxNameLength)
      return Bad(start, "a name of at most " + std::to_string(kMaxNameLength) + " characters");
    out.assign(s_.substr(start, pos_ - start));
    return Status::Ok();
  }

  // A zero-based decimal index at pos_.
  Status Index(size_t& out) {
    const size_t start = pos_;
    if (pos_ >= s_.size() || !IsDigit(s_[pos_])) return Bad(pos_, "a zero-based index (digits)");
    out = 0;
    while (pos_ < s_.size() && IsDigit(s_[pos_])) {
      out = out * 10 + static_cast<size_t>(s_[pos_] - '0');
      if (out > kMaxMatPathIndex) return Bad(start, "an index below 10^12");
      ++pos_;
    }
    return Status::Ok();
  }

  Status Expect(char c, const std::string& what) {
    if (pos_ >= s_.size() || s_[pos_] != c) return Bad(pos_, what);
    ++pos_;
    return Status::Ok();
  }

  // "[i,:]" or "[:,i]" (pos_ at '[').
  Status RowOrColumn(MatPathStep& step) {
    ++pos_;
    if (pos_ < s_.size() && s_[pos_] == ':') {
      ++pos_;
      JL_RETURN_IF_ERROR(Expect(',', "',' as in [:,0] (a column)"));
      step.kind = MatPathStep::Kind::kColumn;
      JL_RETURN_IF_ERROR(Index(step.index));
      return Expect(']', "']' closing [:,i]");
    }
    step.kind = MatPathStep::Kind::kRow;
    if (pos_ >= s_.size() || !IsDigit(s_[pos_]))
      return Bad(pos_, "a row index or ':' as in [2,:] (a row) or [:,0] (a column)");
    JL_RETURN_IF_ERROR(Index(step.index));
    JL_RETURN_IF_ERROR(Expect(',', "',' as in [2,:] (a row)"));
    JL_RETURN_IF_ERROR(Expect(':',
                              "':' as in [2,:] (one index and ':'; a single element is "
                              "not a signal)"));
    return Expect(']', "']' closing [i,:]");
  }

  Result<MatPath> Parse() {
    MatPath p;
    p.text.assign(s_);
    if (s_.empty()) return Status::Invalid(field_, "is empty; give the path of a variable");
    if (s_.size() > kMaxMatPathLength)
      return Status::Invalid(field_,
                             "is longer than " + std::to_string(kMaxMatPathLength) + " characters");
    JL_RETURN_IF_ERROR(Name(p.variable));
    while (pos_ < s_.size()) {
      if (!p.steps.empty() && (p.steps.back().kind == MatPathStep::Kind::kRow ||
                               p.steps.back().kind == MatPathStep::Kind::kColumn))
        return Bad(pos_, "the end of the path: a row [i,:] or column [:,i] comes last");
      MatPathStep step;
      const char c = s_[pos_];
      if (c == '.') {
        ++pos_;
        step.kind = MatPathStep::Kind::kField;
        JL_RETURN_IF_ERROR(Name(step.name));
      } else if (c == '{') {
        ++pos_;
        step.kind = MatPathStep::Kind::kElement;
        JL_RETURN_IF_ERROR(Index(step.index));
        JL_RETURN_IF_ERROR(Expect('}', "'}' closing {i} (one zero-based index)"));
      } else if (c == '[') {
        JL_RETURN_IF_ERROR(RowOrColumn(step));
      } else {
        return Bad(pos_, "'.field', '{i}', '[i,:]' or '[:,i]'");
      }
      p.steps.push_back(std::move(step));
    }
    return p;
  }

 private:
  std::string_view s_;
  const std::string& field_;
  size_t pos_ = 0;
};

}  // namespace

Result<MatPath> ParseMatPath(std::string_view text, const std::string& field) {
  return PathReader(text, field).Parse();
}

std::string MatPathPrefix(const MatPath& path, size_t steps) {
  std::string s = path.variable;
  for (size_t i = 0; i < path.steps.size() && i < steps; ++i) {
    const MatPathStep& st = path.steps[i];
    switch (st.kind) {
      case MatPathStep::Kind::kField:
        s += "." + st.name;
        break;
      case MatPathStep::Kind::kElement:
        s += "{" + std::to_string(st.index) + "}";
        break;
      case MatPathStep::Kind::kRow:
        s += "[" + std::to_string(st.index) + ",:]";
        break;
      case MatPathStep::Kind::kColumn:
        s += "[:," + std::to_string(st.index) + "]";
        break;
    }
  }
  return s;
}

}  // namespace jointlab::matfile
