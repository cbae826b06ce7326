#include "http_client.h"

#include <nlohmann/json.hpp>

// Last: httplib.h pulls in <resolv.h>, whose `_res` macro breaks Eigen headers included after it.
#include <httplib.h>

namespace jointlab::api {

struct HttpClient::Impl {
  explicit Impl(const std::string& url) : cli(url) {}
  httplib::Client cli;
  httplib::Headers headers;
};

namespace {

HttpReply ToReply(const httplib::Result& r) {
  HttpReply out;
  if (!r) {
    out.error = httplib::to_string(r.error());
    return out;
  }
  out.reached = true;
  out.status = r->status;
  out.body = r->body;
  return out;
}

}  // namespace

std::string HttpReply::ErrorText() const {
  if (!reached) return error;
  const nlohmann::json doc = nlohmann::json::parse(body, nullptr, false);
  if (doc.is_object() && doc.contains("error") && doc["error"].is_object()) {
    const nlohmann::json& e = doc["error"];
    const std::string field =
        e.value("field", nlohmann::json(nullptr)).is_string() ? e.value("field", "") : "";
    return std::to_string(status) + " " + e.value("code", "") + ": " +
           (field.empty() ? "" : field + ": ") + e.value("message", "");
  }
  return std::to_string(status) + ": " + body.substr(0, 300);
}

HttpClient::HttpClient(const std::string& base_url, const std::string& token, int read_timeout_s)
    : impl_(std::make_unique<Impl>(base_url)) {
  impl_->cli.set_connection_timeout(5, 0);
  impl_->cli.set_read_timeout(read_timeout_s, 0);
  if (!token.empty()) impl_->headers.emplace("Authorization", "Bearer " + token);
}

HttpClient::~HttpClient() = default;

bool HttpClient::Valid() const {
  return impl_->cli.is_valid();
}

HttpReply HttpClient::Get(const std::string& path) {
  return ToReply(impl_->cli.Get(path.c_str(), impl_->headers));
}

HttpReply HttpClient::Post(const std::string& path, const std::string& body,
                           const std::string& content_type) {
  return ToReply(impl_->cli.Post(path.c_str(), impl_->headers, body, content_type.c_str()));
}

HttpReply HttpClient::Delete(const std::string& path) {
  return ToReply(impl_->cli.Delete(path.c_str(), impl_->headers));
}

}  // namespace jointlab::api
