// t, u and y out of a MAT file through libmatio: the project's only includer of <matio.h>. The
// checks on the file's bytes that run before libmatio reads them are in mat_damage.cpp.
#include "jointlab/matfile/mat_import.h"

#include <fcntl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <climits>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>

#include <matio.h>

#include "jointlab/matfile/mat_path.h"
#include "jointlab/time_grid.h"
#include "mat_damage.h"

namespace jointlab::matfile {
namespace {

using internal::DamagedCompressedElement;
using internal::kNotMat4;
using internal::Mat4MatrixPastTheEnd;
using internal::SatAdd;
using internal::SatMul;

constexpr size_t kMaxListed = 30;          // variables named in a message, the rest counted
constexpr size_t kMaxFieldsListed = 20;    // fields of one struct named in a message
constexpr size_t kMaxVariables = 100'000;  // top-level variables looked at
constexpr int kMaxDepth = 64;              // nesting of structs and cells measured
constexpr size_t kVariableOverhead = 256;  // bytes libmatio spends per (sub)variable, roughly

// ---- libmatio's log while one import runs: it reports damage only there (a compressed element
// that does not inflate still gives a variable, partly filled).

std::mutex& ImportLock() {
  static std::mutex m;
  return m;
}

std::vector<std::string>* g_log = nullptr;  // under ImportLock()

void Capture(int level, char* message) {
  if (g_log == nullptr || message == nullptr) return;
  if ((level & (MATIO_LOG_LEVEL_ERROR | MATIO_LOG_LEVEL_CRITICAL | MATIO_LOG_LEVEL_WARNING)) == 0)
    return;
  if (g_log->size() < 8) g_log->emplace_back(message);
}

// Routes libmatio's log (and, for MAT 7.3, HDF5's error stack of this thread) into `sink` for
// the scope's life; silent again afterwards.
class LogScope {
 public:
  explicit LogScope(std::vector<std::string>& sink) {
    g_log = &sink;
    Mat_LogInitFunc("jointlab", &Capture);
  }
  ~LogScope() {
    Mat_LogClose();
    g_log = nullptr;
  }
  LogScope(const LogScope&) = delete;
  LogScope& operator=(const LogScope&) = delete;
};

// The first thing libmatio logged, on one line, without the file's name: " (libmatio: ...)".
std::string LogText(const std::vector<std::string>& log, const std::string& file_name) {
  if (log.empty()) return "";
  std::string s = log.front();
  for (size_t p; !file_name.empty() && (p = s.find(file_name)) != std::string::npos;)
    s.replace(p, file_name.size(), "the file");
  s = s.substr(0, s.find('\n'));
  if (s.size() > 200) s = s.substr(0, 200) + "...";
  for (char& c : s)
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f) c = '?';
  return " (libmatio: " + s + ")";
}

// ---- the file libmatio opens by name.

// MAT 7.3 says so in its header (version 0x0200); libmatio then hands the name to HDF5, which
// resolves it and cannot open an anonymous file through /proc/self/fd.
bool LooksLikeMat73(std::string_view b) {
  if (b.size() < 128) return false;
  const auto v0 = static_cast<unsigned char>(b[124]), v1 = static_cast<unsigned char>(b[125]);
  const bool version = (v0 == 0x00 && v1 == 0x02) || (v0 == 0x02 && v1 == 0x00);
  const bool endian = (b[126] == 'I' && b[127] == 'M') || (b[126] == 'M' && b[127] == 'I');
  return version && endian;
}

Status WriteAll(int fd, std::string_view bytes) {
  while (!bytes.empty()) {
    const ssize_t n = ::write(fd, bytes.data(), bytes.size());
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0)
      return Status(StatusCode::kInternal,
                    std::string("cannot hold the MAT file for reading: ") + std::strerror(errno));
    bytes.remove_prefix(static_cast<size_t>(n));
  }
  return Status::Ok();
}

// The bytes under a name: an anonymous in-memory file (/proc/self/fd/N), or a private temporary
// file (mode 0600) that Remove() takes away as soon as libmatio has opened it.
class BodyFile {
 public:
  BodyFile() = default;
  ~BodyFile() {
    Remove();
    if (fd_ >= 0) ::close(fd_);
  }
  BodyFile(const BodyFile&) = delete;
  BodyFile& operator=(const BodyFile&) = delete;

