// The path of one signal inside a MAT file: a variable name, then struct fields, cell (or struct
// array) elements and at most one row or column of a matrix, every index zero-based:
//   qm   rec.act_pos_se_deg   runs{2}.y   rec.ref_pos_deg[2,:]   x[:,0]
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include "jointlab/status.h"

namespace jointlab::matfile {

/// One step of a path below its variable.
struct MatPathStep {
  enum class Kind {
    kField,    ///< .name: a field of a struct (of its element 0; a struct array needs {i} first)
    kElement,  ///< {i}: element i of a cell array or struct array, column-major, zero-based
    kRow,      ///< [i,:]: row i of a numeric matrix (the last step only)
    kColumn,   ///< [:,i]: column i of a numeric matrix (the last step only)
  } kind = Kind::kField;
  std::string name;  ///< kField: the field's name
  size_t index = 0;  ///< kElement, kRow, kColumn: zero-based
};

/// A parsed path: `variable` is a top-level name of the file, `steps` lead from it to the signal.
struct MatPath {
  std::string text;      ///< as given
  std::string variable;  ///< the top-level variable
  std::vector<MatPathStep> steps;
};

/// Longest path accepted, characters.
inline constexpr size_t kMaxMatPathLength = 1000;
/// Largest index a path may hold (a MAT file's dimensions are below it).
inline constexpr size_t kMaxMatPathIndex = 1'000'000'000'000;

/// Parses `text` ("rec.ref_pos_deg[2,:]"). Names are MATLAB identifiers (a letter or '_', then
/// letters, digits, '_'; at most 63 characters); indices are decimal and zero-based; no spaces.
/// A malformed path is kInvalidArgument on `field` whose message quotes the path and names the
/// 1-based character where it goes wrong and what was expected there.
Result<MatPath> ParseMatPath(std::string_view text, const std::string& field);

/// The text of `path`'s first `steps` steps ("rec.runs{2}"), for messages; all of it by default.
std::string MatPathPrefix(const MatPath& path, size_t steps = static_cast<size_t>(-1));

}  // namespace jointlab::matfile
