// A measured record (t, u, y) read out of a MATLAB file (MAT 4, 5 or 7.3, whatever libmatio
// reads) by the paths of its three signals (mat_path.h). Nothing here knows of HTTP, SQL or the
// engine: bytes and paths in, three double vectors or a Status naming the path at fault out.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "jointlab/status.h"

namespace jointlab::matfile {

/// The most signals a selection may keep beside t, u and y.
constexpr size_t kMaxKept = 16;

/// Which variables of a MAT file become the record's t, u and y, and the bounds of the work.
/// Paths as ParseMatPath reads them ("qm", "rec.act_pos_se_deg", "runs{2}", "x[:,0]").
struct MatSelection {
  std::string t;  ///< the time vector, s; "" when `dt` gives the time (t_k = k * dt)
  std::string u;  ///< the input signal (its values as stored: no unit is applied here)
  std::string y;  ///< the output signal (likewise)
  /// More signals to keep beside u and y (a log's other channels), by path, at most kMaxKept;
  /// each must have the length of u. Errors name the field "keep".
  std::vector<std::string> keep;
  double dt = 0;  ///< s; > 0: the step (t, when given, must keep it); 0: t's mean spacing
  size_t max_bytes = size_t{256} << 20;  ///< larger files are refused before libmatio sees them
  size_t max_samples = 20'000'000;       ///< samples per signal (a job spec's limit per signal)
  /// In-memory size a top-level variable that holds a signal declares (libmatio reads such a
  /// variable whole: every field of a struct, every element of a cell), bytes.
  size_t max_variable_bytes = size_t{1} << 30;

  /// Ok, or kInvalidArgument naming the field ("u": empty or malformed path; "t": neither t nor
  /// dt; "dt": not finite or negative; a bound of 0).
  Status Validate() const;
};

/// The record read: t, u and y of one length n >= 1, converted to double from any real numeric
/// class (double, single, int8..uint64), in the file's own units.
struct MatSignals {
  std::vector<double> t;  ///< s; on the uniform grid of dt (each t_k within 1% of dt of t_0 + k dt)
  std::vector<double> u;
  std::vector<double> y;
  /// The selection's `keep` signals, in its order: (path, samples of the length of u).
  std::vector<std::pair<std::string, std::vector<double>>> kept;
  double dt = 0;  ///< s, > 0: the selection's dt when given, else t's mean spacing
  /// Where they came from: "MAT 5 file; t = t (double 24841x1), u = qg (double 24841x1), ...".
  std::string description;
};

/// Reads the selected signals of the MAT file `bytes`. libmatio opens files by name only: the
/// bytes go to an anonymous in-memory file (a private temporary file, removed as soon as it is
/// open, for MAT 7.3, whose HDF5 layer needs a real path), so nothing is left behind and
/// nothing depends on the working directory. One import runs at a time in a process
/// (libmatio's logging is process-wide; the lock also bounds the memory of concurrent uploads).
///
/// Errors are kInvalidArgument on the field of the signal at fault ("t", "u", "y"; "dt" for a
/// one-sample t without dt; "" for the file as a whole): not a MAT file, a damaged or truncated one
/// (anything libmatio logs while reading counts: it returns partly filled data from a compressed
/// element that does not inflate; and every compressed element of a MAT 5 file must be one whole
/// zlib stream, its checksum included, which libmatio never reaches: up to max_variable_bytes
/// inflated in all), a missing variable or field, a class that is not real numeric (complex,
/// sparse, char, logical, cell, struct...), a matrix without a row or column index, an index out of
/// range, too many samples, lengths that differ, a time that does not increase or leaves its
/// uniform grid, a NaN or infinite sample (its zero-based index). Each message names the path,
/// the class and shape of what it found, and lists the file's variables (and a struct's fields).
/// kInternal when the in-memory file cannot be made.
Result<MatSignals> ReadMatSignals(std::string_view bytes, const MatSelection& sel);

/// One variable of a MAT file as a listing shows it, for a user to pick t, u and y from.
struct MatVariable {
  std::string path;            ///< as ParseMatPath reads it: "qm", "rec.act_pos_se_deg"
  std::string klass;           ///< "double", "single", "int16", "struct", "cell", "char",
                               ///< "complex double", "logical", "sparse", ...
  std::vector<uint64_t> dims;  ///< its shape, rows first (MATLAB's size())
  bool numeric = false;        ///< real, full, numeric and 2-D: a signal can be read from it
                               ///< (a vector whole, a matrix by a row or column index)
};

/// The variables of a MAT file: every top-level variable and, inside 1x1 structs, every field,
/// to a depth of kMaxListedDepth (cells and struct arrays listed as themselves); a name that is
/// not a MATLAB identifier, which no path can give, is left out with all it holds.
struct MatListing {
  std::string format;                  ///< "MAT 4", "MAT 5" or "MAT 7.3"
  std::vector<MatVariable> variables;  ///< in the file's order, fields after their struct; at
                                       ///< most kMaxListedVariables
  uint64_t total = 0;                  ///< entries found (more than listed when cut off)
};

constexpr size_t kMaxListedVariables = 1000;  ///< entries a listing holds
constexpr int kMaxListedDepth = 4;            ///< struct nesting a listing follows

/// The listing of the MAT file `bytes` (at most `max_bytes`), from the variables' information
/// alone (libmatio reads no data for it). Errors as ReadMatSignals' for the file as a whole
/// (field ""): empty, too large, not a MAT file, damaged or truncated where libmatio says so.
Result<MatListing> ListMatVariables(std::string_view bytes, size_t max_bytes);

}  // namespace jointlab::matfile