  Status Make(std::string_view bytes, bool need_real_path) {
    if (!need_real_path) {
      fd_ = ::memfd_create("jointlab-mat", MFD_CLOEXEC);
      if (fd_ >= 0) {
        name_ = "/proc/self/fd/" + std::to_string(fd_);
        if (::access(name_.c_str(), R_OK) == 0) return WriteAll(fd_, bytes);
        ::close(fd_);  // no /proc: a temporary file instead
        fd_ = -1;
      }
    }
    const char* dir = std::getenv("TMPDIR");
    std::string path =
        (dir != nullptr && dir[0] == '/' ? std::string(dir) : std::string(P_tmpdir)) +
        "/jointlab-mat-XXXXXX";
    fd_ = ::mkostemp(path.data(), O_CLOEXEC);
    if (fd_ < 0)
      return Status(
          StatusCode::kInternal,
          std::string("cannot make a temporary file for the MAT file: ") + std::strerror(errno));
    temp_ = name_ = path;
    return WriteAll(fd_, bytes);
  }
  const std::string& name() const { return name_; }
  void Remove() {
    if (!temp_.empty()) ::unlink(temp_.c_str());
    temp_.clear();
  }

 private:
  int fd_ = -1;
  std::string name_;
  std::string temp_;  // a temporary file's path until it is removed
};

struct MatCloser {
  void operator()(mat_t* m) const { Mat_Close(m); }
};
struct VarFreer {
  void operator()(matvar_t* v) const { Mat_VarFree(v); }
};
using MatPtr = std::unique_ptr<mat_t, MatCloser>;
using VarPtr = std::unique_ptr<matvar_t, VarFreer>;

// ---- what a variable is, for messages.

size_t Elements(const matvar_t* v) {
  if (v->dims == nullptr || v->rank <= 0) return 0;
  size_t n = 1;
  for (int i = 0; i < v->rank; ++i) n = SatMul(n, v->dims[i]);
  return n;
}

const char* BaseClassName(matio_classes c) {
  switch (c) {
    case MAT_C_EMPTY:
      return "empty";
    case MAT_C_CELL:
      return "cell";
    case MAT_C_STRUCT:
      return "struct";
    case MAT_C_OBJECT:
      return "object";
    case MAT_C_CHAR:
      return "char";
    case MAT_C_SPARSE:
      return "sparse";
    case MAT_C_DOUBLE:
      return "double";
    case MAT_C_SINGLE:
      return "single";
    case MAT_C_INT8:
      return "int8";
    case MAT_C_UINT8:
      return "uint8";
    case MAT_C_INT16:
      return "int16";
    case MAT_C_UINT16:
      return "uint16";
    case MAT_C_INT32:
      return "int32";
    case MAT_C_UINT32:
      return "uint32";
    case MAT_C_INT64:
      return "int64";
    case MAT_C_UINT64:
      return "uint64";
    case MAT_C_FUNCTION:
      return "function_handle";
    case MAT_C_OPAQUE:
      return "opaque object";
  }
  return "unknown class";
}

// "double", "complex single", "logical", "sparse", "struct".
std::string ClassText(const matvar_t* v) {
  std::string s;
  if (v->isComplex) s += "complex ";
  if (v->isLogical)
    s += v->class_type == MAT_C_SPARSE ? "sparse logical" : "logical";
  else
    s += BaseClassName(v->class_type);
  return s;
}

// "double 24841x1", "complex single 3x4", "logical 1x5", "sparse 10x10", "struct 1x1".
std::string Describe(const matvar_t* v) {
  std::string s = ClassText(v);
  if (v->dims != nullptr && v->rank > 0) {
    s += ' ';
    for (int i = 0; i < v->rank; ++i) {
      if (i) s += 'x';
      s += std::to_string(v->dims[i]);
    }
  }
  return s;
}

// A name from the file as a message shows it: printable ASCII, at most 63 characters.
std::string Shown(const char* name) {
  if (name == nullptr) return "?";
  std::string s(name, ::strnlen(name, 64));
  if (s.size() > 63) s = s.substr(0, 63) + "...";
  for (char& c : s)
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f) c = '?';
  return s;
}

// The field names of a struct, "a, b, c" (at most kMaxFieldsListed), or "(none)".
std::string FieldNames(const matvar_t* v) {
  const unsigned n = Mat_VarGetNumberOfFields(const_cast<matvar_t*>(v));
  char* const* names = Mat_VarGetStructFieldnames(v);
  if (n == 0 || names == nullptr) return "(none)";
  std::string s;
  for (unsigned i = 0; i < n && i < kMaxFieldsListed; ++i) {
    if (i) s += ", ";
    s += Shown(names[i]);
  }
  if (n > kMaxFieldsListed) s += ", ... (" + std::to_string(n) + " fields)";
  return s;
}

