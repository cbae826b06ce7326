// Fuzz target: what a request names by text: the route and query of a request target
// (api/router.h), dataset and trajectory references (server/stored_job.h) and the job list's
// cursor (storage). Each is accepted consistently or refused with a message.
#include <cstddef>
#include <cstdint>
#include <string>

#include "codec.h"
#include "router.h"
#include "stored_job.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace jointlab;
  if (size == 0) return 0;
  static const char* kMethods[] = {"GET", "HEAD", "POST", "OPTIONS", "DELETE", "PUT"};
  const std::string method = kMethods[data[0] % 6];
  const std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
  static const api::Router router(api::Api::Routes(), true);
  api::RouteMatch m;
  api::ApiError e;
  if (router.Find(method, text, m, e)) {
    if (!m.is_static) {
      const api::RouteInfo& info = router.Info(m.route);
      for (const auto& [k, v] : m.query) {
        bool known = false;
        for (const std::string& q : info.query) known = known || q == k;
        if (!known || v.size() > 1000) __builtin_trap();
      }
    }
  } else if (e.status < 200 || e.status >= 500) {
    __builtin_trap();
  }
  (void)router.Label(text);
  auto ref = server::ParseSeriesRef(text, "reference.id");
  if (!ref.ok() && ref.status().field() != "reference.id") __builtin_trap();
  double t = 0;
  std::string id;
  if (storage::internal::DecodeCursor(text, &t, &id).ok()) {
    // A cursor that decodes encodes back to one that decodes to the same position.
    double t2 = 0;
    std::string id2;
    if (!storage::internal::DecodeCursor(storage::internal::EncodeCursor(t, id), &t2, &id2).ok())
      __builtin_trap();
    if (id2 != id || !(t2 == t || (t2 != t2 && t != t))) __builtin_trap();
  }
  return 0;
}
