#include "codec.h"

#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <set>

namespace jointlab::storage::internal {

std::vector<uint8_t> EncodeFloat64(const std::vector<double>& values) {
  static_assert(sizeof(double) == 8 && std::numeric_limits<double>::is_iec559,
                "the store needs IEEE 754 binary64 doubles");
  std::vector<uint8_t> out(values.size() * 8);
  if (kNativeLittleEndian) {
    if (!values.empty()) std::memcpy(out.data(), values.data(), out.size());
    return out;
  }
  for (size_t k = 0; k < values.size(); ++k) {
    uint64_t bits = 0;
    std::memcpy(&bits, &values[k], 8);
    for (size_t b = 0; b < 8; ++b) out[8 * k + b] = static_cast<uint8_t>(bits >> (8 * b));
  }
  return out;
}

Result<std::vector<double>> DecodeFloat64(const void* bytes, size_t size, int64_t expected_count,
                                          const std::string& what) {
  if (expected_count < 0 || static_cast<uint64_t>(expected_count) > SIZE_MAX / 8 ||
      size != static_cast<size_t>(expected_count) * 8) {
    return Status(StatusCode::kInternal, what + ": stored array has " + std::to_string(size) +
                                             " bytes, its shape says " +
                                             std::to_string(expected_count) + " float64 values");
  }
  std::vector<double> out(static_cast<size_t>(expected_count));
  if (size == 0) return out;
  if (kNativeLittleEndian) {
    std::memcpy(out.data(), bytes, size);
    return out;
  }
  const auto* p = static_cast<const uint8_t*>(bytes);
  for (size_t k = 0; k < out.size(); ++k) {
    uint64_t bits = 0;
    for (size_t b = 0; b < 8; ++b) bits |= static_cast<uint64_t>(p[8 * k + b]) << (8 * b);
    std::memcpy(&out[k], &bits, 8);
  }
  return out;
}

Status ValidateColumns(const std::vector<std::string>& columns, const std::string& field) {
  if (columns.empty()) return Status::Invalid(field, "at least one column is needed");
  std::set<std::string> seen;
  for (size_t i = 0; i < columns.size(); ++i) {
    const std::string& c = columns[i];
    const std::string f = field + "[" + std::to_string(i) + "]";
    if (c.empty()) return Status::Invalid(f, "column name is empty");
    if (c.size() > 256) return Status::Invalid(f, "column name longer than 256 bytes");
    for (char ch : c) {
      const auto u = static_cast<unsigned char>(ch);
      if (u < 0x20 || u == 0x7f) return Status::Invalid(f, "column name has a control character");
    }
    if (!seen.insert(c).second) return Status::Invalid(f, "duplicate column name '" + c + "'");
  }
  return Status::Ok();
}

std::string EncodeColumns(const std::vector<std::string>& columns) {
  std::string out = "[";
  for (size_t i = 0; i < columns.size(); ++i) {
    if (i > 0) out += ',';
    out += '"';
    for (char ch : columns[i]) {
      if (ch == '"' || ch == '\\') out += '\\';
      out += ch;
    }
    out += '"';
  }
  out += ']';
  return out;
}

Result<std::vector<std::string>> DecodeColumns(const std::string& text, const std::string& what) {
  const Status bad(StatusCode::kInternal, what + ": malformed column list in the database");
  std::vector<std::string> out;
  size_t i = 0;
  if (text.size() < 2 || text[i++] != '[') return bad;
  if (text[i] == ']') return i + 1 == text.size() ? Result<std::vector<std::string>>(out) : bad;
  for (;;) {
    if (i >= text.size() || text[i++] != '"') return bad;
    std::string name;
    for (;;) {
      if (i >= text.size()) return bad;
      const char ch = text[i++];
      if (ch == '"') break;
      if (ch == '\\') {
        if (i >= text.size() || (text[i] != '"' && text[i] != '\\')) return bad;
        name += text[i++];
      } else {
        name += ch;
      }
    }
    out.push_back(std::move(name));
    if (i >= text.size()) return bad;
    const char sep = text[i++];
    if (sep == ']') break;
    if (sep != ',') return bad;
  }
  if (i != text.size()) return bad;
  return out;
}

std::string HexDigits(uint64_t bits, int digits) {
  static const char kHex[] = "0123456789abcdef";
  std::string out(static_cast<size_t>(digits), '0');
  for (int i = digits - 1; i >= 0; --i) {
    out[static_cast<size_t>(i)] = kHex[bits & 15U];
    bits >>= 4;
  }
  return out;
}

bool ParseHexDigits(const std::string& s, size_t from, int digits, uint64_t& bits) {
  if (s.size() < from + static_cast<size_t>(digits)) return false;
  bits = 0;
  for (size_t i = from; i < from + static_cast<size_t>(digits); ++i) {
    const char c = s[i];
    uint64_t v = 0;
    if (c >= '0' && c <= '9') {
      v = static_cast<uint64_t>(c - '0');
    } else if (c >= 'a' && c <= 'f') {
      v = static_cast<uint64_t>(c - 'a' + 10);
    } else {
      return false;
    }
    bits = (bits << 4) | v;
  }
  return true;
}

// The cursor is "<16 hex digits of the double's bits>.<id>".
std::string EncodeCursor(double created_at, const std::string& id) {
  uint64_t bits = 0;
  std::memcpy(&bits, &created_at, 8);
  return HexDigits(bits, 16) + "." + id;
}

Status DecodeCursor(const std::string& cursor, double* created_at, std::string* id) {
  const Status bad = Status::Invalid("cursor", "malformed page cursor");
  if (cursor.size() < 18 || cursor.size() > 200 || cursor[16] != '.') return bad;
  uint64_t bits = 0;
  if (!ParseHexDigits(cursor, 0, 16, bits)) return bad;
  double t = 0;
  std::memcpy(&t, &bits, 8);
  if (!std::isfinite(t)) return bad;
  for (size_t i = 17; i < cursor.size(); ++i) {
    const char c = cursor[i];
    const bool ok = (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') ||
                    c == '-' || c == '_';
    if (!ok) return bad;
  }
  *created_at = t;
  *id = cursor.substr(17);
  return Status::Ok();
}

double WallClockSeconds() {
  const auto now = std::chrono::system_clock::now().time_since_epoch();
  return static_cast<double>(std::chrono::duration_cast<std::chrono::microseconds>(now).count()) *
         1e-6;
}

}  // namespace jointlab::storage::internal
