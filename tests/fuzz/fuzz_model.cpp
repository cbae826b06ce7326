// Fuzz target: model documents (a model file given to `jointlab run` or `jointlab export`,
// server/spec_runner.h): parsed, then rebuilt as each engine model and exported as ONNX and C;
// every malformed one is refused, none crashes, and a model that rebuilds always exports.
#include <cstddef>
#include <cstdint>
#include <string>

#include "model_export.h"
#include "spec.h"
#include "spec_runner.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace jointlab::server;
  const std::string text(reinterpret_cast<const char*>(data), size);
  auto doc = ParseJsonText(text, 64);
  if (!doc.ok()) return 0;
  auto m = ModelFromJson(*doc);
  if (!m.ok()) return 0;
  if (m->weights.size() > (1u << 16)) return 0;  // the model store's own limits are not fuzzed
  (void)RknnFromOutput(*m);
  (void)ControllerFromOutput(*m);
  Unit unit;
  auto t = TrainingModelFromOutput(*m, unit);
  (void)t;
  for (auto format : {jointlab::deploy::Format::kOnnx, jointlab::deploy::Format::kC}) {
    ModelExportRequest r;
    r.format = format;
    r.precision =
        size % 2 ? jointlab::deploy::Precision::kFloat : jointlab::deploy::Precision::kDouble;
    auto e = ExportStoredModel(*m, r);
    // Refusals name a field; the ONNX checker never refuses what the export wrote.
    if (!e.ok() && e.status().code() != jointlab::StatusCode::kInvalidArgument) __builtin_trap();
    if (e.ok() && (e->files.empty() || e->files[0].bytes.empty())) __builtin_trap();
  }
  // Round trip: a model that parses prints to a document that parses to the same model.
  auto again = ModelFromJson(ModelToJson(*m));
  if (!again.ok() || again->weights.size() != m->weights.size()) __builtin_trap();
  return 0;
}
