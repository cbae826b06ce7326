// The framing of a MAT import run in a child process (`jointlab mat-import`, which the API
// spawns for every MAT upload): the request the parent writes to the child's stdin and the
// result the child writes to its stdout. Pure bytes in, bytes out: no process, pipe or file.
//
// Every integer is little-endian; a string is a u32 length and its bytes; a double is the
// IEEE 754 binary64 bit pattern as a u64.
//   request: "JLMATRQ2", str t, str u, str y, u32 k, k str keep, f64 dt, u64 max_bytes,
//            u64 max_samples, u64 max_variable_bytes, u64 n, then the n bytes of the MAT file
//            (nothing after)
//   result:  "JLMATRS2", u8 1, f64 dt, str description, u64 n, then n doubles each of t, u, y,
//            u32 k, then k times: str path, n doubles
//            "JLMATRS2", u8 0, u32 StatusCode, str field, str message
//   listing request: "JLMATLS1", u64 max_bytes, u64 n, then the n bytes of the MAT file
//   listing result:  "JLMATLR1", u8 1, str format, u64 total, u32 m, then m times: str path,
//            str class, u32 rank, rank u64 dims, u8 numeric
//            "JLMATLR1", u8 0, u32 StatusCode, str field, str message
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

#include "jointlab/matfile/mat_import.h"
#include "jointlab/status.h"

namespace jointlab::matfile {

/// A decoded request: the selection and the MAT file's bytes (a view into the frame).
struct MatRequest {
  MatSelection sel;  ///< a listing request sets only its max_bytes
  std::string_view bytes;
  bool list = false;  ///< a listing request (ListMatVariables), not an import
};

/// The exit status of a `jointlab mat-import` child that ran out of memory (its address-space
/// limit): it writes no result.
constexpr int kMatImportExitOutOfMemory = 4;

/// The error of an import stopped by a limit, kInvalidArgument on "": "the MAT file could not be
/// read within the limits of an import: " + `which` (time: ..., memory: ...).
Status MatLimitError(const std::string& which);

/// The request frame of `bytes` and `sel`.
std::string EncodeMatRequest(std::string_view bytes, const MatSelection& sel);

/// The request frame without its last part, the `n` bytes of the MAT file (a writer that sends
/// them from where they are, without a copy).
std::string EncodeMatRequestHead(size_t n, const MatSelection& sel);

/// The listing request frame of `bytes` (ListMatVariables with `max_bytes`), and the same
/// without the file's bytes.
std::string EncodeMatListRequest(std::string_view bytes, size_t max_bytes);
std::string EncodeMatListRequestHead(size_t n, size_t max_bytes);

/// The largest request frame (either kind) of a MAT file of at most `max_file_bytes` bytes.
size_t MaxMatRequestBytes(size_t max_file_bytes);

/// Reads a request frame of either kind (`out.list` says which); kInvalidArgument when it is
/// truncated, has bytes after its end, is not one, or its MAT file is longer than `max_file_bytes`
/// (also its selection's max_bytes).
Status DecodeMatRequest(std::string_view frame, size_t max_file_bytes, MatRequest& out);

/// The result frame of an import: the signals, or the error (its code, field and message).
std::string EncodeMatResult(const Result<MatSignals>& r);

/// The largest result frame of signals of at most `max_samples` samples each, `kept` signals
/// beside t, u and y, and a description of at most 64 KiB: what a reader of the child's stdout
/// needs to accept.
size_t MaxMatResultBytes(size_t max_samples, size_t kept = 0);

/// Reads a result frame: the signals, or the error it carries. A frame that is truncated, has
/// bytes after its end, is not one, or holds more than `max_samples` samples per signal gives
/// kInternal (the child misbehaved) naming what was wrong.
Result<MatSignals> DecodeMatResult(std::string_view frame, size_t max_samples);

/// The result frame of a listing: the variables, or the error.
std::string EncodeMatListResult(const Result<MatListing>& r);

/// The largest listing result frame (kMaxListedVariables entries of the longest paths).
size_t MaxMatListResultBytes();

/// Reads a listing result frame; kInternal naming what is wrong with one that is truncated, has
/// bytes after its end or is not one.
Result<MatListing> DecodeMatListResult(std::string_view frame);

}  // namespace jointlab::matfile
