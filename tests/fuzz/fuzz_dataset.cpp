// Fuzz target: dataset uploads, as CSV and as JSON (api/codecs.h). Every input either parses
// into a consistent dataset or is refused with a 400 that says where.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "codecs.h"
#include "dataset_codecs.h"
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

// Column name -> samples (the tree's columns come sorted, the stream's in document order).
std::map<std::string, std::vector<double>> ByColumn(const jointlab::storage::Dataset& d) {
  std::map<std::string, std::vector<double>> m;
  for (size_t c = 0; c < d.columns.size(); ++c)
    m[d.columns[c]].assign(d.data.begin() + static_cast<std::ptrdiff_t>(c * d.rows),
                           d.data.begin() + static_cast<std::ptrdiff_t>((c + 1) * d.rows));
  return m;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string body(reinterpret_cast<const char*>(data), size);
  CheckParse(jointlab::api::ParseDatasetCsv(body, "fuzz", 0.0));
  CheckParse(jointlab::api::ParseDatasetCsv(body, "fuzz", 1e-3));
  // The streaming JSON reader, whole and in pieces of a size the input picks: it accepts what
  // the tree accepts, with the same dataset, and refuses with a 400 otherwise.
  jointlab::api::JsonDatasetReader whole("fuzz"), pieces("fuzz");
  whole.Feed(body);
  const size_t step = size > 0 ? 1 + data[0] % 7 : 1;
  for (size_t i = 0; i < body.size(); i += step)
    if (!pieces.Feed(std::string_view(body).substr(i, step))) break;
  const jointlab::api::DatasetParse a = whole.Finish(), b = pieces.Finish();
  CheckParse(a);
  CheckParse(b);
  if (a.ok != b.ok || (!a.ok && a.error.message != b.error.message)) __builtin_trap();
  // The tree's parser takes a NUL byte for the end of the input (and ignores what follows); the
  // stream refuses it as content after the document: compared only without one.
  auto doc = jointlab::server::ParseJsonText(body, 16);
  if (doc.ok() && body.find('\0') == std::string::npos) {
    const jointlab::api::DatasetParse t = jointlab::api::ParseDatasetJson(*doc, "fuzz");
    CheckParse(t);
    if (t.ok) {
      if (!a.ok || ByColumn(a.dataset) != ByColumn(t.dataset) || a.dataset.dt != t.dataset.dt ||
          a.dataset.name != t.dataset.name || a.dataset.unit != t.dataset.unit)
        __builtin_trap();
    }
  }
  return 0;
}
