// Fuzz target: a job spec from JSON text, with its validation (server/spec.h). A spec that
// parses prints to a document that parses again to the same document (one visitor reads and
// writes specs), and its digest is built without failing.
#include <cstddef>
#include <cstdint>
#include <string>

#include "spec.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace jointlab::server;
  const std::string text(reinterpret_cast<const char*>(data), size);
  auto doc = ParseJsonText(text, 64);
  if (!doc.ok()) return 0;
  auto spec = ParseJobSpec(*doc);
  if (!spec.ok()) {
    if (spec.status().message().empty()) __builtin_trap();  // a refusal says why
    return 0;
  }
  const nlohmann::json filled = JobSpecToJson(*spec);
  auto again = ParseJobSpec(filled);
  if (!again.ok()) __builtin_trap();
  if (JobSpecToJson(*again) != filled) __builtin_trap();
  (void)SpecDigest(filled);
  return 0;
}
