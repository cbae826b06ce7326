// Fuzz target: MAT-file uploads and listings (matfile/: libmatio in memory) and the frames a MAT
// import's child process reads and writes. Every input is either read into a consistent record
// (listed into a consistent listing, whose signals read or are refused) or refused with
// kInvalidArgument and a message; a request or result frame of either kind decodes or is
// refused, and what decodes encodes back to the same bytes.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

#include "jointlab/matfile/mat_frame.h"
#include "jointlab/matfile/mat_import.h"

namespace {

using jointlab::StatusCode;
using jointlab::matfile::MatSelection;

void CheckRead(std::string_view bytes, MatSelection sel) {
  sel.max_variable_bytes = size_t{16} << 20;  // libFuzzer's memory limit, not the server's
  sel.max_samples = 1'000'000;
  auto r = jointlab::matfile::ReadMatSignals(bytes, sel);
  if (!r.ok()) {
    if (r.status().code() != StatusCode::kInvalidArgument || r.status().message().empty())
      __builtin_trap();
    return;
  }
  const size_t n = r->u.size();
  if (n == 0 || r->t.size() != n || r->y.size() != n || r->kept.size() != sel.keep.size())
    __builtin_trap();
  for (const auto& [path, v] : r->kept)
    if (v.size() != n) __builtin_trap();
  if (!(r->dt > 0) || !std::isfinite(r->dt)) __builtin_trap();
  for (size_t k = 0; k < n; ++k)
    if (!std::isfinite(r->u[k]) || !std::isfinite(r->y[k]) || !std::isfinite(r->t[k]))
      __builtin_trap();
}

// A listing is consistent, and the first signals it offers read as a record or are refused.
void CheckList(std::string_view bytes) {
  auto l = jointlab::matfile::ListMatVariables(bytes, size_t{1} << 20);
  if (!l.ok()) {
    if (l.status().code() != StatusCode::kInvalidArgument || l.status().message().empty())
      __builtin_trap();
    return;
  }
  if (l->variables.size() > jointlab::matfile::kMaxListedVariables ||
      l->total < l->variables.size() || l->format.empty())
    __builtin_trap();
  int tried = 0;
  for (const auto& v : l->variables) {
    if (v.path.empty() || (v.numeric && v.dims.size() != 2)) __builtin_trap();
    if (!v.numeric || tried >= 2 || v.dims[0] * v.dims[1] == 0) continue;
    ++tried;
    MatSelection s;
    s.u = s.y = v.path + (v.dims[0] > 1 && v.dims[1] > 1 ? "[0,:]" : "");
    s.dt = 1e-3;
    CheckRead(bytes, s);
  }
}

MatSelection Sel(const char* t, const char* u, const char* y, double dt = 0) {
  MatSelection s;
  s.t = t;
  s.u = u;
  s.y = y;
  s.dt = dt;
  return s;
}

}  // namespace

// libmatio sizes some allocations by the file's header fields before anything of ours can check
// them. The server reads MAT files in a child process whose address space is limited, where such
// an allocation fails (NULL) and the import is refused: this target makes an allocation of more
// than 32 MiB (no input of 64 KiB needs one; libFuzzer takes 20 MiB at its start) fail the same way
// (ASan returns NULL) instead of aborting the fuzzer.
extern "C" const char* __asan_default_options() {
  return "allocator_may_return_null=1:max_allocation_size_mb=32";
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);
  CheckRead(bytes, Sel("t", "u", "y"));
  CheckRead(bytes, Sel("", "x[:,0]", "x[:,1]", 1e-3));
  MatSelection nested = Sel("rec.t", "rec.u", "runs{0}.y");
  nested.keep = {"y", "rec.f[1,:]"};
  CheckRead(bytes, nested);
  CheckList(bytes);
  // The child's frames: the same bytes as a request (either kind) and as a result (either).
  jointlab::matfile::MatRequest req;
  if (jointlab::matfile::DecodeMatRequest(bytes, size_t{1} << 20, req).ok() &&
      (req.list ? jointlab::matfile::EncodeMatListRequest(req.bytes, req.sel.max_bytes)
                : jointlab::matfile::EncodeMatRequest(req.bytes, req.sel)) != bytes)
    __builtin_trap();
  auto res = jointlab::matfile::DecodeMatResult(bytes, 100000);
  if (res.ok() && jointlab::matfile::EncodeMatResult(res) != bytes) __builtin_trap();
  auto listing = jointlab::matfile::DecodeMatListResult(bytes);
  if (listing.ok() && jointlab::matfile::EncodeMatListResult(listing) != bytes) __builtin_trap();
  return 0;
}
