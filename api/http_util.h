// Small pieces the API's guard, router and handlers share: path and query decoding, names of
// hosts and media types, and JSON and error answers.
#pragma once

#include <string>

#include "errors.h"

namespace httplib {
struct Request;
struct Response;
}  // namespace httplib

namespace jointlab::api {

/// A path id: 1..64 lowercase letters and digits.
bool IsIdParam(const std::string& s);
/// A path name (a trajectory, plot or web file): 1..100 of letters, digits, _ - ., not
/// starting with a dot and without "..".
bool IsNameParam(const std::string& s);
/// The value of a hexadecimal digit (0..15), or -1 for any other character.
int HexValue(char c);
/// Percent-decodes one path segment or query part into `out` ('+' is a space in a query when
/// plus_is_space); false on a malformed escape.
bool PercentDecode(const std::string& in, bool plus_is_space, std::string& out);
/// The name of a Host header value without its port, lowercase ("[::1]:8080" -> "[::1]").
std::string HostName(const std::string& host);
/// True for a Host name that is an IP literal: dotted IPv4 (four numbers 0..255) or a bracketed
/// IPv6 address ("[2001:db8::1]"), as HostName returns them.
bool IsIpLiteral(const std::string& name);
/// The media type of a request's Content-Type, lowercase, without parameters.
std::string MediaType(const httplib::Request& req);
/// The Content-Type of a web UI file by its extension, or nullptr when it is not served.
const char* ContentTypeOf(const std::string& file);

/// An API error of `status` with a stable code (errors.h), a message and the field it names.
ApiError Err(int status, const char* code, std::string message, std::string field = {});
/// Answers `status` with a JSON body, not cached.
void SendJson(httplib::Response& res, int status, std::string body);
/// Answers an error: its status, {"error": ...} body, and the headers its status asks for
/// (WWW-Authenticate on 401, Retry-After on 503, Connection: close when e.close).
void SendError(httplib::Response& res, const ApiError& e);

}  // namespace jointlab::api