// The fields of element `element` of a struct with their class and shape: "a (double 1x6), ...".
std::string FieldList(matvar_t* v, size_t element) {
  const unsigned n = Mat_VarGetNumberOfFields(v);
  char* const* names = Mat_VarGetStructFieldnames(v);
  if (n == 0 || names == nullptr) return "none";
  std::string s;
  for (unsigned i = 0; i < n && i < kMaxFieldsListed; ++i) {
    if (i) s += ", ";
    s += Shown(names[i]);
    if (matvar_t* f = Mat_VarGetStructFieldByIndex(v, i, element)) s += " (" + Describe(f) + ")";
  }
  if (n > kMaxFieldsListed) s += ", ... (" + std::to_string(n) + " fields)";
  return s;
}

bool HasField(const matvar_t* v, const std::string& name) {
  const unsigned n = Mat_VarGetNumberOfFields(const_cast<matvar_t*>(v));
  char* const* names = Mat_VarGetStructFieldnames(v);
  for (unsigned i = 0; names != nullptr && i < n; ++i)
    if (names[i] != nullptr && name == names[i]) return true;
  return false;
}

// One line of the file's listing: "qm (double 24841x1)", "rec (struct 1x1: a, b)".
std::string ListingEntry(const matvar_t* v) {
  std::string s = Shown(v->name) + " (" + Describe(v);
  if (v->class_type == MAT_C_STRUCT) s += ": " + FieldNames(v);
  return s + ")";
}

// The in-memory size a variable declares (its data, its sub-variables and libmatio's own
// records of them), from its information alone; SIZE_MAX past kMaxDepth. Stops counting once
// past `limit`.
size_t DeclaredBytes(const matvar_t* v, int depth, size_t limit) {
  if (v == nullptr) return 0;
  if (depth > kMaxDepth) return SIZE_MAX;
  size_t total = kVariableOverhead;
  const size_t n = Elements(v);
  switch (v->class_type) {
    case MAT_C_STRUCT: {
      const size_t m = SatMul(n, Mat_VarGetNumberOfFields(const_cast<matvar_t*>(v)));
      total = SatAdd(total, SatMul(m, sizeof(void*)));
      if (auto* const* fields = static_cast<matvar_t* const*>(v->data))
        for (size_t i = 0; i < m && total <= limit; ++i)
          total = SatAdd(total, DeclaredBytes(fields[i], depth + 1, limit));
      break;
    }
    case MAT_C_CELL: {
      total = SatAdd(total, SatMul(n, sizeof(void*)));
      if (auto* const* cells = static_cast<matvar_t* const*>(v->data))
        for (size_t i = 0; i < n && total <= limit; ++i)
          total = SatAdd(total, DeclaredBytes(cells[i], depth + 1, limit));
      break;
    }
    case MAT_C_SPARSE:
      total = SatAdd(total, v->nbytes);
      break;
    default:
      total =
          SatAdd(total, SatMul(SatMul(n, Mat_SizeOfClass(v->class_type)), v->isComplex ? 2 : 1));
  }
  return total;
}

bool IsRealNumericClass(matio_classes c) {
  switch (c) {
    case MAT_C_DOUBLE:
    case MAT_C_SINGLE:
    case MAT_C_INT8:
    case MAT_C_UINT8:
    case MAT_C_INT16:
    case MAT_C_UINT16:
    case MAT_C_INT32:
    case MAT_C_UINT32:
    case MAT_C_INT64:
    case MAT_C_UINT64:
      return true;
    default:
      return false;
  }
}

// ---- one signal: its path followed through structs and cells to a numeric vector.

// Where a signal's messages go: its field ("u") and the file's listing.
struct Where {
  const std::string& field;
  const std::string& listing;
};

Status Refuse(const Where& w, const std::string& message) {
  return Status::Invalid(w.field, message + "; " + w.listing);
}

// The samples of a signal: sample k is element first + k * stride (column-major) of `var`.
struct Leaf {
  matvar_t* var = nullptr;
  size_t first = 0;
  size_t stride = 1;
  size_t count = 0;
  std::string label;  // "rec.ref_pos_deg[2,:] (double 3x500)"
};

std::string Range(const char* what, size_t n) {
  return n == 0 ? std::string("no ") + what + "s"
                : std::string(what) + "s 0.." + std::to_string(n - 1);
}

// Why a variable that is no numeric array cannot be a signal, with what to do instead.
std::string NotNumeric(const std::string& path, matvar_t* v) {
  const std::string what = path + " (" + Describe(v) + ")";
  if (v->class_type == MAT_C_STRUCT)
    return what + " is a struct, not a numeric vector: choose a field (" + path + ".name); " +
           (Elements(v) == 1 ? "its fields: " + FieldList(v, 0)
                             : "choose an element first, " + path + "{0}.name");
  if (v->class_type == MAT_C_CELL)
    return what + " is a cell array, not a numeric vector: choose an element (" + path +
           "{i}, zero-based)";
  if (v->isComplex) return what + " is complex: a signal needs real numbers";
  if (v->isLogical) return what + " is logical: a signal needs numbers (double, single, integers)";
  if (v->class_type == MAT_C_SPARSE) return what + " is sparse: a signal needs a full array";
  if (v->class_type == MAT_C_CHAR) return what + " is text: a signal needs numbers";
  return what + " is not a numeric array: a signal needs double, single or an integer class";
}

