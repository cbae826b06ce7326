// The API's router on its own: routes, path parameters, queries, methods, web files.
#include "router.h"

#include <gtest/gtest.h>

namespace jointlab::api {
namespace {

TEST(RouterTest, PatternsSplitIntoLiteralsParametersAndSuffixes) {
  const std::vector<RouteSegment> s = ParseRoutePattern("/api/v1/jobs/{id}/plots/{name}.png");
  ASSERT_EQ(s.size(), 6u);
  EXPECT_EQ(s[0].literal, "api");
  EXPECT_EQ(s[3].param, "id");
  EXPECT_TRUE(s[3].suffix.empty());
  EXPECT_EQ(s[5].param, "name");
  EXPECT_EQ(s[5].suffix, ".png");
  EXPECT_EQ(ParseRoutePattern("/").size(), 1u);
}

TEST(RouterTest, FindsTheRouteWithItsParametersAndQuery) {
  const Router r(Api::Routes(), true);
  RouteMatch m;
  ApiError e;
  ASSERT_TRUE(r.Find("GET", "/api/v1/jobs/abc123/plots/tracking.png?width=800", m, e)) << e.message;
  EXPECT_EQ(r.Info(m.route).operation_id, "getPlot");
  EXPECT_EQ(m.params, (std::vector<std::string>{"abc123", "tracking"}));
  EXPECT_EQ(m.query.at("width"), "800");
  // HEAD is answered as GET; escapes are decoded ('+' is a space in a query only).
  ASSERT_TRUE(r.Find("HEAD", "/api/v1/jobs?name=a+b%21&limit=5", m, e)) << e.message;
  EXPECT_EQ(r.Info(m.route).operation_id, "listJobs");
  EXPECT_EQ(m.query.at("name"), "a b!");
  ASSERT_TRUE(r.Find("POST", "/api/v1/jobs/abc/cancel", m, e));
  EXPECT_EQ(r.Info(m.route).operation_id, "cancelJob");
  EXPECT_EQ(r.Label("/api/v1/jobs/abc/cancel?x=1"), "/api/v1/jobs/{id}/cancel");
}

TEST(RouterTest, BadParametersAndQueriesNameWhatIsWrong) {
  const Router r(Api::Routes(), true);
  RouteMatch m;
  ApiError e;
  EXPECT_FALSE(r.Find("GET", "/api/v1/jobs/ABC", m, e));
  EXPECT_EQ(e.status, 400);
  EXPECT_EQ(e.code, codes::kInvalidId);
  EXPECT_EQ(e.field, "id");
  EXPECT_FALSE(r.Find("GET", "/api/v1/jobs/abc/trajectories/..%2Fetc", m, e));
  EXPECT_EQ(e.field, "name");
  EXPECT_FALSE(r.Find("GET", "/api/v1/jobs?colour=red", m, e));
  EXPECT_EQ(e.code, codes::kInvalidQuery);
  EXPECT_EQ(e.field, "colour");
  EXPECT_FALSE(r.Find("GET", "/api/v1/jobs?limit=1&limit=2", m, e));
  EXPECT_EQ(e.field, "limit");
  EXPECT_NE(e.message.find("twice"), std::string::npos);
  EXPECT_FALSE(r.Find("GET", "/api/v1/jobs?name=%zz", m, e));
  EXPECT_EQ(e.code, codes::kInvalidQuery);
  EXPECT_FALSE(r.Find("GET", "/api/v1/jo%2", m, e));
  EXPECT_EQ(e.code, codes::kBadRequest);
  EXPECT_FALSE(r.Find("GET", "nopath", m, e));
  EXPECT_EQ(e.status, 400);
}

TEST(RouterTest, OtherMethodsGet405WithAllowAndOptionsGets204) {
  const Router r(Api::Routes(), true);
  RouteMatch m;
  ApiError e;
  EXPECT_FALSE(r.Find("DELETE", "/api/v1/jobs", m, e));
  EXPECT_EQ(e.status, 405);
  EXPECT_EQ(m.allow, "POST, GET, HEAD");
  EXPECT_FALSE(r.Find("OPTIONS", "/api/v1/jobs/abc", m, e));
  EXPECT_EQ(e.status, 204);
  EXPECT_EQ(m.allow, "GET, HEAD, DELETE");
  ASSERT_TRUE(r.Find("DELETE", "/api/v1/datasets/abc", m, e)) << e.message;
  EXPECT_EQ(r.Label("/api/v1/datasets/abc"), "/api/v1/datasets/{id}");
  EXPECT_FALSE(r.Find("GET", "/api/v1/nothing", m, e));
  EXPECT_EQ(e.status, 404);
  EXPECT_TRUE(m.allow.empty());
  EXPECT_EQ(r.Label("/api/v1/nothing"), "unmatched");
}

TEST(RouterTest, WebFilesOnlyWhenServedAndOnlyOfKnownTypes) {
  const Router with(Api::Routes(), true), without(Api::Routes(), false);
  RouteMatch m;
  ApiError e;
  ASSERT_TRUE(with.Find("GET", "/js/app.js?v=3", m, e)) << e.message;
  EXPECT_TRUE(m.is_static);
  EXPECT_EQ(m.static_file, "/js/app.js");
  EXPECT_EQ(with.Label("/js/app.js"), "static");
  EXPECT_FALSE(without.Find("GET", "/js/app.js", m, e));
  EXPECT_EQ(e.status, 404);
  EXPECT_FALSE(with.Find("GET", "/js/app.exe", m, e));
  EXPECT_FALSE(with.Find("GET", "/a/b/c/d/e.js", m, e));  // at most 4 segments
  EXPECT_FALSE(with.Find("POST", "/js/app.js", m, e));
  EXPECT_FALSE(with.Find("GET", "/api/app.js", m, e));  // never under /api
  ASSERT_TRUE(with.Find("GET", "/", m, e));
  EXPECT_EQ(with.Info(m.route).operation_id, "webUi");
}

}  // namespace
}  // namespace jointlab::api
