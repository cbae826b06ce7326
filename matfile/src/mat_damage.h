// Internal: checks on a MAT file's bytes that run before libmatio reads them, where libmatio
// itself would pass damage unseen (MAT 5's compressed elements, whose end and checksum it never
// reaches) or spend seconds and gigabytes on it (MAT 4 headers that declare more than the file
// holds). Only element tags and matrix headers are looked at; the data is libmatio's to read.
// Not a public header.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>

namespace jointlab::matfile::internal {

/// a * b, or SIZE_MAX when it does not fit.
inline size_t SatMul(size_t a, size_t b) {
  if (a != 0 && b > SIZE_MAX / a) return SIZE_MAX;
  return a * b;
}
/// a + b, or SIZE_MAX when it does not fit.
inline size_t SatAdd(size_t a, size_t b) {
  return a > SIZE_MAX - b ? SIZE_MAX : a + b;
}

/// The first compressed top-level element of a MAT 5 file `b` that is not one whole zlib stream:
/// its index among the elements and why; SIZE_MAX when there is none (within `budget` inflated
/// bytes in all).
size_t DamagedCompressedElement(std::string_view b, size_t budget, std::string& why);

/// Mat4MatrixPastTheEnd: the first 20 bytes are a MAT 4 type with sizes no MAT 4 file has.
constexpr size_t kNotMat4 = SIZE_MAX - 1;

/// The first matrix of a MAT 4 file `b` whose name and data reach past its end: its index and
/// what it declares; SIZE_MAX when there is none (or the bytes stop being MAT 4 headers),
/// kNotMat4 (see there).
size_t Mat4MatrixPastTheEnd(std::string_view b, std::string& why);

}  // namespace jointlab::matfile::internal