// Follows `p` from its variable `root` (information or data alike) to the signal's samples.
Status Follow(matvar_t* root, const MatPath& p, const Where& w, size_t max_samples, Leaf& leaf) {
  matvar_t* cur = root;
  size_t element = 0;            // the chosen element of a struct array (for the next .field)
  bool chosen = false;           // an element was chosen by {i}
  size_t last = p.steps.size();  // steps through structs and cells; a row or column ends them
  if (last > 0 && (p.steps[last - 1].kind == MatPathStep::Kind::kRow ||
                   p.steps[last - 1].kind == MatPathStep::Kind::kColumn))
    --last;
  for (size_t i = 0; i < last; ++i) {
    const MatPathStep& st = p.steps[i];
    const std::string here = MatPathPrefix(p, i);
    const std::string what = here + " (" + Describe(cur) + ")";
    const size_t n = Elements(cur);
    if (st.kind == MatPathStep::Kind::kField) {
      if (cur->class_type != MAT_C_STRUCT)
        return Refuse(w, what + " is not a struct, so it has no field \"" + st.name + "\"");
      if (!chosen && n != 1)
        return Refuse(w, what + " is a struct array: choose an element first, as " + here + "{0}." +
                             st.name + " (zero-based)");
      if (!HasField(cur, st.name))
        return Refuse(
            w, what + " has no field \"" + st.name + "\"; its fields: " + FieldList(cur, element));
      matvar_t* f = Mat_VarGetStructFieldByName(cur, st.name.c_str(), element);
      if (f == nullptr)
        return Refuse(w, here + "." + st.name + " could not be read: the file is damaged");
      cur = f;
      element = 0;
      chosen = false;
      continue;
    }
    // {i}: an element of a cell array, or of a struct array before a .field.
    const std::string index = std::to_string(st.index);
    if (cur->class_type != MAT_C_CELL && cur->class_type != MAT_C_STRUCT)
      return Refuse(w, what + " is neither a cell array nor a struct array, so {" + index +
                           "} selects nothing");
    if (st.index >= n || st.index > static_cast<size_t>(INT_MAX))
      return Refuse(w, "element " + index + " of " + here + " is out of range: " + what + " has " +
                           Range("element", n) + " (zero-based)");
    if (cur->class_type == MAT_C_STRUCT) {
      if (i + 1 >= last || p.steps[i + 1].kind != MatPathStep::Kind::kField)
        return Refuse(w, "element " + index + " of " + what +
                             " is a struct: follow it with a "
                             "field, as " +
                             here + "{" + index +
                             "}.name; its fields: " + FieldList(cur, st.index));
      element = st.index;
      chosen = true;
      continue;
    }
    matvar_t* c = Mat_VarGetCell(cur, static_cast<int>(st.index));
    if (c == nullptr)
      return Refuse(w, here + "{" + index + "} could not be read: the file is damaged");
    cur = c;
  }

  const bool sliced = last < p.steps.size();
  const std::string path = MatPathPrefix(p, last);
  const std::string what = path + " (" + Describe(cur) + ")";
  if (!IsRealNumericClass(cur->class_type) || cur->isComplex || cur->isLogical)
    return Refuse(w, NotNumeric(path, cur));
  if (Elements(cur) == 0) return Refuse(w, what + " is empty: it has no samples");
  if (cur->rank != 2)
    return Refuse(w, what + " has " + std::to_string(cur->rank) +
                         " dimensions: a signal is a vector, or a row or column of a matrix");
  const size_t rows = cur->dims[0], cols = cur->dims[1];
  leaf = Leaf{cur, 0, 1, 0, p.text + " (" + Describe(cur) + ")"};
  if (sliced) {
    const MatPathStep& st = p.steps[last];
    const bool row = st.kind == MatPathStep::Kind::kRow;
    if (st.index >= (row ? rows : cols))
      return Refuse(w, std::string(row ? "row " : "column ") + std::to_string(st.index) +
                           " is out of range: " + what + " has " +
                           Range(row ? "row" : "column", row ? rows : cols) + " (zero-based)");
    leaf.first = row ? st.index : st.index * rows;
    leaf.stride = row ? rows : 1;
    leaf.count = row ? cols : rows;
  } else {
    if (rows != 1 && cols != 1)
      return Refuse(w, what + " is a matrix, not a vector: choose a row, " + path + "[r,:] (r < " +
                           std::to_string(rows) + "), or a column, " + path + "[:,c] (c < " +
                           std::to_string(cols) + "); indices are zero-based");
    leaf.count = rows * cols;
  }
  if (leaf.count > max_samples)
    return Refuse(w, leaf.label + " has " + std::to_string(leaf.count) + " samples; at most " +
                         std::to_string(max_samples) + " are read per signal");
  return Status::Ok();
}

