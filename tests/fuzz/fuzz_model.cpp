// Fuzz target: model documents (a model file given to `jointlab run`, server/spec_runner.h):
// parsed, then rebuilt as each engine model; every malformed one is refused, none crashes.
#include <cstddef>
#include <cstdint>
#include <string>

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
  // Round trip: a model that parses prints to a document that parses to the same model.
  auto again = ModelFromJson(ModelToJson(*m));
  if (!again.ok() || again->weights.size() != m->weights.size()) __builtin_trap();
  return 0;
}
