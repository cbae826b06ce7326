#include "http_head.h"

#include <algorithm>
#include <cctype>
#include <cstring>

namespace jointlab::api {

std::string Lower(std::string_view s) {
  std::string lower(s);
  std::transform(lower.begin(), lower.end(), lower.begin(),
                 [](unsigned char ch) { return static_cast<char>(std::tolower(ch)); });
  return lower;
}

namespace {

bool IsTokenChar(unsigned char ch) {
  return ch != 0 && (std::isalnum(ch) || std::strchr("!#$%&'*+-.^_`|~", ch) != nullptr);
}

}  // namespace

HeadIssue CheckHead(std::string_view head) {
  size_t at = 0;
  int line = 0;
  while (at < head.size()) {
    const size_t lf = head.find('\n', at);
    if (lf == std::string_view::npos) break;
    ++line;
    if (lf == at || head[lf - 1] != '\r')
      return {400, "line " + std::to_string(line) + " of the request head ends in a bare LF; " +
                       "lines end in CRLF"};
    const std::string_view text = head.substr(at, lf - 1 - at);
    at = lf + 1;
    if (text.empty()) break;  // the end of the head
    for (unsigned char ch : text)
      if ((ch < 0x20 && ch != '\t') || ch == 0x7f)
        return {400,
                "line " + std::to_string(line) + " of the request head has a control character"};
    if (line == 1) continue;  // the request line: httplib parses it
    if (text.front() == ' ' || text.front() == '\t')
      return {400, "header line " + std::to_string(line - 1) +
                       " is folded onto the previous one (obsolete line folding is refused)"};
    const size_t colon = text.find(':');
    if (colon == std::string_view::npos || colon == 0)
      return {400, "header line " + std::to_string(line - 1) + " has no name and colon"};
    for (size_t i = 0; i < colon; ++i)
      if (!IsTokenChar(static_cast<unsigned char>(text[i])))
        return {400, "header line " + std::to_string(line - 1) + ": the name '" +
                         std::string(text.substr(0, std::min<size_t>(colon, 64))) +
                         "' is not a token (no space may come before the colon)"};
    const std::string name = Lower(text.substr(0, colon));
    if (name == "authorization" || name == "host" || name == "origin" || name == "content-type" ||
        name == "content-length" || name == "range" || name == "transfer-encoding") {
      const std::string_view value = text.substr(colon + 1);
      for (size_t i = 0; i + 2 < value.size(); ++i)
        if (value[i] == '%' && std::isxdigit(static_cast<unsigned char>(value[i + 1])) &&
            std::isxdigit(static_cast<unsigned char>(value[i + 2])))
          return {400, "the " + name + " header is percent-encoded; send it as it is meant " +
                           "(header values are not decoded)"};
    }
  }
  return {};
}

int DropBrotli(char* head, size_t size) {
  int dropped = 0;
  static constexpr char kName[] = "\r\naccept-encoding:";
  const size_t name_len = sizeof(kName) - 1;
  for (size_t at = 0; at + name_len <= size; ++at) {
    size_t k = 0;
    while (k < name_len && std::tolower(static_cast<unsigned char>(head[at + k])) == kName[k]) ++k;
    if (k < name_len) continue;
    size_t i = at + name_len;
    // The codings of this line, comma-separated, each with optional ";q=..." parameters.
    while (i < size && head[i] != '\r') {
      while (i < size && (head[i] == ' ' || head[i] == '\t' || head[i] == ',')) ++i;
      const size_t b = i;
      while (i < size && head[i] != ',' && head[i] != '\r') ++i;
      bool has_br = false;  // httplib looks for "br" anywhere in the value
      for (size_t j = b; j + 1 < i; ++j)
        has_br = has_br || (std::tolower(static_cast<unsigned char>(head[j])) == 'b' &&
                            std::tolower(static_cast<unsigned char>(head[j + 1])) == 'r');
      if (has_br) {
        std::memset(head + b, ' ', i - b);
        ++dropped;
      }
    }
    at = i - 1;  // the loop's step lands on this line's CR: the next line's name follows
  }
  return dropped;
}

std::string HeaderValue(const std::string& lower_head, const char* name, int& count) {
  count = 0;
  std::string value;
  const std::string key = std::string("\r\n") + name;
  for (size_t at = lower_head.find(key); at != std::string::npos;
       at = lower_head.find(key, at + 1)) {
    ++count;
    size_t b = at + key.size();
    // The value ends at the line's CRLF, or at the end of the text for an unterminated last line.
    const size_t e = std::min(lower_head.find("\r\n", b), lower_head.size());
    while (b < e && (lower_head[b] == ' ' || lower_head[b] == '\t')) ++b;
    size_t end = e;
    while (end > b && (lower_head[end - 1] == ' ' || lower_head[end - 1] == '\t')) --end;
    value = lower_head.substr(b, end - b);
  }
  return value;
}

}  // namespace jointlab::api