template <typename T>
void CopySamples(const Leaf& l, std::vector<double>& out) {
  const T* data = static_cast<const T*>(l.var->data);
  out.resize(l.count);
  for (size_t k = 0; k < l.count; ++k) out[k] = static_cast<double>(data[l.first + k * l.stride]);
}

size_t ClassSize(matio_classes c) {
  switch (c) {
    case MAT_C_DOUBLE:
      return sizeof(double);
    case MAT_C_SINGLE:
      return sizeof(float);
    case MAT_C_INT8:
    case MAT_C_UINT8:
      return 1;
    case MAT_C_INT16:
    case MAT_C_UINT16:
      return 2;
    case MAT_C_INT32:
    case MAT_C_UINT32:
      return 4;
    case MAT_C_INT64:
    case MAT_C_UINT64:
      return 8;
    default:
      return 0;
  }
}

// The samples of a leaf of read data, as doubles; every one finite.
Status Samples(const Leaf& l, const Where& w, std::vector<double>& out) {
  const matvar_t* v = l.var;
  const size_t size = ClassSize(v->class_type);
  const size_t needed = SatMul(l.first + (l.count - 1) * l.stride + 1, size);
  if (v->data == nullptr || size == 0 || static_cast<size_t>(v->data_size) != size ||
      v->nbytes < needed)
    return Refuse(w, l.label + " has fewer data than its shape says: the file is damaged");
  switch (v->class_type) {
    case MAT_C_DOUBLE:
      CopySamples<double>(l, out);
      break;
    case MAT_C_SINGLE:
      CopySamples<float>(l, out);
      break;
    case MAT_C_INT8:
      CopySamples<int8_t>(l, out);
      break;
    case MAT_C_UINT8:
      CopySamples<uint8_t>(l, out);
      break;
    case MAT_C_INT16:
      CopySamples<int16_t>(l, out);
      break;
    case MAT_C_UINT16:
      CopySamples<uint16_t>(l, out);
      break;
    case MAT_C_INT32:
      CopySamples<int32_t>(l, out);
      break;
    case MAT_C_UINT32:
      CopySamples<uint32_t>(l, out);
      break;
    case MAT_C_INT64:
      CopySamples<int64_t>(l, out);
      break;
    case MAT_C_UINT64:
      CopySamples<uint64_t>(l, out);
      break;
    default:
      return Refuse(w, l.label + " is not a numeric array");
  }
  for (size_t k = 0; k < out.size(); ++k)
    if (!std::isfinite(out[k]))
      return Refuse(w, l.label + " has " +
                           (std::isnan(out[k]) ? std::string("NaN")
                                               : std::string(out[k] > 0 ? "Inf" : "-Inf")) +
                           " at sample " + std::to_string(k) +
                           " (zero-based): every sample must be a finite number");
  return Status::Ok();
}

std::string VersionName(mat_t* mat) {
  switch (Mat_GetVersion(mat)) {
    case MAT_FT_MAT4:
      return "MAT 4";
    case MAT_FT_MAT5:
      return "MAT 5";
    case MAT_FT_MAT73:
      return "MAT 7.3";
    default:
      return "MAT";
  }
}

std::string Number(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}

// One signal of the selection.
struct Wanted {
  std::string field;  // "t", "u", "y"
  MatPath path;
  Leaf leaf;
  std::vector<double>* out = nullptr;
};

// The time rule of every upload (jointlab/time_grid.h) on t, and the step in `dt`.
Status CheckTime(const std::vector<double>& t, const std::string& label, const Where& w,
                 double& dt) {
  if (dt <= 0) {
    if (t.size() < 2) {
      const std::string field = "dt";
      return Refuse({field, w.listing},
                    label + " has one sample, which cannot give the time step: give dt=SECONDS");
    }
    dt = MeanTimeStep(t);
    if (!(dt > 0))
      return Refuse(w, label + " does not increase: t[0] = " + Number(t.front()) + " s, t[" +
                           std::to_string(t.size() - 1) + "] = " + Number(t.back()) + " s");
  }
  size_t bad = 0;
  if (!OnUniformTimeGrid(t, dt, bad))
    return Refuse(w, label + " breaks the uniform spacing of " + Number(dt) + " s at sample " +
                         std::to_string(bad) + " (zero-based): t = " + Number(t[bad]) +
                         " s, expected " + Number(t[0] + static_cast<double>(bad) * dt) +
                         " s (each t within 1% of dt of t[0] + k*dt; t must increase)");
  return Status::Ok();
}

