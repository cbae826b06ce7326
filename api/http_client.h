// A small HTTP client of this API for the command line (`jointlab show`, `submit`, `gc`), so
// that cpp-httplib stays in the api room.
#pragma once

#include <memory>
#include <string>

namespace jointlab::api {

/// One answer: `reached` false when the server could not be reached (then `error` says why).
struct HttpReply {
  bool reached = false;
  int status = 0;     ///< HTTP status
  std::string body;   ///< the answer's body
  std::string error;  ///< transport error, when not reached

  /// "400 invalid_spec: rknn.hidden.f: must be ..." from an API error body, else
  /// "STATUS: BODY" (cut to 300 bytes), or the transport error.
  std::string ErrorText() const;
};

/// A client of one server (base URL "http://host:port"), with an optional bearer token.
class HttpClient {
 public:
  /// read_timeout_s: the longest wait for an answer, s; connections time out after 5 s.
  HttpClient(const std::string& base_url, const std::string& token, int read_timeout_s);
  ~HttpClient();
  HttpClient(const HttpClient&) = delete;
  HttpClient& operator=(const HttpClient&) = delete;

  /// False when the URL is not one a client can use.
  bool Valid() const;
  HttpReply Get(const std::string& path);
  HttpReply Post(const std::string& path, const std::string& body,
                 const std::string& content_type = "application/json");
  HttpReply Delete(const std::string& path);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace jointlab::api
