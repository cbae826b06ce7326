#include "spec_io.h"

namespace jointlab::server {

SpecIn::SpecIn(const nlohmann::json* j, std::string path) : j_(j), path_(std::move(path)) {}

std::string SpecIn::PathOf(const std::string& key) const {
  return path_.empty() ? key : path_ + "." + key;
}

bool SpecIn::Has(const char* key) const {
  return j_ && j_->contains(key);
}

void SpecIn::Fail(const std::string& key, const std::string& message) const {
  throw SpecError{PathOf(key), message};
}

const nlohmann::json* SpecIn::Field(const char* key) {
  seen_.insert(key);
  if (!j_) return nullptr;
  auto it = j_->find(key);
  if (it == j_->end()) return nullptr;
  return &*it;
}

void SpecIn::Num(const char* key, double& v, Range r) {
  const nlohmann::json* f = Field(key);
  if (!f) return;
  if (!f->is_number()) Fail(key, "must be a number");
  const double x = f->get<double>();
  if (!std::isfinite(x)) Fail(key, "must be a finite number");
  if (x < r.lo || (r.lo_open && x == r.lo) || x > r.hi) Fail(key, "must be " + r.Text());
  v = x;
}

void SpecIn::Int(const char* key, int& v, int lo, int hi) {
  const nlohmann::json* f = Field(key);
  if (!f) return;
  const std::string msg = "must be an integer in " + std::to_string(lo) + ".." + std::to_string(hi);
  if (!f->is_number()) Fail(key, msg);
  const double x = f->get<double>();
  if (!std::isfinite(x) || x != std::floor(x) || x < lo || x > hi) Fail(key, msg);
  v = static_cast<int>(x);
}

void SpecIn::U64(const char* key, uint64_t& v) {
  const nlohmann::json* f = Field(key);
  if (!f) return;
  if (f->is_number_unsigned()) {
    v = f->get<uint64_t>();
    return;
  }
  if (f->is_number_integer() && f->get<int64_t>() >= 0) {
    v = static_cast<uint64_t>(f->get<int64_t>());
    return;
  }
  Fail(key, "must be a non-negative integer");
}

void SpecIn::Bool(const char* key, bool& v) {
  const nlohmann::json* f = Field(key);
  if (!f) return;
  if (!f->is_boolean()) Fail(key, "must be true or false");
  v = f->get<bool>();
}

void SpecIn::Str(const char* key, std::string& v, size_t max_len) {
  const nlohmann::json* f = Field(key);
  if (!f) return;
  if (!f->is_string()) Fail(key, "must be a string");
  const std::string& s = f->get_ref<const std::string&>();
  if (s.size() > max_len) Fail(key, "must be at most " + std::to_string(max_len) + " characters");
  v = s;
}

void SpecIn::NumArray(const char* key, std::vector<double>& v, size_t max_n, Range r) {
  const nlohmann::json* f = Field(key);
  if (!f) return;
  if (!f->is_array()) Fail(key, "must be an array of numbers");
  if (f->size() > max_n) Fail(key, "must hold at most " + std::to_string(max_n) + " values");
  v.clear();
  v.reserve(f->size());
  for (size_t i = 0; i < f->size(); ++i) {
    const nlohmann::json& e = (*f)[i];
    const std::string p = PathOf(key) + "[" + std::to_string(i) + "]";
    if (!e.is_number()) throw SpecError{p, "must be a number"};
    const double x = e.get<double>();
    if (!std::isfinite(x)) throw SpecError{p, "must be a finite number"};
    if (x < r.lo || (r.lo_open && x == r.lo) || x > r.hi) throw SpecError{p, "must be " + r.Text()};
    v.push_back(x);
  }
}

void SpecIn::Finish() const {
  if (!j_) return;
  for (auto it = j_->begin(); it != j_->end(); ++it) {
    if (seen_.count(it.key())) continue;
    std::string known;
    for (const std::string& k : seen_) known += (known.empty() ? "" : ", ") + k;
    throw SpecError{PathOf(it.key()), "unknown field (known here: " + known + ")"};
  }
}

}  // namespace jointlab::server
