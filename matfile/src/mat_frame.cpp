// The request and result frames of a MAT import in a child process (mat_frame.h).
#include "jointlab/matfile/mat_frame.h"

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <limits>
#include <vector>

namespace jointlab::matfile {
namespace {

constexpr std::string_view kRequestMagic = "JLMATRQ2";
constexpr std::string_view kResultMagic = "JLMATRS2";
constexpr std::string_view kListRequestMagic = "JLMATLS1";
constexpr std::string_view kListResultMagic = "JLMATLR1";
constexpr size_t kMaxClass = 64;               // a listed variable's class text, bytes
constexpr size_t kMaxRank = 32;                // a listed variable's dimensions
constexpr size_t kMaxPath = 64 * 1024;         // a selection path, bytes
constexpr size_t kMaxDescription = 64 * 1024;  // the description, bytes
constexpr size_t kMaxMessage = 1024 * 1024;    // an error's message or field, bytes

void PutU64(std::string& out, uint64_t v) {
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
void PutU32(std::string& out, uint32_t v) {
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}
void PutF64(std::string& out, double v) {
  uint64_t bits = 0;
  std::memcpy(&bits, &v, sizeof bits);
  PutU64(out, bits);
}
void PutStr(std::string& out, std::string_view s) {
  PutU32(out, static_cast<uint32_t>(s.size()));
  out.append(s);
}
void PutDoubles(std::string& out, const std::vector<double>& v) {
  for (double d : v) PutF64(out, d);
}

// Reads a frame front to back; every read checks the bytes that remain.
class Reader {
 public:
  explicit Reader(std::string_view s) : s_(s) {}
  bool Magic(std::string_view m) {
    if (s_.size() - pos_ < m.size() || s_.substr(pos_, m.size()) != m) return false;
    pos_ += m.size();
    return true;
  }
  bool U64(uint64_t& v) {
    if (s_.size() - pos_ < 8) return false;
    v = 0;
    for (int i = 0; i < 8; ++i)
      v |= uint64_t{static_cast<unsigned char>(s_[pos_ + static_cast<size_t>(i)])} << (8 * i);
    pos_ += 8;
    return true;
  }
  bool U32(uint32_t& v) {
    if (s_.size() - pos_ < 4) return false;
    v = 0;
    for (int i = 0; i < 4; ++i)
      v |= uint32_t{static_cast<unsigned char>(s_[pos_ + static_cast<size_t>(i)])} << (8 * i);
    pos_ += 4;
    return true;
  }
  bool U8(uint8_t& v) {
    if (s_.size() - pos_ < 1) return false;
    v = static_cast<uint8_t>(s_[pos_++]);
    return true;
  }
  bool F64(double& v) {
    uint64_t bits = 0;
    if (!U64(bits)) return false;
    std::memcpy(&v, &bits, sizeof v);
    return true;
  }
  // A string of at most `max` bytes; `too_long` tells a length over it from a truncation.
  bool Str(std::string& v, size_t max, bool& too_long) {
    uint32_t n = 0;
    if (!U32(n)) return false;
    if (n > max) {
      too_long = true;
      return false;
    }
    if (s_.size() - pos_ < n) return false;
    v.assign(s_.substr(pos_, n));
    pos_ += n;
    return true;
  }
  bool View(size_t n, std::string_view& v) {
    if (s_.size() - pos_ < n) return false;
    v = s_.substr(pos_, n);
    pos_ += n;
    return true;
  }
  bool Doubles(size_t n, std::vector<double>& v) {
    if ((s_.size() - pos_) / 8 < n) return false;
    v.resize(n);
    for (double& d : v) F64(d);
    return true;
  }
  size_t left() const { return s_.size() - pos_; }

 private:
  std::string_view s_;
  size_t pos_ = 0;
};

}  // namespace

Status MatLimitError(const std::string& which) {
  return Status::Invalid("",
                         "the MAT file could not be read within the limits of an import: " + which);
}

std::string EncodeMatRequestHead(size_t n, const MatSelection& sel) {
  std::string out;
  out.append(kRequestMagic);
  PutStr(out, sel.t);
  PutStr(out, sel.u);
  PutStr(out, sel.y);
  PutU32(out, static_cast<uint32_t>(sel.keep.size()));
  for (const std::string& k : sel.keep) PutStr(out, k);
  PutF64(out, sel.dt);
  PutU64(out, sel.max_bytes);
  PutU64(out, sel.max_samples);
  PutU64(out, sel.max_variable_bytes);
  PutU64(out, n);
  return out;
}

std::string EncodeMatRequest(std::string_view bytes, const MatSelection& sel) {
  std::string out = EncodeMatRequestHead(bytes.size(), sel);
  out.append(bytes);
  return out;
}

std::string EncodeMatListRequestHead(size_t n, size_t max_bytes) {
  std::string out;
  out.append(kListRequestMagic);
  PutU64(out, max_bytes);
  PutU64(out, n);
  return out;
}

std::string EncodeMatListRequest(std::string_view bytes, size_t max_bytes) {
  std::string out = EncodeMatListRequestHead(bytes.size(), max_bytes);
  out.append(bytes);
  return out;
}

size_t MaxMatRequestBytes(size_t max_file_bytes) {
  return kRequestMagic.size() + (3 + kMaxKept) * (4 + kMaxPath) + 4 + 5 * 8 + max_file_bytes;
}

Status DecodeMatRequest(std::string_view frame, size_t max_file_bytes, MatRequest& out) {
  Reader r(frame);
  const auto bad = [](const std::string& why) {
    return Status::Invalid("", "the MAT import request " + why);
  };
  if (r.Magic(kListRequestMagic)) {
    out.list = true;
    uint64_t max_bytes = 0, n = 0;
    if (!r.U64(max_bytes) || !r.U64(n)) return bad("is truncated");
    if (n > max_file_bytes)
      return bad("holds a MAT file of " + std::to_string(n) + " bytes; at most " +
                 std::to_string(max_file_bytes) + " are read");
    if (max_bytes > std::numeric_limits<size_t>::max()) return bad("has a bound out of range");
    out.sel.max_bytes = static_cast<size_t>(max_bytes);
    if (!r.View(static_cast<size_t>(n), out.bytes)) return bad("is truncated");
    if (r.left() != 0) return bad("has " + std::to_string(r.left()) + " bytes after its end");
    return Status::Ok();
  }
  if (!r.Magic(kRequestMagic)) return bad("does not start with its magic");
  bool too_long = false;
  for (std::string* path : {&out.sel.t, &out.sel.u, &out.sel.y})
    if (!r.Str(*path, kMaxPath, too_long))
      return bad(too_long ? "has a path longer than 64 KiB" : "is truncated");
  uint32_t kept = 0;
  if (!r.U32(kept)) return bad("is truncated");
  if (kept > kMaxKept) return bad("keeps " + std::to_string(kept) + " signals; at most 16");
  out.sel.keep.resize(kept);
  for (std::string& path : out.sel.keep)
    if (!r.Str(path, kMaxPath, too_long))
      return bad(too_long ? "has a path longer than 64 KiB" : "is truncated");
  uint64_t max_bytes = 0, max_samples = 0, max_variable = 0, n = 0;
  if (!r.F64(out.sel.dt) || !r.U64(max_bytes) || !r.U64(max_samples) || !r.U64(max_variable) ||
      !r.U64(n))
    return bad("is truncated");
  if (n > max_file_bytes)
    return bad("holds a MAT file of " + std::to_string(n) + " bytes; at most " +
               std::to_string(max_file_bytes) + " are read");
  constexpr uint64_t kMax = std::numeric_limits<size_t>::max();
  if (max_bytes > kMax || max_samples > kMax || max_variable > kMax)
    return bad("has a bound out of range");
  out.sel.max_bytes = static_cast<size_t>(max_bytes);
  out.sel.max_samples = static_cast<size_t>(max_samples);
  out.sel.max_variable_bytes = static_cast<size_t>(max_variable);
  if (!r.View(static_cast<size_t>(n), out.bytes)) return bad("is truncated");
  if (r.left() != 0) return bad("has " + std::to_string(r.left()) + " bytes after its end");
  return Status::Ok();
}

namespace {
// The error part of a result frame (after its magic): 0, code, field, message.
void PutError(std::string& out, const Status& st) {
  out.push_back(0);
  PutU32(out, static_cast<uint32_t>(st.code()));
  PutStr(out, std::string_view(st.field()).substr(0, kMaxMessage));
  PutStr(out, std::string_view(st.message()).substr(0, kMaxMessage));
}

// Reads the error part after the 0 (`bad` names what is wrong with the frame).
template <typename Bad>
Status ReadError(Reader& r, const Bad& bad) {
  bool too_long = false;
  uint32_t code = 0;
  std::string field, message;
  if (!r.U32(code) || !r.Str(field, kMaxMessage, too_long) ||
      !r.Str(message, kMaxMessage, too_long))
    return bad(too_long ? "has an error message longer than 1 MiB" : "is truncated");
  if (r.left() != 0) return bad("has bytes after its end");
  if (code == 0 || code > static_cast<uint32_t>(StatusCode::kDiverged))
    return bad("has an unknown status code " + std::to_string(code));
  return Status(static_cast<StatusCode>(code), std::move(message), std::move(field));
}
}  // namespace

std::string EncodeMatResult(const Result<MatSignals>& res) {
  std::string out;
  out.append(kResultMagic);
  if (!res.ok()) {
    PutError(out, res.status());
    return out;
  }
  const MatSignals& m = *res;
  out.reserve(kResultMagic.size() + 32 + m.description.size() +
              8 * (m.t.size() + m.u.size() + m.y.size() + m.kept.size() * m.u.size()));
  out.push_back(1);
  PutF64(out, m.dt);
  PutStr(out, std::string_view(m.description).substr(0, kMaxDescription));
  PutU64(out, m.t.size());
  PutDoubles(out, m.t);
  PutDoubles(out, m.u);
  PutDoubles(out, m.y);
  PutU32(out, static_cast<uint32_t>(m.kept.size()));
  for (const auto& [path, v] : m.kept) {
    PutStr(out, path);
    PutDoubles(out, v);
  }
  return out;
}

size_t MaxMatResultBytes(size_t max_samples, size_t kept) {
  // magic, ok, dt, description, n, three signals, the kept ones with their paths; an error
  // frame is smaller than 2 MiB + 64.
  const size_t signals = (3 + kept) * 8 * max_samples + kResultMagic.size() + 1 + 8 + 4 +
                         kMaxDescription + 8 + 4 + kept * (4 + kMaxPath);
  return std::max(signals, kResultMagic.size() + 1 + 4 + 2 * (4 + kMaxMessage));
}

Result<MatSignals> DecodeMatResult(std::string_view frame, size_t max_samples) {
  Reader r(frame);
  const auto bad = [](const std::string& why) {
    return Status(StatusCode::kInternal, "the MAT import's result " + why);
  };
  uint8_t ok = 0;
  if (!r.Magic(kResultMagic)) return bad("does not start with its magic");
  if (!r.U8(ok)) return bad("is truncated");
  bool too_long = false;
  if (ok == 0) return ReadError(r, bad);
  if (ok != 1) return bad("has neither signals nor an error");
  MatSignals m;
  uint64_t n = 0;
  if (!r.F64(m.dt) || !r.Str(m.description, kMaxDescription, too_long) || !r.U64(n))
    return bad(too_long ? "has a description longer than 64 KiB" : "is truncated");
  if (n > max_samples)
    return bad("has " + std::to_string(n) + " samples per signal; at most " +
               std::to_string(max_samples) + " are read");
  const size_t count = static_cast<size_t>(n);
  if (!r.Doubles(count, m.t) || !r.Doubles(count, m.u) || !r.Doubles(count, m.y))
    return bad("is truncated");
  uint32_t kept = 0;
  if (!r.U32(kept)) return bad("is truncated");
  if (kept > kMaxKept) return bad("keeps " + std::to_string(kept) + " signals; at most 16");
  m.kept.resize(kept);
  for (auto& [path, v] : m.kept)
    if (!r.Str(path, kMaxPath, too_long) || !r.Doubles(count, v))
      return bad(too_long ? "has a path longer than 64 KiB" : "is truncated");
  if (r.left() != 0) return bad("has bytes after its end");
  return m;
}

std::string EncodeMatListResult(const Result<MatListing>& res) {
  std::string out;
  out.append(kListResultMagic);
  if (!res.ok()) {
    PutError(out, res.status());
    return out;
  }
  const MatListing& l = *res;
  out.push_back(1);
  PutStr(out, std::string_view(l.format).substr(0, kMaxClass));
  PutU64(out, l.total);
  const size_t n = std::min(l.variables.size(), kMaxListedVariables);
  PutU32(out, static_cast<uint32_t>(n));
  for (size_t i = 0; i < n; ++i) {
    const MatVariable& v = l.variables[i];
    PutStr(out, std::string_view(v.path).substr(0, kMaxPath));
    PutStr(out, std::string_view(v.klass).substr(0, kMaxClass));
    const size_t rank = std::min(v.dims.size(), kMaxRank);
    PutU32(out, static_cast<uint32_t>(rank));
    for (size_t d = 0; d < rank; ++d) PutU64(out, v.dims[d]);
    out.push_back(v.numeric ? 1 : 0);
  }
  return out;
}

size_t MaxMatListResultBytes() {
  const size_t entry = 4 + kMaxPath + 4 + kMaxClass + 4 + 8 * kMaxRank + 1;
  const size_t listing =
      kListResultMagic.size() + 1 + 4 + kMaxClass + 8 + 4 + kMaxListedVariables * entry;
  return std::max(listing, kListResultMagic.size() + 1 + 4 + 2 * (4 + kMaxMessage));
}

Result<MatListing> DecodeMatListResult(std::string_view frame) {
  Reader r(frame);
  const auto bad = [](const std::string& why) {
    return Status(StatusCode::kInternal, "the MAT listing's result " + why);
  };
  uint8_t ok = 0;
  if (!r.Magic(kListResultMagic)) return bad("does not start with its magic");
  if (!r.U8(ok)) return bad("is truncated");
  if (ok == 0) return ReadError(r, bad);
  if (ok != 1) return bad("has neither a listing nor an error");
  MatListing l;
  bool too_long = false;
  uint32_t n = 0;
  if (!r.Str(l.format, kMaxClass, too_long) || !r.U64(l.total) || !r.U32(n))
    return bad("is truncated");
  if (n > kMaxListedVariables)
    return bad("lists " + std::to_string(n) + " variables; at most " +
               std::to_string(kMaxListedVariables));
  l.variables.resize(n);
  for (MatVariable& v : l.variables) {
    uint32_t rank = 0;
    uint8_t numeric = 0;
    if (!r.Str(v.path, kMaxPath, too_long) || !r.Str(v.klass, kMaxClass, too_long) || !r.U32(rank))
      return bad(too_long ? "has a path or class too long" : "is truncated");
    if (rank > kMaxRank) return bad("has a variable of rank " + std::to_string(rank));
    v.dims.resize(rank);
    for (uint64_t& d : v.dims)
      if (!r.U64(d)) return bad("is truncated");
    if (!r.U8(numeric) || numeric > 1) return bad("is truncated");
    v.numeric = numeric == 1;
  }
  if (r.left() != 0) return bad("has bytes after its end");
  return l;
}

}  // namespace jointlab::matfile
