#include "errors.h"

#include <nlohmann/json.hpp>

namespace jointlab::api {

std::string ApiError::Body() const {
  nlohmann::json e = {{"code", code}, {"message", message}};
  e["field"] = field.empty() ? nlohmann::json(nullptr) : nlohmann::json(field);
  if (line > 0) e["line"] = line;
  if (column > 0) e["column"] = column;
  return nlohmann::json{{"error", e}}.dump(-1, ' ', false,
                                           nlohmann::json::error_handler_t::replace);
}

const CodeInfo* AllCodes(size_t* n) {
  static const CodeInfo kCodes[] = {
      {codes::kBadRequest, 400, "the request could not be parsed as HTTP"},
      {codes::kInvalidJson, 400,
       "the body is not JSON (or nests too deep, or has a number out of range)"},
      {codes::kInvalidSpec, 400, "the job spec is not valid; `field` names the JSON path"},
      {codes::kInvalidDataset, 400,
       "the dataset upload is not valid; `line`/`column` or `field` say where"},
      {codes::kInvalidQuery, 400, "a query parameter is unknown, repeated or out of range"},
      {codes::kInvalidId, 400, "an id in the path has characters or a length no id has"},
      {codes::kUnauthorized, 401, "a write request without the server's bearer token"},
      {codes::kForbiddenHost, 403,
       "a Host this server does not answer to (a server without a token answers its own "
       "address, loopback names and serve --allow-host names)"},
      {codes::kForbiddenOrigin, 403, "a write request from a web page of another origin"},
      {codes::kNotFound, 404, "no such route, job, trajectory, model, dataset or file"},
      {codes::kMethodNotAllowed, 405,
       "the route exists, the method does not (see the Allow header)"},
      {codes::kRequestTimeout, 408, "the request head did not arrive in time"},
      {codes::kConflict, 409,
       "the job is in a state that does not allow this (a finished job's cancel)"},
      {codes::kLengthRequired, 411, "a request body needs a Content-Length"},
      {codes::kUnsupportedTransferEncoding, 411,
       "chunked (Transfer-Encoding) request bodies are refused"},
      {codes::kPayloadTooLarge, 413, "the body is larger than the server's --max-body-mb"},
      {codes::kUriTooLong, 414, "the request line is too long"},
      {codes::kUnsupportedMediaType, 415,
       "a Content-Type this route does not take (specs: application/json; datasets: text/csv, "
       "application/json or application/x-matlab-data)"},
      {codes::kUnsupportedContentEncoding, 415,
       "compressed (Content-Encoding) request bodies are refused"},
      {codes::kRangeNotSatisfiable, 416, "several byte ranges in one request (one is ignored)"},
      {codes::kHeadersTooLarge, 431, "too many header lines, or one too long"},
      {codes::kInternal, 500, "a bug or a failed dependency"},
      {codes::kUnavailable, 503, "the database is busy or the server is stopping; retry"},
  };
  *n = sizeof kCodes / sizeof kCodes[0];
  return kCodes;
}

ApiError FromStatus(const Status& st, const char* invalid_code) {
  ApiError e;
  e.message = st.message();
  e.field = st.field();
  switch (st.code()) {
    case StatusCode::kInvalidArgument:
      e.status = 400;
      e.code = invalid_code;
      break;
    case StatusCode::kNotFound:
      e.status = 404;
      e.code = codes::kNotFound;
      break;
    case StatusCode::kFailedPrecondition:
    case StatusCode::kCancelled:
      e.status = 409;
      e.code = codes::kConflict;
      break;
    case StatusCode::kUnavailable:
      e.status = 503;
      e.code = codes::kUnavailable;
      break;
    default:
      e.status = 500;
      e.code = codes::kInternal;
      break;
  }
  return e;
}

const char* StatusText(int status) {
  switch (status) {
    case 200:
      return "OK";
    case 201:
      return "Created";
    case 202:
      return "Accepted";
    case 204:
      return "No Content";
    case 400:
      return "Bad Request";
    case 401:
      return "Unauthorized";
    case 403:
      return "Forbidden";
    case 404:
      return "Not Found";
    case 405:
      return "Method Not Allowed";
    case 408:
      return "Request Timeout";
    case 409:
      return "Conflict";
    case 411:
      return "Length Required";
    case 413:
      return "Payload Too Large";
    case 414:
      return "URI Too Long";
    case 415:
      return "Unsupported Media Type";
    case 431:
      return "Request Header Fields Too Large";
    case 500:
      return "Internal Server Error";
    case 503:
      return "Service Unavailable";
    default:
      return "Error";
  }
}

}  // namespace jointlab::api
