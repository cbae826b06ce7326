#include "job_query.h"

#include <cmath>
#include <cstring>

#include "codec.h"

namespace jointlab::storage::internal {
namespace {

constexpr size_t kMaxConditions = 16;
constexpr size_t kMaxText = 256;

bool IsWordChar(char c) {
  return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_';
}

bool IsWord(const std::string& s, size_t max) {
  if (s.empty() || s.size() > max) return false;
  for (char c : s)
    if (!IsWordChar(c)) return false;
  return true;
}

// The spec path's segments ("rknn.seed" -> rknn, seed), or empty when it is not one.
std::vector<std::string> PathSegments(const std::string& key) {
  std::vector<std::string> out;
  size_t from = 0;
  for (;;) {
    const size_t dot = key.find('.', from);
    const std::string seg = key.substr(from, dot == std::string::npos ? dot : dot - from);
    if (!IsWord(seg, 64)) return {};
    out.push_back(seg);
    if (dot == std::string::npos) break;
    from = dot + 1;
  }
  return out.size() <= 8 ? out : std::vector<std::string>{};
}

bool IsTextAttribute(const std::string& k) {
  return k == "id" || k == "name" || k == "type" || k == "status" || k == "parent_id";
}
bool IsTimeAttribute(const std::string& k) {
  return k == "created_at" || k == "started_at" || k == "finished_at";
}

const char* OpSql(JobCondition::Op op) {
  switch (op) {
    case JobCondition::Op::kLt:
      return " < ";
    case JobCondition::Op::kLe:
      return " <= ";
    case JobCondition::Op::kGt:
      return " > ";
    case JobCondition::Op::kGe:
      return " >= ";
    case JobCondition::Op::kEq:
      return " = ";
    case JobCondition::Op::kNe:
      return " <> ";
    case JobCondition::Op::kLike:
      return " LIKE ";
  }
  return " = ";
}

// A text literal that reads as a whole finite number, e.g. '3' or "0.5".
bool TextNumber(const std::string& s, double& v) {
  if (s.empty() || s.size() > 64) return false;
  char* end = nullptr;
  v = std::strtod(s.c_str(), &end);
  return end == s.c_str() + s.size() && std::isfinite(v);
}

uint32_t Fnv1a(const std::string& s) {
  uint32_t h = 2166136261U;
  for (unsigned char c : s) {
    h ^= c;
    h *= 16777619U;
  }
  return h;
}

bool IsIdText(const std::string& s) {
  if (s.empty() || s.size() > 64) return false;
  for (char c : s)
    if (!IsWordChar(c) && c != '-') return false;
  return true;
}

// Metric-sort cursor: "m" + a|d + 8 hex of the metric's name hash + (v + 16 hex of the value |
// n) + "." + id. The hash and direction catch a cursor reused under another sort.
struct MetricCursor {
  bool has_value = false;
  double value = 0.0;
  std::string id;
};

std::string EncodeMetricCursor(const JobFilter& f, bool has_value, double value,
                               const std::string& id) {
  std::string out =
      std::string("m") + (f.ascending ? "a" : "d") + HexDigits(Fnv1a(f.sort_metric), 8);
  if (has_value) {
    uint64_t bits = 0;
    std::memcpy(&bits, &value, 8);
    out += "v" + HexDigits(bits, 16);
  } else {
    out += "n";
  }
  return out + "." + id;
}

Status DecodeMetricCursor(const JobFilter& f, MetricCursor& c) {
  const Status bad = Status::Invalid("cursor", "malformed page cursor");
  const std::string& s = f.cursor;
  if (s.size() < 12 || s.size() > 200 || s[0] != 'm') return bad;
  if (s[1] != (f.ascending ? 'a' : 'd'))
    return Status::Invalid("cursor", "belongs to a list in the other order");
  uint64_t hash = 0;
  if (!ParseHexDigits(s, 2, 8, hash)) return bad;
  if (hash != Fnv1a(f.sort_metric))
    return Status::Invalid("cursor", "belongs to a list sorted by another metric");
  size_t at = 10;
  if (s[at] == 'v') {
    uint64_t bits = 0;
    if (!ParseHexDigits(s, at + 1, 16, bits)) return bad;
    std::memcpy(&c.value, &bits, 8);
    if (std::isnan(c.value)) return bad;
    c.has_value = true;
    at += 17;
  } else if (s[at] == 'n') {
    at += 1;
  } else {
    return bad;
  }
  if (at >= s.size() || s[at] != '.') return bad;
  c.id = s.substr(at + 1);
  if (!IsIdText(c.id)) return bad;
  return Status::Ok();
}

// Appends fragments with bound values in the dialect's placeholder syntax.
class Builder {
 public:
  explicit Builder(SqlDialect d) : d_(d) {}
  std::string Text(const std::string& s) {
    SqlValue v;
    v.text = s;
    return Push(std::move(v), "");
  }
  std::string Real(double x) {
    SqlValue v;
    v.kind = SqlValue::Kind::kReal;
    v.real = x;
    return Push(std::move(v), "::float8");
  }
  std::string Int(int64_t x) {
    SqlValue v;
    v.kind = SqlValue::Kind::kInt;
    v.integer = x;
    return Push(std::move(v), "::bigint");
  }
  bool Pg() const { return d_ == SqlDialect::kPostgres; }
  std::vector<SqlValue> Take() { return std::move(values_); }