// A body that is empty or larger than `max_bytes` is refused before libmatio sees it.
Status CheckBodySize(std::string_view bytes, size_t max_bytes) {
  if (bytes.empty())
    return Status::Invalid("", "the body is empty: send the MAT file itself as the body");
  if (bytes.size() > max_bytes)
    return Status::Invalid("", "the MAT file has " + std::to_string(bytes.size()) +
                                   " bytes; at most " + std::to_string(max_bytes) + " are read");
  return Status::Ok();
}

// The refusal of a file libmatio logged damage in while it listed the variables: where it
// stopped (`last`: the last variable it read, "" for none), what it said, and `tail`.
Status Stopped(mat_t* mat, const std::string& last, const std::vector<std::string>& log,
               const std::string& file_name, const std::string& tail) {
  return Status::Invalid("", "the " + VersionName(mat) +
                                 " file is damaged or truncated: libmatio stopped " +
                                 (last.empty() ? std::string("before its first variable")
                                               : "in or after the variable " + last) +
                                 LogText(log, file_name) + tail);
}

// Opens `bytes` with libmatio (the caller holds ImportLock() and captures the log): the checks
// that run before libmatio sees the bytes, the file it opens by name, Mat_Open.
Status OpenMat(std::string_view bytes, std::vector<std::string>& log, BodyFile& file, MatPtr& mat) {
  // A MAT 5 or 7.3 file starts with its text header; anything else libmatio tries as MAT 4,
  // whose first matrix it reads while it opens the file: its headers are checked first.
  if (bytes.substr(0, 6) != "MATLAB" && bytes.substr(0, 4) != "\x89HDF") {
    std::string why;
    const size_t k = Mat4MatrixPastTheEnd(bytes, why);
    if (k == kNotMat4)
      return Status::Invalid("",
                             "the body is not a MAT file that libmatio reads (MATLAB 4, 5 or "
                             "7.3)");
    if (k != SIZE_MAX)
      return Status::Invalid("", "the MAT 4 file is damaged or truncated: its matrix " +
                                     std::to_string(k) +
                                     " (zero-based) reaches past its end: " + why);
  }
  JL_RETURN_IF_ERROR(file.Make(bytes, LooksLikeMat73(bytes)));
  mat.reset(Mat_Open(file.name().c_str(), MAT_ACC_RDONLY));
  file.Remove();
  if (!mat)
    return Status::Invalid("",
                           "the body is not a MAT file that libmatio reads (MATLAB 4, 5 or "
                           "7.3)" +
                               LogText(log, file.name()));
  return Status::Ok();
}

}  // namespace

Status MatSelection::Validate() const {
  if (!std::isfinite(dt) || dt < 0)
    return Status::Invalid("dt", "must be a finite number >= 0 (seconds; 0: the spacing of t)");
  if (t.empty() && !(dt > 0))
    return Status::Invalid("t",
                           "is required: the path of the time vector in the file (e.g. "
                           "t=t), unless dt=SECONDS gives the time step");
  if (!t.empty()) JL_RETURN_IF_ERROR(ParseMatPath(t, "t").status());
  if (u.empty())
    return Status::Invalid("u",
                           "is required: the path of the input signal in the file (e.g. "
                           "u=qg, u=rec.ref_pos_deg[2,:])");
  JL_RETURN_IF_ERROR(ParseMatPath(u, "u").status());
  if (y.empty())
    return Status::Invalid("y",
                           "is required: the path of the output signal in the file (e.g. "
                           "y=qm, y=rec.act_pos_se_deg)");
  JL_RETURN_IF_ERROR(ParseMatPath(y, "y").status());
  if (keep.size() > kMaxKept)
    return Status::Invalid("keep", "names " + std::to_string(keep.size()) + " signals; at most " +
                                       std::to_string(kMaxKept) + " are kept beside u and y");
  for (const std::string& k : keep) {
    if (k.empty()) return Status::Invalid("keep", "has an empty path");
    JL_RETURN_IF_ERROR(ParseMatPath(k, "keep").status());
  }
  if (max_bytes == 0) return Status::Invalid("max_bytes", "must be > 0");
  if (max_samples == 0) return Status::Invalid("max_samples", "must be > 0");
  if (max_variable_bytes == 0) return Status::Invalid("max_variable_bytes", "must be > 0");
  return Status::Ok();
}

