// Internal: encodings of what the store keeps in columns: float64 arrays as little-endian
// bytes, column-name lists as a JSON array of strings, the ListJobs cursor, and ids.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "jointlab/status.h"

namespace jointlab::storage::internal {

/// True when doubles are already little-endian IEEE 754 in memory (bytes can be stored as is).
constexpr bool kNativeLittleEndian =
#if defined(__BYTE_ORDER__) && defined(__ORDER_LITTLE_ENDIAN__) && \
    __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    true;
#else
    false;
#endif

/// The little-endian bytes of `values` (8 per value).
std::vector<uint8_t> EncodeFloat64(const std::vector<double>& values);
/// Values from little-endian bytes; `expected_count` must match the byte length exactly, else
/// kInternal naming `what` (a corrupt row).
Result<std::vector<double>> DecodeFloat64(const void* bytes, size_t size, int64_t expected_count,
                                          const std::string& what);

/// Checks a column list: non-empty, each name non-empty, at most 256 bytes, without control
/// characters, and unique. `field` names the list in the Status.
Status ValidateColumns(const std::vector<std::string>& columns, const std::string& field);
/// ["a","b"] with " and \ escaped.
std::string EncodeColumns(const std::vector<std::string>& columns);
/// The inverse of EncodeColumns; kInternal naming `what` for anything else.
Result<std::vector<std::string>> DecodeColumns(const std::string& text, const std::string& what);

/// `digits` lowercase hex digits of the low bits of `bits`, most significant first.
std::string HexDigits(uint64_t bits, int digits);
/// The value of s[from, from + digits) as lowercase hex; false when a character is not one or
/// s is too short.
bool ParseHexDigits(const std::string& s, size_t from, int digits, uint64_t& bits);

/// Opaque ListJobs cursor for the key (created_at, id).
std::string EncodeCursor(double created_at, const std::string& id);
/// The key of a cursor; kInvalidArgument (field "cursor") when malformed.
Status DecodeCursor(const std::string& cursor, double* created_at, std::string* id);

/// The current time from the system clock, unix seconds (microsecond resolution).
double WallClockSeconds();

}  // namespace jointlab::storage::internal