 private:
  std::string Push(SqlValue v, const char* pg_cast) {
    values_.push_back(std::move(v));
    const std::string n = std::to_string(values_.size());
    return Pg() ? "$" + n + pg_cast : "?" + n;
  }
  SqlDialect d_;
  std::vector<SqlValue> values_;
};

// The value of metric `name` of the row's job (NULL when it has none; NaN as NULL too).
std::string MetricValue(Builder& b, const std::string& name) {
  const std::string value = b.Pg() ? "NULLIF(sm.value, 'NaN'::float8)" : "sm.value";
  return "(SELECT " + value +
         " FROM metrics sm WHERE sm.job_id = jobs.id AND sm.name = " + b.Text(name) + ")";
}

std::string ConditionSql(Builder& b, const JobCondition& c) {
  using L = JobCondition::Literal;
  const char* op = OpSql(c.op);
  switch (c.subject) {
    case JobCondition::Subject::kMetric: {
      std::string s = "EXISTS (SELECT 1 FROM metrics fm WHERE fm.job_id = jobs.id AND fm.name = " +
                      b.Text(c.key) + " AND fm.value" + op + b.Real(c.number);
      if (b.Pg()) s += " AND fm.value <> 'NaN'::float8";
      return s + ")";
    }
    case JobCondition::Subject::kAttribute: {
      const std::string col = "jobs." + c.key;
      if (IsTimeAttribute(c.key)) return "(" + col + op + b.Real(c.number) + ")";
      const std::string lhs = c.key == "parent_id" ? "coalesce(jobs.parent_id, '')" : col;
      if (c.op == JobCondition::Op::kLike)
        return "(" + lhs + (b.Pg() ? " ILIKE " : " LIKE ") + b.Text(c.text) + ")";
      return "(" + lhs + op + b.Text(c.text) + ")";
    }
    case JobCondition::Subject::kParam:
      break;
  }
  const std::vector<std::string> segs = PathSegments(c.key);
  std::string path;
  if (b.Pg()) {
    path = "{";
    for (size_t i = 0; i < segs.size(); ++i) path += (i ? "," : "") + segs[i];
    path += "}";
  } else {
    path = "$";
    for (const std::string& s : segs) path += "." + s;
  }
  // Each fragment binds the path afresh: a placeholder is used once.
  auto node = [&]() {
    return b.Pg() ? "(d.spec_json::jsonb #> " + b.Text(path) + "::text[])"
                  : "json_extract(d.spec_json, " + b.Text(path) + ")";
  };
  auto type = [&]() {
    return b.Pg() ? "jsonb_typeof(d.spec_json::jsonb #> " + b.Text(path) + "::text[])"
                  : "json_type(d.spec_json, " + b.Text(path) + ")";
  };
  auto numeric = [&](double x) {
    // PostgreSQL does not promise to test the type first in an AND: the cast of a text to a
    // number is only reached under the CASE (else NULL, which matches nothing).
    if (b.Pg())
      return "(CASE WHEN " + type() + " = 'number' THEN (" + node() + ")::numeric::float8 END" +
             op + b.Real(x) + ")";
    return "(" + type() + " IN ('integer', 'real') AND " + node() + op + b.Real(x) + ")";
  };
  switch (c.literal) {
    case L::kNumber:
      return numeric(c.number);
    case L::kBool: {
      const bool want = c.number != 0.0;
      if (b.Pg())
        return "(" + type() + " = 'boolean' AND (" + node() + ")::text" + op +
               b.Text(want ? "true" : "false") + ")";
      return "(" + type() + " IN ('true', 'false') AND " + type() + op +
             b.Text(want ? "true" : "false") + ")";
    }
    case L::kText: {
      const std::string text =
          b.Pg() ? "(d.spec_json::jsonb #>> " + b.Text(path) + "::text[])" : node();
      std::string s = "(" + type() + (b.Pg() ? " = 'string'" : " = 'text'") + " AND " + text;
      if (c.op == JobCondition::Op::kLike)
        s += (b.Pg() ? " ILIKE " : " LIKE ") + b.Text(c.text) + ")";
      else
        s += op + b.Text(c.text) + ")";
      double x = 0;
      if (c.op != JobCondition::Op::kLike && TextNumber(c.text, x))
        s = "(" + s + " OR " + numeric(x) + ")";
      return s;
    }
  }
  return "false";
}

}  // namespace

Status ValidateJobCondition(const JobCondition& c, size_t index) {
  const std::string field = "conditions[" + std::to_string(index) + "]";
  using L = JobCondition::Literal;
  if (c.literal == L::kText && c.text.size() > kMaxText)
    return Status::Invalid(field, "its text is longer than 256 bytes");
  if (c.literal != L::kText && !std::isfinite(c.number))
    return Status::Invalid(field, "its number must be finite");
  const bool like = c.op == JobCondition::Op::kLike;
  switch (c.subject) {
    case JobCondition::Subject::kMetric:
      if (!IsWord(c.key, 128))
        return Status::Invalid(field, "a metric name is 1..128 characters of A-Z, a-z, 0-9, _");
      if (c.literal != L::kNumber) return Status::Invalid(field, "a metric compares with a number");
      return Status::Ok();
    case JobCondition::Subject::kParam:
      if (PathSegments(c.key).empty())
        return Status::Invalid(field,
                               "a parameter is a spec path of 1..8 names (A-Z, a-z, 0-9, _) "
                               "joined by dots");
      if (like && c.literal != L::kText) return Status::Invalid(field, "LIKE takes a text");
      if (c.literal == L::kBool && c.op != JobCondition::Op::kEq && c.op != JobCondition::Op::kNe)
        return Status::Invalid(field, "true and false compare with = or != only");
      return Status::Ok();
    case JobCondition::Subject::kAttribute:
      if (IsTimeAttribute(c.key)) {
        if (c.literal != L::kNumber)
          return Status::Invalid(field, "attribute " + c.key + " compares with a number");
        return Status::Ok();
      }
      if (!IsTextAttribute(c.key))
        return Status::Invalid(field, "unknown attribute '" + c.key +
                                          "' (id, name, type, status, parent_id, created_at, "
                                          "started_at, finished_at)");
      if (c.literal != L::kText)
        return Status::Invalid(field, "attribute " + c.key + " compares with a text");
      return Status::Ok();
  }
  return Status::Invalid(field, "unknown subject");
}

// Attribute-sort cursor: "t" + a|d + the field's letter (n, t, s, c) + "." + the last row's
// value (hex of its bytes; of the double's bits for created_at) + "." + id.
char AttributeLetter(const std::string& a) {
  if (a == "name") return 'n';
  if (a == "type") return 't';
  if (a == "status") return 's';
  if (a == "created_at") return 'c';
  return 0;
}

std::string HexOfText(const std::string& s) {
  static const char* kHex = "0123456789abcdef";
  std::string out;
  out.reserve(2 * s.size());
  for (unsigned char c : s) {
    out += kHex[c >> 4];
    out += kHex[c & 15];
  }
  return out;
}

bool TextOfHex(const std::string& h, std::string& out) {
  if (h.size() % 2) return false;
  out.clear();
  for (size_t i = 0; i < h.size(); i += 2) {
    uint64_t v = 0;
    if (!ParseHexDigits(h, i, 2, v)) return false;
    out += static_cast<char>(v);
  }
  return true;
}

std::string EncodeAttributeCursor(const JobFilter& f, const JobRecord& last) {
  const char letter = AttributeLetter(f.sort_attribute);
  std::string value;
  if (letter == 'c') {
    uint64_t bits = 0;
    std::memcpy(&bits, &last.created_at, 8);
    value = HexDigits(bits, 16);
  } else {
    value = HexOfText(letter == 'n' ? last.name : letter == 't' ? last.type : last.status);
  }
  return std::string("t") + (f.ascending ? "a" : "d") + letter + "." + value + "." + last.id;
}

struct AttributeCursor {
  std::string text;
  double time = 0.0;
  std::string id;
};

Status DecodeAttributeCursor(const JobFilter& f, AttributeCursor& c) {
  const Status bad = Status::Invalid("cursor", "malformed page cursor");
  const std::string& s = f.cursor;
  if (s.size() < 6 || s.size() > 1200 || s[0] != 't' || s[3] != '.') return bad;
  if (s[1] != (f.ascending ? 'a' : 'd'))
    return Status::Invalid("cursor", "belongs to a list in the other order");
  const char letter = AttributeLetter(f.sort_attribute);
  if (s[2] != letter) return Status::Invalid("cursor", "belongs to a list sorted by another field");
  const size_t dot = s.find('.', 4);
  if (dot == std::string::npos) return bad;
  const std::string value = s.substr(4, dot - 4);
  if (letter == 'c') {
    uint64_t bits = 0;
    if (value.size() != 16 || !ParseHexDigits(value, 0, 16, bits)) return bad;
    std::memcpy(&c.time, &bits, 8);
    if (!std::isfinite(c.time)) return bad;
  } else if (value.size() > 1024 || !TextOfHex(value, c.text)) {
    return bad;
  }
  c.id = s.substr(dot + 1);
  if (!IsIdText(c.id)) return bad;
  return Status::Ok();
}

Result<JobQuery> BuildJobQuery(const JobFilter& f, SqlDialect dialect, const std::string& columns,
                               const std::string& from) {
  if (!f.status.empty() && !IsValidJobStatus(f.status))
    return Status::Invalid("status", "unknown job status '" + f.status + "'");
  if (f.limit < 1 || f.limit > 1000) return Status::Invalid("limit", "must be within [1, 1000]");
  if (f.conditions.size() > kMaxConditions)
    return Status::Invalid("conditions", "at most 16 conditions");
  for (size_t i = 0; i < f.conditions.size(); ++i)
    JL_RETURN_IF_ERROR(ValidateJobCondition(f.conditions[i], i));
  const bool by_metric = !f.sort_metric.empty();
  const bool by_attribute = !f.sort_attribute.empty();
  if (by_metric && !IsWord(f.sort_metric, 128))
    return Status::Invalid("sort", "a metric name is 1..128 characters of A-Z, a-z, 0-9, _");
  if (by_attribute && (by_metric || AttributeLetter(f.sort_attribute) == 0))
    return Status::Invalid("sort", "a job field to sort by is name, type, status or created_at");
  double cursor_time = 0;
  std::string cursor_id;
  MetricCursor mc;
  AttributeCursor ac;
  if (!f.cursor.empty()) {
    if (by_metric) {
      JL_RETURN_IF_ERROR(DecodeMetricCursor(f, mc));
    } else if (by_attribute) {
      JL_RETURN_IF_ERROR(DecodeAttributeCursor(f, ac));
    } else {
      JL_RETURN_IF_ERROR(DecodeCursor(f.cursor, &cursor_time, &cursor_id));
    }
  }
  Builder b(dialect);
  JobQuery q;
  q.sorted_by_metric = by_metric;
  std::string select = "SELECT " + columns;
  if (by_metric) select += ", " + MetricValue(b, f.sort_metric);
  std::string where = " FROM " + from + " WHERE " + (b.Pg() ? "true" : "1");
  if (!f.status.empty()) where += " AND jobs.status = " + b.Text(f.status);
  if (!f.type.empty()) where += " AND jobs.type = " + b.Text(f.type);
  if (!f.name_contains.empty())
    where += b.Pg() ? " AND strpos(lower(jobs.name), lower(" + b.Text(f.name_contains) + ")) > 0"
                    : " AND instr(lower(jobs.name), lower(" + b.Text(f.name_contains) + ")) > 0";
  if (!f.parent_id.empty()) where += " AND jobs.parent_id = " + b.Text(f.parent_id);
  if (f.top_level) where += " AND (jobs.parent_id IS NULL OR jobs.parent_id = '')";
  for (const JobCondition& c : f.conditions) where += " AND " + ConditionSql(b, c);
  if (by_attribute) {
    // Byte order in both stores (PostgreSQL's collation would order by the locale's rules).
    const char letter = AttributeLetter(f.sort_attribute);
    const std::string collate = b.Pg() ? " COLLATE \"C\"" : "";
    const std::string key = letter == 'c'   ? std::string("jobs.created_at")
                            : letter == 'n' ? "coalesce(jobs.name, '')" + collate
                            : letter == 't' ? "jobs.type" + collate
                                            : "jobs.status" + collate;
    const char* dir = f.ascending ? " ASC" : " DESC";
    if (!f.cursor.empty())
      where += " AND (" + key + ", jobs.id) " + (f.ascending ? ">" : "<") + " (" +
               (letter == 'c' ? b.Real(ac.time) : b.Text(ac.text)) + ", " + b.Text(ac.id) + ")";
    q.sql = select + where + " ORDER BY " + key + dir + ", jobs.id" + dir + " LIMIT " +
            b.Int(f.limit + 1);
    q.values = b.Take();
    return q;
  }
  if (!by_metric) {
    if (!f.cursor.empty())
      where += " AND (jobs.created_at, jobs.id) < (" + b.Real(cursor_time) + ", " +
               b.Text(cursor_id) + ")";
    q.sql =
        select + where + " ORDER BY jobs.created_at DESC, jobs.id DESC LIMIT " + b.Int(f.limit + 1);
    q.values = b.Take();
    return q;
  }
  // (missing, signed value, id) ascending: jobs without the metric last in either order.
  auto missing = [&]() {
    return "(CASE WHEN " + MetricValue(b, f.sort_metric) + " IS NULL THEN 1 ELSE 0 END)";
  };
  auto keyed = [&]() {
    return std::string("coalesce(") + (f.ascending ? "" : "-") + MetricValue(b, f.sort_metric) +
           ", 0)";
  };
  if (!f.cursor.empty()) {
    const double signed_value = mc.has_value ? (f.ascending ? mc.value : -mc.value) : 0.0;
    where += " AND (" + missing() + ", " + keyed() + ", jobs.id) > (" +
             b.Int(mc.has_value ? 0 : 1) + ", " + b.Real(signed_value) + ", " + b.Text(mc.id) + ")";
  }
  q.sql = select + where + " ORDER BY " + missing() + ", " + keyed() + ", jobs.id LIMIT " +
          b.Int(f.limit + 1);
  q.values = b.Take();
  return q;
}

std::string NextJobCursor(const JobFilter& f, const JobRecord& last, bool has_value, double value) {
  if (!f.sort_attribute.empty()) return EncodeAttributeCursor(f, last);
  if (f.sort_metric.empty()) return EncodeCursor(last.created_at, last.id);
  return EncodeMetricCursor(f, has_value && !std::isnan(value), value, last.id);
}

}  // namespace jointlab::storage::internal