Result<MatSignals> ReadMatSignals(std::string_view bytes, const MatSelection& sel) {
  JL_RETURN_IF_ERROR(sel.Validate());
  JL_RETURN_IF_ERROR(CheckBodySize(bytes, sel.max_bytes));
  MatSignals out;
  std::vector<Wanted> wanted;
  if (!sel.t.empty()) wanted.push_back({"t", *ParseMatPath(sel.t, "t"), {}, &out.t});
  wanted.push_back({"u", *ParseMatPath(sel.u, "u"), {}, &out.u});
  wanted.push_back({"y", *ParseMatPath(sel.y, "y"), {}, &out.y});
  out.kept.resize(sel.keep.size());  // sized once: the pointers below stay valid
  for (size_t i = 0; i < sel.keep.size(); ++i) {
    out.kept[i].first = sel.keep[i];
    wanted.push_back({"keep", *ParseMatPath(sel.keep[i], "keep"), {}, &out.kept[i].second});
  }

  std::lock_guard<std::mutex> lock(ImportLock());
  std::vector<std::string> log;
  LogScope log_scope(log);
  BodyFile file;
  MatPtr mat;
  JL_RETURN_IF_ERROR(OpenMat(bytes, log, file, mat));

  // Every top-level variable's information (no data): the listing for messages, and the
  // information of the variables the paths start from.
  std::vector<std::string> entries;
  std::map<std::string, VarPtr> info;
  for (const Wanted& w : wanted) info[w.path.variable] = nullptr;
  size_t count = 0;                // named variables
  std::string last_entry;          // the last one libmatio read
  std::vector<std::string> names;  // of every element, in the file's order ("" for no name)
  for (size_t seen = 0; seen < kMaxVariables; ++seen) {
    VarPtr v(Mat_VarReadNextInfo(mat.get()));
    if (!v) break;
    names.push_back(v->name != nullptr ? v->name : "");
    if (v->name == nullptr) continue;
    ++count;
    last_entry = ListingEntry(v.get());
    if (entries.size() < kMaxListed) entries.push_back(last_entry);
    auto it = info.find(v->name);
    if (it != info.end() && !it->second) it->second = std::move(v);
  }
  std::string listing = count == 0 ? "the file holds no variables" : "the file holds: ";
  for (size_t i = 0; i < entries.size(); ++i) listing += (i ? ", " : "") + entries[i];
  if (count > entries.size()) listing += ", ... (" + std::to_string(count) + " variables)";
  if (!log.empty())  // the file as a whole: libmatio stopped in its last variable or past it
    return Stopped(mat.get(), last_entry, log, file.name(), "; " + listing);

  if (Mat_GetVersion(mat.get()) == MAT_FT_MAT5) {
    std::string why;
    const size_t k = DamagedCompressedElement(bytes, sel.max_variable_bytes, why);
    if (k != SIZE_MAX) {
      // Element k is the k-th variable libmatio listed, when it got that far.
      std::string field, what = "element " + std::to_string(k) + " (zero-based)";
      if (k < names.size() && !names[k].empty()) {
        what = "variable " + Shown(names[k].c_str());
        for (const Wanted& w : wanted)
          if (field.empty() && w.path.variable == names[k]) field = w.field;
      }
      return Status::Invalid(field,
                             "the MAT 5 file is damaged or truncated: the compressed "
                             "data of its " +
                                 what + " are not one whole zlib stream (" + why +
                                 "; libmatio does not check the stream's end "
                                 "and checksum); " +
                                 listing);
    }
  }

  // Each path on the information first: a wrong name, class, shape or index costs no data.
  for (Wanted& w : wanted) {
    const Where where{w.field, listing};
    matvar_t* root = info[w.path.variable].get();
    if (root == nullptr)
      return Refuse(where, "no variable \"" + w.path.variable + "\" in the file");
    JL_RETURN_IF_ERROR(Follow(root, w.path, where, sel.max_samples, w.leaf));
    const size_t declared = DeclaredBytes(root, 0, sel.max_variable_bytes);
    if (declared > sel.max_variable_bytes)
      return Refuse(where, "variable " + w.path.variable + " (" + Describe(root) + ") needs " +
                               (declared == SIZE_MAX ? std::string("too many")
                                                     : "at least " + std::to_string(declared)) +
                               " bytes in memory; at most " +
                               std::to_string(sel.max_variable_bytes) +
                               " are read (libmatio reads a variable whole)");
  }

  // Then the data: each variable the paths start from read once, whole.
  std::map<std::string, VarPtr> data;
  for (Wanted& w : wanted) {
    const Where where{w.field, listing};
    VarPtr& var = data[w.path.variable];
    if (!var) {
      var.reset(Mat_VarRead(mat.get(), w.path.variable.c_str()));
      if (!var || !log.empty())
        return Refuse(where, "variable " + w.path.variable + " (" +
                                 Describe(info[w.path.variable].get()) +
                                 ") cannot be read: the file is damaged or truncated" +
                                 LogText(log, file.name()));
    }
    JL_RETURN_IF_ERROR(Follow(var.get(), w.path, where, sel.max_samples, w.leaf));
    JL_RETURN_IF_ERROR(Samples(w.leaf, where, *w.out));
  }

  // One length for all; the time on its grid.
  const Wanted& u =
      *std::find_if(wanted.begin(), wanted.end(), [](const Wanted& w) { return w.field == "u"; });
  const Wanted& y =
      *std::find_if(wanted.begin(), wanted.end(), [](const Wanted& w) { return w.field == "y"; });
  for (const Wanted& w : wanted)
    if (w.out->size() != out.u.size())
      return Refuse({w.field, listing},
                    w.leaf.label + " has " + std::to_string(w.out->size()) + " samples, but u = " +
                        u.leaf.label + " has " + std::to_string(out.u.size()) +
                        (w.field == "keep" ? ": a kept signal needs the length of u"
                                           : ": t, u and y need one length"));
  out.dt = sel.dt;
  std::string t_label;
  if (sel.t.empty()) {
    out.t.resize(out.u.size());
    for (size_t k = 0; k < out.t.size(); ++k) out.t[k] = static_cast<double>(k) * sel.dt;
    t_label = "k * " + Number(sel.dt) + " s";
  } else {
    t_label = wanted.front().leaf.label;
    JL_RETURN_IF_ERROR(CheckTime(out.t, t_label, {"t", listing}, out.dt));
  }
  out.description = VersionName(mat.get()) + " file; t = " + t_label + ", u = " + u.leaf.label +
                    ", y = " + y.leaf.label;
  for (const Wanted& w : wanted)
    if (w.field == "keep") out.description += ", kept " + w.leaf.label;
  return out;
}

}  // namespace jointlab::matfile

