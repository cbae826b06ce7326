#include "job_search.h"

#include <cctype>
#include <cmath>
#include <cstdlib>

namespace jointlab::api {
namespace {

using storage::JobCondition;

bool Word(char c) {
  return std::isalnum(static_cast<unsigned char>(c)) != 0 || c == '_';
}

std::string Lower(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return out;
}

class Parser {
 public:
  explicit Parser(std::string_view t) : t_(t) {}

  bool Run(JobSearch& out, std::string& error) {
    Skip();
    if (i_ == t_.size()) return Fail("expected a condition such as metrics.NAME < 0.015", error);
    for (;;) {
      if (out.conditions.size() == 16) return Fail("at most 16 conditions", error);
      out.positions.push_back(i_ + 1);
      JobCondition c;
      if (!Condition(c, error)) return false;
      out.conditions.push_back(std::move(c));
      Skip();
      if (i_ == t_.size()) return true;
      const size_t at = i_;
      if (Lower(Ident()) != "and") {
        i_ = at;
        return Fail("expected AND or the end of the filter (OR is not supported)", error);
      }
      Skip();
    }
  }

 private:
  bool Fail(const std::string& what, std::string& error) const {
    error = "at position " + std::to_string(i_ + 1) + ": " + what;
    return false;
  }
  void Skip() {
    while (i_ < t_.size() && std::isspace(static_cast<unsigned char>(t_[i_])) != 0) ++i_;
  }
  std::string_view Ident() {
    const size_t from = i_;
    while (i_ < t_.size() && Word(t_[i_])) ++i_;
    return t_.substr(from, i_ - from);
  }
  // A name: word characters and dots, or one quoted in backticks or double quotes.
  bool Name(std::string& name, std::string& error) {
    if (i_ < t_.size() && (t_[i_] == '`' || t_[i_] == '"')) {
      const char q = t_[i_];
      const size_t close = t_.find(q, i_ + 1);
      if (close == std::string_view::npos) return Fail("the quoted name is not closed", error);
      name = std::string(t_.substr(i_ + 1, close - i_ - 1));
      i_ = close + 1;
    } else {
      const size_t from = i_;
      while (i_ < t_.size() && (Word(t_[i_]) || t_[i_] == '.')) ++i_;
      name = std::string(t_.substr(from, i_ - from));
    }
    if (name.empty()) return Fail("expected a name after the dot", error);
    return true;
  }

  bool Condition(JobCondition& c, std::string& error) {
    const size_t key_at = i_;
    const std::string prefix = Lower(Ident());
    if (prefix == "metrics" || prefix == "metric") {
      c.subject = JobCondition::Subject::kMetric;
    } else if (prefix == "params" || prefix == "param" || prefix == "parameters") {
      c.subject = JobCondition::Subject::kParam;
    } else if (prefix == "attributes" || prefix == "attribute" || prefix == "attr") {
      c.subject = JobCondition::Subject::kAttribute;
    } else {
      i_ = key_at;
      return Fail("expected metrics., params. or attributes. followed by a name", error);
    }
    if (i_ >= t_.size() || t_[i_] != '.') return Fail("expected a dot after " + prefix, error);
    ++i_;
    if (!Name(c.key, error)) return false;
    Skip();
    if (!Op(c.op, error)) return false;
    Skip();
    return Value(c, error);
  }

  bool Op(JobCondition::Op& op, std::string& error) {
    using O = JobCondition::Op;
    const std::string_view rest = t_.substr(i_);
    auto take = [&](std::string_view s, O o) {
      if (rest.substr(0, s.size()) != s) return false;
      i_ += s.size();
      op = o;
      return true;
    };
    if (take("<=", O::kLe) || take(">=", O::kGe) || take("!=", O::kNe) || take("<>", O::kNe) ||
        take("==", O::kEq) || take("<", O::kLt) || take(">", O::kGt) || take("=", O::kEq))
      return true;
    const size_t at = i_;
    const std::string w = Lower(Ident());
    if (w == "like" || w == "ilike") {
      op = O::kLike;
      return true;
    }
    i_ = at;
    return Fail("expected an operator (<, <=, >, >=, =, !=, LIKE, ILIKE)", error);
  }

  bool Value(JobCondition& c, std::string& error) {
    using L = JobCondition::Literal;
    if (i_ >= t_.size()) return Fail("expected a value (a number, 'text', true or false)", error);
    const char q = t_[i_];
    if (q == '\'' || q == '"') {
      std::string text;
      size_t j = i_ + 1;
      for (;; ++j) {
        if (j >= t_.size()) return Fail("the quoted text is not closed", error);
        if (t_[j] == q) {
          if (j + 1 < t_.size() && t_[j + 1] == q) {  // '' inside '...' is one quote
            text += q;
            ++j;
            continue;
          }
          break;
        }
        text += t_[j];
      }
      if (text.size() > 256) return Fail("the text is longer than 256 bytes", error);
      c.literal = L::kText;
      c.text = std::move(text);
      i_ = j + 1;
      return true;
    }
    const size_t at = i_;
    const std::string w = Lower(Ident());
    if (w == "true" || w == "false") {
      c.literal = L::kBool;
      c.number = w == "true" ? 1.0 : 0.0;
      return true;
    }
    i_ = at;
    size_t j = i_;
    while (j < t_.size() && (Word(t_[j]) || t_[j] == '.' || t_[j] == '-' || t_[j] == '+')) ++j;
    const std::string num(t_.substr(i_, j - i_));
    char* end = nullptr;
    const double v = num.empty() ? 0.0 : std::strtod(num.c_str(), &end);
    if (num.empty() || end != num.c_str() + num.size() || !std::isfinite(v))
      return Fail("expected a value (a finite number, 'text', true or false)", error);
    c.literal = L::kNumber;
    c.number = v;
    i_ = j;
    return true;
  }

  std::string_view t_;
  size_t i_ = 0;
};

}  // namespace

bool ParseJobSearch(std::string_view text, JobSearch& out, std::string& error) {
  out = JobSearch{};
  if (text.size() > 2000) {
    error = "is longer than 2000 bytes";
    return false;
  }
  return Parser(text).Run(out, error);
}

}  // namespace jointlab::api
