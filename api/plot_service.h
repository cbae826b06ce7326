// Plots at other sizes than the stored ones (GET /api/v1/jobs/{id}/plots/{name}.png?width=
// &height=): the job's standard plots rebuilt from what the store kept (its spec, trajectories
// and training reports), drawn on ONE rendering thread (OSMesa is not known to be safe from
// several threads), with a small cache of recent renderings.
#pragma once

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <list>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "jointlab/render/plot.h"
#include "jointlab/status.h"
#include "jointlab/storage/store.h"

namespace jointlab::api {

/// Bounds of a requested plot size, pixels.
inline constexpr int kMinPlotPixels = 200;
inline constexpr int kMaxPlotPixels = 4096;

/// How the plot service runs.
struct PlotServiceOptions {
  /// Renderings waiting at most (each holds a request thread while it waits); more are
  /// kUnavailable (503 with Retry-After), so that re-renders never take most request threads.
  int max_pending = 2;
  size_t cache_size = 32;  ///< recent renderings kept (by job, plot and size)

  /// Every field in range; the status names the first that is not.
  Status Validate() const;
};

/// See the top of this file. Thread-safe; the renderer lives on its own thread, created at the
/// first request.
class PlotService {
 public:
  static Result<std::unique_ptr<PlotService>> Create(const PlotServiceOptions& options = {});
  /// Stops the rendering thread (requests still waiting get kUnavailable).
  ~PlotService();
  PlotService(const PlotService&) = delete;
  PlotService& operator=(const PlotService&) = delete;

  /// The PNG of the finished job's standard plot `name` at width x height: rebuilt from `store`
  /// (the caller's connection) and drawn on the rendering thread. A re-rendering is admitted
  /// (at most max_pending at once) before anything is loaded: kUnavailable when busy, with
  /// nothing read. kNotFound when the job has no such plot (a job run with "plots": false has
  /// none), kFailedPrecondition when it has not succeeded.
  Result<std::vector<uint8_t>> Render(const storage::JobRecord& job, const std::string& name,
                                      int width, int height, storage::Store& store);

  /// Draws `spec` on the rendering thread, waiting behind the others (no max_pending: for the
  /// server's own plots, never a request's). kUnavailable once stopped.
  Result<std::vector<uint8_t>> DrawNow(const render::PlotSpec& spec);

  /// Stops the rendering thread; later calls are kUnavailable. Idempotent.
  void Shutdown();

 private:
  struct Task;
  explicit PlotService(const PlotServiceOptions& options);
  void Loop();
  /// Keeps a rendering in the cache of recent ones (most recent first).
  void Remember(const std::string& key, const std::vector<uint8_t>& png);
  Result<std::vector<uint8_t>> RenderStudy(const storage::JobRecord& job, const std::string& name,
                                           int width, int height, const std::string& key);
  Result<std::vector<uint8_t>> Draw(const render::PlotSpec& spec, bool queue_limit = true);

  PlotServiceOptions o_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<std::shared_ptr<Task>> queue_;
  int admitted_ = 0;  // re-renderings admitted (loading their data or waiting to be drawn)
  bool stop_ = false;
  std::thread thread_;
  // key -> PNG, most recent first
  std::list<std::pair<std::string, std::shared_ptr<const std::vector<uint8_t>>>> cache_;
};

}  // namespace jointlab::api