namespace jointlab::matfile {
namespace {

// Whether a path can name `name`: a MATLAB identifier (a letter, then letters, digits, _).
bool Nameable(const char* name) {
  if (name == nullptr || !std::isalpha(static_cast<unsigned char>(name[0]))) return false;
  for (const char* c = name; *c; ++c)
    if (!std::isalnum(static_cast<unsigned char>(*c)) && *c != '_') return false;
  return true;
}

// Adds `v` at `path`, then (a 1x1 struct, not too deep) its fields; a variable or field whose
// name no path can give is left out, with what it holds.
void ListInto(const matvar_t* v, const std::string& path, int depth, MatListing& out) {
  ++out.total;
  if (out.variables.size() < kMaxListedVariables) {
    MatVariable e;
    e.path = path;
    e.klass = ClassText(v);
    for (int i = 0; v->dims != nullptr && i < v->rank; ++i)
      e.dims.push_back(static_cast<uint64_t>(v->dims[i]));
    e.numeric = IsRealNumericClass(v->class_type) && !v->isComplex && !v->isLogical && v->rank == 2;
    out.variables.push_back(std::move(e));
  }
  if (v->class_type != MAT_C_STRUCT || Elements(v) != 1 || depth >= kMaxListedDepth) return;
  const unsigned n = Mat_VarGetNumberOfFields(const_cast<matvar_t*>(v));
  char* const* names = Mat_VarGetStructFieldnames(v);
  for (unsigned i = 0; names != nullptr && i < n; ++i) {
    const matvar_t* f = Mat_VarGetStructFieldByIndex(const_cast<matvar_t*>(v), i, 0);
    if (f == nullptr || !Nameable(names[i])) continue;
    ListInto(f, path + "." + names[i], depth + 1, out);
  }
}

}  // namespace

Result<MatListing> ListMatVariables(std::string_view bytes, size_t max_bytes) {
  JL_RETURN_IF_ERROR(CheckBodySize(bytes, max_bytes));
  std::lock_guard<std::mutex> lock(ImportLock());
  std::vector<std::string> log;
  LogScope log_scope(log);
  BodyFile file;
  MatPtr mat;
  JL_RETURN_IF_ERROR(OpenMat(bytes, log, file, mat));
  MatListing out;
  out.format = VersionName(mat.get());
  std::string last;
  for (size_t seen = 0; seen < kMaxVariables; ++seen) {
    VarPtr v(Mat_VarReadNextInfo(mat.get()));
    if (!v) break;
    if (v->name == nullptr) continue;
    last = ListingEntry(v.get());
    if (Nameable(v->name)) ListInto(v.get(), v->name, 0, out);
  }
  if (!log.empty()) return Stopped(mat.get(), last, log, file.name(), "");
  return out;
}

}  // namespace jointlab::matfile
