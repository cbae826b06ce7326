// The API's error vocabulary: every error response is
//   {"error": {"code": "...", "message": "...", "field": "..."}}
// with a 4xx/5xx status. Codes are stable (scripts match on them); messages are for people.
#pragma once

#include <string>

#include "jointlab/status.h"

namespace jointlab::api {

/// An HTTP error: status, stable code, message, and the field path or "" when none applies.
struct ApiError {
  int status = 500;
  std::string code = "internal";
  std::string message;
  std::string field;
  int line = 0;        ///< for CSV errors: 1-based line (0 = none)
  int column = 0;      ///< for CSV errors: 1-based column (0 = none)
  bool close = false;  ///< close the connection after the response (an unread body follows)

  /// {"error": {...}} as compact JSON text.
  std::string Body() const;
};

/// Stable error codes (also listed in the OpenAPI document).
namespace codes {
inline constexpr const char* kBadRequest = "bad_request";               // 400 unparsable HTTP
inline constexpr const char* kInvalidJson = "invalid_json";             // 400
inline constexpr const char* kInvalidSpec = "invalid_spec";             // 400 job spec
inline constexpr const char* kInvalidDataset = "invalid_dataset";       // 400 dataset upload
inline constexpr const char* kInvalidQuery = "invalid_query";           // 400 query parameter
inline constexpr const char* kInvalidId = "invalid_id";                 // 400 path id
inline constexpr const char* kUnauthorized = "unauthorized";            // 401
inline constexpr const char* kForbiddenHost = "forbidden_host";         // 403 DNS rebinding
inline constexpr const char* kForbiddenOrigin = "forbidden_origin";     // 403 cross-site write
inline constexpr const char* kNotFound = "not_found";                   // 404
inline constexpr const char* kMethodNotAllowed = "method_not_allowed";  // 405
inline constexpr const char* kRequestTimeout = "request_timeout";       // 408
inline constexpr const char* kConflict = "conflict";                    // 409
inline constexpr const char* kLengthRequired = "length_required";       // 411
inline constexpr const char* kUnsupportedTransferEncoding = "unsupported_transfer_encoding";  // 411
inline constexpr const char* kPayloadTooLarge = "payload_too_large";                          // 413
inline constexpr const char* kUriTooLong = "uri_too_long";                                    // 414
inline constexpr const char* kUnsupportedMediaType = "unsupported_media_type";                // 415
inline constexpr const char* kUnsupportedContentEncoding = "unsupported_content_encoding";    // 415
inline constexpr const char* kRangeNotSatisfiable = "range_not_satisfiable";                  // 416
inline constexpr const char* kHeadersTooLarge = "headers_too_large";                          // 431
inline constexpr const char* kInternal = "internal";                                          // 500
inline constexpr const char* kUnavailable = "unavailable";                                    // 503
}  // namespace codes

/// Every code above with its HTTP status, for the OpenAPI document and tests.
struct CodeInfo {
  const char* code;
  int status;
  const char* meaning;
};
const CodeInfo* AllCodes(size_t* n);

/// An error from a store or engine Status: kInvalidArgument -> 400 with `invalid_code`,
/// kNotFound -> 404, kFailedPrecondition -> 409, kUnavailable -> 503, others -> 500.
ApiError FromStatus(const Status& st, const char* invalid_code = codes::kInvalidSpec);

/// The reason phrase of an HTTP status ("Not Found").
const char* StatusText(int status);

}  // namespace jointlab::api
