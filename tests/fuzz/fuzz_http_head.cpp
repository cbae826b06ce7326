// Fuzz target: the strict request-head checks (api/http_head.h) on any bytes a client may send,
// and the header lookup the connection layer does on a lowercased head.
#include <cstddef>
#include <cstdint>
#include <string>

#include "http_head.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string head(reinterpret_cast<const char*>(data), size);
  const jointlab::api::HeadIssue issue = jointlab::api::CheckHead(head);
  if (issue.status != 0 && issue.status != 400 && issue.status != 431) __builtin_trap();
  if (issue.status != 0 && issue.message.empty()) __builtin_trap();  // a refusal says why
  const std::string lower = jointlab::api::Lower(head);
  for (const char* name : {"content-length:", "host:", "transfer-encoding:", "connection:"}) {
    int count = -1;
    const std::string v = jointlab::api::HeaderValue(lower, name, count);
    if (count < 0 || (count == 0 && !v.empty())) __builtin_trap();
  }
  std::string blanked = head;
  if (jointlab::api::DropBrotli(blanked.data(), blanked.size()) < 0) __builtin_trap();
  for (size_t i = 0; i < head.size(); ++i)  // only codings become spaces, nothing moves
    if (blanked[i] != head[i] && blanked[i] != ' ') __builtin_trap();
  return 0;
}
