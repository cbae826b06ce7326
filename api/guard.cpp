// The guard: what a request head must satisfy before any route runs (sizes, encodings, Host,
// Origin, token).
#include <algorithm>

#include "http_head.h"

// Last: it includes httplib.h, whose <resolv.h> `_res` macro breaks Eigen headers after it.
#include "api_impl.h"

namespace jointlab::api {

// Content-Length of the request: 0 when absent, -1 when malformed or given twice differently.
long long Api::Impl::ContentLength(const Request& req) {
  const size_t n = req.get_header_value_count("Content-Length");
  if (n == 0) return 0;
  long long v = -1;
  for (size_t i = 0; i < n; ++i) {
    const std::string s = req.get_header_value("Content-Length", i);
    if (s.empty() || s.size() > 15 ||
        !std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; }))
      return -1;
    const long long x = std::stoll(s);
    if (v >= 0 && x != v) return -1;
    v = x;
  }
  return v;
}

// Checks what can be checked from the head alone; false with the error filled in. One check
// after another in the order a client would fix them (long on purpose: each is a few lines and
// the order is the contract).
bool Api::Impl::GuardHead(const Request& req, ApiError& e) const {
  const long long len = ContentLength(req);
  // Several byte ranges are refused (one is ignored, see PreRoute): a client that asks for
  // several parts should not take a whole body for them.
  if (req.get_header_value_count("Range") > 1 ||
      req.get_header_value("Range").find(',') != std::string::npos) {
    e = Err(416, codes::kRangeNotSatisfiable,
            "multiple byte ranges are not served: ask for one range (Range: bytes=FIRST-LAST) "
            "or for the whole resource");
    e.close = len > 0;
    return false;
  }
  if (req.has_header("Transfer-Encoding")) {
    e = Err(411, codes::kUnsupportedTransferEncoding,
            "chunked or otherwise transfer-encoded request bodies are not accepted; send the body "
            "with a Content-Length");
    e.close = true;
    return false;
  }
  if (req.has_header("Content-Encoding") &&
      Lower(req.get_header_value("Content-Encoding")) != "identity") {
    e = Err(
        415, codes::kUnsupportedContentEncoding,
        "compressed request bodies (Content-Encoding: " + req.get_header_value("Content-Encoding") +
            ") are not accepted; send it uncompressed");
    e.close = true;
    return false;
  }
  if (len < 0) {
    e = Err(400, codes::kBadRequest,
            "Content-Length is not a number, or given twice with different values");
    e.close = true;
    return false;
  }
  if (static_cast<unsigned long long>(len) > opts.max_body_bytes) {
    e = Err(413, codes::kPayloadTooLarge,
            "the body has " + std::to_string(len) + " bytes; this server takes at most " +
                std::to_string(opts.max_body_bytes) + " (serve --max-body-mb)");
    e.close = true;
    return false;
  }
  const bool write = req.method == "POST" || req.method == "PUT" || req.method == "PATCH" ||
                     req.method == "DELETE";
  const std::string host = req.get_header_value("Host");
  if (!opts.allowed_hosts.empty()) {
    const std::string name = HostName(host);
    const bool listed = std::find(opts.allowed_hosts.begin(), opts.allowed_hosts.end(), name) !=
                        opts.allowed_hosts.end();
    if (req.get_header_value_count("Host") != 1 ||
        !(listed || (opts.allow_ip_hosts && IsIpLiteral(name)))) {
      e = Err(403, codes::kForbiddenHost,
              "this server does not answer to the host '" + host.substr(0, 200) +
                  "' (it answers its listen address, loopback names" +
                  (opts.allow_ip_hosts ? ", IP addresses" : "") +
                  " and the names of serve --allow-host)");
      e.close = len > 0;
      return false;
    }
  }
  // A browser sends Origin with every cross-site POST (a form or a script on another page):
  // such a write is refused, whoever the page is. Same-origin pages and non-browser clients
  // (no Origin) are not affected.
  if (write && req.has_header("Origin")) {
    const std::string origin = Lower(req.get_header_value("Origin"));
    const size_t scheme = origin.find("://");
    const std::string authority = scheme == std::string::npos ? "" : origin.substr(scheme + 3);
    if (req.get_header_value_count("Origin") != 1 || authority.empty() ||
        authority != Lower(host)) {
      e = Err(403, codes::kForbiddenOrigin,
              "a write from the web page origin '" + origin.substr(0, 200) +
                  "' is refused: only pages this server serves may write to it");
      e.close = len > 0;
      return false;
    }
  }
  if (write && !opts.token.empty()) {
    const size_t n = req.get_header_value_count("Authorization");
    const std::string h = n == 1 ? req.get_header_value("Authorization") : std::string();
    const bool bearer = h.size() > 7 && Lower(h.substr(0, 7)) == "bearer ";
    if (!bearer || !SameToken(h.substr(7), opts.token)) {
      e = Err(401, codes::kUnauthorized,
              n == 0 ? "this server needs `Authorization: Bearer <token>` for every write request"
                     : "the bearer token is not this server's");
      e.close = len > 0;
      return false;
    }
  }
  return true;
}

}  // namespace jointlab::api
