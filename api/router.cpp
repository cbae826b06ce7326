#include "router.h"

#include <algorithm>

#include "http_util.h"

namespace jointlab::api {

namespace {

// A path split into its segments; false when a segment has a malformed %-escape.
bool SplitPath(const std::string& raw_path, bool decode, std::vector<std::string>& segs) {
  segs.clear();
  size_t p = 1;
  while (p <= raw_path.size()) {
    size_t end = raw_path.find('/', p);
    if (end == std::string::npos) end = raw_path.size();
    std::string s = raw_path.substr(p, end - p);
    if (decode) {
      std::string dec;
      if (!PercentDecode(s, false, dec)) return false;
      s = std::move(dec);
    }
    segs.push_back(std::move(s));
    p = end + 1;
  }
  return true;
}

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() > suffix.size() &&
         s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// The query of a route: only its own keys, each once, values of at most 1000 characters.
bool ParseQuery(const std::string& raw, const RouteInfo& r, std::map<std::string, std::string>& out,
                ApiError& e) {
  if (raw.empty()) return true;
  size_t p = 0;
  while (p <= raw.size()) {
    size_t end = raw.find('&', p);
    if (end == std::string::npos) end = raw.size();
    const std::string part = raw.substr(p, end - p);
    p = end + 1;
    if (part.empty()) continue;
    const auto eq = part.find('=');
    std::string k, v;
    if (!PercentDecode(part.substr(0, eq), true, k) ||
        !PercentDecode(eq == std::string::npos ? "" : part.substr(eq + 1), true, v)) {
      e = Err(400, codes::kInvalidQuery, "the query string has a malformed %-escape");
      return false;
    }
    if (std::find(r.query.begin(), r.query.end(), k) == r.query.end()) {
      std::string known;
      for (const std::string& q : r.query) known += (known.empty() ? "" : ", ") + q;
      e = Err(
          400, codes::kInvalidQuery,
          "unknown query parameter '" + k.substr(0, 60) + "'" +
              (known.empty() ? " (this route takes none)" : " (this route takes: " + known + ")"),
          k.substr(0, 60));
      return false;
    }
    if (v.size() > 1000) {
      e = Err(400, codes::kInvalidQuery, "is longer than 1000 characters", k);
      return false;
    }
    if (!out.emplace(k, v).second) {
      e = Err(400, codes::kInvalidQuery, "is given twice", k);
      return false;
    }
  }
  return true;
}

}  // namespace

std::vector<RouteSegment> ParseRoutePattern(const std::string& pattern) {
  std::vector<RouteSegment> segs;
  std::vector<std::string> parts;
  SplitPath(pattern, false, parts);
  for (const std::string& s : parts) {
    RouteSegment seg;
    if (!s.empty() && s[0] == '{') {
      const auto close = s.find('}');
      seg.param = s.substr(1, close - 1);
      seg.suffix = s.substr(close + 1);
    } else {
      seg.literal = s;
    }
    segs.push_back(seg);
  }
  return segs;
}

Router::Router(const std::vector<RouteInfo>& routes, bool serve_static)
    : routes_(routes), serve_static_(serve_static) {
  for (const RouteInfo& r : routes_) segs_.push_back(ParseRoutePattern(r.pattern));
}

bool Router::Find(const std::string& request_method, const std::string& target, RouteMatch& m,
                  ApiError& e) const {
  m = RouteMatch{};
  const auto q = target.find('?');
  const std::string raw_path = target.substr(0, q);
  const std::string raw_query = q == std::string::npos ? "" : target.substr(q + 1);
  if (raw_path.empty() || raw_path[0] != '/') {
    e = Err(400, codes::kBadRequest, "the request target must be a path starting with /");
    return false;
  }
  std::vector<std::string> segs;
  if (!SplitPath(raw_path, true, segs)) {
    e = Err(400, codes::kBadRequest, "the path has a malformed %-escape");
    return false;
  }
  const std::string method = request_method == "HEAD" ? "GET" : request_method;
  std::vector<std::string> allowed;
  for (size_t ri = 0; ri < routes_.size(); ++ri) {
    const std::vector<RouteSegment>& rs = segs_[ri];
    if (rs.size() != segs.size()) continue;
    std::vector<std::string> params;
    bool ok = true;
    for (size_t i = 0; i < segs.size() && ok; ++i) {
      const RouteSegment& s = rs[i];
      if (s.param.empty()) {
        ok = s.literal == segs[i];
      } else if (!s.suffix.empty()) {
        ok = EndsWith(segs[i], s.suffix);
        if (ok) params.push_back(segs[i].substr(0, segs[i].size() - s.suffix.size()));
      } else {
        params.push_back(segs[i]);
      }
    }
    if (!ok) continue;
    allowed.push_back(routes_[ri].method);
    if (routes_[ri].method != method) continue;
    // Path parameters: checked before anything touches the store.
    size_t pi = 0;
    for (const RouteSegment& s : rs) {
      if (s.param.empty()) continue;
      const std::string& v = params[pi++];
      const bool valid = s.param == "id" ? IsIdParam(v) : IsNameParam(v);
      if (!valid) {
        e = Err(400, codes::kInvalidId,
                s.param == "id"
                    ? "'" + v.substr(0, 80) + "' is not an id (1..64 lowercase letters and digits)"
                    : "'" + v.substr(0, 80) + "' is not a name (letters, digits, _ - .)",
                s.param);
        return false;
      }
    }
    m.route = static_cast<int>(ri);
    m.params = std::move(params);
    return ParseQuery(raw_query, routes_[ri], m.query, e);
  }
  if (!allowed.empty()) {
    for (const std::string& a : allowed)
      m.allow += (m.allow.empty() ? "" : ", ") + a + (a == "GET" ? ", HEAD" : "");
    if (request_method == "OPTIONS") {
      e = Err(204, "", "");
      return false;
    }
    e = Err(405, codes::kMethodNotAllowed,
            request_method + " is not allowed here; allowed: " + m.allow);
    return false;
  }
  // Not an API route: a static file of the web UI for GET, else 404.
  if (method == "GET" && !segs.empty() && segs[0] != "api" && serve_static_) {
    std::string rel;
    bool ok = segs.size() <= 4;
    for (const std::string& s : segs) {
      ok = ok && IsNameParam(s);
      rel += "/" + s;
    }
    if (ok && ContentTypeOf(rel)) {
      m.is_static = true;
      m.static_file = rel;
      return true;  // a query on a static file (a cache buster) is ignored
    }
  }
  e = Err(404, codes::kNotFound,
          "no route " + request_method + " " + raw_path.substr(0, 200) +
              " (see GET /api/v1/openapi.json)");
  return false;
}

std::string Router::Label(const std::string& target) const {
  const std::string path = target.substr(0, target.find('?'));
  std::vector<std::string> segs;
  SplitPath(path, false, segs);
  for (size_t ri = 0; ri < routes_.size(); ++ri) {
    const std::vector<RouteSegment>& rs = segs_[ri];
    if (rs.size() != segs.size()) continue;
    bool ok = true;
    for (size_t i = 0; i < segs.size() && ok; ++i) {
      const RouteSegment& sg = rs[i];
      if (sg.param.empty())
        ok = sg.literal == segs[i];
      else if (!sg.suffix.empty())
        ok = EndsWith(segs[i], sg.suffix);
    }
    if (ok) return routes_[ri].pattern;
  }
  return !segs.empty() && segs[0] != "api" && ContentTypeOf(path) ? "static" : "unmatched";
}

}  // namespace jointlab::api
