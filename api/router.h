// The API's router: a request's method and target -> one route of the table with its path
// parameters and query, a web UI file, or the error to answer (400, 404, 405, 204 for OPTIONS).
// Pure: it knows the route table, not HTTP connections.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "api.h"
#include "errors.h"

namespace jointlab::api {

/// One segment of a route pattern: a literal, or a parameter with an optional suffix
/// ("{name}.png": param "name", suffix ".png").
struct RouteSegment {
  std::string literal;
  std::string param;
  std::string suffix;
};

/// The segments of a pattern such as "/api/v1/jobs/{id}".
std::vector<RouteSegment> ParseRoutePattern(const std::string& pattern);

/// What a request matched.
struct RouteMatch {
  int route = -1;                            ///< index into the table; -1 for a static file
  std::vector<std::string> params;           ///< path parameters, decoded, in pattern order
  std::map<std::string, std::string> query;  ///< decoded; only the route's own keys
  bool is_static = false;                    ///< a web UI file (GET outside /api)
  std::string static_file;                   ///< its path, "/js/app.js"
  std::string allow;                         ///< the Allow header when the path matched
                                             ///< routes of other methods ("" otherwise)
};

/// Matches requests against a route table (immutable; thread-safe).
class Router {
 public:
  /// `routes` must outlive the router; `serve_static`: GETs outside /api may name web files.
  Router(const std::vector<RouteInfo>& routes, bool serve_static);

  /// Finds the route of `method` (HEAD as GET) and `target` (path and query, still encoded).
  /// False with `e` filled: 400 for a malformed escape, a bad id or name parameter or an unknown
  /// query key (naming it), 405 when only other methods match (m.allow says which), 204 for
  /// OPTIONS there, 404 for no route. Path parameters are checked before anything else runs.
  bool Find(const std::string& method, const std::string& target, RouteMatch& m, ApiError& e) const;

  /// The route pattern a target matches, for request counters ("static" for web UI files,
  /// "unmatched" otherwise).
  std::string Label(const std::string& target) const;

  /// The table entry of a match.
  const RouteInfo& Info(int route) const { return routes_[static_cast<size_t>(route)]; }

 private:
  const std::vector<RouteInfo>& routes_;
  std::vector<std::vector<RouteSegment>> segs_;
  bool serve_static_;
};

}  // namespace jointlab::api
