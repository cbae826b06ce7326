// Field visitors that read a JSON object strictly (SpecIn) or write one (SpecOut), so that one
// description of a section's fields gives both its parser and its filled-in serialisation.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "jointlab/field_range.h"

namespace jointlab::server {

/// Thrown inside the spec parser only; ParseJobSpec turns it into a Status.
struct SpecError {
  std::string field;
  std::string message;
};

/// A named enum value for SpecIn::Enum / SpecOut::Enum.
template <typename E>
using EnumNames = std::vector<std::pair<const char*, E>>;

/// Reads fields of one JSON object; every field read is marked, Finish() rejects the rest.
class SpecIn {
 public:
  static constexpr bool kReading = true;
  /// `j` may be null (the section is absent: every field takes its default).
  SpecIn(const nlohmann::json* j, std::string path);

  std::string PathOf(const std::string& key) const;
  bool Has(const char* key) const;
  /// Marks a field as handled elsewhere (Finish() will not reject it).
  void Skip(const char* key) { seen_.insert(key); }
  [[noreturn]] void Fail(const std::string& key, const std::string& message) const;

  void Num(const char* key, double& v, Range r = {});
  void Int(const char* key, int& v, int lo, int hi);
  void U64(const char* key, uint64_t& v);
  void Bool(const char* key, bool& v);
  void Str(const char* key, std::string& v, size_t max_len = 200);
  void NumArray(const char* key, std::vector<double>& v, size_t max_n, Range r = {});
  template <typename E>
  void Enum(const char* key, E& v, const EnumNames<E>& names) {
    const nlohmann::json* f = Field(key);
    if (!f) return;
    if (!f->is_string()) Fail(key, "must be a string: one of " + Join(names));
    for (const auto& [n, e] : names)
      if (*f == n) {
        v = e;
        return;
      }
    Fail(key, "must be one of " + Join(names));
  }
  /// A sub-object; `visit(SpecIn&, T&)` reads its fields. Absent: defaults.
  template <typename T, typename F>
  void Object(const char* key, T& v, F visit) {
    const nlohmann::json* f = Field(key);
    if (f && !f->is_object()) Fail(key, "must be an object");
    SpecIn sub(f, PathOf(key));
    visit(sub, v);
    sub.Finish();
  }
  /// An optional sub-object: present only when the field is.
  template <typename T, typename F>
  void Optional(const char* key, std::optional<T>& v, F visit) {
    const nlohmann::json* f = Field(key);
    if (!f || f->is_null()) return;
    if (!f->is_object()) Fail(key, "must be an object");
    v.emplace();
    SpecIn sub(f, PathOf(key));
    visit(sub, *v);
    sub.Finish();
  }
  /// An array of objects.
  template <typename T, typename F>
  void ObjectArray(const char* key, std::vector<T>& v, size_t max_n, F visit) {
    const nlohmann::json* f = Field(key);
    if (!f) return;
    if (!f->is_array()) Fail(key, "must be an array");
    if (f->size() > max_n) Fail(key, "must hold at most " + std::to_string(max_n) + " entries");
    v.clear();
    for (size_t i = 0; i < f->size(); ++i) {
      const std::string p = PathOf(key) + "[" + std::to_string(i) + "]";
      if (!(*f)[i].is_object()) throw SpecError{p, "must be an object"};
      v.emplace_back();
      SpecIn sub(&(*f)[i], p);
      visit(sub, v.back());
      sub.Finish();
    }
  }
  /// One object standing for a list of one, or an array of objects.
  template <typename T, typename F>
  void Records(const char* key, std::vector<T>& v, size_t max_n, F visit) {
    const nlohmann::json* f = Field(key);
    if (!f) return;
    if (f->is_object()) {
      v.assign(1, T{});
      SpecIn sub(f, PathOf(key));
      visit(sub, v.back());
      sub.Finish();
      return;
    }
    if (!f->is_array()) Fail(key, "must be a record (an object) or a list of records");
    if (f->empty()) Fail(key, "must hold at least one record");
    ObjectArray(key, v, max_n, visit);
  }
  /// Rejects every field that was not read.
  void Finish() const;

  const nlohmann::json* raw() const { return j_; }

