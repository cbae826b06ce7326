// A named set of equally sampled columns, the unit in which runs are stored and exported.
#pragma once

#include <string>
#include <vector>

namespace jointlab::engine {

/// Columns of `samples()` values each, sampled every `dt` seconds (SI units).
struct Trajectory {
  std::string name;                       ///< "run", "baseline", "identification", ...
  double dt = 1e-3;                       ///< s
  std::vector<std::string> columns;       ///< column names, e.g. {"t", "r", "u", "y"}
  std::vector<std::vector<double>> data;  ///< data[c][k]: column c, sample k

  size_t samples() const { return data.empty() ? 0 : data.front().size(); }
  /// Appends a column (same length as the others).
  void Add(const std::string& column, std::vector<double> values) {
    columns.push_back(column);
    data.push_back(std::move(values));
  }
  /// The column of that name, or null.
  const std::vector<double>* Column(const std::string& column) const {
    for (size_t i = 0; i < columns.size(); ++i)
      if (columns[i] == column) return &data[i];
    return nullptr;
  }
};

/// Times t_k = k * dt for n samples.
inline std::vector<double> TimeColumn(size_t n, double dt) {
  std::vector<double> t(n);
  for (size_t k = 0; k < n; ++k) t[k] = static_cast<double>(k) * dt;
  return t;
}

}  // namespace jointlab::engine
