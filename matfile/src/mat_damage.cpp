#include "mat_damage.h"

#include <zlib.h>

#include <algorithm>
#include <cstring>
#include <vector>

namespace jointlab::matfile::internal {
namespace {

// ---- MAT 5's compressed elements inflated to their end: libmatio inflates only the bytes it
// needs and never reaches zlib's checksum, so damage that still decodes would pass unseen. Only
// the top-level element tags (type, byte count) are looked at, the way libmatio steps through
// them; the data is libmatio's to read.

constexpr uint32_t kMiCompressed = 15;

// Empty when `in` is one whole zlib stream; else why not. Inflates at most `budget` bytes (what
// is past it goes unverified) and takes what it inflated from the budget.
std::string InflateProblem(std::string_view in, size_t& budget) {
  z_stream z{};
  if (inflateInit(&z) != Z_OK) return "zlib could not start";
  z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
  size_t left = in.size();
  std::vector<unsigned char> out(size_t{1} << 16);
  std::string why;
  for (;;) {
    if (z.avail_in == 0 && left > 0) {
      z.avail_in = static_cast<uInt>(std::min<size_t>(left, size_t{1} << 30));
      left -= z.avail_in;
    }
    z.next_out = out.data();
    z.avail_out = static_cast<uInt>(out.size());
    const int rc = inflate(&z, Z_NO_FLUSH);
    const size_t produced = out.size() - z.avail_out;
    if (produced >= budget) {
      budget = 0;
      break;
    }
    budget -= produced;
    if (rc == Z_STREAM_END) break;
    if (rc == Z_BUF_ERROR && z.avail_in == 0 && left == 0) {
      why = "its zlib stream ends early";
      break;
    }
    if (rc != Z_OK) {
      why = std::string("zlib: ") + (z.msg != nullptr ? z.msg : "error " + std::to_string(rc));
      break;
    }
  }
  inflateEnd(&z);
  return why;
}

}  // namespace

// The first compressed top-level element of a MAT 5 file that is not one whole zlib stream:
// its index among the elements and why; index SIZE_MAX when there is none (within `budget`
// inflated bytes in all).
size_t DamagedCompressedElement(std::string_view b, size_t budget, std::string& why) {
  if (b.size() < 128) return SIZE_MAX;
  const bool swap = b[126] == 'M' && b[127] == 'I';
  const auto u32 = [&](size_t at) {
    uint32_t v = 0;
    std::memcpy(&v, b.data() + at, 4);
    return swap ? __builtin_bswap32(v) : v;
  };
  size_t pos = 128;
  for (size_t k = 0; pos + 8 <= b.size() && budget > 0; ++k) {
    const uint32_t type = u32(pos), n = u32(pos + 4);
    if ((type >> 16) != 0) {  // a small element, its data in the tag
      pos += 8;
      continue;
    }
    const size_t begin = pos + 8;
    if (type == kMiCompressed) {
      if (n > b.size() - begin) {
        why = "the file ends inside it";
        return k;
      }
      why = InflateProblem(b.substr(begin, n), budget);
      if (!why.empty()) return k;
    }
    pos = begin + n;
  }
  return SIZE_MAX;
}

// ---- MAT 4's matrices larger than the file: a MAT 4 header declares rows x columns that
// libmatio allocates and reads before it finds the file shorter (a header of 20 bytes had it
// spend 13 s and 2 GB). Only the 20-byte headers are looked at, the way libmatio steps through
// them (type MOPT, rows, columns, imaginary flag: complex when not 0, as libmatio reads it, name
// length); the data is libmatio's to read.

// The first matrix of a MAT 4 file whose name and data reach past its end: its index and what
// it declares; SIZE_MAX when there is none (or the bytes stop being MAT 4 headers), kNotMat4
// when the first 20 bytes are a MAT 4 type with sizes no MAT 4 file has.
size_t Mat4MatrixPastTheEnd(std::string_view b, std::string& why) {
  size_t pos = 0;
  for (size_t k = 0; pos + 20 <= b.size(); ++k) {
    uint32_t u[5];
    std::memcpy(u, b.data() + pos, 20);
    if (u[0] > 4052)  // a big-endian file: its headers are too
      for (uint32_t& v : u) v = __builtin_bswap32(v);
    int32_t h[5];
    for (int i = 0; i < 5; ++i) h[i] = static_cast<int32_t>(u[i]);
    const int32_t type = h[0];
    if (type < 0 || type > 4052 || (type / 1000) > 1)
      return SIZE_MAX;                       // not a MAT 4 header: libmatio says what it is
    if (h[1] < 0 || h[2] < 0 || h[4] < 1) {  // libmatio would take these as huge sizes
      if (k == 0) {                          // no first matrix: not MAT 4 at all
        why.clear();
        return kNotMat4;
      }
      why = "it declares " + std::to_string(h[1]) + " x " + std::to_string(h[2]) +
            " values and a name of " + std::to_string(h[4]) + " bytes";
      return k;
    }
    static constexpr size_t kBytes[] = {8, 4, 4, 2, 2, 1};
    const size_t p = static_cast<size_t>(type / 10 % 10);
    if (p > 5) return SIZE_MAX;
    const size_t values = SatMul(static_cast<size_t>(h[1]), static_cast<size_t>(h[2]));
    const size_t need =
        SatAdd(static_cast<size_t>(h[4]), SatMul(SatMul(values, kBytes[p]), h[3] != 0 ? 2 : 1));
    const size_t left = b.size() - pos - 20;
    if (need > left) {
      why = "it declares " + std::to_string(h[1]) + " x " + std::to_string(h[2]) + " values (" +
            (need == SIZE_MAX ? std::string("too many") : std::to_string(need)) +
            " bytes with its name) where " + std::to_string(left) + " bytes are left";
      return k;
    }
    pos += 20 + need;
  }
  return SIZE_MAX;
}

}  // namespace jointlab::matfile::internal
