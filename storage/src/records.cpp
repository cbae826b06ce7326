// What every Store implementation shares: status names and id generation.
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <random>
#include <string>

#include "jointlab/storage/records.h"
#include "jointlab/storage/store.h"

namespace jointlab::storage {

bool IsValidJobStatus(const std::string& s) {
  return s == kStatusQueued || s == kStatusRunning || IsTerminalJobStatus(s);
}

bool IsTerminalJobStatus(const std::string& s) {
  return s == kStatusSucceeded || s == kStatusFailed || s == kStatusCancelled;
}

namespace {

constexpr char kBase32[] = "0123456789abcdefghjkmnpqrstvwxyz";  // Crockford, lowercase

uint64_t SplitMix64(uint64_t& state) {
  uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

// 128 random bits. A fresh std::random_device per call, so that no generator state is shared
// across fork(); if the system has no entropy source, a mix of time, pid and a counter.
void RandomBits(uint64_t* hi, uint64_t* lo) {
  try {
    std::random_device rd;
    *hi = (static_cast<uint64_t>(rd()) << 32) | rd();
    *lo = (static_cast<uint64_t>(rd()) << 32) | rd();
    return;
  } catch (...) {
  }
  static std::atomic<uint64_t> counter{0};
  uint64_t state =
      static_cast<uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count()) ^
      (static_cast<uint64_t>(getpid()) << 40) ^ (++counter * 0x2545f4914f6cdd1dULL);
  *hi = SplitMix64(state);
  *lo = SplitMix64(state);
}

}  // namespace

std::string GenerateId(double unix_seconds) {
  uint64_t ms = 0;
  if (std::isfinite(unix_seconds) && unix_seconds > 0) {
    const double m = std::floor(unix_seconds * 1000.0);
    ms = m >= 281474976710655.0 ? 281474976710655ULL : static_cast<uint64_t>(m);  // 48 bits
  }
  std::string id(26, '0');
  for (int i = 9; i >= 0; --i) {
    id[static_cast<size_t>(i)] = kBase32[ms & 31U];
    ms >>= 5;
  }
  uint64_t hi = 0, lo = 0;
  RandomBits(&hi, &lo);
  // 80 random bits: 40 from each word, 8 characters each.
  for (int i = 0; i < 8; ++i) {
    id[static_cast<size_t>(10 + i)] = kBase32[hi & 31U];
    hi >>= 5;
    id[static_cast<size_t>(18 + i)] = kBase32[lo & 31U];
    lo >>= 5;
  }
  return id;
}

}  // namespace jointlab::storage