 private:
  const nlohmann::json* Field(const char* key);
  template <typename E>
  static std::string Join(const EnumNames<E>& names) {
    std::string s;
    for (const auto& n : names) s += (s.empty() ? "\"" : ", \"") + std::string(n.first) + "\"";
    return s;
  }
  const nlohmann::json* j_;
  std::string path_;
  std::set<std::string> seen_;
};

/// Writes fields into a JSON object (the spec with its defaults filled in). With `constraints`,
/// also what each field accepts, as JSON Schema keywords in the same nesting (an object's
/// fields under "properties"): minimum/maximum (exclusiveMinimum), enum, maxLength, maxItems.
class SpecOut {
 public:
  static constexpr bool kReading = false;
  explicit SpecOut(nlohmann::json& j, nlohmann::json* constraints = nullptr)
      : j_(j), c_(constraints) {
    if (!j_.is_object()) j_ = nlohmann::json::object();
  }
  bool Has(const char*) const { return true; }
  void Skip(const char*) {}
  [[noreturn]] void Fail(const std::string& key, const std::string& message) const {
    throw SpecError{key, message};
  }
  void Num(const char* key, double& v, Range r = {}) {
    j_[key] = v;
    if (c_) (*c_)[key] = RangeSchema(r);
  }
  void Int(const char* key, int& v, int lo, int hi) {
    j_[key] = v;
    if (c_) (*c_)[key] = {{"minimum", lo}, {"maximum", hi}};
  }
  void U64(const char* key, uint64_t& v) {
    j_[key] = v;
    if (c_) (*c_)[key] = {{"minimum", 0}};
  }
  void Bool(const char* key, bool& v) { j_[key] = v; }
  void Str(const char* key, std::string& v, size_t max_len = 0) {
    j_[key] = v;
    if (c_ && max_len > 0) (*c_)[key] = {{"maxLength", max_len}};
  }
  void NumArray(const char* key, std::vector<double>& v, size_t max_n, Range r = {}) {
    j_[key] = v;
    if (c_) (*c_)[key] = {{"maxItems", max_n}, {"items", RangeSchema(r)}};
  }
  template <typename E>
  void Enum(const char* key, E& v, const EnumNames<E>& names) {
    nlohmann::json all = nlohmann::json::array();
    for (const auto& [n, e] : names) {
      if (e == v) j_[key] = n;
      all.push_back(n);
    }
    if (c_) (*c_)[key] = {{"enum", all}};
  }
  template <typename T, typename F>
  void Object(const char* key, T& v, F visit) {
    SpecOut sub(j_[key], Sub(key));
    visit(sub, v);
  }
  template <typename T, typename F>
  void Optional(const char* key, std::optional<T>& v, F visit) {
    if (!v) return;
    SpecOut sub(j_[key], Sub(key));
    visit(sub, *v);
  }
  template <typename T, typename F>
  void ObjectArray(const char* key, std::vector<T>& v, size_t max_n, F visit) {
    nlohmann::json arr = nlohmann::json::array();
    for (T& e : v) {
      nlohmann::json o = nlohmann::json::object();
      SpecOut sub(o, Sub(key));  // every element accepts the same
      visit(sub, e);
      arr.push_back(std::move(o));
    }
    j_[key] = std::move(arr);
    if (c_) (*c_)[key]["maxItems"] = max_n;
  }
  /// One record is written as an object, several as an array (none: nothing).
  template <typename T, typename F>
  void Records(const char* key, std::vector<T>& v, size_t n, F visit) {
    if (v.empty()) return;
    if (v.size() > 1) return ObjectArray(key, v, n, visit);
    SpecOut sub(j_[key], Sub(key));
    visit(sub, v.front());
  }
  void Finish() const {}

 private:
  nlohmann::json* Sub(const char* key) { return c_ ? &(*c_)[key]["properties"] : nullptr; }
  static nlohmann::json RangeSchema(const Range& r) {
    nlohmann::json f = nlohmann::json::object();
    if (std::isfinite(r.lo)) {
      f["minimum"] = r.lo;
      if (r.lo_open) f["exclusiveMinimum"] = true;
    }
    if (std::isfinite(r.hi)) f["maximum"] = r.hi;
    return f;
  }
  nlohmann::json& j_;
  nlohmann::json* c_;
};

}  // namespace jointlab::server
