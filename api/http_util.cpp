#include "http_util.h"

#include <cctype>

#include <algorithm>

#include "http_head.h"

// Last: httplib.h pulls in <resolv.h>, whose `_res` macro breaks Eigen headers included after it.
#include <httplib.h>

namespace jointlab::api {

using httplib::Request;
using httplib::Response;

bool IsIdParam(const std::string& s) {
  return !s.empty() && s.size() <= 64 && std::all_of(s.begin(), s.end(), [](char c) {
    return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z');
  });
}

bool IsNameParam(const std::string& s) {
  return !s.empty() && s.size() <= 100 && s[0] != '.' && s.find("..") == std::string::npos &&
         std::all_of(s.begin(), s.end(), [](char c) {
           return (c >= '0' && c <= '9') || (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') ||
                  c == '_' || c == '-' || c == '.';
         });
}

int HexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

// Percent-decodes one path segment or query part; false on a malformed escape.
bool PercentDecode(const std::string& in, bool plus_is_space, std::string& out) {
  out.clear();
  out.reserve(in.size());
  for (size_t i = 0; i < in.size(); ++i) {
    const char c = in[i];
    if (c == '%') {
      if (i + 2 >= in.size()) return false;
      const int h = HexValue(in[i + 1]), l = HexValue(in[i + 2]);
      if (h < 0 || l < 0) return false;
      out += static_cast<char>(h * 16 + l);
      i += 2;
    } else if (c == '+' && plus_is_space) {
      out += ' ';
    } else {
      out += c;
    }
  }
  return true;
}

// The name of a Host header value without its port, lowercase ("[::1]:8080" -> "[::1]").
std::string HostName(const std::string& host) {
  std::string h = Lower(host);
  if (!h.empty() && h.front() == '[') {
    const size_t close = h.find(']');
    return close == std::string::npos ? h : h.substr(0, close + 1);
  }
  const size_t colon = h.find(':');
  if (colon != std::string::npos && h.find(':', colon + 1) == std::string::npos) h.resize(colon);
  return h;
}

bool IsIpLiteral(const std::string& name) {
  if (name.size() > 2 && name.front() == '[' && name.back() == ']') {
    const std::string in = name.substr(1, name.size() - 2);
    if (in.size() > 45 || in.find(':') == std::string::npos) return false;
    for (char c : in)
      if (!std::isxdigit(static_cast<unsigned char>(c)) && c != ':' && c != '.') return false;
    return true;
  }
  int parts = 0;
  size_t i = 0;
  while (i <= name.size()) {
    size_t j = i;
    int v = 0;
    while (j < name.size() && std::isdigit(static_cast<unsigned char>(name[j])) && j - i < 3)
      v = v * 10 + (name[j++] - '0');
    if (j == i || v > 255) return false;
    ++parts;
    if (j == name.size()) break;
    if (name[j] != '.') return false;
    i = j + 1;
  }
  return parts == 4;
}

std::string MediaType(const Request& req) {
  std::string ct = Lower(req.get_header_value("Content-Type"));
  const auto semi = ct.find(';');
  if (semi != std::string::npos) ct.resize(semi);
  while (!ct.empty() && ct.back() == ' ') ct.pop_back();
  return ct;
}

ApiError Err(int status, const char* code, std::string message, std::string field) {
  ApiError e;
  e.status = status;
  e.code = code;
  e.message = std::move(message);
  e.field = std::move(field);
  return e;
}

void SendJson(Response& res, int status, std::string body) {
  res.status = status;
  res.set_header("Cache-Control", "no-store");
  res.set_content(std::move(body), "application/json");
}

void SendError(Response& res, const ApiError& e) {
  res.status = e.status;
  res.headers.erase("Location");
  if (e.close) res.set_header("Connection", "close");
  if (e.status == 401) res.set_header("WWW-Authenticate", "Bearer realm=\"jointlab\"");
  if (e.status == 503) res.set_header("Retry-After", "1");
  res.set_header("Cache-Control", "no-store");
  res.set_content(e.Body(), "application/json");
}

const char* ContentTypeOf(const std::string& file) {
  const auto dot = file.rfind('.');
  const std::string ext = dot == std::string::npos ? "" : Lower(file.substr(dot + 1));
  if (ext == "html") return "text/html; charset=utf-8";
  if (ext == "js" || ext == "mjs") return "text/javascript; charset=utf-8";
  if (ext == "css") return "text/css; charset=utf-8";
  if (ext == "svg") return "image/svg+xml";
  if (ext == "png") return "image/png";
  if (ext == "ico") return "image/x-icon";
  if (ext == "json" || ext == "map") return "application/json";
  if (ext == "txt") return "text/plain; charset=utf-8";
  return nullptr;
}

}  // namespace jointlab::api
