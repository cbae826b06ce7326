// Fuzz target: dataset uploads, as CSV and as JSON (api/codecs.h). Every input either parses
// into a consistent dataset or is refused with a 400 that says where.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>

#include "codecs.h"
#include "spec.h"

namespace {

void CheckParse(const jointlab::api::DatasetParse& p) {
  if (!p.ok) {
    if (p.error.status != 400 || p.error.message.empty()) __builtin_trap();
    return;
  }
  const auto& d = p.dataset;
  if (d.columns.empty() || d.rows < 1) __builtin_trap();
  if (d.data.size() != d.columns.size() * static_cast<size_t>(d.rows)) __builtin_trap();
  if (!(d.dt > 0.0) || !std::isfinite(d.dt)) __builtin_trap();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string body(reinterpret_cast<const char*>(data), size);
  CheckParse(jointlab::api::ParseDatasetCsv(body, "fuzz", 0.0));
  CheckParse(jointlab::api::ParseDatasetCsv(body, "fuzz", 1e-3));
  auto doc = jointlab::server::ParseJsonText(body, 16);
  if (doc.ok()) CheckParse(jointlab::api::ParseDatasetJson(*doc, "fuzz"));
  return 0;
}
