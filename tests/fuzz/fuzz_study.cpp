// Fuzz target: a study document from JSON text, checked as the API checks it (server/study_job.h:
// the study parsed, its base and every child it would make validated). A study that passes
// prints to a document that parses again to the same document, never has more children than
// max_jobs, and a grid lists exactly its configurations.
#include <cstddef>
#include <cstdint>
#include <string>

#include "jointlab/study/study.h"
#include "spec.h"
#include "study_job.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace jointlab;
  const std::string text(reinterpret_cast<const char*>(data), size);
  auto doc = server::ParseJsonText(text, 64);
  if (!doc.ok() || !server::IsStudyDocument(*doc)) return 0;
  auto study = server::PrepareStudy(*doc);
  if (!study.ok()) {
    if (study.status().message().empty()) __builtin_trap();  // a refusal says why
    return 0;
  }
  if (study->spec.Jobs() > study->spec.max_jobs) __builtin_trap();
  auto again = study::ParseStudySpec(study->filled, &server::HigherIsBetter);
  if (!again.ok()) __builtin_trap();
  if (study::StudySpecToJson(*again) != study->filled) __builtin_trap();
  if (study->spec.method == study::Method::kGrid &&
      static_cast<int64_t>(study::GridConfigurations(study->spec).size()) !=
          study->spec.Configurations())
    __builtin_trap();
  return 0;
}
