// Independent pieces of one job on a few threads: the fits a job compares (identification
// structures, grey-box candidates) share nothing they write, so their results are the same for
// any thread count.
#pragma once

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <functional>
#include <thread>
#include <vector>

namespace jointlab::engine {

/// Runs every task once on min(threads, tasks) threads, the calling one among them; tasks
/// start in index order as threads come free (put the longest first). Returns when all ended.
/// `threads` < 1 counts as 1.
inline void RunInParallel(const std::vector<std::function<void()>>& tasks, int threads) {
  std::atomic<size_t> next{0};
  auto work = [&] {
    for (size_t i; (i = next.fetch_add(1)) < tasks.size();) tasks[i]();
  };
  const size_t want = std::min(tasks.size(), static_cast<size_t>(std::max(threads, 1)));
  std::vector<std::thread> pool;
  for (size_t t = 1; t < want; ++t) pool.emplace_back(work);
  work();
  for (std::thread& t : pool) t.join();
}

}  // namespace jointlab::engine
