// Strict checks of a request head, before cpp-httplib 0.11.4 parses it (it accepts bare LF
// line ends, folded lines and a space before the colon, and percent-decodes header values).
// Pure functions of the bytes a client sent: GuardedServer calls them on its poll thread.
#pragma once

#include <string>
#include <string_view>

namespace jointlab::api {

/// What is wrong with a request head; status 0: nothing.
struct HeadIssue {
  int status = 0;       ///< the HTTP status to answer (400)
  std::string message;  ///< names the line and what is wrong with it
};

/// Checks a request head (up to and with its empty line, or up to its first bare LF) by the
/// rules of RFC 9112: every line ends in CRLF, no folded lines, a header name is a token
/// followed directly by its colon, no control characters, and no percent-encoding in the
/// values the server compares (Authorization, Host, Origin, Content-Type, Content-Length,
/// Range, Transfer-Encoding).
HeadIssue CheckHead(std::string_view head);

/// The value of the header `name` (lowercase, with its colon, e.g. "content-length:") in a
/// lowercased head, trimmed, or "" when absent; `count` is set to how many there are (the
/// last one's value is returned).
std::string HeaderValue(const std::string& lower_head, const char* name, int& count);

/// Blanks the `br` coding (any coding with "br" in it) out of every Accept-Encoding line of a
/// request head (in place, the same length: the codings become spaces), so that cpp-httplib answers
/// with gzip instead. Its brotli encoder runs at quality 11: 0.86 s for a 1 MB job document against
/// 0.06 s for gzip, which made the web UI wait seconds for a job with an inline record. Returns how
/// many codings were blanked. `head` is the head up to and with its empty line.
int DropBrotli(char* head, size_t size);

/// `s` in lowercase ASCII.
std::string Lower(std::string_view s);

}  // namespace jointlab::api
