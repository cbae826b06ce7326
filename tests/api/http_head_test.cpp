// The strict request-head checks that run before cpp-httplib parses a head.
#include "http_head.h"

#include <string>

#include <gtest/gtest.h>

namespace jointlab::api {
namespace {

TEST(HttpHeadTest, AcceptsOrdinaryHeads) {
  EXPECT_EQ(CheckHead("GET /api/v1/jobs?limit=3 HTTP/1.1\r\nHost: 127.0.0.1:8080\r\n"
                      "Accept: */*\r\nUser-Agent: curl/7.88.1\r\nX-Tab:\ta\tb\r\n\r\n")
                .status,
            0);
  // Percent signs elsewhere (a Referer, the request target) are left alone.
  EXPECT_EQ(CheckHead("GET /x%20y HTTP/1.1\r\nHost: h\r\nReferer: http://h/a%20b\r\n\r\n").status,
            0);
}

TEST(HttpHeadTest, RefusesWhatHttplibWouldMisread) {
  struct Case {
    const char* what;
    std::string head;
    const char* says;
  };
  const Case cases[] = {
      {"bare LF after the request line", "GET / HTTP/1.1\nHost: h\r\n\r\n", "line 1"},
      {"bare LF after a header", "GET / HTTP/1.1\r\nHost: h\n\r\n", "line 2"},
      {"space before the colon", "GET / HTTP/1.1\r\nHost : h\r\n\r\n", "not a token"},
      {"folded line", "GET / HTTP/1.1\r\nHost: h\r\nX-A: a\r\n b\r\n\r\n", "folded"},
      {"no colon", "GET / HTTP/1.1\r\nHost: h\r\njunk\r\n\r\n", "no name and colon"},
      {"empty name", "GET / HTTP/1.1\r\n: h\r\n\r\n", "no name and colon"},
      {"control character", std::string("GET / HTTP/1.1\r\nX-A: a\x7f\r\n\r\n"), "control"},
      {"NUL in a name", std::string("GET / HTTP/1.1\r\nX\0A: a\r\n\r\n", 25), "control"},
      {"percent-encoded token", "POST / HTTP/1.1\r\nAuthorization: Bearer%20t\r\n\r\n",
       "percent-encoded"},
      {"percent-encoded host", "GET / HTTP/1.1\r\nHost: %6c%6fcalhost\r\n\r\n", "percent-encoded"},
      {"bare CR", "GET / HTTP/1.1\r\nX-A: a\rb\r\n\r\n", "control"},
  };
  for (const Case& c : cases) {
    const HeadIssue issue = CheckHead(c.head);
    EXPECT_EQ(issue.status, 400) << c.what;
    EXPECT_NE(issue.message.find(c.says), std::string::npos) << c.what << ": " << issue.message;
  }
}

TEST(HttpHeadTest, HeaderValueCountsAndTrims) {
  int n = 0;
  const std::string head =
      Lower("POST / HTTP/1.1\r\nContent-Length:  12 \r\nX: y\r\ncontent-length: 13\r\n\r\n");
  EXPECT_EQ(HeaderValue(head, "content-length:", n), "13");
  EXPECT_EQ(n, 2);
  EXPECT_EQ(HeaderValue(head, "expect:", n), "");
  EXPECT_EQ(n, 0);
  EXPECT_EQ(Lower("AbC-1"), "abc-1");
}

TEST(HeaderValueTest, AnUnterminatedLastLineIsReadToTheEndOfTheText) {
  // Found by the http_head fuzz target: the value of a last line without its CRLF was read
  // from one past the end of the text (undefined behaviour).
  int n = -1;
  EXPECT_EQ(HeaderValue("get / http/1.1\r\nhost: a\r\ncontent-length: 27", "content-length:", n),
            "27");
  EXPECT_EQ(n, 1);
  EXPECT_EQ(HeaderValue("get / http/1.1\r\nhost:", "host:", n), "");
  EXPECT_EQ(n, 1);
  EXPECT_EQ(HeaderValue("get / http/1.1\r\nhost:   \t", "host:", n), "");
  EXPECT_EQ(HeaderValue("x\r\nhost: a\r\nhost: b \r\n\r\n", "host:", n), "b");
  EXPECT_EQ(n, 2);
}

TEST(DropBrotliTest, BlanksTheBrCodingAndKeepsTheOthersAndTheLength) {
  std::string head =
      "GET / HTTP/1.1\r\nHost: a\r\nAccept-Encoding: gzip, deflate, br\r\n"
      "X-Br: br\r\naccept-encoding: BR;q=1.0,gzip;q=0.5, brotli\r\n\r\n";
  const size_t size = head.size();
  EXPECT_EQ(DropBrotli(head.data(), head.size()), 3);
  EXPECT_EQ(head.size(), size);
  EXPECT_EQ(head,
            "GET / HTTP/1.1\r\nHost: a\r\nAccept-Encoding: gzip, deflate,   \r\n"
            "X-Br: br\r\naccept-encoding:" +
                std::string(9, ' ') + ",gzip;q=0.5,       \r\n\r\n");
  // httplib picks brotli on any "br" in the value: none is left.
  int n = 0;
  EXPECT_EQ(HeaderValue(Lower(head), "accept-encoding:", n).find("br"), std::string::npos);
  std::string none = "GET / HTTP/1.1\r\nAccept-Encoding: gzip\r\n\r\n";
  EXPECT_EQ(DropBrotli(none.data(), none.size()), 0);
  EXPECT_EQ(none, "GET / HTTP/1.1\r\nAccept-Encoding: gzip\r\n\r\n");
  std::string twice = "GET / HTTP/1.1\r\nAccept-Encoding: br\r\nAccept-Encoding: br\r\n\r\n";
  EXPECT_EQ(DropBrotli(twice.data(), twice.size()), 2);
  std::string cut = "GET / HTTP/1.1\r\nAccept-Encoding: br";
  EXPECT_EQ(DropBrotli(cut.data(), cut.size()), 1);
}

}  // namespace
}  // namespace jointlab::api
