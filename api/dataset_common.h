// Internal to the dataset readers (dataset_csv.cpp, dataset_json.cpp): what both need to
// build a dataset or refuse one. Not part of the API's interface.
#pragma once

#include <algorithm>
#include <string>
#include <vector>

#include "dataset_codecs.h"
#include "errors.h"

namespace jointlab::api::dataset_detail {

/// The most columns a dataset may have.
inline constexpr size_t kMaxColumns = 64;

/// A column name: 1..64 of [0-9A-Za-z_.-].
inline bool ValidColumnName(const std::string& s) {
  if (s.empty() || s.size() > 64) return false;
  return std::all_of(s.begin(), s.end(), [](char c) {
    return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || c == '_' ||
           c == '-' || c == '.';
  });
}

/// A 400 invalid_dataset error; `line` / `column` (1-based, 0 = none) prefix the message.
inline ApiError DatasetError(std::string message, int line = 0, int column = 0,
                             std::string field = {}) {
  ApiError e;
  e.status = 400;
  e.code = codes::kInvalidDataset;
  e.line = line;
  e.column = column;
  e.field = std::move(field);
  if (line > 0)
    e.message = "line " + std::to_string(line) +
                (column > 0 ? ", column " + std::to_string(column) : std::string()) + ": " +
                message;
  else
    e.message = std::move(message);
  return e;
}

/// A parsed dataset from its columns (moved into the row-major block, column after column).
inline DatasetParse Done(std::string name, double dt, std::vector<std::string> columns,
                         std::vector<std::vector<double>> cols) {
  DatasetParse p;
  p.ok = true;
  p.dataset.name = std::move(name);
  p.dataset.dt = dt;
  p.dataset.columns = std::move(columns);
  p.dataset.rows = cols.empty() ? 0 : static_cast<int64_t>(cols[0].size());
  p.dataset.data.reserve(cols.size() * static_cast<size_t>(p.dataset.rows));
  for (auto& c : cols) {
    p.dataset.data.insert(p.dataset.data.end(), c.begin(), c.end());
    std::vector<double>().swap(c);
  }
  return p;
}

/// A refused upload.
inline DatasetParse Fail(ApiError e) {
  DatasetParse p;
  p.error = std::move(e);
  return p;
}

}  // namespace jointlab::api::dataset_detail
