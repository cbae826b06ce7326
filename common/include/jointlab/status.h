// Status and Result<T>: the error vocabulary across module boundaries.
#pragma once

#include <cassert>
#include <optional>
#include <string>
#include <utility>

#include "jointlab/check.h"

namespace jointlab {

/// Error classes, stable across releases (they become the API's error codes).
enum class StatusCode {
  kOk = 0,
  kInvalidArgument,  ///< bad input: a spec field, a CSV line; exit 2 / HTTP 400
  kNotFound,         ///< an id that does not exist; HTTP 404
  kFailedPrecondition,
  kCancelled,         ///< stopped on request
  kInternal,          ///< a bug or a failed dependency; exit 3 / HTTP 500
  kUnavailable,       ///< a transport or storage problem that may pass
  kDeadlineExceeded,  ///< a time limit was reached (a job's wall time)
  kDiverged,          ///< a simulation's state stopped being finite (the job fails, exit 3)
};

/// Name of a code in snake case ("invalid_argument").
inline const char* StatusCodeName(StatusCode c) {
  switch (c) {
    case StatusCode::kOk:
      return "ok";
    case StatusCode::kInvalidArgument:
      return "invalid_argument";
    case StatusCode::kNotFound:
      return "not_found";
    case StatusCode::kFailedPrecondition:
      return "failed_precondition";
    case StatusCode::kCancelled:
      return "cancelled";
    case StatusCode::kInternal:
      return "internal";
    case StatusCode::kUnavailable:
      return "unavailable";
    case StatusCode::kDeadlineExceeded:
      return "deadline_exceeded";
    case StatusCode::kDiverged:
      return "diverged";
  }
  return "unknown";
}

/// Outcome of an operation: ok, or a code, a message for a person and the path of the field
/// at fault ("plant.J_A", "data.values[12]"), if one applies.
class [[nodiscard]] Status {
 public:
  Status() = default;
  Status(StatusCode code, std::string message, std::string field = {})
      : code_(code), message_(std::move(message)), field_(std::move(field)) {}

  static Status Ok() { return Status(); }
  /// A bad value in `field`; the message reads "field: message".
  static Status Invalid(std::string field, std::string message) {
    return Status(StatusCode::kInvalidArgument, std::move(message), std::move(field));
  }

  bool ok() const { return code_ == StatusCode::kOk; }
  StatusCode code() const { return code_; }
  const std::string& message() const { return message_; }
  const std::string& field() const { return field_; }

  /// "field: message", or the message alone when no field applies.
  std::string ToString() const {
    if (ok()) return "ok";
    return field_.empty() ? message_ : field_ + ": " + message_;
  }

  /// The same status with `prefix` put before the field path ("plant" + "J_A" -> "plant.J_A").
  Status WithFieldPrefix(const std::string& prefix) const {
    if (ok() || prefix.empty()) return *this;
    std::string f =
        field_.empty() ? prefix : (field_[0] == '[' ? prefix + field_ : prefix + "." + field_);
    return Status(code_, message_, f);
  }

 private:
  StatusCode code_ = StatusCode::kOk;
  std::string message_;
  std::string field_;
};

/// A value or the Status saying why there is none.
/// Reading the value of an error Result is a bug: it stops the program (JL_DEMAND), in every
/// build.
template <typename T>
class [[nodiscard]] Result {
 public:
  Result(T value) : value_(std::move(value)) {}         // NOLINT: implicit by design
  Result(Status status) : status_(std::move(status)) {  // NOLINT: implicit by design
    JL_DEMAND(!status_.ok(), "a Result made from an ok Status has no value");
  }

  bool ok() const { return status_.ok(); }
  const Status& status() const { return status_; }
  const T& value() const& { return Checked(); }
  T& value() & { return Checked(); }
  T&& value() && { return std::move(Checked()); }
  const T& operator*() const& { return Checked(); }
  T& operator*() & { return Checked(); }
  const T* operator->() const { return &Checked(); }
  T* operator->() { return &Checked(); }

 private:
  const T& Checked() const {
    JL_DEMAND(value_.has_value(), "the value of an error Result was read");
    return *value_;
  }
  T& Checked() {
    JL_DEMAND(value_.has_value(), "the value of an error Result was read");
    return *value_;
  }
  Status status_;
  std::optional<T> value_;
};

}  // namespace jointlab

/// Returns the status from the enclosing function when it is not ok.
#define JL_RETURN_IF_ERROR(expr)        \
  do {                                  \
    ::jointlab::Status _jl_st = (expr); \
    if (!_jl_st.ok()) return _jl_st;    \
  } while (0)

/// Evaluates `expr` (a Result); returns its status from the enclosing function when it is not
/// ok, else moves its value into `lhs` (a declaration or an lvalue).
#define JL_ASSIGN_OR_RETURN(lhs, expr) \
  JL_ASSIGN_OR_RETURN_IMPL(JL_STATUS_CONCAT(_jl_result_, __LINE__), lhs, expr)
#define JL_STATUS_CONCAT_INNER(a, b) a##b
#define JL_STATUS_CONCAT(a, b) JL_STATUS_CONCAT_INNER(a, b)
#define JL_ASSIGN_OR_RETURN_IMPL(tmp, lhs, expr) \
  auto tmp = (expr);                             \
  if (!tmp.ok()) return tmp.status();            \
  lhs = std::move(tmp).value()
